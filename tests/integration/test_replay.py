"""rrr-replay over real DDS (localhost): a real trial's bag, replayed, is the trial again.

One short circle trial is run with the full graph and the trial runner (test_graph's
helper); its bag is then replayed with ``rrr-replay`` into a subscriber in this process
(``rrr_common.testing.recorder.Recorder``, raw CDR bytes, deep reader history):

- ``--fast``: every topic receives exactly the recorded bytes in the recorded order;
  /clock ticks once per distinct recorded time, in order; the replayed streams, written
  into a new bag with the project's recorder (BagWriter) and analysed
  (``analysis.analyse_folder``), reproduce the trial's summary exactly (RMS and max of
  the joint and tip errors, completeness, ownership) and its /e and encoder angles bit
  for bit. The same capture with one /e message dropped does not (the check can fail).
- ``--rate 4 --topics /e /trial --start --end --wait``: the /e messages of the window
  and, first, the latched /trial recorded before it.
- SIGTERM mid-replay: exit 143, where it stopped on stderr.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from rrr_bringup import analysis
from rrr_bringup.recorder import BagWriter, float64_array_values, k_of_float64_array, \
    k_of_joint_state
from rrr_bringup.trial_streams import EVENTS, STREAMS
from rrr_common import topics as T
from rrr_common.testing.recorder import Recorder
from test_graph import _run_one

BIN = Path(sys.executable).parent
MS = 1_000_000
COMPARED = ("samples", "joint_error", "tip_error", "tip_error_true", "saturation", "complete",
            "k0", "n", "ownership", "streams", "rejected", "duplicates")


@pytest.fixture(scope="module")
def trial(request, tmp_path_factory):
    """A finished short circle trial: (result, its namespace)."""
    ns = f"/it{os.getpid()}_replay"
    res, _ = _run_one(request, ns, "trial", tmp_path_factory.mktemp("replay"))
    assert res.status == "finished", res.reason
    assert res.summary["complete"], res.summary.get("missing")
    return res, ns


def _bag_messages(bag):
    """{topic: [(t, bytes)]} of the bag, read with rosbags directly (not the replay's code)."""
    from rosbags.rosbag2 import Reader

    out: dict[str, list] = {}
    with Reader(bag) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, bytes(raw)))
    return out


def _replay(args, timeout=180):
    return subprocess.run([str(BIN / "rrr-replay"), *map(str, args)], capture_output=True,
                          text=True, timeout=timeout)


