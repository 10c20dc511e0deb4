"""controller_node over real DDS: lock-step plant_node + controller_node + a trial feeder.

The feeder (in the test process, its own rclpy context) plays homing and the trial
runner: it publishes /homing/state ``done``, /schedule [0, 2] and /trial, and the
references /q_r paced by the plant (up to ``LEAD`` samples ahead of each /joint_states
sample, like trajectory_node). The plant starts at home with encoders that read absolute
angles (encoder.offset = home), so the homing offset is zero.

Checked: the controller answers every sample for > 2 s of sim time (no plant timeouts),
the error is small and equals, to round-off, the same loop computed offline with
ControllerCore (the node adds nothing but transport); a NaN in /q_r is rejected, the
sample waits for its reference and then reports the ref_timeout fault (no other
reference stands in); a /q_r stream that stops mid-trial is reported on
/controller/status as a fault at once (its own message) after reference_timeout, and the arm is held at
rest; a bad parameter (also tau_max above the motor limits) exits 2 naming it; without a
homing offset the controller refuses to drive (clear error, publishes nothing); bad and
foreign /joint_states (NaN, 1e6 samples ahead, wrong size, past) are rejected by the
sample gate before they change anything and get no answer (in process).
"""
from __future__ import annotations

import json
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.context import Context
from rclpy.node import Node

from rrr_common import qos as Q
from rrr_common import topics as T
from rrr_common.msgs import ArrayPacker, stamp_to_k
from rrr_common.node import spin
from rrr_common.paths import config_path
from rrr_common.protocol import OWNER_CONTROLLER
from rrr_common.testing.recorder import Recorder
from rrr_control import controller_core as cc
from rrr_control.controller_node import CONTROLLER_STATUS
from rrr_kinematics import load_description

CONFIG = config_path("rrr_control", "controller_node.yaml")
HOME = np.array(load_description().home)
LEAD = 200
N_TRAJ = 2000   # trial samples (a 1 s move between rests)
N = 2500        # plant samples: the trial, then 0.5 s holding its end


def trajectory(n: int = N_TRAJ) -> np.ndarray:
    """(n, 9) rest at home 0.1 s, cycloidal joint move over 1 s, rest at the end."""
    span = np.array([0.6, 0.5, 0.8])
    m = 1000
    s = np.arange(m + 1) / m
    q = HOME + span * (s - np.sin(2 * np.pi * s) / (2 * np.pi))[:, None]
    qd = span * (1 - np.cos(2 * np.pi * s))[:, None]
    qdd = span * (2 * np.pi * np.sin(2 * np.pi * s))[:, None]
    pre = np.tile(np.r_[HOME, np.zeros(6)], (100, 1))
    move = np.hstack([q, qd, qdd])
    post = np.tile(np.r_[q[-1], np.zeros(6)], (n - 100 - len(move), 1))
    return np.vstack([pre, move, post])


