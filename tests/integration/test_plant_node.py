"""plant_node over real DDS on localhost with a PD controller node in another process.

Lock-step closed loop for 2 s of sim time (2000 samples): every sample reaches the
recorder, the same seed gives a bit-identical trajectory, another seed differs; bad
commands (NaN, wrong size) and a missing command are handled as docs/interfaces.md says;
bad parameters exit with code 2 naming the parameter; the plant alone reports missing
commands and keeps going; real-time mode runs at wall-clock speed; SIGINT/SIGTERM exit 0.
"""
from __future__ import annotations

import re
import signal
import time

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from loop_helpers import closed_loop
from rrr_common import topics as T
from rrr_common.msgs import CommandPacker
from rrr_common.testing.recorder import Recorder
from rrr_kinematics.description import load_description
from rrr_sim.plant import PlantConfig

N = 2000
TAU_MAX = load_description().tau_max
DELAY = int(PlantConfig.load().delay_samples)


def _applied_lag() -> int:
    """effort (applied torque) published with sample j is the command of sample j - lag:
    the command of k acts during [(k+d) Ts, (k+d+1) Ts) and is reported at k+d+1."""
    return DELAY + 1


def _expected_effort(tau_cmd: np.ndarray) -> np.ndarray:
    return np.clip(tau_cmd, -TAU_MAX, TAU_MAX)




def test_lockstep_closed_loop_is_complete_and_deterministic(nodes):
    a = closed_loop(nodes, N, plant={"seed": 3})
    s = a.status
    assert s["samples"] == N and s["k"] == N
    assert s["timeouts"] == 0 and s["rejected"] == 0
    assert s["saturated"] > 0  # the PD's first samples exceed the motor limits
    # the loop is closed: the applied torque is the PD's command, delayed and saturated
    lag = _applied_lag()
    pd = a.pd
    assert np.array_equal(pd["k"], np.arange(N + 1)), "PD node missed samples"
    assert np.array_equal(a.effort[lag:], _expected_effort(pd["tau_cmd"][:N + 1 - lag]))
    assert np.array_equal(pd["q"], a.q), "PD saw other angles than the recorder"
    # the PD moves the arm toward its target
    assert np.abs(a.q_true[-1] - a.q_true[0]).max() > 0.05

    b = closed_loop(nodes, N, plant={"seed": 3})
    for name in ("q", "qd_enc", "effort", "q_true", "qd_true"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), f"{name} differs, same seed"

    c = closed_loop(nodes, N, plant={"seed": 4})
    assert not np.array_equal(a.q_true, c.q_true), "another seed gave the same trajectory"


@pytest.mark.parametrize("fault", ["nan", "wrong_size", "silent"])
def test_bad_or_missing_command_is_handled_and_the_loop_goes_on(nodes, fault):
    k_bad = 500
    pd = {"nan": {"nan_at": k_bad}, "wrong_size": {"wrong_size_at": k_bad},
          "silent": {"silent_at": k_bad}}[fault]
    timeout = 1.0 if fault == "silent" else 5.0  # long enough that only the fault times out
    run = closed_loop(nodes, N, plant={"command_timeout": timeout}, pd=pd)
    s = run.status
    assert s["samples"] == N and s["k"] == N, "the loop did not go on to the end"
    ns_tau = nodes.ns + "/tau"
    if fault == "nan":
        assert s["rejected"] == 1 and s["timeouts"] == 0
        assert f"{ns_tau}: data[2] (tau2) is NaN" in run.plant_log
    elif fault == "wrong_size":
        assert s["rejected"] == 1 and s["timeouts"] == 0
        assert (f"{ns_tau}: data has 3 values, expected 4 = [k, tau1, tau2, tau3]"
                in run.plant_log)
    else:
        assert s["timeouts"] == 1 and s["rejected"] == 0
        assert (f"no {ns_tau} command for sample {k_bad} within 1 s; applying zero torque"
                in run.plant_log)
    # what was applied instead: the last valid command (bad input) or zero (timeout)
    cmd = run.pd["tau_cmd"].copy()
    if fault == "silent":
        cmd[k_bad] = 0.0
    else:
        cmd[k_bad] = cmd[k_bad - 1]
    lag = _applied_lag()
    assert np.array_equal(run.effort[lag:], _expected_effort(cmd[:N + 1 - lag]))
    assert "Traceback" not in run.plant_log


