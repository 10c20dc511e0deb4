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
"""
from __future__ import annotations

import math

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
