"""A trial: start-up segment (docs/method.md §3.1) then a path (circle §3.2 or writing §3.3).

Time line of a ``Plan`` (trial time t, 0 at the home pose):

    [0, t_joint)                 JointMove q_home -> q_start (quintic, joint space); the tip
                                 reference is held at p_start = forward(q_start)
    [t_joint, t_path)            Line p_start -> path start (cycloidal, docs/method.md §3.1), t_path =
                                 t_joint + t_line
    [t_path, duration]           the path, at path time t - t_path
    beyond duration              the end held at rest

The joint part is a joint reference, because the inverse kinematics cannot be used near
the singular home pose; from t_joint on the joint reference is the IK of the tip reference
(``rrr_kinematics.tip_to_joint``) on the branch ``elbow``/``waist``, with q1, q2 and q3
continuous from q_start (whole turns kept), so the joint reference is continuous at t_joint.

q_start (unless given): the IK, on the path's branch, of the path start plus
``start_offset`` (default 5 cm straight down). Same branch, so the IK is continuous at
t_joint; a few centimetres from the path start, so the line is short and slow; and,
because every default path lies well inside the workspace, as far from the singularities
as the path itself (``validate`` checks it with the margins). Each joint of q_start is
the 2π multiple nearest home (unlimited joint range), so the joint move is the shortest.
From home (hanging down) to a pose near the default paths on the elbow-down branch it is
mostly an elbow (q3) and waist (q1) rotation. An explicit q_start must be the plan's IK
branch solution of forward(q_start) up to whole turns of each joint.

``validate()`` evaluates the whole trial at Ts = 1 ms before anything uses it: the IK of
every sample (a ``rrr_kinematics.KinematicsError`` naming the sample k, the time and the
condition), then the tip speed and acceleration and the joint speed and acceleration
limits (a ``TrajectoryError`` naming the sample, time, segment and limit).
"""
from __future__ import annotations

import math
from copy import deepcopy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rrr_common.paths import config_path
from rrr_common.protocol import Ts
from rrr_kinematics.description import read_yaml
from rrr_kinematics import (KinematicsError, Margins, default_kinematics, forward, inverse,
                            tip_to_joint)

from .circle import DIRECTIONS, Circle
from .errors import TrajectoryError
from .checks import vec3 as _vec3
from .profiles import JointMove, Line
from .writing import Writing

TWO_PI = 2.0 * math.pi
PATH_TYPES = ("circle", "writing")
PLAN_TYPES = PATH_TYPES + ("exciting", "static")
ELBOWS = ("down", "up")
WAISTS = ("front", "back")


