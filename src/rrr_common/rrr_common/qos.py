"""QoS profiles of the RRR graph; each topic in :mod:`rrr_common.topics` names one.

Why these (measured on this 2-core machine, Fast DDS, localhost, docs/interfaces.md):

- ``STREAM`` and ``COMMAND`` (1 kHz, per sample): RELIABLE. Lock-step must not lose a
  sample (a lost /tau or /joint_states would stall the loop for ``command_timeout``) and
  recorders must see every sample. On localhost reliability costs little: plant ↔
  controller round trip median 320 µs RELIABLE vs 280 µs BEST_EFFORT (ping-pong of the
  same messages). KEEP_LAST, VOLATILE: a late joiner gets no history.
  Depth 1000 for streams (1 s at 1 kHz, about 0.5 s of the composed lock-step loop at
  ~2000 samples/s) so a recorder that stalls briefly loses nothing (a RELIABLE KEEP_LAST
  writer overwrites unacknowledged samples once its history is full: with depth 100 a
  trial runner busy for ~50 ms at the start of a trial lost its first /e samples); 10
  for commands (lock-step has one command in flight).
- ``CLOCK``: RELIABLE depth 10 — compatible with rclpy's own /clock subscription
  (BEST_EFFORT, depth 1) and with RELIABLE readers.
- ``STATUS`` (/plant/status, /homing/state, /trial/status) and ``TRIAL`` (whole-trial
  messages: /u_ilc, /trial, /schedule): RELIABLE, TRANSIENT_LOCAL, depth 1 ("latched"):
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


def _profile(depth: int, reliable: bool = True, latched: bool = False) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


STREAM = _profile(1000)
"""1 kHz sample streams (/joint_states, /homing_sensors, /sim/*, /p_r, /q_r, /e)."""

COMMAND = _profile(10)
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
