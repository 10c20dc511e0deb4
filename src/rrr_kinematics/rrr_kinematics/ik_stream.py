"""Per-sample IK of a tip-reference stream that continues a joint reference (ROS-free).

ik_node's core. A trial's joint reference is a joint-space segment (published as joint
angles) followed by tip-space samples (published as tip positions, turned into joint
angles here). The IK of the first tip-space sample must continue the joint segment:
same branch, and q1, q2, q3 on the same 2π multiples (the joints have unlimited range,
so q_start may be any number of turns from (-π, π]). ``SeededIK.start(seed)`` begins a
segment from the joint reference of the sample before it (``seed``, the last joint-space
/q_r):

- branch: ``elbow``/``waist`` "auto" take it from the seed, elbow = sign(sin q3) ("down"
  for sin q3 >= 0), waist = sign(rho) ("front" for rho >= 0), rho = a2 cos q2 + a3
  cos(q2 + q3); or fixed names;
- q1: ``IKSolver`` with q1_ref = seed q1 (its nearest 2π multiple), then continuous;
- q2, q3: IKSolver gives q2 continuous from (-π, π] and q3 in (-π, π]; the whole turns
  between the first sample and the seed are added to every sample of the segment.

This is exactly what ``rrr_trajectory.Plan.joint_reference`` does (IK from q_start with
q1_ref = q_start[0], q2/q3 turns of q_start), so the stream reproduces the plan's joint
reference. Without a seed (``start(None)``) q1 and q2 start in (-π, π].

``solve(x9, k)`` raises the IKSolver's ``KinematicsError`` (naming sample k) for a sample
it cannot handle and keeps its state, so the next sample continues from the last good one.

Which messages belong to the stream (issue #8), checked before anything else happens with
a message (the node's segment, seed and IK state stay untouched by a rejected one):

- ``check_p_r(data, fields)``: a /p_r row ``[k, p, pd, pdd, ik]`` is well-formed (size,
  k a sample index, every value finite, ik 0 or 1), else ``SampleError`` with a stable
  ``reason`` (``size``, ``index``, ``nan``, ``flag``) and the text naming the field;
  ``check_q_r(data, size)`` likewise for a seed /q_r.
- which samples continue the stream: ``rrr_common.samples.SampleWindow`` (in order, not
  far ahead, a resync for a genuine jump, the unconfirmed run kept; trajectory_node uses it
  for /clock too).
"""
from __future__ import annotations

import math

from rrr_common.samples import SampleError, sample_index

from .errors import InputError
from .kinematics import ELBOWS, WAISTS, IKSolver, Kinematics, Margins, default_kinematics

TWO_PI = 2.0 * math.pi
AUTO = "auto"


