"""trajectory_node and ik_node against inputs that do not belong (issue #8), over real DDS.

The test process plays the plant (/clock), the runner (/trial) and, for ik_node,
trajectory_node (/p_r, the seed /q_r); it records what the nodes publish.

- trajectory_node checks a trial's k0 against the plant's sample *after* the /trial
  arrived: a node that was not scheduled for a while (SIGSTOP here; 0.4-1.5 s gaps were
  seen on a loaded 2-core machine) refuses a trial whose k0 the plant passed meanwhile
  (it accepted it on the stale /clock it took first), and a trial that came before any
  /clock is refused naming that; the refusal says how old the /trial was.
- /clock messages that are not the plant's next samples (a stamp off the grid or with
  nanosec >= 1e9 — an integer stamp's NaN —, a k far in the future or in the past) and
  /trial messages that are not trials (NaN, wrong size), from the far future or
  duplicated, are rejected and counted before they change anything; a trial after them
  runs exactly as without them.
- ik_node: /p_r with NaN, the wrong size, a k that is no sample index, a bad flag, a k far
  in the future or in the past, or a duplicate is rejected, counted and logged, and gives
  no /q_r; every other ik = 1 sample gives exactly one /q_r, equal to the plan's.
- ik_node holds its first /q_r for a subscription the graph shows but its writer never
  matches at most match_timeout (0.5 s), not 1 s, and the consumer still gets every sample.
"""
from __future__ import annotations

import json
import math
import re
import signal
import threading
import time

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from rrr_common import topics as T
from rrr_common.msgs import k_to_stamp
from rrr_common.testing.recorder import Recorder
from rrr_trajectory import make_plan
from rrr_trajectory.stream import reference_stream

from test_reference_nodes import (CIRCLE, IK, IK_CFG, LEAD, TRIAL_STATUS, Driver,
                                  by_k, counters, driver, ik_rows, start_traj,  # noqa: F401
                                  status_of, wait_for, wait_status_link)


class ClockThread:
    """The plant's /clock, k = k_start, k_start + 1, ... at ``rate`` samples/s (a thread)."""

    def __init__(self, driver: Driver, k_start: int, rate: float):
        self.pub = driver.pub(T.CLOCK)
        self.k = k_start - 1          # the latest published
        self.k_start, self.rate = k_start, rate
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        msg = T.CLOCK.type()
        t0, i = time.monotonic(), 0
        while not self._stop.is_set():
            k_to_stamp(self.k_start + i, msg.clock)
            self.pub.publish(msg)
            self.k = self.k_start + i
            i += 1
            delay = t0 + i / self.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def __enter__(self) -> "ClockThread":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def statuses_ids(rec) -> list:
    """trial_id of every answer to a /trial (not the node's "ready" at its first /clock)."""
    return [st["trial_id"] for st in (json.loads(m.data) for m in rec.messages(TRIAL_STATUS))
            if st.get("state") != "ready"]


def wait_plan_ready(traj) -> None:
    wait_for(lambda: "plan ready" in traj.log() or traj.returncode is not None, 30,
             "trajectory_node to start", traj.log)
    assert traj.returncode is None, traj.log()


# ------------------------------------------------------------ trajectory_node: the k0 check
def test_a_stalled_node_checks_k0_against_the_plant_after_the_stall(nodes, driver):
    """The /trial arrives while trajectory_node's process is stopped and the plant runs past
    its k0: refused as late, against a sample from after the stall (before: accepted on the
    one stale /clock the node took first); the same margin to a running node is accepted."""
    with Recorder([TRIAL_STATUS], namespace=nodes.ns) as rec:
        traj = start_traj(nodes, {**CIRCLE, "lead": LEAD})
        wait_plan_ready(traj)
        driver.wait_matched(T.CLOCK)
        driver.wait_matched(T.TRIAL)
        with ClockThread(driver, 1000, 2000.0) as clk:
            time.sleep(0.5)                       # the node paces along
            wait_status_link(rec, traj)
            traj.signal(signal.SIGSTOP)
            try:
                time.sleep(0.05)
                k0 = clk.k + 400                  # 0.2 s ahead of the plant when sent
                driver.send_trial(1, k0, 0)
                time.sleep(0.6)
                wait_for(lambda: clk.k >= k0 + 300, 10, "the plant to pass k0")
                k_resumed = clk.k
            finally:
                traj.signal(signal.SIGCONT)
            wait_for(lambda: status_of(rec, 1), 10, "trial 1 status", traj.log)
            s1 = status_of(rec, 1)
            # a running node, the same trial a little later: accepted (the check is not
            # simply refusing everything); 2 s of margin for a loaded machine
            k0b = clk.k + 4000
            driver.send_trial(2, k0b, 0)
            wait_for(lambda: status_of(rec, 2), 10, "trial 2 status", traj.log)
            s2 = status_of(rec, 2)
        assert traj.stop() == 0
    assert s1["state"] == "refused", s1
    reason = s1["reason"]
    assert f"k0 = {k0} is not after the plant's current sample " in reason
    assert "the trial would start late (by " in reason, reason
    k_checked = int(re.search(r"current sample (\d+)", reason)[1])
    assert k_checked >= k_resumed, (k_checked, k_resumed, reason)
    assert re.search(r"the /trial was published \d+\.\d+ s before this check; it reached "
                     r"this node 0\.[5-9]\d* s after it was published", reason) or \
        re.search(r"it reached this node [1-9]\.\d+ s after", reason), reason
    assert s2["state"] == "accepted", s2
    c = counters(traj.log())
    assert c["trials_refused"] == 1 and c["trials_accepted"] == 1
    assert c["refused_by"] == {"late": 1}


