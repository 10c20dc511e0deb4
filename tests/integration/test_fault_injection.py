"""Fault injection on every topic a node of the graph subscribes to (issue #13 item 3; the
table of cases and their measured outcomes: docs/faults.md), over real DDS.

One graph for the whole module (rrr_bringup's Graph, lock-step: plant, controller,
homing, trajectory and IK nodes composed in the loop process, a trial runner), so the
cases cost about a second each: a first trial runs (the reference streams then have a
latest sample, so "past", "future" and "duplicate" mean something for /p_r), then, while
homing holds the arm (the loop keeps running at hold_pace), each case publishes its
messages from this test process on one topic — a NaN, an infinite value, the wrong size,
a sample index from the past, from beyond the node's window, a duplicate, a flood (1000
bad messages at 10 kHz, ten times the 1 kHz sample rate) — and checks that

- every subscribing node counts it where it says it does (its /diagnostics status: the
  same dict as /controller/status, /plant/status and the final status lines), by the
  reason the design gives;
- the node's log names it: a line with the topic and the field (or k) since the case
  began (lines are throttled per topic and reason, 1 s: cases on one topic are kept
  1.2 s apart);
- nothing reached the plant: the torque applied to the arm (/joint_states effort, the
  plant's record of what came on /tau) stays finite and within the motor limits, the
  plant never rejected an owner's /tau nor timed out (except in the /tau cases, where it
  counts exactly the injected ones);

and, last, that a second trial on the same graph after every case still finishes, complete,
without a controller fault (the trial goes on).

No wall-clock timing is asserted: every wait is on a condition, with generous bounds.
"""
from __future__ import annotations

import json
import math
import os
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from rrr_bringup.graph import Graph
from rrr_bringup.trial import TrialRunner, TrialSpec
from rrr_bringup.trial_plan import plan_n, trajectory_params
from rrr_common import qos as Q
from rrr_common import topics as T
from rrr_common.msgs import JointStatePacker
from rrr_common.node import spin
from rrr_common.paths import config_path
from rrr_common.raw import RawJointState

ROOT = Path(__file__).resolve().parents[2]
LOGS = ROOT / "out" / "test-logs" / "test_fault_injection"
CIRCLE = ["trajectory_node.type=circle", "trajectory_node.circle.n_circles=1",
          "trajectory_node.circle.tf=1.5"]
FAR = 1_000_000
FLOOD = 1000          # messages of a flood ...
FLOOD_RATE = 10_000.0  # ... at 10 kHz: ten times the 1 kHz sample rate
TAU_MAX = np.array([60.0, 30.0, 15.0])
WAIT = 30.0           # bound of every wait for a counter [s]
LOG_WAIT = float(os.environ.get("RRR_FAULT_LOG_WAIT", WAIT))  # ... for a log line
NAN, INF = float("nan"), float("inf")


# --- the test process's two nodes ----------------------------------------------------------
def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = v
    return out


class Monitor:
    """/diagnostics of the graph's nodes (flattened status dicts, as they publish them),
    /homing/state, and the applied torque (/joint_states effort) of every sample."""

    def __init__(self, ns: str):
        self.ns = ns
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("fault_monitor", namespace=ns, context=self.ctx,
                         start_parameter_services=False, enable_rosout=False)
        self.node.exit_code = None
        self.lock = threading.Lock()
        self.status: dict[str, tuple[int, dict]] = {}  # node -> (sequence, flat status)
        self.seq = 0
        self.homing_state: list[float] | None = None
        self.trial: list[float] | None = None  # the latest /trial (the runner's, at first)
        self.js = RawJointState()
        self.js_n = 0
        self.js_k = -1
        self.effort_bad: list[tuple[int, list]] = []  # (k, effort) non-finite or beyond limits
        mk = self.node.create_subscription
        subs = [mk(T.DIAGNOSTICS.type, T.DIAGNOSTICS.ros_name, self._on_diag,
                   Q.with_depth(T.DIAGNOSTICS.qos, 1000)),
                mk(T.HOMING_STATE.type, T.HOMING_STATE.ros_name, self._on_homing,
                   T.HOMING_STATE.qos),
                mk(T.TRIAL.type, T.TRIAL.ros_name,
                   lambda m: setattr(self, "trial", list(m.data)), T.TRIAL.qos),
                mk(T.JOINT_STATES.type, T.JOINT_STATES.ros_name, self._on_js,
                   T.JOINT_STATES.qos, raw=True)]
        self.node.hot_subscriptions = subs
        self.thread = threading.Thread(target=spin, args=(self.node,), daemon=True)
        self.thread.start()

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if not st.name.startswith(self.ns + "/"):
                continue
            flat = {}
            for kv in st.values:
                try:
                    flat[kv.key] = json.loads(kv.value)
                except ValueError:
                    flat[kv.key] = kv.value
            with self.lock:
                self.seq += 1
                self.status[st.name[len(self.ns) + 1:]] = (self.seq, flat)

    def _on_homing(self, msg) -> None:
        d = list(msg.data)
        if len(d) == 5 and all(math.isfinite(v) for v in d):  # homing's done (not injected)
            self.homing_state = d

    def _on_js(self, raw: bytes) -> None:
        r = self.js.read_all(raw)
        if r is None:  # an injected one of another layout: not the plant's
            return
        eff = r[8:11]
        k = r[0] * 1000 + r[1] // 1_000_000
        if not all(math.isfinite(v) for v in r[2:]):
            return  # an injected NaN /joint_states (the plant's are finite: checked below)
        if k >= FAR // 2 or k <= 5 and self.js_k > 100:
            return  # an injected one (far ahead, or sample 5 again)
        self.js_n += 1
        self.js_k = max(self.js_k, k)
        if np.any(np.abs(eff) > TAU_MAX + 1e-9):
            self.effort_bad.append((k, list(eff)))

    def latest(self, node: str) -> tuple[int, dict]:
        with self.lock:
            return self.status.get(node, (0, {}))

    def close(self) -> None:
        self.node.exit_code = 0
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