class SeededIK:
    """Segments of per-sample IK, each continuing a seed joint reference (module doc)."""

    def __init__(self, elbow: str = AUTO, waist: str = AUTO, margins: Margins | None = None,
                 kinematics: Kinematics | None = None):
        if elbow not in (AUTO, *ELBOWS):
            raise InputError(f"elbow must be one of {(AUTO, *ELBOWS)}, got {elbow!r}")
        if waist not in (AUTO, *WAISTS):
            raise InputError(f"waist must be one of {(AUTO, *WAISTS)}, got {waist!r}")
        self.kin = default_kinematics() if kinematics is None else kinematics
        self.elbow_param, self.waist_param = elbow, waist
        self.margins = margins if margins is not None else Margins()
        self._solvers: dict = {}
        self.solver: IKSolver | None = None
        self.seed = None          # (q1, q2, q3) of the segment's seed, or None
        self.branch = None        # (elbow, waist) of the current segment
        self.jump = None          # max |q - seed| of the segment's first solved sample [rad]
        self.first = False        # the last solve() was the segment's first solved sample
        self._d2 = self._d3 = 0.0
        self._first = True
        # fail early on bad margins (IKSolver checks them)
        self._get_solver(ELBOWS[0] if elbow == AUTO else elbow,
                         WAISTS[0] if waist == AUTO else waist)

    def _get_solver(self, elbow: str, waist: str) -> IKSolver:
        s = self._solvers.get((elbow, waist))
        if s is None:
            s = self._solvers[(elbow, waist)] = IKSolver(elbow, waist, self.margins,
                                                         kinematics=self.kin)
        return s

    def branch_of(self, q) -> tuple[str, str]:
        """(elbow, waist) of a joint configuration (the "auto" rule of the module doc)."""
        q2, q3 = float(q[1]), float(q[2])
        rho = self.kin.a2 * math.cos(q2) + self.kin.a3 * math.cos(q2 + q3)
        return ("down" if math.sin(q3) >= 0.0 else "up", "front" if rho >= 0.0 else "back")

    @property
    def active(self) -> bool:
        """A segment has been started."""
        return self.solver is not None

    def start(self, seed=None) -> None:
        """Begin a segment that continues joint reference ``seed`` (q first: 3 or 9 values),
        or without one (None)."""
        if seed is not None:
            seed = tuple(float(v) for v in list(seed)[:3])
            if len(seed) != 3 or not all(math.isfinite(v) for v in seed):
                raise InputError(f"seed must start with 3 finite joint angles, got {seed!r}")
            auto_e, auto_w = self.branch_of(seed)
        else:
            auto_e, auto_w = ELBOWS[0], WAISTS[0]
        elbow = auto_e if self.elbow_param == AUTO else self.elbow_param
        waist = auto_w if self.waist_param == AUTO else self.waist_param
        self.branch = (elbow, waist)
        self.solver = self._get_solver(elbow, waist)
        self.solver.reset(None if seed is None else seed[0])
        self.seed = seed
        self._d2 = self._d3 = 0.0
        self._first = True
        self.first = False
        self.jump = None

    def solve(self, x9, k: int | None = None) -> list:
        """[p, pd, pdd] -> [q, qd, qdd] (list of 9 floats) of sample k of the segment."""
        if self.solver is None:
            self.start(None)
        v = self.solver.solve_list(x9, k)
        if self._first:
            self._first = False
            self.first = True
            s = self.seed
            if s is not None:
                self._d2 = TWO_PI * round((s[1] - v[1]) / TWO_PI)
                self._d3 = TWO_PI * round((s[2] - v[2]) / TWO_PI)
                v[1] += self._d2
                v[2] += self._d3
                self.jump = max(abs(v[0] - s[0]), abs(v[1] - s[1]), abs(v[2] - s[2]))
            return v
        self.first = False
        v[1] += self._d2
        v[2] += self._d3
        return v


# --- which messages belong to the stream (issue #8) ---------------------------------------
P_R_FIELDS = ("k", "x", "y", "z", "xd", "yd", "zd", "xdd", "ydd", "zdd", "ik")
"""Layout of a /p_r row (rrr_common.topics.P_R): k, tip p, pd, pdd, ik flag."""

def _first_non_finite(data) -> int | None:
    for i, v in enumerate(data):
        if not math.isfinite(v):
            return i
    return None


def _describe(v: float) -> str:
    return "NaN" if v != v else "infinite"


def check_p_r(data, fields=P_R_FIELDS) -> tuple[int, int]:
    """(k, ik flag) of a well-formed /p_r row, else ``SampleError`` (module doc).

    Checked in this order, the first failure names the field: size, k (data[0]) a sample
    index, every value finite, ik (the last field) 0 or 1."""
    size = len(fields)
    k = sample_index(data[0]) if len(data) else None
    if len(data) != size:
        raise SampleError("size", k, f"data has {len(data)} values, expected {size} = "
                          f"[{', '.join(fields)}]")
    if k is None:
        raise SampleError("index", None, f"data[0] (k) = {data[0]!r} is not a sample index "
                          "(an integer >= 0)")
    i = _first_non_finite(data)
    if i is not None:
        raise SampleError("nan", k, f"data[{i}] ({fields[i]}) is {_describe(data[i])}")
    flag = data[size - 1]
    if flag not in (0.0, 1.0):
        raise SampleError("flag", k, f"data[{size - 1}] ({fields[-1]}) = {flag!r} is not 0 "
                          "or 1")
    return k, int(flag)


def check_q_r(data, size: int = 10) -> int:
    """k of a well-formed /q_r row ``[k, q, qd, qdd]`` (size values, k a sample index,
    all finite), else ``SampleError``."""
    k = sample_index(data[0]) if len(data) else None
    if len(data) != size:
        raise SampleError("size", k, f"data has {len(data)} values, expected {size}")
    if k is None:
        raise SampleError("index", None, f"data[0] (k) = {data[0]!r} is not a sample index")
    i = _first_non_finite(data)
    if i is not None:
        raise SampleError("nan", k, f"data[{i}] is {_describe(data[i])}")
    return k
