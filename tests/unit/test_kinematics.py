"""rrr_kinematics core (docs/method.md §2.3-§2.4): FK/IK/J/J̇ against pinocchio, finite differences
and numerical differentiation; branches, continuity, validation errors, the scalar solver."""
from __future__ import annotations

import math

import numpy as np
import pytest

import rrr_kinematics as rk
from rrr_kinematics import (IKSolver, InputError, Kinematics, KinematicsError, Margins,
                            NonFiniteError, SingularityError, UnreachableError, errors,
                            load_description, urdf)

from rrr_common.protocol import Ts as TS  # noqa: E402
KIN = rk.default_kinematics()
DESC = load_description()
BRANCHES = [(e, w) for e in rk.ELBOWS for w in rk.WAISTS]


def wrap(a):
    """Angle difference into [-π, π)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def branch_of(q):
    """(elbow, waist) arrays of joint angles q (N, 3): sign of sin q3 and of rho."""
    rho = DESC.a[1] * np.cos(q[:, 1]) + DESC.a[2] * np.cos(q[:, 1] + q[:, 2])
    return np.where(np.sin(q[:, 2]) >= 0, "down", "up"), np.where(rho >= 0, "front", "back")


def within_margins(q, m=Margins()):
    p = rk.forward(q)
    ok = np.ones(len(q), bool)
    for k in range(len(q)):  # the scalar reference check, independent of the vectorised mask
        ok[k] = KIN.sample_error(p[k], k, m) is None
    return ok


def circle_xz(n_turns=1.0, T=2.0, r=0.1, xc=0.0, yc=0.45, zc=0.5):
    """Tip circle in the x-z plane with a smooth phase φ(t) (zero speed at both ends)."""
    t = np.arange(0.0, T + TS / 2, TS)
    w = 2 * np.pi / T
    c = 2 * np.pi * n_turns / T
    phi = c * (t - np.sin(w * t) / w)
    phid = c * (1 - np.cos(w * t))
    phidd = c * w * np.sin(w * t)
    X = np.zeros((len(t), 9))
    X[:, 0] = xc + r * np.cos(phi)
    X[:, 1] = yc
    X[:, 2] = zc + r * np.sin(phi)
    X[:, 3] = -r * np.sin(phi) * phid
    X[:, 5] = r * np.cos(phi) * phid
    X[:, 6] = -r * np.cos(phi) * phid**2 - r * np.sin(phi) * phidd
    X[:, 8] = -r * np.sin(phi) * phid**2 + r * np.cos(phi) * phidd
    return t, X


def big_circle_about_z(turns, T, radius=0.45, z=0.5):
    """Tip circling the z axis `turns` times in T seconds (constant speed)."""
    t = np.arange(0.0, T + TS / 2, TS)
    w = 2 * np.pi * turns / T
    X = np.zeros((len(t), 9))
    X[:, 0], X[:, 1], X[:, 2] = radius * np.cos(w * t), radius * np.sin(w * t), z
    X[:, 3], X[:, 4] = -radius * w * np.sin(w * t), radius * w * np.cos(w * t)
    X[:, 6], X[:, 7] = -radius * w * w * np.cos(w * t), -radius * w * w * np.sin(w * t)
    return X


def random_q(n, seed):
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, size=(n, 3))


# ---------------------------------------------------------------------------- forward kinematics
def test_forward_reference_pose():
    """docs/method.md §2.3: q = 0 is links 2 and 3 stretched horizontally."""
    np.testing.assert_allclose(rk.forward([0.0, 0.0, 0.0]), [0.615, -0.259, 0.56], atol=1e-15)
    np.testing.assert_allclose(rk.forward(DESC.home), [0.0, -0.259, 0.56 - 0.615], atol=1e-15)


@pytest.fixture(scope="module")
def pin_model():
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromXML(urdf(DESC))
    return pin, model, model.createData(), model.getFrameId("tip")


def test_forward_matches_pinocchio(pin_model):
    pin, model, data, fid = pin_model
    q = random_q(500, 1) * 3  # beyond ±π too
    p = rk.forward(q)
    for k in range(len(q)):
        pin.framesForwardKinematics(model, data, q[k])
        np.testing.assert_allclose(p[k], data.oMf[fid].translation, rtol=0, atol=1e-12)
    # single sample: same numbers as the batch
    np.testing.assert_array_equal(rk.forward(q[3]), p[3])


def test_jacobian_matches_pinocchio(pin_model):
    pin, model, data, fid = pin_model
    q = random_q(500, 2)
    J = rk.jacobian(q)
    assert J.shape == (500, 3, 3)
    for k in range(len(q)):
        Jp = pin.computeFrameJacobian(model, data, q[k], fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        np.testing.assert_allclose(J[k], Jp, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rk.jacobian(q[7]), J[7])


def test_jacobian_matches_finite_differences():
    q = random_q(200, 3)
    J = rk.jacobian(q)
    h = 1e-6
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = h
        col = (rk.forward(q + dq) - rk.forward(q - dq)) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], col, rtol=0, atol=1e-8)


def test_jacobian_determinant():
    """det J = -a2 a3 rho sin q3 (the singularities of docs/method.md §2.4)."""
    q = random_q(200, 4)
    rho = DESC.a[1] * np.cos(q[:, 1]) + DESC.a[2] * np.cos(q[:, 1] + q[:, 2])
    np.testing.assert_allclose(np.linalg.det(rk.jacobian(q)),
                               -DESC.a[1] * DESC.a[2] * rho * np.sin(q[:, 2]), atol=1e-14)


def test_jacobian_dot_matches_finite_differences():
    rng = np.random.default_rng(5)
    q0 = random_q(200, 5)
    qd = rng.uniform(-3, 3, size=(200, 3))
    qdd = rng.uniform(-10, 10, size=(200, 3))
    h = 1e-5

    def J_at(t):  # J along a curved motion q(t) = q0 + qd t + qdd t²/2
        return rk.jacobian(q0 + qd * t + 0.5 * qdd * t * t)

    fd = (J_at(h) - J_at(-h)) / (2 * h)
    Jd = rk.jacobian_dot(q0, qd)
    assert Jd.shape == (200, 3, 3)
    np.testing.assert_allclose(Jd, fd, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(rk.jacobian_dot(q0[0], qd[0]), Jd[0])


# ---------------------------------------------------------------------------- inverse kinematics
@pytest.fixture(scope="module")
def random_poses():
    """Random q within the default margins, with their positions and branches."""
    q = random_q(60_000, 6)
    q = q[within_margins(q)]
    elbow, waist = branch_of(q)
    return q, rk.forward(q), elbow, waist


@pytest.mark.parametrize("elbow,waist", BRANCHES)
def test_inverse_of_forward_is_identity(random_poses, elbow, waist):
    q_all, p_all, e_all, w_all = random_poses
    sel = (e_all == elbow) & (w_all == waist)
    q, p = q_all[sel], p_all[sel]
    assert len(q) >= 10_000, f"only {len(q)} random poses in branch {elbow}/{waist}"
    q_ik = rk.inverse(p, elbow, waist, margins=Margins())
    # the branch's representation of q: same angles modulo 2π
    assert np.max(np.abs(wrap(q_ik - q))) < 1e-9
    assert np.max(np.abs(rk.forward(q_ik) - p)) < 1e-9
    # every branch reaches every one of these positions (with the margins)
    for e, w in BRANCHES:
        assert np.max(np.abs(rk.forward(rk.inverse(p, e, w)) - p)) < 1e-9
    # branch sign conventions
    assert np.all(q_ik[:, 2] >= 0) if elbow == "down" else np.all(q_ik[:, 2] <= 0)
    rho = DESC.a[1] * np.cos(q_ik[:, 1]) + DESC.a[2] * np.cos(q_ik[:, 1] + q_ik[:, 2])
    assert np.all(rho > 0) if waist == "front" else np.all(rho < 0)


def test_inverse_single_sample_and_q1_ref():
    q = np.array([0.4, 0.3, 1.1])
    p = rk.forward(q)
    q_ik = rk.inverse(p)
    assert q_ik.shape == (3,)
    np.testing.assert_allclose(q_ik, q, atol=1e-12)
    for ref in (10.0, -25.0, 2 * np.pi * 3 + 0.4 + 3.0):
        q_r = rk.inverse(p, q1_ref=ref)
        assert abs(q_r[0] - ref) <= np.pi
        assert abs(wrap(q_r[0] - q[0])) < 1e-12
        np.testing.assert_allclose(q_r[1:], q[1:], atol=1e-12)
    # per-sample reference array
    P = np.tile(p, (4, 1))
    refs = np.array([0.0, 7.0, -7.0, 100.0])
    q_r = rk.inverse(P, q1_ref=refs)
    assert np.all(np.abs(q_r[:, 0] - refs) <= np.pi)
    # first q in (-π, π] without a reference
    assert -np.pi < rk.inverse(rk.forward([3.0, 0.3, 1.1]))[0] <= np.pi


def test_inverse_stretched_arm_on_the_reach_sphere():
    """No margins by default: the exactly stretched (singular) pose still inverts."""
    q = np.array([0.2, 0.3, 0.0])
    np.testing.assert_allclose(rk.inverse(rk.forward(q)), q, atol=1e-7)
    with pytest.raises(SingularityError):
        rk.inverse(rk.forward(q), margins=Margins())


def test_theta1_continuous_over_several_turns():
    """A big circle about the z axis: q1 without 2π jumps, total change 2π·turns."""
    turns = 3
    X = big_circle_about_z(turns, 6.0)
    for elbow, waist in BRANCHES:
        Q = rk.tip_to_joint(X, elbow, waist)
        dq1 = np.diff(Q[:, 0])
        assert np.max(np.abs(dq1)) < 0.01
        assert abs(Q[-1, 0] - Q[0, 0] - 2 * np.pi * turns) < 1e-9
        assert np.max(np.abs(np.diff(Q[:, 1]))) < 0.01
        # the joint speed integrates to the same change
        assert abs(np.trapezoid(Q[:, 3], dx=TS) - 2 * np.pi * turns) < 1e-6
    q = rk.inverse(X[:, :3])
    assert np.max(np.abs(np.diff(q[:, 0]))) < 0.01
    # a reference picks the turn of the first sample, continuity follows
    q_r = rk.inverse(X[:, :3], q1_ref=q[0, 0] + 4 * np.pi + 1.0)
    np.testing.assert_allclose(q_r[:, 0], q[:, 0] + 4 * np.pi, atol=1e-12)


def test_theta2_continuous_through_pi():
    """Elbow down, waist front, q2 passing ±π (shoulder pointing backwards): no 2π jump."""
    n = 2001
    q = np.zeros((n, 3))
    q[:, 0] = 0.3
    q[:, 1] = np.linspace(np.pi - 0.3, np.pi + 0.3, n)
    q[:, 2] = 2.6  # rho = a2 cos q2 + a3 cos(q2 + q3) > 0 along the whole path
    assert np.all(branch_of(q)[1] == "front")
    q_ik = rk.inverse(rk.forward(q))
    np.testing.assert_allclose(q_ik[:, 1], q[:, 1], atol=1e-12)  # starts in (-π, π]
    assert np.max(np.abs(np.diff(q_ik[:, 1]))) < 1e-3
    solver = IKSolver()
    X = np.zeros((n, 9))
    X[:, :3] = rk.forward(q)
    out = np.array([solver.solve(x) for x in X])
    np.testing.assert_allclose(out[:, 1], q[:, 1], atol=1e-12)


# ---------------------------------------------------------------------------- tip -> joint
def test_tip_to_joint_speeds_and_accelerations_match_numerical_derivatives():
    t, X = circle_xz()
    for elbow, waist in BRANCHES:
        Q = rk.tip_to_joint(X, elbow, waist)
        q, qd, qdd = Q[:, :3], Q[:, 3:6], Q[:, 6:]
        np.testing.assert_allclose(rk.forward(q), X[:, :3], atol=1e-12)
        # discretisation error of the central difference (f(t+Ts) - f(t-Ts)) / 2Ts is
        # Ts²/6 |f'''|, of the second difference Ts²/12 |f''''|: bound them from the data
        # (higher derivatives of q by differentiating qdd), with a factor 2 and roundoff.
        q3d = np.gradient(qdd, TS, axis=0)
        q4d = np.gradient(q3d, TS, axis=0)
        inner = slice(2, -2)
        tol_qd = 2 * TS**2 / 6 * np.max(np.abs(q3d[inner])) + 1e-9
        tol_qdd = 2 * TS**2 / 6 * np.max(np.abs(q4d[inner])) + 1e-9
        tol_d2q = 2 * TS**2 / 12 * np.max(np.abs(q4d[inner])) + 1e-8
        assert tol_qd < 1e-4 and tol_qdd < 1e-3  # the test stays sharp
        assert np.max(np.abs(np.gradient(q, TS, axis=0) - qd)[inner]) < tol_qd
        assert np.max(np.abs(np.gradient(qd, TS, axis=0) - qdd)[inner]) < tol_qdd
        d2q = (q[2:] - 2 * q[1:-1] + q[:-2]) / TS**2
        assert np.max(np.abs(d2q - qdd[1:-1])[1:-1]) < tol_d2q
        # and the forward maps: pd = J qd, pdd = J qdd + J̇ qd
        J, Jd = rk.jacobian(q), rk.jacobian_dot(q, qd)
        np.testing.assert_allclose(np.einsum("nij,nj->ni", J, qd), X[:, 3:6], atol=1e-12)
        np.testing.assert_allclose(np.einsum("nij,nj->ni", J, qdd) + np.einsum("nij,nj->ni", Jd, qd),
                                   X[:, 6:], atol=1e-11)


def test_tip_to_joint_random_states_round_trip():
    """Random joint states: [p, J qd, J qdd + J̇ qd] maps back to [q, qd, qdd]."""
    rng = np.random.default_rng(7)
    q = random_q(20_000, 8)
    q = q[within_margins(q)]
    qd = rng.uniform(-5, 5, q.shape)
    qdd = rng.uniform(-50, 50, q.shape)
    J, Jd = rk.jacobian(q), rk.jacobian_dot(q, qd)
    X = np.hstack([rk.forward(q), np.einsum("nij,nj->ni", J, qd),
                   np.einsum("nij,nj->ni", J, qdd) + np.einsum("nij,nj->ni", Jd, qd)])
    elbow, waist = branch_of(q)
    for e, w in BRANCHES:
        sel = (elbow == e) & (waist == w)
        Q = rk.tip_to_joint(X[sel], e, w, q1_ref=q[sel, 0])
        np.testing.assert_allclose(Q[:, 0], q[sel, 0], atol=1e-12)
        assert np.max(np.abs(wrap(Q[:, 1:3] - q[sel, 1:3]))) < 1e-12
        # |J⁻¹| grows like 1/(rho sin q3) (up to ~1e3 at the margins) times |qd| ≤ 5, |qdd| ≤ 50
        np.testing.assert_allclose(Q[:, 3:6], qd[sel], rtol=0, atol=1e-10)
        np.testing.assert_allclose(Q[:, 6:], qdd[sel], rtol=0, atol=1e-8)


def test_blocks_do_not_change_the_numbers(monkeypatch):
    """The vectorised path works in blocks of _BLOCK samples: the turn counts carry over and
    the results are bit-identical to other block sizes."""
    _, Xc = circle_xz(n_turns=2.0, T=3.0)
    X = np.vstack([big_circle_about_z(3, 3.0), Xc])
    refs = (None, -9.0, np.linspace(0, 40, len(X)))
    want = {i: rk.tip_to_joint(X, "up", "back", q1_ref=r) for i, r in enumerate(refs)}
    want_q = rk.inverse(X[:, :3], "down", "back")
    for block in (1, 7, 1000):
        monkeypatch.setattr(rk.kinematics, "_BLOCK", block)
        for i, r in enumerate(refs):
            np.testing.assert_array_equal(rk.tip_to_joint(X, "up", "back", q1_ref=r), want[i])
        np.testing.assert_array_equal(rk.inverse(X[:, :3], "down", "back"), want_q)
    assert abs(want[0][len(big_circle_about_z(3, 3.0)) - 1, 0] - want[0][0, 0] - 6 * np.pi) < 1e-9


def test_error_index_in_a_later_block():
    X = np.tile(circle_xz(T=1.0)[1], (25, 1))  # 25025 samples, 4 blocks
    k = 3 * rk.kinematics._BLOCK + 37
    X[k, :3] = [0.1, 0.1, 0.5]
    X[k + 5, 4] = np.nan
    with pytest.raises(UnreachableError) as info:
        rk.tip_to_joint(X)
    assert info.value.sample == k and str(info.value).startswith(f"sample {k}: ")
    X[k, :3] = X[k - 1, :3]
    with pytest.raises(NonFiniteError) as info:
        rk.tip_to_joint(X)
    assert info.value.sample == k + 5 and "pd = (" in str(info.value)


def test_tip_to_joint_single_sample():
    _, X = circle_xz()
    Q = rk.tip_to_joint(X)
    q9 = rk.tip_to_joint(X[500])
    assert q9.shape == (9,)
    np.testing.assert_allclose(q9[3:], Q[500, 3:], atol=1e-12)
    assert rk.tip_to_joint(np.zeros((0, 9))).shape == (0, 9)


def test_other_description_is_used():
    """Kinematics(desc) takes the geometry from the description it is given."""
    import dataclasses
    d = dataclasses.replace(DESC, a=np.array([0.0, 0.3, 0.5]), d=np.array([0.4, 0.1, 0.05]))
    kin = Kinematics(d)
    np.testing.assert_allclose(kin.forward([0.0, 0.0, 0.0]), [0.8, -0.15, 0.4], atol=1e-15)
    q = np.array([0.2, 0.5, 0.9])
    np.testing.assert_allclose(kin.inverse(kin.forward(q)), q, atol=1e-12)
    bad = dataclasses.replace(DESC, alpha=np.array([0.0, 0.0, 0.0]))
    with pytest.raises(rk.DescriptionError, match="alpha"):
        Kinematics(bad)


# ---------------------------------------------------------------------------- errors
def bad_trajectory(bad_x, k=37, cols=slice(0, 3)):
    _, X = circle_xz(T=0.1)
    X[k, cols] = bad_x
    return X


def q_to_p(q):
    return rk.forward(np.asarray(q, float))


CASES = [
    ("beyond reach", [0.0, 1.0, 0.56], slice(0, 3), UnreachableError, errors.BEYOND_REACH),
    ("inner sphere", [0.1, -0.259, 0.66], slice(0, 3), UnreachableError, errors.INSIDE_REACH),
    ("inside cylinder", [0.1, 0.1, 0.5], slice(0, 3), UnreachableError, errors.INSIDE_CYLINDER),
    ("singular sin q3", q_to_p([0.3, 0.2, 0.01]), slice(0, 3), SingularityError,
     errors.ELBOW_SINGULAR),
    ("singular rho", [0.01, -0.259, 0.86], slice(0, 3), SingularityError, errors.AXIS_SINGULAR),
    ("NaN position", [np.nan, 0.45, 0.5], slice(0, 3), NonFiniteError, errors.NON_FINITE),
    ("NaN speed", [0.0, np.nan, 0.0], slice(3, 6), NonFiniteError, errors.NON_FINITE),
    ("Inf acceleration", [0.0, 0.0, np.inf], slice(6, 9), NonFiniteError, errors.NON_FINITE),
]


@pytest.mark.parametrize("name,bad,cols,exc,condition", CASES, ids=[c[0] for c in CASES])
def test_errors_name_the_first_bad_sample(name, bad, cols, exc, condition):
    X = bad_trajectory(bad, 37, cols)
    rk.tip_to_joint(np.delete(X, 37, axis=0))  # the rest is valid
    X[60, :3] = [np.nan, 0, 0]  # a later, different fault must not mask the first
    with pytest.raises(exc) as info:
        rk.tip_to_joint(X)
    err = info.value
    assert isinstance(err, KinematicsError) and isinstance(err, ValueError)
    assert err.sample == 37
    assert err.condition == condition
    assert str(err).startswith("sample 37: tip position (")
    np.testing.assert_array_equal(err.position, X[37, :3])
    # single sample: no index
    with pytest.raises(exc) as info:
        rk.tip_to_joint(X[37])
    assert info.value.sample is None and info.value.condition == condition
    # the scalar solver raises the same error, with the caller's sample index
    solver = IKSolver()
    for k in range(37):
        solver.solve(X[k], k)
    with pytest.raises(exc) as info:
        solver.solve(X[37], 37)
    assert info.value.sample == 37 and str(info.value) == str(err)
    if cols == slice(0, 3):  # positions also through inverse() with the margins
        with pytest.raises(exc) as info:
            rk.inverse(X[:, :3], margins=Margins())
        assert info.value.sample == 37


def test_error_message_names_the_numbers():
    with pytest.raises(UnreachableError) as info:
        rk.tip_to_joint(bad_trajectory([0.1, 0.2, 0.3], 12))
    msg = str(info.value)
    assert msg == ("sample 12: tip position (0.1, 0.2, 0.3) is inside the r_min=0.259 m cylinder "
                   "(x²+y²=0.05 < o²=0.06708)")


def test_inverse_without_margins_rejects_only_unreachable():
    p_sing = q_to_p([0.3, 0.2, 0.01])
    rk.inverse(p_sing)  # fine: a real solution exists
    with pytest.raises(UnreachableError):
        rk.inverse([0.1, 0.1, 0.5])
    with pytest.raises(UnreachableError):
        rk.inverse([0.0, 1.0, 0.56])
    with pytest.raises(NonFiniteError):
        rk.inverse([0.0, 0.45, np.inf])


def test_margins_are_configurable():
    p = q_to_p([0.3, 0.2, 0.2])  # |sin q3| ≈ 0.199
    X = np.concatenate([p, np.zeros(6)])
    rk.tip_to_joint(X)
    with pytest.raises(SingularityError, match="sin q3"):
        rk.tip_to_joint(X, margins=Margins(min_sin_q3=0.25))
    rk.tip_to_joint(X, margins={"min_sin_q3": 0.1})
    with pytest.raises(InputError):
        rk.tip_to_joint(X, margins=Margins(min_sin_q3=0.0))  # J⁻¹ needs a margin
    for bad in ({"min_sin_q3": -0.1}, {"min_rho": np.nan}, {"min_sin_q3": 1.0}, {"reach": "x"},
                {"nope": 1.0}):
        with pytest.raises(InputError):
            rk.tip_to_joint(X, margins=bad)
    # reach margin: a pose 3 mm inside the outer sphere
    r = DESC.a[1] + DESC.a[2] - 0.003
    p_far = np.array([math.sqrt(r**2 + DESC.d[1:].sum() ** 2), 0.0, DESC.d[0]])
    X_far = np.concatenate([p_far, np.zeros(6)])
    rk.tip_to_joint(X_far)  # default: no reach margin (min_sin_q3 guards the sphere)
    rk.tip_to_joint(X_far, margins=Margins(reach=0.001))
    with pytest.raises(UnreachableError) as info:
        rk.tip_to_joint(X_far, margins=Margins(reach=0.005))
    assert info.value.condition == errors.BEYOND_REACH
    assert "a2+a3−reach margin = 0.61 m" in str(info.value)
    # and the inner sphere
    r = DESC.a[2] - DESC.a[1] + 0.003
    p_near = np.array([math.sqrt(r**2 + DESC.d[1:].sum() ** 2), 0.0, DESC.d[0]])
    X_near = np.concatenate([p_near, np.zeros(6)])
    rk.tip_to_joint(X_near)
    with pytest.raises(UnreachableError) as info:
        rk.tip_to_joint(X_near, margins=Margins(reach=0.005))
    assert info.value.condition == errors.INSIDE_REACH


@pytest.mark.parametrize("call", [
    lambda: rk.tip_to_joint(np.zeros((5, 8))),
    lambda: rk.tip_to_joint(np.zeros((5, 9, 1))),
    lambda: rk.tip_to_joint(np.zeros(3)),
    lambda: rk.tip_to_joint("abc"),
    lambda: rk.inverse(np.zeros((4, 2))),
    lambda: rk.inverse(np.zeros((2, 3, 3))),
    lambda: rk.forward(np.zeros(4)),
    lambda: rk.jacobian(np.zeros((3, 4))),
    lambda: rk.jacobian_dot(np.zeros((2, 3)), np.zeros((3, 3))),
    lambda: rk.inverse([0.0, 0.45, 0.5], elbow="sideways"),
    lambda: rk.inverse([0.0, 0.45, 0.5], waist="left"),
    lambda: rk.inverse(np.tile([0.0, 0.45, 0.5], (4, 1)), q1_ref=np.zeros(3)),
    lambda: rk.inverse([0.0, 0.45, 0.5], q1_ref=np.nan),
    lambda: IKSolver().solve(np.zeros(8)),
    lambda: IKSolver(elbow="middle"),
    lambda: IKSolver().solve(["a"] * 9),
    lambda: IKSolver(q1_ref="x"),
], ids=["X8", "X9x1", "X3", "Xstr", "p2", "p3x3", "q4", "J34", "Jd_mismatch", "elbow", "waist",
        "q1_ref_len", "q1_ref_nan", "solver8", "solver_elbow", "solver_str", "solver_ref"])
def test_bad_calls_raise_a_clear_value_error(call):
    with pytest.raises(InputError) as info:
        call()
    assert isinstance(info.value, ValueError)
    assert info.value.condition == errors.BAD_INPUT
    assert len(str(info.value)) > 15


# ---------------------------------------------------------------------------- scalar solver
@pytest.mark.parametrize("elbow,waist", BRANCHES)
def test_iksolver_equals_tip_to_joint(elbow, waist):
    t, X = circle_xz(n_turns=2.0, T=3.0)
    # then a circle on the other side and the big circle about z (q1 over several turns):
    # more samples than one vectorised block
    _, Xc = circle_xz(n_turns=1.0, T=2.0, r=0.1, yc=-0.45)
    X = np.vstack([X, Xc, big_circle_about_z(2, 12.0)])
    assert len(X) > 2 * rk.kinematics._BLOCK
    for ref in (None, 7.0):
        Q = rk.tip_to_joint(X, elbow, waist, q1_ref=ref)
        solver = IKSolver(elbow, waist, q1_ref=ref)
        S = np.array([solver.solve(x) for x in X])
        np.testing.assert_allclose(S, Q, rtol=0, atol=1e-12)
        assert solver.q1 == pytest.approx(Q[-1, 0], abs=1e-12)
        # list input, reset
        solver.reset(ref)
        np.testing.assert_allclose(solver.solve(list(X[0])), Q[0], rtol=0, atol=1e-12)


def test_iksolver_continuity_over_turns():
    turns = 2
    n = 4001
    phi = np.linspace(0, 2 * np.pi * turns, n)
    X = np.zeros((n, 9))
    X[:, 0], X[:, 1], X[:, 2] = 0.45 * np.cos(phi), 0.45 * np.sin(phi), 0.5
    solver = IKSolver(q1_ref=-20.0)
    q1 = np.array([solver.solve(x)[0] for x in X])
    assert abs(q1[0] + 20.0) <= np.pi
    assert np.max(np.abs(np.diff(q1))) < 0.01
    assert abs(q1[-1] - q1[0] - 2 * np.pi * turns) < 1e-9


def test_iksolver_rejected_sample_keeps_state():
    _, X = circle_xz(T=0.1)
    solver = IKSolver()
    first = solver.solve(X[0])
    with pytest.raises(UnreachableError):
        solver.solve([0.1, 0.1, 0.5, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(solver.solve(X[1]), rk.tip_to_joint(X[:2])[1], atol=1e-12)
    assert first.shape == (9,)
