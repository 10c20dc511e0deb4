"""numpy ↔ message helpers for the per-sample path, with validation.

Packers prebuild one message and write into its arrays in place (no per-sample
allocation); publish it before packing the next sample. Unpackers validate what a node
receives and raise :class:`MessageError` naming the topic and the field, e.g.
``/tau: data has 3 values, expected 4 = [k, tau1, tau2, tau3]`` or
``/tau: data[2] (tau2) is NaN`` — never a deep traceback. Costs (this machine): pack a
JointState about 2 µs, ``unpack_command`` about 2 µs.
"""
from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from rrr_common.protocol import NS_PER_SAMPLE as _NS_PER_SAMPLE
from rrr_common.topics import JOINT_NAMES, TAU, Topic


class MessageError(ValueError):
    """A received message is malformed. ``topic``, ``field`` name where; ``k`` is the
    sample index if it could be read (else ``None``)."""

    def __init__(self, topic: str, field: str, problem: str, k: int | None = None):
        self.topic, self.field, self.k = topic, field, k
        super().__init__(f"{topic}: {field} {problem}")


# --- sample index <-> time stamp -------------------------------------------------------
def k_to_stamp(k: int, stamp: Time | None = None) -> Time:
    """The stamp of sample k, t_k = k·Ts exactly (sec, nanosec integers); in place if given."""
    stamp = Time() if stamp is None else stamp
    stamp.sec, r = divmod(k, 1000)
    stamp.nanosec = r * _NS_PER_SAMPLE
    return stamp


def stamp_to_k(stamp: Time, topic: str = "?") -> int:
    """Sample index of a stamp; it must lie on the 1 ms grid (else MessageError)."""
    q, r = divmod(stamp.nanosec, _NS_PER_SAMPLE)
    if r:
        raise MessageError(topic, "header.stamp",
                           f"= {stamp.sec}.{stamp.nanosec:09d} s is not on the Ts = 1 ms grid")
    return stamp.sec * 1000 + q


def _describe(v: float) -> str:
    return "is NaN" if v != v else ("is infinite" if math.isinf(v) else "")


def _check_k(v: float, topic: str, field: str = "data[0] (k)") -> int:
    if not (v == v and v >= 0.0 and v < 9.0e15 and v == int(v)):
        raise MessageError(topic, field, f"= {v!r} is not a sample index (an integer >= 0)")
    return int(v)


# --- Float64MultiArray [k, values...] ----------------------------------------------------
class ArrayPacker:
    """A reusable Float64MultiArray for ``topic``: data = [k, v1..vn], labelled layout."""

    def __init__(self, topic: Topic):
        if not topic.fields or topic.fields[0] != "k":
            raise ValueError(f"{topic.name}: not a sample-indexed array topic")
        self.topic = topic
        self.msg = Float64MultiArray()
        n = topic.size
        self.msg.layout.dim = [MultiArrayDimension(label=topic.label, size=n, stride=n)]
        self.msg.data = array.array("d", bytes(8 * n))
        self.view = np.frombuffer(self.msg.data, dtype=np.float64)  # writes go to the msg

    def pack(self, k: int, *parts) -> Float64MultiArray:
        """Write k and the value groups (arrays or scalars, in field order) into the msg."""
        v = self.view
        v[0] = k
        i = 1
        for p in parts:
            n = np.size(p)
            v[i:i + n] = p
            i += n
        if i != v.size:
            raise ValueError(f"{self.topic.name}: packed {i} values, expected {v.size} = "
                             f"[{', '.join(self.topic.fields)}]")
        return self.msg


def unpack_array(msg: Float64MultiArray, topic: Topic, nan_ok: tuple[str, ...] = (),
                 name: str | None = None) -> tuple[int, np.ndarray]:
    """(k, values) of a [k, v1..vn] message of ``topic``; validates size and finiteness.

    ``name``: the topic name for error messages (default ``topic.name``; pass the
    resolved name, e.g. ``subscription.topic_name``, under a namespace).
    """
    name = name or topic.name
    data = msg.data
    n = topic.size
    if len(data) != n:
        k = None
        if len(data) >= 1:
            try:
                k = _check_k(data[0], name)
            except MessageError:
                pass
        raise MessageError(name, "data", f"has {len(data)} values, expected {n} = "
                           f"[{', '.join(topic.fields)}]", k=k)
    k = _check_k(data[0], name)
    for i in range(1, n):
        v = data[i]
        if v - v != 0.0 and topic.fields[i] not in nan_ok:  # NaN or inf
            raise MessageError(name, f"data[{i}] ({topic.fields[i]})", _describe(v), k=k)
    return k, np.array(data[1:], dtype=np.float64)


