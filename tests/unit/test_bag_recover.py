"""rrr_bringup.bag_recover: a bag whose writer was killed is made readable again, with every
message the writer had checkpointed and nothing else (issue #13 item 3: a readable bag
after any exit).

The reference is independent of the recovery: the same messages read back with rosbags
from a bag that was closed normally."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rrr_bringup import bag_recover
from rrr_bringup.recorder import typestore

N, CHECKPOINT_AT, KILL_AT = 3000, 2000, 2600


def _writer_script(path: Path, kill: bool) -> str:
    """A child process: write N samples of two topics, checkpoint at CHECKPOINT_AT, and
    either SIGKILL itself at KILL_AT (nothing after the checkpoint is closed) or close."""
    return textwrap.dedent(f"""
        import os, signal
        import numpy as np
        from rrr_bringup.recorder import BagWriter, typestore
        ts = typestore()
        F = ts.types["std_msgs/msg/Float64MultiArray"]
        L = ts.types["std_msgs/msg/MultiArrayLayout"]
        def cdr(vals):
            m = F(layout=L(dim=[], data_offset=0), data=np.asarray(vals, dtype=np.float64))
            return bytes(ts.serialize_cdr(m, "std_msgs/msg/Float64MultiArray"))
        class Float64MultiArray: pass
        Float64MultiArray.__module__ = "std_msgs.msg._x"
        b = BagWriter({str(path)!r})
        b.add_topic("/ns/e", Float64MultiArray)
        b.add_topic("/ns/tau", Float64MultiArray)
        for i in range({N}):
            k = 1000 + i
            b.write("/ns/e", k, cdr([k, 1e-3 * i, -2e-3 * i, 0.5]))
            b.write("/ns/tau", k, cdr([k, np.sin(i), np.cos(i), 0.1 * i]))
            if i == {CHECKPOINT_AT}:
                b.checkpoint()
            if {kill} and i == {KILL_AT}:
                os.kill(os.getpid(), signal.SIGKILL)
        b.close()
    """)


def _write(path: Path, kill: bool) -> int:
    r = subprocess.run([sys.executable, "-c", _writer_script(path, kill)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == (-signal.SIGKILL if kill else 0), r.stderr
    return r.returncode


def _messages(bag: Path) -> list[tuple[str, int, bytes]]:
    from rosbags.rosbag2 import Reader
    ts = typestore()
    out = []
    with Reader(bag) as reader:
        for conn, t, raw in reader.messages():
            ts.deserialize_cdr(raw, conn.msgtype)   # every message decodes
            out.append((conn.topic, t, bytes(raw)))
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The messages of a bag written to its end and closed (read with rosbags)."""
    bag = tmp_path_factory.mktemp("ref") / "bag"
    _write(bag, kill=False)
    return bag, _messages(bag)


def test_a_killed_writer_leaves_a_bag_rosbags_refuses_and_recovery_reads_it(tmp_path, reference):
    from rosbags.rosbag2 import Reader
    _, ref = reference
    bag = tmp_path / "bag"
    _write(bag, kill=True)
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(Exception):
        Reader(bag).open()
    r = bag_recover.recover_bag(bag)
    assert r.status == "recovered"
    got = _messages(bag)
    # every message up to the checkpoint, none it had not finished, in order, byte-equal
    want_n = 2 * (CHECKPOINT_AT + 1)
    assert len(got) >= want_n
    assert len(got) <= 2 * (KILL_AT + 1)
    ref_by_topic = {}
    for m in ref:
        ref_by_topic.setdefault(m[0], []).append(m)
    got_by_topic = {}
    for m in got:
        got_by_topic.setdefault(m[0], []).append(m)
    for topic, msgs in got_by_topic.items():
        assert msgs == ref_by_topic[topic][:len(msgs)], topic
        assert len(msgs) >= CHECKPOINT_AT + 1
    assert r.counts == {t: len(v) for t, v in got_by_topic.items()}
    assert (tmp_path / "bag.unclosed").is_dir()    # the original bytes are kept


def test_a_closed_bag_is_left_as_it_is(tmp_path, reference):
    bag_ref, ref = reference
    import shutil
    bag = tmp_path / "bag"
    shutil.copytree(bag_ref, bag)
    before = {p.name: p.read_bytes() for p in bag.iterdir()}
    r = bag_recover.recover_bag(bag)
    assert r.status == "readable"
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before
    assert not (tmp_path / "bag.unclosed").exists()


@pytest.mark.parametrize("frac", [0.05, 0.31, 0.5, 0.77, 0.999])
def test_a_file_cut_anywhere_recovers_a_prefix_of_each_topic(tmp_path, reference, frac):
    """Cut the closed file at an arbitrary byte (a kill or a full disk mid-write): what is
    recovered is, per topic, the first messages as written, and every complete chunk."""
    bag_ref, ref = reference
    mcap = next(bag_ref.glob("*.mcap")).read_bytes()
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag.mcap").write_bytes(mcap[:int(len(mcap) * frac)])
    scan = bag_recover.scan_mcap(bag / "bag.mcap")
    assert not scan.closed and scan.cut
    r = bag_recover.recover_bag(bag)
    got = _messages(bag) if sum(r.counts.values()) else []
    for topic in {m[0] for m in got}:
        mine = [m for m in got if m[0] == topic]
        theirs = [m for m in ref if m[0] == topic]
        assert mine == theirs[:len(mine)]
    assert r.lost_bytes == scan.size - scan.used and r.lost_bytes > 0


def test_recover_trial_rewrites_a_running_summary_as_killed(tmp_path, reference):
    folder = tmp_path / "01_circle_pd"
    bag = folder / "bag"
    folder.mkdir()
    _write(bag, kill=True)
    (folder / "summary.json").write_text(json.dumps(
        {"name": folder.name, "trial_id": 1, "k0": 1000, "n": N, "status": "running",
         "reason": bag_recover.RUNNING_REASON}))
    rc = bag_recover.main([str(tmp_path)])
    assert rc == 0
    s = json.loads((folder / "summary.json").read_text())
    assert s["status"] == "killed" and "rrr-bag-recover" in s["reason"]
    assert CHECKPOINT_AT + 1 <= s["recovered"]["/ns/e"] < N
    assert s["samples"] == 0 and s["analysis"]   # no /q_r, /joint_states: nothing to analyse
    table = json.loads((tmp_path / "summary.json").read_text())
    assert [t["status"] for t in table] == ["killed"]


def test_a_path_that_is_no_bag_is_exit_2_naming_it(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert bag_recover.main([str(tmp_path / "empty")]) == 2
    assert str(tmp_path / "empty") in capsys.readouterr().err
    assert bag_recover.main([str(tmp_path / "nope")]) == 2
