"""A trial is right or visibly wrong (issue #8), over real DDS with the full graph:

- SIGTERM to ``rrr-trial --bringup`` mid-trial (as ``timeout``, CI and ``docker stop`` send
  it): exit code 143, the bag closed and readable, summary.json says interrupted with the
  samples recorded so far, no node process left behind;
- a reference stream that stalls mid-trial (ik_node, in a process of its own as in the
  real-time layout, stopped with SIGSTOP): the trial is
  aborted, not reported finished; the runner names the missing reference;
- a malformed /joint_states from a foreign publisher mid-trial (NaN, stamped far in the
  future, once and repeated): the trial runs to its end, complete, and the runner counts
  what it ignored.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from loop_helpers import graph_processes

from rrr_bringup import analysis
from rrr_bringup.graph import Graph
from rrr_bringup.trial import TrialRunner, TrialSpec
from rrr_bringup.trial_plan import plan_n, trajectory_params
from rrr_common import topics as T
from rrr_common.paths import config_path

ROOT = Path(__file__).resolve().parents[2]
LOGS = ROOT / "out" / "test-logs"
BIN = Path(sys.executable).parent
CIRCLE = ["trajectory_node.type=circle", "trajectory_node.circle.n_circles=1",
          "trajectory_node.circle.tf=1.5"]


def _node_pids(ns: str) -> list[int]:
    """PIDs of processes whose command line names the namespace ``ns`` (graph nodes)."""
    return list(graph_processes(ns))


def test_sigterm_mid_trial_closes_the_bag_and_writes_the_summary(request, ns, tmp_path):
    from rosbags.highlevel import AnyReader

    out = tmp_path / "trials"
    cmd = [str(BIN / "rrr-trial"), "--bringup", "--trajectory", "circle", "--namespace", ns,
           "--out", str(out), "--log-dir", str(LOGS / request.node.name), "--no-plots"]
    for s in CIRCLE[1:]:
        cmd += ["--set", s]
    err_path = tmp_path / "stderr.txt"
    err_file = open(err_path, "w")  # a file, not a pipe: a full pipe would block the runner
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err_file, text=True,
                         cwd=tmp_path,  # not the checkout: configs come from the packages
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines: list[str] = []
    mid = threading.Event()

    def read():
        for ln in p.stdout:
            lines.append(ln)
            m = re.search(r": (\d+)/(\d+) samples", ln)
            if m and 300 <= int(m.group(1)) < int(m.group(2)) - 300:
                mid.set()
    th = threading.Thread(target=read, daemon=True)
    th.start()
    try:
        assert mid.wait(150), "the trial never got under way:\n" + "".join(lines[-20:])
        assert _node_pids(ns), "the graph's processes are not seen (the check would be void)"
        p.send_signal(signal.SIGTERM)
        rc = p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    err_file.close()
    err = err_path.read_text()
    assert rc == 128 + signal.SIGTERM, f"rc {rc}\n{err}\n" + "".join(lines[-10:])
    assert "interrupted" in err and "SIGTERM" in err, err
    folder = next(out.glob("01_*"))
    s = json.loads((folder / "summary.json").read_text())
    assert s["status"] == "interrupted" and "SIGTERM" in s["reason"], s
    assert 0 < s["samples"] < s["n"], s
    with AnyReader([folder / "bag"]) as r:   # closed: metadata and MCAP end are there
        n_e = sum(1 for c, _, _ in r.messages() if c.topic == ns + T.E.name)
    assert n_e == s["samples"] or n_e >= 300, (n_e, s["samples"])
    assert json.loads((out / "summary.json").read_text())[0]["status"] == "interrupted"
    end = time.monotonic() + 10
    while _node_pids(ns) and time.monotonic() < end:
        time.sleep(0.2)
    assert not _node_pids(ns), "graph processes left behind"


LOOP3 = ["plant_node", "controller_node", "homing_node"]


def _graph(request, ns, tag, extra=(), reference_alone=False):
    """The shipped graph; ``reference_alone``: with trajectory_node and ik_node in processes
    of their own (the real-time layout; lock-step composes them into the loop), so that
    one of them can be stopped alone."""
    cfg = None
    if reference_alone:
        cfg = yaml.safe_load(config_path("rrr_bringup", "bringup.yaml").read_text())
        cfg["processes"] = {"loop": LOOP3}
    return Graph(cfg, mode="lockstep", seed=3, overrides=[*CIRCLE, *extra], namespace=ns,
                 log_dir=LOGS / request.node.name / tag, echo="none")


def _run(request, ns, tmp_path, tag, during, extra=(), runner_kw=None, runner_cls=None,
         reference_alone=False):
    g = _graph(request, ns, tag, extra, reference_alone)
    if reference_alone:
        assert g.process_of["ik_node"] == "ik_node" and g.process_of["plant_node"] == "loop"
    n = plan_n(trajectory_params(g))
    with g, (runner_cls or TrialRunner)(g, progress=False, plots=False, **(runner_kw or {})) as runner:
        g.start(wait=False)
        box = {}

        def trial():
            try:
                box["res"] = runner.run_trial(TrialSpec("circle", "pd", n=n), tmp_path / tag)
            except BaseException as exc:   # re-raised below, in the test's thread
                box["exc"] = exc

        th = threading.Thread(target=trial)
        th.start()
        try:
            during(g, runner)
        finally:
            th.join(timeout=120)
        assert not th.is_alive(), "the trial did not end"
        if "exc" in box:
            raise box["exc"]
        return box["res"], runner


def _wait_e(runner, offset, timeout=90.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        k0 = getattr(runner._rec, "k0", None)
        if k0 is not None and runner.k_seen[T.E.name] >= k0 + offset:
            return k0
        done = [r for r in list(runner.results) if r.meta.get("status")]
        if done:  # the trial ended before it got that far: say why at once
            pytest.fail(f"the trial ended ({done[-1].status}) before {offset} samples: "
                        f"{done[-1].reason}")
        time.sleep(0.005)
    pytest.fail(f"the trial never got {offset} samples in")


def test_stalled_reference_aborts_the_trial(request, ns, tmp_path):
    stopped = {}

    def stop_ik(g, runner):
        _wait_e(runner, 200)  # in the joint-space start-up: the IK samples come later
        pid = g.proc("ik_node").proc.pid
        os.kill(pid, signal.SIGSTOP)
        stopped["pid"] = pid

    try:
        res, _ = _run(request, ns, tmp_path, "stall", stop_ik, reference_alone=True)
    finally:
        if "pid" in stopped:
            try:
                os.kill(stopped["pid"], signal.SIGCONT)
            except ProcessLookupError:
                pass
    assert res.status in ("aborted", "incomplete"), (res.status, res.reason)
    assert not res.ok
    assert "q_r" in res.reason, res.reason
    s = res.summary
    assert s["status"] == res.status and s["samples"] < res.n, s


def test_foreign_malformed_joint_states_do_not_break_the_trial(request, ns, tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("intruder", namespace=ns, context=ctx, start_parameter_services=False)
    pub = node.create_publisher(JointState, T.JOINT_STATES.ros_name, T.JOINT_STATES.qos)
    sent = {}

    def inject(g, runner):
        k0 = _wait_e(runner, 600)
        msg = JointState()
        msg.name = list(T.JOINT_NAMES)
        msg.position = [float("nan")] * 3
        msg.velocity = [0.0] * 3
        msg.effort = [0.0] * 3
        k_far = k0 + 1_000_000
        msg.header.stamp.sec, msg.header.stamp.nanosec = k_far // 1000, (k_far % 1000) * 10**6
        for _ in range(50):
            pub.publish(msg)
            time.sleep(0.002)
        sent["k"] = k_far

    try:
        res, runner = _run(request, ns, tmp_path, "inject", inject)
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    assert sent, "nothing injected"
    assert res.status == "finished", res.reason
    ign = res.meta.get("runner_ignored", {}).get(T.JOINT_STATES.name, {})
    assert ign.get("future", 0) >= 1, res.meta
    assert res.summary["complete"] is True, res.summary
    td = analysis.load_bag(res.bag, res.k0, res.n)
    assert td.seen["/e"].all() and td.seen["/tau"].all()


def test_slow_trial_acceptance_is_waited_for_not_a_lost_start_delay(request, ns, tmp_path):
    """trajectory_node stopped (SIGSTOP) from before homing is done until 1 s after the
    runner published the /trial: the acceptance comes long after start_delay x hold_pace
    (0.5 s). Lock-step homing holds the arm 250 samples before k0 until the runner's
    schedule entry comes, so the trial starts at k0 = k_done + start_delay all the same.

    The hand-over wait is bounded (handover_timeout, then homing moves on and the trial is
    refused as late, visibly). This test is about the mechanism, not the default bound: it
    gives the wait 20 s (the plant's command_timeout 30 s and the runner's fault_timeout
    40 s above it), so the acceptance
    may take that long on a loaded machine (3 s seen with two CPU hogs and other test runs
    on 2 cores, beyond the default 2 s)."""
    from rrr_control.homing import PHASE_INDEX

    stopped = {}

    def stall_acceptance(g, runner):
        end = time.monotonic() + 90
        pid = g.proc("trajectory_node").proc.pid
        while not any(len(v) > 1 and int(v[1]) >= PHASE_INDEX["hold_home"]
                      for _, v, _ in list(runner.homing_states)):
            assert time.monotonic() < end, "homing never got to hold_home"
            time.sleep(0.005)
        os.kill(pid, signal.SIGSTOP)
        stopped["pid"] = pid
        while runner._rec is None:   # set just before the /trial goes out
            assert time.monotonic() < end, "no /trial"
            time.sleep(0.005)
        time.sleep(1.0)
        os.kill(pid, signal.SIGCONT)
        stopped.pop("pid")

    try:
        res, _ = _run(request, ns, tmp_path, "slow", stall_acceptance,
                      extra=("homing_node.handover_timeout=20.0",
                             "plant_node.command_timeout=30.0"),
                      runner_kw={"fault_timeout": 40.0},   # the outermost wait (checked)
                      reference_alone=True)
    finally:
        if "pid" in stopped:
            os.kill(stopped["pid"], signal.SIGCONT)
    assert res.status == "finished", res.reason
    assert res.k0 == res.meta["k_done"] + res.meta["start_delay"], res.meta
    homing = [ln for ln in (LOGS / request.node.name / "slow" / "loop.log").read_text()
              .splitlines() if "finished at sample" in ln and '"node": "homing_node"' in ln]
    assert homing, "no final status of homing_node"
    st = json.loads(homing[-1][homing[-1].index("{"):])
    assert st["handover_waits"] >= 1 and st["handover_timeouts"] == 0, st


def _homing_final_status(request, tag: str) -> dict:
    lines = [ln for ln in (LOGS / request.node.name / tag / "loop.log").read_text()
             .splitlines() if "finished at sample" in ln and '"node": "homing_node"' in ln]
    assert lines, "no final status of homing_node"
    return json.loads(lines[-1][lines[-1].index("{"):])


def test_a_runner_late_to_see_homing_done_still_starts_at_k_done_plus_start_delay(
        request, ns, tmp_path):
    """The runner's main thread sees /homing/state done 1.5 s late (as on a loaded
    machine). Before: homing held home at hold_pace (1 ms a sample), the plant was past
    k0 - start_delay/2 (0.25 s) by then and the runner took a later, non-reproducible k0.
    Now the runner announces on /trial/status that it awaits the done, and lock-step homing
    holds the arm TRIAL_WAIT samples after done until the trial's /trial comes."""
    from rrr_control.homing import TRIAL_WAIT

    class LateToSeeDone(TrialRunner):
        def wait_homed(self, after_k=-1, timeout=None):
            got = super().wait_homed(after_k, timeout)
            self.k_at_done_seen = self.k_now
            time.sleep(1.5)
            self.k_after_sleep = self.k_now
            return got

    res, runner = _run(request, ns, tmp_path, "late_done", lambda g, r: None,
                       runner_cls=LateToSeeDone)
    assert res.status == "finished", res.reason
    assert res.k0 == res.meta["k_done"] + res.meta["start_delay"], res.meta
    # the plant stood still while the runner slept (it waited for the /trial)
    assert runner.k_after_sleep <= res.meta["k_done"] + TRIAL_WAIT + 1, (
        runner.k_at_done_seen, runner.k_after_sleep, res.meta["k_done"])
    st = _homing_final_status(request, "late_done")
    assert st["trial_waits"] >= 1 and st["trial_wait_timeouts"] == 0, st
    assert st["handover_timeouts"] == 0, st


