"""Dynamics core and base-parameter regressor (docs/method.md §4.1, §4.2)."""
import re

import numpy as np
import pinocchio as pin
import pytest

from rrr_kinematics.description import LOAD_CASES, load_description
from rrr_kinematics.dynamics import (PARAM_NAMES, Dynamics, DynamicsError, inertial_params,
                                     physical_params)
from rrr_kinematics.regressor import BaseRegressor, sample_states

DESC = load_description()
TAU_MAX = np.array([60.0, 30.0, 15.0])


@pytest.fixture(scope="module")
def dyn():
    return {load: Dynamics(DESC, load) for load in LOAD_CASES}


@pytest.fixture(scope="module")
def reg():
    return BaseRegressor(DESC)


def states(n, seed):
    q, qd, qdd = sample_states(n, seed, qd_scale=3.0, qdd_scale=10.0)
    qd[::10, seed % 3] = 0.0  # some exact zero speeds: sign(0) = 0 in model and regressor
    return q, qd, qdd


# ---- regressor reproduces RNEA + friction ---------------------------------------------
@pytest.mark.parametrize("load", LOAD_CASES)
def test_base_regressor_reproduces_rnea_plus_friction(dyn, reg, load):
    q, qd, qdd = states(1000, 11)
    d = dyn[load]
    p = reg.base_params(DESC, load)
    tau_ref = np.array([pin.rnea(d.model, d.data, *s) for s in zip(q, qd, qdd)]) + \
        DESC.f_c * np.sign(qd) + DESC.b * qd
    tau = reg.R_stack(q, qd, qdd) @ p
    assert tau.shape == (1000, 3)
    assert np.max(np.abs(tau - tau_ref)) < 1e-9
    flat = reg.R_stack(q, qd, qdd, flat=True)
    assert np.max(np.abs(flat @ p - tau_ref.ravel())) < 1e-9
    assert np.allclose(reg.torque(q[3], qd[3], qdd[3], p), tau_ref[3], atol=1e-9)


def test_regressor_uses_overridden_friction(reg):
    d = Dynamics(DESC, "rod", f_c=[2.0, 1.0, 0.5], b=[0.1, 0.2, 0.3])
    q, qd, qdd = states(50, 3)
    assert np.allclose(reg.R_stack(q, qd, qdd) @ reg.base_params(d),
                       d.inverse_dynamics_batch(q, qd, qdd), atol=1e-9)


def test_full_regressor_and_parameter_order(dyn, reg):
    """Y pi = RNEA + friction; pi follows pinocchio's [m, mc, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]
    about the body frame origin, and the URDF carries the description's inertials."""
    for load, d in dyn.items():
        pi = physical_params(DESC, load)
        assert np.allclose(d.physical_params(), pi, atol=1e-12)
        for s in zip(*states(20, 4)):
            assert np.allclose(reg.Y(*s) @ pi, d.inverse_dynamics(*s), atol=1e-10)
    inertia = pin.Inertia.Random()
    assert np.allclose(inertial_params(inertia.mass, inertia.lever, inertia.inertia),
                       inertia.toDynamicParameters())
    assert PARAM_NAMES[:10] == ("m1", "mx1", "my1", "mz1", "Ixx1", "Ixy1", "Iyy1", "Ixz1", "Iyz1", "Izz1")


# ---- base parameter set ---------------------------------------------------------------
def test_m_equals_rank_of_stacked_full_regressor(reg):
    W = reg.full_stack(*states(600, 21)).reshape(-1, len(PARAM_NAMES))
    rank = np.linalg.matrix_rank(W)  # SVD, independent of the QR used to build reg
    assert reg.m == rank == 21
    Rb = reg.R_stack(*states(600, 22), flat=True)
    assert np.linalg.matrix_rank(Rb) == reg.m  # base columns independent
    assert reg.rank_gap > 1e8


def test_structure_independent_of_load_and_pivot_choice():
    ref = BaseRegressor(DESC, "rod")
    for load in LOAD_CASES:
        other = BaseRegressor(DESC, load, seed=7)
        assert other.m == ref.m
        assert np.array_equal(other.columns, ref.columns)
        assert np.allclose(other.K_b, ref.K_b, atol=1e-9)
        assert other.names == ref.names
    piv = BaseRegressor(DESC, prefer="pivot")
    assert piv.m == ref.m
    q, qd, qdd = states(200, 5)
    for load in LOAD_CASES:
        assert np.allclose(piv.R_stack(q, qd, qdd) @ piv.base_params(DESC, load),
                           ref.R_stack(q, qd, qdd) @ ref.base_params(DESC, load), atol=1e-9)


