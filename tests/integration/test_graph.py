"""The full node graph over real DDS on localhost, through rrr_bringup's Graph and TrialRunner.

- the graph homes from the plant's random start and runs a short circle trial in
  lock-step; every 1 kHz topic is in the bag for every sample and rosbags reads every
  message back; a second bring-up with the same seed, every node in its own process
  instead of the composed loop, records a bit-identical /e;
- killing controller_node (in its own process) mid-trial aborts the trial (named), the bag
  stays readable with the samples recorded so far, and the plant goes to zero torque
  after its timeout; killing the composed loop process aborts the trial naming it;
- a bad parameter stops the bring-up with exit code 2 naming the node and the parameter.

Each test runs its graph in its own namespace (the ``ns`` fixture), logs in
out/test-logs/<test>/. RRR_TEST_BRINGUP_CONFIG selects another bringup config.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rrr_bringup import analysis
from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import GraphError
from rrr_bringup.recorder import read_back_counts
from rrr_bringup.trial import TrialRunner, TrialSpec
from rrr_bringup.trial_plan import plan_n, trajectory_params
from rrr_bringup.trial_streams import STREAMS
from rrr_common import topics as T
from rrr_common.paths import config_path

ROOT = Path(__file__).resolve().parents[2]
CONFIG = (os.environ.get("RRR_TEST_BRINGUP_CONFIG")
          or str(config_path("rrr_bringup", "bringup.yaml")))
LOGS = ROOT / "out" / "test-logs"
SEED = 5
# a short trial: one circle of 1.5 s after the 1.5 s start-up segment (3001 samples)
CIRCLE = ["trajectory_node.type=circle", "trajectory_node.circle.n_circles=1",
          "trajectory_node.circle.tf=1.5"]


def _graph(request, ns, tag, extra=(), seed=SEED, compose=None):
    log_dir = LOGS / request.node.name / tag
    return Graph(CONFIG, mode="lockstep", seed=seed, overrides=[*CIRCLE, *extra],
                 namespace=ns, log_dir=log_dir, echo="none", compose=compose)


def _warnings(request, tag: str, n: int = 12) -> str:
    """The last warnings/errors and final status lines of every node log of run ``tag``
    (to tell a wall-clock fallback such as a reference timeout from a real difference)."""
    out = [f"--- run {tag}:"]
    for log in sorted((LOGS / request.node.name / tag).glob("*.log")):
        lines = [ln for ln in log.read_text(errors="replace").splitlines()
                 if "[WARN]" in ln or "[ERROR]" in ln or "finished" in ln or "held" in ln]
        out += [f"{log.name}: {ln[:400]}" for ln in lines[-n:]]
    return "\n".join(out)


def _run_one(request, ns, tag, tmp_path, extra=(), runner_kw=None, during=None, after=None,
             compose=None, plots=False):
    """Bring up, home, run one circle trial; ``during(graph, runner)`` runs while the trial
    does, ``after(graph, result)`` before the graph stops. Returns (result, after's value)."""
    g = _graph(request, ns, tag, extra, compose=compose)
    n = plan_n(trajectory_params(g))
    assert n >= 2000, f"the short circle should be >= 2 s of sim time, got {n} samples"
    with g, TrialRunner(g, progress=False, plots=plots, **(runner_kw or {})) as runner:
        g.start(wait=False)
        if during is None:
            res = runner.run_trial(TrialSpec("circle", "pd", n=n), tmp_path / tag)
        else:
            box = {}
            th = threading.Thread(target=lambda: box.update(
                res=runner.run_trial(TrialSpec("circle", "pd", n=n), tmp_path / tag)))
            th.start()
            during(g, runner)
            th.join(timeout=120)
            assert not th.is_alive(), "the trial did not end"
            res = box["res"]
        return res, (after(g, res) if after is not None else None)


def test_graph_homes_and_runs_a_trial_reproducibly(request, ns, tmp_path):
    res_a, _ = _run_one(request, ns + "a", "a", tmp_path, plots=True)
    assert res_a.status == "finished", res_a.reason
    s = res_a.summary
    n = res_a.n
    # every stream of the bag has every sample of the trial; rosbags decodes every message
    assert s["complete"], f"missing samples: {s['missing']}"
    counts = read_back_counts(res_a.bag)
    for t in STREAMS:
        name = ns + "a" + t.name
        if t.name in (T.TIP_TRUE.name,) and name not in counts:
            continue  # the plant's tip sensor is optional
        assert counts.get(name) == n, f"{name}: {counts.get(name)} messages, expected {n}"
    for t in (T.TRIAL, T.SCHEDULE, T.HOMING_STATE, T.PLANT_STATUS, T.TRIAL_STATUS):
        assert counts.get(ns + "a" + t.name, 0) >= 1, f"no {t.name} in the bag"
    # plausible tracking: the controller follows the circle within a few mrad
    assert max(s["joint_error"]["max"]) < 0.05, s["joint_error"]
    assert s["tip_error"]["rms_norm"] < 0.01
    assert s["plant"] is None or s["plant"]["timeouts"] == 0
    # the analysis' plots of the trial (the other graph tests skip them: plots=False)
    for png in ("errors.png", "tip_path.png"):
        assert (res_a.folder / png).stat().st_size > 1000, png

    # run b: every node in its own process (no composition): the same numbers
    res_b, _ = _run_one(request, ns + "b", "b", tmp_path, compose=False)
    assert res_b.status == "finished", res_b.reason
    assert (res_b.k0, res_b.n) == (res_a.k0, res_a.n), "another k0/n with the same seed"
    a = analysis.load_bag(res_a.bag)
    b = analysis.load_bag(res_b.bag)
    assert np.isfinite(a.e).all()
    assert np.array_equal(a.e, b.e), (
        f"/e differs between two runs with seed {SEED}: first at sample "
        f"{a.k0 + int(np.flatnonzero((a.e != b.e).any(axis=1))[0])}\n"
        + _warnings(request, "a") + "\n" + _warnings(request, "b"))
    # the encoder angles too, on every sample both bags hold (a recorder that lost a few
    # /joint_states samples of run b under load is a recording gap, not a different run;
    # /e above is complete and must match exactly)
    qa, qb = a.arrays["js_q"], b.arrays["js_q"]
    both = np.isfinite(qa).all(axis=1) & np.isfinite(qb).all(axis=1)
    assert both.mean() > 0.99, f"/joint_states recorded in only {both.sum()} of {len(both)} samples"
    assert np.array_equal(qa[both], qb[both])


def test_two_trials_in_a_row_are_both_complete(request, ns, tmp_path):
    """The second trial's streams (/p_r, /q_r, /e, /controller/state) start at its k0,
    thousands of samples after the first one's end (hand-back, homing again): the runner's
    stream gates take that jump at its first sample (SampleGate.expect). Before, the first
    two samples of every later trial were dropped and the main job's second trial was
    'incomplete' (/q_r, /e 2 of 11806 missing, first k = k0)."""
    g = _graph(request, ns, "two")
    n = plan_n(trajectory_params(g))
    with g, TrialRunner(g, progress=False, plots=False) as runner:
        g.start(wait=False)
        res = [runner.run_trial(TrialSpec("circle", fb, n=n), tmp_path / "two")
               for fb in ("pd", "hinf")]
    for r in res:
        assert r.status == "finished", r.reason
        assert r.summary["complete"], r.summary.get("missing")
        assert r.k0 == r.meta["k_done"] + r.meta["start_delay"], r.meta  # reproducible
    assert res[1].k0 > res[0].k0 + n + 1000, (res[0].k0, res[1].k0)   # a jump indeed
    for name in (T.Q_R.name, T.E.name):
        assert runner.gates[name].resyncs >= 1, runner.gates[name].summary()
        assert runner.gates[name].rejected["future"] == 0, runner.gates[name].summary()


def test_killed_controller_aborts_the_trial_with_a_readable_bag(request, ns, tmp_path):
    killed_at = {}

    def kill_mid_trial(g, runner):
        end = time.monotonic() + 90
        while time.monotonic() < end:
            k0 = getattr(runner._rec, "k0", None)
            if k0 is not None and runner.k_seen[T.E.name] >= k0 + 800:
                killed_at["k"] = runner.k_seen[T.E.name]
                g.kill("controller_node")
                return
            time.sleep(0.01)
        pytest.fail("the trial never got 800 samples in")

    def watch_plant(g, res):
        """/joint_states and /plant/status for a while after the abort (graph still up).
        Both streams: the two readers match on their own, and 6 /joint_states can arrive
        before the first /plant/status (CI: an empty status list after 6 samples)."""
        from rrr_common.testing.recorder import Recorder
        with Recorder([T.JOINT_STATES, T.PLANT_STATUS], namespace=ns) as rec:
            end = time.monotonic() + 15
            while time.monotonic() < end and (rec.count(T.JOINT_STATES) < 6
                                               or rec.count(T.PLANT_STATUS) < 1):
                time.sleep(0.1)
            return rec.messages(T.JOINT_STATES), rec.messages(T.PLANT_STATUS), g.alive()

    # every node in its own process: the controller dies alone (composed with the plant,
    # it would take the plant with it)
    extra = ["plant_node.command_timeout=0.2", "controller_node.reference_timeout=0.1",
             "ik_node.seed_timeout=0.03", "ik_node.match_timeout=0.03",
             "homing_node.handover_timeout=0.1"]  # the lock-step waits nest (bringup checks)
    res, (js, status, alive) = _run_one(request, ns, "kill", tmp_path, extra=extra,
                                        runner_kw={"fault_timeout": 3.0},
                                        during=kill_mid_trial, after=watch_plant,
                                        compose=False)
    assert res.status == "aborted"
    assert "controller_node" in res.reason and "killed" in res.reason, res.reason
    s = res.summary
    assert s["status"] == "aborted" and "controller_node" in s["reason"]
    # the bag is closed and readable, with the samples recorded so far
    counts = read_back_counts(res.bag)
    got = counts[ns + T.E.name]
    assert got >= 800 and got < res.n, got
    td = analysis.load_bag(res.bag)
    e_seen = td.seen["/e"]
    assert e_seen[:800].all(), "samples before the kill are missing"
    assert s["samples"] == int(e_seen.sum())

    # the plant is at zero torque after its command_timeout: no one owns /tau
    assert not alive  # the controller is gone, the others run on
    # if the plant did not step, say why: its last status (recorder_waits / timeouts: held
    # for a lagging recorder, or stepping at zero torque) and the nodes' last warnings
    assert len(js) >= 6, ("the plant stopped stepping; last /plant/status: "
                          f"{status[-1].data if status else None}\n{_warnings(request, 'kill')}")
    assert all(list(m.effort) == [0.0, 0.0, 0.0] for m in js[-3:]), \
        [list(m.effort) for m in js[-3:]]
    import json
    assert status, "no /plant/status within 15 s of the abort"
    st = json.loads(status[-1].data)
    assert st["timeouts"] > 0


def test_bad_parameter_stops_bringup_naming_node_and_parameter(request, ns, tmp_path):
    # the CLI: exit code 2, the node's one-line message on stderr
    cmd = [str(Path(sys.executable).parent / "rrr-bringup"), "--config", CONFIG,
           "--namespace", ns, "--quiet", "--set", "controller_node.pd_kp=[1.0, 2.0]"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=90, cwd=tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "controller_node" in p.stderr and "'pd_kp'" in p.stderr, p.stderr
    # the API: GraphError naming the node, its exit code and the parameter
    g = _graph(request, ns + "x", "api", ["plant_node.command_timeout=-1.0"])
    with pytest.raises(GraphError) as ei:
        g.start()
    g.stop()
    assert ei.value.node == "plant_node" and ei.value.returncode == 2
    assert "command_timeout" in str(ei.value)


def test_refused_trial_names_sample_and_reason_and_runs_nothing(request, ns, tmp_path):
    from rrr_bringup.trial import TrialError

    # a circle that starts within reach but whose top (z = A + r = 1.1 m) is not
    g = _graph(request, ns, "refused", ["trajectory_node.invalid_plan=refuse",
                                        "trajectory_node.circle.tf=3.0",
                                        "trajectory_node.circle.r=0.3",
                                        "trajectory_node.circle.A=0.8"])
    n = plan_n(trajectory_params(g))
    with g, TrialRunner(g, progress=False, plots=False) as runner:
        g.start(wait=False)
        with pytest.raises(TrialError) as ei:
            runner.run_trial(TrialSpec("circle", "pd", n=n), tmp_path)
        assert ei.value.code == 2
        msg = str(ei.value)
        assert "refused trial 1 at trial sample 1987" in msg and "beyond reach" in msg, msg
        # nothing ran: the controller never owned the arm, homing still holds it
        time.sleep(0.5)
        assert runner.k_seen[T.E.name] < 0, "the controller published /e"
        assert g.alive()
