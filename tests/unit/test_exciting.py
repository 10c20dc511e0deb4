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


def test_optimiser_improves_the_criterion_keeps_the_limits_and_is_deterministic():
    # maxiter: optimise's default (80), so that SLSQP stops converged (45 and 50 iterations
    # for seeds 7 and 8 here): feasibility after a cut-off run depends on the CPU's
    # floating-point path (at 15 iterations seed 7 ended feasible on one machine and
    # infeasible by 0.007 on another)
    kw = dict(seed=7, n_starts=1, n_grid=80)
    r1 = ex.optimise(3, **kw)
    r2 = ex.optimise(3, **kw)
    assert r1.objective < r1.objective_start - 0.5          # a factor > 3 on 10^objective
    assert r1.rel_std_max < r1.rel_std_max_start
    assert r1.objective == pytest.approx(math.log10(r1.rel_std_max) + math.log10(r1.cond),
                                         rel=1e-12)
    assert r1.starts[0][2]                                   # feasible on its grid ...
    assert ex.check_limits(r1.traj, q_home=HOME, t_move=4.0) == []   # ... and at 1 kHz
    assert np.array_equal(r1.traj.a, r2.traj.a) and np.array_equal(r1.traj.b, r2.traj.b)
    assert np.array_equal(r1.traj.q0, r2.traj.q0) and r1.objective == r2.objective
    assert r1.traj.rest_residual() <= 1e-12
    r3 = ex.optimise(3, **{**kw, "seed": 8})
    assert not np.array_equal(r1.traj.a, r3.traj.a)
    with pytest.raises(TrajectoryError, match="load must be one of"):
        ex.optimise(3, **kw, load="rod_and_cat")
    with pytest.raises(TrajectoryError, match="unmodelled_fraction must be a number > 0"):
        ex.optimise(3, **kw, unmodelled_fraction=0.0)


def ref_params_and_sigma():
    """robot.yaml's rod parameters from a fresh BaseRegressor and 1 % of tau_max."""
    p = BaseRegressor(seed=5).base_params(None, TRAJ.meta["design"]["criterion_load"])
    lim = ex.limits_of(TRAJ)
    return p, TRAJ.meta["design"]["unmodelled_fraction"] * np.array(lim.tau_max)


def test_relative_deviations_recomputed_independently():
    """On a 1000-sample grid offset by half a step, per-sample regressors of a fresh
    BaseRegressor: sqrt(n)·std of the weighted least-squares estimate from numpy's QR of
    S^-1/2 W (cov = (RᵀR)⁻¹) over |p_nominal| agrees with the file's rel_std within 3 %;
    the nominally-zero parameters have none; the file's worst is the maximum."""
    reg = BaseRegressor(seed=5)
    p, sig = ref_params_and_sigma()
    n = 1000
    t = (np.arange(n) + 0.5) * (TRAJ.period / n)
    W = np.vstack([reg.R(q, qd, qdd) for q, qd, qdd in zip(*TRAJ.sample(t))])
    _, R = np.linalg.qr(W / np.tile(sig, n)[:, None])
    Rinv = np.linalg.solve(R, np.eye(reg.m))
    std = np.sqrt(n * np.sum(Rinv ** 2, axis=1))
    a = TRAJ.meta["achieved"]
    zero = [nm for nm, v in zip(reg.names, p) if v == 0.0]
    assert {"my2", "Ixy2", "Iyz2", "my3", "Ixy3", "Iyz3"} <= set(zero)
    assert set(a["rel_std"]) == set(reg.names) - set(zero)
    for i, nm in enumerate(reg.names):
        if nm in a["rel_std"]:
            assert std[i] / abs(p[i]) == pytest.approx(a["rel_std"][nm], rel=0.03), nm
    assert a["rel_std_max"] == max(a["rel_std"].values())
    assert a["rel_std"][a["rel_std_worst"]] == a["rel_std_max"]


