"""CDR bytes of std_msgs/Float64MultiArray, parsed without building a message. ROS-free.

The one parser of these bytes: the nodes' raw path (``rrr_common.raw``), the trial
runner's recorder and the bag analysis (``rrr_bringup.recorder``, ``analysis``: no rclpy
there) all read ``data`` with it. Plain CDR only, either byte order; another
encapsulation raises LookupError (deserialise the message instead), inconsistent bytes
ValueError.
"""
from __future__ import annotations

import struct

__all__ = ["diagnostic_array", "f64_array_data", "f64_array_offset"]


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



# a CDR string is uint32 length (with the NUL), the bytes, the NUL: _NUL_PAD[(len + 1) & 3]
# is the NUL and the zeros that 4-align what follows (a uint32 or another string)
_NUL_PAD = (b"\0", b"\0\0\0\0", b"\0\0\0", b"\0\0")


def _strings(parts: list, texts) -> None:
    """Append CDR strings (each 4-aligned at its start and padded to 4 at its end)."""
    pad = _NUL_PAD
    for text in texts:
        b = text.encode()
        n = len(b) + 1
        parts += (n.to_bytes(4, "little"), b, pad[n & 3])


def diagnostic_array(sec: int, nanosec: int, frame_id: str, statuses) -> bytes:
    """The plain-CDR (little-endian) bytes of a diagnostic_msgs/DiagnosticArray:
    header (stamp ``sec``, ``nanosec``; ``frame_id``) and ``statuses``, each
    ``(level, name, message, hardware_id, [(key, value), ...])``: the message rclpy's
    serialize_message gives (unit-tested: the same message once deserialised; Fast DDS
    leaves its padding bytes unset), without building it (a status of 80 values: about
    25 µs instead of about 200 µs, in a real-time loop's thread)."""
    parts = [b"\0\1\0\0", struct.pack("<iI", sec, nanosec)]
    _strings(parts, (frame_id,))           # 4-aligned from here on
    parts.append(len(statuses).to_bytes(4, "little"))
    after_string = False
    for level, name, message, hardware_id, values in statuses:
        if after_string:  # the octet follows the NUL directly (alignment 1)
            parts[-1] = b"\0"
        pos = sum(map(len, parts)) - 4     # offset in the body
        parts.append(bytes((level,)) + b"\0" * (-(pos + 1) & 3))  # then up to the string
        _strings(parts, (name, message, hardware_id))
        parts.append(len(values).to_bytes(4, "little"))
        _strings(parts, [t for kv in values for t in kv])
        after_string = bool(values)
    out = b"".join(parts)
    if after_string:  # it ends with a string: no padding after its NUL
        return out[:len(out) + 1 - len(parts[-1])]
    return out
