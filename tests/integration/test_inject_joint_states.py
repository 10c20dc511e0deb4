"""Foreign and malformed /joint_states and /homing_sensors on the domain (issue #8, defect 1),
over real DDS with the real graph (rrr_bringup's Graph and TrialRunner: plant, controller
and homing composed in the loop process, trajectory and IK nodes, the runner).

The tester's finding: one NaN JointState stamped 1e6 samples ahead, published once
mid-trial, moved the controller's sample index to 1004654; repeated, the loop stalled at
2 samples/s with zero torque. Here, from this test process, during homing and again
during the trial: that message once and 50 times, a finite one as far ahead, a
wrong-size one, one from the past; and /homing_sensors far ahead (NaN and finite). Then:

- the loop keeps its normal rate while they arrive (and the plant never timed out nor
  saw a foreign /tau), the trial finishes complete, no controller fault;
- the controller's and homing's sample index is the plant's (never 1e6 away);
- /controller/status and homing_node's final status count every rejection by reason;
- /tau never carries an injected k.
"""
from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from rrr_bringup.graph import Graph
from rrr_bringup.trial import TrialRunner, TrialSpec
from rrr_bringup.trial_plan import plan_n, trajectory_params
from rrr_common import topics as T
from rrr_common.msgs import ArrayPacker, JointStatePacker
from rrr_common.paths import config_path
from rrr_common.testing.recorder import Recorder
from rrr_control.controller_node import CONTROLLER_STATUS
from rrr_control.homing import PHASE_INDEX

ROOT = Path(__file__).resolve().parents[2]
LOGS = ROOT / "out" / "test-logs"
FAR = 1_000_000
CIRCLE = ["trajectory_node.type=circle", "trajectory_node.circle.n_circles=1",
          "trajectory_node.circle.tf=1.5"]