def test_a_trial_before_any_clock_is_checked_on_the_first_and_refused_naming_why(
        nodes, driver):
    """The bringup case of issue #8 (k0 = 3128, the first /clock 1.2 s after the /trial,
    at 3832): refused as late, and the reason says the node had no /clock yet."""
    with Recorder([TRIAL_STATUS], namespace=nodes.ns) as rec:
        traj = start_traj(nodes, {**CIRCLE, "lead": LEAD})
        wait_plan_ready(traj)
        driver.wait_matched(T.CLOCK)
        driver.wait_matched(T.TRIAL)
        driver.send_trial(1, 3128, 0)
        wait_for(lambda: "trial 1 (k0 3128) received; answering once" in traj.log(), 10,
                 "the trial to wait for /clock", traj.log)
        time.sleep(1.2)
        assert status_of(rec, 1) is None, "answered without the plant's sample"
        with ClockThread(driver, 3832, 1000.0):
            wait_for(lambda: status_of(rec, 1), 10, "trial 1 status", traj.log)
        s1 = status_of(rec, 1)
        assert traj.stop() == 0
    assert s1["state"] == "refused", s1
    reason = s1["reason"]
    assert re.search(r"k0 = 3128 is not after the plant's current sample 38\d\d \(", reason)
    m = re.search(rf"this node had no {re.escape(nodes.ns)}/clock yet when it arrived \(the "
                  r"first came (\d+\.\d+) s later\)", reason)
    assert m and float(m[1]) >= 1.1, reason


