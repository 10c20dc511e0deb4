"""trajectory_node and ik_node over real DDS on localhost.

The test process plays the plant and the runner: it publishes the pacing messages
(/clock, or /joint_states headers for the real-time mode) and /trial, and records
/p_r, /q_r and /trial/status. Driving the pace from the test (instead of a plant in
lock-step, which needs a controller to advance) makes the "at most lead samples ahead"
check exact; like the lock-step plant, it passes sample k only once the /q_r of k has
arrived (counted), so the references run at most `lead` ahead of their consumer.

- A trial's /q_r (trajectory_node for the joint-space samples, ik_node for the rest)
  arrives for every k exactly once and equals Plan.joint_reference to 1e-9; /p_r equals
  the plan's rows; nothing is published more than `lead` samples ahead; a wrong n and a
  late k0 are refused, n = 0 is accepted with the plan's n; samples wait for a late
  ik_node instead of being lost.
- An invalid plan is refused on /trial/status naming the sample (invalid_plan: refuse),
  or ends the node with exit code 2 naming it (default); bad parameters exit 2.
- ik_node rejects bad /p_r samples (NaN, wrong size, unreachable, bad flag) naming the
  topic, sample and reason, publishes no /q_r for them and keeps going; a seed /q_r that
  comes late is waited for; without one the IK starts unseeded after seed_timeout.
"""
from __future__ import annotations

import json
import math
import re
import time

import numpy as np
import pytest
import rclpy
from rrr_trajectory.plan import PLAN_TYPES
from rclpy.context import Context
from rclpy.node import Node

from rrr_common import topics as T
from rrr_common.msgs import ArrayPacker, JointStatePacker, k_to_stamp
from rrr_common.paths import config_path
from rrr_common.testing.recorder import Recorder
from rrr_trajectory import make_plan
from rrr_trajectory.plan import joint_reference
from rrr_trajectory.stream import reference_stream

TRAJ_CFG = str(config_path("rrr_trajectory", "trajectory_node.yaml"))
IK_CFG = str(config_path("rrr_kinematics", "ik_node.yaml"))
from rrr_common.protocol import Ts, is_pacer_ready  # noqa: E402
TWO_PI = 2.0 * math.pi
LEAD = 200

CIRCLE = {"type": "circle", "circle.n_circles": 1}
_q0 = make_plan(CIRCLE).q_start
TURNS = {**CIRCLE, "startup.t_joint": 2.0,
         "startup.q_start": (_q0 + TWO_PI * np.array([1.0, -1.0, 1.0])).tolist()}
TRIAL_STATUS = T.TRIAL_STATUS
# no controller in these tests: the recorder (node "recorder") consumes ik_node's /q_r
IK = {"q_r_subscribers": ["recorder"]}


class Driver:
    """The test's own node (own context): publishes pace, /trial, /p_r, /q_r."""

    def __init__(self, ns: str):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("driver", namespace=ns, context=self.ctx,
                         start_parameter_services=False, enable_rosout=False)
        self.pubs = {}
        self.clock_msg = T.CLOCK.type()
        self.js = JointStatePacker()
        self.q_r = ArrayPacker(T.Q_R)

    def pub(self, topic):
        if topic.name not in self.pubs:
            # /clock in the test's namespace (the nodes remap it, see CLOCK_REMAP): other
            # graphs on the domain, e.g. a plant, publish the global /clock
            name = "clock" if topic is T.CLOCK else topic.ros_name
            self.pubs[topic.name] = self.node.create_publisher(topic.type, name, topic.qos)
        return self.pubs[topic.name]

    def wait_matched(self, topic, n: int = 1, timeout: float = 30.0) -> None:
        pub = self.pub(topic)
        end = time.monotonic() + timeout
        while pub.get_subscription_count() < n:
            assert time.monotonic() < end, f"nobody subscribed to {topic.name}"
            time.sleep(0.02)

    def pace(self, k: int, kind: str = "clock") -> None:
        if kind == "clock":
            k_to_stamp(k, self.clock_msg.clock)
            self.pub(T.CLOCK).publish(self.clock_msg)
        else:
            self.pub(T.JOINT_STATES).publish(self.js.pack(k, np.zeros(3), np.zeros(3)))

    def send_trial(self, trial_id, k0, n, feedback=0) -> None:
        msg = T.TRIAL.type()
        msg.data = [float(trial_id), float(k0), float(n), float(feedback)]
        self.pub(T.TRIAL).publish(msg)

    def send_p_r(self, values) -> None:
        msg = T.P_R.type()
        msg.data = [float(v) for v in values]
        self.pub(T.P_R).publish(msg)

    def send_q_r(self, row) -> None:
        self.pub(T.Q_R).publish(self.q_r.pack(int(row[0]), row[1:]))

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.try_shutdown()


