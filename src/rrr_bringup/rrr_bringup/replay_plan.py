"""The replay plan of ``rrr-replay`` (replay.py): which recorded messages to republish, in
which order, at which time, with which QoS. ROS-free (rosbags and numpy; no rclpy).

- **The bag**: a rosbag2 folder written by the trial runner (recorder.py), or a trial
  folder holding one in ``bag/``. A *trial bag* has the trial's /e or /trial topic (under
  the namespace the analysis detects, :func:`rrr_bringup.analysis._namespace`); the
  messages are read with the analysis's reader (:func:`rrr_bringup.analysis._read_bag`),
  the topic table (types, counts, the recorded publishers' QoS) from the bag's metadata.
- **Selection**: ``topics`` (only these) and ``exclude`` (not these), each a base name
  (``/e``) or a recorded name (``/ns/e``); a name the bag does not hold is an error
  naming it and the bag's topics. A recorded /clock is never republished: the replay
  publishes its own from the message times.
- **Order**: by bag time (sample time t = k·Ts, recorder.py); messages of the same time
  in the bag's topic order (the order the recorder added them), then in recorded order.
  Per topic this is exactly the recorded order.
- **Window** ``start_s`` … ``end_s`` [s of bag time, both inclusive]: t = k·Ts, so
  ``start_s=3.5`` is sample 3500. A latched topic (TRANSIENT_LOCAL) gets its latest
  message before ``start_s`` first, at ``start_s`` (what a late joiner of the live graph
  would have received).
- **/clock**: published before the first message of each distinct time, with that
  time; none between (time stands still where nothing was recorded).
- **Pacing** (:class:`Pacer`): message i is due at wall time w0 + (t_i − t_0)/rate; a
  replay that falls behind publishes at once (late, never dropped).
- **Fast mode** (:class:`AckWindow`, :func:`replay_qos`): RELIABLE writers, and a
  writer waits until every matched reader acknowledged its messages before its history
  could overwrite an unacknowledged one (docs/trials.md, "Replaying a trial").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rrr_bringup import analysis
from rrr_bringup.recorder import NS_PER_SAMPLE

CLOCK_TOPIC = "/clock"
TRIAL_TOPICS = ("/e", "/trial")
"""Base topics of which a trial bag holds at least one (the analysis needs either)."""
FAST_DEPTH = 1000
"""[messages] History depth of a VOLATILE writer in fast mode (at least its recorded one):
how many messages it publishes before it waits for its readers' acknowledgements. A
VOLATILE writer gives late joiners nothing, so the depth changes nothing else; latched
(TRANSIENT_LOCAL) writers keep their recorded depth (late joiners get what they would
from the live graph)."""


class ReplayError(ValueError):
    """The bag or an option cannot be replayed (rrr-replay exits 2 with this text)."""


@dataclass(frozen=True)
class QosSpec:
    """A writer's QoS, by policy: RELIABLE or not, TRANSIENT_LOCAL or VOLATILE, history."""

    reliable: bool = True
    transient_local: bool = False
    depth: int = 10
    keep_all: bool = False

    @classmethod
    def from_names(cls, history, depth, reliability, durability) -> "QosSpec":
        """From policy names or enums with these names (rosbags and rclpy alike):
        ``KEEP_ALL``, ``BEST_EFFORT``, ``TRANSIENT_LOCAL``; anything else is KEEP_LAST,
        RELIABLE, VOLATILE."""
        name = lambda v: str(getattr(v, "name", v)).upper()  # noqa: E731
        return cls(reliable=name(reliability) != "BEST_EFFORT",
                   transient_local=name(durability) == "TRANSIENT_LOCAL",
                   depth=max(int(depth), 1), keep_all=name(history) == "KEEP_ALL")


def replay_qos(qos: QosSpec, fast: bool) -> QosSpec:
    """The replay writer's QoS: the recorded one; in fast mode RELIABLE, and a VOLATILE
    writer at least :data:`FAST_DEPTH` deep."""
    if not fast:
        return qos
    depth = qos.depth if qos.transient_local else max(qos.depth, FAST_DEPTH)
    return QosSpec(reliable=True, transient_local=qos.transient_local, depth=depth,
                   keep_all=qos.keep_all)


