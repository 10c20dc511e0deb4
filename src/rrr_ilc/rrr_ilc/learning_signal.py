"""The error a learning session learns from (docs/learning.md §1.2). ROS-free.

- ``joint``: the encoders' error e = q_r − q, as recorded (/e);
- ``tip``: the tip sensor's error (/sim/tip_true: the measured tip, link deflection
  included) in joint space, :func:`tip_learning_error`.
"""
from __future__ import annotations

import numpy as np

LEARN_FROM = ("joint", "tip")
"""What the law learns from: ``joint`` the encoders' error e = q_r − q (/e); ``tip`` the tip
sensor's error (/sim/tip_true: the measured tip, link deflection included) in joint space
(:func:`tip_learning_error`)."""

TIP_SIGMA_M = (0.03, 0.06)
"""[m/rad] Where the tip sensor's error is taken in joint space: J(q_r)⁻¹ times a smooth step
of J's smallest singular value σ_min, from 0 at σ_min <= 0.03 (the encoders' error alone)
to 1 at σ_min >= 0.06 (the tip's error alone). The writing task's smallest σ is
0.093-0.12 after its first 0.3 s (bench_learn's sessions): there the map is the exact
inverse; the start-up segment leaves the home posture (arm upright, σ = 0), where a tip
error says nothing about some joint motions and 1/σ would turn sensor noise and the rod's
bending into tens of mrad."""


def _smoothstep(x, lo, hi):
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def tip_learning_error(q_r: np.ndarray, e: np.ndarray, tip: np.ndarray,
                       sigma: tuple[float, float] = TIP_SIGMA_M) -> np.ndarray:
    """The tip sensor's error in joint space, (n, 3) [rad]: the encoders' e corrected by
    what the tip sensor sees beyond it,

        e_tip = e + w(σ_min) J⁻¹ (FK(q_r) − p_tip − J e),   J = J(q_r)

    with w the smooth step of :data:`TIP_SIGMA_M` (first order: p(q_r) − p(q) ≈ J (q_r −
    q)). Where J is well conditioned this is J⁻¹ (FK(q_r) − p_tip), the error of the tip,
    deflection included; near a singularity (the tip cannot show every joint motion, and
    J⁻¹ would blow the sensor's noise and the rod's bending up) the encoders' error
    stays."""
    from rrr_kinematics.kinematics import forward, jacobian
    J = jacobian(q_r)
    r = forward(q_r) - tip - np.einsum("nij,nj->ni", J, e)
    U, S, Vt = np.linalg.svd(J)
    w = _smoothstep(S[:, 2], *sigma)
    c = np.einsum("nji,nj->ni", U, r) * (w[:, None] / np.maximum(S, sigma[0]))
    return e + np.einsum("nji,nj->ni", Vt, c)       # V Σ⁻¹ Uᵀ r, weighted