@pytest.fixture
def driver(ns):
    d = Driver(ns)
    try:
        yield d
    finally:
        d.close()


def wait_for(cond, timeout: float, what: str, log=None):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            pytest.fail(f"timed out waiting for {what}" + (f"; log:\n{log()[-3000:]}" if log
                                                            else ""))
        time.sleep(0.01)


def statuses(rec) -> list[dict]:
    return [json.loads(m.data) for m in rec.messages(TRIAL_STATUS)]


def status_of(rec, trial_id):
    for s in statuses(rec):
        if s["trial_id"] == trial_id:
            return s
    return None


def wait_status_link(rec, traj, timeout: float = 30.0) -> None:
    """Wait until the recorder has trajectory_node's "ready" on /trial/status (sent at the
    node's first pace): from then on a status the node publishes goes to a reader both
    sides have matched. Call it after the first pace and before the first /trial.

    Why: the test otherwise measures discovery, not the node. /trial/status is latched
    with depth 1, so a reader matched only after two statuses gets just the second, and
    matching a process that has just started took seconds on a loaded machine (CI with two
    CPU hogs: no trial status within 10 s although the node refused the trial 5 ms after
    it arrived; here, a reader next to a peer killed a moment before got a new writer's
    latched sample only after about 3 s). The trial runner waits for the same "ready"
    before homing starts (TrialRunner._pacer_ready); discovery gets its own deadline and
    its own message here."""
    wait_for(lambda: any(is_pacer_ready(s) for s in statuses(rec)), timeout,
             "trajectory_node's 'ready' on /trial/status (the recorder's reader matched)",
             traj.log)


def counters(log: str) -> dict:
    found = re.findall(r"finished: (\{.*\})", log)
    assert found, f"no final counters in the log:\n{log[-3000:]}"
    return json.loads(found[-1])


def by_k(msgs, width: int) -> dict:
    out = {}
    for m in msgs:
        d = np.array(m.data)
        assert d.size == width
        k = int(d[0])
        assert k not in out, f"sample {k} published twice"
        out[k] = d
    return out


def clock_remap(ns: str) -> list[str]:
    """The trajectory node's /clock, moved into the test's namespace."""
    return ["-r", f"/clock:={ns}/clock"]


def start_traj(nodes, params: dict):
    """trajectory_node; no controller in these tests: only ik_node must subscribe."""
    return nodes.start("trajectory_node", {"q_r_subscribers": ["ik_node"], **params},
                       config=TRAJ_CFG, extra=clock_remap(nodes.ns))


def subscribers(log: str, topic: str) -> int:
    """The latest subscriber count trajectory_node logged for ``topic``."""
    found = re.findall(rf"{re.escape(topic)}: (\d+) subscribers", log)
    return int(found[-1]) if found else 0


def start_pair(nodes, traj: dict, n_subscribers: int = 2):
    """ik_node, then trajectory_node; wait until trajectory_node's /p_r and /q_r have
    ``n_subscribers`` (ik_node and the recorder): processes started together can take a
    few seconds to discover each other, and references published before that are lost."""
    i = nodes.start("ik_node", IK, config=IK_CFG)
    t = start_traj(nodes, traj)
    wait_for(lambda: "plan ready" in t.log() or t.returncode is not None, 30,
             "trajectory_node to start", t.log)
    assert t.returncode is None, t.log()
    wait_for(lambda: "ready:" in i.log() or i.returncode is not None, 30,
             "ik_node to start", i.log)
    assert i.returncode is None, i.log()
    for topic in (T.P_R, T.Q_R):
        wait_for(lambda: subscribers(t.log(), nodes.ns + topic.name) >= n_subscribers, 30,
                 f"{n_subscribers} subscribers of {topic.name}", t.log)
    return t, i


