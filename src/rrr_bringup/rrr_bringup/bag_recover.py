"""Recover the bag of a trial whose runner was killed (SIGKILL, the OOM killer, a crash).

A rosbag2 folder is readable once its writer closed it: ``metadata.yaml`` and the MCAP
summary and footer are written at the close. SIGINT and SIGTERM close it (the runner's
handlers); SIGKILL cannot be caught, and leaves an ``.mcap`` file without its end and no
``metadata.yaml``: ``rosbags`` (and ``ros2 bag``) refuse it. What the file does hold is
every chunk the writer finished: the trial runner finishes one about every
:data:`rrr_bringup.recorder.CHECKPOINT_PERIOD` wall seconds (``BagWriter.checkpoint``), so
a kill loses at most that much of the recording.

:func:`recover` scans the file record by record (the MCAP layout: magic, records of
``opcode u8, length u64, content``; schemas, channels and messages inside chunks), stops at
the first record cut short, and writes what it found into a new, closed bag with ``rosbags``
(the same topics, types, QoS metadata and timestamps). The original folder is kept beside it
as ``bag.unclosed`` (nothing is deleted). The trial's ``summary.json``, which the runner
writes with status ``running`` when the trial starts, is then rewritten from the recovered
bag with status ``killed`` (:mod:`rrr_bringup.analysis`), and the trials folder's table is
rebuilt from every trial's summary.

``ros2 bag reindex`` does the same for a full ROS install; it is not on PyPI, and
``rosbags`` has no reader for an MCAP without its footer, hence this module (ROS-free).

Command line: ``rrr-bag-recover PATH...`` with a bag folder, a trial folder or a trials
folder (every trial in it). Exit 0 if every bag is readable afterwards, 1 if one is not,
2 for a path that is none of these.
"""
from __future__ import annotations

import argparse
import json
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
EXIT_UNREADABLE, EXIT_USAGE = 1, 2
KILLED = "killed"
RUNNING = "running"
RUNNING_REASON = ("the trial runner has not ended this trial: if no runner is at work on it "
                  "any more, it was killed (SIGKILL, a crash); rrr-bag-recover <this folder> "
                  "makes its bag readable and rewrites this summary")


class RecoverError(RuntimeError):
    """The path holds no bag that can be recovered (named in the message)."""


@dataclass
class Scan:
    """What a (possibly truncated) MCAP file holds, in file order."""

    schemas: dict = field(default_factory=dict)    # id -> (name, encoding, data)
    channels: dict = field(default_factory=dict)   # id -> (schema_id, topic, encoding, meta)
    messages: list = field(default_factory=list)   # (channel_id, log_time ns, data)
    chunks: int = 0
    closed: bool = False      # the footer is there (the writer finished)
    size: int = 0
    used: int = 0             # bytes up to the end of the last complete record
    cut: str = ""             # what the scan stopped at, if not the footer


def _u16(b, o):
    return struct.unpack_from("<H", b, o)[0], o + 2


def _u32(b, o):
    return struct.unpack_from("<I", b, o)[0], o + 4


def _u64(b, o):
    return struct.unpack_from("<Q", b, o)[0], o + 8


def _str(b, o):
    n, o = _u32(b, o)
    if o + n > len(b):
        raise ValueError("string past the record's end")
    return bytes(b[o:o + n]).decode(), o + n


def _map(b, o):
    n, o = _u32(b, o)
    end, out = o + n, {}
    while o < end:
        k, o = _str(b, o)
        v, o = _str(b, o)
        out[k] = v
    return out, end


