"""The 1 kHz reference stream of a trial: what trajectory_node publishes (ROS-free).

A trial of ``n`` samples starts at sample ``k0`` (docs/architecture.md); sample k has trial
time t = (k − k0)·Ts. For every sample the stream has a /p_r row

    [k, p(3), pd(3), pdd(3), ik]        (11 values, ``Plan.tip``)

with ``ik`` = 0 exactly for the joint-space start-up samples (t < ``plan.t_joint``: the
tip reference is held and the IK is not used near the singular home pose) and 1 after;
for the ik = 0 samples (the first ``n_joint`` of the trial) also a /q_r row

    [k, q(3), qd(3), qdd(3)]            (10 values, ``Plan.joint_reference``)

which trajectory_node publishes itself; ik_node turns the ik = 1 rows into /q_r.

``n``: the plan's sample count, ``plan_samples(plan)`` = ceil(duration/Ts) + 1 (samples
0 … K with K·Ts the first at or after the end, as ``Plan.times``), or 0 meaning exactly
that. Any other n is a ``TrajectoryError``: a trial is the whole plan, so that the runner,
the controller and ILC all agree on its length.

The rows are computed once, vectorised; ``with_k0`` re-indexes them for another trial
(only the k column changes), so a new trial costs one array copy.

Which /clock (pacing) and /trial messages trajectory_node takes (issue #8), checked before
they change anything:

- ``pace_sample(sec, nanosec)``: the sample index of a pacing stamp (/clock, or the
  /joint_states header in real time), or ``SampleError`` ``stamp`` (negative, nanosec
  not below 1e9, off the 1 ms grid: the integer stamp's equivalent of a NaN);
  ``pace_window()`` is the ``SampleWindow`` the node runs the indices through (in order,
  duplicates and far jumps rejected unless ``CONFIRM`` consecutive samples confirm one);
- ``parse_trial(data)``: ``Trial`` of a /trial message, or ``SampleError`` (``size``,
  ``nan``, ``index``: k0 and n integers >= 0);
- ``k0_refusal(...)``: why a well-formed trial cannot start at k0 given the plant's
  current sample (late, overlapping what was published, or from the far future).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from rrr_common.protocol import Ts
from rrr_common.samples import SampleError, SampleWindow

from .errors import TrajectoryError

P_ROW = 11   # [k, x, y, z, xd, yd, zd, xdd, ydd, zdd, ik]
Q_ROW = 10   # [k, q1, q2, q3, qd1, qd2, qd3, qdd1, qdd2, qdd3]


def plan_samples(plan) -> int:
    """Number of 1 kHz samples of a plan: ceil(duration / Ts) + 1 (= len(plan.times()))."""
    return int(math.ceil(plan.duration / Ts - 1e-9)) + 1


def accepted_n(plan, n) -> int:
    """The n a trial of ``plan`` runs: ``n`` if it equals the plan's sample count, the
    count if ``n`` is 0; else a TrajectoryError saying which n would be accepted."""
    total = plan_samples(plan)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise TrajectoryError(f"n = {n!r} must be an integer >= 0 (0 = the plan's length)",
                              condition="n")
    if n == 0:
        return total
    if n != total:
        raise TrajectoryError(
            f"n = {n} does not match the plan's {total} samples ({plan.name}, duration "
            f"{plan.duration:.6g} s); send n = {total} or n = 0 (the plan's length)",
            condition="n")
    return int(n)


@dataclass(frozen=True)
class ReferenceStream:
    """The rows of one trial (see the module docstring)."""

    k0: int
    p_rows: np.ndarray   # (n, 11) /p_r rows, k = k0 … k0+n−1
    q_rows: np.ndarray   # (n_joint, 10) /q_r rows of the ik = 0 samples, k = k0 … k0+n_joint−1
    duration: float      # the plan's duration [s]; the last sample is at (n − 1)·Ts >= it
    t_joint: float       # end of the joint-space segment [s]

    @property
    def n(self) -> int:
        return self.p_rows.shape[0]

    @property
    def n_joint(self) -> int:
        """Samples with ik = 0 (the first ones of the trial)."""
        return self.q_rows.shape[0]

    @property
    def k_end(self) -> int:
        """The last sample of the trial, k0 + n − 1."""
        return self.k0 + self.n - 1

    def with_k0(self, k0: int) -> "ReferenceStream":
        """The same rows for a trial starting at sample k0."""
        k0 = int(k0)
        p, q = self.p_rows.copy(), self.q_rows.copy()
        p[:, 0] = k0 + np.arange(p.shape[0])
        q[:, 0] = k0 + np.arange(q.shape[0])
        return ReferenceStream(k0, p, q, self.duration, self.t_joint)


def reference_stream(plan, k0: int = 0, n: int = 0) -> ReferenceStream:
    """The /p_r and /q_r rows of a trial of ``plan`` from sample ``k0`` (``n``: see
    ``accepted_n``). The plan should be validated (``make_plan`` does it); the joint rows
    need no IK."""
    if isinstance(k0, bool) or not isinstance(k0, (int, np.integer)) or k0 < 0:
        raise TrajectoryError(f"k0 = {k0!r} must be an integer >= 0", condition="k0")
    n = accepted_n(plan, n)
    t = np.arange(n) * Ts          # the same times as plan.times()
    ik = t >= plan.t_joint         # Plan.tip / joint_reference switch at exactly this test
    n_joint = int(np.count_nonzero(~ik))
    if n_joint and ik[:n_joint].any():  # cannot happen: t ascending
        raise TrajectoryError("joint-space samples are not the first ones of the trial")
    p = np.empty((n, P_ROW))
    p[:, 0] = k0 + np.arange(n)
    p[:, 1:10] = plan.tip(t)
    p[:, 10] = ik
    q = np.empty((n_joint, Q_ROW))
    q[:, 0] = k0 + np.arange(n_joint)
    if n_joint:
        q[:, 1:] = plan.joint_reference(t[:n_joint])
    return ReferenceStream(int(k0), p, q, float(plan.duration), float(plan.t_joint))


# --- pacing and /trial messages (issue #8) -----------------------------------------------
PACE_WINDOW = 1000
"""[samples] the pacing stream may advance this far between two messages the node takes
(a busy or descheduled node's reader keeps only the newest /clock samples); a bigger jump
must be confirmed by ``CONFIRM`` consecutive samples (after a stall the newest ones are)."""
CONFIRM = 3
TRIAL_FIELDS = ("trial_id", "k0", "n", "feedback")


def pace_sample(sec: int, nanosec: int, topic: str = "/clock") -> int:
    """Sample index k of a pacing stamp (sec, nanosec) = (k // 1000, (k % 1000)·1 ms), or
    ``SampleError`` (reason ``stamp``)."""
    if sec < 0 or not 0 <= nanosec < 1_000_000_000 or nanosec % 1_000_000:
        raise SampleError("stamp", None, f"{topic}: stamp {sec}.{nanosec:09d} s is not a "
                          "sample time (sec >= 0, nanosec < 1e9, on the Ts = 1 ms grid)")
    return sec * 1000 + nanosec // 1_000_000


def pace_window(topic: str = "/clock") -> SampleWindow:
    """The ``SampleWindow`` of a pacing stream: the first sample anchors it (a plant may
    be anywhere when the node starts), ``PACE_WINDOW``, ``CONFIRM``."""
    return SampleWindow(PACE_WINDOW, CONFIRM, anchor_first=True, field=f"{topic} k")


class Trial(NamedTuple):
    trial_id: object   # int if integral (else the float, as sent)
    k0: int
    n: int
    feedback: object


def parse_trial(data, topic: str = "/trial") -> Trial:
    """The ``Trial`` of a /trial message ``[trial_id, k0, n, feedback]``, or ``SampleError``
    (``size``, ``nan``, ``index``) naming the field."""
    size = len(TRIAL_FIELDS)
    if len(data) != size:
        raise SampleError("size", None, f"{topic}: data has {len(data)} values, expected "
                          f"{size} = [{', '.join(TRIAL_FIELDS)}]")
    vals = [float(v) for v in data]
    for i, v in enumerate(vals):
        if not math.isfinite(v):
            raise SampleError("nan", None, f"{topic}: data[{i}] ({TRIAL_FIELDS[i]}) = {v!r} "
                              "is not finite")
    tid, k0, n, fb = vals
    for name, v in (("k0", k0), ("n", n)):
        if v < 0 or v != int(v) or v >= 9.0e15:
            raise SampleError("index", None, f"{topic}: {name} = {v!r} is not an integer "
                              ">= 0")
    return Trial(int(tid) if tid == int(tid) else tid, int(k0), int(n),
                 int(fb) if fb == int(fb) else fb)


def k0_refusal(k0: int, k_now: int, k_published: int, max_ahead: int,
               pace: str = "/clock") -> tuple[str, str] | None:
    """(condition, reason) why a trial cannot start at ``k0`` when the plant's current
    sample is ``k_now`` and samples up to ``k_published`` are already out, or None:
    ``late`` (k0 <= k_now), ``overlap`` (k0 <= k_published), ``future`` (more than
    ``max_ahead`` samples ahead: not a trial of this plant's time line)."""
    if k0 <= k_now:
        return "late", (f"k0 = {k0} is not after the plant's current sample {k_now} "
                        f"({pace}): the trial would start late")
    if k0 <= k_published:
        return "overlap", (f"k0 = {k0} overlaps samples already published (up to "
                           f"{k_published})")
    if k0 - k_now > max_ahead:
        return "future", (f"k0 = {k0} is {k0 - k_now} samples ahead of the plant's current "
                          f"sample {k_now} ({pace}), more than k0_max_ahead = {max_ahead}: "
                          "a k0 from the far future")
    return None