def run_closed_loop(driver, rec, ref, pace: str, k_start: int, *procs) -> None:
    """Pace as a lock-step plant would: it can only pass sample k once the controller has
    the /q_r of k (here: as many /q_r as samples of the trial so far)."""
    n = ref.n
    end = time.monotonic() + 60
    while rec.count(T.Q_R) < n or rec.count(T.P_R) < n:
        assert time.monotonic() < end, (
            f"timed out: {rec.count(T.Q_R)} /q_r, {rec.count(T.P_R)} /p_r of {n}\n"
            + "\n".join(p.log()[-2000:] for p in procs))
        driver.pace(max(k_start, min(ref.k0 + rec.count(T.Q_R), ref.k_end)), pace)
        time.sleep(0.001)


def check_references(p_msgs, q_msgs, ref, Q) -> np.ndarray:
    """Every k of the trial exactly once on /p_r (= the plan's rows) and /q_r (= Q, the
    plan's joint reference, to 1e-9); returns the /q_r values (n, 9)."""
    k0, n = ref.k0, ref.n
    p = by_k(p_msgs, 11)
    q = by_k(q_msgs, 10)
    assert sorted(p) == list(range(k0, k0 + n))
    assert sorted(q) == list(range(k0, k0 + n)), "missing or extra /q_r samples"
    assert np.array_equal(np.array([p[k] for k in sorted(p)]), ref.p_rows)
    QR = np.array([q[k][1:] for k in sorted(q)])
    err = np.abs(QR - Q).max()
    assert err <= 1e-9, f"/q_r differs from Plan.joint_reference by {err:.3g}"
    return QR


# ------------------------------------------------------------------------ whole trial
@pytest.mark.parametrize("pace, cfg", [("clock", CIRCLE), ("joint_states", TURNS)],
                         ids=["clock-circle", "joint_states-turns"])
def test_trial_references_equal_the_plan(nodes, driver, pace, cfg):
    plan = make_plan(cfg)
    k0 = 1000
    ref = reference_stream(plan, k0)
    n = ref.n
    Q = plan.joint_reference(np.arange(n) * Ts)
    pace_topic = T.CLOCK if pace == "clock" else T.JOINT_STATES
    with Recorder([T.P_R, T.Q_R, TRIAL_STATUS], namespace=nodes.ns) as rec:
        traj, ik = start_pair(nodes, {**cfg, "pace": pace, "lead": LEAD})
        assert rec.wait_for_publishers(timeout=30)
        wait_for(lambda: rec.publisher_count(T.Q_R) >= 2, 30, "both /q_r publishers")
        driver.wait_matched(pace_topic)
        driver.wait_matched(T.TRIAL)
        driver.pace(500, pace)
        wait_status_link(rec, traj)

        # a wrong n is refused, naming the plan's n; n = 0 is accepted with it
        driver.send_trial(1, k0, 5)
        wait_for(lambda: status_of(rec, 1), 10, "trial 1 status", traj.log)
        s1 = status_of(rec, 1)
        assert s1["state"] == "refused" and s1["n"] is None and s1["n_plan"] == n
        assert f"n = 5 does not match the plan's {n} samples" in s1["reason"]
        driver.send_trial(2, k0, 0, 1)
        wait_for(lambda: status_of(rec, 2), 10, "trial 2 status", traj.log)
        s2 = status_of(rec, 2)
        assert s2 == {"node": "trajectory_node", "trial_id": 2, "state": "accepted",
                      "k0": k0, "n": n, "n_requested": 0, "n_plan": n,
                      "n_joint": ref.n_joint, "duration": plan.duration, "type": "circle",
                      "feedback": 1, "reason": None, "sample": None, "t": None, "k": None}

        # nothing before k0 - lead; then exactly up to pace + lead
        time.sleep(0.3)
        assert rec.count(T.P_R) == 0
        driver.pace(k0 - LEAD + 100, pace)
        wait_for(lambda: rec.count(T.P_R) >= 101, 10, "the first 101 /p_r", traj.log)
        time.sleep(0.3)
        ks = [int(m.data[0]) for m in rec.messages(T.P_R)]
        assert ks == list(range(k0, k0 + 101)), "published beyond pace + lead"

        run_closed_loop(driver, rec, ref, pace, k0 - LEAD + 100, traj, ik)

        # a trial whose k0 has passed is refused
        driver.send_trial(3, 2000, 0)
        wait_for(lambda: status_of(rec, 3), 10, "trial 3 status", traj.log)
        s3 = status_of(rec, 3)
        assert s3["state"] == "refused" and "would start late" in s3["reason"]
        time.sleep(0.2)
        assert traj.stop() == 0 and ik.stop() == 0
        p_msgs, q_msgs = rec.messages(T.P_R), rec.messages(T.Q_R)

    QR = check_references(p_msgs, q_msgs, ref, Q)
    # the offline joint reference of the whole plan is what the two nodes published
    assert np.array_equal(QR, np.hstack(joint_reference(plan)))
    if cfg is TURNS:  # the IK kept q_start's whole turns
        assert QR[-1, 0] > math.pi and QR[-1, 1] < -math.pi

    ct, ci = counters(traj.log()), counters(ik.log())
    assert ct["p_r"] == n and ct["q_r"] == ref.n_joint
    assert ct["trials_accepted"] == 1 and ct["trials_refused"] == 2
    assert ci["published"] == n - ref.n_joint and ci["rejected"] == 0
    assert ci["seeded"] == 1 and ci["unseeded"] == 0 and ci["jumps"] == 0
    print(f"\n{pace}: trajectory_node {ct}\nik_node {ci}")