def _records(buf, scan: Scan, top: bool) -> None:
    """Schemas, channels and messages of ``buf`` (a file's data section or a chunk)."""
    o, end = 0, len(buf)
    while o < end:
        if end - o < 9:
            raise EOFError(f"a record header cut short at byte {o}")
        op = buf[o]
        n, = struct.unpack_from("<Q", buf, o + 1)
        body = o + 9
        if body + n > end:
            raise EOFError(f"record 0x{op:02x} at byte {o} cut short ({end - body} of {n} "
                           "bytes)")
        rec = memoryview(buf)[body:body + n]
        if op == OP_SCHEMA:
            sid, p = _u16(rec, 0)
            name, p = _str(rec, p)
            enc, p = _str(rec, p)
            data, p = _str(rec, p)
            scan.schemas[sid] = (name, enc, data)
        elif op == OP_CHANNEL:
            cid, p = _u16(rec, 0)
            sid, p = _u16(rec, p)
            topic, p = _str(rec, p)
            enc, p = _str(rec, p)
            meta, p = _map(rec, p)
            scan.channels[cid] = (sid, topic, enc, meta)
        elif op == OP_MESSAGE:
            cid, _ = _u16(rec, 0)
            t, _ = _u64(rec, 6)
            scan.messages.append((cid, t, bytes(rec[22:])))
        elif op == OP_CHUNK and top:
            p = 8 + 8
            usize, p = _u64(rec, p)
            p += 4  # crc
            comp, p = _str(rec, p)
            csize, p = _u64(rec, p)
            data = bytes(rec[p:p + csize])
            if comp:  # the runner's BagWriter writes uncompressed chunks (rosbags' default)
                raise ValueError(f"chunk at byte {o} is {comp}-compressed: only uncompressed "
                                 "bags (the trial runner's) are recovered here")
            if len(data) != usize:
                raise ValueError(f"chunk at byte {o}: {len(data)} bytes, header says {usize}")
            # a chunk is written whole or not at all: its records are complete
            _records(data, scan, top=False)
            scan.chunks += 1
        elif op == OP_FOOTER and top:
            scan.closed = True
            scan.used = body + n
            return
        if top:
            scan.used = body + n
        o = body + n


def scan_mcap(path: str | Path) -> Scan:
    """Everything complete in the MCAP file ``path``, also if it was cut short."""
    raw = Path(path).read_bytes()
    scan = Scan(size=len(raw))
    if raw[:8] != MAGIC:
        raise RecoverError(f"{path}: not an MCAP file (no MCAP magic at the start)")
    data = raw[8:]
    try:
        _records(data, scan, top=True)
    except (EOFError, ValueError, struct.error) as ex:
        scan.cut = str(ex)
    scan.used += 8
    return scan


def _qos_profiles(meta: dict):
    """rosbags Qos list from a channel's ``offered_qos_profiles`` metadata (YAML)."""
    text = meta.get("offered_qos_profiles", "")
    if not text:
        return []
    from rosbags.rosbag2.storage_mcap import get_qos
    try:
        return get_qos(text.encode())
    except Exception:  # noqa: BLE001 - QoS is metadata only: a bag without it still plays
        return []


