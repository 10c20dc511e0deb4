"""What the trial runner records and how it keeps account: the stream and event topics,
the stream gates' window, a trial's recording window with per-sample completeness
(:class:`Recording`), and readers of the raw messages (sample index, event values, status
JSON) that never raise on a malformed one."""
from __future__ import annotations

import collections
import json

import numpy as np
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from rrr_bringup.recorder import float64_array_values
from rrr_common import topics as T
from rrr_common.qos import HISTORY
from rrr_common.samples import REJECT, SampleGate


STREAMS = (T.JOINT_STATES, T.TAU, T.P_R, T.Q_R, T.E, T.CONTROLLER_STATE, T.HOMING_SENSORS,
           T.JOINT_STATES_TRUE, T.TIP_TRUE)


EVENTS = (T.TRIAL, T.SCHEDULE, T.HOMING_STATE, T.PLANT_STATUS, T.TRIAL_STATUS,
          T.CONTROLLER_STATUS, T.TAU_FF, T.U_ILC)


REQUIRED = (T.JOINT_STATES.name, T.TAU.name, T.Q_R.name, T.E.name)
"""Streams a finished trial has every sample k0 … k0+n−1 of (else: incomplete, exit 1)."""


MAX_JUMP = 1000
"""The runner's window for its stream gates (rrr_common.samples.SampleGate): a sample
more than this many samples past the stream's latest is not taken as its progress (a
foreign or corrupt message) until RESYNC consecutive samples confirm the jump. Wider
than the nodes' (100): the runner only watches, and a busy runner may lag a burst."""


STREAM_NAMES = frozenset(t.name for t in STREAMS)


OPTIONAL = {T.TIP_TRUE.name, T.JOINT_STATES_TRUE.name}  # only if the plant publishes them


READER_DEPTH = HISTORY
"""The runner's reader history per stream: as deep as the writers' (rrr_common.qos.HISTORY),
so a lagging runner loses nothing on its own side either."""


class Recording:
    """The trial being recorded: window [k0, k_end) and a queue the callbacks fill;
    ``have[stream]``: which samples of the window the bag holds (once n is known)."""

    def __init__(self, k0: int, n: int | None):
        self.k0 = k0
        self.k_end = k0 + n if n else 1 << 62
        self.q: collections.deque = collections.deque()
        self.t_first = self.t_last = None   # wall time the first / last /e of the window came
        self.k_first = self.k_last = None
        self.have: dict = {}
        self.duplicates: collections.Counter = collections.Counter()

    def set_length(self, n: int, streams) -> None:
        self.k_end = self.k0 + n
        self.have = {s: np.zeros(n, dtype=bool) for s in streams}

    def missing(self, streams=REQUIRED) -> dict[str, dict]:
        """{stream: {"count": missing samples, "first_k": the first}} of the window."""
        out = {}
        for s in streams:
            h = self.have.get(s)
            if h is None or h.all():
                continue
            idx = (~h).nonzero()[0]
            out[s] = {"count": int(idx.size), "first_k": int(self.k0 + idx[0])}
        return out


def take(gate: SampleGate, k: int) -> bool:
    """Whether a stream message of sample ``k`` is the stream's own (record it if it lies
    in the trial's window): its gate accepts it (new, duplicate, a confirmed jump), or it
    is only behind the stream's latest sample. A k far ahead (a foreign or corrupt
    message), negative or unreadable is not: counted by the gate, not recorded, and it
    does not move the stream's progress."""
    return gate.admit(k) != REJECT or gate.reason == "past"


def k_or_none(kf, data):
    """The sample index of a message, or None if it is not a readable integer."""
    try:
        k = kf(data)
    except Exception:  # NaN or Inf k (ValueError, OverflowError), a short buffer
        return None
    return k if isinstance(k, int) else None


def event_values(data) -> tuple[float, ...]:
    """data of an event Float64MultiArray; () if the bytes are not one."""
    try:
        return float64_array_values(data)
    except Exception:
        return ()


def status_json(data: bytes) -> dict:
    try:
        s = deserialize_message(data, String).data
        v = json.loads(s)
        return v if isinstance(v, dict) else {"value": v}
    except Exception:  # malformed status: keep the text
        return {"raw": repr(data[:80])}


def status_kind(st: dict) -> str:
    for key in ("status", "state", "event", "result"):
        v = st.get(key)
        if isinstance(v, str):
            return v.lower()
    if st.get("accepted") is True:
        return "accepted"
    if st.get("accepted") is False or st.get("refused"):
        return "refused"
    return ""


def status_id(st: dict):
    for key in ("trial_id", "trial", "id"):
        v = st.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return int(v)
        if isinstance(v, dict) and isinstance(v.get("id"), (int, float)):
            return int(v["id"])
    return None