def test_samples_wait_for_a_late_ik_node(nodes, driver):
    """A trial accepted before ik_node has subscribed: its samples are held (warning
    naming ik_node) until it has, then run complete and exact."""
    plan = make_plan(CIRCLE)
    k0 = 1000
    ref = reference_stream(plan, k0)
    Q = plan.joint_reference(np.arange(ref.n) * Ts)
    ns = nodes.ns
    with Recorder([T.P_R, T.Q_R, TRIAL_STATUS], namespace=ns) as rec:
        traj = start_traj(nodes, {**CIRCLE, "lead": LEAD})
        wait_for(lambda: subscribers(traj.log(), ns + "/q_r") >= 1, 30, "the recorder",
                 traj.log)
        driver.wait_matched(T.CLOCK)
        driver.wait_matched(T.TRIAL)
        driver.pace(k0 - LEAD + 100)
        wait_status_link(rec, traj)
        driver.send_trial(4, k0, 0)
        wait_for(lambda: status_of(rec, 4), 10, "trial 4 status", traj.log)
        assert status_of(rec, 4)["state"] == "accepted"
        wait_for(lambda: "holding its samples" in traj.log(), 10, "the hold warning",
                 traj.log)
        time.sleep(0.3)
        assert rec.count(T.P_R) == 0 and rec.count(T.Q_R) == 0
        assert (f"trial 4: holding its samples until these subscribe: ik_node on {ns}/p_r, "
                f"ik_node on {ns}/q_r") in traj.log()
        ik = nodes.start("ik_node", IK, config=IK_CFG)
        run_closed_loop(driver, rec, ref, "clock", k0 - LEAD + 100, traj, ik)
        time.sleep(0.2)
        assert traj.stop() == 0 and ik.stop() == 0
        check_references(rec.messages(T.P_R), rec.messages(T.Q_R), ref, Q)
    assert counters(ik.log())["seeded"] == 1


# ---------------------------------------------------------------------- invalid plans
BEYOND = {"type": "circle", "circle.r": 0.45, "circle.tf": 4.0, "circle.n_circles": 1}


def _plan_error(cfg):
    with pytest.raises(ValueError) as exc:
        make_plan(cfg)
    return exc.value


@pytest.mark.parametrize("cfg", [BEYOND, {**CIRCLE, "circle.r": 0.5}],
                         ids=["leaves-workspace", "unreachable-start"])
