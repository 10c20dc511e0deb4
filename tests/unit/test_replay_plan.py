"""The replay plan of rrr-replay (rrr_bringup.replay_plan), against independent computations
on synthetic trial bags written with the project's recorder (BagWriter): order, topic
selection, the --start/--end window with the latched topics' latest message, /clock
ticks, rate scaling, fast mode's QoS and flow control; the bag errors (missing, not a
trial bag, unknown topic) name what and where, and rrr-replay exits 2 on them."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rrr_bringup import replay_plan as rp
from rrr_bringup.recorder import BagWriter, typestore
from rrr_common import qos as Q

BIN = Path(sys.executable).parent
NS = "/ns"
MS = 1_000_000  # ns per sample


def _f64(values) -> bytes:
    ts = typestore()
    M = ts.types["std_msgs/msg/Float64MultiArray"]
    L = ts.types["std_msgs/msg/MultiArrayLayout"]
    return bytes(ts.serialize_cdr(M(layout=L(dim=[], data_offset=0),
                                    data=np.asarray(values, dtype=np.float64)),
                                  "std_msgs/msg/Float64MultiArray"))


def _string(text) -> bytes:
    ts = typestore()
    return bytes(ts.serialize_cdr(ts.types["std_msgs/msg/String"](data=text),
                                  "std_msgs/msg/String"))


# BagWriter needs a message class only for its type name
_F64 = type("Float64MultiArray", (), {"__module__": "std_msgs.msg._x"})
_STR = type("String", (), {"__module__": "std_msgs.msg._x"})

# topic (base), type, QoS offered, in the order the writer adds them (the bag's topic order)
TOPICS = (("/e", _F64, Q.STREAM), ("/q_r", _F64, Q.STREAM), ("/tau", _F64, Q.COMMAND),
          ("/trial", _F64, Q.TRIAL), ("/schedule", _F64, Q.TRIAL),
          ("/plant/status", _STR, Q.STATUS))


def _write_bag(path, k0=3000, n=50, seed=1, ns=NS):
    """A trial bag; messages written out of time order (streams in reverse, events last)
    so the plan's order cannot come from the write order. Returns the messages written:
    [(base, k, bytes)]."""
    rng = np.random.default_rng(seed)
    bag = BagWriter(path)
    for base, typ, qos in TOPICS:
        bag.add_topic(ns + base, typ, qos)
    written = []

    def w(base, k, raw):
        bag.write(ns + base, k, raw)
        written.append((base, k, raw))

    for i in reversed(range(n)):
        k = k0 + i
        for base in ("/tau", "/q_r", "/e"):
            w(base, k, _f64([k, *rng.normal(size=3)]))
    w("/schedule", k0 + n + 20, _f64([k0 + n + 20, 1]))   # the hand-back, after the samples
    w("/schedule", k0, _f64([k0, 2]))
    w("/trial", k0, _f64([1, k0, n, 0]))
    for k in (k0 - 5, k0 + 10, k0 + 10, k0 + 30):           # two statuses of one sample
        w("/plant/status", k, _string(f'{{"k": {k}, "r": {rng.integers(1000)}}}'))
    bag.close()
    return written


@pytest.fixture
def bag(tmp_path):
    written = _write_bag(tmp_path / "bag")
    return rp.open_bag(tmp_path / "bag"), written


def _expected(written, names=None, lo=None, hi=None):
    """Independent order: sort by (time, the bag's topic order, write order per topic)."""
    rank = {b: i for i, (b, _t, _q) in enumerate(TOPICS)}
    rows = [(k, rank[b], j, b, raw) for j, (b, k, raw) in enumerate(written)
            if (names is None or b in names) and (lo is None or k >= lo)
            and (hi is None or k <= hi)]
    rows.sort(key=lambda r: r[:3])
    return [(NS + b, k * MS, raw) for k, _r, _j, b, raw in rows]


def _played(plan):
    return [(plan.names[j], int(t), d) for j, t, d in zip(plan.topic, plan.t_ns, plan.data)]


def test_topic_table_has_types_counts_and_the_recorded_qos(bag):
    b, _ = bag
    assert b.namespace == NS
    assert list(b.topics) == [NS + base for base, _t, _q in TOPICS]
    e, trial, status = b.topics[NS + "/e"], b.topics[NS + "/trial"], b.topics[NS + "/plant/status"]
    assert (e.base, e.msgtype, e.count) == ("/e", "std_msgs/msg/Float64MultiArray", 50)
    assert e.qos == rp.QosSpec(reliable=True, transient_local=False, depth=Q.STREAM.depth)
    assert trial.qos == rp.QosSpec(reliable=True, transient_local=True, depth=1)
    assert (status.msgtype, status.count) == ("std_msgs/msg/String", 4)
    assert b.topics[NS + "/tau"].qos.depth == Q.COMMAND.depth


def test_order_is_time_then_the_bags_topic_order_then_recorded_order(bag):
    b, written = bag
    plan = rp.build_plan(b, rp.select_topics(b))
    assert _played(plan) == _expected(written)
    assert plan.counts() == {NS + base: sum(1 for w in written if w[0] == base)
                             for base, _t, _q in TOPICS}
    # per topic, exactly the recorded order (the two statuses of one sample included)
    for name in plan.names:
        mine = [d for n, _t, d in _played(plan) if n == name]
        assert mine == [raw for n, _t, raw in sorted(
            ((NS + bb, k, raw) for bb, k, raw in written if NS + bb == name),
            key=lambda r: r[1])]


def test_selection_by_base_or_recorded_name_and_exclusion(bag):
    b, written = bag
    assert rp.select_topics(b, ["/e", NS + "/trial", "q_r"]) == [NS + "/e", NS + "/q_r",
                                                                NS + "/trial"]
    assert rp.select_topics(b, exclude=["/plant/status", "/tau"]) == [
        NS + "/e", NS + "/q_r", NS + "/trial", NS + "/schedule"]
    assert rp.select_topics(b, ["/e", "/tau"], exclude=["/tau"]) == [NS + "/e"]
    names = rp.select_topics(b, ["/e", "/schedule"])
    plan = rp.build_plan(b, names)
    assert _played(plan) == _expected(written, {"/e", "/schedule"})


@pytest.mark.parametrize("kw, text", [
    ({"topics": ["/nope"]}, "--topics /nope: the bag"),
    ({"exclude": ["/ns/x"]}, "--exclude /ns/x: the bag"),
    ({"topics": ["/clock"]}, "--topics /clock"),
    ({"topics": ["/e"], "exclude": ["/e"]}, "no topic left to replay"),
])
def test_unknown_or_empty_selection_names_the_topic_and_the_bags_topics(bag, kw, text):
    b, _ = bag
    with pytest.raises(rp.ReplayError, match=text) as ex:
        rp.select_topics(b, kw.get("topics"), kw.get("exclude"))
    if "the bag" in text:
        assert str(b.path) in str(ex.value) and "/ns/e (50)" in str(ex.value)


def test_window_is_inclusive_and_latched_topics_bring_their_latest_message(bag):
    b, written = bag
    lo, hi = 3020, 3040
    plan = rp.build_plan(b, rp.select_topics(b), start_s=lo / 1000, end_s=hi / 1000)
    # latched (TRANSIENT_LOCAL) topics first, at the start: their latest message before it
    pre = [(NS + "/trial", lo * MS, written[[w[0] for w in written].index("/trial")][2]),
           (NS + "/schedule", lo * MS, next(raw for bb, k, raw in written
                                             if bb == "/schedule" and k == 3000)),
           (NS + "/plant/status", lo * MS, [raw for bb, k, raw in written
                                            if bb == "/plant/status" and k < lo][-1])]
    assert plan.prelude == 3
    assert _played(plan) == pre + _expected(written, lo=lo, hi=hi)
    assert plan.t0 == lo * MS and plan.t1 == hi * MS
    # without --start no prelude, and the window holds every message
    assert rp.build_plan(b, [NS + "/e"], end_s=3.0049).prelude == 0


def test_bad_windows_are_errors_naming_the_bags_span(bag):
    b, _ = bag
    with pytest.raises(rp.ReplayError, match=r"no message of /ns/e in the window 9 … end s"
                                             r".*spans 2\.995 … 3\.070 s \(samples 2995 … 3070"):
        rp.build_plan(b, [NS + "/e"], start_s=9.0)
    with pytest.raises(rp.ReplayError, match="--end 3 s is before --start 3.5 s"):
        rp.build_plan(b, [NS + "/e"], start_s=3.5, end_s=3.0)
    with pytest.raises(rp.ReplayError, match="--start -1"):
        rp.build_plan(b, [NS + "/e"], start_s=-1)


def test_clock_ticks_once_per_distinct_time_before_its_first_message(bag):
    b, _ = bag
    plan = rp.build_plan(b, rp.select_topics(b))
    times = sorted({int(t) for t in plan.t_ns})
    assert plan.clock_times().tolist() == times
    seen = set()
    for t, tick in zip(plan.t_ns.tolist(), plan.clock.tolist()):
        assert tick == (t not in seen)
        seen.add(t)


@pytest.mark.parametrize("rate", [1.0, 0.5, 4.0, 37.5])
def test_rate_scales_the_schedule(bag, rate):
    b, written = bag
    plan = rp.build_plan(b, rp.select_topics(b))
    t = np.array([t for _n, t, _d in _expected(written)], dtype=float)
    expected = (t - t.min()) * 1e-9 / rate
    np.testing.assert_allclose(plan.wall_offsets(rate), expected, rtol=0, atol=1e-12)
    pacer = rp.Pacer(rate, plan.t0, w0=100.0)
    due = [pacer.due(x) for x in plan.t_ns.tolist()]
    np.testing.assert_allclose(due, 100.0 + expected, rtol=0, atol=1e-9)
    # the replay of the whole bag takes its bag time span / rate
    assert due[-1] - due[0] == pytest.approx((t.max() - t.min()) * 1e-9 / rate, abs=1e-9)


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), float("inf")])
def test_a_bad_rate_is_refused(rate):
    with pytest.raises(rp.ReplayError, match="--rate"):
        rp.Pacer(rate, 0, 0.0)


