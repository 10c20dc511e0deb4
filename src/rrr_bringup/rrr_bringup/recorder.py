"""Write a trial's messages to a rosbag2 folder (MCAP storage) with ``rosbags``.

The trial runner subscribes with ``raw=True`` and hands the serialised CDR bytes here;
they go into the bag unchanged when ``rosbags`` decodes them. The one known exception
(docs/method.md §8): rclpy's CDR of a JointState with an EMPTY velocity or effort array does not
decode in rosbags ("CDR message size mismatch"). The plant publishes all three arrays
filled, so its bytes pass; but the writer does not rely on that: every topic's first
message, and each message of a size not seen before on that topic, is test-decoded with
the typestore, and a topic whose bytes fail is re-serialised with the typestore from
then on (rclpy deserialise -> rosbags message -> ``typestore.serialize_cdr``).

Bag timestamps are sample time: t = k·Ts in ns (sim time), so a replay lines up with
/clock. Sample-indexed messages carry their own k (JointState ``header.stamp``,
Float64MultiArray ``data[0]``); read here straight from the CDR bytes (about 1 µs)
instead of deserialising. Event topics (/trial, /schedule, /homing/state,
/plant/status, /trial/status, /controller/status, /tau_ff, /u_ilc) are stamped by the
caller with the sample they refer to (the feedforwards: the latest sample).

No rclpy at import time (the re-serialise path imports it lazily), so the writer and the
CDR helpers are unit-testable without ROS.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from rrr_common.cdr import f64_array_data, f64_array_offset
from rrr_common.protocol import NS_PER_SAMPLE

_TYPESTORE = None

CHECKPOINT_PERIOD = 0.5
"""[s] wall time between two :meth:`BagWriter.checkpoint` calls of the trial runner: a runner
killed (SIGKILL) loses at most about this much of its recording, the rest is recovered by
``rrr-bag-recover`` (rrr_bringup.bag_recover). A checkpoint costs one MCAP chunk record
(about 100 bytes of index) and a write() system call."""


def typestore():
    """The ROS 2 Jazzy typestore of rosbags (built once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


class RecorderError(RuntimeError):
    """The bag cannot be written (path exists, unknown topic, ...)."""


# --- sample index from CDR bytes ------------------------------------------------------------
_U32 = struct.Struct("<I")
_I32U32 = struct.Struct("<iI")
_D3 = struct.Struct("<3d")


def k_of_joint_state(buf) -> int:
    """k of a CDR JointState: header.stamp (sec, nanosec) follow the 4-byte encapsulation."""
    sec, nsec = _I32U32.unpack_from(buf, 4)
    return sec * 1000 + nsec // NS_PER_SAMPLE


def joint_state_fields(buf):
    """(sec, nanosec, position, velocity, effort) (tuples) of a little-endian CDR
    JointState, read straight from the bytes (alignment relative to the payload at byte
    4); raises if the bytes do not hold one. Several times faster than the typestore."""
    if bytes(buf[0:2]) != b"\x00\x01":
        raise ValueError("not little-endian CDR")
    sec, nsec = _I32U32.unpack_from(buf, 4)
    (slen,) = _U32.unpack_from(buf, 12)                  # header.frame_id
    pos = 16 + slen
    pos += -(pos - 4) % 4
    (cnt,) = _U32.unpack_from(buf, pos)                  # name: sequence<string>
    pos += 4
    for _ in range(cnt):
        pos += -(pos - 4) % 4
        (slen,) = _U32.unpack_from(buf, pos)
        pos += 4 + slen
    arrays = []
    for _ in range(3):                                   # position, velocity, effort
        pos += -(pos - 4) % 4
        (cnt,) = _U32.unpack_from(buf, pos)
        pos += 4
        if cnt:
            pos += -(pos - 4) % 8
        if pos + 8 * cnt > len(buf):
            raise ValueError(f"{cnt} values announced, {len(buf) - pos} bytes left")
        arrays.append(_D3.unpack_from(buf, pos) if cnt == 3 else
                      struct.unpack_from(f"<{cnt}d", buf, pos))
        pos += 8 * cnt
    return (sec, nsec, *arrays)


def k_of_float64_array(buf) -> int:
    """k = data[0] of a sample-indexed CDR Float64MultiArray (-1 if data is empty);
    rrr_common.cdr parses the bytes (LookupError / ValueError if they are not one)."""
    e, pos, n = f64_array_offset(buf)
    if n == 0:
        return -1
    return int(struct.unpack_from(e + "d", buf, pos)[0])


def float64_array_values(buf) -> tuple[float, ...]:
    """All of data of a CDR Float64MultiArray (for low-rate messages: /schedule, ...)."""
    return f64_array_data(buf)


# --- rclpy message -> rosbags message (the re-serialise fallback) ----------------------------
def ros_type_name(msg_type) -> str:
    """'sensor_msgs/msg/JointState' of an rclpy message class."""
    pkg = msg_type.__module__.split(".")[0]
    return f"{pkg}/msg/{msg_type.__name__}"


def to_rosbags(msg, ts=None):
    """A rosbags (typestore) message equal to the rclpy message ``msg``."""
    import numpy as np

    ts = ts or typestore()
    cls = ts.types[ros_type_name(type(msg))]
    kwargs = {}
    for name, ftype in msg.get_fields_and_field_types().items():
        v = getattr(msg, name)
        if hasattr(v, "get_fields_and_field_types"):
            kwargs[name] = to_rosbags(v, ts)
        elif isinstance(v, (list, tuple)) and v and hasattr(v[0], "get_fields_and_field_types"):
            kwargs[name] = [to_rosbags(x, ts) for x in v]
        elif ftype.startswith("sequence<") or "[" in ftype:
            base = ftype.split("<", 1)[-1].split("[", 1)[0].rstrip(">").split(",")[0]
            if base == "string":
                kwargs[name] = list(v)
            else:
                dt = {"double": np.float64, "float": np.float32, "int8": np.int8,
                      "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16,
                      "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
                      "uint64": np.uint64, "boolean": np.bool_, "octet": np.uint8}.get(base)
                kwargs[name] = np.asarray(v, dtype=dt) if dt is not None else list(v)
        else:
            kwargs[name] = v
    return cls(**kwargs)


# --- QoS of the recorded publishers (metadata only: ros2 bag play offers these) ---------------
def qos_of(profile) -> Qos:
    """rosbags Qos of an rclpy QoSProfile (history, depth, reliability, durability)."""
    from_name = lambda enum, v, default: getattr(enum, getattr(v, "name", ""), default)  # noqa: E731
    zero = QosTime(0, 0)
    return Qos(history=from_name(QosHistory, profile.history, QosHistory.KEEP_LAST),
               depth=int(profile.depth),
               reliability=from_name(QosReliability, profile.reliability,
                                     QosReliability.RELIABLE),
               durability=from_name(QosDurability, profile.durability, QosDurability.VOLATILE),
               deadline=zero, lifespan=zero, liveliness=QosLiveliness.AUTOMATIC,
               liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)


# --- the writer ------------------------------------------------------------------------------
@dataclass
class _Conn:
    topic: str
    msgtype: str
    rclpy_type: object
    conn: object
    count: int = 0
    sizes: set = field(default_factory=set)
    reserialise: bool = False
    first_k: int | None = None
    last_k: int | None = None


class BagWriter:
    """A rosbag2 folder (MCAP) being written: ``add_topic`` then ``write`` then ``close``.

    ``write(topic, k, data)`` stores ``data`` (CDR bytes) at t = k·Ts. Safe to call
    ``close`` more than once; the bag is readable after it (also after an abort).
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.exists():
            raise RecorderError(f"bag folder {self.path} exists already (rosbags writes a new "
                                "folder; choose another --out or remove it)")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.ts = typestore()
        self.writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns: dict[str, _Conn] = {}
        self.closed = False
        self.reserialised: list[str] = []

    def add_topic(self, topic: str, rclpy_type, qos=None) -> None:
        """Register ``topic`` (its resolved name) with its rclpy message class."""
        msgtype = ros_type_name(rclpy_type)
        offered = [qos_of(qos)] if qos is not None else []
        conn = self.writer.add_connection(topic, msgtype, typestore=self.ts,
                                          offered_qos_profiles=offered)
        self.conns[topic] = _Conn(topic, msgtype, rclpy_type, conn)

    def _decodes(self, c: _Conn, data) -> bool:
        try:
            self.ts.deserialize_cdr(bytes(data), c.msgtype)
            return True
        except Exception:  # rosbags raises several types for malformed CDR
            return False

    def _reserialise(self, c: _Conn, data) -> bytes:
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(bytes(data), c.rclpy_type)
        return bytes(self.ts.serialize_cdr(to_rosbags(msg, self.ts), c.msgtype))

    def write(self, topic: str, k: int, data) -> None:
        """Write CDR ``data`` of ``topic`` at sample ``k`` (timestamp k·Ts ns)."""
        c = self.conns.get(topic)
        if c is None:
            raise RecorderError(f"topic {topic} was not added to the bag")
        if self.closed:
            return
        if c.reserialise:
            data = self._reserialise(c, data)
        else:
            n = len(data)
            if n not in c.sizes:
                c.sizes.add(n)
                if not self._decodes(c, data):
                    c.reserialise = True
                    self.reserialised.append(topic)
                    data = self._reserialise(c, data)
        self.writer.write(c.conn, int(k) * NS_PER_SAMPLE, data)
        c.count += 1
        if c.first_k is None:
            c.first_k = int(k)
        c.last_k = int(k)

    def checkpoint(self) -> None:
        """Finish the MCAP chunk being filled and hand the file's bytes to the OS, so a
        process killed after this leaves them on disk (recoverable: rrr_bringup.bag_recover).
        rosbags finishes a chunk only at 1 MiB (about 1.5 s of a trial's streams) and keeps
        it in its process; its MCAP storage has no public flush, so this reaches into it
        (``storage.close_chunk``, ``storage.bio``) and does nothing where those are absent."""
        st = getattr(self.writer, "storage", None)
        chunk = getattr(st, "chunk", None)
        if self.closed or st is None or chunk is None or not hasattr(st, "close_chunk"):
            return
        if chunk.bio.tell():
            st.close_chunk()
        st.bio.flush()

    def counts(self) -> dict[str, int]:
        return {t: c.count for t, c in self.conns.items()}

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.writer.close()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_back_counts(path: str | Path) -> dict[str, int]:
    """Decode every message of the bag with rosbags; per-topic counts (raises if one fails)."""
    from rosbags.rosbag2 import Reader

    ts = typestore()
    counts: dict[str, int] = {}
    with Reader(path) as reader:
        for conn, _t, raw in reader.messages():
            ts.deserialize_cdr(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts
