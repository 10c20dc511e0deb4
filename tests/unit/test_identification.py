"""rrr_ilc.identification (docs/identification.md): the batch adaptive law converges on the
simulated plant core and diverges when its gain condition is violated; the condition
against the linear recursion it predicts; OLS/WLS against numpy and against exact RNEA
torques; offline state reconstruction on a sinusoid; torque NRMSE; bad input.

The closed loop of the plant tests is the identification law of interfaces.md in Python:
tau = Kp e + Kd ed + R_r p_k at torque level, e from the encoder (calibrated with the true
start angle, as homing would), ed = qd_r - qd_hat from rrr_control's JointKalman with the
reference acceleration as its known input (delay 0: qdd_r[k] acts during sample k). The
plant has every effect of the packaged plant.yaml (the trajectory fixes the start posture).
"""
from __future__ import annotations

import numpy as np
import pytest
from rrr_common.protocol import Ts
from rrr_control.estimator import JointKalman
from rrr_ilc.identification import (BatchAdaptive, IdentificationError, TrialData,
                                    convergence_condition, estimate_states, inner,
                                    least_squares, loop_response_matrix, saturation,
                                    torque_nrmse)
from rrr_kinematics.dynamics import Dynamics, physical_params
from rrr_kinematics.regressor import BaseRegressor
from rrr_sim.plant import Plant, PlantConfig
from rrr_sim.plant_config import EFFECTS

KP = np.array([200.0, 200.0, 200.0])   # [N·m/rad]
BETA = 20.0                             # [1/s]
A_SAT = 0.05                            # [rad]
TRIALS = 7
#: the plant without its motor torque ripple (cogging, where the plant has it): a function of
#: the motor angle that no rigid-body + friction model contains, so identification cannot
#: capture it and it biases the estimate (test_batch_adaptive_with_every_plant_effect)
RIGID = PlantConfig.from_dict({"effects": {"cogging": False}} if "cogging" in EFFECTS else {})


def fourier_reference(T=3.0, q0=(0.0, -0.8, 1.0), c=((0.4, 0.2), (0.3, -0.15), (0.5, 0.25))):
    """One period of q_j = q0_j + sum_h c_jh (1 - cos(h w t)), h = 1..3, w = 2 pi / T, with
    c_j3 = -(c_j1 + 4 c_j2) / 9 so that qdd(0) = 0: starts and ends at rest at q0 with
    continuous q, qd, qdd. Within the torque limits under PD (checked by saturation_count)."""
    t = np.arange(int(round(T / Ts)) + 1) * Ts
    w = 2 * np.pi / T
    Q = np.tile(np.asarray(q0, dtype=float), (len(t), 1))
    QD, QDD = np.zeros_like(Q), np.zeros_like(Q)
    for j, (c1, c2) in enumerate(c):
        for h, ch in enumerate((c1, c2, -(c1 + 4 * c2) / 9), 1):
            Q[:, j] += ch * (1 - np.cos(h * w * t))
            QD[:, j] += ch * h * w * np.sin(h * w * t)
            QDD[:, j] += ch * (h * w) ** 2 * np.cos(h * w * t)
    return Q, QD, QDD


@pytest.fixture(scope="module")
def reg():
    return BaseRegressor()


@pytest.fixture(scope="module")
def ref():
    return fourier_reference()


def plant_truth(reg, plant):
    """The plant's own base parameters: its rigid body and its Coulomb/viscous friction."""
    try:
        from rrr_sim.truth import true_base_params   # once the plant has a truth of its own
        return true_base_params(reg, plant.cfg, plant.load_case)
    except ImportError:
        fr = plant.cfg.friction
        return reg.base_params(physical_params(plant.desc, plant.load_case, f_c=fr.f_c, b=fr.b))


def gains(reg, ref):
    """Kd = Kp / beta + beta diag(D_max): the rule of docs/identification.md (D_max the
    largest nominal inertia over the reference times the 1.3 margin)."""
    D = 1.3 * Dynamics(reg.desc, reg.load).D_batch(ref[0])
    return KP / BETA + BETA * D.max(axis=0).diagonal()


