"""Raw CDR on the per-sample (1 kHz) path: read and write the serialized bytes of the
graph's messages without building Python messages.

rclpy builds a Python message for every received sample and converts one back for every
publish: a JointState costs ~15-60 µs to deserialise, a Float64MultiArray with its
labelled layout ~10-35 µs to publish, against 1-3 µs for the bytes. The messages of one
topic all have the same layout (rrr_common.msgs packers), so their bytes are those of a
template with the numbers at a fixed offset.

- :func:`f64_array_data` / :func:`array_data`: ``data`` of any serialized
  Float64MultiArray (any layout), parsed from the CDR bytes (the parser itself is the
  ROS-free ``rrr_common.cdr``, which the recorder and the bag analysis use too).
- :class:`RawArray`: the bytes of ``ArrayPacker(topic).msg`` with the data written in
  (``pack``, ``rows``), and ``read`` of a message with exactly that layout (None
  otherwise: deserialise it and validate with rrr_common.msgs, which names the error).
- :class:`RawJointState`: stamp and positions of a JointState laid out like
  ``JointStatePacker``'s.
- :func:`raw_stamp_k`: sample index of a serialized /clock or /joint_states.

Plain CDR only (either byte order); another encapsulation raises LookupError (or gives
None from ``read``): fall back to ``rclpy.serialization.deserialize_message``.
"""
from __future__ import annotations

import struct

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

from rrr_common import topics as T
from rrr_common.cdr import f64_array_data, f64_array_offset  # the one Float64MultiArray parser
from rrr_common.msgs import ArrayPacker, JointStatePacker, MessageError

__all__ = ["RawArray", "RawClock", "RawJointState", "array_data", "f64_array_data",
           "f64_array_offset", "raw_stamp_k"]


def array_data(raw: bytes, msg_type) -> tuple:
    """:func:`f64_array_data`, or the deserialised message's data if the bytes are not
    plain CDR. ValueError / struct.error for inconsistent bytes."""
    try:
        return f64_array_data(raw)
    except LookupError:
        return tuple(deserialize_message(raw, msg_type).data)


class _Layout:
    """Walks plain CDR and records the significant byte ranges (encapsulation, counts,
    string bytes) apart from the value ranges and the alignment padding. Serializers
    leave padding uninitialised (it differs from message to message), so a layout check
    compares only the significant ranges, and templates get zeroed padding."""

    def __init__(self, raw: bytes):
        self.raw = raw
        self.e = "<" if raw[1] == 1 else ">"
        self.pos = 4
        self.sig: list[tuple[int, int]] = [(0, 4)]
        self.values: list[tuple[int, int]] = []

    def _align(self, n: int) -> None:
        self.pos += -(self.pos - 4) % n

    def u32(self) -> int:
        self._align(4)
        (v,) = struct.unpack_from(self.e + "I", self.raw, self.pos)
        self.sig.append((self.pos, self.pos + 4))
        self.pos += 4
        return v

    def string(self) -> None:
        n = self.u32()
        self.sig.append((self.pos, self.pos + n))
        self.pos += n

    def values_of(self, nbytes: int, align: int) -> int:
        self._align(align)
        start = self.pos
        self.values.append((start, start + nbytes))
        self.pos += nbytes
        return start

    def merged(self) -> list[tuple[int, int]]:
        out: list[list[int]] = []
        for a, b in sorted(self.sig):
            if out and a <= out[-1][1]:
                out[-1][1] = max(out[-1][1], b)
            elif b > a:
                out.append([a, b])
        return [(a, b) for a, b in out]

    def clean_template(self) -> bytearray:
        """The bytes with every padding byte zeroed."""
        buf = bytearray(len(self.raw))
        for a, b in self.sig + self.values:
            buf[a:b] = self.raw[a:b]
        return buf


def _same(raw: bytes, tpl: bytes, slices) -> bool:
    for a, b in slices:
        if raw[a:b] != tpl[a:b]:
            return False
    return True


class RawArray:
    """The serialized form of ``rrr_common.msgs.ArrayPacker(topic).msg`` (same layout and
    labels). ``pack(k, *values)`` -> bytes of one sample (publish them:
    ``publisher.publish(bytes)``, about 2 µs instead of about 35 µs for the message);
    ``rows(R)`` -> bytes of every row of R (N, size), vectorised; ``read(raw)`` -> the
    data tuple of a received message of exactly this layout, or None (another layout or
    encoding: deserialise it)."""

    def __init__(self, topic: T.Topic):
        self.topic = topic
        self.template = serialize_message(ArrayPacker(topic).msg)
        e, self.offset, count = f64_array_offset(self.template)
        if count != topic.size or self.offset + 8 * count != len(self.template):
            raise ValueError(f"{topic.name}: unexpected serialized layout")
        lay = _Layout(self.template)
        for _ in range(lay.u32()):
            lay.string()
            lay.u32(), lay.u32()
        lay.u32()
        n = lay.u32()
        if lay.values_of(8 * n, 8) != self.offset:
            raise ValueError(f"{topic.name}: unexpected serialized layout")
        self.template = bytes(lay.clean_template())
        self._check = lay.merged()
        self.head = self.template[:self.offset]
        self.n_bytes = len(self.template)
        self.dtype = np.dtype(e + "f8")
        self._struct = struct.Struct(f"{e}{count}d")
        self._buf = bytearray(self.template)

    def pack(self, k, *values) -> bytes:
        self._struct.pack_into(self._buf, self.offset, k, *values)
        return bytes(self._buf)

    def rows(self, rows: np.ndarray) -> list[bytes]:
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != self.topic.size:
            raise ValueError(f"{self.topic.name}: rows must be (N, {self.topic.size})")
        out = np.empty((rows.shape[0], self.n_bytes), dtype=np.uint8)
        out[:] = np.frombuffer(self.template, dtype=np.uint8)
        out[:, self.offset:] = np.ascontiguousarray(rows, dtype=self.dtype).view(np.uint8)
        return [r.tobytes() for r in out]

    def read(self, raw: bytes):
        if len(raw) == self.n_bytes and _same(raw, self.template, self._check):
            return self._struct.unpack_from(raw, self.offset)
        return None


