"""homing_node over DDS on localhost (fixtures: tests/integration/conftest.py).

- plant_node + homing_node in lock-step: homing reaches done (read on /homing/state),
  every sample is answered, and the published offset calibrates the encoders;
- the schedule: without own_at_start nothing is published until [0, 1] arrives; an
  entry handing the arm to nobody stops /tau at its k_from (/homing/state stays done);
  gaining ownership again restarts homing, which finds the same offset;
- a NaN in /joint_states or /homing_sensors, and foreign messages (NaN stamped 1e6
  samples ahead, repeated; far-future, past, wrong-size ones) are rejected by the sample
  gate (error naming topic and field, counted per reason) before they change anything:
  that sample gets no /tau, the sample index does not move (a fake plant in this process);
- a bad parameter (also tau_max above the motor limits) exits with code 2 naming it.
"""
from __future__ import annotations

import math
import re
import threading
import time

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.context import Context
from rclpy.node import Node

from rrr_common import qos as Q
from rrr_common import topics as T
from rrr_common.msgs import ArrayPacker, JointStatePacker, stamp_to_k
from rrr_common.node import spin
from rrr_common.paths import config_path
from rrr_common.testing.recorder import Recorder
from rrr_control.homing import PHASE_INDEX, PHASES

HOME = np.array([0.0, -math.pi / 2, 0.0])
DONE = PHASE_INDEX["done"]


def wrap(x):
    return (np.asarray(x) + math.pi) % (2 * math.pi) - math.pi


def states(rec) -> list[tuple[int, str, np.ndarray]]:
    return [(int(m.data[0]), PHASES[int(m.data[1])], np.array(m.data[2:5]))
            for m in rec.messages(T.HOMING_STATE)]


def by_k(msgs) -> dict[int, np.ndarray]:
    out = {}
    for m in msgs:
        out.setdefault(stamp_to_k(m.header.stamp), np.array(m.position))
    return out


