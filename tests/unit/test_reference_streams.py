"""Reference streams of a trial (ROS-free cores of trajectory_node and ik_node).

rrr_trajectory.stream: the /p_r and /q_r rows of k0 … k0+n−1 equal Plan.tip /
Plan.joint_reference, the ik flag is 0 exactly for t < t_joint, n is the plan's length.
rrr_kinematics.ik_stream.SeededIK: per-sample IK seeded from the last joint-space sample
reproduces Plan.joint_reference (branch, whole turns of q1, q2, q3) to 1e-9.
Also the CDR readers of the two nodes (stamp, Float64MultiArray data) against rclpy's
serialisation (no DDS needed).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rrr_kinematics import KinematicsError, NonFiniteError, UnreachableError
from rrr_kinematics.ik_stream import SeededIK
from rrr_trajectory import TrajectoryError, make_plan
from rrr_trajectory.stream import Q_ROW, P_ROW, accepted_n, plan_samples, reference_stream

from rrr_common.protocol import Ts  # noqa: E402
TWO_PI = 2.0 * math.pi

CIRCLE = {"type": "circle", "circle.n_circles": 1}
_q0 = make_plan(CIRCLE).q_start
CONFIGS = {
    "circle": CIRCLE,
    "writing": {"type": "writing", "writing.text": "ok", "writing.width": 0.3},
    "alternate": {"type": "circle", "circle.n_circles": 2, "circle.direction": "alternate"},
    # q_start whole turns away from (-pi, pi]: q1 + 2pi, q2 - 2pi, q3 + 2pi
    "turns": {**CIRCLE, "startup.t_joint": 2.0,
              "startup.q_start": (_q0 + TWO_PI * np.array([1.0, -1.0, 1.0])).tolist()},
    "up_back": {**CIRCLE, "ik.elbow": "up", "ik.waist": "back"},
    "down_back": {**CIRCLE, "ik.waist": "back", "startup.t_joint": 1.5},   # q2 turns -2pi
    "up_front": {**CIRCLE, "ik.elbow": "up", "startup.t_joint": 1.5},
}


@pytest.fixture(scope="module", params=sorted(CONFIGS))
def plan(request):
    return make_plan(CONFIGS[request.param])


# ------------------------------------------------------------------------------ stream
def test_rows_are_the_plan_at_trial_time(plan):
    k0 = 123456
    s = reference_stream(plan, k0)
    n = plan_samples(plan)
    assert s.n == n == len(plan.times())
    assert s.k0 == k0 and s.k_end == k0 + n - 1
    assert s.p_rows.shape == (n, P_ROW) and s.q_rows.shape == (s.n_joint, Q_ROW)
    t = np.arange(n) * Ts
    assert np.array_equal(s.p_rows[:, 0], k0 + np.arange(n))
    assert np.array_equal(s.p_rows[:, 1:10], plan.tip(t))
    Q = plan.joint_reference(t)
    assert np.array_equal(s.q_rows[:, 0], k0 + np.arange(s.n_joint))
    assert np.array_equal(s.q_rows[:, 1:], Q[:s.n_joint])
    # and the per-sample form the 1 kHz loop would use
    for i in (0, 1, s.n_joint // 2, s.n_joint - 1):
        assert np.allclose(s.q_rows[i, 1:], plan.sample_joint(t[i]), rtol=0, atol=1e-12)
        assert np.allclose(s.p_rows[i, 1:10], plan.sample_tip(t[i]), rtol=0, atol=1e-12)
    assert s.duration == plan.duration and (n - 1) * Ts >= plan.duration > (n - 2) * Ts


def test_ik_flag_is_zero_exactly_before_t_joint(plan):
    s = reference_stream(plan, 7)
    t = np.arange(s.n) * Ts
    ik = s.p_rows[:, 10]
    assert set(np.unique(ik)) == {0.0, 1.0}
    assert np.array_equal(ik == 0.0, t < plan.t_joint)
    assert s.n_joint == int(np.count_nonzero(t < plan.t_joint))
    assert np.all(ik[:s.n_joint] == 0.0) and np.all(ik[s.n_joint:] == 1.0)
    # joint-space samples hold the tip at p_start
    assert np.array_equal(s.p_rows[:s.n_joint, 1:4], np.tile(plan.p_start, (s.n_joint, 1)))
    assert np.all(s.p_rows[:s.n_joint, 4:10] == 0.0)


@pytest.mark.parametrize("t_joint", [0.4995, 0.5, 0.5004, 0.6])
def test_ik_flag_boundary_for_odd_t_joint(t_joint):
    plan = make_plan({**CIRCLE, "startup.t_joint": t_joint})
    s = reference_stream(plan)
    t = np.arange(s.n) * Ts
    assert s.n_joint == int(np.count_nonzero(t < t_joint))
    assert t[s.n_joint - 1] < t_joint <= t[s.n_joint]
    assert plan.segment(t[s.n_joint - 1]) == "joint move"
    assert plan.segment(t[s.n_joint]) != "joint move"


def test_n_zero_means_the_plans_length_and_other_n_are_refused():
    plan = make_plan(CIRCLE)
    n = plan_samples(plan)
    assert n == 3501
    assert accepted_n(plan, 0) == n and accepted_n(plan, n) == n
    assert reference_stream(plan, 0, n).n == n
    for bad in (n - 1, n + 1, 5):
        with pytest.raises(TrajectoryError, match=rf"n = {bad} does not match the plan's "
                                                  rf"{n} samples .* send n = {n} or n = 0"):
            accepted_n(plan, bad)
    for bad in (-1, True, 2.5):
        with pytest.raises(TrajectoryError, match="must be an integer >= 0"):
            accepted_n(plan, bad)
    with pytest.raises(TrajectoryError, match="k0"):
        reference_stream(plan, -3)


def test_with_k0_changes_only_the_k_column():
    s = reference_stream(make_plan(CIRCLE), 0)
    r = s.with_k0(5000)
    assert r.k0 == 5000 and r.n == s.n and r.n_joint == s.n_joint
    assert np.array_equal(r.p_rows[:, 0], 5000 + np.arange(s.n))
    assert np.array_equal(r.q_rows[:, 0], 5000 + np.arange(s.n_joint))
    assert np.array_equal(r.p_rows[:, 1:], s.p_rows[:, 1:])
    assert np.array_equal(r.q_rows[:, 1:], s.q_rows[:, 1:])
    assert s.p_rows[0, 0] == 0  # the original is untouched


# ----------------------------------------------------------------------------- SeededIK
def _run(ik: SeededIK, s, seed=True):
    ik.start(s.q_rows[-1, 1:] if seed else None)
    return np.array([ik.solve(row[1:10], int(row[0])) for row in s.p_rows[s.n_joint:]])


def test_seeded_ik_continues_the_joint_segment_like_the_plan(plan):
    s = reference_stream(plan, 1000)
    Q = plan.joint_reference(np.arange(s.n) * Ts)
    ik = SeededIK()                      # branch "auto": from the seed
    out = _run(ik, s)
    assert ik.branch == (plan.elbow, plan.waist)
    assert np.abs(out - Q[s.n_joint:]).max() <= 1e-9
    # the IK continues the joint segment: no jump at t_joint
    assert ik.jump is not None and ik.jump < 1e-3


def test_fixed_branch_matches_auto_and_a_wrong_branch_jumps():
    plan = make_plan(CONFIGS["up_back"])
    s = reference_stream(plan)
    Q = plan.joint_reference(np.arange(s.n) * Ts)[s.n_joint:]
    assert np.abs(_run(SeededIK("up", "back"), s) - Q).max() <= 1e-9
    wrong = SeededIK("down", "back")
    _run(wrong, s)
    assert wrong.jump > 0.5


def test_unseeded_ik_starts_in_minus_pi_pi():
    plan = make_plan(CONFIGS["turns"])
    s = reference_stream(plan)
    Q = plan.joint_reference(np.arange(s.n) * Ts)[s.n_joint:]
    out = _run(SeededIK("down", "front"), s, seed=False)
    assert -math.pi < out[0, 0] <= math.pi and -math.pi < out[0, 1] <= math.pi
    turns = np.rint((Q[:, :3] - out[:, :3]) / TWO_PI)
    assert np.array_equal(turns[0], [1.0, -1.0, 1.0])         # exactly the turns it lacks
    assert np.abs(out[:, :3] + TWO_PI * turns - Q[:, :3]).max() <= 1e-9
    assert np.abs(out[:, 3:] - Q[:, 3:]).max() <= 1e-9


def test_a_rejected_sample_keeps_the_state():
    plan = make_plan(CONFIGS["turns"])
    s = reference_stream(plan, 10)
    Q = plan.joint_reference(np.arange(s.n) * Ts)
    ik = SeededIK()
    ik.start(s.q_rows[-1, 1:])
    rows = s.p_rows[s.n_joint:]
    bad = {3: [math.nan] + [0.0] * 8, 7: [0.0, 0.0, 0.56] + [0.0] * 6}
    for j, row in enumerate(rows[:40]):
        k = int(row[0])
        if j in bad:
            exc = NonFiniteError if j == 3 else UnreachableError
            with pytest.raises(exc, match=rf"^sample {k}: tip position"):
                ik.solve(bad[j], k)
            continue
        v = ik.solve(row[1:10], k)
        assert np.abs(np.array(v) - Q[s.n_joint + j]).max() <= 1e-9, j


def test_seeded_ik_rejects_a_bad_seed_or_branch():
    with pytest.raises(KinematicsError, match="elbow must be one of"):
        SeededIK("sideways")
    with pytest.raises(KinematicsError, match="seed"):
        SeededIK().start([0.0, math.nan, 0.0])


def test_branch_of_the_four_branches():
    ik = SeededIK()
    for cfg in ("circle", "up_back", "down_back", "up_front"):
        p = make_plan(CONFIGS[cfg])
        assert ik.branch_of(p.q_start) == (p.elbow, p.waist), cfg


def test_every_packaged_trajectory_key_is_a_parameter():
    from rrr_trajectory.plan import load_config
    from rrr_trajectory.trajectory_node import _flatten, trajectory_params

    specs = {p.name: p for p in trajectory_params()}
    defaults = dict(_flatten(load_config()))
    assert set(defaults) | {"startup.q_start"} == set(specs)
    for key, val in defaults.items():
        d = specs[key].default
        assert d == val or list(d) == list(val), key
        assert specs[key].description
        if isinstance(val, float):
            assert isinstance(d, float), key
    assert isinstance(specs["circle.n_circles"].default, int)
    assert all(isinstance(x, float) for x in specs["limits.qd_max"].default)