def test_fast_mode_qos_is_reliable_and_deep_enough_except_latched_depths():
    be = rp.QosSpec(reliable=False, transient_local=False, depth=10)
    latched = rp.QosSpec(reliable=True, transient_local=True, depth=1)
    assert rp.replay_qos(be, fast=False) == be
    assert rp.replay_qos(be, fast=True) == rp.QosSpec(True, False, rp.FAST_DEPTH)
    assert rp.replay_qos(rp.QosSpec(True, False, 5000), fast=True).depth == 5000
    assert rp.replay_qos(latched, fast=True) == latched
    assert rp.QosSpec.from_names("KEEP_ALL", 0, "BEST_EFFORT", "TRANSIENT_LOCAL") == \
        rp.QosSpec(reliable=False, transient_local=True, depth=1, keep_all=True)
    assert rp.QosSpec.from_names(Q.TRIAL.history, Q.TRIAL.depth, Q.TRIAL.reliability,
                                 Q.TRIAL.durability) == latched


def test_ack_window_never_lets_more_than_depth_messages_go_unacknowledged():
    rng = np.random.default_rng(4)
    depths = [1, 3, 10]
    win = rp.AckWindow(depths)
    unacked = [0, 0, 0]   # independent count
    waits = [0, 0, 0]
    seq = rng.integers(0, 3, size=500)
    for j in seq:
        if win.needs_wait(j):
            assert unacked[j] == depths[j]
            waits[j] += 1
            unacked[j] = 0
            win.acked(j)
        win.sent(j)
        unacked[j] += 1
        assert unacked[j] <= depths[j]
    for j, d in enumerate(depths):
        m = int((seq == j).sum())
        assert waits[j] == (m - 1) // d   # a wait before message d+1, 2d+1, ...


