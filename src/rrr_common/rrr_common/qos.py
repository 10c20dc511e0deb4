"""QoS profiles of the RRR graph; each topic in :mod:`rrr_common.topics` names one.

Why these (measured on this 2-core machine, Fast DDS, localhost, docs/interfaces.md):

- ``STREAM`` and ``COMMAND`` (1 kHz, per sample): RELIABLE. Lock-step must not lose a
  sample (a lost /tau or /joint_states would stall the loop for ``command_timeout``) and
  recorders must see every sample. On localhost reliability costs little: plant ↔
  controller round trip median 320 µs RELIABLE vs 280 µs BEST_EFFORT (ping-pong of the
  same messages). KEEP_LAST, VOLATILE: a late joiner gets no history.
  Depth ``HISTORY`` (30000: a whole trial) for streams and commands, so a recorder that
  stalls loses nothing (a RELIABLE KEEP_LAST writer overwrites unacknowledged samples once
  its history is full: with depth 100 a trial runner busy for ~50 ms at the start of a
  trial lost its first /e samples, with 1000 a runner short of CPU lost up to 110 of a
  16 s trial's samples). Lock-step has one command in flight; the depth of /tau is for the
  recorder, which must get every command too.
- ``CLOCK``: RELIABLE depth 10 — compatible with rclpy's own /clock subscription
  (BEST_EFFORT, depth 1) and with RELIABLE readers.
- ``STATUS`` (/plant/status, /controller/status, /homing/state, /trial/status,
  /trial/recorded) and ``TRIAL`` (whole-trial messages: /u_ilc, /tau_ff, /trial,
  /schedule): RELIABLE, TRANSIENT_LOCAL, depth 1 ("latched"):
  published once or at low rate, and a node that starts later still receives the latest.
  Subscribers must use TRANSIENT_LOCAL too to get it (a TRANSIENT_LOCAL reader of a
  VOLATILE writer is incompatible: no data at all). A topic whose late joiners need more
  than the latest message (e.g. several schedule entries) uses ``with_depth(TRIAL, n)``
  on both sides.

Readers that buffer ahead (a controller receiving references published ``lead`` samples
ahead of the plant) subscribe with ``with_depth(STREAM, lead + margin)``.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


HISTORY = 30000
"""[samples] History depth of the per-sample topics (30 s at 1 kHz: a whole trial). A RELIABLE
KEEP_LAST writer can repair a reader's loss only while it still holds the sample; a recorder
(the trial runner) starved of CPU for a while loses what its port queue cannot hold, and with
depth 1000 lost 10-110 samples of 16001 in about one trial in three on this 2-core machine
with one other busy process (issue #10). With a whole trial in the history every loss is
repaired once the recorder runs again (it lags, the trial takes longer to record, nothing is
missing). Memory: only unacknowledged samples are kept, at most HISTORY x ~250 B per writer."""


SCHEDULE_DEPTH = 16
"""History of /schedule on its writer (the trial runner) and its readers (controller_node,
homing_node): a trial's two entries, [k0, controller] and the hand-back, go out together;
a depth-1 writer or reader could replace the first by the second before it is taken."""


def _profile(depth: int, reliable: bool = True, latched: bool = False) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


STREAM = _profile(HISTORY)
"""1 kHz sample streams (/joint_states, /homing_sensors, /sim/*, /p_r, /q_r, /e)."""

COMMAND = _profile(HISTORY)
"""Per-sample commands (/tau)."""

CLOCK = _profile(10)
"""/clock (lock-step simulated time)."""

STATUS = _profile(1, latched=True)
"""Low-rate diagnostics and state changes, latched (/plant/status, /homing/state)."""

TRIAL = _profile(1, latched=True)
"""Whole-trial messages, latched (/u_ilc, /trial, /schedule)."""

DIAGNOSTICS = _profile(10)
"""/diagnostics (RELIABLE, VOLATILE, depth 10: what rqt_runtime_monitor and the
diagnostic aggregator subscribe with; several nodes publish, each at about 1-10 Hz)."""


def with_depth(profile: QoSProfile, depth: int) -> QoSProfile:
    """``profile`` with another KEEP_LAST depth (depth does not affect matching)."""
    return QoSProfile(history=profile.history, depth=int(depth),
                      reliability=profile.reliability, durability=profile.durability)


def with_min_depth(profile: QoSProfile, depth: int) -> QoSProfile:
    """``profile`` with a KEEP_LAST depth of at least ``depth`` (never shallower than its
    own): for writers and readers that must keep ``lead`` + a margin."""
    return with_depth(profile, max(int(depth), profile.depth))