def run_trial(plant, law, p, Kp, Kd, ref, seed):
    """One trial on the plant; returns its TrialData (what a bag would hold)."""
    Q, QD, QDD = ref
    ff = law.feedforward(p, Q, QD, QDD)
    m = plant.reset(seed=seed, q0=Q[0])
    off = m.q_true - m.q          # encoder calibration (homing's job on the graph)
    kf = JointKalman(Ts=Ts, delay=0, use_input=True)
    N = len(Q)
    out = {k: np.zeros((N, 3)) for k in ("e", "ed", "tau", "q_hat", "qd_hat")}
    tmax = plant.tau_max
    for k in range(N):
        y = m.q + off
        qh, qdh = kf.update(y)
        kf.push(QDD[k])
        e = Q[k] - y
        ed = QD[k] - qdh
        tau = np.clip(Kp * e + Kd * ed + ff[k], -tmax, tmax)
        out["e"][k], out["ed"][k], out["tau"][k] = e, ed, tau
        out["q_hat"][k], out["qd_hat"][k] = qh, qdh
        m = plant.step(tau)
    return TrialData(Q, QD, QDD, Ts=Ts, **out)


def torque_error(law, p, truth):
    """RMS over the reference of R_r (p - p*) per joint, relative to RMS of R_r p*."""
    t_true = law.R_r @ truth
    return np.sqrt(np.mean((law.R_r @ (p - truth)) ** 2, axis=0) / np.mean(t_true**2, axis=0))


def session(reg, ref, gain, trials, stop_on_error=False, cfg=RIGID):
    plant = Plant(cfg, seed=0)
    Kd = gains(reg, ref)
    law = BatchAdaptive(reg, BETA, A_SAT, gain=gain, Kp=KP, Kd=Kd, reference=ref, Ts=Ts)
    truth = plant_truth(reg, plant)
    p = law.initial()
    hist, rms = [p], []
    for k in range(trials):
        data = run_trial(plant, law, p, KP, Kd, ref, seed=k)
        assert plant.saturation_count == 0, f"trial {k}: torque saturated"
        rms.append(np.sqrt(np.mean(data.e**2, axis=0)))
        try:
            p = law.update(p, data, trial=k + 1)
        except IdentificationError:
            if stop_on_error:
                break
            raise
        hist.append(p)
    return law, truth, np.array(hist), np.array(rms)


@pytest.fixture(scope="module")
def converging(reg, ref):
    return session(reg, ref, None, TRIALS)


# ------------------------------------------------------------------------ on the plant
def test_default_gain_satisfies_the_condition(converging):
    law, *_ = converging
    rep = law.report
    assert rep.ok and rep.passive, rep.text
    assert 0 < rep.gamma < rep.gamma_max
    assert rep.spectral_radius < 1.0
    assert np.isclose(rep.gamma, rep.rho)          # default gamma = rho (middle of (0, 2 rho))
    assert law.L_r_cond < 1e5


def test_batch_adaptive_converges_on_the_plant_from_zero(converging):
    """From p_0 = 0: the torque error R_r (p_k - p*) (the parameter error weighted as the
    trajectory sees it) falls every trial to below 3 % of the torque per joint; the
    tracking error falls at least 20x; the parameters that carry >= 30 % of a joint's
    torque over the reference end within 3 % (inertial) or 10 % (friction: the plant's
    Stribeck friction, not in the model, biases f_c up) of the plant's own values."""
    law, truth, hist, rms = converging
    errs = np.array([torque_error(law, p, truth) for p in hist])
    assert np.allclose(errs[0], 1.0)
    norm = np.array([np.sqrt((p - truth) @ law.L_r @ (p - truth)) for p in hist])
    assert np.all(np.diff(norm) < 0), norm                    # monotone in the L_r norm
    assert np.all(errs[-1] < 0.03), errs[-1]
    assert np.all(rms[-1] < rms[0] / 20), (rms[0], rms[-1])
    share = np.sqrt(np.mean((law.R_r * truth) ** 2, axis=0))  # (3, m) torque of each p_i
    share = (share / np.sqrt(np.mean((law.R_r @ truth) ** 2, axis=0))[:, None]).max(axis=0)
    names = np.array(law.reg.names)
    friction = np.array([n.startswith("fc") or n in ("b1", "b2", "b3") for n in names])
    for part, tol in ((~friction, 0.03), (friction, 0.10)):
        big = (share >= 0.3) & part
        assert big.sum() >= 1, share
        rel = np.abs(hist[-1][big] - truth[big]) / np.abs(truth[big])
        assert np.all(rel < tol), dict(zip(names[big], rel))


def ripple_floor(law, plant, Q, truth):
    """What the motor ripple leaves in any rigid-body + friction model along the reference:
    the least-squares projection dp of the plant's ripple torque (Plant.cogging_torque at
    the encoder angles of a trial from rest at Q[0]) on the columns of R_r, as RMS of
    R_r dp per joint relative to RMS of R_r p* (the measure of torque_error)."""
    m = plant.reset(seed=0, q0=Q[0])
    enc0 = m.q_true - m.q                      # true angle at encoder zero
    tc = np.array([plant.cogging_torque(q - enc0) for q in Q])
    R = law.R_r.reshape(-1, law.R_r.shape[2])
    dp = np.linalg.lstsq(R, tc.reshape(-1), rcond=None)[0]
    return np.sqrt(np.mean((law.R_r @ dp) ** 2, axis=0) / np.mean((law.R_r @ truth) ** 2, axis=0))


def test_batch_adaptive_with_every_plant_effect(reg, ref):
    """Every effect of plant.yaml (the motor ripple too, where the plant has it): the
    parameter error still falls over the first trials and the model's torque along the
    reference ends within the ripple's own projection on R_r (computed independently from
    the plant's ripple law, ripple_floor) plus 3 % per joint for the other effects; the
    last trial tracks within 25 % of the plant's own rigid-body parameters p*."""
    law, truth, hist, rms = session(reg, ref, None, TRIALS, cfg=PlantConfig.load())
    norm = np.array([np.sqrt((p - truth) @ law.L_r @ (p - truth)) for p in hist])
    assert np.all(np.diff(norm[:5]) < 0) and norm[-1] < 0.2 * norm[0], norm
    floor = ripple_floor(law, Plant(PlantConfig.load(), seed=0), ref[0], truth)
    err = torque_error(law, hist[-1], truth)
    assert np.all(err < floor + 0.03), (err, floor)
    # tracking: the ripple also bounds what any rigid-body model can track, so the last
    # trial is compared with a trial on the plant's own parameters p* (the best such model)
    best = run_trial(Plant(PlantConfig.load(), seed=0), law, truth, KP, gains(reg, ref), ref,
                     seed=TRIALS)
    rms_best = np.sqrt(np.mean(best.e ** 2, axis=0))
    assert np.all(rms[-1] < 1.25 * rms_best) and np.all(rms[-1] < rms[0] / 3), \
        (rms[0], rms[-1], rms_best)


@pytest.mark.parametrize("factor", [-1.0, 6.0])
def test_batch_adaptive_diverges_when_the_condition_is_violated(reg, ref, factor):
    """gamma = -rho (wrong sign) or 6 rho (> gamma_max = 2 rho, and the linear model's
    spectral radius > 1): the parameter error grows every trial (or the bound stops it)."""
    D = 1.3 * Dynamics(reg.desc, reg.load).D_batch(ref[0])
    rho = convergence_condition(KP, gains(reg, ref), BETA, D).rho
    law, truth, hist, _ = session(reg, ref, factor * rho, 3, stop_on_error=True)
    assert not law.report.ok
    assert law.report.spectral_radius > 1.0, law.report.text
    norm = [np.sqrt((p - truth) @ law.L_r @ (p - truth)) for p in hist]
    assert len(norm) >= 2 and np.all(np.diff(norm) > 0) and norm[-1] > 1.5 * norm[0], norm


# --------------------------------------------------------- the condition, linear systems
def _linear_trials(R_r, D, Kp, Kd, beta, K_r, dp0, trials):
    """Independent of loop_response_matrix: per trial, integrate the linear error dynamics
    D edd + Kd ed + Kp e = R_r dp with scipy (exact ZOH over each sample), update dp."""
    import scipy.signal
    n = 3
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(D, np.diag(Kp)),
                                                  -np.linalg.solve(D, np.diag(Kd))]])
    B = np.vstack([np.zeros((n, n)), np.linalg.inv(D)])
    C = np.hstack([beta * np.eye(n), np.eye(n)])
    Ad, Bd, Cd, *_ = scipy.signal.cont2discrete((A, B, C, np.zeros((n, n))), Ts, "zoh")
    out = [dp0]
    dp = dp0
    for _ in range(trials):
        w = R_r @ dp
        x = np.zeros(2 * n)
        Y = np.empty_like(w)
        for k in range(len(w)):
            Y[k] = Cd @ x
            x = Ad @ x + Bd @ w[k]
        dp = dp - K_r @ inner(R_r, Y, Ts)    # p_{k+1} = p_k + K_r <R_r, y>, dp = p* - p
        out.append(dp)
    return np.array(out)


@pytest.fixture(scope="module")
def linear_case():
    rng = np.random.default_rng(3)
    N, m = 2000, 6
    t = np.arange(N) * Ts
    R_r = np.zeros((N, 3, m))
    for i in range(m):
        for j in range(3):
            f = rng.uniform(0.3, 2.0, 3)
            R_r[:, j, i] = np.sum(rng.normal(size=3)[:, None] * np.sin(2 * np.pi * f[:, None] * t
                                                                      + rng.uniform(0, 6, (3, 1))), 0)
    D = np.array([[0.5, 0.1, 0.02], [0.1, 0.3, 0.05], [0.02, 0.05, 0.08]])
    Kp = np.array([150.0, 150.0, 150.0])
    beta = 15.0
    Kd = Kp / beta + beta * np.diag(D) * 1.2
    return R_r, D, Kp, Kd, beta, rng.normal(size=m)


def test_recursion_matches_direct_simulation_of_the_linear_system(linear_case):
    """dp_{k+1} = (I - K_r M) dp_k with M = loop_response_matrix equals trials of the
    linear system integrated exactly (ZOH), to the Euler discretisation error."""
    R_r, D, Kp, Kd, beta, dp0 = linear_case
    L = inner(R_r, R_r, Ts)
    rep = convergence_condition(Kp, Kd, beta, D)
    K_r = rep.rho * np.linalg.inv(L)
    M = loop_response_matrix(R_r, D, Kp, Kd, beta, Ts)
    direct = _linear_trials(R_r, D, Kp, Kd, beta, K_r, dp0, 4)
    pred = [dp0]
    for _ in range(4):
        pred.append((np.eye(len(dp0)) - K_r @ M) @ pred[-1])
    scale = np.linalg.norm(dp0)
    assert np.max(np.abs(np.array(pred) - direct)) < 0.01 * scale
    assert np.linalg.norm(direct[-1]) < 0.5 * scale


@pytest.mark.parametrize("frac", [0.2, 0.5, 0.99])
def test_gains_inside_the_condition_decrease_the_lyapunov_function(linear_case, frac):
    """0 < gamma < 2 rho: u_k = dp^T L dp / gamma decreases every trial (and the spectral
    radius of I - K_r M is < 1), for a coupled inertia."""
    R_r, D, Kp, Kd, beta, dp0 = linear_case
    L = inner(R_r, R_r, Ts)
    rho = convergence_condition(Kp, Kd, beta, D).rho
    K_r = frac * 2 * rho * np.linalg.inv(L)
    M = loop_response_matrix(R_r, D, Kp, Kd, beta, Ts)
    rep = convergence_condition(Kp, Kd, beta, D, L, K_r, M=M)
    assert rep.ok and np.isclose(rep.gamma, frac * 2 * rho), rep.text
    assert rep.spectral_radius < 1.0
    dp = [dp0]
    for _ in range(6):
        dp.append((np.eye(len(dp0)) - K_r @ M) @ dp[-1])
    u = [d @ L @ d for d in dp]
    assert np.all(np.diff(u) < 0), u