def _wait_counts(rec, want, timeout: float = 60.0) -> None:
    """Until the recorder's thread has taken ``want`` = [(Topic, messages)] (acknowledged
    by its DDS reader is not yet taken by the thread); the test then checks the counts."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and any(rec.count(t) < n for t, n in want):
        time.sleep(0.05)


def _clock_ns(raws) -> list[int]:
    from rclpy.serialization import deserialize_message
    from rosgraph_msgs.msg import Clock

    out = []
    for b in raws:
        c = deserialize_message(b, Clock).clock
        out.append(c.sec * 1_000_000_000 + c.nanosec)
    return out


def _write_capture(path, ns, raw: dict, drop_e: int | None = None) -> None:
    """The replayed streams and /trial, /schedule into a new bag (the project's recorder),
    each at its own sample: a stream's k from its bytes, /trial at k0, /schedule at k_from
    (as the trial runner stamps them). ``drop_e``: leave out that /e message."""
    bag = BagWriter(path)
    for t in (*STREAMS, T.TRIAL, T.SCHEDULE):
        if raw.get(t.name):
            bag.add_topic(ns + t.name, t.type, t.qos)
    for t in STREAMS:
        kf = k_of_joint_state if t.type.__name__ == "JointState" else k_of_float64_array
        for i, b in enumerate(raw.get(t.name, ())):
            if t.name == T.E.name and i == drop_e:
                continue
            bag.write(ns + t.name, kf(b), b)
    for t, field in ((T.TRIAL, 1), (T.SCHEDULE, 0)):
        for b in raw.get(t.name, ()):
            bag.write(ns + t.name, int(float64_array_values(b)[field]), b)
    bag.close()


def test_fast_replay_reproduces_the_trial_exactly(trial, tmp_path):
    res, ns = trial
    recorded = _bag_messages(res.bag)
    topics = [*STREAMS, *EVENTS, T.CLOCK]
    with Recorder(topics, namespace=ns, name="replay_capture") as rec:
        out = _replay([res.bag, "--fast"])
        assert out.returncode == 0, out.stderr
        n_clock = len({t for msgs in recorded.values() for t, _b in msgs})
        _wait_counts(rec, [(t, n_clock if t is T.CLOCK else len(recorded.get(ns + t.name, ())))
                           for t in topics])
        raw = {t.name: rec.raw(t) for t in topics}
    assert "[replay] done" in out.stderr and "100.0 %" in out.stderr, out.stderr

    # every topic: exactly the recorded bytes, in the recorded order
    names = {ns + t.name: t.name for t in (*STREAMS, *EVENTS)}
    assert set(recorded) <= set(names), f"bag topics not captured: {set(recorded) - set(names)}"
    for full, base in names.items():
        want = [b for _t, b in recorded.get(full, ())]
        got = raw[base]
        assert len(got) == len(want), f"{full}: {len(got)} messages replayed, {len(want)} recorded"
        assert got == want, f"{full}: first differing message {next(i for i, (a, b) in enumerate(zip(got, want)) if a != b)}"
    # /clock: each distinct recorded time once, in order
    times = sorted({t for msgs in recorded.values() for t, _b in msgs})
    assert _clock_ns(raw[T.CLOCK.name]) == times

    # the replayed trial, recorded and analysed again: the same summary, bit for bit
    again = tmp_path / "again"
    _write_capture(again / "bag", ns, raw)
    s = analysis.analyse_folder(again, plots=False)
    for key in COMPARED:
        assert s[key] == res.summary[key], f"{key}: replayed {s[key]}, recorded {res.summary[key]}"
    a, b = analysis.load_bag(res.bag), analysis.load_bag(again / "bag")
    assert np.isfinite(b.e).all() and np.array_equal(a.e, b.e)
    assert np.array_equal(a.arrays["js_q"], b.arrays["js_q"])

    # the check can fail: one /e message fewer changes the result
    dropped = tmp_path / "dropped"
    _write_capture(dropped / "bag", ns, raw, drop_e=len(raw[T.E.name]) // 2)
    d = analysis.analyse_folder(dropped, plots=False)
    assert d["samples"] == res.summary["samples"] - 1 and d["complete"] is False
    assert d["joint_error"] != res.summary["joint_error"]


def test_paced_replay_of_a_window_and_topics(trial):
    res, ns = trial
    recorded = _bag_messages(res.bag)
    k0 = res.k0
    lo, hi = (k0 + 1000) * MS, (k0 + 1300) * MS
    with Recorder([T.E, T.TRIAL, T.Q_R, T.CLOCK], namespace=ns, name="replay_paced") as rec:
        out = _replay([res.bag, "--rate", "4", "--topics", "/e", ns + "/trial",
                       "--start", lo / 1e9, "--end", hi / 1e9, "--wait"])
        assert out.returncode == 0, out.stderr
        _wait_counts(rec, [(T.E, 301), (T.TRIAL, 1)])
        got = {t.name: rec.raw(t) for t in (T.E, T.TRIAL, T.Q_R, T.CLOCK)}
    assert "4x real time" in out.stderr, out.stderr
    want_e = [b for t, b in recorded[ns + "/e"] if lo <= t <= hi]
    assert len(want_e) == 301 and got[T.E.name] == want_e
    # /trial was recorded at k0, before the window: latched, it comes first, at the start
    assert got[T.TRIAL.name] == [b for _t, b in recorded[ns + "/trial"]]
    assert got[T.Q_R.name] == []   # not selected
    clock = _clock_ns(got[T.CLOCK.name])
    assert clock and clock == sorted(set(clock))
    assert set(clock) <= {lo} | {t for t, _b in recorded[ns + "/e"] if lo <= t <= hi}


def test_sigterm_stops_the_replay_cleanly(trial):
    res, ns = trial
    with Recorder([T.E], namespace=ns, name="replay_sig") as rec:
        p = subprocess.Popen([str(BIN / "rrr-replay"), str(res.bag), "--rate", "1", "--loop",
                              "--topics", "/e", "--wait", "--no-clock"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        try:
            end = time.monotonic() + 60
            while rec.count(T.E) < 10 and time.monotonic() < end and p.poll() is None:
                time.sleep(0.05)
            assert rec.count(T.E) >= 10, "the replay never got under way"
            p.send_signal(signal.SIGTERM)
            _, err = p.communicate(timeout=30)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
    assert p.returncode == 143, err
    assert "stopped by SIGTERM at bag time" in err and "Traceback" not in err, err