# ------------------------------------------------- trajectory_node: foreign /clock, /trial
def test_foreign_clock_and_trial_messages_are_rejected_and_the_trial_still_runs(
        nodes, driver):
    ns = nodes.ns
    plan = make_plan(CIRCLE)
    k0 = 1300
    ref = reference_stream(plan, k0)
    state = {"k": 999}
    msg = T.CLOCK.type()
    pub = driver.pub(T.CLOCK)

    def raw_clock(sec: int, nanosec: int) -> None:
        msg.clock.sec, msg.clock.nanosec = sec, nanosec
        pub.publish(msg)

    def tick(n: int = 1, dt: float = 0.005) -> None:  # the plant's next samples
        for _ in range(n):
            state["k"] += 1
            driver.pace(state["k"])
            time.sleep(dt)

    with Recorder([T.P_R, T.Q_R, TRIAL_STATUS], namespace=ns) as rec:
        traj = start_traj(nodes, {**CIRCLE, "lead": LEAD, "p_r_subscribers": ["recorder"],
                                  "q_r_subscribers": ["recorder"]})
        wait_plan_ready(traj)
        wait_for(lambda: rec.publisher_count(T.P_R) >= 1, 30, "the /p_r publisher")
        driver.wait_matched(T.CLOCK)
        driver.wait_matched(T.TRIAL)
        tick(10)                                   # the plant at 1009
        wait_status_link(rec, traj)
        # foreign /clock, each followed by one sample of the plant (a reader keeps the 10
        # newest: a stalled node still sees every one of them)
        for sec, nsec in ((1, 10_500_000),         # off the 1 ms grid
                          (1, 1_500_000_000),      # nanosec >= 1e9: not a time
                          (10_000, 0),             # k = 10 000 000: the far future
                          (0, 500_000_000)):       # k = 500: the past
            raw_clock(sec, nsec)
            tick(1, 0.05)
        driver.pace(state["k"])                    # a duplicate (counted, harmless)
        tick(1, 0.05)
        # foreign /trial
        bad = T.TRIAL.type()
        bad.data = [math.nan, float(k0), 0.0, 0.0]
        driver.pub(T.TRIAL).publish(bad)
        time.sleep(0.2)
        bad.data = [3.0, float(k0), 0.0]
        driver.pub(T.TRIAL).publish(bad)
        time.sleep(0.2)
        driver.send_trial(5, 1_000_000_000, 0)     # k0 from the far future
        tick(2, 0.02)
        wait_for(lambda: status_of(rec, 5), 10, "trial 5 status", traj.log)
        driver.send_trial(6, k0, 0)                # the real trial
        tick(2, 0.02)
        wait_for(lambda: status_of(rec, 6), 10, "trial 6 status", traj.log)
        driver.send_trial(6, k0, 0)                # the same again (a latched re-delivery)
        tick(1, 0.2)
        # the plant runs up to k0 - lead + 50: exactly samples k0 .. k0 + 50 go out
        tick(k0 - LEAD + 50 - state["k"], 0.002)
        wait_for(lambda: rec.count(T.P_R) >= 51, 10, "the first 51 /p_r", traj.log)
        time.sleep(0.3)
        p_ks = [int(m.data[0]) for m in rec.messages(T.P_R)]
        s5, s6 = status_of(rec, 5), status_of(rec, 6)
        assert traj.stop() == 0

    assert s6["state"] == "accepted" and s6["k0"] == k0, s6
    assert p_ks == list(range(k0, k0 + 51)), "the pace moved by a foreign /clock"
    p = by_k(rec.messages(T.P_R), 11)
    assert np.array_equal(np.array([p[k] for k in sorted(p)]), ref.p_rows[:51])
    assert s5["state"] == "refused" and "a k0 from the far future" in s5["reason"], s5
    assert statuses_ids(rec) == [5, 6], "a malformed /trial was answered"
    log = traj.log()
    c = counters(log)
    assert c["pace_rejected"] == {"stamp": 2, "future": 1, "past": 1}, c
    assert c["bad_pace"] == 4 and c["pace_duplicates"] >= 1, c
    assert c["trials_rejected"] == 2 and c["trial_rejected"] == {"nan": 1, "size": 1}, c
    assert c["trial_duplicates"] == 1, c
    assert c["trials_accepted"] == 1 and c["refused_by"] == {"future": 1}, c
    assert c["k_pace"] == state["k"], c
    assert f"ignored: {ns}/clock: stamp 1.010500000 s is not a sample time" in log
    assert (f"ignored: {ns}/clock k = 10000000 is 9998" in log
            and "samples ahead of the stream (latest sample 101" in log), log
    assert f"ignored: {ns}/clock k = 500 is behind the stream (latest sample 101" in log
    assert (f"ignored: {ns}/trial: data[0] (trial_id) = nan is not finite; not a trial, "
            "not answered") in log


