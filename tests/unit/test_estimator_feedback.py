"""Kalman estimator and feedback laws of rrr_control (ROS-free cores)."""
import numpy as np
import pytest

from rrr_control.estimator import EstimatorError, JointKalman, steady_state_gain
from rrr_control.feedback import PD, DiscreteSISO, FeedbackError

from rrr_common.protocol import Ts  # noqa: E402


def _simulate(a_fn, n, delay, res=1e-5, seed=0):
    """Double integrators driven by a(k) applied `delay` samples late; quantised output."""
    q = np.zeros(3)
    qd = np.zeros(3)
    cmds = [np.zeros(3)] * delay
    Y, Q, QD, A = [], [], [], []
    for k in range(n):
        y = np.round(q / res) * res
        Y.append(y)
        Q.append(q.copy())
        QD.append(qd.copy())
        a = a_fn(k)
        A.append(a)
        cmds.append(a)
        a_act = cmds.pop(0)
        q = q + Ts * qd + 0.5 * Ts * Ts * a_act
        qd = qd + Ts * a_act
    return np.array(Y), np.array(Q), np.array(QD), np.array(A)


def test_gain_is_stable_observer():
    L = steady_state_gain(Ts, 1e-5, 50.0)
    A = np.array([[1, Ts], [0, 1]])
    C = np.array([[1.0, 0.0]])
    # filtered form: error dynamics (I - L C) A must be stable
    eig = np.linalg.eigvals((np.eye(2) - np.outer(L, C)) @ A)
    assert np.all(np.abs(eig) < 1)


def _quantisation_error_response(accel_std, res=1e-5, n=4000):
    """Speed-error response of the estimator's model to its measurement error, derived here
    independently of rrr_control.estimator: the steady-state Kalman gain L of the double
    integrator (process noise G accel_std, G = [Ts²/2, Ts]; measurement noise res²/12) by
    iterating the Riccati recursion, and F = (I - L C) A. With the input known exactly, the
    posterior error obeys e[k] = F e[k-1] + L v[k], v[k] = y[k] - q[k] the quantisation
    error. Returns (F, L, l1): l1 = sum_j |(F^j L)_qd|, so |qd error| <= res/2 * l1."""
    A = np.array([[1.0, Ts], [0.0, 1.0]])
    G = np.array([Ts * Ts / 2, Ts])
    Qn, R = np.outer(G, G) * accel_std**2, res**2 / 12
    P = np.diag([res**2, 1.0])  # prior covariance; converges within a few hundred steps
    for _ in range(2000):
        K = P[:, 0] / (P[0, 0] + R)
        P = A @ (P - np.outer(K, P[0])) @ A.T + Qn
    L = P[:, 0] / (P[0, 0] + R)
    F = (np.eye(2) - np.outer(L, [1.0, 0.0])) @ A
    h, l1 = L.copy(), 0.0
    for _ in range(n):
        l1 += abs(h[1])
        h = F @ h
    return F, L, l1


