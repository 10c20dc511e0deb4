"""Raw CDR on the per-sample (1 kHz) path: read and write the serialized bytes of the
graph's messages without building Python messages.

rclpy builds a Python message for every received sample and converts one back for every
publish: a JointState costs ~15-60 µs to deserialise, a Float64MultiArray with its
labelled layout ~10-35 µs to publish, against 1-3 µs for the bytes. The messages of one
topic all have the same layout (rrr_common.msgs packers), so their bytes are those of a
template with the numbers at a fixed offset.

- :func:`f64_array_data` / :func:`array_data`: ``data`` of any serialized
  Float64MultiArray (any layout), parsed from the CDR bytes.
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
from rrr_common.msgs import ArrayPacker, JointStatePacker, MessageError

__all__ = ["RawArray", "RawJointState", "array_data", "f64_array_data",
           "f64_array_offset", "raw_stamp_k"]


def f64_array_offset(raw: bytes) -> tuple[str, int, int]:
    """(byte order, offset of data[0], len(data)) of a serialized Float64MultiArray (plain
    CDR, either byte order). LookupError for another encoding (use deserialize_message),
    ValueError if the bytes are inconsistent."""
    if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
        raise LookupError
    e = "<" if raw[1] == 1 else ">"
    u32 = struct.Struct(e + "I").unpack_from
    end = len(raw)
    pos = 4                                   # CDR alignment is relative to this origin
    (ndim,) = u32(raw, pos)
    pos += 4
    if ndim > 64:
        raise ValueError(f"{ndim} layout dimensions")
    for _ in range(ndim):                     # MultiArrayDimension: label, size, stride
        (n_label,) = u32(raw, pos)
        pos += 4 + n_label
        pos += -(pos - 4) % 4
        pos += 8
    pos += 4                                  # data_offset
    if pos + 4 > end:
        raise ValueError("truncated")
    (count,) = u32(raw, pos)
    pos += 4
    pos += -(pos - 4) % 8
    if pos + 8 * count > end:
        raise ValueError(f"data of {count} values does not fit in {end} bytes")
    return e, pos, count


def f64_array_data(raw: bytes) -> tuple:
    """``data`` of a serialized std_msgs/Float64MultiArray as a tuple of floats, read from
    the CDR bytes without building the message (about 1 µs instead of about 18 µs for
    deserialize_message). LookupError / ValueError: see :func:`f64_array_offset`."""
    e, pos, count = f64_array_offset(raw)
    return struct.unpack_from(f"{e}{count}d", raw, pos)


def array_data(raw: bytes, msg_type) -> tuple:
    """:func:`f64_array_data`, or the deserialised message's data if the bytes are not
    plain CDR. ValueError / struct.error for inconsistent bytes."""
    try:
        return f64_array_data(raw)
    except LookupError:
        return tuple(deserialize_message(raw, msg_type).data)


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
        if len(raw) == self.n_bytes and raw.startswith(self.head):
            return self._struct.unpack_from(raw, self.offset)
        return None


_SENTINEL = 1234567.0625  # exact in binary


def _offset_of(raw: bytes, value: float, e: str) -> int:
    i = raw.find(struct.pack(e + "d", value))
    if i < 0 or raw.find(struct.pack(e + "d", value), i + 1) >= 0:
        raise RuntimeError("cannot locate a value in the serialized template")
    return i


class RawJointState:
    """The stamp and positions of a serialized JointState laid out like
    ``rrr_common.msgs.JointStatePacker``'s (names joint1..3, frame_id '', 3 values in
    position, velocity, effort); ``read(raw)`` -> (sec, nanosec, p1, p2, p3) or None
    (another layout or encoding: deserialise it)."""

    def __init__(self):
        pk = JointStatePacker(T.JOINT_NAMES)
        msg = pk.pack(0, q=[_SENTINEL, 2.0, 3.0], qd=[0.0] * 3, tau=[0.0] * 3)
        tpl = serialize_message(msg)
        self.e = "<" if tpl[1] == 1 else ">"
        self.pos = _offset_of(tpl, _SENTINEL, self.e)
        self.enc = tpl[:4]
        self.mid = tpl[12:self.pos]  # frame_id, names, position count: after the stamp
        self.n_bytes = len(tpl)
        self._stamp = struct.Struct(self.e + "iI")
        self._q = struct.Struct(self.e + "3d")

    def read(self, raw: bytes):
        if len(raw) == self.n_bytes and raw[:4] == self.enc and raw[12:self.pos] == self.mid:
            return self._stamp.unpack_from(raw, 4) + self._q.unpack_from(raw, self.pos)
        return None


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