def unpack_command(msg: Float64MultiArray, topic: Topic = TAU, name: str | None = None
                   ) -> tuple[int, np.ndarray]:
    """(k, tau (3,)) of a /tau command; MessageError naming the topic and field if bad."""
    data = msg.data
    if len(data) != 4:
        return unpack_array(msg, topic, name=name)  # raises with the size message
    k = _check_k(data[0], name or topic.name)
    t1, t2, t3 = data[1], data[2], data[3]
    if t1 - t1 != 0.0 or t2 - t2 != 0.0 or t3 - t3 != 0.0:  # some NaN or inf
        for i, v in ((1, t1), (2, t2), (3, t3)):
            if v - v != 0.0:
                raise MessageError(name or topic.name, f"data[{i}] ({topic.fields[i]})",
                                   _describe(v), k=k)
    return k, np.array((t1, t2, t3))


# --- JointState ----------------------------------------------------------------------------
class JointStatePacker:
    """A reusable JointState: names fixed, stamp = t_k, position/velocity/effort (3,) each.

    Arrays that are not packed stay as they were (zeros at construction); pass
    ``velocity=False`` / ``effort=False`` to leave them empty instead.
    """

    def __init__(self, names=JOINT_NAMES, velocity: bool = True, effort: bool = True,
                 frame_id: str = ""):
        self.msg = JointState()
        self.msg.name = list(names)
        self.msg.header.frame_id = frame_id
        n = len(names)
        self.msg.position = array.array("d", bytes(8 * n))
        self.msg.velocity = array.array("d", bytes(8 * n * velocity))
        self.msg.effort = array.array("d", bytes(8 * n * effort))
        self.position = np.frombuffer(self.msg.position, dtype=np.float64)
        self.velocity = np.frombuffer(self.msg.velocity, dtype=np.float64)
        self.effort = np.frombuffer(self.msg.effort, dtype=np.float64)
        self._stamp = self.msg.header.stamp

    def pack(self, k: int, q=None, qd=None, tau=None) -> JointState:
        s = self._stamp
        s.sec, r = divmod(k, 1000)
        s.nanosec = r * _NS_PER_SAMPLE
        if q is not None:
            self.position[:] = q
        if qd is not None:
            self.velocity[:] = qd
        if tau is not None:
            self.effort[:] = tau
        return self.msg


def unpack_joint_state(msg: JointState, topic: str = "/joint_states", names=JOINT_NAMES
                       ) -> tuple[int, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """(k, q, qd or None, tau or None) of a JointState; validates names, sizes, finiteness.

    velocity / effort may be empty (then None); if present they must match ``names``.
    """
    k = stamp_to_k(msg.header.stamp, topic)
    n = len(names)
    if tuple(msg.name) != tuple(names):
        raise MessageError(topic, "name", f"= {list(msg.name)}, expected {list(names)}", k=k)
    out = []
    for field in ("position", "velocity", "effort"):
        a = getattr(msg, field)
        if len(a) == 0 and field != "position":
            out.append(None)
            continue
        if len(a) != n:
            raise MessageError(topic, field, f"has {len(a)} values, expected {n} (one per joint "
                               f"{', '.join(names)})", k=k)
        x = np.array(a, dtype=np.float64)
        if not np.isfinite(x).all():
            i = int(np.flatnonzero(~np.isfinite(x))[0])
            raise MessageError(topic, f"{field}[{i}] ({names[i]})", _describe(x[i]), k=k)
        out.append(x)
    return k, out[0], out[1], out[2]


# --- packers for commands (controllers and tests) -------------------------------------------
class CommandPacker(ArrayPacker):
    """A reusable /tau message: ``pack(k, tau)``."""

    def __init__(self, topic: Topic = TAU):
        super().__init__(topic)

    def pack(self, k: int, tau) -> Float64MultiArray:  # the fast, common case
        v = self.view
        v[0] = k
        v[1:4] = tau
        return self.msg