def test_invalid_trial_is_refused_naming_the_sample(nodes, driver, cfg):
    err = _plan_error(cfg)
    sample = getattr(err, "sample", None)
    with Recorder([TRIAL_STATUS], namespace=nodes.ns) as rec:
        traj = start_traj(nodes, {**cfg, "invalid_plan": "refuse"})
        wait_for(lambda: "every /trial will be refused" in traj.log()
                 or traj.returncode is not None, 30, "trajectory_node to start", traj.log)
        driver.wait_matched(T.CLOCK)
        driver.wait_matched(T.TRIAL)
        driver.pace(0)
        wait_status_link(rec, traj)
        driver.send_trial(7, 1000, 0)
        wait_for(lambda: status_of(rec, 7), 10, "trial 7 status", traj.log)
        s = status_of(rec, 7)
        assert traj.returncode is None
    assert s["state"] == "refused" and s["n"] is None and s["n_plan"] is None
    assert str(err) in s["reason"]
    assert s["sample"] == sample
    if sample is not None:  # the workspace case: sample, time, absolute k, condition
        assert s["k"] == 1000 + sample and s["t"] == pytest.approx(sample * Ts)
        assert f"sample {sample}: t = {sample * Ts:.3f} s (circle): tip position" in s["reason"]
        assert "beyond reach" in s["reason"]
    else:
        assert "startup: q_start" in s["reason"]
    assert f"trial 7 refused: the circle trajectory is invalid: {err}" in traj.log()


@pytest.mark.parametrize("exe, params, message", [
    ("trajectory_node", {"circle.r": -0.1}, "parameter 'circle.r' must be > 0, got -0.1"),
    ("trajectory_node", {"type": "spiral"},
     "parameter 'type' must be one of "
     + ", ".join(f"'{t}'" for t in PLAN_TYPES) + ", got 'spiral'"),
    ("trajectory_node", {"lead": 0}, "parameter 'lead' must be >= 1, got 0"),
    ("trajectory_node", {"circle.rr": 1.0}, "parameter 'circle.rr' is unknown to this node"),
    ("trajectory_node", {"circle.n_circles": 1.5},
     "parameter 'circle.n_circles' must be an integer, got 1.5"),
    ("trajectory_node", {"writing.font": "nofont"}, "unknown Hershey font 'nofont'"),
    ("trajectory_node", {"startup.q_start": [0.1, 0.2]},
     "parameter 'startup.q_start' must have 0 or 3 values"),
    ("trajectory_node", BEYOND, None),  # the plan leaves the workspace: names the sample
    ("ik_node", {"ik.elbow": "sideways"},
     "parameter 'ik.elbow' must be one of 'auto', 'down', 'up', got 'sideways'"),
    ("ik_node", {"margins.min_rho": 0.0}, "parameter 'margins.min_rho' must be > 0, got 0.0"),
], ids=lambda v: v if isinstance(v, str) else None)
def test_bad_start_up_exits_2_naming_it(nodes, exe, params, message):
    if message is None:
        message = f"the circle trajectory is invalid: {_plan_error(params)}"
        assert "sample " in message and "beyond reach" in message
    cfg = TRAJ_CFG if exe == "trajectory_node" else IK_CFG
    proc = nodes.start(exe, params, config=cfg)
    rc = proc.wait(timeout=30)
    log = proc.log()
    assert rc == 2, log
    assert "Traceback" not in log
    last = log.strip().splitlines()[-1]
    assert last.startswith(f"{exe}: ") and message in last, log


# ----------------------------------------------------------------------------- ik_node
def ik_rows(k_start: int, count: int):
    """The TURNS plan's stream from k_start: (stream, joint reference Q of every sample,
    joint-space samples nj, the first ``count`` tip-space /p_r rows)."""
    plan = make_plan(TURNS)
    ref = reference_stream(plan, k_start)
    Q = plan.joint_reference(np.arange(ref.n) * Ts)
    nj = ref.n_joint
    return ref, Q, nj, ref.p_rows[nj:nj + count]