def test_controller_started_first(nodes):
    """Start order does not matter: the PD node first, then the plant."""
    pd = nodes.start("pd_test_node", {})
    time.sleep(1.0)
    plant = nodes.start("plant_node", {"max_samples": 500, "command_timeout": 5.0})
    assert plant.wait(timeout=60) == 0, plant.log()[-3000:]
    s = plant.status()
    assert s["samples"] == 500 and s["timeouts"] == 0 and s["rejected"] == 0
    assert pd.stop(grace=20.0) == 0


@pytest.mark.parametrize("params, message", [
    ({"mode": "fast"}, "parameter 'mode' must be one of 'lockstep', 'realtime', got 'fast'"),
    ({"seed": -1}, "parameter 'seed' must be >= 0, got -1"),
    ({"seed": "abc"}, "parameter 'seed' must be an integer, got 'abc' (string)"),
    ({"command_timeout": 0.0}, "parameter 'command_timeout' must be > 0, got 0.0"),
    ({"comand_timeout": 1.0}, "parameter 'comand_timeout' is unknown to this node"),
    ({"load": "heavy"}, "parameter 'load' must be one of"),
    ({"disable_effects": ["warp"]}, "parameter 'disable_effects' must list effects of"),
    ({"plant_config": "/nonexistent/plant.yaml"}, "/nonexistent/plant.yaml"),
])
def test_bad_parameter_exits_2_naming_it(nodes, params, message):
    p = nodes.start("plant_node", params)
    rc = p.wait(timeout=30)
    log = p.log()
    assert rc == 2, log
    assert message in log
    assert "Traceback" not in log
    assert log.strip().splitlines()[-1].startswith("plant_node: ")


def test_unreadable_parameter_file_exits_2(nodes):
    p = nodes.start("plant_node", config=None, extra=["--params-file", "/nonexistent/p.yaml"])
    assert p.wait(timeout=30) == 2
    log = p.log()
    assert "plant_node: cannot start ROS" in log and "/nonexistent/p.yaml" in log
    assert "Traceback" not in log


def test_integer_for_a_float_parameter_is_accepted(nodes):
    p = nodes.start("plant_node", {"command_timeout": 1, "start_timeout": 1,
                                   "max_samples": 1})
    assert p.wait(timeout=30) == 0, p.log()


def _publisher(ns: str, topic=T.TAU, name: str = "injector"):
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node(name, namespace=ns, context=ctx, start_parameter_services=False)
    pub = node.create_publisher(topic.type, topic.ros_name, topic.qos)
    return ctx, node, pub