def test_gain_far_beyond_the_condition_diverges(linear_case):
    R_r, D, Kp, Kd, beta, dp0 = linear_case
    L = inner(R_r, R_r, Ts)
    rho = convergence_condition(Kp, Kd, beta, D).rho
    K_r = 8 * rho * np.linalg.inv(L)
    M = loop_response_matrix(R_r, D, Kp, Kd, beta, Ts)
    rep = convergence_condition(Kp, Kd, beta, D, L, K_r, M=M)
    assert not rep.ok and "gain too large" in rep.text
    assert rep.spectral_radius > 1.0
    direct = _linear_trials(R_r, D, Kp, Kd, beta, K_r, dp0, 3)
    assert np.linalg.norm(direct[-1]) > 2 * np.linalg.norm(dp0)


def test_rho_is_the_infimum_of_re_1_over_g_for_one_joint():
    """Single joint G(s) = (s + beta) / (D s^2 + Kd s + Kp): rho = inf_w Re 1/G(jw) =
    min(Kp / beta, Kd - beta D), on a dense frequency grid; and G is positive real
    (Re G(jw) > 0 for all w) iff beta < Kd / D."""
    w = np.logspace(-3, 5, 20001)
    for D, Kp, Kd, beta in [(0.3, 200.0, 25.0, 20.0), (0.3, 200.0, 25.0, 60.0),
                            (0.07, 200.0, 11.0, 40.0), (0.5, 100.0, 5.0, 5.0)]:
        s = 1j * w
        G = (s + beta) / (D * s**2 + Kd * s + Kp)
        rep = convergence_condition([Kp] * 3, [Kd] * 3, beta, np.eye(3) * D)
        assert rep.passive == (beta < Kd / D)
        assert rep.passive == bool(np.all(G.real > 0))
        if rep.passive:
            assert np.isclose(np.min((1 / G).real), rep.rho, rtol=1e-3), (D, Kp, Kd, beta)


def test_not_passive_is_refused(reg, ref):
    rep = convergence_condition([200.0] * 3, [5.0] * 3, 20.0, np.eye(3) * 0.3)
    assert not rep.ok and not rep.passive and "not passive" in rep.text
    with pytest.raises(IdentificationError, match="no gain converges.*not passive"):
        BatchAdaptive(reg, BETA, A_SAT, Kp=KP, Kd=[5.0, 5.0, 1.0], reference=ref)


# --------------------------------------------------------------------- update, errors
def _data(ref, e=0.0, ed=0.0):
    Q, QD, QDD = ref
    z = np.zeros_like(Q)
    return TrialData(Q, QD, QDD, z + e, z + ed, z, Q.copy(), QD.copy(), Ts)


def test_update_is_the_law_and_refuses_blow_ups(reg, ref):
    law = BatchAdaptive(reg, BETA, A_SAT, gain=2.0, Kp=KP, Kd=gains(reg, ref), reference=ref)
    assert np.allclose(law.K_r, 2.0 * np.linalg.inv(law.L_r), rtol=1e-9, atol=0)
    p = law.initial()
    assert np.all(p == 0) and p.shape == (reg.m,)
    d = _data(ref, e=0.01, ed=-0.02)
    y = d.ed + BETA * A_SAT * np.tanh(d.e / A_SAT)
    step = law.K_r @ np.einsum("njk,nj->k", law.R_r, y) * Ts
    assert np.allclose(law.update(p, d), p + step, rtol=1e-12, atol=1e-15)
    with pytest.raises(IdentificationError, match=r"trial 4: parameter '.*' would be .*beyond "
                                                  r"its bound"):
        law.update(p, _data(ref, e=3.0, ed=300.0), trial=4)
    with pytest.raises(IdentificationError, match="q_r differs from the reference at sample"):
        d2 = _data(ref)
        d2.q_r = d2.q_r + 1e-3
        law.update(p, d2)


def test_trialdata_check_names_field_sample_joint(ref):
    d = _data(ref)
    d.ed = d.ed.copy()
    d.ed[17, 2] = np.nan
    with pytest.raises(IdentificationError, match=r"TrialData.ed: sample 17, joint 3 is not finite"):
        d.check()
    d = _data(ref)
    d.tau = d.tau[:-1]
    with pytest.raises(IdentificationError, match=r"TrialData.tau: \d+ samples, q_r has"):
        d.check()
    d = _data(ref)
    d.e = d.e[:, :2]
    with pytest.raises(IdentificationError, match=r"TrialData.e: shape must be \(N, 3\)"):
        d.check()


