"""The constants and the hand-over protocol every package shares: their one home, ROS-free.

Nodes, the trial runner, the analysis and the cores all take these from here (never a
literal of their own; tests/unit/test_protocol.py fails on a second definition), so a
change is one edit. ``rrr_common.topics`` re-exports them beside the topic table. No ROS
import here: the cores (numpy in, numpy out) use this module too.

- Sampling: ``Ts`` (t_k = k·Ts), ``NS_PER_SAMPLE``.
- Joints: ``JOINT_NAMES`` (JointState ``name``, robot.yaml ``joints``).
- Load cases of the arm: ``LOAD_CASES``; the plant's modes: ``PLANT_MODES``; the
  counters of its /plant/status: ``PLANT_COUNTERS``.
- Torque owners of /schedule: ``OWNER_NONE`` / ``OWNER_HOMING`` / ``OWNER_CONTROLLER``
  and ``OWNER_NAMES``.
- Feedback laws of /trial ``feedback``: ``FEEDBACK_PD`` / ``FEEDBACK_HINF`` /
  ``FEEDBACK_TORQUE_PD`` (the identification law), ``FEEDBACK_NAMES`` (id -> name) and ``FEEDBACK_IDS`` (name -> id).
- trajectory_node's "ready" on /trial/status (its first pace): ``READY`` and
  :func:`is_pacer_ready`.
- :class:`Schedule`: the owner of sample k from the /schedule entries [k_from, owner]
  (docs/architecture.md): "the latest entry with k_from <= k; ties: the one received
  later wins", pruning, and :meth:`Schedule.late` (an entry that came after its k_from).
"""
from __future__ import annotations

from bisect import bisect_right

Ts = 1e-3
"""Sample time [s] (1 kHz, docs/method.md §1.3). t_k = k·Ts."""

JOINT_NAMES = ("joint1", "joint2", "joint3")
"""JointState ``name`` of every joint message, in this order (robot.yaml ``joints``)."""

NS_PER_SAMPLE = 1_000_000
"""Ts in nanoseconds: a stamp of sample k is (k // 1000 s, (k % 1000)·NS_PER_SAMPLE ns)."""

READY = "ready"
"""/trial/status ``state`` of trajectory_node's first message: it has the plant's sample
(its first pace) and can judge a /trial's k0. Latched: a reader that has it is matched."""


def is_pacer_ready(status: dict) -> bool:
    """Whether a decoded /trial/status is trajectory_node's "ready" (:data:`READY`)."""
    return status.get("state") == READY and status.get("node") == "trajectory_node"

PLANT_MODES = ("lockstep", "realtime")
"""plant_node's ``mode`` (bringup ``mode``): lock-step (sim time, the plant waits for each
sample's command) or real time (1 kHz wall clock)."""

PLANT_COUNTERS = ("samples", "rejected", "stale", "timeouts", "saturated", "late", "missed",
                  "missed_catch_up", "recorder_waits", "recorder_timeouts")
"""plant_node's counters in /plant/status (docs/interfaces.md); the trial runner takes
their increments over a trial."""

LOAD_CASES = ("no_rod", "rod", "rod_payload")
"""Load cases of the arm (robot.yaml ``loads``): without the rod, with it, with the rod and
its tip payload."""

OWNER_NONE, OWNER_HOMING, OWNER_CONTROLLER = 0, 1, 2
"""/schedule owner ids: who publishes /tau from an entry's k_from on."""
OWNER_NAMES = {OWNER_NONE: "none", OWNER_HOMING: "homing", OWNER_CONTROLLER: "controller"}

FEEDBACK_PD, FEEDBACK_HINF, FEEDBACK_TORQUE_PD = 0, 1, 2
"""/trial ``feedback`` ids: the controller's law for the trial: computed torque with the PD
or the H-inf outer loop, or the identification trials' torque-level PD with the /tau_ff
feedforward (no model, docs/method.md §5.5)."""
FEEDBACK_NAMES = {FEEDBACK_PD: "pd", FEEDBACK_HINF: "hinf", FEEDBACK_TORQUE_PD: "torque_pd"}
FEEDBACK_IDS = {name: i for i, name in FEEDBACK_NAMES.items()}


class ProtocolError(ValueError):
    """A value that is not one of the protocol's (an owner id, ...); the message names it."""


def owner_id(value, what: str = "owner") -> int:
    """``value`` (a float of a message) as an owner id; ProtocolError naming ``what`` if it
    is not one of OWNER_NAMES."""
    if value not in OWNER_NAMES:
        raise ProtocolError(f"{what} = {value!r} is not one of {sorted(OWNER_NAMES)} "
                            f"({', '.join(OWNER_NAMES.values())})")
    return int(value)


class Schedule:
    """Torque ownership by sample index, from /schedule entries [k_from, owner].

    The owner of sample k is the owner of the latest entry with k_from <= k; of entries
    with the same k_from the one received later wins; before the first entry: none.
    ``k_from`` (sorted) and ``owners`` are the entries in force.
    """

    def __init__(self, entries=()):
        self.k_from: list[int] = []
        self.owners: list[int] = []
        for k_from, owner in entries:
            self.add(k_from, owner)

    def add(self, k_from: int, owner) -> None:
        """A received entry (ProtocolError for an unknown owner id)."""
        owner = owner_id(owner)
        i = bisect_right(self.k_from, k_from)  # after equal k_from: the later one wins
        self.k_from.insert(i, int(k_from))
        self.owners.insert(i, owner)

    def owner(self, k: int) -> int:
        i = bisect_right(self.k_from, k) - 1
        return self.owners[i] if i >= 0 else OWNER_NONE

    def prune(self, k: int) -> None:
        """Forget entries that no sample >= k can select (keeps the one in force at k)."""
        i = bisect_right(self.k_from, k) - 1
        if i > 0:
            del self.k_from[:i]
            del self.owners[:i]

    def has_entry_between(self, k_lo: int, k_hi: int) -> bool:
        """Is there an entry with k_lo < k_from <= k_hi?"""
        i = bisect_right(self.k_from, k_lo)
        return i < len(self.k_from) and self.k_from[i] <= k_hi

    @staticmethod
    def late(k_from: int, owner: int, k_now: int, answered: bool, me: int,
             revisits: bool) -> bool:
        """Did entry [k_from, owner] reach node ``me`` (an owner id), now at sample
        ``k_now``, too late? Its k_from has passed, or is the current sample and that
        sample is decided: answered already, or the entry names ``me`` for a sample ``me``
        has let pass and cannot take up again (``revisits`` False: the controller; homing
        answers such a sample at once). [k_now, another owner] for the current unanswered
        sample is in time (e.g. [0, homing] while the plant waits at sample 0 for its
        first command). A late entry is a fault; it applies from the next sample."""
        if k_from < k_now:
            return True
        return k_from == k_now and (answered or (owner == me and not revisits))