def test_plant_alone_reports_missing_commands_and_keeps_going(nodes):
    n = 30
    with Recorder([T.PLANT_STATUS], namespace=nodes.ns) as rec:
        p = nodes.start("plant_node", {"start_timeout": 0.3, "command_timeout": 0.2,
                                       "max_samples": n, "status_period": 0.05})
        ctx, node, pub = _publisher(nodes.ns)
        try:
            end = time.monotonic() + 30
            while pub.get_subscription_count() == 0 and time.monotonic() < end:
                time.sleep(0.02)
            # once the plant runs (past sample 1): a stale and a future command
            while time.monotonic() < end:
                msgs = rec.messages(T.PLANT_STATUS)
                if msgs and '"k": 0,' not in msgs[-1].data and '"k": 1,' not in msgs[-1].data:
                    break
                time.sleep(0.02)
            # The pair again until the plant reports both: our writer can match the plant's
            # reader before the plant's reader has matched it (discovery is not symmetric),
            # and a VOLATILE sample sent in between is lost (failed once in a fresh clone)
            cmd = CommandPacker()
            while time.monotonic() < end and p.returncode is None:
                pub.publish(cmd.pack(0, np.zeros(3)))
                pub.publish(cmd.pack(1_000_000, np.zeros(3)))
                msgs = rec.messages(T.PLANT_STATUS)
                if msgs and '"stale": 0,' not in msgs[-1].data \
                        and '"rejected": 0,' not in msgs[-1].data:
                    break
                time.sleep(0.25)
            rc = p.wait(timeout=30)
        finally:
            node.destroy_node()
            ctx.try_shutdown()
    log = p.log()
    assert rc == 0, log
    ns_tau = nodes.ns + "/tau"
    assert f"no {ns_tau} command within start_timeout 0.3 s; starting without one" in log
    assert f"no {ns_tau} command for sample 0 within 0.2 s; applying zero torque" in log
    assert f"{ns_tau}: data[0] (k) = 1000000 is ahead of the plant's sample" in log
    s = p.status()
    assert s["samples"] == n and s["timeouts"] == n  # the foreign commands drove nothing
    assert s["stale"] >= 1 and s["rejected"] >= 1, s


def test_realtime_mode_runs_at_wall_clock_speed(nodes):
    n = 1000
    pd = nodes.start("pd_test_node", {"nan_at": 300})
    plant = nodes.start("plant_node", {"mode": "realtime", "max_samples": n})
    assert plant.wait(timeout=60) == 0, plant.log()[-3000:]
    s = plant.status()
    assert s["samples"] == n
    for key in ("late", "missed", "timeouts", "stale"):
        assert isinstance(s[key], int)
    # every late tick is blamed on exactly one cause (rrr_common.looptrace), and the loop
    # thread's account names the plant's own callbacks, each tick once
    assert sum(s["late_causes"].values()) == s["late"], s
    loop = s["loop_us"]
    assert loop["plant_node timer _on_tick"]["calls"] >= n * 0.5, loop
    assert loop["plant_node tau"]["calls"] >= n * 0.5, loop
    assert all(v["mean_us"] > 0 for v in loop.values()), loop
    tl = s["timing_us"]["tick_late"]
    assert 0 <= tl["p50"] <= tl["p99"] <= tl["p99.9"] <= tl["max"] + 1.0, tl
    # the NaN command is rejected whether it comes in time or not — if it comes at all
    # before the plant's last sample (on a heavily loaded machine the PD may lag behind)
    assert s["rejected"] <= 1
    if s["rejected"]:
        assert f"{nodes.ns}/tau: data[2] (tau2) is NaN" in plant.log()
    # stepping n samples took about n ms of wall time (not faster: a wall-clock timer)
    stamps = [float(m.group(1)) for m in re.finditer(
        r"\[(\d+\.\d+)\] \[[\w.]+\]: (?:first command received|finished at sample)", plant.log())]
    assert len(stamps) == 2, plant.log()[-2000:]
    wall = stamps[1] - stamps[0]
    assert 0.95 * n * T.Ts <= wall <= 5 * n * T.Ts, f"{n} samples took {wall:.3f} s"
    print(f"realtime: {n} samples in {wall:.3f} s, late {s['late']}, missed {s['missed']}")
    assert pd.stop(grace=20.0) == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("delay", [0.0, 0.3])
def test_signal_gives_clean_exit(nodes, sig, delay):
    """Right at "ready" (the end of the node's constructor: what a supervisor sees) and
    a little later, while spinning: exit 0, no traceback."""
    p = nodes.start("plant_node", {})
    end = time.monotonic() + 30
    while "plant ready" not in p.log() and time.monotonic() < end:
        time.sleep(0.01)
    time.sleep(delay)
    p.signal(sig)
    assert p.wait(timeout=10) == 0
    assert "Traceback" not in p.log(), p.log()