@dataclass
class BagTopic:
    """One recorded topic: its recorded (resolved) name, base name, type, message count and
    the QoS its publisher offered (None if the bag does not say)."""

    name: str
    base: str
    msgtype: str
    count: int
    qos: QosSpec | None = None


@dataclass
class TrialBag:
    """A trial bag's topic table (from its metadata; messages: :func:`build_plan`)."""

    path: Path
    namespace: str
    topics: dict = field(default_factory=dict)   # recorded name -> BagTopic, bag order
    start_ns: int = 0
    end_ns: int = 0

    def topic_list(self) -> str:
        return ", ".join(f"{t.name} ({t.count})" for t in self.topics.values()) or "none"


def resolve_bag_path(path) -> Path:
    """The rosbag2 folder of ``path``: the folder itself (with metadata.yaml), or the
    ``bag/`` folder of a trial folder. ReplayError naming what is missing."""
    p = Path(path)
    if not p.exists():
        raise ReplayError(f"{p}: no such file or directory (expected a trial bag folder with "
                          "metadata.yaml, or a trial folder with bag/)")
    if p.is_file() and p.suffix in (".mcap", ".db3", ".yaml"):
        p = p.parent
    if (p / "metadata.yaml").exists():
        return p
    if (p / "bag" / "metadata.yaml").exists():
        return p / "bag"
    for d in (p, p / "bag"):
        if any(d.glob("*.mcap")):  # a writer that never closed it (killed runner, crash)
            raise ReplayError(f"{d}: an MCAP file without metadata.yaml: its writer never "
                              f"closed it (a killed runner?); `rrr-bag-recover {p}` makes it "
                              "readable")
    raise ReplayError(f"{p}: not a rosbag2 folder (no metadata.yaml in it or in {p / 'bag'})")


def open_bag(path) -> TrialBag:
    """The topic table of the trial bag at ``path`` (:func:`resolve_bag_path`).
    ReplayError if it cannot be read or is not a trial bag (no /e and no /trial)."""
    from rosbags.rosbag2 import Reader

    p = resolve_bag_path(path)
    try:
        with Reader(p) as reader:
            conns = list(reader.connections)
            start, end = int(reader.start_time), int(reader.end_time)
            count = int(reader.message_count)
    except Exception as ex:  # rosbags raises ReaderError, OSError, KeyError, ...
        raise ReplayError(f"{p}: cannot read the bag: {ex}") from None
    ns = analysis._namespace([c.topic for c in conns])
    bag = TrialBag(path=p, namespace=ns, start_ns=start if count else 0,
                   end_ns=end - 1 if count else 0)
    for c in conns:
        if c.topic in bag.topics:   # one topic, several connections: one row
            bag.topics[c.topic].count += int(c.msgcount)
            continue
        offered = list(getattr(getattr(c, "ext", None), "offered_qos_profiles", None) or [])
        qos = None
        if offered:
            q = offered[0]
            qos = QosSpec.from_names(q.history, q.depth, q.reliability, q.durability)
        base = c.topic[len(ns):] if ns and c.topic.startswith(ns + "/") else c.topic
        bag.topics[c.topic] = BagTopic(c.topic, base, c.msgtype, int(c.msgcount), qos)
    bases = {t.base for t in bag.topics.values()}
    if not bases & set(TRIAL_TOPICS):
        raise ReplayError(f"{p}: not a trial bag (no {' and no '.join(TRIAL_TOPICS)} topic; "
                          f"the bag has: {bag.topic_list()})")
    if not count:
        raise ReplayError(f"{p}: the bag holds no messages (topics: {bag.topic_list()})")
    return bag


def _lookup(bag: TrialBag, name: str, what: str) -> list[str]:
    """Recorded names matching ``name`` (a recorded or a base name; a missing leading
    slash is added)."""
    n = name if name.startswith("/") else "/" + name
    hits = [t.name for t in bag.topics.values() if n in (t.name, t.base)]
    if not hits:
        raise ReplayError(f"{what} {name}: the bag {bag.path} has no such topic (it has: "
                          f"{bag.topic_list()})")
    return hits


