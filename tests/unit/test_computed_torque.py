"""Computed-torque controller core: exact model linearises, parameters file round trip."""
import numpy as np
import pytest

from rrr_control.computed_torque import (ComputedTorque, ModelError, load_model_params,
                                         save_model_params)
from rrr_control.estimator import JointKalman
from rrr_control.feedback import PD
from rrr_kinematics import load_description
from rrr_kinematics.dynamics import Dynamics
from rrr_kinematics.regressor import BaseRegressor

from rrr_common.protocol import Ts  # noqa: E402


@pytest.fixture(scope="module")
def reg():
    return BaseRegressor()


def _closed_loop(reg, p_model, n=1500, res=1e-5, delay=0):
    """Constant-acceleration steps of the true (pinocchio) dynamics; smooth joint reference."""
    desc = load_description()
    dyn = Dynamics(desc)
    ct = ComputedTorque(reg, p_model, PD(), JointKalman(Ts, res, 10.0, delay=delay), desc.tau_max)
    t = np.arange(n) * Ts
    w = 2 * np.pi * 0.5
    amp = np.array([0.4, 0.3, 0.5])
    q0 = np.array([0.0, -1.0, 1.2])
    Qr = q0 + amp * np.sin(w * t)[:, None]
    QDr = amp * w * np.cos(w * t)[:, None]
    QDDr = -amp * w * w * np.sin(w * t)[:, None]
    q, qd = q0.copy(), amp * w
    ct.reset(q0, qd)
    errs = []
    for k in range(n):
        y = np.round(q / res) * res
        tau = ct.step(y, np.concatenate([Qr[k], QDr[k], QDDr[k]]))
        errs.append(ct.e.copy())
        qdd = dyn.forward_dynamics(q, qd, tau)
        q = q + Ts * qd + 0.5 * Ts * Ts * qdd  # constant acceleration over the sample
        qd = qd + Ts * qdd
    return np.array(errs)


COUNT = 1e-5  # encoder resolution of _closed_loop (res) [rad]


def test_exact_model_tracks_closely(reg):
    e = np.abs(_closed_loop(reg, reg.base_params()))
    t = np.arange(len(e)) * Ts
    settled = t >= 0.2  # start transient: ~6 closed-loop time constants 1/sqrt(kp) = 32 ms
    # All joints reverse at t = 0.5 s and 1.5 s (qd_r ~ cos(pi t)). Away from them (>= 0.2 s,
    # the reversal transient has decayed to < 1 count) the exact model linearises the loop:
    # what is left is encoder quantisation, e = q_r - y holds up to 0.5 count of it directly
    # and the estimator turns it into a little tracking noise. Measured 1.3-1.7 counts over
    # 160 runs with the start moved by 0.01-0.1 count or the model parameters by 1e-6..1e-5
    # relative (each run bit-identical on the OpenBLAS kernels Haswell, Sandybridge, Nehalem,
    # Prescott and with 2 CPU hogs): bound 5 counts, 3x the worst. The whole model 1 % off
    # gives ~40 counts; any one nonzero base parameter 10 % off, 5.5-505 counts.
    away = settled & (np.minimum(np.abs(t - 0.5), np.abs(t - 1.5)) >= 0.2)
    assert e[away].max() < 5 * COUNT, e[away].max() / COUNT
    # At a reversal the model's Coulomb term f_c sign(qd_hat) has the wrong sign for the 0-4
    # samples in which the speed estimate (about +-1 count/ms of quantisation noise) and the
    # true speed differ in sign: torque kicks of up to 2 f_c whose (critically damped)
    # response peaks ~30 ms later. Which samples flip, and so whether the kicks of the three
    # joints add up or cancel, is decided by single encoder counts: the runs above gave
    # 3.2, 6.5-7.0 or 18.4 counts (one flipped count moves it between these). Bound 60
    # counts, 3.3x the worst seen; the whole model 3 % off gives > 120 counts, 10 % > 370.
    assert e[settled].max() < 60 * COUNT, e[settled].max() / COUNT


def test_wrong_model_tracks_worse(reg):
    good = np.max(np.abs(_closed_loop(reg, reg.base_params())[200:]))
    bad = np.max(np.abs(_closed_loop(reg, 0.5 * reg.base_params())[200:]))
    assert bad > 5 * good


def test_torque_equals_inverse_dynamics_at_zero_error(reg):
    desc = load_description()
    ct = ComputedTorque(reg, reg.base_params(), PD(), JointKalman(Ts, 1e-5, delay=0), desc.tau_max)
    q = np.array([0.3, -0.8, 1.0])
    ct.reset(q)
    tau = ct.step(q, np.concatenate([q, np.zeros(3), [1.0, -2.0, 3.0]]))
    np.testing.assert_allclose(tau, Dynamics(desc).inverse_dynamics(q, np.zeros(3), [1.0, -2.0, 3.0]),
                               atol=1e-9)


def test_params_file_round_trip_and_errors(reg, tmp_path):
    p = reg.base_params(load="rod_payload")
    f = tmp_path / "model.yaml"
    save_model_params(f, reg, p, note="test")
    np.testing.assert_array_equal(load_model_params(reg, f), p)
    f.write_text("base_parameters: {foo: 1}\n")
    with pytest.raises(ModelError, match="missing"):
        load_model_params(reg, f)
    with pytest.raises(ModelError, match="cannot read"):
        load_model_params(reg, tmp_path / "nope.yaml")