class Feeder:
    """Homing state, schedule, trial (latched) and /q_r paced by /joint_states."""

    def __init__(self, ns: str, refs: np.ndarray, lead: int = LEAD, nan_at: int = -1,
                 stop_at: int | None = None):
        """``stop_at``: publish no reference from this sample on (the stream stalls)."""
        self.refs, self.lead, self.nan_at = refs, lead, nan_at
        self.stop_at = stop_at
        self.t_js: dict[int, float] = {}       # wall time the first /joint_states k came
        self.statuses: list[tuple[float, dict]] = []  # (wall time, /controller/status)
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("trial_feeder", namespace=ns, context=self.ctx,
                         start_parameter_services=False, enable_rosout=False)
        self.node.exit_code = None
        mk = self.node.create_publisher
        self.pub_homing = mk(T.HOMING_STATE.type, T.HOMING_STATE.ros_name, T.HOMING_STATE.qos)
        self.pub_schedule = mk(T.SCHEDULE.type, T.SCHEDULE.ros_name, T.SCHEDULE.qos)
        self.pub_trial = mk(T.TRIAL.type, T.TRIAL.ros_name, T.TRIAL.qos)
        self.pub_status = mk(T.TRIAL_STATUS.type, T.TRIAL_STATUS.ros_name, T.TRIAL_STATUS.qos)
        # writer history >= the burst (a KEEP_LAST writer overwrites unacknowledged samples)
        self.pub_q_r = mk(T.Q_R.type, T.Q_R.ros_name, Q.with_depth(T.Q_R.qos, 4 * lead))
        self.q_r = ArrayPacker(T.Q_R)
        self.sent = -1
        self.armed = False
        self.lock = threading.Lock()
        self.sub = self.node.create_subscription(T.JOINT_STATES.type, T.JOINT_STATES.ros_name,
                                                 self._on_js, T.JOINT_STATES.qos)
        self.sub_status = self.node.create_subscription(
            CONTROLLER_STATUS.type, CONTROLLER_STATUS.ros_name,
            lambda m: self.statuses.append((time.monotonic(), json.loads(m.data))),
            Q.with_depth(CONTROLLER_STATUS.qos, 100))
        self.node.hot_subscriptions = [self.sub, self.sub_status]
        self.thread = threading.Thread(target=spin, args=(self.node,), daemon=True)
        self.thread.start()

    def _array(self, topic, values):
        msg = topic.type()
        msg.data = [float(v) for v in values]
        return msg

    def setup(self, homing=(cc.DONE, 0.0, 0.0, 0.0), schedule=(0, OWNER_CONTROLLER),
              trial=(1, 0, N_TRAJ, 0), accepted_n: int | None = None) -> None:
        """Latched inputs; ``accepted_n``: also trajectory_node's /trial/status answer."""
        if homing is not None:
            self.pub_homing.publish(self._array(T.HOMING_STATE, (0, *homing)))
        self.pub_schedule.publish(self._array(T.SCHEDULE, schedule))
        self.pub_trial.publish(self._array(T.TRIAL, trial))
        if accepted_n is not None:
            msg = T.TRIAL_STATUS.type()
            msg.data = json.dumps({"node": "trajectory_node", "trial_id": trial[0],
                                   "state": "accepted", "k0": trial[1], "n": accepted_n})
            self.pub_status.publish(msg)
        self.armed = True

    def wait_delivered(self, controller, timeout: float = 60.0) -> None:
        """Until the latched inputs are matched by controller_node and it has logged the
        trial (the last of them) as received: a sample before that would meet a controller
        without its homing state, schedule or trial (a discovery race, not a result)."""
        end = time.monotonic() + timeout
        for pub in (self.pub_homing, self.pub_schedule, self.pub_trial):
            while pub.get_subscription_count() == 0:
                assert time.monotonic() < end, f"controller_node never subscribed to {pub.topic}"
                time.sleep(0.02)
        while not re.search(r"trial \d+ \(samples .*\) received", controller.log()):
            assert time.monotonic() < end, "controller_node never logged the trial as received"
            time.sleep(0.05)
        time.sleep(0.2)  # the homing state and schedule went out before the trial

    def wait_for_plant(self, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while self.sub.get_publisher_count() == 0:
            assert time.monotonic() < end, "the plant never published /joint_states"
            time.sleep(0.02)

    def wait_for_controller(self, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while self.pub_q_r.get_subscription_count() == 0:
            assert time.monotonic() < end, "controller_node never subscribed to /q_r"
            time.sleep(0.02)

    def publish_upto(self, j: int) -> None:
        with self.lock:
            j = min(j, len(self.refs) - 1)
            if self.stop_at is not None:
                j = min(j, self.stop_at - 1)
            for k in range(self.sent + 1, j + 1):
                msg = self.q_r.pack(k, self.refs[k])
                if k == self.nan_at:
                    msg = self._array(T.Q_R, (k, *self.refs[k]))
                    msg.data[2] = float("nan")  # q2
                self.pub_q_r.publish(msg)
            self.sent = max(self.sent, j)

    def _on_js(self, msg) -> None:
        k = stamp_to_k(msg.header.stamp)
        self.t_js.setdefault(k, time.monotonic())
        if self.armed:  # not before the controller listens (/q_r is VOLATILE)
            self.publish_upto(k + self.lead)

    def close(self) -> None:
        self.node.exit_code = 0
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


def _plant_dict() -> dict:
    """The plant of these tests: at home, encoders reading home; robot.yaml's inertials (the
    controller's model) and no motor ripple, so the tracking bounds check the node's loop,
    not the model error and ripple that identification and ILC address (docs/method.md §7)."""
    from rrr_sim.plant import PlantConfig
    from rrr_sim.truth import nominal_truth
    return {"initial": {"q": HOME.tolist()}, "encoder": {"offset": HOME.tolist()},
            "effects": {"cogging": False}, **nominal_truth(PlantConfig.load())}


def plant_config(tmp: Path) -> Path:
    path = tmp / "plant_home.yaml"
    path.write_text(yaml.safe_dump(_plant_dict()))
    return path


RECORDED = [T.E, T.TAU, T.CONTROLLER_STATE, CONTROLLER_STATUS]


def run_trial(nodes, n=N, feedback=0, nan_at=-1, controller=None, homing=(cc.DONE, 0, 0, 0),
              plant=None, timeout=120.0, plant_first=True, trial_n=N_TRAJ, stop_at=None,
              tau_ff=None, u_ilc_msgs=(), u_ilc_wait=""):
    """``plant_first``: the plant starts first (it republishes sample 0 until a command
    comes, so the feeder can match its /joint_states before the loop runs: it paces /q_r
    on them); else the controller and the feeder's setup first (a plant that starts on
    its start_timeout without any command). ``tau_ff``: (k0, (N, 3) array) published on
    /tau_ff (latched) before the trial; the controller has logged it before a sample runs.
    ``u_ilc_msgs``: (label, N, data) /u_ilc messages published in this order before the
    trial; the trial starts once the controller's log holds ``u_ilc_wait``."""
    refs = trajectory()
    feeder = Feeder(nodes.ns, refs, nan_at=nan_at, stop_at=stop_at)
    if tau_ff is not None:
        pub_ff = feeder.node.create_publisher(T.TAU_FF.type, T.TAU_FF.ros_name, T.TAU_FF.qos)
    if u_ilc_msgs:
        pub_u = feeder.node.create_publisher(T.U_ILC.type, T.U_ILC.ros_name, T.U_ILC.qos)
    plant_params = {"max_samples": n, "seed": 0, "plant_config": str(plant_config(nodes.dir)),
                    **(plant or {})}
    try:
        with Recorder(RECORDED, namespace=nodes.ns) as rec:
            if plant_first:
                p = nodes.start("plant_node", plant_params)
                feeder.wait_for_plant()
            c = nodes.start("controller_node", controller or {}, config=str(CONFIG))
            feeder.wait_for_controller()
            assert rec.wait_for_publishers([T.E, T.TAU], timeout=60)
            time.sleep(0.5)  # let the controller's side of discovery settle too
            if tau_ff is not None:
                from std_msgs.msg import MultiArrayDimension
                k0_ff, FF = tau_ff
                msg = T.TAU_FF.type()
                msg.layout.dim = [MultiArrayDimension(label=f"k0={k0_ff}", size=len(FF),
                                                      stride=3 * len(FF)),
                                  MultiArrayDimension(label="joint", size=3, stride=3)]
                msg.data = FF.ravel().tolist()
                pub_ff.publish(msg)
            from std_msgs.msg import MultiArrayDimension
            for label, n_u, data in u_ilc_msgs:
                msg = T.U_ILC.type()
                msg.layout.dim = [MultiArrayDimension(label=label, size=n_u, stride=3 * n_u),
                                  MultiArrayDimension(label="joint", size=3, stride=3)]
                msg.data = [float(v) for v in data]
                pub_u.publish(msg)
                # in this order (one publisher, reliable); 1.2 s apart: the node's error
                # lines are throttled to one per second per topic and reason
                time.sleep(1.2)
            end = time.monotonic() + 60
            while u_ilc_wait and u_ilc_wait not in c.log():
                assert time.monotonic() < end, f"controller_node never logged {u_ilc_wait!r}"
                time.sleep(0.05)
            feeder.setup(homing=homing, trial=(1, 0, trial_n, feedback),
                         accepted_n=N_TRAJ if trial_n == 0 else None)
            feeder.wait_delivered(c)
            end = time.monotonic() + 60
            while tau_ff is not None and "tau_ff received" not in c.log():
                assert time.monotonic() < end, "controller_node never logged the /tau_ff"
                time.sleep(0.05)
            feeder.publish_upto(LEAD)
            if not plant_first:
                p = nodes.start("plant_node", plant_params)
            rc = p.wait(timeout=timeout)
            assert rc == 0, p.log()[-3000:]
            assert c.stop() == 0, c.log()[-3000:]
            time.sleep(0.2)
    finally:
        feeder.close()
    return {"plant": p, "controller": c, "refs": refs,
            "e": {int(m.data[0]): np.array(m.data[1:]) for m in rec.messages(T.E)},
            "tau": [np.array(m.data) for m in rec.messages(T.TAU)],
            "tau_k": {int(m.data[0]): np.array(m.data[1:]) for m in rec.messages(T.TAU)},
            "state": {int(m.data[0]): np.array(m.data[1:]) for m in
                      rec.messages(T.CONTROLLER_STATE)},
            "status": [json.loads(m.data) for m in rec.messages(CONTROLLER_STATUS)],
            "feeder": feeder}


def offline_errors(refs: np.ndarray, n: int, feedback: int = 0) -> np.ndarray:
    """The same loop without ROS: Plant (same config, seed 0) + ControllerCore."""
    from rrr_control.computed_torque import DEFAULT_FRICTION_SPEED, ComputedTorque, resolve_model
    from rrr_control.estimator import JointKalman
    from rrr_control.feedback import PD, DiscreteSISO
    from rrr_control.hinf.config import load_controllers
    from rrr_kinematics.regressor import BaseRegressor
    from rrr_sim.plant import Plant, PlantConfig
    desc = load_description()
    reg = BaseRegressor(desc)
    plant = Plant(PlantConfig.from_dict(_plant_dict()), seed=0)
    fbs = {0: PD(), 1: DiscreteSISO(load_controllers())}
    ct = ComputedTorque(reg, resolve_model(reg, "identified", desc.load)[0], fbs[feedback],
                        JointKalman(1e-3, 1e-5, 10.0, delay=2), desc.tau_max)
    core = cc.ControllerCore(ct, fbs, 0, friction_speeds={   # the node's defaults
        0: DEFAULT_FRICTION_SPEED["pd"], 1: DEFAULT_FRICTION_SPEED["hinf"]})
    core.set_homing(0, cc.DONE, np.zeros(3))
    core.add_schedule(0, OWNER_CONTROLLER)
    core.set_trial(cc.Trial(1, 0, len(refs), feedback))
    for k, r in enumerate(refs):
        core.put_reference(k, r)
    m = plant.measure()
    E = np.zeros((n, 3))
    for k in range(n):
        assert core.measurement(k, m.q) == cc.ANSWER
        E[k] = core.e
        m = plant.step(core.tau)
    return E


def final_status(proc) -> dict:
    s = proc.status()
    assert s is not None, f"no final status in the log:\n{proc.log()[-3000:]}"
    return s


@pytest.mark.parametrize("feedback", [0, 1], ids=["pd", "hinf"])
def test_controller_tracks_the_plant_in_lockstep(nodes, feedback):
    # H-inf: as the trial runner does it, /trial n = 0 ("the whole plan") and the length
    # from trajectory_node's /trial/status
    r = run_trial(nodes, feedback=feedback, trial_n=N_TRAJ if feedback == 0 else 0)
    ps = r["plant"].status()
    assert ps["samples"] == N and ps["timeouts"] == 0 and ps["rejected"] == 0, ps
    s = final_status(r["controller"])
    assert s["samples"] == N + 1 and s["rejected_total"] == 0, s  # samples 0..N
    assert s["ref_missing"] == 0 and s["ref_timeouts"] == 0 and s["segments"] == 1
    assert s["fault"] is None and s["faults"] == 0
    # the plant publishes samples 0..N (N steps): every one is answered
    assert sorted(r["e"]) == list(range(N + 1)), "an /e sample is missing"
    assert sorted(r["state"]) == list(range(N + 1))
    E = np.array([r["e"][k] for k in range(N + 1)])
    rms = np.sqrt((E**2).mean(axis=0))
    bound = {0: 3e-3, 1: 6e-3}[feedback]  # RMS in the unit closed loop: PD 1-2, H-inf 1-3.3 mrad
    assert np.all(rms < bound), rms
    # exactly the offline loop (Plant + ControllerCore, same seed): nothing added by ROS
    np.testing.assert_allclose(E, offline_errors(r["refs"], N + 1, feedback), rtol=0, atol=1e-9)
    # /controller/state carries the applied (zero) u_ilc and the feedback in the status
    assert np.all(np.array([r["state"][k][9:12] for k in range(N + 1)]) == 0.0)
    assert r["status"] and r["status"][-1]["feedback"] == feedback
    log = r["controller"].log()
    assert "driving from sample 0" in log and "Traceback" not in log
    t = s["timing_us"]
    assert t["callback_cpu"]["p50"] < 1000.0, t  # sanity only: the real budget is measured
    print(f"\n{'pd' if feedback == 0 else 'hinf'}: RMS e {rms}; callback [us] cpu "
          f"{t['callback_cpu']}, wall {t['callback']}, wall to /tau {t['tau']}, wall before "
          f"publishing {t['compute']}")


ID_KP = np.array([150.0, 110.0, 30.0])
ID_KD = np.array([6.5, 5.0, 1.4])


def test_torque_pd_trial_applies_tau_ff_per_sample(nodes):
    """Two trials with feedback 2 (torque_pd) and a /tau_ff (the reference's inverse
    dynamics of the nominal model, as the identification sends it): every recorded /tau is
    id_kp e + id_kd (qd_r - qd_hat) + tau_ff[k - k0] from the recorded /e and
    /controller/state (within 1e-9); a /tau_ff whose k0 does not match the trial gives zero
    feedforward and an error naming both; the feedforward tracks far better than PD alone."""
    from rrr_kinematics.dynamics import Dynamics
    refs = trajectory()
    FF = Dynamics(load_description()).inverse_dynamics_batch(refs[:, :3], refs[:, 3:6],
                                                             refs[:, 6:9])
    rms = {}
    for k0_ff in (0, 1):
        r = run_trial(nodes, feedback=2, tau_ff=(k0_ff, FF),
                      controller={"id_kp": ID_KP.tolist(), "id_kd": ID_KD.tolist()})
        ps = r["plant"].status()
        assert ps["samples"] == N and ps["timeouts"] == 0 and ps["rejected"] == 0, ps
        s = final_status(r["controller"])
        assert s["samples"] == N + 1 and s["rejected_total"] == 0 and s["faults"] == 0, s
        assert s["saturated"] == 0 and r["status"][-1]["feedback"] == 2
        assert sorted(r["tau_k"]) == sorted(r["e"]) == sorted(r["state"]) == list(range(N + 1))
        applied = k0_ff == 0
        hold = np.r_[refs[N_TRAJ - 1, :3], np.zeros(6)]  # after the trial: its end at rest
        E = np.zeros((N + 1, 3))
        for k in range(N + 1):
            ref = refs[k] if k < N_TRAJ else hold
            e, st, tau = r["e"][k], r["state"][k], r["tau_k"][k]
            ff = FF[k] if (applied and k < N_TRAJ) else np.zeros(3)
            np.testing.assert_allclose(tau, ID_KP * e + ID_KD * (ref[3:6] - st[3:6]) + ff,
                                       rtol=0, atol=1e-9, err_msg=f"sample {k}")
            np.testing.assert_array_equal(st[6:9], ref[6:9])   # v: q̈_r, the Kalman input
            np.testing.assert_array_equal(st[9:12], np.zeros(3))  # no u_ilc in this law
            E[k] = e
        rms[applied] = np.sqrt((E[:N_TRAJ] ** 2).mean(axis=0))
        log = r["controller"].log()
        if applied:
            assert "applying tau_ff" in log
        else:
            assert ("tau_ff (k0 = 1, 2000 samples) does not match the trial (k0 = 0, n = "
                    "2000); applying zero") in log
        assert "model: identified " in log and "Traceback" not in log
        nodes.stop_all()
    # the feedforward carries the arm (PD alone: gravity sags it): a property, not a figure
    assert np.all(rms[True] < rms[False] / 3), rms
    print(f"\ntorque_pd RMS e: with tau_ff {rms[True]}, without {rms[False]}")


def test_bad_u_ilc_is_rejected_counted_and_never_reaches_tau(nodes):
    """A valid /u_ilc for the trial, then one with a NaN and one of the wrong size: both
    are rejected and counted (the log names the field), the valid one stays: the u_ilc
    the controller applies (in /controller/state) is the valid one at every trial sample,
    so neither bad message reached /tau (which is the computed-torque law of that state)."""
    rng = np.random.default_rng(3)
    U = 0.05 * rng.standard_normal((N_TRAJ, 3))
    nan = U.ravel().copy()
    nan[3 * 7 + 1] = np.nan           # sample k0+7, joint 2
    msgs = [("k0=0", N_TRAJ, U.ravel()), ("k0=0", N_TRAJ, nan),
            ("k0=0", N_TRAJ, U.ravel()[:-3])]
    r = run_trial(nodes, feedback=0, u_ilc_msgs=msgs, u_ilc_wait="data has")
    s = final_status(r["controller"])
    assert s["rejected"]["u_ilc"] == {"malformed": 2}, s["rejected"]
    assert s["samples"] == N + 1 and s["faults"] == 0, s
    log = r["controller"].log()
    assert "data[22] (sample k0+7, joint 2) is" in log and "u_ilc unchanged" in log, log[-3000:]
    assert f"data has {3 * N_TRAJ - 3} values, expected 3·N = {3 * N_TRAJ}" in log
    applied = np.array([r["state"][k][9:12] for k in range(N_TRAJ)])
    np.testing.assert_array_equal(applied, U)
    assert sorted(r["tau_k"]) == list(range(N + 1))


def _fault_checks(r, k_fault, timeout, n):
    """The ref_timeout fault at k_fault: published at once (its own status message, cause
    "fault", not the next periodic one), not before the timeout, kept in every later
    status; the plant never timed out; /e complete (held at rest from k_fault on)."""
    feeder = r["feeder"]
    ps = r["plant"].status()
    assert ps["samples"] == n and ps["timeouts"] == 0 and ps["rejected"] == 0, ps
    t_wait = feeder.t_js[k_fault]  # the sample that waits for its reference
    faults = [(t, st) for t, st in feeder.statuses if st.get("fault")]
    assert faults, [st for _, st in feeder.statuses]
    t_fault, first = faults[0]
    f = first["fault"]
    assert f["kind"] == "ref_timeout" and f["k"] == k_fault and f["trial_id"] == 1, f
    assert f"no q_r for sample {k_fault} within reference_timeout {timeout:g} s" in f["text"]
    print(f"\nfault at sample {k_fault} reported {t_fault - t_wait:.3f} s after the sample came "
          f"(reference_timeout {timeout:g} s)")
    assert first["cause"] == "fault", first  # at once, whatever the machine's load
    # not before the timeout (receive times in this process; 0.1 s: their jitter), and
    # within a generous liveness bound
    assert timeout - 0.1 <= t_fault - t_wait <= timeout + 10.0, (t_fault - t_wait, f)
    assert first["faults"] == 1 and first["held"]
    # kept: in every later status that came (a periodic one may not: the trial's rest can
    # take less than status_period, 1 s, in lock-step; a fresh-clone CI run had none), and
    # always in the final status the node logs at exit
    later = [st for t, st in feeder.statuses if t > t_fault]
    assert all(st["fault"] == f for st in later), later
    s = final_status(r["controller"])
    assert s["fault"] == f and s["faults"] == 1 and s["ref_timeouts"] == 1 and s["held"]
    assert sorted(r["e"]) == list(range(n + 1)), "an /e sample is missing"
    return f, s


def test_nan_reference_is_rejected_then_the_sample_waits_and_faults(nodes):
    """No other reference stands in for a rejected one: the sample waits for it (up to
    reference_timeout) and then the fault tells the runner to abort."""
    k_bad, n, timeout = 700, 1500, 1.0
    r = run_trial(nodes, n=n, nan_at=k_bad, controller={"reference_timeout": timeout},
                  plant={"command_timeout": 5.0})
    f, s = _fault_checks(r, k_bad, timeout, n)
    assert s["rejected"]["q_r"] == {"nan": 1, "size": 0, "index": 0, "past": 0, "future": 0}
    assert s["rejected_total"] == 1 and s["ref_missing"] == 1
    assert f"its /q_r was rejected: {nodes.ns}/q_r: data[2] (q2) is NaN" in f["text"]
    log = r["controller"].log()
    assert f"rejected {nodes.ns}/q_r: data[2] (q2) is NaN" in log
    assert f"q_r for sample {k_bad} is lost (its /q_r was rejected" in log
    # tracking up to the NaN, then held at the reference of k_bad - 1 (at rest)
    E = np.array([r["e"][k] for k in range(k_bad)])
    assert np.all(np.sqrt((E**2).mean(axis=0)) < 3e-3)


def test_stalled_reference_stream_is_a_fault_within_reference_timeout(nodes):
    """/q_r stops mid-trial (as with ik_node stopped): /controller/status reports the
    ref_timeout fault at once after reference_timeout (the shipped 2 s)."""
    stop_at, n = 1200, 1600
    timeout = yaml.safe_load(CONFIG.read_text())["/**/controller_node"]["ros__parameters"][
        "reference_timeout"]
    assert timeout == 2.0
    r = run_trial(nodes, n=n, stop_at=stop_at, plant={"command_timeout": 5.0})
    f, s = _fault_checks(r, stop_at, timeout, n)
    assert f"no reference arrived after sample {stop_at - 1}" in f["text"], f
    assert s["rejected_total"] == 0 and s["ref_missing"] == 0
    assert "must be aborted" in f["text"] and "trial 1" in f["text"]
    # held at rest at the last reference position from the fault on
    refs = r["refs"]
    e_end = r["e"][n]
    q_end = refs[stop_at - 1, :3] - e_end  # the arm's angle at the end
    assert np.all(np.abs(refs[stop_at - 1, :3] - q_end) < 0.05)
    st = r["state"]
    assert np.all(np.abs(st[n][3:6]) < 0.05), st[n]  # at rest (qd_hat)


def test_without_homing_offset_the_controller_refuses_to_drive(nodes):
    n = 10
    r = run_trial(nodes, n=n, homing=(cc.PHASE_INDEX["search_z"], np.nan, np.nan, np.nan),
                  plant={"command_timeout": 0.2, "start_timeout": 3.0}, plant_first=False)
    ps = r["plant"].status()
    assert ps["samples"] == n and ps["timeouts"] == n, ps  # nobody drove the arm
    assert r["tau"] == [] and r["e"] == {}, "the controller published without an offset"
    s = final_status(r["controller"])
    # every sample it received was refused; the plant starts after start_timeout without a
    # command, so under load its first /joint_states may go out before the controller's
    # reader matched (VOLATILE: lost; seen with two CPU hogs): the first refusal names the
    # first sample the controller had
    assert s["samples"] == 0 and not s["offset_valid"]
    log = r["controller"].log()
    m = re.search(r"refusing to drive sample (\d+): no valid encoder offset from /homing/state "
                  r"\(phase search_z since sample 0", log)
    assert m, log[-2000:]
    first = int(m.group(1))
    assert first < n and s["refused"] >= n - first, (first, s["refused"])
    assert "Traceback" not in log


@pytest.mark.parametrize("params, message", [
    ({"reference_timeout": -1.0}, "parameter 'reference_timeout' must be > 0, got -1.0"),
    ({"feedback": "lqr"}, "parameter 'feedback' must be one of 'pd', 'hinf', 'torque_pd', got 'lqr'"),
    ({"pd_kp": [1000.0, 1000.0]}, "parameter 'pd_kp' must be 3 numbers >= 0"),
    ({"hinf_config": "/nonexistent/hinf.yaml"}, "parameter 'hinf_config' = "
                                                "'/nonexistent/hinf.yaml'"),
    ({"model_params": "/nonexistent/p.yaml"}, "parameter 'model_params' = "
                                              "'/nonexistent/p.yaml'"),
    ({"model_params": str(config_path("rrr_control", "model_identified_no_rod.yaml")),
      "load": "rod"}, "model_identified_no_rod.yaml: the file models load 'no_rod', the "
                      "controller's load is 'rod'"),
    ({"model_params": ""}, "parameter 'model_params' must be identified, nominal, "
                           "plant_truth or a file path"),
    ({"refrence_timeout": 1.0}, "parameter 'refrence_timeout' is unknown to this node"),
    ({"tau_max": [60.0, 45.0, 15.0]}, "parameter 'tau_max' of joint 2 (joint2) must not exceed "
                                      "its motor limit 30 N·m (robot description "),
    ({"tau_max": [60.0, 30.0, 15.5]}, "parameter 'tau_max' of joint 3 (joint3) must not exceed "
                                      "its motor limit 15 N·m"),
])
def test_bad_parameter_exits_2_naming_it(nodes, params, message):
    c = nodes.start("controller_node", params, config=str(CONFIG))
    rc = c.wait(timeout=60)
    log = c.log()
    assert rc == 2, log
    assert message in log
    assert "Traceback" not in log
    assert log.strip().splitlines()[-1].startswith("controller_node: ")


def test_bad_or_foreign_joint_states_are_rejected_first_and_get_no_answer_in_process(ns):
    """The node's /joint_states path, its callback driven in-process (the default rclpy
    context, this test's namespace): the sample gate rejects and counts before anything
    changes; a rejected sample gets no /tau (not the previous torque)."""
    from rclpy.serialization import serialize_message
    from rrr_common.msgs import JointStatePacker
    from rrr_control.controller_node import ControllerNode
    rclpy.init(args=["controller_node", "--ros-args", "-r", f"__ns:={ns}",
                     "--params-file", str(CONFIG)])
    node = None
    try:
        node = ControllerNode()
        core = node.core
        core.set_homing(0, cc.DONE, np.zeros(3))
        core.add_schedule(0, OWNER_CONTROLLER)
        refs = trajectory()
        for k in range(10):
            core.put_reference(k, refs[k])
        sent = []
        node.pub_tau.publish = lambda b: sent.append(node.tau_raw.read(b)[0])

        def js(k, q=HOME + 1e-3, n=None):
            m = JointStatePacker().pack(k, q)
            if n is not None:
                m.position = list(m.position)[:n]
            return serialize_message(m)

        def counts():
            return node.status()["rejected"]["joint_states"]

        node._on_js(js(0))
        node._on_js(js(1))
        assert sent == [0, 1] and core.n["samples"] == 2 and core.k_last == 1
        state = (core.k_last, core.n["samples"], core.tau.copy(), core.ct.est.q.copy())
        far = 4654 + 1_000_000

        def unchanged():
            assert (core.k_last, core.n["samples"]) == state[:2]
            np.testing.assert_array_equal(core.tau, state[2])
            np.testing.assert_array_equal(core.ct.est.q, state[3])
            assert sent == [0, 1], sent
        # the tester's message: NaN, stamped 1e6 samples ahead; once, then 50 times
        for _ in range(51):
            node._on_js(js(far, [np.nan] * 3))
        unchanged()
        node._on_js(js(2, [0.0, np.nan, 0.0]))   # NaN in the current sample: no answer
        node._on_js(js(far))                     # finite, far ahead
        node._on_js(js(2, n=2))                  # wrong size
        node._on_js(js(0))                       # the past
        off = JointStatePacker().pack(2, HOME)
        off.header.stamp.nanosec += 1            # off the 1 ms grid
        node._on_js(serialize_message(off))
        unchanged()
        assert counts() == {"nan": 52, "size": 1, "index": 1, "names": 0, "past": 1,
                            "future": 1}, counts()
        assert node.status()["rejected_total"] == 56 and core.n["gaps"] == 0
        # and the stream goes on where it was
        node._on_js(js(2))
        assert sent == [0, 1, 2] and core.k_last == 2 and core.n["gaps"] == 0
        assert node.status()["joint_states_gate"]["k"] == 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