def select_topics(bag: TrialBag, topics=None, exclude=None) -> list[str]:
    """Recorded names to replay, in the bag's topic order: ``topics`` (default all) minus
    ``exclude``, never a recorded /clock. ReplayError naming an unknown topic, or if
    nothing is left."""
    want = None
    if topics:
        want = {h for n in topics for h in _lookup(bag, n, "--topics")}
    drop = {h for n in (exclude or ()) for h in _lookup(bag, n, "--exclude")}
    if want is not None and CLOCK_TOPIC in want:
        raise ReplayError(f"--topics {CLOCK_TOPIC}: the replay publishes its own /clock from "
                          "the message times; the recorded one is not republished")
    out = [t.name for t in bag.topics.values()
           if (want is None or t.name in want) and t.name not in drop and t.name != CLOCK_TOPIC]
    if not out:
        raise ReplayError(f"{bag.path}: no topic left to replay (selected: "
                          f"{sorted(want) if want is not None else 'all'}, excluded: "
                          f"{sorted(drop)})")
    return out


def seconds_to_ns(value, what: str) -> int | None:
    """``value`` [s] (None: unset) as ns; ReplayError unless finite and >= 0."""
    if value is None:
        return None
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise ReplayError(f"{what} {value!r}: expected seconds of bag time >= 0 (t = k·Ts)")
    return int(round(v * 1e9))


@dataclass
class Plan:
    """What to publish, in order: message i of topic ``names[topic[i]]`` with bytes
    ``data[i]`` at bag time ``t_ns[i]``; ``clock[i]``: publish /clock ``t_ns[i]`` first."""

    names: list
    t_ns: np.ndarray
    topic: np.ndarray
    data: list
    clock: np.ndarray
    prelude: int = 0   # latched messages from before the window, first, at its start

    def __len__(self) -> int:
        return len(self.data)

    @property
    def t0(self) -> int:
        return int(self.t_ns[0])

    @property
    def t1(self) -> int:
        return int(self.t_ns[-1])

    def counts(self) -> dict:
        """Messages per topic (recorded name)."""
        c = np.bincount(self.topic, minlength=len(self.names))
        return {n: int(c[i]) for i, n in enumerate(self.names)}

    def clock_times(self) -> np.ndarray:
        """The /clock values [ns] in the order they are published."""
        return self.t_ns[self.clock]

    def wall_offsets(self, rate: float) -> np.ndarray:
        """Seconds after the start at which each message is due at ``rate``."""
        return (self.t_ns - self.t0) / 1e9 / float(rate)


