"""The tip sensor's error in joint space (rrr_ilc.learning_signal.tip_learning_error) against
independent computations: the forward kinematics of a known joint error, and the
closed-form singular directions of the home posture."""
from __future__ import annotations

import numpy as np

from rrr_ilc.learning_signal import TIP_SIGMA_M, tip_learning_error
from rrr_kinematics.kinematics import forward, jacobian


def test_recovers_the_joint_error_from_the_tip_where_the_jacobian_is_regular():
    rng = np.random.default_rng(1)
    q_r = np.column_stack([rng.uniform(-3, 3, 200), rng.uniform(-1.4, -0.6, 200),
                           rng.uniform(0.7, 1.6, 200)])
    assert np.linalg.svd(jacobian(q_r), compute_uv=False)[:, 2].min() > TIP_SIGMA_M[1]
    dq = 2e-4 * rng.standard_normal(q_r.shape)            # where the joints really are
    tip = forward(q_r - dq)
    e_enc = dq + 1e-4 * rng.standard_normal(q_r.shape)    # what the encoders say: other
    got = tip_learning_error(q_r, e_enc, tip)
    # first order: the error left is second order in |dq| (|d²p/dq²| <= 1 m/rad²)
    assert np.abs(got - dq).max() < 2 * (4e-4) ** 2 / 1e-1


def test_keeps_the_encoders_error_along_what_the_tip_cannot_show():
    q_home = np.array([[0.0, -np.pi / 2, 0.0]])           # upright: J has rank 2
    J = jacobian(q_home)[0]
    U, S, Vt = np.linalg.svd(J)
    assert S[2] < 1e-9
    e = np.array([[1e-3, -2e-3, 5e-4]])
    # a tip sensor reading bent 1 mm along the lost direction's image cannot reach it:
    bend = 1e-3 * U[:, 2]
    tip = forward(q_home - e) + bend
    got = tip_learning_error(q_home, e, tip)[0]
    assert np.all(np.isfinite(got))
    # at a singularity the encoders' error stays, in every direction
    np.testing.assert_allclose(got, e[0], atol=1e-12)


def test_blends_smoothly_between_encoders_and_tip():
    """Along a path into the singular home posture the map moves from the tip's error to
    the encoders' without a jump: every step is small."""
    lam = np.linspace(0.0, 1.0, 400)[:, None]
    q_r = np.array([0.2, -1.1, 1.2]) * (1 - lam) + np.array([0.0, -np.pi / 2, 0.0]) * lam
    dq = np.full(q_r.shape, 1e-4)
    got = tip_learning_error(q_r, np.zeros_like(q_r), forward(q_r - dq))
    assert np.all(np.isfinite(got))
    assert np.abs(np.diff(got, axis=0)).max() < 2e-5
    np.testing.assert_allclose(got[0], dq[0], atol=1e-7)      # regular: the tip error
    np.testing.assert_allclose(got[-1], 0.0, atol=1e-12)      # singular: the encoders' e
