"""rrr_common.raw (raw CDR on the 1 kHz path) against rclpy's serialize_message /
deserialize_message, and rrr_common.qos.with_min_depth.

(In tests/integration because it needs rclpy, not DDS traffic; runs in a second.)
"""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from rrr_common import qos
from rrr_common import topics as T
from rrr_common.msgs import ArrayPacker, JointStatePacker, MessageError, k_to_stamp
from rrr_common.raw import (RawArray, RawClock, RawJointState, array_data, f64_array_data,
                            f64_array_offset, raw_stamp_k)

ARRAY_TOPICS = (T.TAU, T.E, T.CONTROLLER_STATE, T.Q_R, T.P_R)


def _labelled(data, labels) -> Float64MultiArray:
    m = Float64MultiArray(data=list(data))
    m.layout.dim = [MultiArrayDimension(label=lb, size=len(data), stride=len(data))
                    for lb in labels]
    m.layout.data_offset = 7
    return m


# --- Float64MultiArray: any layout ---------------------------------------------------------
def test_f64_array_data_matches_rclpy_for_any_layout():
    rng = np.random.default_rng(0)
    msgs = [ArrayPacker(T.P_R).pack(42, rng.normal(size=9), 1.0),
            ArrayPacker(T.Q_R).pack(2**40, rng.normal(size=9)),
            Float64MultiArray(data=[1.0, math.nan, math.inf]),
            Float64MultiArray(data=[]), Float64MultiArray(data=list(range(10)))]
    for label in ("", "a", "ab", "abc", "abcd", "abcde", "k,q1,q2,q3 [rad]"):
        msgs.append(_labelled([3.0, 4.5], (label, label * 2)))
    for m in msgs:
        raw = serialize_message(m)
        got = f64_array_data(raw)
        assert np.array_equal(np.array(got), np.array(m.data), equal_nan=True)
        assert np.array_equal(array_data(raw, Float64MultiArray), got, equal_nan=True)
        e, pos, count = f64_array_offset(raw)
        assert e == "<" and count == len(m.data) and pos + 8 * count == len(raw)


def test_f64_array_data_error_paths():
    raw = serialize_message(ArrayPacker(T.P_R).pack(42, np.zeros(9), 1.0))
    for bad in (raw[:40], raw[:-8], raw[:12]):
        with pytest.raises(ValueError):
            f64_array_data(bad)
        with pytest.raises(ValueError):   # plain CDR: no fallback to deserialisation
            array_data(bad, Float64MultiArray)
    too_many = raw[:4] + struct.pack("<I", 65) + bytes(8)
    with pytest.raises(ValueError, match="65 layout dimensions"):
        f64_array_data(too_many)
    for not_cdr in (b"\x00\x07\x00\x00" + bytes(20), b"\x01\x01\x00\x00" + bytes(20)):
        with pytest.raises(LookupError):
            f64_array_data(not_cdr)
    with pytest.raises(LookupError):
        f64_array_data(raw[:11])   # too short for a header and a length


def test_array_data_deserialises_what_is_not_plain_cdr(monkeypatch):
    import rrr_common.raw as raw_mod
    seen = []

    def fake(raw, msg_type):
        seen.append((raw, msg_type))
        return Float64MultiArray(data=[5.0, 6.0])

    monkeypatch.setattr(raw_mod, "deserialize_message", fake)
    xcdr2 = b"\x00\x07\x00\x00" + bytes(20)
    assert array_data(xcdr2, Float64MultiArray) == (5.0, 6.0)
    assert seen == [(xcdr2, Float64MultiArray)]


def test_f64_array_data_reads_big_endian_cdr():
    m = _labelled([1.5, -2.25, 1e300], ("ab", "abcde"))
    le = serialize_message(m)
    # the same message in big-endian CDR: swap every 4-byte field, 8-byte for the data
    e, pos, count = f64_array_offset(le)
    be = bytearray(le)
    be[1] = 0
    u32 = struct.Struct("<I")
    off = 4
    (ndim,) = u32.unpack_from(le, off)
    fields = [off]
    off += 4
    for _ in range(ndim):
        (n,) = u32.unpack_from(le, off)
        fields.append(off)
        off += 4 + n
        off += -(off - 4) % 4
        fields += [off, off + 4]
        off += 8
    fields += [off, off + 4]          # data_offset, data length
    for f in fields:
        be[f:f + 4] = le[f:f + 4][::-1]
    for i in range(count):
        a = pos + 8 * i
        be[a:a + 8] = le[a:a + 8][::-1]
    assert f64_array_data(bytes(be)) == tuple(m.data)
    assert f64_array_offset(bytes(be)) == (">", pos, count)


