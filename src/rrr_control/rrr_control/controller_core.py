"""Controller-node logic without ROS (docs/architecture.md, "A trial, sample by sample").

The node (controller_node.py) only validates messages and publishes; everything that
decides what happens in sample k is here, unit-tested without DDS:

- :class:`RefBuffer`: the joint references q_r[k] (9 values) by sample index, in a
  preallocated ring (references arrive ahead of the plant; no per-sample allocation).
- torque ownership: :class:`rrr_common.protocol.Schedule` (the protocol's one home).
- :func:`parse_feedforward`: a whole-trial feedforward (N, 3) with its first sample k0
  (/u_ilc, an acceleration; /tau_ff, a torque: the same layout; :func:`parse_u_ilc`).
- :class:`ControllerCore`: per /joint_states sample, decide (not owner / refuse / wait
  for the reference / answer) and compute tau with :class:`ComputedTorque` (feedback 0
  PD, 1 H-inf) or :class:`rrr_control.torque_pd.TorquePD` (feedback 2, torque_pd: the
  identification law, docs/method.md §5.5).

Decisions (documented here once, the node's docstring points here):

- Ownership. Sample k is driven only if the schedule names the controller (owner 2) for
  k. Gaining ownership (or reaching the k0 of a new trial while owning) starts a
  *segment*: the encoder offset of the latest /homing/state (phase ``done``, finite) is
  latched for the segment (q = encoder + offset), the Kalman filter restarts at the
  measured angle, the feedback state is zeroed, the feedback law (trial's field, else the
  node default) and u_ilc are chosen. Without a valid offset the sample is refused:
  nothing is published, the error names the sample and the homing state; the next owned
  sample tries again. A /homing/state that changes during a segment does not change the
  latched offset (logged): the encoders keep their calibration.
- Reference. q_r[k] from the buffer. Not there yet: wait (the sample is *pending*;
  lock-step: the plant waits too) until it arrives, bounded by ``reference_timeout``
  wall seconds (default 2 s: above every upstream wait, ik_node's ``seed_timeout`` and
  match_timeout, and below the plant's lock-step ``command_timeout``). The wait is
  timed from the first sample that waited: if the plant moves on meanwhile (its own
  timeout; real time: every tick) the newer sample waits on the same clock, so a stalled
  reference stream always ends in the timeout. A reference known to be lost (its /q_r
  message was rejected, or a reference ``REORDER_MARGIN`` or more samples later has
  arrived: references are published in order) is *not* replaced by another one: the
  sample keeps waiting (a warning names the cause at once, counted ``ref_missing``), and
  the timeout's fault names it. Substituting a neighbouring reference would hide a
  broken input behind a plausible-looking trial (issue #8: a late input makes the loop
  wait, bounded, then abort clearly; never a silent substitute).
- Reference timeout: a *fault*. The pending sample and the rest of the segment are
  answered with the last reference position held at rest (qd = qdd = 0, no u_ilc: a
  safe torque; "held"), an error names the sample and the cause, and :attr:`fault` is
  set (see "Faults"): the trial runner aborts the trial.
  After the trial's last sample (k0 + n - 1) the final reference position is held at
  rest; before its k0 (ownership given early) the angle where ownership began is held.
- u_ilc[k - k0] is applied (an acceleration, added to q̈_r + w, docs/method.md §5.1) only inside
  the trial and only if the /u_ilc message's k0 and length match the trial; otherwise
  zero, logged once per trial. The same for tau_ff[k - k0] (a torque, /tau_ff) in a
  torque_pd trial: a mismatched or missing /tau_ff gives zero feedforward and an error
  event (key ``tau_ff``). Each law takes only its own feedforward: u_ilc is ignored in a
  torque_pd trial, tau_ff in the others (the unit would not fit). In a torque_pd trial
  /controller/state's v is q̈_r (the Kalman input, rrr_control.torque_pd) and u_ilc 0.
- Bad or foreign /joint_states messages never reach the core: the node's sample gate
  (``rrr_common.samples.SampleGate``) rejects and counts them first (NaN, wrong size, a k
  off the grid, behind the stream or beyond its window). A rejected sample gets no
  answer at all (no /tau, no /e): publishing the previous torque for it would be a
  silent substitute; a plant that really sends garbage times out (its
  ``command_timeout``, zero torque, counted and logged by the plant) and steps on, and
  the controller sees the next sample as a gap (counted ``gaps``).
- Duplicates (the plant republishes sample 0 until a first command arrives) are answered
  with the same command; older samples are ignored (``stale``); if the plant moves on
  while a sample is pending (its command timed out), the pending sample is abandoned
  (counted, error) and the wait goes on with the new one (above).

Faults (:attr:`ControllerCore.fault`, the node's /controller/status ``fault``): the
latest fault of the current trial, a dict ``{"kind": "ref_timeout", "k": <sample>,
"trial_id": <id of the trial being driven, or None>, "text": <the error line>}``;
``n["faults"]`` counts every fault. :attr:`fault_new` is set when one is raised (the
node publishes its status at once and clears it). The fault stays until the controller
starts driving another trial (a segment of another trial id), so every later status of
that trial carries it.
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass

import numpy as np
from rrr_common.protocol import (FEEDBACK_NAMES, FEEDBACK_TORQUE_PD, OWNER_CONTROLLER,
                                 OWNER_NAMES, ProtocolError, Schedule)

from .computed_torque import FRICTION_SPEEDS, ComputedTorque
from .homing import PHASES, PHASE_INDEX
from .torque_pd import TorquePD

DONE = PHASE_INDEX["done"]

REORDER_MARGIN = 20
"""A missing q_r[k] counts as lost once a reference this many samples later has arrived
(then a warning names it; the sample still waits, module docstring "Reference")."""
REFERENCE_TIMEOUT = 2.0
"""Default wall seconds a sample waits for its reference before the ref_timeout fault."""

# results of ControllerCore.measurement / reference_arrived / ... (what the node publishes)
NOT_OWNER = 0   # nothing
ANSWER = 1      # /tau, /e, /controller/state of this sample (core.tau, core.e, ...)
WAIT = 2        # nothing yet: the reference is pending
REFUSED = 3     # nothing: owned, but no valid homing offset
REPEAT = 4      # the same messages as for the last sample again (duplicate k)
STALE = 5       # nothing: older than the last sample
NOTHING = 7     # nothing to publish (a reference arrived that nobody waited for)

COUNTERS = ("samples", "refs", "saturated", "waits", "ref_missing", "ref_timeouts", "refused",
            "stale", "abandoned", "gaps", "late_schedule", "segments", "faults")


class ControllerError(ValueError):
    """Bad input to the controller core; the message names what and where."""


# --------------------------------------------------------------------------- references
class RefBuffer:
    """References by sample index in a ring of ``capacity`` rows (width values each).

    Row of sample k lives in slot k % capacity, tagged with k. A slot may be reused once
    its sample is older than ``k_floor`` (the current plant sample, :meth:`advance`); a
    reference that would overwrite a still-unused one is refused (more than capacity
    samples ahead). ``k_max`` is the largest sample index received.
    """

    def __init__(self, capacity: int = 1 << 15, width: int = 9):
        if capacity < 2:
            raise ControllerError(f"RefBuffer capacity must be >= 2, got {capacity}")
        self.capacity = int(capacity)
        self.rows = np.zeros((self.capacity, width))
        self._tag = [-1] * self.capacity
        self.k_max = -1
        self.k_floor = 0

    def put(self, k: int, values) -> bool:
        """Store q_r[k]; False if k is older than k_floor (useless, ignored)."""
        if k < self.k_floor:
            return False
        s = k % self.capacity
        t = self._tag[s]
        if t != k and t >= self.k_floor:
            raise ControllerError(f"reference for sample {k} is {self.capacity} or more samples "
                                  f"ahead of the unused reference of sample {t}; refused")
        self.rows[s] = values
        self._tag[s] = k
        if k > self.k_max:
            self.k_max = k
        return True

    def get(self, k: int):
        """The row (a view) of q_r[k], or None."""
        s = k % self.capacity
        return self.rows[s] if self._tag[s] == k else None

    def advance(self, k: int) -> None:
        """Samples before k are past: their slots may be reused."""
        if k > self.k_floor:
            self.k_floor = k

    def clear(self) -> None:
        self._tag = [-1] * self.capacity
        self.k_max = -1


# --------------------------------------------------------------------------- trial, ILC
UNKNOWN_END = 1 << 62  # Trial.last while n is not known yet


@dataclass(frozen=True)
class Trial:
    """A /trial. ``n`` = 0: "the whole plan" (the runner lets trajectory_node decide);
    the length then comes from trajectory_node's /trial/status ``accepted`` message
    (:meth:`ControllerCore.set_trial_length`), until then the trial has no end."""

    trial_id: int
    k0: int
    n: int
    feedback: int  # 0 PD, 1 H-inf, 2 torque_pd (rrr_common.protocol FEEDBACK_*)

    @property
    def last(self) -> int:
        return self.k0 + self.n - 1 if self.n > 0 else UNKNOWN_END

    def __str__(self) -> str:
        end = str(self.last) if self.n > 0 else "?"
        return (f"trial {self.trial_id} (samples {self.k0}..{end}, "
                f"{FEEDBACK_NAMES[self.feedback]})")


def _index(v: float, what: str, lo: int = 0) -> int:
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v == int(v) and v >= lo):
        raise ControllerError(f"{what} = {v!r} is not an integer >= {lo}")
    return int(v)


def make_trial(trial_id, k0, n, feedback) -> Trial:
    """A validated Trial from the four /trial values (floats from the message)."""
    fb = _index(feedback, "data[3] (feedback)")
    if fb not in FEEDBACK_NAMES:
        raise ControllerError(f"data[3] (feedback) = {feedback!r} is not one of "
                              + ", ".join(f"{i} ({n})" for i, n in FEEDBACK_NAMES.items()))
    return Trial(_index(trial_id, "data[0] (trial_id)"), _index(k0, "data[1] (k0)"),
                 _index(n, "data[2] (n)"), fb)


@dataclass(frozen=True)
class Feedforward:
    """A whole-trial feedforward from sample k0: u_ilc [rad/s²] or tau_ff [N·m]."""

    k0: int
    u: np.ndarray  # (N, 3)

    @property
    def n(self) -> int:
        return self.u.shape[0]


UIlc = Feedforward


_K0_LABEL = re.compile(r"^\s*k0\s*=\s*(\d+)\s*$")


def parse_feedforward(data, dims, what: str = "u_ilc") -> Feedforward:
    """The feedforward ``what`` (u_ilc of a /u_ilc, tau_ff of a /tau_ff message: the same
    layout): ``data`` (3N values, row-major (N, 3)), ``dims`` a list of (label, size,
    stride) of ``layout.dim``: dim[0] label 'k0=<first sample>', size N; dim[1] size 3
    (rrr_common.topics.U_ILC, TAU_FF). Errors name ``what``, the field, sample and joint."""
    try:
        return _parse_feedforward(data, dims)
    except ControllerError as ex:
        raise ControllerError(f"{what}: {ex}") from None


def parse_u_ilc(data, dims) -> Feedforward:
    """The u_ilc of a /u_ilc message (:func:`parse_feedforward`)."""
    return parse_feedforward(data, dims, "u_ilc")


def _parse_feedforward(data, dims) -> Feedforward:
    if len(dims) != 2:
        raise ControllerError(f"layout.dim has {len(dims)} entries, expected 2 "
                              "(dim[0] 'k0=<first sample>' size N, dim[1] 'joint' size 3)")
    label, n, _ = dims[0]
    m = _K0_LABEL.match(label or "")
    if not m:
        raise ControllerError(f"layout.dim[0].label = {label!r}, expected 'k0=<first sample>'")
    if dims[1][1] != 3:
        raise ControllerError(f"layout.dim[1].size = {dims[1][1]}, expected 3 (joints)")
    if n < 1:
        raise ControllerError(f"layout.dim[0].size = {n}, expected N >= 1 samples")
    if len(data) != 3 * n:
        raise ControllerError(f"data has {len(data)} values, expected 3·N = {3 * n} "
                              f"(layout.dim[0].size N = {n})")
    u = np.array(data, dtype=np.float64).reshape(n, 3)
    bad = np.flatnonzero(~np.isfinite(u.ravel()))
    if bad.size:
        i = int(bad[0])
        raise ControllerError(f"data[{i}] (sample k0+{i // 3}, joint {i % 3 + 1}) is "
                              f"{'NaN' if u.ravel()[i] != u.ravel()[i] else 'infinite'}")
    return Feedforward(int(m.group(1)), u)


# ---------------------------------------------------------------------------- the core
class ControllerCore:
    """Per-sample decisions of the controller node (module docstring) around a
    ComputedTorque ``ct``. ``feedbacks`` maps 0 (PD) and 1 (H-inf) to feedback objects
    of ``ct``; ``torque_pd`` (a TorquePD, optional) makes feedback 2 available (a law of
    its own, not an outer loop of ct). ``default_feedback`` is used when no trial says
    otherwise. ``friction_speeds`` maps 0 / 1 to ct's friction_speed while that law is in
    use (computed_torque.FRICTION_SPEEDS; a law not named keeps ct's).

    After ANSWER: ``tau`` (3,), ``e`` (3,), ``q_hat``, ``qd_hat``, ``v``, ``u`` (3,) describe
    the sample ``k_last``. ``events`` collects (level, key, text) for the node to log
    (level "info" | "warn" | "error"; key groups messages for throttling); ``n`` counts.
    """

    def __init__(self, ct: ComputedTorque, feedbacks: dict, default_feedback: int = 0,
                 reference_timeout: float = REFERENCE_TIMEOUT, capacity: int = 1 << 15,
                 torque_pd: TorquePD | None = None, friction_speeds: dict | None = None):
        self.torque_pd = torque_pd
        self.friction_speeds = dict(friction_speeds or {})
        bad = {fb: v for fb, v in self.friction_speeds.items() if v not in FRICTION_SPEEDS}
        if bad:
            raise ControllerError(f"friction speeds {bad}: each one of {list(FRICTION_SPEEDS)}")
        self.available = set(feedbacks) | ({FEEDBACK_TORQUE_PD} if torque_pd else set())
        if default_feedback not in self.available:
            raise ControllerError(f"default feedback {default_feedback} has no controller")
        if not reference_timeout > 0:
            raise ControllerError(f"reference_timeout must be > 0, got {reference_timeout}")
        self.ct = ct
        self.law = ct  # the law of the current segment: ct, or torque_pd (feedback 2)
        self.feedbacks = dict(feedbacks)
        self.default_feedback = int(default_feedback)
        self.reference_timeout = float(reference_timeout)
        self.refs = RefBuffer(capacity)
        self.schedule = Schedule()
        self.trial: Trial | None = None
        self.u_ilc: Feedforward | None = None
        self.tau_ff: Feedforward | None = None
        self.events: list[tuple[str, str, str]] = []
        self.n = {c: 0 for c in COUNTERS}
        # homing calibration
        self.homing_offset = np.full(3, np.nan)
        self.offset_valid = False
        self.homing_desc = "no /homing/state received"
        # per-sample state
        self.k_last = -1
        self._answered = False
        self.owning = False
        self.seg_k0 = -1
        self.seg_trial: Trial | None = None
        self.seg_feedback = self.default_feedback
        self.u_active: Feedforward | None = None  # u_ilc or tau_ff, whichever the law takes
        self.offset = np.zeros(3)
        self.held = False          # reference timeout: holding for the rest of the segment
        self._after_end = False
        self._before_logged = False
        self.pending_k = -1
        self.pending_y = np.zeros(3)
        self.pending_t = 0.0          # wall time the current wait began (module docstring)
        self._wait_since: float | None = None
        self.pending_t_k = -1         # the sample at which the current wait began
        self._lost: dict[int, str] = {}   # sample -> why its /q_r was rejected
        self._lost_min = 1 << 62          # the smallest sample in _lost
        self._lost_noted = -1         # the pending sample whose loss was reported
        self.fault: dict | None = None  # latest fault of the current trial (module docstring)
        self.fault_new = False        # a fault was raised since the node last looked
        self.hold_row = np.zeros(9)   # [q_hold, 0, 0]: held at rest
        self.last_ref = np.zeros(9)   # the reference of the previous answered sample
        self._q = np.zeros(3)
        self.tau = np.zeros(3)
        self.e = np.zeros(3)
        self.q_hat = np.zeros(3)
        self.qd_hat = np.zeros(3)
        self.v = np.zeros(3)
        self.u = np.zeros(3)
        self._zero3 = np.zeros(3)
        self._zero3.flags.writeable = False
        self.ref_used = None          # the 9-vector used for the last answer

    # ---------------------------------------------------------------- slow inputs
    def _event(self, level: str, key: str, text: str) -> None:
        self.events.append((level, key, text))

    def set_homing(self, k: int, phase: int, offsets) -> None:
        """A /homing/state [k, phase, offset1..3]."""
        if phase not in range(len(PHASES)):
            raise ControllerError(f"data[1] (phase) = {phase!r} is not an index of "
                                  f"rrr_control.homing.PHASES (0..{len(PHASES) - 1})")
        phase = int(phase)
        off = np.asarray(offsets, dtype=float)
        valid = phase == DONE and bool(np.all(np.isfinite(off)))
        self.homing_desc = (f"phase {PHASES[phase]} since sample {k}, offset "
                            f"{np.array2string(off, precision=6)}")
        if self.owning and (not valid or not np.array_equal(off, self.offset)):
            self._event("warn", "homing", f"/homing/state changed while the controller owns "
                        f"the arm ({self.homing_desc}); keeping the offset latched at sample "
                        f"{self.seg_k0} for this ownership")
        self.offset_valid = valid
        if valid:
            self.homing_offset = off.copy()

    def add_schedule(self, k_from: int, owner: int) -> None:
        try:
            self.schedule.add(k_from, owner)
        except ProtocolError as ex:
            raise ControllerError(f"schedule {ex}") from None
        # late (Schedule.late): the controller cannot answer a sample it has let pass
        if Schedule.late(k_from, owner, self.k_last, self._answered, OWNER_CONTROLLER,
                         revisits=False):
            self.n["late_schedule"] += 1
            self._event("error", "schedule", f"schedule entry [k_from {k_from}, owner "
                        f"{OWNER_NAMES[owner]}] arrived late, at sample {self.k_last} (a fault: "
                        "the trial must be aborted); applied from the next sample")
        if self.k_last >= 0:
            self.schedule.prune(min(self.k_last, k_from))

    def set_trial(self, trial: Trial) -> None:
        if trial == self.trial:
            return
        self.trial = trial
        self._event("info", "trial", f"{trial} received")
        if self.owning and self.seg_trial is not None and trial.k0 <= self.k_last <= trial.last:
            self._event("warn", "trial", f"{trial} replaces {self.seg_trial} during its samples; "
                        "it takes effect at the next sample")

    def set_trial_length(self, trial_id: int, k0: int, n: int) -> None:
        """trajectory_node accepted trial ``trial_id`` at ``k0`` with ``n`` samples (its
        /trial/status): fixes the length of a /trial that said n = 0."""
        tr = self.trial
        if tr is None or tr.trial_id != trial_id or tr.k0 != k0 or tr.n == n:
            return
        if tr.n != 0:
            self._event("error", "trial", f"{tr}: trajectory_node accepted it with n = {n}; "
                        "keeping the /trial's n")
            return
        new = dataclasses.replace(tr, n=int(n))
        self.trial = new
        self._event("info", "trial", f"{new}: length {n} from /trial/status")
        if self.seg_trial is tr:
            self.seg_trial = new
            if self.u_active is not None and self.u_active.n != new.n:
                self._select_u_ilc(new, late=True)

    def set_u_ilc(self, u: Feedforward) -> None:
        self.u_ilc = u
        # its own key: the node throttles per key, an error of the selection must not be
        # suppressed by this line
        self._event("info", "u_ilc_in", f"u_ilc received: {u.n} samples from k0 = {u.k0}")
        if self.owning and self.seg_trial is not None:
            self._select_u_ilc(self.seg_trial, late=True)

    def set_tau_ff(self, f: Feedforward) -> None:
        """A /tau_ff (the torque_pd law's feedforward, module docstring)."""
        self.tau_ff = f
        self._event("info", "tau_ff_in", f"tau_ff received: {f.n} samples from k0 = {f.k0}")
        if self.owning and self.seg_trial is not None:
            self._select_u_ilc(self.seg_trial, late=True)

    def _select_u_ilc(self, trial: Trial, late: bool = False) -> None:
        """Choose the feedforward of the segment's law for ``trial``: u_ilc for computed
        torque, tau_ff for torque_pd (module docstring)."""
        torque = self.seg_feedback == FEEDBACK_TORQUE_PD
        what, u, unit = ("tau_ff", self.tau_ff, "N·m") if torque else \
            ("u_ilc", self.u_ilc, "rad/s²")
        self.u_active = None
        if u is None:
            # a torque_pd trial without its feedforward is an error: the identification
            # needs it (a PD trial without u_ilc is ordinary)
            self._event("error" if torque else "info", what,
                        f"{trial}: no {what}, applying zero")
        elif u.k0 != trial.k0 or (trial.n and u.n != trial.n):
            self._event("error", what, f"{trial}: {what} (k0 = {u.k0}, {u.n} samples) does not "
                        f"match the trial (k0 = {trial.k0}, n = {trial.n}); applying zero")
        else:
            self.u_active = u
            when = f" from sample {self.k_last + 1} (it arrived during the trial)" if late else ""
            self._event("warn" if late else "info", what,
                        f"{trial}: applying {what} (max |{what}| {np.abs(u.u).max():.4g} "
                        f"{unit}){when}")

    # ----------------------------------------------------------------- references
    def put_reference(self, k: int, row, now: float = 0.0) -> int:
        """A valid /q_r [k, q, qd, qdd]; answers a pending sample if it resolves it."""
        self.refs.put(k, row)
        self.n["refs"] += 1
        pk = self.pending_k
        if pk >= 0:
            if k == pk:
                return self._resolve_pending()
            if k >= pk + REORDER_MARGIN:
                self._note_lost(pk)
        return NOTHING

    def reference_rejected(self, k: int | None, why: str = "") -> int:
        """A /q_r message for sample k was rejected (``why``): its reference is lost. The
        sample still waits for it (module docstring "Reference"); this names the cause."""
        if k is None or k < self.k_last or k >= max(self.k_last, 0) + self.refs.capacity:
            return NOTHING  # past, or too far ahead to be a reference of this stream
        self._lost[k] = why or "rejected"
        self._lost_min = min(self._lost_min, k)
        if k == self.pending_k:
            self._note_lost(k)
        return NOTHING

    def _lost_cause(self, k: int) -> str | None:
        """Why q_r[k] is known lost, or None (not known: it may still come)."""
        if k in self._lost:
            return f"its /q_r was rejected: {self._lost[k]}"
        if self.refs.k_max >= k + REORDER_MARGIN:
            return (f"it did not arrive, references up to sample {self.refs.k_max} did "
                    "(references come in order)")
        return None

    def _note_lost(self, k: int) -> None:
        if self._lost_noted == k:
            return
        cause = self._lost_cause(k)
        if cause is None:
            return
        self._lost_noted = k
        self.n["ref_missing"] += 1
        self._event("warn", "ref_missing", f"q_r for sample {k} is lost ({cause}): waiting for "
                    f"it up to reference_timeout {self.reference_timeout:g} s, then a fault; no "
                    "other reference stands in for it")

    def _resolve_pending(self) -> int:
        k = self.pending_k
        ref = self._reference(k)
        if ref is None:  # not resolved (cannot happen from the callers; keep waiting)
            return NOTHING
        self.pending_k = -1
        self._wait_since = None
        self._compute(k, self.pending_y, ref)
        return ANSWER

    def check_timeout(self, now: float) -> int:
        """Called periodically: a pending sample whose wait began reference_timeout or more
        ago is answered with the last reference position held at rest, for the rest of the
        segment, and raises the ``ref_timeout`` fault."""
        k = self.pending_k
        if k < 0 or now - self.pending_t < self.reference_timeout:
            return NOTHING
        self.n["ref_timeouts"] += 1
        self._hold(self.last_ref[:3])
        self.held = True
        waited = now - self.pending_t
        cause = self._lost_cause(k) or (
            f"no reference arrived after sample {self.refs.k_max}" if self.refs.k_max >= 0
            else "no reference arrived at all")
        since = "" if self.pending_t_k == k else f" (waiting since sample {self.pending_t_k})"
        st = self.seg_trial
        self._fault("ref_timeout", k, f"no q_r for sample {k} within reference_timeout "
                    f"{self.reference_timeout:g} s{since}, {waited:.2f} s ({cause}): holding the "
                    f"last reference position {np.array2string(self.hold_row[:3], precision=5)} "
                    f"at rest for the rest of this ownership; "
                    + (f"{st} must be aborted" if st is not None else "no trial running"))
        self.pending_k = -1
        self._wait_since = None
        self._compute(k, self.pending_y, self.hold_row)
        return ANSWER

    def _fault(self, kind: str, k: int, text: str) -> None:
        st = self.seg_trial
        self.fault = {"kind": kind, "k": int(k),
                      "trial_id": None if st is None else st.trial_id, "text": text}
        self.fault_new = True
        self.n["faults"] += 1
        self._event("error", kind, text)

    def _hold(self, q) -> None:
        self.hold_row[:3] = q
        self.hold_row[3:] = 0.0

    def _reference(self, k: int):
        """The 9-vector for owned sample k, or None (wait)."""
        if self.held:
            return self.hold_row
        st = self.seg_trial
        if st is not None and k > st.last:
            if not self._after_end:
                self._after_end = True
                final = self.refs.get(st.last)
                self._hold(final[:3] if final is not None else self.last_ref[:3])
                self._event("info", "trial_end", f"{st} ended: holding its final reference "
                            f"{np.array2string(self.hold_row[:3], precision=5)} at rest from "
                            f"sample {k}")
            return self.hold_row
        r = self.refs.get(k)
        if r is not None:
            return r
        if st is None and self.trial is not None and k < self.trial.k0:
            if not self._before_logged:
                self._before_logged = True
                self._event("warn", "before_trial", f"owning sample {k} before {self.trial} "
                            "starts: holding the angle where ownership began")
            return self.hold_row
        return None

    # -------------------------------------------------------------------- samples
    def owner(self, k: int) -> int:
        return self.schedule.owner(k)

    def measurement(self, k: int, y, now: float = 0.0) -> int:
        """A valid /joint_states sample k with encoder angles y (3,)."""
        if k <= self.k_last:
            if k < self.k_last:
                self.n["stale"] += 1
                return STALE
            if self._answered:
                return REPEAT
            if self.pending_k == k:
                return WAIT
        elif self.pending_k >= 0:
            self.n["abandoned"] += 1
            self._event("error", "abandoned", f"sample {self.pending_k} abandoned: the plant "
                        f"moved on to sample {k} before q_r[{self.pending_k}] arrived")
            self.pending_k = -1
        if self.owning and k > self.k_last + 1:
            self.n["gaps"] += 1
            self._event("warn", "gap", f"samples {self.k_last + 1}..{k - 1} were not received")
        self.k_last = k
        self._answered = False
        self.refs.advance(k)
        if k > self._lost_min:  # forget the rejections of past samples
            self._lost = {j: w for j, w in self._lost.items() if j >= k}
            self._lost_min = min(self._lost, default=1 << 62)
        if self.schedule.owner(k) != OWNER_CONTROLLER:
            self._wait_since = None
            if self.owning:
                self.owning = False
                self._event("info", "ownership", f"ownership ended at sample {k} (owner now "
                            f"{OWNER_NAMES[self.schedule.owner(k)]})")
            return NOT_OWNER
        if not self.owning:
            if not self._start_segment(k, y):
                return REFUSED
        else:
            tr = self.trial
            if tr is not None and tr is not self.seg_trial and tr.k0 <= k <= tr.last:
                if k == tr.k0:  # the next trial starts while the controller owns: restart
                    self._start_segment(k, y, keep_offset=True)
                else:
                    self._adopt_trial(tr, k)
        ref = self._reference(k)
        if ref is None:
            self.pending_k = k
            self.pending_y[:] = y
            if self._wait_since is None:  # a new wait (else: the plant moved on meanwhile)
                self._wait_since = now
                self.pending_t_k = k
            self.pending_t = self._wait_since
            self.n["waits"] += 1
            self._note_lost(k)
            return WAIT
        self._wait_since = None
        self._compute(k, y, ref)
        return ANSWER

    def _clear_fault(self, tr: Trial | None) -> None:
        """A segment of another trial begins: the previous trial's fault is history."""
        f = self.fault
        if f is not None and tr is not None and f["trial_id"] != tr.trial_id:
            self.fault = None

    def _adopt_trial(self, tr: Trial, k: int) -> None:
        """A trial that began before sample k while the controller already drove the arm
        (its /trial came late): follow it from k without a restart (no filter reset in
        motion), keeping the feedback law in use."""
        self.seg_trial = tr
        self._clear_fault(tr)
        self._after_end = False
        if tr.feedback != self.seg_feedback:
            self._event("warn", "feedback", f"{tr} adopted at sample {k}, after its k0: keeping "
                        f"feedback {FEEDBACK_NAMES[self.seg_feedback]} (no switch in motion)")
        else:
            self._event("warn", "trial", f"{tr} adopted at sample {k}, after its k0")
        self._select_u_ilc(tr, late=True)

    def _start_segment(self, k: int, y, keep_offset: bool = False) -> bool:
        """Begin driving at sample k (module docstring, "Ownership"); False: refused."""
        if not keep_offset:
            if not self.offset_valid:
                self.n["refused"] += 1
                self._event("error", "refused", f"refusing to drive sample {k}: no valid "
                            f"encoder offset from /homing/state ({self.homing_desc}); "
                            "publishing nothing")
                return False
            self.offset[:] = self.homing_offset
        self.n["segments"] += 1
        tr = self.trial
        self.seg_trial = tr if (tr is not None and tr.k0 <= k <= tr.last) else None
        self._clear_fault(self.seg_trial)
        self._wait_since = None
        fb = self.seg_trial.feedback if self.seg_trial is not None else self.default_feedback
        if fb not in self.available:
            self._event("error", "feedback", f"feedback {FEEDBACK_NAMES.get(fb, fb)} is not "
                        f"available; using {FEEDBACK_NAMES[self.default_feedback]}")
            fb = self.default_feedback
        self.seg_feedback = fb
        if fb == FEEDBACK_TORQUE_PD:
            self.law = self.torque_pd
        else:
            self.law = self.ct
            self.ct.feedback = self.feedbacks[fb]
            self.ct.friction_speed = self.friction_speeds.get(fb, self.ct.friction_speed)
        self.law.reset()  # Kalman restarts at the first (this) measurement; feedback state 0
        np.add(y, self.offset, out=self._q)
        self._hold(self._q)
        self.last_ref[:] = self.hold_row
        self.held = False
        self._after_end = False
        self._before_logged = False
        self.tau[:] = 0.0
        self.v[:] = 0.0
        self.u_active = None
        self.owning = True
        self.seg_k0 = k
        what = str(self.seg_trial) if self.seg_trial is not None else "no trial running"
        self._event("info", "ownership", f"driving from sample {k}: {what}, feedback "
                    f"{FEEDBACK_NAMES[fb]}, offset {np.array2string(self.offset, precision=6)}")
        if self.seg_trial is not None:
            self._select_u_ilc(self.seg_trial)
        return True

    def _compute(self, k: int, y, ref) -> None:
        q = self._q
        np.add(y, self.offset, out=q)
        u = None
        ua = self.u_active
        if ua is not None:
            i = k - ua.k0
            if 0 <= i < ua.u.shape[0] and not self._after_end and not self.held:
                u = ua.u[i]
        ct = self.law
        tau = ct.step(q, ref, u)
        self.tau = tau
        self.e = ct.e
        self.q_hat = ct.q_hat
        self.qd_hat = ct.qd_hat
        self.v = ct.v
        self.u = self._zero3 if (u is None or ct is not self.ct) else u
        if ct.saturated:
            self.n["saturated"] += 1
        if ref is not self.last_ref and ref is not self.hold_row:
            self.last_ref[:] = ref
        self.ref_used = ref
        self.n["samples"] += 1
        self._answered = True