def _eval_name(name, values):
    """Evaluate 'a + 0.2 b - c' with the physical parameter values."""
    parts = re.split(r" ([+-]) ", name)
    total = values[parts[0]]
    for sign, term in zip(parts[1::2], parts[2::2]):
        coef, _, sym = term.rpartition(" ")
        c = float(coef) if coef else 1.0
        total += (c if sign == "+" else -c) * values[sym]
    return total


@pytest.mark.parametrize("load", LOAD_CASES)
def test_names_and_K_b_reproduce_base_params(reg, load):
    pi = physical_params(DESC, load)
    p = reg.base_params(DESC, load)
    assert np.allclose(reg.K_b @ pi, p, atol=1e-15)
    values = dict(zip(PARAM_NAMES, pi))
    from_names = np.array([_eval_name(n, values) for n in reg.names])
    assert np.allclose(from_names, p, rtol=1e-5, atol=1e-9)
    assert reg.names[0].startswith("Izz1 + Iyy2") and "Iyy3" in reg.names[0]
    assert "Ixx3 - Iyy3" in reg.names
    assert reg.names[-6:] == ("fc1", "fc2", "fc3", "b1", "b2", "b3")


def test_physical_params_not_identifiable_but_base_params_are(reg):
    """Different physical pi with the same K_b pi give the same torques (the null space)."""
    pi = physical_params(DESC, "rod")
    null = np.linalg.svd(reg.K_b)[2][reg.m:]  # rows spanning the null space of K_b
    pi2 = pi + 0.3 * null[0] - 0.2 * null[-1]
    for s in zip(*states(20, 8)):
        assert np.allclose(reg.Y(*s) @ pi, reg.Y(*s) @ pi2, atol=1e-10)


# ---- dynamics identities -------------------------------------------------------------
@pytest.mark.parametrize("load", LOAD_CASES)
def test_D_symmetric_positive_definite(dyn, load):
    for q in states(200, 1)[0]:
        D = dyn[load].D(q)
        assert np.array_equal(D, D.T)
        assert np.min(np.linalg.eigvalsh(D)) > 1e-4


@pytest.mark.parametrize("load", LOAD_CASES)
def test_lagrangian_form_equals_rnea(dyn, load):
    d = dyn[load]
    for q, qd, qdd in zip(*states(200, 2)):
        lhs = d.D(q) @ qdd + d.C(q, qd) @ qd + d.g(q) + d.tau_f(qd)
        tau = d.inverse_dynamics(q, qd, qdd)
        assert np.allclose(lhs, tau, atol=1e-10)
        assert np.allclose(d.c(q, qd), d.C(q, qd) @ qd, atol=1e-10)
        assert np.allclose(d.computed_torque(q, qd, qdd), tau, atol=1e-12)
    q, qd, qdd = states(30, 2)
    assert np.allclose(d.computed_torque_batch(q, qd, qdd), d.inverse_dynamics_batch(q, qd, qdd))
    assert np.allclose(d.D_batch(q) @ qdd[:, :, None] + d.C_batch(q, qd) @ qd[:, :, None],
                       (d.inverse_dynamics_batch(q, qd, qdd) - d.g_batch(q) - d.tau_f_batch(qd)
                        )[:, :, None], atol=1e-10)
    assert np.allclose(d.c_batch(q, qd), (d.C_batch(q, qd) @ qd[:, :, None])[:, :, 0], atol=1e-10)


@pytest.mark.parametrize("load", LOAD_CASES)
def test_aba_inverts_rnea(dyn, load):
    d = dyn[load]
    q, qd, qdd = states(300, 3)
    tau = d.inverse_dynamics_batch(q, qd, qdd)
    assert np.allclose(d.forward_dynamics_batch(q, qd, tau), qdd, atol=1e-8)
    assert np.allclose(d.forward_dynamics(q[0], qd[0], tau[0]), qdd[0], atol=1e-8)