def _recorded(pub, trial: int, k: int, active: int) -> None:
    from std_msgs.msg import Float64MultiArray
    m = Float64MultiArray()
    m.data = [float(trial), float(k), float(active)]
    pub.publish(m)


def _settled_max_k(rec, above: int, quiet: float = 1.0, limit: float = 60.0) -> int:
    """The last /joint_states sample once it is past ``above`` and no new one came for
    ``quiet`` seconds."""
    end = time.monotonic() + limit
    last, t_last = -1, time.monotonic()
    while time.monotonic() < end:
        msgs = rec.messages(T.JOINT_STATES)
        st = msgs[-1].header.stamp if msgs else None
        k = round(st.sec * 1000 + st.nanosec / 1e6) if msgs else -1   # stamp = k Ts
        if k != last or k <= above:
            last, t_last = k, time.monotonic()
        elif time.monotonic() - t_last > quiet:
            return last
        time.sleep(0.05)
    raise AssertionError(f"/joint_states never settled (last {last})")


def test_lockstep_plant_waits_for_a_lagging_recorder(nodes):
    """/trial/recorded [trial, k, 1] holds the lock-step loop at k + recorder_lag: the plant
    publishes nothing beyond it until the recorder catches up, goes on when it does or when
    it stops recording (active 0), and gives up after recorder_timeout with an error."""
    lag, n = 200, 3000
    ctx, node, pub = _publisher(nodes.ns, T.RECORDED, "fake_recorder")
    try:
        with Recorder([T.JOINT_STATES], namespace=nodes.ns) as rec:
            p = nodes.start("plant_node", {"max_samples": n, "recorder_lag": lag,
                                           "recorder_timeout": 4.0, "command_timeout": 5.0})
            end = time.monotonic() + 30
            while pub.get_subscription_count() == 0 and time.monotonic() < end:
                time.sleep(0.02)
            _recorded(pub, 1, 300, 1)       # latched: the plant has it before it runs
            assert rec.wait_for_publishers(timeout=30)
            c = nodes.start("pd_test_node", {})
            assert _settled_max_k(rec, 0) == 300 + lag       # held there, nothing beyond
            _recorded(pub, 1, 1500, 1)
            assert _settled_max_k(rec, 300 + lag) == 1500 + lag
            _recorded(pub, 1, 1500, 0)       # stopped recording: no more waiting
            assert p.wait(timeout=60) == 0, p.log()[-3000:]
            c.stop(grace=20.0)
        s = p.status()
        assert s["k"] == n and s["recorder_waits"] == 2 and s["recorder_timeouts"] == 0, s
        assert s["timeouts"] == 0, s   # a held sample is no missing command

        # a recorder that never catches up: the plant gives up after recorder_timeout
        # the first plant's reader is gone before the second one starts; the second one has
        # matched the recorder before it runs (a latched sample reaches a late reader only
        # once discovery matched them: published first, it raced the first command)
        end = time.monotonic() + 30
        while pub.get_subscription_count() > 0 and time.monotonic() < end:
            time.sleep(0.02)
        with Recorder([T.JOINT_STATES], namespace=nodes.ns) as rec:
            p = nodes.start("plant_node", {"max_samples": 1000, "recorder_lag": lag,
                                           "recorder_timeout": 1.0, "command_timeout": 5.0},
                            name="plant_node")
            end = time.monotonic() + 30
            while pub.get_subscription_count() == 0 and time.monotonic() < end:
                time.sleep(0.02)
            _recorded(pub, 2, 100, 1)
            assert rec.wait_for_publishers(timeout=30)
            c = nodes.start("pd_test_node", {})
            assert p.wait(timeout=60) == 0, p.log()[-3000:]
            c.stop(grace=20.0)
        s = p.status()
        assert s["k"] == 1000 and s["recorder_timeouts"] == 1, s
        assert "has taken samples only up to 100; sample 301 held 1 s (recorder_timeout)" \
            in p.log()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
