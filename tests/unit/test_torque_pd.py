"""The identification trials' law (rrr_control.torque_pd, docs/method.md §5.5): tau = id_kp e
+ id_kd ed + tau_ff against a hand computation (the Kalman step written out), saturation,
the core's choice of tau_ff by trial (k0 and length must match, else zero and an error),
and the default gains: their inertia against the Schur complement, and the loop they close
on the plant's linearisation (base-torsion mode, two-sample delay, Kalman speed) stable
with margin at several postures of every load."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sl

from rrr_common.protocol import FEEDBACK_TORQUE_PD, LOAD_CASES, OWNER_CONTROLLER, OWNER_HOMING, Ts
from rrr_control import controller_core as cc
from rrr_control.computed_torque import ComputedTorque
from rrr_control.controller_core import (ANSWER, ControllerCore, ControllerError, Trial,
                                         parse_feedforward, parse_u_ilc)
from rrr_control.estimator import JointKalman, steady_state_gain
from rrr_control.feedback import PD
from rrr_control.torque_pd import TorquePD, TorquePDError, design_gains, effective_inertia
from rrr_kinematics import load_description
from rrr_kinematics.dynamics import Dynamics
from rrr_kinematics.regressor import BaseRegressor

DESC = load_description()
HOME = np.array(DESC.home)
OFFSET = np.array([0.01, -0.02, 0.03])
KP = np.array([150.0, 110.0, 30.0])
KD = np.array([6.5, 5.0, 1.4])
RES = 1e-5


def _est():
    return JointKalman(Ts, RES, 10.0, delay=2)


def test_law_against_a_hand_computation():
    law = TorquePD(KP, KD, _est(), DESC.tau_max)
    law.reset()
    L_q, L_qd = steady_state_gain(Ts, RES, 10.0)
    q_r = np.array([0.1, -0.4, 0.7])
    qd_r = np.array([0.5, -0.2, 0.3])
    qdd_r = np.array([2.0, -1.0, 4.0])
    ff = np.array([1.5, -2.0, 0.25])
    ref = np.concatenate([q_r, qd_r, qdd_r])
    y0 = np.array([0.099, -0.401, 0.6995])
    # sample 1: the filter takes the first measurement, speed 0
    tau = law.step(y0, ref, ff)
    np.testing.assert_allclose(tau, KP * (q_r - y0) + KD * (qd_r - 0.0) + ff, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(law.e, q_r - y0)
    np.testing.assert_array_equal(law.v, qdd_r)  # the Kalman input (q̈_r), /controller/state v
    # sample 2: q̂, q̂d by the filter's equations (its input is the acceleration pushed two
    # samples earlier: none yet, 0)
    y1 = y0 + np.array([4e-4, -2e-4, 3e-4])
    q_pred = y0 + Ts * 0.0
    r = y1 - q_pred
    qd_hat = 0.0 + L_qd * r
    tau = law.step(y1, ref, None)
    np.testing.assert_allclose(law.qd_hat, qd_hat, rtol=1e-12)
    np.testing.assert_allclose(law.q_hat, q_pred + L_q * r, rtol=1e-12)
    np.testing.assert_allclose(tau, KP * (q_r - y1) + KD * (qd_r - qd_hat), rtol=0, atol=1e-12)
    np.testing.assert_allclose(law.ed, qd_r - qd_hat, rtol=1e-12)
    # sample 4: the q̈_r pushed at sample 1 acts in the prediction (delay 2)
    law.step(y1, ref, None)
    q2, qd2 = law.q_hat.copy(), law.qd_hat.copy()
    law.step(y1, ref, None)
    qp = q2 + Ts * qd2 + 0.5 * Ts * Ts * qdd_r
    qdp = qd2 + Ts * qdd_r
    np.testing.assert_allclose(law.qd_hat, qdp + L_qd * (y1 - qp), rtol=1e-12)


def test_saturation_is_at_tau_max_and_flagged():
    law = TorquePD(KP, KD, _est(), DESC.tau_max)
    law.reset()
    ref = np.concatenate([[1.0, -1.0, 1.0], np.zeros(6)])
    tau = law.step(np.zeros(3), ref, np.array([0.0, 0.0, -100.0]))
    raw = KP * np.array([1.0, -1.0, 1.0]) + np.array([0.0, 0.0, -100.0])
    np.testing.assert_allclose(law.tau_raw, raw)
    np.testing.assert_array_equal(tau, np.clip(raw, -DESC.tau_max, DESC.tau_max))
    assert law.saturated and np.all(np.abs(tau) <= DESC.tau_max)
    law.step(np.zeros(3), np.zeros(9), None)
    assert not law.saturated


@pytest.mark.parametrize("kp, kd, msg", [
    ([1.0, -1.0, 1.0], KD, "id_kp of joint 2"), (KP, [1.0, 1.0, np.nan], "id_kd of joint 3")])
def test_bad_gains_name_the_joint(kp, kd, msg):
    with pytest.raises(TorquePDError, match=msg):
        TorquePD(kp, kd, _est(), DESC.tau_max)


# ------------------------------------------------------------------ in the controller core
@pytest.fixture(scope="module")
def reg():
    return BaseRegressor(DESC)


def _core(reg):
    est = _est()
    pd = PD()
    ct = ComputedTorque(reg, reg.base_params(), pd, est, DESC.tau_max)
    return ControllerCore(ct, {0: pd}, 0, 0.3, torque_pd=TorquePD(KP, KD, est, DESC.tau_max))


def _dims(k0, n):
    return [(f"k0={k0}", n, 3 * n), ("joint", 3, 1)]


def _run(reg, k0, n, ff_k0, ff_n, fb=FEEDBACK_TORQUE_PD, u_ilc=False):
    """A trial of n samples from k0 with a /tau_ff of ff_n samples from ff_k0: per sample
    (tau, e, qd_hat, v, u) and the events."""
    core = _core(reg)
    core.set_homing(k0 - 10, cc.DONE, OFFSET)
    core.add_schedule(0, OWNER_HOMING)
    core.add_schedule(k0, OWNER_CONTROLLER)
    core.set_trial(Trial(1, k0, n, fb))
    FF = np.arange(3.0 * ff_n).reshape(ff_n, 3) * 0.1 - 1.0
    core.set_tau_ff(parse_feedforward(FF.ravel().tolist(), _dims(ff_k0, ff_n), "tau_ff"))
    if u_ilc:
        core.set_u_ilc(parse_u_ilc(np.full(3 * n, 7.0), _dims(k0, n)))
    rows = []
    rng = np.random.default_rng(1)
    for k in range(k0, k0 + n + 2):
        s = (k - k0) * Ts
        q_r = HOME + np.array([0.1, 0.2, -0.1]) * s
        ref = np.concatenate([q_r, [0.1, 0.2, -0.1], [0.5, -0.5, 1.0]])
        core.put_reference(k, ref)
        y = q_r - OFFSET + rng.normal(0, 1e-4, 3)
        assert core.measurement(k, y) == ANSWER
        rows.append((k, ref, y, core.tau.copy(), core.e.copy(), core.qd_hat.copy(),
                     core.v.copy(), core.u.copy()))
    return core, FF, rows


def test_core_applies_tau_ff_by_sample_index_when_it_matches(reg):
    k0, n = 200, 6
    core, FF, rows = _run(reg, k0, n, k0, n, u_ilc=True)
    assert core.seg_feedback == FEEDBACK_TORQUE_PD and core.law is core.torque_pd
    for k, ref, y, tau, e, qd_hat, v, u in rows:
        ff = FF[k - k0] if k < k0 + n else np.zeros(3)  # after the trial: held, no tau_ff
        r = ref if k < k0 + n else np.concatenate([rows[n - 1][1][:3], np.zeros(6)])
        np.testing.assert_allclose(e, r[:3] - (y + OFFSET), rtol=0, atol=1e-15)  # encoder
        np.testing.assert_allclose(tau, KP * e + KD * (r[3:6] - qd_hat) + ff, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(v, r[6:9])  # v = q̈_r (the Kalman input)
        np.testing.assert_array_equal(u, np.zeros(3))  # u_ilc is not this law's
    ev = [(lvl, t) for lvl, key, t in core.events if key == "tau_ff"]
    assert any(lvl == "info" and "applying tau_ff" in t for lvl, t in ev)


@pytest.mark.parametrize("ff_k0, ff_n", [(201, 6), (200, 5)], ids=["k0", "length"])
def test_core_mismatched_tau_ff_applies_zero_with_an_error(reg, ff_k0, ff_n):
    k0, n = 200, 6
    core, _, rows = _run(reg, k0, n, ff_k0, ff_n)
    for k, ref, y, tau, e, qd_hat, v, u in rows[:n]:
        np.testing.assert_allclose(tau, KP * e + KD * (ref[3:6] - qd_hat), rtol=0, atol=1e-9)
    errs = [t for lvl, key, t in core.events if key == "tau_ff" and lvl == "error"]
    assert errs and "does not match the trial (k0 = 200, n = 6); applying zero" in errs[0]


def test_pd_trial_ignores_tau_ff(reg):
    k0, n = 200, 4
    core, _, rows = _run(reg, k0, n, k0, n, fb=0)
    assert core.law is core.ct and core.u_active is None
    assert not [t for lvl, key, t in core.events if key == "tau_ff" and lvl == "error"]


def test_no_torque_pd_law_falls_back_with_an_error(reg):
    est = _est()
    pd = PD()
    core = ControllerCore(ComputedTorque(reg, reg.base_params(), pd, est, DESC.tau_max),
                          {0: pd}, 0, 0.3)
    core.set_homing(90, cc.DONE, OFFSET)
    core.add_schedule(100, OWNER_CONTROLLER)
    core.set_trial(Trial(1, 100, 3, FEEDBACK_TORQUE_PD))
    core.put_reference(100, np.concatenate([HOME, np.zeros(6)]))
    assert core.measurement(100, HOME - OFFSET) == ANSWER
    assert core.seg_feedback == 0
    assert any("torque_pd is not available" in t for _, key, t in core.events)


def test_parse_feedforward_names_the_quantity():
    with pytest.raises(ControllerError, match=r"^tau_ff: data\[4\] \(sample k0\+1, joint 2\)"):
        parse_feedforward([0.0] * 4 + [np.nan] + [0.0], _dims(5, 2), "tau_ff")
    with pytest.raises(ControllerError, match=r"^u_ilc: layout.dim\[0\].label"):
        parse_u_ilc([0.0] * 3, [("k", 1, 3), ("joint", 3, 1)])


# ----------------------------------------------------------------------- default gains
def test_effective_inertia_is_the_smallest_schur_complement():
    dyn = Dynamics(DESC)
    J = effective_inertia(dyn, n_grid=8)
    a = np.linspace(-np.pi, np.pi, 8, endpoint=False)
    want = np.full(3, np.inf)
    for q2 in a:
        for q3 in a:
            D = dyn.D(np.array([0.0, q2, q3]))
            for i in range(3):
                o = [j for j in range(3) if j != i]
                s = D[i, i] - D[i, o] @ np.linalg.solve(D[np.ix_(o, o)], D[o, i])
                want[i] = min(want[i], s)
    np.testing.assert_allclose(J, want, rtol=1e-10)
    kp, kd = design_gains(dyn, 5.0, 0.7)
    w = 2 * np.pi * 5.0
    np.testing.assert_allclose(kp, effective_inertia(dyn) * w * w)   # rod: no friction raise
    np.testing.assert_allclose(kd, 2 * 0.7 * effective_inertia(dyn) * w)


@pytest.mark.parametrize("load", LOAD_CASES)
def test_design_gains_hold_the_model_friction_within_the_friction_error(load):
    """K_p f_c-bound: the PD alone holds each joint's nominal Coulomb friction within
    ID_FRICTION_ERROR; where the 5 Hz gain does already (every joint but no_rod's 3) the gains
    are the bandwidth design's; the raised joint keeps the damping ratio zeta."""
    from rrr_control.torque_pd import ID_FRICTION_ERROR
    dyn = Dynamics(DESC, load=load)
    J, fc = effective_inertia(dyn), np.abs(dyn.f_c)
    kp, kd = design_gains(dyn, 5.0, 0.7)
    w5 = 2 * np.pi * 5.0
    assert np.all(fc / kp <= ID_FRICTION_ERROR * (1 + 1e-12)), fc / kp
    soft = J * w5 ** 2 < fc / ID_FRICTION_ERROR
    np.testing.assert_allclose(kp[~soft], J[~soft] * w5 ** 2)
    np.testing.assert_allclose(kp[soft], fc[soft] / ID_FRICTION_ERROR)
    np.testing.assert_allclose(kd / (2 * np.sqrt(kp * J)), 0.7)       # zeta of J s^2 + kd s + kp
    assert soft.tolist() == [False, False, load == "no_rod"]


def _spectral_radius(plant, q, kp, kd, gain=1.0, extra_delay=0):
    """The loop tau = -gain (kp y + kd qd_hat) on the plant's ZOH-discretised linearisation
    at q, the torque acting 2 + extra_delay samples later, qd_hat from the controller's
    Kalman filter (regulation: input q̈_r = 0): spectral radius of the closed loop."""
    A, B, C, _ = plant.linearize(q)
    n = A.shape[0]
    M = sl.expm(np.block([[A, B], [np.zeros((3, n + 3))]]) * Ts)
    Ad, Bd = M[:n, :n], M[:n, n:]
    d = 2 + extra_delay
    L = steady_state_gain(Ts, RES, 10.0)
    N = n + 6 + 3 * d
    Acl = np.zeros((N, N))
    ix, iq, iqd = slice(0, n), slice(n, n + 3), slice(n + 3, n + 6)
    tau_past = [slice(n + 6 + 3 * i, n + 9 + 3 * i) for i in range(d)]  # tau[k-1-i]
    Acl[ix, ix] = Ad
    Acl[ix, tau_past[d - 1]] = Bd
    Acl[tau_past[0], ix] = -gain * np.diag(kp) @ C
    Acl[tau_past[0], iqd] = -gain * np.diag(kd)
    for i in range(1, d):
        Acl[tau_past[i], tau_past[i - 1]] = np.eye(3)
    pred = np.zeros((3, N))
    pred[:, iq] = np.eye(3)
    pred[:, iqd] = Ts * np.eye(3)
    innov = C @ Acl[ix, :] - pred  # y[k+1] - q_pred
    speed = np.zeros((3, N))
    speed[:, iqd] = np.eye(3)
    Acl[iq, :] = pred + L[0] * innov
    Acl[iqd, :] = speed + L[1] * innov
    return float(np.max(np.abs(np.linalg.eigvals(Acl))))


@pytest.mark.parametrize("load", LOAD_CASES)
def test_default_gains_close_a_stable_loop_with_margin_on_the_plant(load):
    from rrr_sim.plant import Plant
    from rrr_sim.plant_config import PlantConfig
    plant = Plant(PlantConfig.from_dict({"robot": {"load": load}}), seed=0)
    kp, kd = design_gains(Dynamics(DESC, load=load))
    for q in (HOME, [0.0, 0.0, 0.0], [0.0, 1.2, -2.0], [1.0, -0.3, 0.8], [0.0, -1.57, 1.0]):
        q = np.asarray(q, dtype=float)
        assert _spectral_radius(plant, q, kp, kd) < 1.0, q
        assert _spectral_radius(plant, q, kp, kd, gain=3.0) < 1.0, q        # gain margin > 3
        assert _spectral_radius(plant, q, kp, kd, extra_delay=2) < 1.0, q   # 2 more samples
        # the check can fail: far too high gains (bandwidth 60 Hz) are unstable here
    assert _spectral_radius(plant, HOME, *design_gains(Dynamics(DESC, load=load), 60.0)) > 1.0
