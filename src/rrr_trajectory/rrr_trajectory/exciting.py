"""Exciting trajectory of identification: a finite Fourier series per joint (docs/method.md §4.4,
docs/exciting_trajectory.md). ROS-free.

    q_i(t)   = q0_i + Σ_j [ a_ij/(jω) sin(jωt) − b_ij/(jω) cos(jωt) ]
    qd_i(t)  = Σ_j [ a_ij cos(jωt) + b_ij sin(jωt) ]
    qdd_i(t) = Σ_j jω [ −a_ij sin(jωt) + b_ij cos(jωt) ]          j = 1..N, ω = 0.2π rad/s

Rest at t = 0: qd_i(0) = Σ_j a_ij = 0 and qdd_i(0) = ω Σ_j j b_ij = 0; the series has the
period T = 2π/ω, so it is at rest at every multiple of T too (trials repeat, a plan can
start and end at rest at the start posture q(0) = q0 − Σ_j b_j/(jω)). The optimiser keeps
these two linear constraints exactly by eliminating the first harmonic:
a_i1 = −Σ_{j≥2} a_ij, b_i1 = −Σ_{j≥2} j b_ij.

``optimise`` minimises log10 of the worst relative deviation of the base parameters that are
non-zero in the nominal model (``relative_deviations``: an unmodelled torque of 1 % of
tau_max per joint) plus log10 of the condition number of the column-scaled stacked base
regressor (``scaled_cond``), under the limits of ``ExcitingLimits`` (joint speed,
acceleration, model torque of every load with a margin, workspace), multi-start SLSQP
(scipy), seeded.
``check_limits`` lists every limit a trajectory breaks on a 1 kHz grid (empty = ok).
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import scipy.optimize
import yaml

from rrr_common.paths import config_path
from rrr_common.protocol import LOAD_CASES as LOADS, Ts
from rrr_kinematics import default_kinematics
from rrr_kinematics.description import load_description, read_yaml

from .errors import TrajectoryError
from .profiles import JointMove

OMEGA = 0.2 * math.pi
"""[rad/s] fundamental of the series: a 10 s period, 0.1 Hz resolution (docs/method.md §4.4)."""
SCALING = ("cond(W D^-1): W the stacked base regressor (3 rows per sample, 21 columns: "
           "15 inertial + 3 Coulomb + 3 viscous), D = diag of its column 2-norms (every "
           "column scaled to unit norm); cond(W_s^T W_s) is its square")


# ----------------------------------------------------------------------------- limits
@dataclass(frozen=True)
class ExcitingLimits:
    """What every sample of the exciting trajectory (and the move to it) must keep.

    qd_max [rad/s], qdd_max [rad/s²] per joint; |R p_nominal| <= tau_margin · tau_max per
    joint for every load in ``loads`` (p_nominal: robot.yaml's inertials and friction);
    tip z >= z_min [m]; below z_column_top [m] the tip keeps a horizontal distance
    >= r_column [m] from the joint-1 axis. docs/exciting_trajectory.md gives the reasons.
    """

    qd_max: tuple = (2.5, 2.5, 2.5)
    qdd_max: tuple = (15.0, 15.0, 15.0)
    tau_max: tuple = (60.0, 30.0, 15.0)
    tau_margin: float = 0.7
    loads: tuple = LOADS
    z_min: float = 0.05
    r_column: float = 0.15
    z_column_top: float = 0.65

    def __post_init__(self):
        for name in ("qd_max", "qdd_max", "tau_max"):
            v = getattr(self, name)
            try:
                a = np.asarray(v, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise TrajectoryError(f"exciting limits.{name} must be 3 numbers, got {v!r}") \
                    from None
            if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
                raise TrajectoryError(f"exciting limits.{name} must be 3 numbers > 0, got {v!r}")
            object.__setattr__(self, name, tuple(float(x) for x in a))
        for name in ("tau_margin", "z_min", "r_column", "z_column_top"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise TrajectoryError(f"exciting limits.{name} must be a number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not 0.0 < self.tau_margin <= 1.0:
            raise TrajectoryError(f"exciting limits.tau_margin must be in (0, 1], got "
                                  f"{self.tau_margin!r}")
        loads = tuple(self.loads) if isinstance(self.loads, (list, tuple)) else None
        if not loads or any(x not in LOADS for x in loads):
            raise TrajectoryError(f"exciting limits.loads must be a list of {LOADS}, got "
                                  f"{self.loads!r}")
        object.__setattr__(self, "loads", loads)

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


# ------------------------------------------------------------------------- the series
def _matrix(v, name: str, rows: int = 3) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError(f"exciting: {name} must be a {rows} x N array of numbers, got "
                              f"{v!r}") from None
    if a.ndim != 2 or a.shape[0] != rows or a.shape[1] < 1 or not np.all(np.isfinite(a)):
        raise TrajectoryError(f"exciting: {name} must be a finite {rows} x N array (N >= 1 "
                              f"harmonics), got shape {a.shape}")
    return a


class ExcitingTrajectory:
    """q0 (3,), a, b (3, N), omega [rad/s]: the series of the module docstring."""

    def __init__(self, q0, a, b, omega: float = OMEGA, meta: dict | None = None):
        q0 = np.asarray(q0, dtype=float).reshape(-1)
        if q0.shape != (3,) or not np.all(np.isfinite(q0)):
            raise TrajectoryError(f"exciting: q0 must be 3 finite numbers, got {q0.tolist()}")
        self.q0 = q0
        self.a = _matrix(a, "a")
        self.b = _matrix(b, "b")
        if self.a.shape != self.b.shape:
            raise TrajectoryError(f"exciting: a {self.a.shape} and b {self.b.shape} must "
                                  "have the same shape")
        if isinstance(omega, bool) or not isinstance(omega, (int, float)) \
                or not math.isfinite(omega) or omega <= 0:
            raise TrajectoryError(f"exciting: omega must be a number > 0 rad/s, got {omega!r}")
        self.omega = float(omega)
        self.meta = dict(meta or {})  # what the file says besides the series (limits, figures)
        self._j = np.arange(1, self.n_harmonics + 1, dtype=float)

    @property
    def n_harmonics(self) -> int:
        return self.a.shape[1]

    @property
    def period(self) -> float:
        """[s] T = 2π/ω."""
        return 2.0 * math.pi / self.omega

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, qd, qdd) each (len(t), 3) at times t [s] (a scalar gives one row)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        jw = self._j * self.omega                  # (N,)
        arg = np.outer(t, jw)                      # (n, N)
        s, c = np.sin(arg), np.cos(arg)
        q = self.q0 + (s / jw) @ self.a.T - (c / jw) @ self.b.T
        qd = c @ self.a.T + s @ self.b.T
        qdd = (-s * jw) @ self.a.T + (c * jw) @ self.b.T
        return q, qd, qdd

    def start(self) -> np.ndarray:
        """q(0) (3,): the start (and end) posture, q0 − Σ_j b_j/(jω)."""
        return self.q0 - self.b @ (1.0 / (self._j * self.omega))

    def rest_residual(self) -> float:
        """max over joints of |qd(0)|, |qdd(0)| computed from the constraint sums."""
        return float(max(np.abs(self.a.sum(axis=1)).max(),
                         np.abs(self.omega * (self.b @ self._j)).max()))


def series_from_free(x: np.ndarray, n_harmonics: int, q0_1: float,
                     omega: float = OMEGA) -> ExcitingTrajectory:
    """The series of the optimiser's free vector x = [q0_2, q0_3, a[:, 1:], b[:, 1:]]
    (flattened row-major); the first harmonic fixed by the rest constraints."""
    N = n_harmonics
    x = np.asarray(x, dtype=float)
    a = np.empty((3, N))
    b = np.empty((3, N))
    m = 3 * (N - 1)
    a[:, 1:] = x[2:2 + m].reshape(3, N - 1)
    b[:, 1:] = x[2 + m:2 + 2 * m].reshape(3, N - 1)
    j = np.arange(2, N + 1, dtype=float)
    a[:, 0] = -a[:, 1:].sum(axis=1)
    b[:, 0] = -(b[:, 1:] @ j)
    return ExcitingTrajectory([q0_1, x[0], x[1]], a, b, omega)


# ------------------------------------------------------------------ condition number
_REG = {}


def regressor():
    """The base regressor of robot.yaml (built once per process)."""
    if "reg" not in _REG:
        from rrr_kinematics.regressor import BaseRegressor
        _REG["reg"] = BaseRegressor()
    return _REG["reg"]


def nominal_params(loads=LOADS) -> dict:
    """{load: p (m,)} of robot.yaml's inertials and friction (the nominal model)."""
    reg = regressor()
    return {ld: reg.base_params(None, ld) for ld in loads}


def stack(Q, QD, QDD, coulomb_smoothing: float = 0.0) -> np.ndarray:
    """W (3n, m) = R_stack(flat=True); ``coulomb_smoothing`` > 0 [rad/s] replaces the
    Coulomb columns sign(qd) by tanh(qd / smoothing) (the optimiser's smooth stand-in)."""
    reg = regressor()
    W = reg.R_stack(Q, QD, QDD, flat=True)
    if coulomb_smoothing > 0:
        n_in = reg.m - 6
        W3 = W.reshape(-1, 3, reg.m)
        for i in range(3):
            W3[:, i, n_in + i] = np.tanh(QD[:, i] / coulomb_smoothing)
    return W


def scaled_cond(W: np.ndarray) -> float:
    """cond of W with every column scaled to unit 2-norm (the module's SCALING)."""
    norms = np.linalg.norm(W, axis=0)
    if np.any(norms == 0):
        return math.inf
    Ws = W / norms
    # eigenvalues of the 21 x 21 information matrix W_s^T W_s: sqrt of their ratio is
    # cond(W_s) (squaring costs no accuracy at cond ~ 10, and a LAPACK SVD of the tall W
    # took 50-100 ms on the loaded 2-core machine against 0.1 ms for this)
    lam = np.linalg.eigvalsh(Ws.T @ Ws)
    return float(math.sqrt(lam[-1] / lam[0])) if lam[0] > 0 else math.inf


def condition_numbers(traj: ExcitingTrajectory, n_grid: int = 500) -> dict:
    """{"cond": column-scaled cond(W), "cond_information": its square (= cond(W_sᵀW_s)),
    "cond_unscaled": cond(W) in SI units} over ``n_grid`` equally spaced samples of one
    period (t = k T/n_grid), with the true sign(qd) Coulomb columns."""
    t = np.arange(n_grid) * (traj.period / n_grid)
    W = stack(*traj.sample(t))
    c = scaled_cond(W)
    lam = np.linalg.eigvalsh(W.T @ W)
    unscaled = float(math.sqrt(lam[-1] / lam[0])) if lam[0] > 0 else math.inf
    return {"cond": c, "cond_information": c * c, "cond_unscaled": unscaled}


# ------------------------------------------------------ relative parameter deviations
UNMODELLED_FRACTION = 0.01
"""The design's assumed unmodelled joint torque: RMS 1 % of each motor's tau_max
(0.6, 0.3, 0.15 N·m), the size of a motor's torque ripple (docs/exciting_trajectory.md)."""
CRITERION_LOAD = "rod"
"""The load whose nominal base parameters scale the relative deviations (the middle one of
the three sessions; its nominal model has the most non-zero parameters but one)."""
REL_PNORM = 8.0
"""The optimiser's smooth stand-in for the worst relative deviation: the 8-norm (at most
15^(1/8) = 1.40 times the maximum over the rod load's 15 significant parameters)."""
COND_WEIGHT = 1.0
"""Weight of log10 cond(W_s) in the objective next to log10 of the worst relative deviation."""


def significant(p_ref: np.ndarray) -> np.ndarray:
    """Mask of the base parameters that are non-zero in the nominal model p_ref (robot.yaml's
    zero products of inertia and off-axis first moments have no relative deviation)."""
    p_ref = np.asarray(p_ref, dtype=float)
    return np.abs(p_ref) > 1e-9 * max(1.0, float(np.abs(p_ref).max()))


def parameter_deviations(W: np.ndarray, sigma_tau) -> np.ndarray:
    """sqrt(diag(M⁻¹)) (m,), M = Wᵀ S⁻¹ W / n the mean information per sample, S =
    diag(sigma_tau²) per joint (W stacked 3 rows per sample, n samples).

    Two readings of the same number for parameter i: the worst least-squares bias that an
    unmodelled torque d of that size causes, max |b_i| over every d with mean_k Σ_j
    (d_kj/σ_j)² <= 1 (Cauchy-Schwarz); and sqrt(n) times the standard deviation of a
    weighted least-squares estimate from n samples of white noise of covariance S. Inf if
    M is singular."""
    sig = np.asarray(sigma_tau, dtype=float).reshape(-1)
    n = W.shape[0] // sig.size
    Wn = W / np.tile(sig, n)[:, None]
    M = Wn.T @ Wn / n
    # scale to unit diagonal before inverting (the same as the column scaling of cond)
    d = np.sqrt(np.diag(M))
    if np.any(d == 0):
        return np.full(W.shape[1], math.inf)
    Ms = M / np.outer(d, d)
    try:
        lam, V = np.linalg.eigh(Ms)
    except np.linalg.LinAlgError:
        return np.full(W.shape[1], math.inf)
    if lam[0] <= 1e-14 * lam[-1]:
        return np.full(W.shape[1], math.inf)
    return np.sqrt((V ** 2) @ (1.0 / lam)) / d


def relative_deviations(W: np.ndarray, p_ref, sigma_tau) -> np.ndarray:
    """``parameter_deviations`` / |p_ref| (m,), NaN where p_ref is nominally zero."""
    sd = parameter_deviations(W, sigma_tau)
    p_ref = np.asarray(p_ref, dtype=float)
    out = np.full(sd.shape, np.nan)
    ok = significant(p_ref)
    out[ok] = sd[ok] / np.abs(p_ref[ok])
    return out


def criterion_reference(limits: "ExcitingLimits | None" = None,
                        fraction: float = UNMODELLED_FRACTION, load: str = CRITERION_LOAD
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(p_ref (m,), sigma_tau (3,)): the nominal parameters of ``load`` and the assumed
    unmodelled torque RMS fraction · tau_max per joint [N·m]."""
    lim = limits or ExcitingLimits()
    return regressor().base_params(None, load), fraction * np.array(lim.tau_max)


def design_figures(traj: "ExcitingTrajectory", n_grid: int = 500,
                   limits: "ExcitingLimits | None" = None,
                   fraction: float = UNMODELLED_FRACTION, load: str = CRITERION_LOAD,
                   cond_weight: float = COND_WEIGHT) -> dict:
    """``condition_numbers`` plus the relative deviations on the same grid (true sign(qd)):
    "rel_std" {name: value} of the significant parameters, "rel_std_max", "rel_std_worst"
    (its parameter) and "objective" = log10 rel_std_max + cond_weight · log10 cond."""
    out = condition_numbers(traj, n_grid)
    t = np.arange(n_grid) * (traj.period / n_grid)
    W = stack(*traj.sample(t))
    p_ref, sig = criterion_reference(limits, fraction, load)
    rel = relative_deviations(W, p_ref, sig)
    names = regressor().names
    ok = ~np.isnan(rel)
    k = int(np.nanargmax(rel))
    out.update(rel_std={names[i]: float(rel[i]) for i in np.flatnonzero(ok)},
               rel_std_max=float(rel[k]), rel_std_worst=names[k],
               objective=float(math.log10(rel[k]) + cond_weight * math.log10(out["cond"])))
    return out


# --------------------------------------------------------------------------- limits
@dataclass(frozen=True)
class Problem:
    """One broken limit: trial sample index (t = sample·Ts), joint (1..3, None for the
    workspace), condition (qd_max, qdd_max, tau_max, z_min, r_column) and the text."""

    sample: int
    t: float
    joint: int | None
    condition: str
    text: str


def sample_problems(t, Q, QD, QDD, limits: ExcitingLimits | None = None, *,
                    what: str = "exciting", z_floor=None, params: dict | None = None
                    ) -> list[Problem]:
    """Every (joint, limit) that samples (t, Q, QD, QDD) break, at its worst sample.

    ``z_floor`` (n,) overrides z_min per sample (the move from home: see
    ``move_floor``); ``params`` {load: p} the nominal model (default robot.yaml's)."""
    lim = limits or ExcitingLimits()
    t = np.asarray(t, dtype=float)
    out: list[Problem] = []

    def worst(value: np.ndarray, limit, cond: str, joint, text):
        excess = value - limit
        if np.any(excess > 0):
            k = int(np.argmax(excess))
            out.append(Problem(k, float(t[k]), joint, cond, text(k, float(value[k]))))

    for i in range(3):
        worst(np.abs(QD[:, i]), lim.qd_max[i], "qd_max", i + 1, lambda k, v, i=i: (
            f"{what}: joint {i + 1} speed |qd{i + 1}| = {v:.4g} rad/s at sample {k} "
            f"(t = {t[k]:.3f} s) exceeds qd_max = {lim.qd_max[i]:.4g} rad/s"))
        worst(np.abs(QDD[:, i]), lim.qdd_max[i], "qdd_max", i + 1, lambda k, v, i=i: (
            f"{what}: joint {i + 1} acceleration |qdd{i + 1}| = {v:.4g} rad/s² at sample {k} "
            f"(t = {t[k]:.3f} s) exceeds qdd_max = {lim.qdd_max[i]:.4g} rad/s²"))
    W = stack(Q, QD, QDD).reshape(-1, 3, regressor().m)
    for load, p in (params or nominal_params(lim.loads)).items():
        tau = np.abs(W @ p)
        for i in range(3):
            cap = lim.tau_margin * lim.tau_max[i]
            worst(tau[:, i], cap, "tau_max", i + 1, lambda k, v, i=i, load=load: (
                f"{what}: joint {i + 1} model torque |tau{i + 1}| = {v:.4g} N·m ({load}) at "
                f"sample {k} (t = {t[k]:.3f} s) exceeds tau_margin·tau_max = "
                f"{lim.tau_margin:g}·{lim.tau_max[i]:g} = {cap:.4g} N·m"))
    P = default_kinematics().forward(Q)
    floor = lim.z_min if z_floor is None else np.asarray(z_floor, dtype=float)
    worst(floor - P[:, 2], 0.0, "z_min", None, lambda k, v: (
        f"{what}: workspace: tip z = {P[k, 2]:.4g} m at sample {k} (t = {t[k]:.3f} s) is "
        f"below the floor limit z_min = {np.broadcast_to(floor, t.shape)[k]:.4g} m"))
    r = np.hypot(P[:, 0], P[:, 1])
    inside = np.where(P[:, 2] < lim.z_column_top, lim.r_column - r, -np.inf)
    worst(inside, 0.0, "r_column", None, lambda k, v: (
        f"{what}: workspace: tip {r[k]:.4g} m from the joint-1 axis at z = {P[k, 2]:.4g} m, "
        f"sample {k} (t = {t[k]:.3f} s): closer than r_column = {lim.r_column:.4g} m below "
        f"the column top z_column_top = {lim.z_column_top:.4g} m"))
    out.sort(key=lambda p: p.sample)
    return out


def move_floor(P: np.ndarray, z_min: float) -> np.ndarray:
    """Floor limit of the move from home, per sample: min(z_min, z of the home tip). Home
    (homing leaves the arm hanging, z = d1 − a2 − a3) lies below z_min: the move may start
    there but must not go lower than it."""
    return np.minimum(z_min, P[0, 2]) * np.ones(P.shape[0])


def check_limits(traj: ExcitingTrajectory, limits: ExcitingLimits | None = None, *,
                 ts: float = Ts, q_home=None, t_move: float | None = None) -> list[str]:
    """The limits ``traj`` breaks over one period sampled every ``ts`` (1 kHz), each text
    naming the joint (or the workspace), the sample, its time and the limit; empty = ok.
    With ``q_home`` and ``t_move`` also the quintic joint move q_home -> q(0) (its own
    sample numbering from 0). ``limits`` default: the file's (traj.meta) or the defaults."""
    lim = limits or limits_of(traj)
    n = int(round(traj.period / ts)) + 1
    t = np.arange(n) * ts
    out = [p.text for p in sample_problems(t, *traj.sample(t), lim)]
    if q_home is not None and t_move is not None:
        mv = JointMove(q_home, traj.start(), t_move)
        tm = np.arange(int(math.ceil(t_move / ts)) + 1) * ts
        X = mv.evaluate(tm)
        P = default_kinematics().forward(X[:, :3])
        out += [p.text for p in sample_problems(tm, X[:, :3], X[:, 3:6], X[:, 6:9], lim,
                                                what="move from home",
                                                z_floor=move_floor(P, lim.z_min))]
    return out


def limits_of(traj: ExcitingTrajectory) -> ExcitingLimits:
    """The limits stored with a trajectory (its file's ``limits``), else the defaults."""
    d = traj.meta.get("limits")
    if not d:
        return ExcitingLimits()
    try:
        return ExcitingLimits(**d)
    except TypeError as exc:
        raise TrajectoryError(f"exciting limits: {exc}") from None


# ------------------------------------------------------------------------------ files
def default_path() -> Path:
    """The packaged config/exciting.yaml."""
    return config_path("rrr_trajectory", "exciting.yaml", must_exist=False)


def load_exciting(path: str | Path | None = None) -> ExcitingTrajectory:
    """The series of an exciting.yaml (default: the packaged one); a bad file raises
    TrajectoryError naming the file and the key."""
    path = Path(path) if path else default_path()
    doc = read_yaml(path, "exciting trajectory", TrajectoryError)
    if not isinstance(doc, dict):
        raise TrajectoryError(f"{path}: top level must be a mapping")
    missing = [k for k in ("q0", "a", "b", "omega") if k not in doc]
    if missing:
        raise TrajectoryError(f"{path}: missing key(s) {', '.join(missing)}")
    try:
        traj = ExcitingTrajectory(doc["q0"], doc["a"], doc["b"], doc["omega"],
                                  meta={k: v for k, v in doc.items()
                                        if k not in ("q0", "a", "b", "omega")})
        if "n_harmonics" in doc and doc["n_harmonics"] != traj.n_harmonics:
            raise TrajectoryError(f"n_harmonics = {doc['n_harmonics']!r} but a, b have "
                                  f"{traj.n_harmonics} columns")
        limits_of(traj)
    except TrajectoryError as exc:
        raise TrajectoryError(f"{path}: {exc}") from None
    if traj.rest_residual() > 1e-9:
        raise TrajectoryError(f"{path}: the series is not at rest at t = 0 (|qd(0)| or "
                              f"|qdd(0)| = {traj.rest_residual():.3g}): sum_j a_ij and "
                              "sum_j j b_ij must be 0 per joint")
    return traj


HEADER = """\
# Exciting trajectory of identification (docs/exciting_trajectory.md, docs/method.md §4.4).
# GENERATED by `rrr-exciting-design --write-packaged` (rrr_trajectory.exciting_design):
# do not edit by hand; re-derive with that command, check with `rrr-exciting-design --check`.
# q_i(t) = q0_i + sum_j [a_ij/(j omega) sin(j omega t) - b_ij/(j omega) cos(j omega t)],
# j = 1..n_harmonics; rows of a, b: joints 1..3 [rad/s]; q0 [rad]; omega [rad/s].
"""


def save_exciting(path: str | Path, traj: ExcitingTrajectory, meta: dict) -> Path:
    """Write the series and ``meta`` (limits, design, achieved figures) as YAML."""
    doc = {"omega": traj.omega, "n_harmonics": traj.n_harmonics,
           "q0": [float(v) for v in traj.q0],
           "a": [[float(v) for v in row] for row in traj.a],
           "b": [[float(v) for v in row] for row in traj.b], **meta}
    path = Path(path)
    path.write_text(HEADER + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None,
                                            width=100))
    return path


# -------------------------------------------------------------------------- optimiser
@dataclass
class DesignResult:
    """What ``optimise`` found: the best trajectory and its figures (``design_figures`` on
    the optimiser's grid, true sign(qd))."""

    traj: ExcitingTrajectory
    objective: float            # log10 rel_std_max + cond_weight · log10 cond
    objective_start: float      # the same for the best start's initial point
    cond: float                 # column-scaled cond(W)
    cond_start: float
    rel_std_max: float          # worst relative deviation of the significant parameters
    rel_std_max_start: float
    starts: list = field(default_factory=list)   # per start: (objective_start, objective,
    seconds: float = 0.0                          #   feasible)


WORKSPACE_MARGIN = 0.005
"""[m] the optimiser keeps the workspace limits this much tighter on its grid (like
grid_margin for the others), so that the 1 kHz check passes between grid points."""


def _design_grid(n_grid: int, period: float) -> np.ndarray:
    return np.arange(n_grid) * (period / n_grid)


class _Problem:
    """Objective and constraints of one design, evaluated together and cached per x;
    forward-difference Jacobians of all of them from one sweep."""

    def __init__(self, N, lim: ExcitingLimits, n_grid, q_home, t_move, smoothing,
                 grid_margin, fraction, load, cond_weight):
        self.N, self.lim = N, lim
        self.t = _design_grid(n_grid, 2.0 * math.pi / OMEGA)
        self.q_home = np.asarray(q_home, dtype=float)
        self.q0_1 = float(self.q_home[0])
        self.t_move = t_move
        self.tm = np.linspace(0.0, t_move, 41)
        self.smoothing = smoothing
        self.s = grid_margin
        self.params = np.array(list(nominal_params(lim.loads).values()))  # (L, m)
        self.kin = default_kinematics()
        p_ref, self.sigma_tau = criterion_reference(lim, fraction, load)
        self.mask = significant(p_ref)
        self.p_abs = np.abs(p_ref[self.mask])
        self.cond_weight = cond_weight
        self._cache: dict = {}
        self._jac: dict = {}

    def traj(self, x):
        return series_from_free(x, self.N, self.q0_1)

    def evaluate(self, x) -> tuple[float, np.ndarray]:
        key = x.tobytes()
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        tr = self.traj(x)
        Q, QD, QDD = tr.sample(self.t)
        W = stack(Q, QD, QDD, self.smoothing)
        rel = parameter_deviations(W, self.sigma_tau)[self.mask] / self.p_abs
        c = scaled_cond(W)
        if not (np.all(np.isfinite(rel)) and math.isfinite(c)):
            f = 1e3
        else:
            f = (math.log10(float(np.sum(rel ** REL_PNORM)) ** (1.0 / REL_PNORM))
                 + self.cond_weight * math.log10(c))
        lim, s = self.lim, self.s
        g = [1.0 - (QD / (s * np.array(lim.qd_max))) ** 2,
             1.0 - (QDD / (s * np.array(lim.qdd_max))) ** 2]
        tau = W.reshape(-1, 3, W.shape[1]) @ self.params.T        # (n, 3, L)
        cap = s * lim.tau_margin * np.array(lim.tau_max)[None, :, None]
        g.append(1.0 - (tau / cap) ** 2)
        P = self.kin.forward(Q)
        ws = WORKSPACE_MARGIN
        g.append((P[:, 2] - lim.z_min - ws) / 0.1)
        r = np.hypot(P[:, 0], P[:, 1])
        g.append(np.maximum(r - lim.r_column - ws, P[:, 2] - lim.z_column_top) / 0.1)
        # the move from home to q(0): workspace, speed and acceleration
        X = JointMove(self.q_home, tr.start(), self.t_move).evaluate(self.tm)
        Pm = self.kin.forward(X[:, :3])
        g.append((Pm[:, 2] - move_floor(Pm, lim.z_min)) / 0.1)
        g.append(1.0 - (X[:, 3:6] / (s * np.array(lim.qd_max))) ** 2)
        g.append(1.0 - (X[:, 6:9] / (s * np.array(lim.qdd_max))) ** 2)
        out = (f, np.concatenate([np.ravel(v) for v in g]))
        if len(self._cache) > 256:
            self._cache.clear()
        self._cache[key] = out
        return out

    def jacobians(self, x):
        key = x.tobytes()
        hit = self._jac.get(key)
        if hit is not None:
            return hit
        f0, g0 = self.evaluate(x)
        df = np.empty(x.size)
        dg = np.empty((g0.size, x.size))
        for i in range(x.size):
            h = 1e-6 * max(1.0, abs(x[i]))
            xi = x.copy()
            xi[i] += h
            fi, gi = self.evaluate(xi)
            df[i] = (fi - f0) / h
            dg[:, i] = (gi - g0) / h
        if len(self._jac) > 16:
            self._jac.clear()
        self._jac[key] = (df, dg)
        return df, dg


def _random_start(rng, N, lim: ExcitingLimits, q_home) -> np.ndarray:
    """A start: mean posture arm roughly horizontal, small random coefficients (a few
    tenths of the speed limits, decaying with the harmonic number)."""
    m = 3 * (N - 1)
    q0 = [rng.uniform(-0.6, 0.6), rng.uniform(-1.5, 1.5)]
    decay = 1.0 / np.arange(2, N + 1)
    qd = np.array(lim.qd_max)[:, None]
    a = 0.3 * qd * decay * rng.uniform(-1, 1, (3, N - 1))
    b = 0.3 * qd * decay / np.arange(2, N + 1) * rng.uniform(-1, 1, (3, N - 1))
    x = np.concatenate([q0, a.ravel(), b.ravel()])
    assert x.size == 2 + 2 * m
    return x


def optimise(n_harmonics: int = 6, *, seed: int = 0, n_starts: int = 4, maxiter: int = 80,
             n_grid: int = 250, limits: ExcitingLimits | None = None, q_home=None,
             t_move: float = 4.0, coulomb_smoothing: float = 0.05, grid_margin: float = 0.97,
             unmodelled_fraction: float = UNMODELLED_FRACTION, load: str = CRITERION_LOAD,
             cond_weight: float = COND_WEIGHT, progress=None) -> DesignResult:
    """Coefficients a, b and q0 (q0_1 = home's q1: joint 1 does not change the
    dynamics) minimising log10 of the worst relative deviation of the significant base
    parameters of ``load`` (``relative_deviations``, an unmodelled torque of RMS
    ``unmodelled_fraction`` · tau_max per joint; the optimiser uses its REL_PNORM-norm)
    plus ``cond_weight`` · log10 of the column-scaled condition number of W over
    ``n_grid`` samples of one period, under the limits (on the grid, tightened by
    ``grid_margin`` so that the 1 kHz check passes between grid points) and the move from
    ``q_home`` (default robot.yaml's home) in ``t_move`` seconds. ``n_starts`` random
    starts from ``numpy.random.default_rng(seed)``, each SLSQP for at most ``maxiter``
    iterations; the best feasible end wins (else the least infeasible). ``progress``: a
    callable taking one line of text (e.g. print to stderr)."""
    if n_harmonics < 2:
        raise TrajectoryError(f"exciting: n_harmonics must be >= 2, got {n_harmonics}")
    if load not in LOADS:
        raise TrajectoryError(f"exciting: load must be one of {LOADS}, got {load!r}")
    if isinstance(unmodelled_fraction, bool) or not isinstance(unmodelled_fraction, (int, float)) \
            or not unmodelled_fraction > 0:
        raise TrajectoryError(f"exciting: unmodelled_fraction must be a number > 0, got "
                              f"{unmodelled_fraction!r}")
    lim = limits or ExcitingLimits()
    q_home = load_description().home if q_home is None else np.asarray(q_home, dtype=float)
    say = progress or (lambda s: None)
    t0 = time.monotonic()
    prob = _Problem(n_harmonics, lim, n_grid, q_home, t_move, coulomb_smoothing, grid_margin,
                    unmodelled_fraction, load, cond_weight)
    rng = np.random.default_rng(seed)
    m = 3 * (n_harmonics - 1)
    qd = np.repeat(np.array(lim.qd_max), n_harmonics - 1)
    bounds = ([(-math.pi, math.pi), (-math.pi, math.pi)]
              + [(-v, v) for v in qd] + [(-v, v) for v in qd])
    assert len(bounds) == 2 + 2 * m
    cons = {"type": "ineq", "fun": lambda x: prob.evaluate(x)[1],
            "jac": lambda x: prob.jacobians(x)[1]}
    figures = lambda x: design_figures(prob.traj(x), n_grid, lim, unmodelled_fraction,  # noqa: E731
                                       load, cond_weight)
    best = None
    starts = []
    for s in range(n_starts):
        x0 = _random_start(rng, n_harmonics, lim, q_home)
        f0 = figures(x0)
        res = scipy.optimize.minimize(
            lambda x: prob.evaluate(x)[0], x0, jac=lambda x: prob.jacobians(x)[0],
            method="SLSQP", bounds=bounds, constraints=[cons],
            options={"maxiter": maxiter, "ftol": 1e-7})
        x = res.x
        viol = float(max(0.0, -prob.evaluate(x)[1].min()))
        f1 = figures(x)
        feasible = viol <= 1e-6
        starts.append((f0["objective"], f1["objective"], feasible))
        say(f"start {s + 1}/{n_starts}: objective {f0['objective']:.4g} -> "
            f"{f1['objective']:.4g} (worst relative deviation {f0['rel_std_max']:.3g} -> "
            f"{f1['rel_std_max']:.3g} {f1['rel_std_worst']}, cond {f0['cond']:.4g} -> "
            f"{f1['cond']:.4g}; {res.nit} iterations, "
            f"{'feasible' if feasible else f'infeasible by {viol:.3g}'}; "
            f"{time.monotonic() - t0:.0f} s)")
        rank = (not feasible, viol if not feasible else f1["objective"])
        if best is None or rank < best[0]:
            best = (rank, x, f1, f0)
    _, x, f1, f0 = best
    traj = prob.traj(x)
    return DesignResult(traj, f1["objective"], f0["objective"], f1["cond"], f0["cond"],
                        f1["rel_std_max"], f0["rel_std_max"], starts,
                        time.monotonic() - t0)