_SENTINEL = 1234567.0625  # exact in binary


def _offset_of(raw: bytes, value: float, e: str) -> int:
    i = raw.find(struct.pack(e + "d", value))
    if i < 0 or raw.find(struct.pack(e + "d", value), i + 1) >= 0:
        raise RuntimeError("cannot locate a value in the serialized template")
    return i


class RawJointState:
    """The stamp and arrays of a serialized JointState laid out like
    ``rrr_common.msgs.JointStatePacker``'s (names joint1..3, frame_id '', 3 values in
    position, velocity, effort). ``read(raw)`` -> (sec, nanosec, p1, p2, p3),
    ``read_all(raw)`` -> (sec, nanosec, p1..p3, v1..v3, e1..e3); None for another layout
    or encoding (deserialise it)."""

    def __init__(self):
        pk = JointStatePacker(T.JOINT_NAMES)
        s2, s3 = _SENTINEL + 1.0, _SENTINEL + 2.0
        msg = pk.pack(0, q=[_SENTINEL, 2.0, 3.0], qd=[s2, 0.0, 0.0], tau=[s3, 0.0, 0.0])
        tpl = serialize_message(msg)
        self.e = "<" if tpl[1] == 1 else ">"
        lay = _Layout(tpl)
        lay.values_of(8, 4)                  # header.stamp
        lay.string()                         # header.frame_id
        for _ in range(lay.u32()):           # name
            lay.string()
        offs = []
        for _ in range(3):                   # position, velocity, effort
            offs.append(lay.values_of(8 * lay.u32(), 8))
        self.pos, self.vel, self.eff = offs
        if (self.pos, self.vel, self.eff) != (_offset_of(tpl, _SENTINEL, self.e),
                                              _offset_of(tpl, s2, self.e),
                                              _offset_of(tpl, s3, self.e)):
            raise RuntimeError("unexpected serialized JointState layout")
        tpl = bytes(lay.clean_template())
        self.template = tpl
        sig = lay.merged()
        self._check_q = [(a, b) for a, b in sig if b <= self.pos]   # up to the positions
        self._check_all = sig
        self.n_bytes = len(tpl)
        self._stamp = struct.Struct(self.e + "iI")
        self._q = struct.Struct(self.e + "3d")
        # stamp and the 9 values in one unpack (the counts between them are checked above)
        self._all = struct.Struct(f"{self.e}iI{self.pos - 12}x3d{self.vel - self.pos - 24}x"
                                  f"3d{self.eff - self.vel - 24}x3d")
        self._buf = bytearray(tpl)

    def pack(self, k: int, q, qd, tau) -> bytes:
        """The bytes of ``JointStatePacker.pack(k, q, qd, tau)`` (3 values each), about
        3 µs instead of about 40 µs to publish the message."""
        b = self._buf
        k = int(k)
        self._stamp.pack_into(b, 4, k // 1000, (k % 1000) * 1_000_000)
        self._q.pack_into(b, self.pos, q[0], q[1], q[2])
        self._q.pack_into(b, self.vel, qd[0], qd[1], qd[2])
        self._q.pack_into(b, self.eff, tau[0], tau[1], tau[2])
        return bytes(b)

    def read(self, raw: bytes):
        if len(raw) == self.n_bytes and _same(raw, self.template, self._check_q):
            return self._stamp.unpack_from(raw, 4) + self._q.unpack_from(raw, self.pos)
        return None

    def read_all(self, raw: bytes):
        if len(raw) == self.n_bytes and _same(raw, self.template, self._check_all):
            return self._all.unpack_from(raw, 4)
        return None


class RawClock:
    """The bytes of a rosgraph_msgs/Clock at sample k: ``pack(k)``."""

    def __init__(self):
        from rosgraph_msgs.msg import Clock
        tpl = serialize_message(Clock())
        if len(tpl) != 12:
            raise RuntimeError("unexpected serialized Clock layout")
        self._buf = bytearray(tpl)
        self._stamp = struct.Struct(("<" if tpl[1] == 1 else ">") + "iI")

    def pack(self, k: int) -> bytes:
        k = int(k)
        self._stamp.pack_into(self._buf, 4, k // 1000, (k % 1000) * 1_000_000)
        return bytes(self._buf)


def raw_stamp_k(raw: bytes, topic: str) -> int:
    """Sample index of a serialized /clock or /joint_states message, read from the CDR
    bytes: both begin with a builtin_interfaces/Time (sec int32, nanosec uint32) right
    after the 4-byte encapsulation header. Must lie on the 1 ms grid (MessageError);
    LookupError if the bytes are not plain CDR (deserialise them)."""
    if len(raw) < 12:
        raise MessageError(topic, "stamp", f"cannot be read from {len(raw)} bytes")
    kind = raw[1]
    if raw[0] != 0 or kind not in (0, 1):  # not plain CDR (XCDR2 etc.): deserialize
        raise LookupError
    sec, nsec = struct.unpack_from("<iI" if kind == 1 else ">iI", raw, 4)
    q, r = divmod(nsec, 1_000_000)
    if r or sec < 0:
        raise MessageError(topic, "stamp", f"= {sec}.{nsec:09d} s is not a sample time "
                           "on the Ts = 1 ms grid")
    return sec * 1000 + q