TOPICS = {t.name: t for t in (T.JOINT_STATES, T.HOMING_SENSORS, T.Q_R, T.P_R, T.TAU,
                              T.RECORDED, T.CLOCK, T.TRIAL, T.SCHEDULE, T.HOMING_STATE,
                              T.U_ILC, T.TAU_FF, T.TRIAL_STATUS)}
# who subscribes (the nodes' modules; docs/interfaces.md): matched before a case publishes
SUBSCRIBERS = {"/joint_states": 2, "/homing_sensors": 1, "/q_r": 2, "/p_r": 1, "/tau": 1,
               "/trial/recorded": 1, "/clock": 1, "/trial": 3, "/schedule": 2,
               "/homing/state": 1, "/u_ilc": 1, "/tau_ff": 1, "/trial/status": 2}


class Injector:
    """A foreign publisher on each topic, with the topic's QoS (as the graph's own)."""

    def __init__(self, ns: str):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("intruder", namespace=ns, context=self.ctx,
                         start_parameter_services=False, enable_rosout=False)
        self.pubs = {}
        for name, t in TOPICS.items():
            self.pubs[name] = self.node.create_publisher(t.type, t.ros_name, t.qos)

    def wait_matched(self, topic: str, n: int, timeout: float = WAIT) -> None:
        pub = self.pubs[topic]
        end = time.monotonic() + timeout
        while pub.get_subscription_count() < n:
            assert time.monotonic() < end, (topic, pub.get_subscription_count(), n)
            time.sleep(0.02)

    def publish(self, topic: str, msgs: list, rate: float | None = None) -> None:
        pub = self.pubs[topic]
        t0 = time.monotonic()
        for i, m in enumerate(msgs):
            if rate:
                while time.monotonic() < t0 + i / rate:
                    pass
            pub.publish(m)

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.try_shutdown()


# --- messages -------------------------------------------------------------------------
def arr(values, dims=None) -> Float64MultiArray:
    m = Float64MultiArray()
    if dims:
        m.layout.dim = [MultiArrayDimension(label=lb, size=s, stride=st) for lb, s, st in dims]
    m.data = [float(v) for v in values]
    return m


def js(k: int, q=(0.1, 0.2, 0.3), qd=(0.0, 0.0, 0.0), n: int | None = None):
    m = JointStatePacker().pack(k, list(q), list(qd), [0.0, 0.0, 0.0])
    if n is not None:
        m.position = list(m.position)[:n]
    return m


def clock(k: int, extra_ns: int = 0):
    m = T.CLOCK.type()
    m.clock.sec, m.clock.nanosec = k // 1000, (k % 1000) * 1_000_000 + extra_ns
    return m


def feedforward(values, n: int = 10):
    return arr(values, [("k0=0", n, 3 * n), ("joint", 3, 3)])


def text(s: str) -> String:
    m = String()
    m.data = s
    return m


def p_r(k: int, v=None):
    return arr([k, *(v if v is not None else [0.3, 0.1, 0.4, 0, 0, 0, 0, 0, 0]), 1])


HS_OK = [0, 0, 0, 0, 0, 0, NAN, NAN, NAN]


def accepted(**kw) -> String:
    return text(json.dumps({"node": "trajectory_node", "state": "accepted", "trial_id": 7,
                            "k0": 100, "n": 50, **kw}))


