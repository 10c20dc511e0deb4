"""The identification trials' control law: torque-level PD plus a torque feedforward
(docs/method.md §5.5), no model and no computed torque:

    τ = K_p e + K_d ė + τ_ff[k − k0],   e = q_r − q (encoder),   ė = q̇_r − q̂̇ (Kalman)

per joint, saturated at tau_max. The batch-adaptive identification (rrr-identify) sends τ_ff
= R(q_r, q̇_r, q̈_r) p_k for a whole trial on /tau_ff and updates p from the recorded e, ė,
so e and ė are exactly what the controller publishes and records: e is /e (the encoder
angle, calibrated by homing's offset), ė uses the Kalman speed (/controller/state qd_hat).

Kalman input: there is no outer-loop acceleration v in this law; the estimator's known
input is the reference acceleration q̈_r (the loop tracks it: the arm's acceleration is
q̈_r up to the tracking error's), pushed like v with the loop's delay (its two samples
shift a smooth reference's acceleration by ~2 ms, well inside the filter's accel_std).
``v`` after a step is that q̈_r, which /controller/state carries in its v fields.
"""
from __future__ import annotations

import numpy as np

from .estimator import JointKalman


class TorquePDError(ValueError):
    """A bad gain or limit of the torque-level PD; the message names it and the joint."""


class TorquePD:
    """Per-sample torque-level PD with feedforward (module docstring).

    ``step(y, ref, tau_ff)``: y calibrated encoder angles (3,), ref = [q_r, qd_r, qdd_r]
    (9,), tau_ff (3,) [N·m] or None → τ (3,) saturated at tau_max. After a step ``e``
    (q_r − y), ``ed`` (qd_r − qd_hat), ``q_hat``, ``qd_hat``, ``v`` (= qdd_r, the Kalman
    input), ``tau_raw`` (before saturation) and ``saturated`` describe the sample.
    """

    def __init__(self, kp, kd, estimator: JointKalman, tau_max):
        self.kp = np.broadcast_to(np.asarray(kp, dtype=float), (3,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=float), (3,)).copy()
        for name, g in (("id_kp", self.kp), ("id_kd", self.kd)):
            for j in range(3):
                if not (np.isfinite(g[j]) and g[j] >= 0):
                    raise TorquePDError(f"{name} of joint {j + 1} must be finite and >= 0, "
                                        f"got {g[j]}")
        self.est = estimator
        self.tau_max = np.broadcast_to(np.asarray(tau_max, dtype=float), (3,)).copy()
        if not np.all(self.tau_max > 0):
            raise TorquePDError(f"tau_max must be > 0 per joint, got {self.tau_max}")
        self.e = np.zeros(3)
        self.ed = np.zeros(3)
        self.v = np.zeros(3)
        self.q_hat = np.zeros(3)
        self.qd_hat = np.zeros(3)
        self.tau_raw = np.zeros(3)
        self.saturated = False

    def reset(self, q0=None, qd0=None) -> None:
        self.est.reset(q0, qd0)

    def step(self, y, ref, tau_ff=None) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        q, qd = self.est.update(y)
        q_r, qd_r, qdd_r = ref[0:3], ref[3:6], ref[6:9]
        e = q_r - y
        ed = qd_r - qd
        tau = self.kp * e + self.kd * ed
        if tau_ff is not None:
            tau = tau + tau_ff
        self.est.push(qdd_r)
        self.saturated = bool(np.any(np.abs(tau) > self.tau_max))
        self.tau_raw = tau
        self.e, self.ed = e, ed
        self.v = np.array(qdd_r, dtype=float)
        self.q_hat, self.qd_hat = q, qd
        return np.clip(tau, -self.tau_max, self.tau_max) if self.saturated else tau


ID_BANDWIDTH = 5.0
"""Default closed-loop bandwidth of the torque_pd gains per joint [Hz] (:func:`design_gains`)."""
ID_DAMPING = 0.7
"""Default damping ratio of the torque_pd gains (:func:`design_gains`)."""