def test_progress_line():
    line = rp.progress_line(3_512 * MS, 120, 400, 3_000 * MS, 4_024 * MS, speed=2.0)
    assert line == "[replay] t 3.512 s (k 3512),  50.0 %, 120/400 messages, 2.00x real time"


def test_bag_path_errors_name_the_path(tmp_path):
    with pytest.raises(rp.ReplayError, match=f"{tmp_path / 'none'}: no such file"):
        rp.open_bag(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(rp.ReplayError, match="not a rosbag2 folder"):
        rp.open_bag(tmp_path / "empty")
    (tmp_path / "killed" / "bag").mkdir(parents=True)   # an unclosed bag: a pointer to the fix
    (tmp_path / "killed" / "bag" / "bag_0.mcap").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(rp.ReplayError, match=f"rrr-bag-recover {tmp_path / 'killed'}"):
        rp.open_bag(tmp_path / "killed")
    bag = BagWriter(tmp_path / "other" / "bag")
    bag.add_topic("/chatter", _STR)
    bag.write("/chatter", 1, _string("hi"))
    bag.close()
    # a trial folder with bag/ is found; a bag without /e or /trial is not a trial bag
    with pytest.raises(rp.ReplayError, match=r"not a trial bag \(no /e and no /trial topic; "
                                             r"the bag has: /chatter \(1\)\)"):
        rp.open_bag(tmp_path / "other")
    bag = BagWriter(tmp_path / "aborted")
    bag.add_topic("/e", _F64)
    bag.close()
    with pytest.raises(rp.ReplayError, match="holds no messages"):
        rp.open_bag(tmp_path / "aborted")


def test_replay_plan_does_not_import_rclpy():
    code = ("import sys, rrr_bringup.replay_plan as m; "
            "print('rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_namespace_option_moves_the_topics():
    from rrr_bringup.replay import output_names

    b = rp.TrialBag(Path("x"), NS, {NS + "/e": rp.BagTopic(NS + "/e", "/e", "t", 1)})
    assert output_names(b, [NS + "/e"], None) == [NS + "/e"]
    assert output_names(b, [NS + "/e"], "/") == ["/e"]
    assert output_names(b, [NS + "/e"], "/other/") == ["/other/e"]
    with pytest.raises(rp.ReplayError, match="absolute namespace"):
        output_names(b, [NS + "/e"], "rel")


@pytest.mark.parametrize("args, text", [
    (["{tmp}/none"], "no such file or directory"),
    (["{tmp}/bag", "--topics", "/e", "/xyz"], "--topics /xyz: the bag"),
    (["{tmp}/bag", "--rate", "0"], "--rate 0.0"),
    (["{tmp}/bag", "--start", "100"], "no message of the 6 selected topics in the window"),
])
def test_rrr_replay_exits_2_naming_the_problem(tmp_path, args, text):
    _write_bag(tmp_path / "bag")
    out = subprocess.run([str(BIN / "rrr-replay"), *(a.format(tmp=tmp_path) for a in args)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert text in out.stderr and "Traceback" not in out.stderr