class Scheduler:
    """Publishes /schedule entries (latched) from this process."""

    def __init__(self, ns: str):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("test_scheduler", namespace=ns, context=self.ctx,
                         start_parameter_services=False, enable_rosout=False)
        # writer history > 1: entries published back to back must all be delivered
        self.pub = self.node.create_publisher(T.SCHEDULE.type, T.SCHEDULE.ros_name,
                                              Q.with_depth(T.SCHEDULE.qos, 16))

    def publish(self, k_from: int, owner: int) -> None:
        msg = T.SCHEDULE.type()
        msg.data = [float(k_from), float(owner)]
        self.pub.publish(msg)

    def wait_for_subscriber(self, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while self.pub.get_subscription_count() == 0:
            assert time.monotonic() < end, "homing_node never subscribed to /schedule"
            time.sleep(0.02)

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.try_shutdown()


def wait_state(rec, pred, timeout: float, what: str, log=lambda: ""):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for s in states(rec):
            if pred(s):
                return s
        time.sleep(0.02)
    pytest.fail(f"no /homing/state {what} within {timeout} s: {states(rec)}\n{log()[-3000:]}")


RECORDED = [T.HOMING_STATE, T.TAU, T.JOINT_STATES, T.JOINT_STATES_TRUE, T.PLANT_STATUS]


def test_plant_and_homing_reach_done_in_lockstep_and_calibrate(nodes, tmp_path):
    """From anywhere on the circle with a random encoder offset (plant_config)."""
    cfg = tmp_path / "anywhere.yaml"
    cfg.write_text(yaml.safe_dump({"initial": {"q_min": [-math.pi] * 3, "q_max": [math.pi] * 3},
                                   "encoder": {"offset": [12.3, -4.56, 0.789]}}))
    # the shipped parameter file, keyed for any namespace (the tests run in their own)
    doc = yaml.safe_load(config_path("rrr_control", "homing_node.yaml").read_text())
    params = tmp_path / "homing.yaml"
    params.write_text(yaml.safe_dump({"/**/homing_node": doc["/**/homing_node"]}))
    n = 12000
    with Recorder(RECORDED, namespace=nodes.ns) as rec:
        p = nodes.start("plant_node", {"max_samples": n, "seed": 4, "plant_config": str(cfg),
                                       "command_timeout": 2.0})  # (a loaded machine)
        assert rec.wait_for_publishers([T.JOINT_STATES], timeout=30), p.log()[-2000:]
        h = nodes.start("homing_node", config=str(params))
        rc = p.wait(timeout=120)
        assert rc == 0, p.log()[-3000:]
        time.sleep(0.3)
    st = states(rec)
    phases = [s[1] for s in st]
    every = ["search_sensor", "hold_sensor", "search_z", "hold_z", "move_home", "hold_home",
             "done"]
    # the node went through every phase in order (its log) ...
    assert re.findall(r"phase (\w+) at sample", h.log()) == every, h.log()[-3000:]
    # ... and /homing/state said so; a recorder whose match with the (latched, depth 1)
    # writer came late on a loaded machine has only the later phases: a suffix
    assert phases and phases == every[len(every) - len(phases):], (st, h.log()[-3000:])
    k_done, _, offset = st[-1]
    assert k_done < n and np.all(np.isfinite(offset))
    assert all(np.all(np.isnan(s[2])) for s in st[:-1])  # NaN before done
    status = p.status()  # every sample answered in time, none malformed
    assert status["samples"] == n and status["timeouts"] == 0 and status["rejected"] == 0, \
        status
    # calibration: encoder + offset = true motor angle (mod 2 pi) within one count, at done
    # and at the end (the arm held at home all along)
    enc, true = by_k(rec.messages(T.JOINT_STATES)), by_k(rec.messages(T.JOINT_STATES_TRUE))
    for k in (k_done, n):
        err = wrap(enc[k] + offset - true[k])
        assert np.all(np.abs(err) < 1e-5), (k, err)
        assert np.all(np.abs(wrap(true[k] - HOME)) < 1e-5), (k, wrap(true[k] - HOME))
    assert "phase done at sample" in h.log()
    h.stop()
    assert h.status()["owned"] == n + 1 and h.status()["rejected_total"] == 0, h.status()


def test_schedule_hands_over_and_regaining_ownership_restarts(nodes):
    sched = Scheduler(nodes.ns)
    try:
        with Recorder(RECORDED, namespace=nodes.ns) as rec:
            p = nodes.start("plant_node", {"max_samples": 9000, "seed": 2,
                                           "command_timeout": 0.1})
            assert rec.wait_for_publishers([T.JOINT_STATES], timeout=30)
            h = nodes.start("homing_node", {"own_at_start": False})
            sched.wait_for_subscriber()
            wait_state(rec, lambda s: s[1] == "idle", 30, "idle (sample 0 seen)", h.log)
            time.sleep(0.3)  # the plant republishes sample 0 meanwhile
            assert not rec.messages(T.TAU), "published /tau without owning"
            assert [s[1] for s in states(rec)] == ["idle"]
            sched.publish(0, 1)  # the plant still waits at sample 0: homing starts now
            k_done, _, off1 = wait_state(rec, lambda s: s[1] == "done", 60, "done", h.log)
            k_now = max(int(m.data[0]) for m in rec.messages(T.TAU))
            k1 = k_now + 1500
            sched.publish(k1, 0)   # nobody: the plant times out, zero torque
            k2 = k1 + 10
            sched.publish(k2, 1)   # homing again
            _, _, off2 = wait_state(rec, lambda s: s[1] == "done" and s[0] > k2, 60,
                                    "done after the restart", h.log)
            assert p.wait(timeout=120) == 0
            time.sleep(0.3)
        ks = {int(m.data[0]) for m in rec.messages(T.TAU)}
        assert not ks & set(range(k1, k2)), "published /tau for samples it did not own"
        assert k2 in ks
        # homing answered every sample but those nobody owned (the plant timed out there)
        assert p.status()["timeouts"] >= k2 - k1, p.status()
        h.stop()
        hs = h.status()
        assert hs["samples"] == 9001 and hs["owned"] == 9001 - (k2 - k1), hs
        phases = [s[1] for s in states(rec)]
        assert phases.count("done") == 2 and phases.count("idle") == 1, phases
        # losing ownership at done left the state alone: next state is the restart at k2
        i = phases.index("done")
        assert states(rec)[i + 1][0] == k2 and phases[i + 1] == "search_sensor"
        np.testing.assert_array_equal(off1, off2)  # same Z-pulses, same latches
        log = h.log()
        assert f"ownership ended at sample {k1}" in log and "stays done" in log
    finally:
        sched.close()


class FakePlant:
    """Lock-step plant stand-in: publishes /joint_states and /homing_sensors of sample k,
    waits for /tau k, then k+1; ``nan_js``/``nan_hs``: samples with a NaN field, which
    must get no /tau (the plant steps on after ``skip_wait`` s, as after its timeout);
    ``inject``: {k: fn(fake)} called before sample k is published (foreign messages)."""

    def __init__(self, ns: str, nan_js: int, nan_hs: int, inject=None, skip_wait: float = 0.5):
        self.nan_js, self.nan_hs = nan_js, nan_hs
        self.inject = inject or {}
        self.skip_wait = skip_wait
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("fake_plant", namespace=ns, context=self.ctx,
                         start_parameter_services=False, enable_rosout=False)
        self.node.exit_code = None
        mk = self.node.create_publisher
        self.pub_js = mk(T.JOINT_STATES.type, T.JOINT_STATES.ros_name, T.JOINT_STATES.qos)
        self.pub_hs = mk(T.HOMING_SENSORS.type, T.HOMING_SENSORS.ros_name, T.HOMING_SENSORS.qos)
        self.js, self.hs = JointStatePacker(), ArrayPacker(T.HOMING_SENSORS)
        self.tau: dict[int, np.ndarray] = {}
        self.tau_ks: list[int] = []
        self.event = threading.Event()
        self.sub = self.node.create_subscription(T.TAU.type, T.TAU.ros_name, self._on_tau,
                                                 T.TAU.qos)
        self.node.hot_subscriptions = [self.sub]
        self.thread = threading.Thread(target=spin, args=(self.node,), daemon=True)
        self.thread.start()

    def _on_tau(self, msg) -> None:
        self.tau_ks.append(int(msg.data[0]))
        self.tau.setdefault(int(msg.data[0]), np.array(msg.data[1:]))
        self.event.set()

    def run(self, n: int) -> None:
        end = time.monotonic() + 30
        while self.sub.get_publisher_count() == 0 or self.pub_hs.get_subscription_count() == 0:
            assert time.monotonic() < end, "homing_node never appeared"
            time.sleep(0.02)
        for k in range(n):
            if k in self.inject:
                self.inject[k](self)
            q = np.array([0.1 + 1e-3 * k, 0.2, 0.3])  # a drifting arm: the torque changes
            msg = self.js.pack(k, q, np.zeros(3), np.zeros(3))
            if k == self.nan_js:
                msg.position[1] = float("nan")
            hs = self.hs.pack(k, np.zeros(3), np.zeros(3), np.full(3, np.nan))
            if k == self.nan_hs:
                hs.data[2] = float("nan")  # sensor2
            if k in (self.nan_js, self.nan_hs):
                self.pub_js.publish(msg)
                self.pub_hs.publish(hs)
                time.sleep(self.skip_wait)  # no answer may come; then on, as after a timeout
                assert k not in self.tau, f"sample {k} (rejected) was answered"
            else:
                for _ in range(50):  # until /tau k (re-send like the plant does at the start)
                    self.event.clear()
                    self.pub_js.publish(msg)
                    self.pub_hs.publish(hs)
                    if self.event.wait(0.2) and k in self.tau:
                        break
                assert k in self.tau, f"no /tau for sample {k}"
            msg.position[1] = 0.2

    def close(self) -> None:
        self.node.exit_code = 0
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


FAR = 1_000_000


def _inject_foreign(fake: "FakePlant") -> None:
    """Before sample 40: the tester's NaN /joint_states 1e6 samples ahead, 50 times; a
    finite one as far ahead; one from the past; /homing_sensors far ahead and wrong-size."""
    js = JointStatePacker()
    bad = js.pack(40 + FAR, [float("nan")] * 3, np.zeros(3), np.zeros(3))
    for _ in range(50):
        fake.pub_js.publish(bad)
        time.sleep(0.002)
    fake.pub_js.publish(JointStatePacker().pack(40 + FAR, [0.1, 0.2, 0.3], np.zeros(3),
                                                np.zeros(3)))
    fake.pub_js.publish(JointStatePacker().pack(10, [0.1, 0.2, 0.3], np.zeros(3), np.zeros(3)))
    hs = ArrayPacker(T.HOMING_SENSORS)
    fake.pub_hs.publish(hs.pack(40 + FAR, np.ones(3), np.ones(3), np.zeros(3)))
    short = T.HOMING_SENSORS.type()
    short.data = [40.0, 1.0, 1.0, 1.0, 0.0]
    fake.pub_hs.publish(short)
    time.sleep(0.2)


def test_bad_and_foreign_inputs_are_rejected_first_and_get_no_answer(nodes):
    h = nodes.start("homing_node")
    fake = FakePlant(nodes.ns, nan_js=30, nan_hs=60, inject={40: _inject_foreign})
    try:
        fake.run(80)
    finally:
        fake.close()
    tau = fake.tau
    # no answer for the rejected samples, nor for any injected k; all others answered
    assert set(tau) == set(range(80)) - {30, 60}, sorted(set(range(80)) - set(tau))
    assert max(fake.tau_ks) == 79 and min(fake.tau_ks) == 0
    assert not np.array_equal(tau[31], tau[29])  # and then it goes on computing
    assert all(np.all(np.isfinite(t)) for t in tau.values())
    time.sleep(0.3)
    log = h.log()
    assert (f"rejected {nodes.ns}/joint_states: position[1] (joint2) is NaN (sample 30); "
            "rejected: not answered") in log, log[-2000:]
    assert (f"rejected {nodes.ns}/homing_sensors: data[2] (sensor2) is NaN (sample 60); "
            "rejected: not answered") in log, log[-2000:]
    assert f"rejected {nodes.ns}/homing_sensors: data[0] (k) = {40 + FAR} is {FAR + 1} " \
           "samples ahead of the stream (latest sample 39" in log
    h.stop()
    st = h.status()
    assert st["k"] == 79 and st["samples"] == 78, st  # the sample index never moved
    assert st["rejected"]["joint_states"] == {"nan": 51, "size": 0, "index": 0, "names": 0,
                                              "past": 1, "future": 1}, st["rejected"]
    assert st["rejected"]["homing_sensors"] == {"nan": 1, "size": 1, "index": 0, "names": 0,
                                                "past": 0, "future": 1}, st["rejected"]
    assert st["rejected_total"] == 56 and st["gates"]["joint_states"]["resyncs"] == 0
    assert st["gaps"] == 2  # after 30 and after 60 (no sample there)


@pytest.mark.parametrize("params, message", [
    ({"kp": [130.0, -1.0, 50.0]}, "parameter 'kp' of joint 2 must be > 0, got -1.0"),
    ({"kd_hold": [20.0, 15.0]}, "parameter 'kd_hold' must have 3 values"),
    ({"tol": 2e-5}, "parameter 'tol' must be below one encoder count"),
    ({"settle_samples": 0}, "parameter 'settle_samples' must be a whole number >= 1"),
    ({"own_at_start": "yes"}, "parameter 'own_at_start' must be a boolean"),
    ({"load": "anvil"}, "parameter 'load' must be one of"),
    ({"kpp": 1.0}, "parameter 'kpp' is unknown to this node"),
    ({"tau_max": [60.0, 30.0, 20.0]}, "parameter 'tau_max' of joint 3 (joint3) must not exceed "
                                      "its motor limit 15 N·m (robot description "),
])
def test_bad_parameter_exits_2_naming_it(nodes, params, message):
    h = nodes.start("homing_node", params)
    rc = h.wait(timeout=30)
    log = h.log()
    assert rc == 2, log
    assert message in log, log
    assert "Traceback" not in log
    assert log.strip().splitlines()[-1].startswith("homing_node: ")