class Injector:
    """A foreign publisher of /joint_states and /homing_sensors in the graph's namespace."""

    def __init__(self, ns: str):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("intruder", namespace=ns, context=self.ctx,
                         start_parameter_services=False, enable_rosout=False)
        self.pub_js = self.node.create_publisher(T.JOINT_STATES.type, T.JOINT_STATES.ros_name,
                                                 T.JOINT_STATES.qos)
        self.pub_hs = self.node.create_publisher(T.HOMING_SENSORS.type,
                                                 T.HOMING_SENSORS.ros_name, T.HOMING_SENSORS.qos)
        self.far: set[int] = set()  # every k injected ahead of the plant

    def wait_matched(self, n_js: int, n_hs: int, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while (self.pub_js.get_subscription_count() < n_js
               or self.pub_hs.get_subscription_count() < n_hs):
            assert time.monotonic() < end, (self.pub_js.get_subscription_count(),
                                            self.pub_hs.get_subscription_count())
            time.sleep(0.05)

    def burst(self, k_now: int) -> None:
        """The foreign messages of one burst (counts per burst in EXPECTED_*)."""
        k_far = k_now + FAR
        nan_js = JointStatePacker().pack(k_far, [np.nan] * 3, np.zeros(3), np.zeros(3))
        self.pub_js.publish(nan_js)                     # once ...
        time.sleep(0.05)
        for _ in range(50):                             # ... and repeated
            self.pub_js.publish(nan_js)
            time.sleep(0.002)
        self.pub_js.publish(JointStatePacker().pack(k_far + 7, [0.1, 0.2, 0.3], np.zeros(3),
                                                    np.zeros(3)))   # finite, far ahead
        short = JointStatePacker().pack(k_now + 1, [0.1, 0.2, 0.3], np.zeros(3), np.zeros(3))
        short.position = [0.1, 0.2]                     # wrong size
        self.pub_js.publish(short)
        self.pub_js.publish(JointStatePacker().pack(5, [0.1, 0.2, 0.3], np.zeros(3),
                                                    np.zeros(3)))   # the past
        hs = ArrayPacker(T.HOMING_SENSORS)
        self.pub_hs.publish(hs.pack(k_far, np.full(3, np.nan), np.zeros(3), np.zeros(3)))
        self.pub_hs.publish(ArrayPacker(T.HOMING_SENSORS).pack(k_far + 7, np.ones(3),
                                                               np.ones(3), np.zeros(3)))
        self.far |= {k_far, k_far + 7}

    def close(self) -> None:
        self.node.destroy_node()
        self.ctx.try_shutdown()


# rejections per burst, by reason (controller: /joint_states; homing: both topics)
EXPECTED_JS = {"nan": 51, "size": 1, "index": 0, "names": 0, "past": 1, "future": 1}
EXPECTED_HS = {"nan": 1, "size": 0, "index": 0, "names": 0, "past": 0, "future": 1}


def _rate(runner, seconds: float = 1.0) -> float:
    k1, t1 = runner.k_now, time.monotonic()
    time.sleep(seconds)
    return (runner.k_now - k1) / (time.monotonic() - t1)


def _final_status(log_dir: Path, node: str) -> dict:
    found = None
    for log in sorted(log_dir.glob("*.log")):
        for line in log.read_text(errors="replace").splitlines():
            if "finished at sample" in line and f'"node": "{node}"' in line:
                found = json.loads(line[line.index("{"):])
    assert found is not None, f"no final status of {node} in {log_dir}"
    return found


def test_foreign_joint_states_are_rejected_and_change_nothing(request, ns, tmp_path):
    log_dir = LOGS / request.node.name
    g = Graph(config_path("rrr_bringup", "bringup.yaml"), mode="lockstep", seed=2,
              overrides=CIRCLE, namespace=ns, log_dir=log_dir, echo="none")
    n = plan_n(trajectory_params(g))
    inj = Injector(ns)
    seen = {}
    try:
        with Recorder([T.TAU, CONTROLLER_STATUS, T.PLANT_STATUS], namespace=ns) as rec:
            with g, TrialRunner(g, progress=False, plots=False) as runner:
                g.start(wait=False)
                box = {}
                th = threading.Thread(target=lambda: box.update(
                    res=runner.run_trial(TrialSpec("circle", "pd", n=n), tmp_path)))
                th.start()
                try:
                    # during homing (homing owns /tau; the controller only listens)
                    end = time.monotonic() + 120
                    while runner.k_now < 1000:
                        assert time.monotonic() < end and th.is_alive(), "no homing"
                        time.sleep(0.01)
                    phases = [int(v[1]) for _, v, _ in runner.homing_states]
                    assert PHASE_INDEX["done"] not in phases, "homing ended too soon"
                    # controller, homing, runner, recorder? (/joint_states); homing, runner
                    inj.wait_matched(3, 2)
                    seen["before_rate"] = _rate(runner, 0.5)
                    seen["homing_k"] = runner.k_now
                    inj.burst(runner.k_now)
                    seen["homing_rate"] = _rate(runner)
                    # during the trial (the controller owns /tau)
                    while not (getattr(runner._rec, "k0", None) is not None
                               and runner.k_seen[T.E.name] >= runner._rec.k0 + 600):
                        assert time.monotonic() < end and th.is_alive(), "no trial"
                        time.sleep(0.005)
                    seen["trial_k"] = runner.k_now
                    inj.burst(runner.k_now)
                    seen["trial_rate"] = _rate(runner, 0.5)
                finally:
                    th.join(timeout=120)
                assert not th.is_alive(), "the trial did not end"
                res = box["res"]
                time.sleep(1.5)  # one more periodic /controller/status after the trial
                k_plant = runner.k_now
            time.sleep(0.5)
    finally:
        inj.close()
    print(f"\nloop rate before {seen['before_rate']:.0f}, after the injections: homing "
          f"{seen['homing_rate']:.0f}, trial "
          f"{seen['trial_rate']:.0f} samples/s; injected at samples {seen['homing_k']}, "
          f"{seen['trial_k']}")
    # the trial ran normally, complete, without a controller fault
    assert res.status == "finished", res.reason
    assert res.summary["complete"], res.summary.get("missing")
    # no stall: before the fix the loop went on at one sample per plant command_timeout
    # (the controller had taken the injected k and refused the real ones), which the
    # plant counts as timeouts; a wall-clock rate would also fall with the machine's load
    # (5 samples/s seen with two CPU hogs and other runs on 2 cores), so it is only printed
    plant = json.loads(rec.messages(T.PLANT_STATUS)[-1].data)
    assert plant["timeouts"] == 0 and plant["rejected"] == 0, plant  # no stall, no foreign /tau
    # /tau never carries an injected k; it follows the plant
    tau_ks = [int(m.data[0]) for m in rec.messages(T.TAU)]
    assert not set(tau_ks) & inj.far, sorted(set(tau_ks) & inj.far)
    # (<= 1: the recorder may have matched the controller after sample 5 on a loaded machine)
    assert tau_ks.count(5) <= 1, "sample 5 (injected again later) was answered again"
    # every index stays below the first injected one (the loop runs on at full speed after
    # the trial while homing restarts: no wall-clock guess of how far it gets)
    k_far = min(inj.far)
    assert max(tau_ks) < k_far, (max(tau_ks), k_plant, k_far)
    # the controller: its sample index is the plant's, every rejection counted by reason
    st = json.loads(rec.messages(CONTROLLER_STATUS)[-1].data)
    # (its last status came after the trial's end: time.sleep(1.5) above)
    assert res.k0 + res.n - 1 <= st["k"] < k_far, (st["k"], res.k0 + res.n, k_far)
    twice = {r: 2 * c for r, c in EXPECTED_JS.items()}
    assert st["rejected"]["joint_states"] == twice, st["rejected"]
    assert st["joint_states_gate"]["resyncs"] == 0 and st["fault"] is None, st
    assert st["rejected_total"] == sum(twice.values())
    # homing: the same for both of its inputs (final status, logged at exit)
    hs = _final_status(log_dir, "homing_node")
    # homing owns the arm after the trial: in lock-step the plant publishes sample k + 1 only
    # after homing answered k, so at shutdown at most the latest published sample is still in
    # flight (homing stopped before it came: seen once with load 12 on 2 cores)
    assert plant["k"] - 1 <= hs["k"] < k_far, (hs["k"], plant["k"], k_far)
    assert hs["rejected"]["joint_states"] == twice, hs["rejected"]
    assert hs["rejected"]["homing_sensors"] == {r: 2 * c for r, c in EXPECTED_HS.items()}
    assert hs["gates"]["joint_states"]["resyncs"] == 0
    cs = _final_status(log_dir, "controller_node")
    assert cs["rejected"]["joint_states"] == twice and cs["k"] < FAR