# --- the cases ----------------------------------------------------------------------------
@dataclass
class Ctx:
    k: int                 # the plant's latest sample (from its status, < 0.1 s old)
    p_last: int            # ik_node's latest /p_r sample (the first trial's last)
    trial1: list           # the first trial's /trial
    offset: list           # homing's offsets (/homing/state)


@dataclass
class Case:
    topic: str
    fault: str
    build: object                          # Ctx -> list of messages
    expect: list                           # [(node, [counter keys], delta, exact)]
    log: list = field(default_factory=list)  # [(log file stem, regex)] (topic is prefixed)
    outcome: str = "rejected, counted"
    rate: float | None = None              # publish rate (floods)
    gap: float = 0.0                       # pause between messages [s] (not a flood)


C, H, P, IK, TR = "controller_node", "homing_node", "plant_node", "ik_node", "trajectory_node"
LOOP = "loop"
FLOODED = lambda build: (lambda c: build(c) * FLOOD)  # noqa: E731

CASES = [
    # /joint_states: controller_node, homing_node (their sample gates)
    Case("/joint_states", "nan", lambda c: [js(c.k + 1, (0.1, NAN, 0.3))],
         [(C, ["rejected.joint_states.nan"], 1, True), (H, ["rejected.joint_states.nan"], 1, True)],
         [(LOOP, r"position\[1\].*NaN")]),
    Case("/joint_states", "inf", lambda c: [js(c.k + 1, qd=(INF, 0.0, 0.0))],
         [(C, ["rejected.joint_states.nan"], 1, True), (H, ["rejected.joint_states.nan"], 1, True)],
         [(LOOP, r"velocity\[0\].*infinite")]),
    Case("/joint_states", "size", lambda c: [js(c.k + 1, n=2)],
         [(C, ["rejected.joint_states.size"], 1, True),
          (H, ["rejected.joint_states.size"], 1, True)],
         [(LOOP, r"position has 2 values")]),
    Case("/joint_states", "past", lambda c: [js(5)],
         [(C, ["rejected.joint_states.past"], 1, True),
          (H, ["rejected.joint_states.past"], 1, True)],
         [(LOOP, r"header.stamp \(k\) = 5 ")]),
    Case("/joint_states", "future", lambda c: [js(c.k + FAR)],
         [(C, ["rejected.joint_states.future"], 1, True),
          (H, ["rejected.joint_states.future"], 1, True)],
         [(LOOP, r"header.stamp \(k\) = \d+ is \d+ samples ahead")]),
    Case("/joint_states", "duplicate", lambda c: [js(c.k - 1)],
         [(C, ["rejected.joint_states.past", "joint_states_gate.duplicates"], 1, True),
          (H, ["rejected.joint_states.past", "gates.joint_states.duplicates"], 1, True)],
         [], "ignored (a duplicate of the latest sample is answered again unchanged; an older "
             "one is rejected past)"),
    Case("/joint_states", "flood", FLOODED(lambda c: [js(c.k + 1, (NAN, 0.2, 0.3))]),
         [(C, ["rejected.joint_states.nan"], FLOOD, True),
          (H, ["rejected.joint_states.nan"], FLOOD, True)],
         [(LOOP, r"position\[0\].*NaN")], rate=FLOOD_RATE),
    # /homing_sensors: homing_node
    Case("/homing_sensors", "nan", lambda c: [arr([c.k + 1, NAN, 0, 0, 0, 0, 0, NAN, NAN, NAN])],
         [(H, ["rejected.homing_sensors.nan"], 1, True)], [(LOOP, r"data\[1\] \(sensor1\).*NaN")]),
    Case("/homing_sensors", "inf", lambda c: [arr([c.k + 1, 0, 0, 0, 0, 0, 0, INF, NAN, NAN])],
         [(H, ["rejected.homing_sensors.nan"], 1, True)], [(LOOP, r"z_latch1.*infinite")]),
    Case("/homing_sensors", "size", lambda c: [arr([c.k + 1, *HS_OK[:-1]])],
         [(H, ["rejected.homing_sensors.size"], 1, True)], [(LOOP, r"data has 9 values")]),
    Case("/homing_sensors", "past", lambda c: [arr([5, *HS_OK])],
         [(H, ["rejected.homing_sensors.past"], 1, True)], [(LOOP, r"data\[0\] \(k\) = 5 ")]),
    Case("/homing_sensors", "future", lambda c: [arr([c.k + FAR, *HS_OK])],
         [(H, ["rejected.homing_sensors.future"], 1, True)], [(LOOP, r"samples ahead")]),
    Case("/homing_sensors", "duplicate", lambda c: [arr([c.k - 1, *HS_OK])],
         [(H, ["rejected.homing_sensors.past", "gates.homing_sensors.duplicates"], 1, True)], [],
         "ignored (as /joint_states)"),
    Case("/homing_sensors", "flood",
         FLOODED(lambda c: [arr([c.k + 1, NAN, 0, 0, 0, 0, 0, NAN, NAN, NAN])]),
         [(H, ["rejected.homing_sensors.nan"], FLOOD, True)], [(LOOP, r"sensor1.*NaN")],
         rate=FLOOD_RATE),
    # /q_r: controller_node (window [k, k + 16384)), ik_node (its IK seeds: bad_q_r)
    Case("/q_r", "nan", lambda c: [arr([c.k + 50, 0.1, NAN, 0, 0, 0, 0, 0, 0, 0])],
         [(C, ["rejected.q_r.nan"], 1, True), (IK, ["bad_q_r"], 1, True)],
         [(LOOP, r"data\[2\] \(q2\) is NaN")]),
    Case("/q_r", "inf", lambda c: [arr([c.k + 50, 0.1, 0, 0, 0, INF, 0, 0, 0, 0])],
         [(C, ["rejected.q_r.nan"], 1, True), (IK, ["bad_q_r"], 1, True)],
         [(LOOP, r"data\[5\] \(qd2\) is infinite")]),
    Case("/q_r", "size", lambda c: [arr([c.k + 50, 0.1, 0, 0, 0, 0, 0, 0, 0])],
         [(C, ["rejected.q_r.size"], 1, True), (IK, ["bad_q_r"], 1, True)],
         [(LOOP, r"data has 9 values")]),
    Case("/q_r", "past", lambda c: [arr([5, 0.1, 0, 0, 0, 0, 0, 0, 0, 0])],
         [(C, ["rejected.q_r.past"], 1, True)], [(LOOP, r"data\[0\] \(k\) = 5 is behind")]),
    Case("/q_r", "future", lambda c: [arr([c.k + FAR, 0.1, 0, 0, 0, 0, 0, 0, 0, 0])],
         [(C, ["rejected.q_r.future"], 1, True)], [(LOOP, r"samples ahead of the current")]),
    Case("/q_r", "duplicate", lambda c: [arr([c.k + 3000, 0.1, 0, 0, 0, 0, 0, 0, 0, 0])] * 2,
         [(C, ["q_r_duplicates"], 1, True)],
         [(LOOP, r"data\[0\] \(k\) = \d+: a reference .* came again")],
         "the second ignored, counted (q_r_duplicates)"),
    Case("/q_r", "flood", FLOODED(lambda c: [arr([c.k + 50, NAN, 0, 0, 0, 0, 0, 0, 0, 0])]),
         [(C, ["rejected.q_r.nan"], FLOOD, True), (IK, ["bad_q_r"], FLOOD, True)],
         [(LOOP, r"data\[1\] \(q1\) is NaN")], rate=FLOOD_RATE),
    # /p_r: ik_node (check_p_r, then its SampleWindow; a lone sample outside the window is
    # rejected once the next one shows it was alone: each case sends a second, 2 apart)
    Case("/p_r", "nan", lambda c: [p_r(c.p_last + 1, [0.3, NAN, 0.4, 0, 0, 0, 0, 0, 0])],
         [(IK, ["rejected_by.nan"], 1, True)], [(IK, r"data\[2\] \(y\) is NaN")]),
    Case("/p_r", "inf", lambda c: [p_r(c.p_last + 1, [0.3, 0.1, 0.4, INF, 0, 0, 0, 0, 0])],
         [(IK, ["rejected_by.nan"], 1, True)], [(IK, r"data\[4\] \(xd\) is infinite")]),
    Case("/p_r", "size", lambda c: [arr([c.p_last + 1, 0.3, 0.1, 0.4, 0, 0, 0, 0, 0, 1])],
         [(IK, ["rejected_by.size"], 1, True)], [(IK, r"data has 10 values")]),
    Case("/p_r", "past", lambda c: [p_r(5), p_r(8)],
         [(IK, ["rejected_by.past"], 1, False)], [(IK, r"k\) = 5 is behind the stream")],
         gap=0.05),
    Case("/p_r", "future", lambda c: [p_r(c.p_last + FAR), p_r(c.p_last + FAR + 2)],
         [(IK, ["rejected_by.future"], 1, False)], [(IK, r"samples ahead of the stream")],
         gap=0.05),
    Case("/p_r", "duplicate", lambda c: [p_r(c.p_last)],
         [(IK, ["rejected_by.duplicate"], 1, True)], [(IK, r"a duplicate")]),
    Case("/p_r", "flood", FLOODED(lambda c: [p_r(c.p_last + 1, [NAN] * 9)]),
         [(IK, ["rejected_by.nan"], FLOOD, True)], [(IK, r"data\[1\] \(x\) is NaN")],
         rate=FLOOD_RATE),
    # /tau: plant_node (k far from the plant's sample: never the one it waits for)
    Case("/tau", "nan", lambda c: [arr([c.k + 100_000, NAN, 0, 0])],
         [(P, ["rejected"], 1, True)], [(LOOP, r"data\[1\] \(tau1\) is NaN")]),
    Case("/tau", "inf", lambda c: [arr([c.k + 100_000, 0, 0, -INF])],
         [(P, ["rejected"], 1, True)], [(LOOP, r"data\[3\] \(tau3\) is infinite")]),
    Case("/tau", "size", lambda c: [arr([c.k + 100_000, 0, 0])],
         [(P, ["rejected"], 1, True)], [(LOOP, r"data has 3 values")]),
    Case("/tau", "past", lambda c: [arr([5, 1, 1, 1])], [(P, ["stale"], 1, True)], [],
         "ignored, counted stale (no log line: a late answer is normal)"),
    Case("/tau", "future", lambda c: [arr([c.k + FAR, 1, 1, 1])],
         [(P, ["rejected"], 1, True)], [(LOOP, r"is ahead of the plant's sample")]),
    Case("/tau", "duplicate", lambda c: [arr([c.k - 10, 1, 1, 1])], [(P, ["stale"], 1, True)],
         [], "ignored, counted stale (a second command for an answered sample)"),
    Case("/tau", "flood", FLOODED(lambda c: [arr([c.k + 100_000, NAN, 0, 0])]),
         [(P, ["rejected"], FLOOD, True)], [(LOOP, r"tau1\) is NaN")], rate=FLOOD_RATE),
    # /trial/recorded: plant_node (the recorder's progress; latched, reader depth 1)
    Case("/trial/recorded", "nan", lambda c: [arr([1, NAN, 1])], [(P, ["rejected"], 1, True)],
         [(LOOP, r"data\[1\] \(k\) is NaN")]),
    Case("/trial/recorded", "inf", lambda c: [arr([1, INF, 1])], [(P, ["rejected"], 1, True)],
         [(LOOP, r"data\[1\] \(k\) is infinite")]),
    Case("/trial/recorded", "size", lambda c: [arr([1, 5])], [(P, ["rejected"], 1, True)],
         [(LOOP, r"data has 2 values")]),
    Case("/trial/recorded", "flood", FLOODED(lambda c: [arr([1, NAN, 1])]),
         [(P, ["rejected"], 1, False)], [(LOOP, r"is NaN")], rate=FLOOD_RATE,
         outcome="rejected, counted (latched, reader depth 1: at least one, at most all)"),
    # /clock: trajectory_node's pacing (SampleWindow; the plant's next /clock shows a lone
    # sample alone at once)
    Case("/clock", "index", lambda c: [clock(c.k + 1, 1)],
         [(TR, ["pace_rejected.stamp"], 1, True)],
         [(TR, r"stamp \d+\.\d+ s is not a sample time")]),
    Case("/clock", "past", lambda c: [clock(5)], [(TR, ["pace_rejected.past"], 1, True)],
         [(TR, r"k = 5 is behind the stream")]),
    Case("/clock", "future", lambda c: [clock(c.k + FAR)],
         [(TR, ["pace_rejected.future"], 1, True)], [(TR, r"samples ahead of the stream")]),
    Case("/clock", "duplicate", lambda c: [clock(c.k - 1)],
         [(TR, ["pace_rejected.past", "pace_duplicates"], 1, True)], [],
         "ignored (duplicate: pace_duplicates; older: rejected past)"),
    Case("/clock", "flood", FLOODED(lambda c: [clock(c.k + 1, 1)]),
         [(TR, ["pace_rejected.stamp"], 1, False)], [(TR, r"is not a sample time")],
         rate=FLOOD_RATE,
         outcome="rejected, counted (CLOCK QoS, depth 10: at least one, at most all)"),
    # /trial: controller_node, homing_node, trajectory_node
    Case("/trial", "nan", lambda c: [arr([90, NAN, 0, 0])],
         [(C, ["rejected.trial.malformed"], 1, True), (H, ["rejected.trial.malformed"], 1, True),
          (TR, ["trials_rejected"], 1, True)], [(LOOP, r"data\[1\] \(k0\) is NaN"),
                                                (TR, r"data\[1\] \(k0\) = nan is not finite")]),
    Case("/trial", "inf", lambda c: [arr([90, c.k + 5000, INF, 0])],
         [(C, ["rejected.trial.malformed"], 1, True), (H, ["rejected.trial.malformed"], 1, True),
          (TR, ["trials_rejected"], 1, True)], [(LOOP, r"data\[2\] \(n\) is infinite"),
                                                (TR, r"data\[2\] \(n\) = inf is not finite")]),
    Case("/trial", "size", lambda c: [arr([90, c.k + 5000, 0])],
         [(C, ["rejected.trial.malformed"], 1, True), (H, ["rejected.trial.malformed"], 1, True),
          (TR, ["trials_rejected"], 1, True)], [(LOOP, r"data has 3 values"),
                                                (TR, r"data has 3 values")]),
    Case("/trial", "past", lambda c: [arr([91, 5, 0, 0])], [(TR, ["trials_refused"], 1, True)],
         [(TR, r"trial 91 refused: k0 = 5 is not after", False)],
         "refused by trajectory_node on /trial/status (trials_refused); nothing published"),
    Case("/trial", "future", lambda c: [arr([92, c.k + FAR, 0, 0])],
         [(TR, ["trials_refused"], 1, True)],
         [(TR, r"trial 92 refused: k0 = \d+ .*k0_max_ahead", False)],
         "refused by trajectory_node (k0_max_ahead, trials_refused)"),
    Case("/trial", "duplicate", lambda c: [arr(c.trial1)],
         [(TR, ["trial_duplicates"], 1, True)],
         [(TR, r"trial 1 \(k0 \d+, n \d+\) again", False)],
         "ignored, counted (trial_duplicates): the first trial's /trial again"),
    Case("/trial", "flood", FLOODED(lambda c: [arr([90, NAN, 0, 0])]),
         [(C, ["rejected.trial.malformed"], 1, False), (H, ["rejected.trial.malformed"], 1, False),
          (TR, ["trials_rejected"], 1, False)], [(TR, r"k0\) = nan")], rate=FLOOD_RATE,
         outcome="rejected, counted (latched, reader depth 1: at least one, at most all)"),
    # /schedule: controller_node, homing_node
    Case("/schedule", "nan", lambda c: [arr([NAN, 1])],
         [(C, ["rejected.schedule.malformed"], 1, True),
          (H, ["rejected.schedule.malformed"], 1, True)],
         [(LOOP, r"data\[0\] \(k\) = nan is not a sample index")]),
    Case("/schedule", "inf", lambda c: [arr([c.k + 5000, INF])],
         [(C, ["rejected.schedule.malformed"], 1, True),
          (H, ["rejected.schedule.malformed"], 1, True)],
         [(LOOP, r"data\[1\] \(owner\) is infinite")]),
    Case("/schedule", "size", lambda c: [arr([c.k + 5000, 1, 0])],
         [(C, ["rejected.schedule.malformed"], 1, True),
          (H, ["rejected.schedule.malformed"], 1, True)], [(LOOP, r"data has 3 values")]),
    Case("/schedule", "flood", FLOODED(lambda c: [arr([NAN, 1])]),
         [(C, ["rejected.schedule.malformed"], 1, False),
          (H, ["rejected.schedule.malformed"], 1, False)], [(LOOP, r"data\[0\] \(k\) = nan")],
         rate=FLOOD_RATE,
         outcome="rejected, counted (reader depth 16: at least one, at most all)"),
    # /homing/state: controller_node (offsets: NaN before done, finite at done)
    Case("/homing/state", "nan", lambda c: [arr([c.k, 7, NAN, *c.offset[1:]])],
         [(C, ["rejected.homing/state.malformed"], 1, True)],
         [(LOOP, r"data\[2\] \(offset1\) is NaN")],
         "rejected, counted: a done state needs finite offsets (the latched offset stays)"),
    Case("/homing/state", "inf", lambda c: [arr([c.k, 7, c.offset[0], INF, c.offset[2]])],
         [(C, ["rejected.homing/state.malformed"], 1, True)],
         [(LOOP, r"data\[3\] \(offset2\) is infinite")]),
    Case("/homing/state", "size", lambda c: [arr([c.k, 7, *c.offset[:2]])],
         [(C, ["rejected.homing/state.malformed"], 1, True)], [(LOOP, r"data has 4 values")]),
    Case("/homing/state", "flood", FLOODED(lambda c: [arr([c.k, NAN, *c.offset])]),
         [(C, ["rejected.homing/state.malformed"], 1, False)], [(LOOP, r"\(phase\) is NaN")],
         rate=FLOOD_RATE,
         outcome="rejected, counted (latched, reader depth 1: at least one, at most all)"),
    # /u_ilc, /tau_ff: controller_node (whole-trial feedforwards)
    *[c for name in ("/u_ilc", "/tau_ff") for c in (
        Case(name, "nan", lambda c: [feedforward([0.0] * 7 + [NAN] + [0.0] * 22)],
             [(C, [f"rejected.{name[1:]}.malformed"], 1, True)],
             [(LOOP, r"data\[7\] \(sample k0\+2, joint 2\) is NaN")]),
        Case(name, "inf", lambda c: [feedforward([0.0] * 3 + [INF] + [0.0] * 26)],
             [(C, [f"rejected.{name[1:]}.malformed"], 1, True)],
             [(LOOP, r"data\[3\] \(sample k0\+1, joint 1\) is infinite")]),
        Case(name, "size", lambda c: [feedforward([0.0] * 29)],
             [(C, [f"rejected.{name[1:]}.malformed"], 1, True)],
             [(LOOP, r"data has 29 values, expected 3·N = 30")]),
        Case(name, "flood", FLOODED(lambda c: [feedforward([NAN] * 30)]),
             [(C, [f"rejected.{name[1:]}.malformed"], 1, False)], [(LOOP, r"is NaN")],
             rate=FLOOD_RATE,
             outcome="rejected, counted (latched, reader depth 1: at least one, at most all)"),
    )],
    # /trial/status: controller_node (trajectory_node's accepted n), homing_node
    Case("/trial/status", "nan", lambda c: [accepted(k0=NAN)],
         [(C, ["rejected.trial/status.malformed"], 1, True)],
         [(LOOP, r"k0 and n > 0, got 7, nan")]),
    Case("/trial/status", "inf", lambda c: [accepted(n=INF)],
         [(C, ["rejected.trial/status.malformed"], 1, True)], [(LOOP, r"got 7, 100, inf")]),
    Case("/trial/status", "size", lambda c: [text('{"state": "accepted", "trial_id": 7')],
         [(C, ["rejected.trial/status.malformed"], 1, True),
          (H, ["rejected.trial/status.malformed"], 1, True)], [(LOOP, r"not JSON")],
         "rejected, counted (truncated JSON)"),
    Case("/trial/status", "flood", FLOODED(lambda c: [text('{"state": "acc')]),
         [(C, ["rejected.trial/status.malformed"], 1, False),
          (H, ["rejected.trial/status.malformed"], 1, False)], [(LOOP, r"not JSON")],
         rate=FLOOD_RATE,
         outcome="rejected, counted (latched, reader depth 1: at least one, at most all)"),
]
# fault-major order: cases on one topic are far apart (its log lines are throttled, 1 s)
FAULTS = ("nan", "inf", "size", "index", "past", "future", "duplicate", "flood")
CASES.sort(key=lambda c: FAULTS.index(c.fault))
IDS = [f"{c.topic[1:].replace('/', '_')}-{c.fault}" for c in CASES]