def write_bag(scan: Scan, dest: Path) -> dict[str, int]:
    """A new, closed rosbag2 folder ``dest`` (MCAP) with the scan's messages; per-topic
    counts."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from rrr_bringup.recorder import typestore

    ts = typestore()
    counts: dict[str, int] = {}
    with Writer(dest, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for cid, (sid, topic, _enc, meta) in scan.channels.items():
            name = scan.schemas.get(sid, ("",))[0]
            if not name:
                raise RecoverError(f"channel {topic}: no schema in the file")
            conns[cid] = w.add_connection(topic, name, typestore=ts,
                                          offered_qos_profiles=_qos_profiles(meta))
            counts[topic] = 0
        for cid, t, data in scan.messages:
            c = conns.get(cid)
            if c is None:
                continue
            w.write(c, t, data)
            counts[c.topic] += 1
    return counts


@dataclass
class Recovered:
    bag: Path
    status: str             # "readable" (nothing to do) | "recovered"
    counts: dict
    lost_bytes: int = 0
    note: str = ""


def recover_bag(bag: str | Path) -> Recovered:
    """Make the bag folder ``bag`` readable (module doc); the original kept as
    ``<bag>.unclosed``."""
    bag = Path(bag)
    if (bag / "metadata.yaml").exists():
        from rrr_bringup.recorder import read_back_counts
        return Recovered(bag, "readable", read_back_counts(bag))
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise RecoverError(f"{bag}: no metadata.yaml and no .mcap file: not a bag folder")
    if len(files) > 1:
        raise RecoverError(f"{bag}: {len(files)} .mcap files without metadata.yaml: "
                           "recover them one by one")
    scan = scan_mcap(files[0])
    keep = bag.with_name(bag.name + ".unclosed")
    if keep.exists():
        raise RecoverError(f"{keep} exists already (an earlier recovery?): move it away first")
    bag.rename(keep)
    try:
        counts = write_bag(scan, bag)
    except BaseException:
        import shutil
        shutil.rmtree(bag, ignore_errors=True)
        keep.rename(bag)
        raise
    lost = scan.size - scan.used
    note = (f"{sum(counts.values())} messages in {scan.chunks} complete chunks recovered"
            + (f"; the last {lost} bytes (an unfinished record: {scan.cut}) lost" if lost else "")
            + f"; the original file kept in {keep}")
    return Recovered(bag, "recovered", counts, lost, note)


def recover_trial(folder: str | Path) -> Recovered:
    """Recover ``folder``/bag and, if the trial's summary says it was still running,
    rewrite it from the recovered bag with status ``killed``."""
    from rrr_bringup import analysis

    folder = Path(folder)
    r = recover_bag(folder / "bag")
    path = folder / "summary.json"
    try:
        s = json.loads(path.read_text()) if path.exists() else {}
    except ValueError:
        s = {}
    if r.status == "recovered" or s.get("status") == RUNNING:
        meta = {k: v for k, v in s.items()
                if k in ("name", "trial_id", "trajectory", "feedback", "k0", "k_done", "n",
                         "offset", "start_delay", "margin", "namespace", "mode", "seed",
                         "duration_s", "plan_duration_s")}
        meta["status"] = KILLED
        meta["reason"] = ("the trial runner ended without closing this trial (SIGKILL or a "
                          "crash); bag recovered by rrr-bag-recover: " + r.note)
        meta["recovered"] = r.counts   # messages per topic in the recovered bag
        try:
            analysis.analyse_folder(folder, r.bag, meta, plots=False)
        except ValueError as ex:  # nothing of the trial in the bag
            analysis.write_summary(folder, {**meta, "samples": 0, "analysis": str(ex),
                                            "bag": str(r.bag)})
    return r


def _trial_folders(path: Path) -> list[Path]:
    if (path / "bag").is_dir():
        return [path]
    return sorted(p for p in path.iterdir() if p.is_dir() and (p / "bag").is_dir())


def _rebuild_table(out: Path) -> None:
    from rrr_bringup import analysis

    rows = []
    for f in _trial_folders(out):
        try:
            rows.append(json.loads((f / "summary.json").read_text()))
        except (OSError, ValueError):
            continue
    if rows:
        (out / "summary.json").write_text(json.dumps(rows, indent=2,
                                                     default=analysis._json_default) + "\n")
        (out / "summary.md").write_text("# Trials\n\n" + analysis.trial_table(rows))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-bag-recover", description=__doc__.splitlines()[0])
    ap.add_argument("path", nargs="+", help="a bag folder, a trial folder (with bag/) or a "
                    "trials folder (every trial folder in it)")
    args = ap.parse_args(argv)
    rc = 0
    for p in map(Path, args.path):
        if not p.is_dir():
            print(f"rrr-bag-recover: {p}: no such folder", file=sys.stderr)
            return EXIT_USAGE
        try:
            if (p / "metadata.yaml").exists() or list(p.glob("*.mcap")):
                r = recover_bag(p)
                print(f"{r.bag}: {r.status}" + (f" ({r.note})" if r.note else ""))
                continue
            trials = _trial_folders(p)
            if not trials:
                print(f"rrr-bag-recover: {p}: neither a bag folder nor a trial folder nor "
                      "a folder of trials", file=sys.stderr)
                return EXIT_USAGE
            for f in trials:
                try:
                    r = recover_trial(f)
                except RecoverError as ex:
                    print(f"rrr-bag-recover: {ex}", file=sys.stderr)
                    rc = EXIT_UNREADABLE
                    continue
                s = json.loads((f / "summary.json").read_text()) if (f / "summary.json").exists() else {}
                print(f"{f.name}: bag {r.status}, status {s.get('status', '?')}, "
                      f"{s.get('samples', '?')} of {s.get('n', '?')} samples"
                      + (f" ({r.note})" if r.note else ""))
            if trials != [p]:
                _rebuild_table(p)
        except RecoverError as ex:
            print(f"rrr-bag-recover: {ex}", file=sys.stderr)
            rc = EXIT_UNREADABLE
    return rc


if __name__ == "__main__":
    sys.exit(main())