def test_saturation_slope_and_level():
    e = np.array([-1.0, -1e-6, 0.0, 1e-6, 0.1, 1.0])
    s = saturation(e, 0.05)
    assert np.all(np.abs(s) <= 0.05) and np.allclose(s[1:4], e[1:4], rtol=1e-9)
    assert np.isclose(s[4], 0.05 * np.tanh(2.0)) and np.isclose(s[-1], 0.05, rtol=1e-6)


def test_feedforward_is_the_model_torque(reg, ref):
    law = BatchAdaptive(reg, BETA, A_SAT, gain=1.0, reference=ref)
    p = reg.base_params()
    dyn = Dynamics(reg.desc, reg.load)
    tau = dyn.inverse_dynamics_batch(*ref)
    assert np.max(np.abs(law.feedforward(p, *ref) - tau)) < 1e-8
    Q, QD, QDD = (x[::7] for x in ref)
    assert np.max(np.abs(law.feedforward(p, Q, QD, QDD) - tau[::7])) < 1e-8


# ----------------------------------------------------------------------- least squares
def test_least_squares_recovers_rnea_parameters_exactly(reg, ref):
    dyn = Dynamics(reg.desc, reg.load)
    tau = dyn.inverse_dynamics_batch(*ref)
    p_true = reg.base_params(dyn)
    for w in (None, np.array([1.0, 4.0, 9.0])):
        p, cov = least_squares(reg, *ref, tau, weights=w)
        assert np.max(np.abs(p - p_true)) < 1e-8, (w, np.max(np.abs(p - p_true)))
        assert cov.shape == (reg.m, reg.m) and np.all(np.diag(cov) < 1e-12)


def test_ols_and_wls_against_numpy_on_a_synthetic_system(reg, ref):
    """Noise of very different size per joint: OLS equals numpy.linalg.lstsq, the two-step
    WLS equals lstsq of the rows scaled by 1/sigma_j (sigma_j from the OLS residuals), its
    covariance is (W^T Sigma^-1 W)^-1, and WLS is closer to the truth than OLS."""
    rng = np.random.default_rng(7)
    Q, QD, QDD = (x[::3] for x in ref)
    W = reg.R_stack(Q, QD, QDD, flat=True)
    p_true = rng.normal(size=reg.m)
    sig = np.array([0.01, 0.3, 1.0])
    tau = (W @ p_true).reshape(-1, 3) + sig * rng.standard_normal((len(Q), 3))
    p_ols, cov_ols = least_squares(reg, Q, QD, QDD, tau)
    ref_ols = np.linalg.lstsq(W, tau.ravel(), rcond=None)[0]
    assert np.allclose(p_ols, ref_ols, rtol=1e-9, atol=1e-11)
    r = tau.ravel() - W @ ref_ols
    s2 = r @ r / (W.shape[0] - reg.m)
    assert np.allclose(cov_ols, s2 * np.linalg.inv(W.T @ W), rtol=1e-6)
    p_wls, cov_wls = least_squares(reg, Q, QD, QDD, tau, weights="wls")
    var = np.sum(r.reshape(-1, 3) ** 2, axis=0) / (len(Q) - reg.m / 3)
    sw = np.tile(1 / np.sqrt(var), len(Q))
    ref_wls = np.linalg.lstsq(W * sw[:, None], tau.ravel() * sw, rcond=None)[0]
    assert np.allclose(p_wls, ref_wls, rtol=1e-9, atol=1e-11)
    assert np.allclose(cov_wls, np.linalg.inv(W.T @ (W * sw[:, None] ** 2)), rtol=1e-6)
    L = W.T @ W
    err = lambda p: (p - p_true) @ L @ (p - p_true)   # noqa: E731
    assert err(p_wls) < err(p_ols)


