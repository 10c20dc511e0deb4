"""The exciting trajectory of identification (rrr_trajectory.exciting, ExcitingPlan).

Against independent computations: finite differences of q for qd, qdd; numpy's SVD of the
regressor stacked sample by sample on another grid for the condition number; pinocchio's
RNEA plus friction (rrr_kinematics.dynamics) for the torques; the forward kinematics for
the workspace; the 1 kHz grid (not the optimiser's) for every limit.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from rrr_common.protocol import LOAD_CASES, Ts
from rrr_kinematics import default_kinematics
from rrr_kinematics.description import load_description
from rrr_kinematics.dynamics import Dynamics
from rrr_kinematics.regressor import BaseRegressor
from rrr_trajectory import TrajectoryError, make_plan
from rrr_trajectory import exciting as ex
from rrr_trajectory.exciting_design import main as design_main
from rrr_trajectory.plan import Plan, joint_reference
from rrr_trajectory.stream import plan_samples, reference_stream

TRAJ = ex.load_exciting()
HOME = load_description().home
T_MOVE = make_plan({"type": "exciting"}, validate=False).t_move


def random_series(seed=3, N=5):
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-0.5, 0.5, 6 * (N - 1))])
    return ex.series_from_free(x, N, 0.0)


@pytest.mark.parametrize("traj", [TRAJ, random_series()], ids=["packaged", "random"])
def test_rest_at_start_and_end_of_every_period(traj):
    T = traj.period
    assert T == pytest.approx(10.0, rel=1e-15)
    _, qd, qdd = traj.sample([0.0, T, 2 * T])
    assert np.abs(qd).max() <= 1e-12 and np.abs(qdd).max() <= 1e-12
    assert np.allclose(traj.sample(0.0)[0][0], traj.start(), rtol=0, atol=1e-12)


def test_periodic():
    t = np.random.default_rng(1).uniform(0, 10, 50)
    for a, b in zip(TRAJ.sample(t), TRAJ.sample(t + TRAJ.period)):
        assert np.abs(a - b).max() <= 1e-11


def test_derivatives_match_finite_differences():
    tr = random_series(5, 7)
    t = np.linspace(0.3, 9.7, 40)
    h = 1e-5
    qp, qdp, _ = tr.sample(t + h)
    qm, qdm, _ = tr.sample(t - h)
    _, qd, qdd = tr.sample(t)
    assert np.abs((qp - qm) / (2 * h) - qd).max() <= 1e-7 * max(1.0, np.abs(qd).max())
    assert np.abs((qdp - qdm) / (2 * h) - qdd).max() <= 1e-7 * max(1.0, np.abs(qdd).max())


def test_condition_number_recomputed_independently():
    """numpy SVD of the regressor stacked per sample (R of a fresh BaseRegressor) on a
    grid of 1000 samples offset by half a step from the file's grid: the column-scaled
    condition number agrees with the file's within 2 % (the Coulomb columns are
    discontinuous, so the grid changes the sums by O(1/n))."""
    reg = BaseRegressor(seed=5)
    n = 1000
    t = (np.arange(n) + 0.5) * (TRAJ.period / n)
    Q, QD, QDD = TRAJ.sample(t)
    W = np.vstack([reg.R(q, qd, qdd) for q, qd, qdd in zip(Q, QD, QDD)])
    assert W.shape == (3 * n, 21)
    Ws = W / np.linalg.norm(W, axis=0)
    s = np.linalg.svd(Ws, compute_uv=False)
    a = TRAJ.meta["achieved"]
    assert s[0] / s[-1] == pytest.approx(a["cond"], rel=0.02)
    assert a["cond_information"] == pytest.approx(a["cond"] ** 2, rel=1e-12)
    assert a["scaling"] == ex.SCALING
    su = np.linalg.svd(W, compute_uv=False)
    assert su[0] / su[-1] == pytest.approx(a["cond_unscaled"], rel=0.02)


def test_packaged_trajectory_keeps_every_limit_at_1khz():
    """Limits of the file, checked directly: speeds and accelerations of the series,
    torques by RNEA + friction (pinocchio) for every load, tip height and distance from
    the column (forward kinematics); and the same through check_limits and the plan."""
    lim = ex.limits_of(TRAJ)
    assert lim.loads == LOAD_CASES
    t = np.arange(10001) * Ts
    Q, QD, QDD = TRAJ.sample(t)
    assert np.all(np.abs(QD) <= np.array(lim.qd_max))
    assert np.all(np.abs(QDD) <= np.array(lim.qdd_max))
    for load in LOAD_CASES:
        tau = Dynamics(load=load).inverse_dynamics_batch(Q, QD, QDD)
        assert np.all(np.abs(tau) <= lim.tau_margin * np.array(lim.tau_max)), load
    P = default_kinematics().forward(Q)
    assert P[:, 2].min() >= lim.z_min
    low = P[:, 2] < lim.z_column_top
    assert np.all(np.hypot(P[low, 0], P[low, 1]) >= lim.r_column)
    assert ex.check_limits(TRAJ, q_home=HOME, t_move=T_MOVE) == []
    plan = make_plan({"type": "exciting"})
    assert plan.check.n_samples == plan_samples(plan)


def test_check_limits_names_joint_sample_and_limit():
    big = ex.ExcitingTrajectory(TRAJ.q0, 1.6 * TRAJ.a, 1.6 * TRAJ.b, TRAJ.omega, TRAJ.meta)
    probs = ex.check_limits(big)
    assert probs
    speed = [p for p in probs if "speed" in p]
    assert speed, probs
    # the text's figures are the ones of that sample
    import re
    m = re.search(r"joint (\d) speed \|qd\d\| = ([\d.]+) rad/s at sample (\d+) \(t = ([\d.]+) "
                  r"s\) exceeds qd_max = ([\d.]+)", speed[0])
    assert m, speed[0]
    j, v, k = int(m[1]), float(m[2]), int(m[3])
    qd = big.sample(k * Ts)[1][0, j - 1]
    assert abs(qd) == pytest.approx(v, rel=1e-3) and abs(qd) > float(m[5])
    assert float(m[4]) == pytest.approx(k * Ts)
    # the workspace: the mean posture lowered until the tip hits the floor
    low = ex.ExcitingTrajectory(TRAJ.q0 + [0.0, -0.8, 0.0], TRAJ.a, TRAJ.b, TRAJ.omega,
                                TRAJ.meta)
    assert any("workspace: tip z" in p and "z_min" in p for p in ex.check_limits(low))


def write_yaml(tmp_path, traj, name="bad.yaml"):
    return ex.save_exciting(tmp_path / name, traj, dict(TRAJ.meta))


def test_plan_refuses_a_violating_file_naming_the_sample(tmp_path):
    big = ex.ExcitingTrajectory(TRAJ.q0, 1.6 * TRAJ.a, 1.6 * TRAJ.b, TRAJ.omega)
    path = write_yaml(tmp_path, big)
    with pytest.raises(TrajectoryError) as exc:
        make_plan({"type": "exciting", "exciting.file": str(path)})
    e = exc.value
    assert e.sample is not None and e.t == pytest.approx(e.sample * Ts)
    assert f"sample {e.sample} (exciting): exciting ({path})" in str(e)
    assert e.condition in ("qd_max", "qdd_max", "tau_max", "z_min", "r_column")


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.pop("b"), "missing key(s) b"),
    (lambda d: d.update(a=[[0.1, 0.2]] * 3), "a (3, 2) and b"),
    (lambda d: d["a"][0].__setitem__(0, d["a"][0][0] + 0.1), "not at rest at t = 0"),
    (lambda d: d["limits"].update(qd_max=[1, 2]), "limits.qd_max must be 3 numbers"),
])
def test_bad_file_is_refused_naming_it(tmp_path, edit, message):
    path = write_yaml(tmp_path, TRAJ)
    doc = yaml.safe_load(path.read_text())
    edit(doc)
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(TrajectoryError, match=str(path)) as exc:
        make_plan({"type": "exciting", "exciting.file": str(path)})
    assert message in str(exc.value)


def test_exciting_plan_time_line():
    plan = make_plan({"type": "exciting", "exciting.periods": 2})
    assert plan.duration == pytest.approx(plan.t_move + 2 * plan.t_rest + 20.0)
    s = reference_stream(plan, 0)
    assert s.n == plan_samples(plan) and s.n_joint == s.n      # every sample joint space
    assert np.all(s.p_rows[:, 10] == 0.0)
    Q = s.q_rows[:, 1:]
    assert np.allclose(Q[0, :3], HOME, atol=1e-15) and np.abs(Q[0, 3:]).max() == 0.0
    k_series, k_end = round(plan.t_series / Ts), round(plan.t_end / Ts)
    for k in (k_series, k_end, s.n - 1):     # at rest at the start posture
        assert np.allclose(Q[k, :3], TRAJ.start(), atol=1e-12)
        assert np.abs(Q[k, 3:]).max() <= 1e-12
    # the tip rows are the forward kinematics of the joint rows
    kin = default_kinematics()
    assert np.allclose(s.p_rows[:, 1:4], kin.forward(Q[:, :3]), atol=1e-15)
    fd = (s.p_rows[2:, 1:4] - s.p_rows[:-2, 1:4]) / (2 * Ts)
    assert np.abs(fd - s.p_rows[1:-1, 4:7]).max() <= 1e-4
    from rrr_bringup.trial_plan import plan_n  # the runner's n of these parameters
    assert plan_n({"type": "exciting", "exciting.periods": 2}) == s.n
    QA, QDA, QDDA = joint_reference(plan)
    assert np.array_equal(np.hstack([QA, QDA, QDDA]), Q)
    assert np.allclose(plan.sample_joint(12.345), plan.joint_reference([12.345])[0])


def test_joint_reference_of_a_circle_plan_is_the_ik_of_its_tip_rows():
    """Circle: the joint-space rows as published, then ik_node's per-sample IK; equal to
    Plan.joint_reference (vectorised, another code path) to 1e-9."""
    plan = make_plan({"type": "circle", "circle.n_circles": 1})
    assert isinstance(plan, Plan)
    Q, QD, QDD = joint_reference(plan)
    ref = plan.joint_reference(plan.times())
    assert Q.shape == (plan_samples(plan), 3)
    assert np.abs(np.hstack([Q, QD, QDD]) - ref).max() <= 1e-9


def test_optimiser_improves_and_is_deterministic():
    kw = dict(seed=7, n_starts=1, maxiter=6, n_grid=80)
    r1 = ex.optimise(3, **kw)
    r2 = ex.optimise(3, **kw)
    assert r1.cond < r1.cond_start
    assert np.array_equal(r1.traj.a, r2.traj.a) and np.array_equal(r1.traj.b, r2.traj.b)
    assert np.array_equal(r1.traj.q0, r2.traj.q0) and r1.cond == r2.cond
    assert r1.traj.rest_residual() <= 1e-12
    r3 = ex.optimise(3, **{**kw, "seed": 8})
    assert not np.array_equal(r1.traj.a, r3.traj.a)


def test_design_check_of_the_packaged_file(capsys):
    assert design_main(["--check", "--quick"]) == 0
    out = capsys.readouterr().out
    assert "0 limit problems" in out and "DIFFERS" not in out


def test_design_check_fails_on_a_changed_figure(tmp_path, capsys):
    meta = dict(TRAJ.meta)
    meta["achieved"] = {**meta["achieved"], "cond": meta["achieved"]["cond"] * 0.9}
    path = ex.save_exciting(tmp_path / "e.yaml", TRAJ, meta)
    assert design_main(["--check", "--quick", "--file", str(path)]) == 3
    assert "DIFFERS: achieved.cond" in capsys.readouterr().out
    assert math.isfinite(meta["achieved"]["cond"])