@pytest.mark.parametrize("load", LOAD_CASES)
def test_Ddot_minus_2C_skew_symmetric(dyn, load):
    d = dyn[load]
    h = 1e-6
    for q, qd, _ in zip(*states(50, 4)):
        d_dot = (d.D(q + h * qd) - d.D(q - h * qd)) / (2 * h)  # dD/dt along qd
        n = d_dot - 2 * d.C(q, qd)
        assert np.max(np.abs(n + n.T)) < 1e-6 * max(1.0, np.max(np.abs(d_dot)))
        assert np.max(np.abs(n)) > 1e-6 or np.max(np.abs(qd)) < 1e-3  # not trivially zero


def test_friction_model_and_override():
    d = Dynamics(DESC, "rod")
    assert np.array_equal(d.tau_f(np.zeros(3)), np.zeros(3))  # sign(0) = 0
    assert np.allclose(d.tau_f([1.0, -2.0, 0.0]), [DESC.f_c[0] + DESC.b[0],
                                                    -DESC.f_c[1] - 2 * DESC.b[1], 0.0])
    q, qd, qdd = np.zeros(3), np.array([0.5, -0.5, 1.0]), np.zeros(3)
    d.set_friction(f_c=[0, 0, 0], b=[0, 0, 0])
    rigid = d.inverse_dynamics(q, qd, qdd)
    d.set_friction(f_c=[1, 2, 3], b=[0.1, 0.2, 0.3])
    assert np.allclose(d.inverse_dynamics(q, qd, qdd) - rigid, [1.05, -2.1, 3.3])
    assert np.allclose(Dynamics(DESC, "rod", b=[0.1, 0.2, 0.3]).b, [0.1, 0.2, 0.3])


# ---- torque budget --------------------------------------------------------------------
@pytest.mark.parametrize("load", LOAD_CASES)
def test_gravity_within_motor_limits_with_margin(dyn, load):
    d = dyn[load]
    home = DESC.home
    stretched = np.zeros(3)  # links 2 and 3 horizontal: the worst case for gravity
    assert np.allclose(d.g(home), 0.0, atol=1e-9)  # hanging down: no gravity torque
    g0 = d.g(stretched)
    assert np.all(np.abs(g0) <= 0.6 * TAU_MAX)
    assert g0[1] > 1.0 and (load == "no_rod" or g0[2] > 1.0)  # gravity actually loads the arm
    g_any = np.abs(d.g_batch(states(500, 6)[0])).max(axis=0)
    assert np.all(g_any <= np.abs(g0) + 1e-9)  # stretched is the worst pose
    assert np.array_equal(d.tau_max, TAU_MAX)


def test_more_load_more_inertia_and_gravity(dyn):
    q = np.zeros(3)
    diag = [np.diag(dyn[load].D(q)) for load in LOAD_CASES]
    grav = [dyn[load].g(q)[1] for load in LOAD_CASES]
    assert np.all(diag[0] < diag[1]) and np.all(diag[1] < diag[2])
    assert grav[0] < grav[1] < grav[2]


# ---- input errors ---------------------------------------------------------------------
def test_bad_input_names_argument(dyn, reg):
    d = dyn["rod"]
    with pytest.raises(DynamicsError, match="qd"):
        d.inverse_dynamics(np.zeros(3), np.zeros(2), np.zeros(3))
    with pytest.raises(DynamicsError, match="q"):
        d.D([0.0, 0.0])
    with pytest.raises(DynamicsError, match=r"QDD: sample 2, joint 3"):
        qdd = np.zeros((4, 3))
        qdd[2, 2] = np.nan
        d.inverse_dynamics_batch(np.zeros((4, 3)), np.zeros((4, 3)), qdd)
    with pytest.raises(DynamicsError, match="QD has 3 samples"):
        reg.R_stack(np.zeros((4, 3)), np.zeros((3, 3)), np.zeros((4, 3)))
    with pytest.raises(DynamicsError, match="f_c"):
        d.set_friction(f_c=[1.0, 2.0])
    with pytest.raises(DynamicsError, match="pi"):
        reg.base_params(np.zeros(30))
    assert issubclass(DynamicsError, ValueError)
    # lists and ints are accepted on the (slow) validation path
    assert np.allclose(d.inverse_dynamics([0, 0, 0], [0, 0, 0], [0, 0, 0]), d.g(np.zeros(3)))