@dataclass(frozen=True)
class Limits:
    """Limits every 1 kHz sample of a trial must keep: tip speed |pd| [m/s], tip
    acceleration |pdd| [m/s²], joint speeds |qd_i| [rad/s], joint accelerations |qdd_i|
    [rad/s²]."""

    pd_max: float = 1.5
    pdd_max: float = 15.0
    qd_max: tuple = (10.0, 10.0, 10.0)
    qdd_max: tuple = (200.0, 200.0, 200.0)

    def __post_init__(self):
        for name in ("pd_max", "pdd_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0 \
                    or not math.isfinite(v):
                raise TrajectoryError(f"limits.{name} must be a number > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("qd_max", "qdd_max"):
            v = getattr(self, name)
            try:
                a = np.asarray(v, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise TrajectoryError(f"limits.{name} must be 3 numbers, got {v!r}") from None
            if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise TrajectoryError(f"limits.{name} must be 3 numbers > 0, got {v!r}")
            object.__setattr__(self, name, tuple(float(x) for x in a))


@dataclass(frozen=True)
class PlanCheck:
    """What ``Plan.validate`` measured over the 1 kHz samples (peaks are over the trial)."""

    n_samples: int
    duration: float
    pd_peak: float
    pdd_peak: float
    qd_peak: tuple
    qdd_peak: tuple
    min_sin_q3: float    # smallest |sin q3| (distance from the elbow singularity)
    min_rho: float       # smallest |rho| [m] (distance from the joint-1 axis line)


def _detail(exc: Exception) -> str:
    """A kinematics error's message without its own "sample k: " prefix."""
    return getattr(exc, "detail", str(exc))


class Plan:
    """A trial: JointMove, Line, path (see the module docstring).

    tip(t) (N, 9) / sample_tip(t) (9,): tip reference [p, pd, pdd];
    joint_reference(t) (N, 9) / sample_joint(t) (9,): joint reference [q, qd, qdd].
    """

    def __init__(self, path, *, q_start=None, start_offset=(0.0, 0.0, -0.05),
                 t_joint: float = 0.5, t_line: float = 1.0, q_home=None,
                 elbow: str = "down", waist: str = "front", limits: Limits | None = None,
                 margins: Margins | None = None, name: str | None = None):
        if elbow not in ELBOWS:
            raise TrajectoryError(f"ik.elbow must be one of {ELBOWS}, got {elbow!r}")
        if waist not in WAISTS:
            raise TrajectoryError(f"ik.waist must be one of {WAISTS}, got {waist!r}")
        self.path = path
        self.name = name or type(path).__name__.lower()
        self.elbow, self.waist = elbow, waist
        self.limits = limits or Limits()
        self.margins = margins or Margins()
        if q_home is None:
            q_home = default_kinematics().desc.home
        self.q_home = _vec3(q_home, "startup.q_home")
        self.p_path = np.asarray(path.sample(0.0)[:3], dtype=float)
        if q_start is None:
            self.start_offset = _vec3(start_offset, "startup.start_offset")
            target = self.p_path + self.start_offset
            try:
                q_start = inverse(target, elbow, waist, q1_ref=self.q_home[0], margins=self.margins)
            except KinematicsError as exc:
                raise type(exc)(f"startup: q_start = IK of path start + start_offset: {_detail(exc)}",
                                position=exc.position, condition=exc.condition) from exc
            # each joint the 2π multiple nearest home: the shortest joint move
            q_start = q_start + TWO_PI * np.rint((self.q_home - q_start) / TWO_PI)
        else:
            self.start_offset = None
        self.q_start = _vec3(q_start, "startup.q_start")
        self.p_start = np.asarray(forward(self.q_start), dtype=float)
        # the IK of p_start on the plan's branch must give q_start back up to whole turns
        # (unlimited joint range), so that the joint reference is continuous at t_joint
        try:
            q_ik = inverse(self.p_start, elbow, waist, q1_ref=self.q_start[0], margins=self.margins)
        except KinematicsError as exc:
            raise type(exc)(f"startup.q_start = {self.q_start.tolist()}: {_detail(exc)}",
                            position=exc.position, condition=exc.condition) from exc
        turns = np.rint((self.q_start - q_ik) / TWO_PI)
        if not np.allclose(q_ik + TWO_PI * turns, self.q_start, rtol=0.0, atol=1e-9):
            raise TrajectoryError(
                f"startup.q_start = {self.q_start.tolist()} is not the elbow={elbow!r}, "
                f"waist={waist!r} IK solution of its own tip position (that is {q_ik.tolist()} "
                "up to whole turns): the joint reference would jump at the end of the joint move")
        self._q_turns = TWO_PI * turns  # added to the IK's q (which starts in (-π, π]) after t_joint
        for name, v in (("startup.t_joint", t_joint), ("startup.t_line", t_line)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0:
                raise TrajectoryError(f"{name} must be a number > 0 s, got {v!r}")
        self.joint_move = JointMove(self.q_home, self.q_start, t_joint)
        self.line = Line(self.p_start, self.p_path, t_line)
        self.t_joint = self.joint_move.duration
        self.t_path = self.t_joint + self.line.duration
        self.duration = self.t_path + float(path.duration)
        self._hold = np.concatenate([self.p_start, np.zeros(6)])
        self._track = None  # (q1, q2) at 1 kHz, set by validate()
        self.check: PlanCheck | None = None
        self._solver = default_kinematics().solver(elbow, waist, self.margins)

    # -- where is t -----------------------------------------------------------------
    def segment(self, t: float) -> str:
        """Name of the segment at trial time t: "joint move", "line" or the path's name."""
        if t < self.t_joint:
            return "joint move"
        if t < self.t_path:
            return "line"
        return self.name

    def times(self) -> np.ndarray:
        """The 1 kHz sample times k Ts, k = 0..K, K Ts the first sample at or after the end."""
        n = int(math.ceil(self.duration / Ts - 1e-9)) + 1
        return np.arange(n) * Ts

    # -- tip reference --------------------------------------------------------------
    def sample_tip(self, t: float) -> np.ndarray:
        """Tip reference [p, pd, pdd] (9,) at trial time t."""
        if t < self.t_joint:
            return self._hold.copy()
        if t < self.t_path:
            return self.line.sample(t - self.t_joint)
        return self.path.sample(t - self.t_path)

    def tip(self, t) -> np.ndarray:
        """Tip reference (N, 9) at trial times t (N,)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.empty((t.size, 9))
        a = t < self.t_joint
        b = ~a & (t < self.t_path)
        c = ~a & ~b
        out[a] = self._hold
        if b.any():
            out[b] = self.line.evaluate(t[b] - self.t_joint)
        if c.any():
            out[c] = self.path.evaluate(t[c] - self.t_path)
        return out

    # -- joint reference ------------------------------------------------------------
    def _ik(self, X: np.ndarray, t: np.ndarray, idx: np.ndarray, q1_ref) -> np.ndarray:
        try:
            return tip_to_joint(X, self.elbow, self.waist, q1_ref, self.margins)
        except KinematicsError as exc:
            if exc.sample is None:
                raise
            k = int(idx[exc.sample])
            tk = float(t[exc.sample])
            err = type(exc)(f"t = {tk:.3f} s ({self.segment(tk)}): {_detail(exc)}", sample=k,
                            position=exc.position, condition=exc.condition)
            err.t = tk
            raise err from exc

    def joint_reference(self, t) -> np.ndarray:
        """Joint reference [q, qd, qdd] (N, 9) at ascending trial times t (N,): the joint
        move before t_joint, the IK of the tip reference after (q1, q2 unwrapped along t
        from q_start). A KinematicsError names the index into t, the time and the condition."""
        t = np.asarray(t, dtype=float).reshape(-1)
        if t.size > 1 and np.any(np.diff(t) < 0):
            raise TrajectoryError("joint_reference: t must be ascending (q1 is unwrapped along it)")
        out = np.empty((t.size, 9))
        a = t < self.t_joint
        if a.any():
            out[a] = self.joint_move.evaluate(t[a])
        if (~a).any():
            idx = np.flatnonzero(~a)
            Q = self._ik(self.tip(t[~a]), t[~a], idx, self.q_start[0])
            Q[:, 1:3] += self._q_turns[1:]  # q1 already continues from q_start via q1_ref
            out[~a] = Q
        return out

    def sample_joint(self, t: float) -> np.ndarray:
        """Joint reference (9,) at trial time t, for the 1 kHz loop. Stateless: the 2π
        multiples of q1 and q2 come from the validated 1 kHz track, q3's from q_start (``validate`` runs once,
        on first use, if it has not yet)."""
        if t < self.t_joint:
            return self.joint_move.sample(t)
        if self._track is None:
            self.validate()
        q1s, q2s = self._track
        k = min(max(int(round(t / Ts)), 0), len(q1s) - 1)
        s = self._solver
        s.reset(q1s[k])
        v = s.solve_list(self.sample_tip(t), k)
        n2 = round((q2s[k] - v[1]) / TWO_PI)
        if n2:
            v[1] += TWO_PI * n2
        v[2] += self._q_turns[2]
        return np.array(v)

    # -- validation -----------------------------------------------------------------
    def validate(self) -> PlanCheck:
        """Run the whole trial at 1 kHz through the IK and the limits (see module docstring).
        Returns the measured peaks; raises KinematicsError / TrajectoryError at the first
        offending sample."""
        t = self.times()
        X = self.tip(t)
        Q = self.joint_reference(t)
        lim = self.limits

        def first(bad: np.ndarray, what: str, value: np.ndarray, limit: float, unit: str,
                  key: str) -> None:
            if bad.any():
                k = int(np.argmax(bad))
                tk = float(t[k])
                raise TrajectoryError(
                    f"sample {k} (t = {tk:.3f} s, {self.segment(tk)}): {what} = "
                    f"{float(value[k]):.4g} {unit} exceeds limits.{key} = {limit:.4g} {unit}",
                    sample=k, t=tk, condition=key)

        pd = np.linalg.norm(X[:, 3:6], axis=1)
        pdd = np.linalg.norm(X[:, 6:9], axis=1)
        first(pd > lim.pd_max, "tip speed |pd|", pd, lim.pd_max, "m/s", "pd_max")
        first(pdd > lim.pdd_max, "tip acceleration |pdd|", pdd, lim.pdd_max, "m/s²", "pdd_max")
        for i in range(3):
            qd = np.abs(Q[:, 3 + i])
            first(qd > lim.qd_max[i], f"joint {i + 1} speed |qd{i + 1}|", qd, lim.qd_max[i],
                  "rad/s", f"qd_max[{i}]")
            qdd = np.abs(Q[:, 6 + i])
            first(qdd > lim.qdd_max[i], f"joint {i + 1} acceleration |qdd{i + 1}|", qdd,
                  lim.qdd_max[i], "rad/s²", f"qdd_max[{i}]")
        ik = t >= self.t_joint
        kin = default_kinematics()
        q2, q3 = Q[ik, 1], Q[ik, 2]
        rho = kin.a2 * np.cos(q2) + kin.a3 * np.cos(q2 + q3)
        self._track = (Q[:, 0].tolist(), Q[:, 1].tolist())
        self.check = PlanCheck(
            n_samples=t.size, duration=self.duration, pd_peak=float(pd.max()),
            pdd_peak=float(pdd.max()), qd_peak=tuple(np.abs(Q[:, 3:6]).max(axis=0).tolist()),
            qdd_peak=tuple(np.abs(Q[:, 6:9]).max(axis=0).tolist()),
            min_sin_q3=float(np.abs(np.sin(q3)).min()), min_rho=float(np.abs(rho).min()))
        return self.check


# -- configuration --------------------------------------------------------------------
def default_config_path() -> Path:
    """The packaged trajectory.yaml (rrr_common.paths: ROS share or the package)."""
    return config_path("rrr_trajectory", "trajectory.yaml", must_exist=False)


def load_config(path: str | Path | None = None) -> dict:
    """A trajectory config file as a dict (default: the packaged defaults)."""
    path = Path(path) if path else default_config_path()
    doc = read_yaml(path, "trajectory config", TrajectoryError)
    if not isinstance(doc, dict):
        raise TrajectoryError(f"{path}: top level must be a mapping")
    return doc


_SECTIONS = {
    "startup": {"t_joint", "t_line", "start_offset", "q_start"},
    "ik": {"elbow", "waist"},
    "margins": {"min_sin_q3", "min_rho", "reach"},
    "limits": {"pd_max", "pdd_max", "qd_max", "qdd_max"},
    "circle": {"r", "tf", "k", "A", "y_c", "n_circles", "direction"},
    "writing": {"text", "font", "width", "x_c", "y_c", "z_c", "v_max", "a_max",
                "corner_angle", "t_min"},
    "exciting": {"file", "periods", "t_move", "t_rest"},
    "static": {"q", "t_move", "t_hold"},
}


def _nest(cfg: dict) -> dict:
    """Accept nested sections or ROS-style dotted names ("circle.r")."""
    out: dict = {}
    for key, val in cfg.items():
        if not isinstance(key, str):
            raise TrajectoryError(f"config key {key!r} must be a string")
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise TrajectoryError(f"config key {key!r} conflicts with {p!r}")
        if isinstance(val, dict):
            val = _nest(val)
            if isinstance(node.get(parts[-1]), dict):
                node[parts[-1]].update(val)
                continue
        node[parts[-1]] = val
    return out


def merge_config(cfg: dict | None = None, defaults: dict | None = None) -> dict:
    """``cfg`` over the packaged defaults, checked: unknown keys raise TrajectoryError."""
    base = _nest(deepcopy(defaults if defaults is not None else load_config()))
    over = _nest(dict(cfg or {}))
    for key, val in over.items():
        if key == "type":
            base["type"] = val
            continue
        if key not in _SECTIONS:
            raise TrajectoryError(f"config: unknown key {key!r} (known: type, "
                                  f"{', '.join(_SECTIONS)})")
        if not isinstance(val, dict):
            raise TrajectoryError(f"config: {key!r} must be a mapping, got {val!r}")
        for sub, v in val.items():
            if sub not in _SECTIONS[key]:
                raise TrajectoryError(f"config: unknown key '{key}.{sub}' (known: "
                                      f"{', '.join(sorted(_SECTIONS[key]))})")
        base.setdefault(key, {}).update(val)
    for key, val in base.items():  # the defaults file is checked the same way
        if key != "type" and (key not in _SECTIONS or not isinstance(val, dict)
                              or set(val) - _SECTIONS[key]):
            raise TrajectoryError(f"trajectory defaults: bad section {key!r}")
    return base


def make_path(cfg: dict):
    """The path object of a merged config (``cfg["type"]`` selects the section)."""
    kind = cfg.get("type")
    if kind not in PATH_TYPES:
        raise TrajectoryError(f"config: type must be one of {PLAN_TYPES}, got {kind!r}")
    sec = dict(cfg.get(kind, {}))
    if kind == "circle":
        if sec.get("direction", "ccw") not in DIRECTIONS:
            raise TrajectoryError(f"circle.direction must be one of {DIRECTIONS}, "
                                  f"got {sec.get('direction')!r}")
        return Circle(**sec)
    return Writing(**sec)


def make_plan(cfg: dict | None = None, *, validate: bool = True,
              defaults: dict | None = None):
    """Build (and by default validate) the Plan (``ExcitingPlan`` for type exciting) of a
    config dict: the keys of config/trajectory.yaml, nested or dotted, over the packaged
    defaults. Unknown keys or bad values raise TrajectoryError naming the key."""
    c = merge_config(cfg, defaults)
    if c.get("type") in ("exciting", "static"):
        make = make_exciting_plan if c["type"] == "exciting" else make_static_plan
        plan = make(c.get(c["type"], {}), c.get("margins", {}))
        if validate:
            plan.validate()
        return plan
    path = make_path(c)
    st, ik, lim, mg = c.get("startup", {}), c.get("ik", {}), c.get("limits", {}), c.get("margins", {})
    try:
        margins = Margins(**mg)
    except (KinematicsError, TypeError) as exc:
        raise TrajectoryError(f"margins: {exc}") from None
    plan = Plan(path, q_start=st.get("q_start"), start_offset=st.get("start_offset", (0, 0, -0.05)),
                t_joint=st.get("t_joint", 0.5), t_line=st.get("t_line", 1.0),
                elbow=ik.get("elbow", "down"), waist=ik.get("waist", "front"),
                limits=Limits(**lim), margins=margins, name=c["type"])
    if validate:
        plan.validate()
    return plan


# -- the exciting trajectory (identification, docs/exciting_trajectory.md) -------------
class ExcitingPlan:
    """A trial of the exciting trajectory, every sample in joint space (ik = 0):

        [0, t_move)                    JointMove q_home -> q_start = q(0) of the series
        [t_move, t_series)             rest at q_start (t_rest)
        [t_series, t_end)              ``periods`` periods of the series, t - t_series
        [t_end, duration]              rest at q_start (t_rest); beyond: held

    Same interface as ``Plan`` for the stream and the node (``duration``, ``t_joint``
    (infinite: no sample uses the IK), ``tip``, ``joint_reference``, ``sample_tip``,
    ``sample_joint``, ``times``, ``segment``, ``validate``). The tip reference is the
    forward kinematics of the joint reference (p, J qd, J qdd + J̇ qd)."""

    def __init__(self, traj, *, periods: int = 1, t_move: float = 4.0, t_rest: float = 1.0,
                 q_home=None, limits=None, margins: Margins | None = None, source: str = ""):
        from .exciting import limits_of
        if isinstance(periods, bool) or not isinstance(periods, (int, np.integer)) \
                or periods < 1:
            raise TrajectoryError(f"exciting.periods must be an integer >= 1, got {periods!r}")
        for name, v, lo in (("exciting.t_move", t_move, 0.0), ("exciting.t_rest", t_rest, 0.0)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= lo:
                raise TrajectoryError(f"{name} must be a number > 0 s, got {v!r}")
        self.name = "exciting"
        self.traj = traj
        self.source = source
        self.periods = int(periods)
        self.limits = limits or limits_of(traj)
        self.margins = margins or Margins()
        self.elbow = self.waist = None  # no IK
        if q_home is None:
            q_home = default_kinematics().desc.home
        self.q_home = _vec3(q_home, "exciting: q_home")
        self.q_start = np.asarray(traj.start(), dtype=float)
        self.joint_move = JointMove(self.q_home, self.q_start, t_move)
        self.t_move = self.joint_move.duration
        self.t_rest = float(t_rest)
        self.t_series = self.t_move + self.t_rest
        self.t_end = self.t_series + self.periods * traj.period
        self.duration = self.t_end + self.t_rest
        self.t_joint = math.inf   # every sample is a joint-space sample (ik = 0)
        self.check = None

    def segment(self, t: float) -> str:
        if t < self.t_move:
            return "joint move"
        if t < self.t_series:
            return "rest"
        if t < self.t_end:
            return "exciting"
        return "rest"

    def times(self) -> np.ndarray:
        n = int(math.ceil(self.duration / Ts - 1e-9)) + 1
        return np.arange(n) * Ts

    def joint_reference(self, t) -> np.ndarray:
        """Joint reference [q, qd, qdd] (N, 9) at trial times t (N,)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        out = np.zeros((t.size, 9))
        out[:, :3] = self.q_start
        mv = t < self.t_move
        if mv.any():
            out[mv] = self.joint_move.evaluate(t[mv])
        sr = (t >= self.t_series) & (t < self.t_end)
        if sr.any():
            q, qd, qdd = self.traj.sample(t[sr] - self.t_series)
            out[sr] = np.hstack([q, qd, qdd])
        return out

    def sample_joint(self, t: float) -> np.ndarray:
        return self.joint_reference([t])[0]

    def tip(self, t) -> np.ndarray:
        """Tip reference (N, 9) [p, pd, pdd] of the joint reference (forward kinematics)."""
        J9 = self.joint_reference(t)
        kin = default_kinematics()
        q, qd, qdd = J9[:, :3], J9[:, 3:6], J9[:, 6:9]
        J = kin.jacobian(q)
        out = np.empty_like(J9)
        out[:, :3] = kin.forward(q)
        out[:, 3:6] = np.einsum("nij,nj->ni", J, qd)
        out[:, 6:9] = np.einsum("nij,nj->ni", J, qdd) + np.einsum(
            "nij,nj->ni", kin.jacobian_dot(q, qd), qd)
        return out

    def sample_tip(self, t: float) -> np.ndarray:
        return self.tip([t])[0]

    def problems(self):
        """``rrr_trajectory.exciting.Problem`` list of the whole trial at 1 kHz (speed,
        acceleration, model torque of every load, workspace; the move from home with the
        floor of ``exciting.move_floor``)."""
        from .exciting import move_floor, sample_problems
        t = self.times()
        J9 = self.joint_reference(t)
        P = default_kinematics().forward(J9[:, :3])
        floor = np.full(t.size, self.limits.z_min)
        # the move from home may start below z_min (home hangs down), never lower than home;
        # a held posture (StaticPlan) has the same floor throughout (home is one of them)
        mv = t < self.t_move if self.name != "static" else np.ones(t.size, dtype=bool)
        floor[mv] = move_floor(P[mv], self.limits.z_min)
        return sample_problems(t, J9[:, :3], J9[:, 3:6], J9[:, 6:9], self.limits,
                               what=f"exciting ({self.source or 'packaged exciting.yaml'})",
                               z_floor=floor)

    def validate(self) -> PlanCheck:
        """All samples through ``problems``; the first problem raises TrajectoryError
        naming it (sample, time, segment, joint, limit); else the peaks."""
        probs = self.problems()
        if probs:
            p = probs[0]
            more = f" (and {len(probs) - 1} more)" if len(probs) > 1 else ""
            raise TrajectoryError(f"sample {p.sample} ({self.segment(p.t)}): {p.text}{more}",
                                  sample=p.sample, t=p.t, condition=p.condition)
        t = self.times()
        X, Q = self.tip(t), self.joint_reference(t)
        kin = default_kinematics()
        rho = kin.a2 * np.cos(Q[:, 1]) + kin.a3 * np.cos(Q[:, 1] + Q[:, 2])
        self.check = PlanCheck(
            n_samples=t.size, duration=self.duration,
            pd_peak=float(np.linalg.norm(X[:, 3:6], axis=1).max()),
            pdd_peak=float(np.linalg.norm(X[:, 6:9], axis=1).max()),
            qd_peak=tuple(np.abs(Q[:, 3:6]).max(axis=0).tolist()),
            qdd_peak=tuple(np.abs(Q[:, 6:9]).max(axis=0).tolist()),
            min_sin_q3=float(np.abs(np.sin(Q[:, 2])).min()), min_rho=float(np.abs(rho).min()))
        return self.check


def make_exciting_plan(sec: dict, margins: dict | None = None) -> ExcitingPlan:
    """The ExcitingPlan of a merged config's ``exciting`` section (``file`` "" = packaged)."""
    from .exciting import load_exciting
    f = sec.get("file", "") or ""
    if not isinstance(f, str):
        raise TrajectoryError(f"exciting.file must be a path or \"\", got {f!r}")
    traj = load_exciting(f or None)
    try:
        mg = Margins(**(margins or {}))
    except (KinematicsError, TypeError) as exc:
        raise TrajectoryError(f"margins: {exc}") from None
    return ExcitingPlan(traj, periods=sec.get("periods", 1), t_move=sec.get("t_move", 4.0),
                        t_rest=sec.get("t_rest", 1.0), margins=mg, source=f)


# -- a held posture (FRF measurements, docs/frf.md) ----------------------------------
class _Hold:
    """The 'series' of a StaticPlan: q held for ``period`` seconds (ExcitingPlan's
    interface: start, period, sample, meta)."""

    def __init__(self, q, t_hold: float):
        self.q = np.asarray(q, dtype=float)
        self.period = float(t_hold)
        self.meta: dict = {}

    def start(self):
        return self.q

    def sample(self, t):
        t = np.asarray(t, dtype=float).reshape(-1)
        z = np.zeros((t.size, 3))
        return np.tile(self.q, (t.size, 1)), z, z.copy()


class StaticPlan(ExcitingPlan):
    """A trial that moves from home to the posture q (joint-space quintic over t_move) and
    holds it for t_hold: the reference of a frequency-response measurement, whose
    excitation comes as the trial's /u_ilc (rrr-frf, docs/frf.md). Joint space only (ik = 0);
    each joint of q is taken at the 2π multiple nearest home (the shortest move). Checked
    like the exciting trajectory (speed, acceleration, every load's model torque, the
    workspace; the floor is the home tip's height throughout, home being a posture too)."""

    def __init__(self, q, *, t_move: float = 3.0, t_hold: float = 8.0, q_home=None,
                 margins: Margins | None = None):
        qv = _vec3(q, "static.q")
        for name, v in (("static.t_move", t_move), ("static.t_hold", t_hold)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0:
                raise TrajectoryError(f"{name} must be a number > 0 s, got {v!r}")
        home = _vec3(q_home if q_home is not None else default_kinematics().desc.home,
                     "static: q_home")
        qv = home + (qv - home + math.pi) % TWO_PI - math.pi
        # the move and the hold; no rest after (t_rest is the smallest allowed)
        super().__init__(_Hold(qv, t_hold), periods=1, t_move=t_move, t_rest=1e-9,
                         q_home=home, margins=margins, source="static")
        self.name = "static"
        self.duration = self.t_end

    def segment(self, t: float) -> str:
        return "joint move" if t < self.t_move else "hold"


def make_static_plan(sec: dict, margins: dict | None = None) -> StaticPlan:
    """The StaticPlan of a merged config's ``static`` section."""
    try:
        mg = Margins(**(margins or {}))
    except (KinematicsError, TypeError) as exc:
        raise TrajectoryError(f"margins: {exc}") from None
    if "q" not in sec:
        raise TrajectoryError("static.q: the posture [rad] is required")
    return StaticPlan(sec["q"], t_move=sec.get("t_move", 3.0), t_hold=sec.get("t_hold", 8.0),
                      margins=mg)


def joint_reference(plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Q, QD, QDD) each (n, 3): the whole trial's joint reference as the nodes publish it,
    n = ``plan_samples(plan)``: the joint-space samples (ik = 0) as trajectory_node's
    /q_r rows, the others through ``rrr_kinematics.ik_stream.SeededIK`` (ik_node's core,
    branch "auto", seeded with the last joint-space row) on the /p_r rows, sample by
    sample with the same floats: bit-for-bit what ik_node publishes."""
    from rrr_kinematics.ik_stream import SeededIK
    from .stream import reference_stream
    s = reference_stream(plan, 0)
    n, nj = s.n, s.n_joint
    out = np.empty((n, 9))
    out[:nj] = s.q_rows[:, 1:]
    if nj < n:
        ik = SeededIK(margins=plan.margins)
        ik.start(s.q_rows[-1, 1:4].tolist() if nj else None)
        rows = s.p_rows[:, 1:10].tolist()
        for i in range(nj, n):
            out[i] = ik.solve(rows[i], i)
    return out[:, :3].copy(), out[:, 3:6].copy(), out[:, 6:9].copy()