@pytest.mark.parametrize("delay", [0, 2])
def test_speed_estimate_with_known_delayed_input(delay):
    res = 1e-5
    f = np.array([1.0, 2.0, 3.0])
    a_fn = lambda k: -(2 * np.pi * f) ** 2 * 0.1 * np.sin(2 * np.pi * f * k * Ts)  # noqa: E731
    Y, Q, QD, A = _simulate(a_fn, 4000, delay, res)
    kf = JointKalman(Ts, res, 5.0, delay=delay, use_input=True)
    est = np.array([kf.update(Y[k], A[k])[1].copy() for k in range(len(Y))])
    err = est - QD
    F, L, l1 = _quantisation_error_response(5.0, res)
    # With the delayed input known exactly, the quantisation error v = Y - Q is the only
    # error source, and the estimate's error is its response through e = F e + L v (start:
    # q_hat = y, qd_hat = qd = 0). Any wrong delay, input or gain shows: 1 sample of delay
    # off gives 5e-4, the input 1 % off 2.4e-4, accel_std 2 % off 1.2e-4 rad/s. What is left
    # is round-off: 1.2e-12 on the OpenBLAS kernels Haswell, Sandybridge, Nehalem, Prescott
    # (the gain derived here agrees with solve_discrete_are's to 3e-11 relative). Tolerance
    # 1e-8 rad/s: 1e4x that, and 1e4x below the smallest of those regressions.
    v = Y - Q
    e = np.stack([v[0], np.zeros(3)])
    pred = [e[1]]
    for k in range(1, len(Y)):
        e = F @ e + np.outer(L, v[k])
        pred.append(e[1])
    np.testing.assert_allclose(err, np.array(pred), rtol=0, atol=1e-8)
    # hence the closed-form bound for any quantisation pattern (|v| <= res/2): 7.4e-3 rad/s,
    # 0.4 % of the speed amplitude of up to 1.9 rad/s (measured 6.4e-3..6.9e-3 over start
    # offsets within one count; the bound does not depend on which counts flip)
    bound = res / 2 * l1
    assert np.max(np.abs(err[500:])) <= bound * (1 + 1e-6)
    # the input model matters: ignoring the input leaves a lag error that quantisation alone
    # cannot produce (measured 2.9e-2..3.0e-2 rad/s, 3.9-4.1x the bound)
    kf2 = JointKalman(Ts, res, 5.0, delay=delay, use_input=False)
    est2 = np.array([kf2.update(Y[k])[1].copy() for k in range(len(Y))])
    assert np.max(np.abs(est2[500:] - QD[500:])) > 2 * bound


def test_position_estimate_within_quantisation():
    a_fn = lambda k: np.array([5.0, -3.0, 1.0]) * np.cos(0.002 * k)  # noqa: E731
    Y, Q, QD, A = _simulate(a_fn, 3000, 2)
    kf = JointKalman(Ts, 1e-5, 50.0, delay=2)
    est = np.array([kf.update(Y[k], A[k])[0].copy() for k in range(len(Y))])
    assert np.max(np.abs(est[200:] - Q[200:])) < 2e-5


def test_estimator_rejects_bad_parameters():
    with pytest.raises(EstimatorError, match="resolution of joint 2"):
        JointKalman(Ts, [1e-5, 0.0, 1e-5])
    with pytest.raises(EstimatorError, match="delay"):
        JointKalman(Ts, 1e-5, delay=1.5)
    with pytest.raises(EstimatorError, match="accel_std of joint 3"):
        JointKalman(Ts, 1e-5, accel_std=[1, 1, -1])


def test_pd_law_and_validation():
    pd = PD(kp=[1000, 500, 100], kd=[60, 40, 20])
    w = pd.step(np.array([1e-3, -2e-3, 0.0]), np.array([0.0, 0.1, -1.0]))
    np.testing.assert_allclose(w, [1.0, -1.0 + 4.0, -20.0])
    with pytest.raises(FeedbackError, match="kd of joint 2"):
        PD(kd=[1, np.nan, 1])


def test_discrete_siso_matches_difference_equation():
    # w[k] = 0.5 w[k-1] + e[k] as a state-space: x+ = 0.5 x + 0.5 e, w = x + e
    ss = ([[0.5]], [0.5], [1.0], 1.0)
    c = DiscreteSISO([ss, ss, ([[0.0]], [0.0], [0.0], 2.0)])
    e = np.random.default_rng(1).normal(size=(50, 3))
    w_prev = 0.0
    for k in range(50):
        w = c.step(e[k])
        w_ref = 0.5 * w_prev + e[k, 0]
        assert w[0] == pytest.approx(w_ref)
        assert w[2] == pytest.approx(2 * e[k, 2])
        w_prev = w[0]
    with pytest.raises(FeedbackError, match="joint 3"):
        DiscreteSISO([ss, ss, ([[np.inf]], [0.0], [0.0], 0.0)])