def build_plan(bag: TrialBag, names, start_s=None, end_s=None) -> Plan:
    """The plan of the recorded topics ``names`` (:func:`select_topics`) in the window
    ``start_s`` … ``end_s`` (module doc). ReplayError if the window holds no message."""
    start, end = seconds_to_ns(start_s, "--start"), seconds_to_ns(end_s, "--end")
    if start is not None and end is not None and end < start:
        raise ReplayError(f"--end {float(end_s):g} s is before --start {float(start_s):g} s")
    names = list(names)
    topics = [bag.topics[n] for n in names]
    try:
        ns, raw, _ts = analysis._read_bag(bag.path, {t.base for t in topics})
    except ValueError as ex:
        raise ReplayError(str(ex)) from None
    ts, tp, seq, data = [], [], [], []
    pre_t, pre_tp, pre_data = [], [], []
    for j, t in enumerate(topics):
        msgs = [m for m in raw.get(t.base, ()) if m[1] == t.msgtype]
        if not msgs:
            continue
        tt = np.fromiter((m[0] for m in msgs), dtype=np.int64, count=len(msgs))
        inw = np.ones(len(msgs), dtype=bool)
        if start is not None:
            inw &= tt >= start
        if end is not None:
            inw &= tt <= end
        idx = np.flatnonzero(inw)
        ts.append(tt[idx])
        tp.append(np.full(idx.size, j))
        seq.append(idx)
        data.extend(_as_bytes(msgs[i][2]) for i in idx)
        if start is not None and t.qos is not None and t.qos.transient_local:
            before = np.flatnonzero(tt < start)
            if before.size:
                pre_t.append(start)
                pre_tp.append(j)
                pre_data.append(_as_bytes(msgs[before[-1]][2]))
    t_all = np.concatenate(ts) if ts else np.empty(0, dtype=np.int64)
    if t_all.size == 0:
        span = (f"{bag.start_ns / 1e9:.3f} … {bag.end_ns / 1e9:.3f} s "
                f"(samples {bag.start_ns // NS_PER_SAMPLE} … {bag.end_ns // NS_PER_SAMPLE})")
        which = ", ".join(names) if len(names) <= 4 else f"the {len(names)} selected topics"
        raise ReplayError(f"{bag.path}: no message of {which} in the window "
                          f"{_fmt_s(start_s, 'start')} … {_fmt_s(end_s, 'end')} s (--start, "
                          f"--end); the bag spans {span}")
    tp_all, seq_all = np.concatenate(tp), np.concatenate(seq)
    order = np.lexsort((seq_all, tp_all, t_all))
    t_all, tp_all = t_all[order], tp_all[order]
    data = [data[i] for i in order]
    if pre_data:
        t_all = np.concatenate([np.asarray(pre_t, dtype=np.int64), t_all])
        tp_all = np.concatenate([np.asarray(pre_tp), tp_all])
        data = pre_data + data
    clock = np.ones(t_all.size, dtype=bool)
    clock[1:] = t_all[1:] != t_all[:-1]
    return Plan(names=names, t_ns=t_all, topic=tp_all.astype(np.int64), data=data,
                clock=clock, prelude=len(pre_data))


def _as_bytes(b) -> bytes:
    return b if isinstance(b, bytes) else bytes(b)


def _fmt_s(v, default: str) -> str:
    return default if v is None else f"{float(v):g}"


class Pacer:
    """Message times -> wall times at ``rate`` (a multiple of real time): the message of
    bag time ``t_ns`` is due at ``w0 + (t_ns - t0_ns) / 1e9 / rate``."""

    def __init__(self, rate: float, t0_ns: int, w0: float):
        rate = float(rate)
        if not (math.isfinite(rate) and rate > 0):
            raise ReplayError(f"--rate {rate!r}: expected a multiple of real time > 0 "
                              "(1.0 = real time; --fast for as fast as possible)")
        self.rate, self.t0, self.w0 = rate, int(t0_ns), float(w0)

    def due(self, t_ns: int) -> float:
        return self.w0 + (int(t_ns) - self.t0) / 1e9 / self.rate


class AckWindow:
    """Fast mode's flow control: writer j publishes at most ``depths[j]`` messages between
    two waits for its readers' acknowledgements (:meth:`needs_wait` before a publish,
    :meth:`sent` after it, :meth:`acked` after a wait), so its KEEP_LAST history never
    overwrites a message a reliable reader has not acknowledged."""

    def __init__(self, depths):
        self.depth = [max(int(d), 1) for d in depths]
        self.unacked = [0] * len(self.depth)

    def needs_wait(self, j: int) -> bool:
        return self.unacked[j] >= self.depth[j]

    def sent(self, j: int) -> None:
        self.unacked[j] += 1

    def acked(self, j: int) -> None:
        self.unacked[j] = 0


def progress_line(t_ns: int, done: int, total: int, t0_ns: int, t1_ns: int,
                  speed: float | None = None) -> str:
    """``[replay] t 3.512 s (k 3512), 45.2 %, 12345/27000 messages, 1.00x real time``:
    the bag time reached, the share of the window's time span, messages published, and
    the replay's speed (bag seconds per wall second)."""
    span = t1_ns - t0_ns
    pct = 100.0 if span <= 0 else 100.0 * (t_ns - t0_ns) / span
    line = (f"[replay] t {t_ns / 1e9:.3f} s (k {t_ns // NS_PER_SAMPLE}), {pct:5.1f} %, "
            f"{done}/{total} messages")
    if speed is not None:
        line += f", {speed:.2f}x real time"
    return line