# --- RawArray: the topic's layout ------------------------------------------------------------
@pytest.mark.parametrize("topic", ARRAY_TOPICS, ids=lambda t: t.name)
def test_raw_array_pack_rows_read_match_rclpy(topic):
    ra = RawArray(topic)
    # the same message as rclpy's bytes (which leave the alignment padding uninitialised:
    # the template's padding is zero, so compare what the bytes mean)
    assert deserialize_message(ra.template, topic.type) == ArrayPacker(topic).msg
    assert len(ra.template) == len(serialize_message(ArrayPacker(topic).msg))
    layout = ArrayPacker(topic).msg.layout
    assert layout.dim and layout.dim[0].label   # a layout with labels
    vals = [float(i) + 0.5 for i in range(topic.size - 1)]
    b = ra.pack(77, *vals)
    ref = serialize_message(ArrayPacker(topic).pack(77, vals))
    assert len(b) == len(ref) and ra.read(ref) == (77.0, *vals)  # rclpy's bytes are read too
    m = deserialize_message(b, topic.type)
    assert list(m.data) == [77.0, *vals] and m.layout == layout
    assert ra.read(b) == (77.0, *vals) == f64_array_data(b)
    assert ra.pack(78, *vals) != b and ra.read(b) == (77.0, *vals)  # returned bytes are a copy
    rows = np.arange(3 * topic.size, dtype=float).reshape(3, topic.size)
    msgs = ra.rows(rows)
    assert msgs == [ra.pack(*r) for r in rows.tolist()]
    assert [list(deserialize_message(x, topic.type).data) for x in msgs] == rows.tolist()


def test_raw_array_read_rejects_another_layout():
    ra = RawArray(T.Q_R)
    good = ra.pack(1, *range(9))
    bad = T.Q_R.type()
    bad.data = [1.0] * 10          # no layout
    assert ra.read(serialize_message(bad)) is None
    relabel = ArrayPacker(T.Q_R).pack(1, np.arange(9.0))
    relabel.layout.dim[0].label = "x" * len(relabel.layout.dim[0].label)
    assert ra.read(serialize_message(relabel)) is None
    assert ra.read(good[:-8]) is None
    assert ra.read(b"\x00\x07" + good[2:]) is None   # other encapsulation
    assert ra.read(serialize_message(ArrayPacker(T.TAU).pack(1, [0.0] * 3))) is None


def test_raw_array_errors():
    ra = RawArray(T.TAU)
    with pytest.raises(ValueError, match=r"rows must be \(N, 4\)"):
        ra.rows(np.zeros((2, 3)))
    with pytest.raises(ValueError):
        ra.rows(np.zeros(4))
    with pytest.raises(struct.error):
        ra.pack(1, 0.0, 0.0)       # wrong value count
    with pytest.raises(ValueError, match="not a sample-indexed array topic"):
        RawArray(T.Topic("/x", Float64MultiArray, qos.STREAM, fields=("a",)))


# --- JointState and stamps -------------------------------------------------------------------
def test_raw_joint_state_matches_rclpy():
    js = RawJointState()
    pk = JointStatePacker()
    q = [0.1, -1.5, 2.5]
    raw = serialize_message(pk.pack(12345, q, [1.0] * 3, [2.0] * 3))
    assert js.read(raw) == (12, 345_000_000, *q)
    other = pk.pack(1, q)
    other.header.frame_id = "base"
    assert js.read(serialize_message(other)) is None  # another layout: deserialise it
    short = pk.pack(1, q)
    short.position = [0.1, 0.2]
    assert js.read(serialize_message(short)) is None
    renamed = JointStatePacker(names=("a", "b", "c")).pack(1, q)
    assert js.read(serialize_message(renamed)) is None
    assert js.read(b"\x00\x07" + raw[2:]) is None


def test_raw_joint_state_pack_and_read_all_match_rclpy():
    js = RawJointState()
    pk = JointStatePacker()
    q, qd, tau = [0.1, -1.5, 2.5], [3.0, -4.0, 0.25], [1.5, -2.5, 9.0]
    b = js.pack(98765, q, np.array(qd), tau)
    assert deserialize_message(b, JointState) == pk.pack(98765, q, qd, tau)
    ref = serialize_message(pk.pack(98765, q, qd, tau))
    assert len(b) == len(ref)
    assert js.read_all(ref) == js.read_all(b) == (98, 765_000_000, *q, *qd, *tau)
    no_vel = serialize_message(JointStatePacker(velocity=False).pack(1, q))
    assert js.read_all(no_vel) is None and js.read(no_vel) is None


def test_raw_layout_checks_ignore_the_padding_bytes():
    """rclpy's serializer leaves the alignment padding uninitialised: the layout checks
    must compare only counts and strings (else every message falls back to
    deserialisation), and the templates' own padding is zero (bags get stable bytes)."""
    js = RawJointState()
    ref = bytearray(serialize_message(JointStatePacker().pack(7, [1, 2, 3], [4, 5, 6],
                                                              [7, 8, 9])))
    tpl = js.template
    pads = [i for i in range(12, js.eff) if tpl[i] == 0 and ref[i] == 0]
    # garbage in every byte that is zero in both and not part of a count or the stamp
    meaningful = set()
    for a, b in js._check_all:
        meaningful.update(range(a, b))
    garbage = bytearray(ref)
    for i in pads:
        if i not in meaningful and not any(a <= i < a + 24 for a in (js.pos, js.vel)):
            garbage[i] = 0xA5
    assert garbage != ref
    assert js.read_all(bytes(garbage)) == (0, 7_000_000, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0,
                                           7.0, 8.0, 9.0)
    ra = RawArray(T.TAU)
    pad_tau = [i for i in range(len(ra.template))
               if not any(a <= i < b for a, b in ra._check) and i < ra.offset]
    assert pad_tau and all(ra.template[i] == 0 for i in pad_tau)
    g = bytearray(ra.pack(5, 1.0, 2.0, 3.0))
    for i in pad_tau:
        g[i] = 0x5A
    assert ra.read(bytes(g)) == (5.0, 1.0, 2.0, 3.0)
    g[ra._check[-1][0]] ^= 0xFF  # a count byte: another layout
    assert ra.read(bytes(g)) is None


