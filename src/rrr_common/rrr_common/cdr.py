"""CDR bytes of std_msgs/Float64MultiArray, parsed without building a message. ROS-free.

The one parser of these bytes: the nodes' raw path (``rrr_common.raw``), the trial
runner's recorder and the bag analysis (``rrr_bringup.recorder``, ``analysis``: no rclpy
there) all read ``data`` with it. Plain CDR only, either byte order; another
encapsulation raises LookupError (deserialise the message instead), inconsistent bytes
ValueError.
"""
from __future__ import annotations

import struct

__all__ = ["f64_array_data", "f64_array_offset"]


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