# --- the graph ------------------------------------------------------------------------------
@dataclass
class Env:
    graph: Graph
    runner: TrialRunner
    mon: Monitor
    inj: Injector
    ns: str
    n: int
    out: Path
    p_last: int
    trial1: list
    t_topic: dict = field(default_factory=dict)   # topic -> time of its latest case
    results: list = field(default_factory=list)


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    ns = f"/fi{os.getpid()}"
    out = tmp_path_factory.mktemp("fault_injection")
    g = Graph(config_path("rrr_bringup", "bringup.yaml"), mode="lockstep", seed=3,
              overrides=CIRCLE, namespace=ns, log_dir=LOGS, echo="none")
    n = plan_n(trajectory_params(g))
    mon = Monitor(ns)
    inj = Injector(ns)
    try:
        with g, TrialRunner(g, progress=False, plots=False) as runner:
            g.start(wait=False)
            res = runner.run_trial(TrialSpec("circle", "pd", n=n), out / "first")
            assert res.status == "finished" and res.summary["complete"], res.reason
            trial1 = list(mon.trial)
            assert trial1[:2] == [1, res.k0], (trial1, res.k0)
            e = Env(g, runner, mon, inj, ns, n, out, p_last=res.k0 + res.n - 1, trial1=trial1)
            end = time.monotonic() + WAIT
            while not all(mon.latest(x)[1] for x in (C, H, P, IK, TR)) or mon.homing_state is None:
                assert time.monotonic() < end, f"no /diagnostics from {sorted(mon.status)}"
                time.sleep(0.05)
            yield e
            _write_outcomes(e)
    finally:
        inj.close()
        mon.close()