def test_ik_node_rejects_bad_samples_and_keeps_going(nodes, driver):
    k0 = 20000
    ref, Q, nj, rows = ik_rows(k0, 30)
    bad = {5: "nan", 10: "size", 12: "unreachable", 15: "flag"}
    ns_p, ns_q = f"{nodes.ns}/p_r", f"{nodes.ns}/q_r"
    with Recorder([T.Q_R], namespace=nodes.ns) as rec:
        # seed_timeout well above the 0.2 s the seed comes late (a loaded machine must not
        # turn segment 1 unseeded), yet short enough for segment 2 to time out
        ik = nodes.start("ik_node", {**IK, "seed_timeout": 2.0}, config=IK_CFG)
        driver.wait_matched(T.P_R)
        driver.wait_matched(T.Q_R, 2)
        # segment 1: /p_r first, its seed /q_r (sample before) 0.2 s later
        for j, row in enumerate(rows):
            v = row.copy()
            if bad.get(j) == "nan":
                v[2] = math.nan
            elif bad.get(j) == "unreachable":
                v[1:4] = (0.0, 0.0, 0.56)
            elif bad.get(j) == "flag":
                v[10] = 2.0
            driver.send_p_r(v[:10] if bad.get(j) == "size" else v)
        time.sleep(0.2)
        assert rec.count(T.Q_R) == 0, "published before the seed came"
        driver.send_q_r(ref.q_rows[-1])
        good = [j for j in range(len(rows)) if j not in bad]
        wait_for(lambda: rec.count(T.Q_R) >= 1 + len(good), 10, "the segment's /q_r", ik.log)
        assert ik.returncode is None, "ik_node stopped"
        # segment 2: no seed at all -> unseeded after seed_timeout, with a warning
        k2 = 90000
        for j, row in enumerate(rows[:10]):
            v = row.copy()
            v[0] = k2 + j
            driver.send_p_r(v)
        wait_for(lambda: rec.count(T.Q_R) >= 1 + len(good) + 10, 10, "unseeded /q_r", ik.log)
        time.sleep(0.2)
        assert ik.returncode is None
        assert ik.stop() == 0
        q = by_k(rec.messages(T.Q_R), 10)

    log = ik.log()
    k_of = {j: int(rows[j, 0]) for j in bad}
    assert f"{ns_p}: sample {k_of[5]} rejected: data[2] (y) is NaN; no {ns_q}" in log, log
    assert (f"{ns_p}: sample {k_of[10]} rejected: data has 10 values, expected 11 = [k, x, y, "
            f"z, xd, yd, zd, xdd, ydd, zdd, ik]; no {ns_q} published for it") in log
    assert f"{ns_p}: sample {k_of[12]} rejected: tip position (0, 0, 0.56) is inside" in log
    assert f"{ns_p}: sample {k_of[15]} rejected: data[10] (ik) = 2.0 is not 0 or 1" in log
    assert f"no {ns_q} for sample {k2 - 1}" in log and "without a seed" in log
    assert "Traceback" not in log
    seg1 = sorted(k for k in q if k0 <= k < k2)
    assert seg1 == [k0 + nj - 1] + [int(rows[j, 0]) for j in good]
    for j in good:
        k = int(rows[j, 0])
        assert np.abs(q[k][1:] - Q[nj + j]).max() <= 1e-9, j
    # unseeded: the same motion, but q1, q2, q3 in the IK's own turns
    seg2 = np.array([q[k2 + j][1:] for j in range(10)])
    turns = np.rint((Q[nj:nj + 10, :3] - seg2[:, :3]) / TWO_PI)
    assert np.all(turns == [1.0, -1.0, 1.0])
    assert np.abs(seg2[:, :3] + TWO_PI * turns - Q[nj:nj + 10, :3]).max() <= 1e-9
    c = counters(log)
    assert c["rejected"] == len(bad) and c["published"] == len(good) + 10
    # segment 2 waited for its seed (in vain); segment 1 did too unless its /p_r reached
    # the IK after the seed sent 0.2 s later (a loaded machine): either way it is seeded
    assert c["seeded"] == 1 and c["unseeded"] == 1 and 1 <= c["waited"] <= 2, c