# ---------------------------------------------------------------- ik_node: foreign /p_r
def test_ik_node_rejects_foreign_p_r_before_any_state_changes(nodes, driver):
    """Every good ik = 1 /p_r gives exactly one /q_r (= the plan's joint reference); each
    foreign one is rejected, counted by reason and logged, and gives none (before: a k
    from the far future or the past started a new segment and was published)."""
    k_start = 20000
    ref, Q, nj, rows = ik_rows(k_start, 40)
    ks = [int(r[0]) for r in rows]
    replaced = {5: "nan", 8: "size", 28: "flag"}     # these rows are sent broken
    extra = {12: "future", 16: "past", 20: "duplicate", 24: "index"}  # sent after row j
    ns_p, ns_q = f"{nodes.ns}/p_r", f"{nodes.ns}/q_r"
    with Recorder([T.Q_R], namespace=nodes.ns) as rec:
        ik = nodes.start("ik_node", IK, config=IK_CFG)
        driver.wait_matched(T.P_R)
        driver.wait_matched(T.Q_R, 2)
        driver.send_q_r(ref.q_rows[-1])                # the seed: the last joint sample
        time.sleep(0.1)
        for j, row in enumerate(rows):
            v = row.copy()
            kind = replaced.get(j)
            if kind == "nan":
                v[3] = math.nan
            elif kind == "flag":
                v[10] = 2.0
            driver.send_p_r(v[:9] if kind == "size" else v)
            kind = extra.get(j)
            if kind:
                w = row.copy()
                if kind == "future":
                    w[0] = 10_000_000
                elif kind == "past":
                    w = rows[3].copy()
                elif kind == "index":
                    w[0] = ks[j] + 0.5
                driver.send_p_r(w)                  # "duplicate": row j again
        good = [j for j in range(len(rows)) if j not in replaced]
        wait_for(lambda: rec.count(T.Q_R) >= 1 + len(good), 10, "the segment's /q_r", ik.log)
        time.sleep(0.6)                              # longer than seed_timeout
        assert ik.stop() == 0
        q = by_k(rec.messages(T.Q_R), 10)            # fails on a sample published twice

    assert sorted(q) == [k_start + nj - 1] + [ks[j] for j in good], "extra or missing /q_r"
    for j in good:
        assert np.abs(q[ks[j]][1:] - Q[nj + j]).max() <= 1e-9, j
    log = ik.log()
    c = counters(log)
    assert c["rejected_by"] == {"nan": 1, "size": 1, "flag": 1, "future": 1, "past": 1,
                                "duplicate": 1, "index": 1}, c
    assert c["rejected"] == 7 and c["published"] == len(good), c
    assert c["segments"] == 1 and c["seeded"] == 1 and c["unseeded"] == 0, c
    assert c["unpublished"] == {"held": 0, "waiting_for_seed": 0, "unconfirmed": 0}, c
    assert f"{ns_p}: sample {ks[5]} rejected: data[3] (z) is NaN; no {ns_q}" in log
    assert f"{ns_p}: sample {ks[8]} rejected: data has 9 values, expected 11" in log
    assert (f"{ns_p}: sample 10000000 rejected: data[0] (k) = 10000000 is "
            f"{10_000_000 - ks[12]} samples ahead of the stream (latest sample {ks[12]}") in log
    assert (f"{ns_p}: sample {ks[3]} rejected: data[0] (k) = {ks[3]} is behind the stream "
            f"(latest sample {ks[16]})") in log
    assert (f"{ns_p}: sample {ks[20]} rejected: data[0] (k) = {ks[20]} is the stream's "
            "latest sample again (a duplicate)") in log
    assert f"{ns_p}: a sample rejected: data[0] (k) = {ks[24] + 0.5!r} is not a sample" in log
    assert f"{ns_p}: sample {ks[28]} rejected: data[10] (ik) = 2.0 is not 0 or 1" in log
    assert "Traceback" not in log and "without a seed" not in log


# ------------------------------------------------------- ik_node: the output hold is short
def test_ik_node_holds_for_an_unmatched_subscription_at_most_match_timeout(nodes, driver):
    """A /q_r subscription the graph shows but the writer never matches (incompatible QoS):
    the first /q_r are held at most match_timeout (0.5 s by default, below the controller's
    reference_timeout with seed_timeout), then the consumer gets every one."""
    k_start = 30000
    ref, Q, nj, rows = ik_rows(k_start, 20)
    stray = driver.node.create_subscription(   # TRANSIENT_LOCAL reader, VOLATILE writer
        T.Q_R.type, T.Q_R.ros_name, lambda m: None,
        QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert stray is not None
    with Recorder([T.Q_R], namespace=nodes.ns) as rec:
        ik = nodes.start("ik_node", IK, config=IK_CFG)
        driver.wait_matched(T.P_R)
        driver.wait_matched(T.Q_R, 2)
        # the stray subscription is on ik_node's graph too (the same participant as the
        # driver's /q_r writer, which ik_node has matched)
        driver.send_q_r(ref.q_rows[-1])
        time.sleep(0.1)
        for row in rows:
            driver.send_p_r(row)
        wait_for(lambda: rec.count(T.Q_R) >= 1 + len(rows), 10, "the /q_r", ik.log)
        time.sleep(0.2)
        assert ik.stop() == 0
        q = by_k(rec.messages(T.Q_R), 10)
    assert sorted(q) == [k_start + nj - 1] + [int(r[0]) for r in rows]
    for j, row in enumerate(rows):
        assert np.abs(q[int(row[0])][1:] - Q[nj + j]).max() <= 1e-9, j
    log = ik.log()
    assert (f"{nodes.ns}/q_r: 1 subscription(s) not matched after match_timeout 0.5 s; "
            f"publishing the {len(rows)} samples held anyway") in log, log
    held = int(re.search(rf"publishing the {len(rows)} samples held \((\d+) ms\)", log)[1])
    assert 450 <= held, held