def test_raw_clock_matches_rclpy():
    rc = RawClock()
    for k in (0, 1, 999, 1000, 123456789):
        c = Clock()
        k_to_stamp(k, c.clock)
        assert deserialize_message(rc.pack(k), Clock) == c
        assert raw_stamp_k(rc.pack(k), "/clock") == k


def test_raw_stamp_k_matches_rclpy():
    for k in (0, 1, 999, 1000, 123456789):
        c = Clock()
        k_to_stamp(k, c.clock)
        assert raw_stamp_k(serialize_message(c), "/clock") == k
        js = JointStatePacker().pack(k, [1, 2, 3], [4, 5, 6], [7, 8, 9])
        raw = serialize_message(js)
        assert raw_stamp_k(raw, "/joint_states") == k
        r = RawJointState().read(raw)
        assert r[0] * 1000 + r[1] // 1_000_000 == k


def test_raw_stamp_k_error_paths():
    c = Clock()
    c.clock.sec, c.clock.nanosec = 3, 500
    with pytest.raises(MessageError, match="not a sample time on the Ts = 1 ms grid"):
        raw_stamp_k(serialize_message(c), "/clock")
    c.clock.sec, c.clock.nanosec = -1, 0
    with pytest.raises(MessageError, match="/clock.*not a sample time"):
        raw_stamp_k(serialize_message(c), "/clock")
    with pytest.raises(MessageError, match="cannot be read from 8 bytes"):
        raw_stamp_k(bytes(8), "/clock")
    with pytest.raises(LookupError):
        raw_stamp_k(b"\x00\x07\x00\x00" + bytes(8), "/clock")
    be = b"\x00\x00\x00\x00" + struct.pack(">iI", 2, 3_000_000)
    assert raw_stamp_k(be, "/clock") == 2003


# --- DiagnosticArray (rrr_common.cdr.diagnostic_array) -----------------------------------
def _diag_msg(sec, nanosec, frame_id, statuses):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    m = DiagnosticArray(status=[DiagnosticStatus(
        level=bytes([lv]), name=n, message=msg, hardware_id=hw,
        values=[KeyValue(key=k, value=v) for k, v in vals]) for lv, n, msg, hw, vals in statuses])
    m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = sec, nanosec, frame_id
    return m


def test_diagnostic_array_bytes_are_the_message_rclpy_serialises():
    """Every string length mod 4 (the padding), empty strings and sequences, non-ASCII
    text, several statuses: deserialised, the bytes give the message built with rclpy,
    and they are as long as rclpy's (Fast DDS leaves padding bytes unset, so the bytes
    themselves may differ there)."""
    from diagnostic_msgs.msg import DiagnosticArray

    from rrr_common.cdr import diagnostic_array

    texts = ["", "a", "ab", "abc", "abcd", "abcde", "héllo µs", "x" * 300]
    cases = [
        (0, 0, "", []),
        (7, 999_999_999, "frame", []),
        (1, 2, "", [(0, "/plant_node", "ok", "rrr_sim", [])]),
        (-3, 5, "ab", [(2, n, m, "", [(k, v) for k in texts for v in texts[:3]])
                       for n, m in zip(texts, reversed(texts))]),
        (1, 2, "", [(1, "/c", "w", "hw", [("k", "")]), (0, "", "", "", [])]),
    ]
    for sec, nanosec, frame, statuses in cases:
        raw = diagnostic_array(sec, nanosec, frame, statuses)
        want = _diag_msg(sec, nanosec, frame, statuses)
        assert deserialize_message(raw, DiagnosticArray) == want, (sec, frame, statuses[:1])
        assert len(raw) == len(serialize_message(want))


# --- QoS depth ----------------------------------------------------------------------------
def test_with_min_depth_never_lowers_the_depth():
    deep = qos.with_min_depth(qos.STREAM, qos.STREAM.depth + 2000)
    assert deep.depth == qos.STREAM.depth + 2000 and deep.reliability == qos.STREAM.reliability
    assert deep.durability == qos.STREAM.durability and deep.history == qos.STREAM.history
    assert qos.with_min_depth(qos.STREAM, 5).depth == qos.STREAM.depth
    assert qos.with_depth(qos.STREAM, 5).depth == 5
