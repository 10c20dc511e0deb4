"""Joint state estimation from the quantised encoder signal (docs/method.md §5.4).

Encoders report the angle only, quantised to ``resolution``; speeds must be
reconstructed. Per joint a steady-state Kalman filter runs on the double integrator

    x = [q, qd],   x[k+1] = A x[k] + B a[k] + w,   y[k] = q[k] + v,

with A = [[1, Ts], [0, 1]], B = [Ts²/2, Ts], a the joint acceleration and w the effect
of an unknown acceleration (variance ``accel_std``²). The quantisation error is modelled
as white noise of variance resolution²/12. When the computed-torque loop linearises
the arm, the acceleration acting during sample k is the command issued ``delay``
samples earlier (the two-sample delay of the control system); feeding it in as a known
input (``use_input``) removes most of the estimator's lag. Without an input (homing,
where the loop is not linearised) the acceleration is left to the process noise.
"""
from __future__ import annotations

from collections import deque

import numpy as np
from scipy.linalg import solve_discrete_are
from rrr_common.protocol import Ts


class EstimatorError(ValueError):
    """A bad estimator parameter or measurement; the message names it."""


def steady_state_gain(Ts: float, resolution: float, accel_std: float) -> np.ndarray:
    """Steady-state Kalman gain (2,) of the filtered form x̂ += L (y − C x̂_pred)."""
    A = np.array([[1.0, Ts], [0.0, 1.0]])
    G = np.array([[Ts * Ts / 2.0], [Ts]])
    C = np.array([[1.0, 0.0]])
    Qn = G @ G.T * accel_std**2
    Rn = np.array([[resolution**2 / 12.0]])
    P = solve_discrete_are(A.T, C.T, Qn, Rn)  # prior covariance
    return (P @ C.T / (C @ P @ C.T + Rn)).ravel()


class JointKalman:
    """Three independent steady-state Kalman filters, one per joint, vectorised.

    ``update(y, a)`` takes the encoder angles y (3,) of sample k and the acceleration
    command a (3,) issued at sample k (or None), returns (q̂, q̂d) at sample k.
    """

    def __init__(self, Ts: float = Ts, resolution=1e-5, accel_std=(10.0, 10.0, 10.0),
                 delay: int = 2, use_input: bool = True):
        accel_std = np.broadcast_to(np.asarray(accel_std, dtype=float), (3,))
        resolution = np.broadcast_to(np.asarray(resolution, dtype=float), (3,))
        if not Ts > 0:
            raise EstimatorError(f"Ts must be > 0, got {Ts}")
        for j in range(3):
            if not resolution[j] > 0:
                raise EstimatorError(f"resolution of joint {j + 1} must be > 0, got {resolution[j]}")
            if not accel_std[j] > 0:
                raise EstimatorError(f"accel_std of joint {j + 1} must be > 0, got {accel_std[j]}")
        if int(delay) != delay or delay < 0:
            raise EstimatorError(f"delay must be a whole number of samples >= 0, got {delay}")
        self.Ts = float(Ts)
        self.delay = int(delay)
        self.use_input = bool(use_input)
        gains = np.array([steady_state_gain(Ts, resolution[j], accel_std[j]) for j in range(3)])
        self.L_q, self.L_qd = gains[:, 0].copy(), gains[:, 1].copy()
        self.reset()

    def reset(self, q0=None, qd0=None) -> None:
        """Restart: the prior of the next sample is (q0, qd0); q0 None: its measurement."""
        self.q = None if q0 is None else np.array(q0, dtype=float)
        self.qd = np.zeros(3) if qd0 is None else np.array(qd0, dtype=float)
        self._first = True
        self._pending = deque([np.zeros(3)] * self.delay, maxlen=self.delay + 1)
        self._a_now = np.zeros(3)  # acceleration acting during the current sample
        self._pushed = True

    def update(self, y, a=None) -> tuple[np.ndarray, np.ndarray]:
        """Correct with the encoder angles y of this sample; returns (q̂, q̂d).

        ``a`` (optional) is this sample's acceleration command; when it depends on the
        estimate, call ``push(a)`` after computing it instead (once per sample).
        """
        if not self._pushed:
            self.push(None)
        self._pushed = False
        y = np.asarray(y, dtype=float)
        if self.q is None:
            self.q = y.copy()
        elif self._first:  # the reset state is the prior of this sample: correct only
            r = y - self.q
            self.q = self.q + self.L_q * r
            self.qd = self.qd + self.L_qd * r
        else:
            Ts = self.Ts
            a_k = self._a_now
            q_pred = self.q + Ts * self.qd + 0.5 * Ts * Ts * a_k
            qd_pred = self.qd + Ts * a_k
            r = y - q_pred
            self.q = q_pred + self.L_q * r
            self.qd = qd_pred + self.L_qd * r
        self._first = False
        if a is not None:
            self.push(a)
        return self.q, self.qd

    def push(self, a) -> None:
        """The acceleration command issued at this sample; it acts ``delay`` samples later."""
        if self.use_input and a is not None:
            self._pending.append(np.array(a, dtype=float))
        else:
            self._pending.append(np.zeros(3))
        self._a_now = self._pending.popleft()
        self._pushed = True