def test_a_signal_during_a_drain_waits_for_it_and_the_bag_stays_readable(tmp_path):
    """A Ctrl-C while the runner writes queued samples to the bag is raised only once the
    batch is written: raised inside a write it left half a record in the MCAP chunk, which
    closing the bag wrote out (rosbags: OverflowError reading it; CI, Ctrl-C mid-trial)."""
    import collections
    import types

    from rclpy.serialization import serialize_message
    from rosbags.highlevel import AnyReader
    from std_msgs.msg import Float64MultiArray

    from rrr_bringup.recorder import BagWriter
    bag = BagWriter(tmp_path / "bag")
    bag.add_topic("/e", Float64MultiArray)
    data = serialize_message(Float64MultiArray(data=[1.0, 2.0, 3.0]))
    write = bag.write

    def write_then_ctrl_c(topic, k, raw):  # the signal comes in the middle of the drain
        write(topic, k, raw)
        if k == 5:
            os.kill(os.getpid(), signal.SIGINT)
    bag.write = write_then_ctrl_c
    rec = types.SimpleNamespace(q=collections.deque(("/e", k, data) for k in range(20)),
                                k_end=10**9, have={}, k0=0, duplicates={})
    with pytest.raises(KeyboardInterrupt):
        TrialRunner._drain(types.SimpleNamespace(names={"/e": "/e"}), rec, bag)
    assert not rec.q                    # the whole batch was written first
    bag.write = write
    bag.close()
    with AnyReader([tmp_path / "bag"]) as r:
        assert [ts for _, ts, _ in r.messages()] == [k * 1_000_000 for k in range(20)]
