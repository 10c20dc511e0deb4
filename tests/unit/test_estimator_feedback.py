"""Kalman estimator and feedback laws of rrr_control (ROS-free cores)."""
import numpy as np
import pytest

from rrr_control.estimator import EstimatorError, JointKalman, steady_state_gain
from rrr_control.feedback import PD, DiscreteSISO, FeedbackError

Ts = 1e-3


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


@pytest.mark.parametrize("delay", [0, 2])
def test_speed_estimate_with_known_delayed_input(delay):
    f = np.array([1.0, 2.0, 3.0])
    a_fn = lambda k: -(2 * np.pi * f) ** 2 * 0.1 * np.sin(2 * np.pi * f * k * Ts)  # noqa: E731
    Y, Q, QD, A = _simulate(a_fn, 4000, delay)
    kf = JointKalman(Ts, 1e-5, 5.0, delay=delay, use_input=True)
    est = np.array([kf.update(Y[k], A[k])[1].copy() for k in range(len(Y))])
    err = est[500:] - QD[500:]
    # speed amplitude is up to 1.9 rad/s; estimate within a small fraction of it
    assert np.max(np.abs(err)) < 0.01
    # the input model matters: ignoring the input gives a clearly worse estimate
    kf2 = JointKalman(Ts, 1e-5, 5.0, delay=delay, use_input=False)
    est2 = np.array([kf2.update(Y[k])[1].copy() for k in range(len(Y))])
    assert np.max(np.abs(est2[500:] - QD[500:])) > 2 * np.max(np.abs(err))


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
