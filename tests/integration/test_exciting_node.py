"""trajectory_node with type exciting over real DDS on localhost (helpers and the test's
plant/runner role from test_reference_nodes).

- A /trial is accepted with the plan's n, every sample joint space (n_joint = n); /q_r of
  every k (all from trajectory_node) equals rrr_trajectory.plan.joint_reference bit for
  bit, /p_r its rows with ik = 0; ik_node, running beside it, publishes nothing and
  stays up (it may lose rows it has no use for: see the test).
- A file whose series breaks a limit, or a malformed file, ends the node at start-up
  (exit 2) with one line naming the sample, time and limit (or the key), before any
  sample is published; with invalid_plan: refuse every /trial is refused with the reason.
"""
from __future__ import annotations

import time

import numpy as np
import pytest

from rrr_common import topics as T
from rrr_common.testing.recorder import Recorder
from rrr_trajectory import exciting as ex
from rrr_trajectory import make_plan
from rrr_trajectory.plan import joint_reference
from rrr_trajectory.stream import reference_stream
from test_reference_nodes import (IK, IK_CFG, LEAD, TRAJ_CFG, TRIAL_STATUS, Driver, by_k,
                                  counters, start_traj, status_of, subscribers, wait_for,
                                  wait_status_link)

EXCITING = {"type": "exciting", "exciting.t_rest": 0.2}


@pytest.fixture
def driver(ns):
    d = Driver(ns)
    try:
        yield d
    finally:
        d.close()


def test_exciting_trial_publishes_the_whole_joint_reference(nodes, driver):
    plan = make_plan(EXCITING)
    k0 = 1000
    ref = reference_stream(plan, k0)
    n = ref.n
    Q, QD, QDD = joint_reference(plan)
    ns = nodes.ns
    with Recorder([T.P_R, T.Q_R, TRIAL_STATUS], namespace=ns) as rec:
        ik = nodes.start("ik_node", IK, config=IK_CFG)
        traj = start_traj(nodes, {**EXCITING, "lead": LEAD})
        wait_for(lambda: "plan ready" in traj.log() or traj.returncode is not None, 30,
                 "trajectory_node to start", traj.log)
        assert traj.returncode is None, traj.log()
        assert f"exciting plan ready: {n} samples ({n} joint-space)" in traj.log()
        for topic in (T.P_R, T.Q_R):
            wait_for(lambda: subscribers(traj.log(), ns + topic.name) >= 2, 30,
                     f"2 subscribers of {topic.name}", traj.log)
        driver.wait_matched(T.CLOCK)
        driver.wait_matched(T.TRIAL)
        driver.pace(500)
        wait_status_link(rec, traj)
        driver.send_trial(1, k0, 0, 2)
        wait_for(lambda: status_of(rec, 1), 10, "trial 1 status", traj.log)
        s = status_of(rec, 1)
        assert s["state"] == "accepted" and s["n"] == n and s["n_joint"] == n
        assert s["type"] == "exciting" and s["duration"] == plan.duration
        end = time.monotonic() + 60
        while rec.count(T.Q_R) < n or rec.count(T.P_R) < n:   # pace as a lock-step plant
            assert time.monotonic() < end, f"{rec.count(T.Q_R)} /q_r of {n}"
            driver.pace(max(k0 - LEAD + 100, min(k0 + rec.count(T.Q_R), ref.k_end)))
            time.sleep(0.001)
        time.sleep(0.3)
        assert traj.stop() == 0 and ik.stop() == 0
        p, q = by_k(rec.messages(T.P_R), 11), by_k(rec.messages(T.Q_R), 10)
    assert sorted(p) == sorted(q) == list(range(k0, k0 + n))
    P = np.array([p[k] for k in sorted(p)])
    assert np.array_equal(P, ref.p_rows) and np.all(P[:, 10] == 0.0)
    QR = np.array([q[k][1:] for k in sorted(q)])
    assert np.array_equal(QR, np.hstack([Q, QD, QDD]))
    ct, ci = counters(traj.log()), counters(ik.log())
    assert ct["q_r"] == n and ct["p_r"] == n
    # ik_node solves nothing and stays up. Nothing waits for it in an exciting trial (all
    # /q_r come from trajectory_node), so when it falls more than its queue behind it
    # loses /p_r rows and its stream window rejects the first ones after the gap
    # ("future"): harmless for ik = 0 rows, and never an IK or format rejection
    assert ci["published"] == 0 and ci["segments"] == 0
    assert set(ci["rejected_by"]) <= {"future", "past"}, ci


def _violating(tmp_path):
    tr = ex.load_exciting()
    big = ex.ExcitingTrajectory(tr.q0, 1.6 * tr.a, 1.6 * tr.b, tr.omega)
    return ex.save_exciting(tmp_path / "big.yaml", big, dict(tr.meta))


def test_a_violating_file_ends_the_node_naming_the_limit(nodes, tmp_path):
    path = _violating(tmp_path)
    with pytest.raises(ValueError) as exc:
        make_plan({"type": "exciting", "exciting.file": str(path)})
    err = exc.value
    proc = nodes.start("trajectory_node", {"type": "exciting", "exciting.file": str(path)},
                       config=TRAJ_CFG)
    assert proc.wait(timeout=30) == 2, proc.log()
    last = proc.log().strip().splitlines()[-1]
    assert last == f"trajectory_node: the exciting trajectory is invalid: {err}", proc.log()
    assert f"sample {err.sample} (exciting)" in last and "exceeds" in last
    assert "Traceback" not in proc.log()
    # a malformed file: the key and the file named
    bad = tmp_path / "bad.yaml"
    bad.write_text(path.read_text().replace("omega:", "omegga:"))
    proc = nodes.start("trajectory_node", {"type": "exciting", "exciting.file": str(bad)},
                       config=TRAJ_CFG)
    assert proc.wait(timeout=30) == 2, proc.log()
    last = proc.log().strip().splitlines()[-1]
    assert f"{bad}: missing key(s) omega" in last, proc.log()


def test_a_violating_file_is_refused_on_every_trial(nodes, driver, tmp_path):
    path = _violating(tmp_path)
    with Recorder([TRIAL_STATUS], namespace=nodes.ns) as rec:
        traj = start_traj(nodes, {"type": "exciting", "exciting.file": str(path),
                                  "invalid_plan": "refuse"})
        wait_for(lambda: "every /trial will be refused" in traj.log()
                 or traj.returncode is not None, 30, "trajectory_node to start", traj.log)
        driver.wait_matched(T.CLOCK)
        driver.wait_matched(T.TRIAL)
        driver.pace(0)
        wait_status_link(rec, traj)
        driver.send_trial(7, 1000, 0)
        wait_for(lambda: status_of(rec, 7), 10, "trial 7 status", traj.log)
        s = status_of(rec, 7)
    assert s["state"] == "refused" and s["n_plan"] is None
    assert s["reason"].startswith("the exciting trajectory is invalid: sample ")
    assert s["k"] == 1000 + s["sample"] and "exceeds" in s["reason"]