def test_least_squares_errors(reg, ref):
    Q, QD, QDD = ref
    tau = np.zeros_like(Q)
    tau[5, 1] = np.inf
    with pytest.raises(IdentificationError, match="TAU sample 5, joint 2 is not finite"):
        least_squares(reg, Q, QD, QDD, tau)
    with pytest.raises(IdentificationError, match="TAU must have shape"):
        least_squares(reg, Q, QD, QDD, tau[:-1])
    with pytest.raises(IdentificationError, match="weights must be"):
        least_squares(reg, Q, QD, QDD, np.zeros_like(Q), weights="both")
    still = np.tile(Q[0], (50, 1))
    with pytest.raises(IdentificationError, match="excite only"):
        least_squares(reg, still, 0 * still, 0 * still, np.zeros_like(still))


def test_estimate_states_on_a_quantised_sinusoid():
    """q = A sin(2 pi f t) + offset, quantised to 1e-5 rad: q, qd, qdd match the closed
    form: 5e-6 rad, 5e-4 and 5e-3 relative to the amplitudes of qd and qdd away from the
    ends (the first and last 0.1 s), 5e-5 rad, 1e-2 and 5e-2 over the whole record."""
    t = np.arange(4000) * Ts
    f, A = np.array([0.5, 1.0, 3.0]), np.array([0.8, 0.3, 0.1])
    w = 2 * np.pi * f
    q_true = A * np.sin(w * t[:, None]) + 0.2
    q = np.floor(q_true / 1e-5) * 1e-5 + 0.5e-5
    Qe, QDe, QDDe = estimate_states(q, Ts, cutoff_hz=20.0)
    for part, tol in ((slice(100, -100), (5e-6, 5e-4, 5e-3)), (slice(None), (5e-5, 1e-2, 5e-2))):
        assert np.max(np.abs(Qe - q_true)[part]) < tol[0]
        assert np.max(np.abs(QDe - A * w * np.cos(w * t[:, None]))[part] / (A * w)) < tol[1]
        assert np.max(np.abs(QDDe + A * w**2 * np.sin(w * t[:, None]))[part] / (A * w**2)) < tol[2]
    with pytest.raises(IdentificationError, match="cutoff_hz"):
        estimate_states(q, Ts, cutoff_hz=600.0)


def test_torque_nrmse_definition():
    rng = np.random.default_rng(1)
    meas = rng.normal(size=(500, 3)) * [10.0, 5.0, 1.0]
    pred = meas + rng.normal(size=(500, 3)) * [0.5, 0.5, 0.5]
    got = torque_nrmse(pred, meas)
    want = [np.linalg.norm(pred[:, j] - meas[:, j]) / np.linalg.norm(meas[:, j]) for j in range(3)]
    assert np.allclose(got, want, rtol=1e-12)
    assert np.all(torque_nrmse(meas, meas) == 0)
    with pytest.raises(IdentificationError, match="joint 2 is zero"):
        torque_nrmse(meas, meas * [1.0, 0.0, 1.0])


def test_least_squares_fixed_holds_the_prior_and_fits_the_rest(reg, ref):
    """Torques of known p (the rod's nominal) plus joint-dependent noise: with the prior
    exact, the free parameters come back to within 5 OLS standard deviations; the fixed
    ones are the prior's; a bad mask is refused by name."""
    from rrr_ilc.identification import least_squares_fixed
    Q, QD, QDD = (x[::10] for x in ref)
    p = reg.base_params()
    rng = np.random.default_rng(3)
    TAU = reg.R_stack(Q, QD, QDD) @ p + rng.normal(size=(Q.shape[0], 3)) * [0.02, 0.01, 0.005]
    fixed = np.zeros(reg.m, dtype=bool)
    fixed[[reg.names.index("Ixy2"), reg.names.index("Iyz3")]] = True
    got = least_squares_fixed(reg, Q, QD, QDD, TAU, fixed, p)
    assert np.array_equal(got[fixed], p[fixed])
    ols, cov = least_squares(reg, Q, QD, QDD, TAU)
    std = np.sqrt(np.diag(cov))
    assert np.all(np.abs(got[~fixed] - p[~fixed]) < 5 * std[~fixed]), (got - p) / std
    with pytest.raises(IdentificationError, match="21 entries"):
        least_squares_fixed(reg, Q, QD, QDD, TAU, fixed[:3], p)