def effective_inertia(dynamics, n_grid: int = 13) -> np.ndarray:
    """Smallest inertia each joint sees over its posture range [kg·m²] (3,): min over a
    grid of (q2, q3) in [-π, π)² (the arm's joints are unlimited; q1 does not change D) of
    1 / (D⁻¹)_ii, the inertia of joint i with the other joints free (a decentralised PD
    meets it when the others yield). The smallest inertia gives the highest crossover, so
    the delay margin is set there."""
    a = np.linspace(-np.pi, np.pi, n_grid, endpoint=False)
    J = np.full(3, np.inf)
    for q2 in a:
        for q3 in a:
            Dinv = np.linalg.inv(dynamics.D(np.array([0.0, q2, q3])))
            J = np.minimum(J, 1.0 / np.diag(Dinv))
    return J


ID_FRICTION_ERROR = 0.02
"""[rad] The torque_pd gains hold the model's Coulomb friction f_c with at most this error
(:func:`design_gains`): a joint whose bandwidth gain is softer than f_c / ID_FRICTION_ERROR
gets a higher bandwidth. Otherwise the first trials (p_0 = 0: no friction feedforward) stick
for tenths of a radian and the saturating s(e) of the update learns slowly (no_rod's bare
joint-3 rotor: 1.17 N·m/rad against f_c = 0.3 N·m gave 0.43, 0.40, 0.27 rad RMS error over
its first three trials)."""


def design_gains(dynamics, bandwidth_hz: float = ID_BANDWIDTH, damping: float = ID_DAMPING,
                 friction_error: float = ID_FRICTION_ERROR):
    """torque_pd gains (kp [N·m/rad], kd [N·m·s/rad]) per joint for a load's model
    ``dynamics`` (robot.yaml's nominal inertials and friction: a user tunes from the CAD
    values, not from the estimate being identified): K_p,i = J_i ω_i², K_d,i = 2 ζ J_i ω_i,
    J_i = :func:`effective_inertia`, ω_i = max(2π·bandwidth, sqrt(f_c,i / (friction_error
    J_i))) (:data:`ID_FRICTION_ERROR`: only no_rod's joint 3 is raised, to 17.9 Hz). At the
    defaults (5 Hz, ζ 0.7) the loop closed on the plant's linearisation (base-torsion mode,
    two-sample delay, Kalman speed) is stable at every checked posture of every load with a
    gain margin >= 3 and a delay margin >= 2 extra samples (docs/method.md §5.5; the worst
    posture is home, hanging)."""
    if not (np.isfinite(bandwidth_hz) and bandwidth_hz > 0):
        raise TorquePDError(f"id_bandwidth must be > 0 Hz, got {bandwidth_hz}")
    if not (np.isfinite(damping) and damping > 0):
        raise TorquePDError(f"id_damping must be > 0, got {damping}")
    J = effective_inertia(dynamics)
    w = np.maximum(2.0 * np.pi * bandwidth_hz,
                   np.sqrt(np.abs(np.asarray(dynamics.f_c, dtype=float)) / (friction_error * J)))
    return J * w * w, 2.0 * damping * J * w


def resolve_gains(id_kp, id_kd, dynamics, bandwidth_hz: float = ID_BANDWIDTH,
                  damping: float = ID_DAMPING):
    """The torque_pd gains controller_node runs with: ``id_kp`` / ``id_kd`` as given (3
    values each), or, if either is empty, :func:`design_gains` of ``dynamics`` (the load's
    nominal model). One rule for the node and for rrr-identify, which must know the gains
    the trials ran with."""
    if len(id_kp) and len(id_kd):
        return np.asarray(id_kp, dtype=float), np.asarray(id_kd, dtype=float)
    return design_gains(dynamics, bandwidth_hz, damping)