def test_deviation_is_the_worst_bias_of_a_torque_of_that_size():
    """parameter_deviations bounds the least-squares bias (numpy lstsq) of every unmodelled
    torque d with mean_k Σ_j (d_kj/σ_j)² = 1, and the bound is reached: for random d, and
    for the d aligned with parameter i (the Cauchy-Schwarz equality case)."""
    _, sig = ref_params_and_sigma()
    n = 400
    t = np.arange(n) * (TRAJ.period / n)
    W = ex.stack(*TRAJ.sample(t))
    sd = ex.parameter_deviations(W, sig)
    rng = np.random.default_rng(4)
    S = np.tile(sig, n)                        # σ of every row of W (weights 1/σ)

    def unit(d):                               # scale to mean_k Σ_j (d_kj/σ_j)² = 1
        return d / math.sqrt(np.sum((d / S) ** 2) / n)

    for _ in range(20):
        b = np.linalg.lstsq(W / S[:, None], unit(rng.standard_normal(3 * n)) / S,
                            rcond=None)[0]
        assert np.all(np.abs(b) <= sd * (1 + 1e-9))
    M = (W / S[:, None]).T @ (W / S[:, None]) / n
    for i in (0, 3, 10, 18):
        d = unit(W @ np.linalg.solve(M, np.eye(W.shape[1])[i]))
        b = np.linalg.lstsq(W / S[:, None], d / S, rcond=None)[0]
        assert abs(b[i]) == pytest.approx(sd[i], rel=1e-6)


def test_packaged_design_excites_every_significant_parameter_better_than_its_start():
    """The file's criterion and its parts improved over the best run's start, and joint 1
    (whose motion the column-scaled criterion alone left small) moves at least half as
    fast as the speed limit allows: a move whose torque is far above the assumed 1 %
    ripple."""
    a = TRAJ.meta["achieved"]
    assert a["objective"] < a["objective_start"] and a["rel_std_max"] < a["rel_std_max_start"]
    lim = ex.limits_of(TRAJ)
    assert a["qd_peak"][0] >= 0.5 * lim.qd_max[0]
    tau_rms = np.sqrt(np.mean(np.array(a["tau_peak"]["rod"]) ** 2))
    assert tau_rms > 10 * TRAJ.meta["design"]["unmodelled_fraction"] * max(lim.tau_max)


def test_design_check_of_the_packaged_file(capsys):
    assert design_main(["--check", "--quick"]) == 0
    out = capsys.readouterr().out
    assert "0 limit problems" in out and "DIFFERS" not in out


@pytest.mark.parametrize("key", ["cond", "rel_std_max", "objective"])
def test_design_check_fails_on_a_changed_figure(tmp_path, capsys, key):
    meta = dict(TRAJ.meta)
    meta["achieved"] = {**meta["achieved"], key: meta["achieved"][key] * 0.9}
    path = ex.save_exciting(tmp_path / "e.yaml", TRAJ, meta)
    assert design_main(["--check", "--quick", "--file", str(path)]) == 3
    assert f"DIFFERS: achieved.{key}" in capsys.readouterr().out
    assert math.isfinite(meta["achieved"][key])


def test_design_check_recomputes_with_the_files_criterion(tmp_path, capsys):
    """Another unmodelled_fraction stored in the file scales every relative deviation by
    the same factor: the check recomputes with it and so finds the stored figures wrong."""
    meta = {**TRAJ.meta, "design": {**TRAJ.meta["design"], "unmodelled_fraction": 0.02}}
    path = ex.save_exciting(tmp_path / "e.yaml", TRAJ, meta)
    assert design_main(["--check", "--quick", "--file", str(path)]) == 3
    out = capsys.readouterr().out
    assert "DIFFERS: achieved.rel_std_max" in out and "DIFFERS: achieved.cond" not in out
    fig = ex.design_figures(TRAJ, TRAJ.meta["achieved"]["n_grid"], fraction=0.02)
    assert fig["rel_std_max"] == pytest.approx(2 * TRAJ.meta["achieved"]["rel_std_max"],
                                               rel=1e-9)