def _write_outcomes(e: Env) -> None:
    """What each case measured (the source of the table in docs/faults.md)."""
    rows = ["| topic | fault | outcome | counted (node: counter +n) |", "|---|---|---|---|"]
    for case, measured in e.results:
        got = "; ".join(f"{node}: {' or '.join(keys)} +{n}" for node, (keys, n) in measured.items())
        rows.append(f"| `{case.topic}` | {case.fault} | {case.outcome} | {got} |")
    (LOGS / "outcomes.md").write_text("\n".join(rows) + "\n")


def _plant(env) -> dict:
    return env.mon.latest(P)[1]


def _sum(flat: dict, keys) -> int:
    return sum(int(flat.get(k, 0) or 0) for k in keys)


def _log_text(env, stem: str) -> str:
    """The log of node (or process) ``stem``: its process's file (composed nodes share one)."""
    return (LOGS / f"{env.graph.process_of.get(stem, stem)}.log").read_text(errors="replace")


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_fault_is_rejected_counted_logged_and_never_reaches_the_plant(env, case):
    mon, inj = env.mon, env.inj
    assert env.graph.alive(), env.graph.describe_dead()
    inj.wait_matched(case.topic, SUBSCRIBERS[case.topic])
    # the node's error lines are throttled per topic and reason (1 s)
    last = env.t_topic.get(case.topic)
    if last is not None:
        time.sleep(max(0.0, last + 1.2 - time.monotonic()))
    before = {node: mon.latest(node) for node, *_ in case.expect}
    plant0 = _plant(env)
    logs0 = {stem: len(_log_text(env, stem)) for stem, *_ in case.log}
    js_n0 = mon.js_n
    ctx = Ctx(k=int(plant0["k"]), p_last=env.p_last, trial1=env.trial1,
              offset=list(mon.homing_state[2:5]))
    msgs = case.build(ctx)
    if case.gap:
        for m in msgs:
            inj.publish(case.topic, [m])
            time.sleep(case.gap)
    else:
        inj.publish(case.topic, msgs, case.rate)
    env.t_topic[case.topic] = time.monotonic()
    # every subscriber counts it (a status newer than the injection)
    measured = {}
    for node, keys, delta, exact in case.expect:
        seq0, flat0 = before[node]
        n0 = _sum(flat0, keys)
        end = time.monotonic() + WAIT
        while True:
            seq, flat = mon.latest(node)
            got = _sum(flat, keys) - n0
            if seq > seq0 and got >= delta:
                break
            assert time.monotonic() < end, (f"{node} counted {got} of {delta} in {keys} "
                                            f"within {WAIT} s")
            time.sleep(0.02)
        if exact:
            assert got == delta, (node, keys, got, delta)
        else:
            assert 1 <= got <= len(msgs), (node, keys, got)
        measured[node] = (keys, got)
    # named in a log line (topic and field) since the case began
    full = env.ns + case.topic if case.topic != "/clock" else "/clock"
    for stem, pattern, *named in case.log:
        named = named[0] if named else True   # False: the line names the trial, not the topic
        end = time.monotonic() + LOG_WAIT
        while True:
            new = _log_text(env, stem)[logs0[stem]:]
            hit = [ln for ln in new.splitlines()
                   if (full in ln or not named) and re.search(pattern, ln)]
            if hit:
                break
            assert time.monotonic() < end, (f"no line naming {full} and /{pattern}/ in "
                                            f"{stem}.log; new lines:\n{new[-3000:]}")
            time.sleep(0.05)
    # never reached the plant; the loop goes on
    end = time.monotonic() + WAIT
    while mon.js_n < js_n0 + 50:   # 50 more samples of the plant after the injection
        assert time.monotonic() < end and env.graph.alive(), "the loop stopped"
        time.sleep(0.02)
    assert not mon.effort_bad, mon.effort_bad[:5]
    seq0 = mon.latest(P)[0]
    end = time.monotonic() + WAIT
    while mon.latest(P)[0] <= seq0:
        assert time.monotonic() < end, "no new plant status"
        time.sleep(0.02)
    plant = _plant(env)
    assert plant["timeouts"] == 0, plant
    if case.topic != "/tau" and case.topic != "/trial/recorded":
        assert plant["rejected"] == plant0["rejected"], (plant0["rejected"], plant["rejected"])
    ctl = mon.latest(C)[1]
    assert ctl.get("fault") in (None, "null"), ctl.get("fault")
    env.results.append((case, measured))


def test_a_trial_after_every_fault_finishes_complete(env):
    """The graph that took every case runs another trial: finished, complete, no fault."""
    res = env.runner.run_trial(TrialSpec("circle", "pd", n=env.n), env.out / "after")
    assert res.status == "finished", res.reason
    assert res.summary["complete"] is True, res.summary
    ctl = env.mon.latest(C)[1]
    assert ctl.get("fault") in (None, "null") and int(ctl.get("faults", 0)) == 0, ctl
    assert not env.mon.effort_bad, env.mon.effort_bad[:5]
    assert _plant(env)["timeouts"] == 0
