"""Controller-node logic without ROS (rrr_control.controller_core): reference buffer,
schedule, u_ilc parsing, per-sample decisions, and the computed-torque loop closed on the
simulated plant (rrr_sim.plant, all effects on, seed 0) with PD and H-inf."""
from __future__ import annotations

import numpy as np
import pytest

from rrr_control import controller_core as cc
from rrr_control.computed_torque import ComputedTorque
from rrr_control.controller_core import (ANSWER, NOT_OWNER, NOTHING, REFUSED,
                                         REORDER_MARGIN, REPEAT, STALE, WAIT, ControllerCore,
                                         ControllerError, RefBuffer, Trial, make_trial,
                                         parse_u_ilc)
from rrr_control.estimator import JointKalman
from rrr_control.feedback import PD, DiscreteSISO
from rrr_kinematics import load_description
from rrr_kinematics.regressor import BaseRegressor
from rrr_common.protocol import OWNER_CONTROLLER, OWNER_HOMING, OWNER_NONE, Ts

DESC = load_description()
HOME = np.array(DESC.home)


@pytest.fixture(scope="module")
def reg():
    return BaseRegressor(DESC)


# ----------------------------------------------------------------------- RefBuffer
def test_ref_buffer_by_sample_index():
    b = RefBuffer(capacity=8)
    assert b.get(3) is None and b.k_max == -1
    for k in (3, 4, 9):  # ahead of time, any order
        assert b.put(k, np.full(9, k))
    assert b.get(4)[0] == 4 and b.get(9)[0] == 9 and b.get(5) is None and b.k_max == 9
    assert b.get(1) is None  # slot 1 holds sample 9, not 1
    b.advance(5)
    assert not b.put(4, np.zeros(9)), "a reference older than the plant's sample is ignored"
    assert b.get(9)[0] == 9
    b.put(12, np.full(9, 12.0))  # slot of sample 4 (past): reusable
    assert b.get(12)[0] == 12 and b.get(4) is None
    with pytest.raises(ControllerError, match="sample 17 .* ahead of the unused reference of "
                                              "sample 9"):
        b.put(17, np.zeros(9))  # slot of sample 9, still ahead of the plant


def test_ref_buffer_holds_a_whole_trial_ahead():
    b = RefBuffer()
    rows = np.random.default_rng(0).normal(size=(15000, 9))
    for i, r in enumerate(rows):
        b.put(1000 + i, r)
    for i in (0, 7000, 14999):
        np.testing.assert_array_equal(b.get(1000 + i), rows[i])


# --------------------------------------------------------------------- trial, u_ilc
def test_make_trial_validates():
    t = make_trial(3.0, 500.0, 1000.0, 1.0)
    assert t == Trial(3, 500, 1000, 1) and t.last == 1499
    assert make_trial(3, 500, 1000, 2).feedback == 2  # torque_pd
    with pytest.raises(ControllerError, match=r"data\[3\] \(feedback\) = 3 is not one of "
                       r"0 \(pd\), 1 \(hinf\), 2 \(torque_pd\)"):
        make_trial(3, 500, 1000, 3)
    assert make_trial(3, 500, 0, 0).n == 0  # n = 0: the whole plan, length from /trial/status
    with pytest.raises(ControllerError, match=r"data\[2\] \(n\)"):
        make_trial(3, 500, -1, 0)
    with pytest.raises(ControllerError, match=r"data\[1\] \(k0\)"):
        make_trial(3, 500.5, 10, 0)


def _dims(k0, n):
    return [(f"k0={k0}", n, 3 * n), ("joint", 3, 1)]


def test_parse_u_ilc():
    u = np.arange(12.0).reshape(4, 3)
    got = parse_u_ilc(u.ravel().tolist(), _dims(700, 4))
    assert got.k0 == 700 and got.n == 4
    np.testing.assert_array_equal(got.u, u)
    with pytest.raises(ControllerError, match="label = 'k'"):
        parse_u_ilc(u.ravel(), [("k", 4, 12), ("joint", 3, 1)])
    with pytest.raises(ControllerError, match="data has 11 values, expected 3·N = 12"):
        parse_u_ilc(u.ravel()[:11], _dims(700, 4))
    with pytest.raises(ControllerError, match="layout.dim has 1"):
        parse_u_ilc(u.ravel(), _dims(700, 4)[:1])
    bad = u.ravel().copy()
    bad[7] = np.nan
    with pytest.raises(ControllerError, match=r"data\[7\] \(sample k0\+2, joint 2\) is NaN"):
        parse_u_ilc(bad, _dims(700, 4))


# ------------------------------------------------------------------- the core
OFFSET = np.array([0.25, -1.0, 0.5])   # q = encoder + offset


def _core(reg, kp=1000.0, kd=2 * 1000.0**0.5, timeout=0.3, friction_speeds=None):
    est = JointKalman(Ts, 1e-5, 10.0, delay=2)
    pd = PD((kp,) * 3, (kd,) * 3)
    # a stand-in "H-inf": a static gain 500 on e (DiscreteSISO with one dummy state)
    static = DiscreteSISO([([[0.0]], [0.0], [0.0], 500.0)] * 3)
    ct = ComputedTorque(reg, reg.base_params(), pd, est, DESC.tau_max)
    return ControllerCore(ct, {0: pd, 1: static}, 0, timeout, friction_speeds=friction_speeds)


def _ref(q, qd=(0, 0, 0), qdd=(0, 0, 0)):
    return np.concatenate([q, qd, qdd]).astype(float)


def _levels(core, key=None):
    ev = [(lvl, k, t) for lvl, k, t in core.events if key is None or k == key]
    core.events.clear()
    return ev


def _owned(reg, k0=100, n=50, fb=0, **kw):
    core = _core(reg, **kw)
    core.set_homing(90, cc.DONE, OFFSET)
    core.add_schedule(0, OWNER_HOMING)
    core.add_schedule(k0, OWNER_CONTROLLER)
    core.set_trial(Trial(1, k0, n, fb))
    return core


def test_not_owner_until_scheduled_and_refuses_without_offset(reg):
    core = _core(reg)
    y = HOME - OFFSET
    assert core.measurement(0, y) == NOT_OWNER  # no schedule yet
    core.add_schedule(1, OWNER_CONTROLLER)
    core.put_reference(1, _ref(HOME))
    assert core.measurement(1, y) == REFUSED
    ev = _levels(core, "refused")
    assert ev and ev[0][0] == "error" and "refusing to drive sample 1" in ev[0][2] \
        and "no /homing/state received" in ev[0][2]
    core.set_homing(1, cc.PHASE_INDEX["hold_home"], [np.nan] * 3)  # not done
    core.put_reference(2, _ref(HOME))
    assert core.measurement(2, y) == REFUSED and "phase hold_home" in _levels(core)[-1][2]
    core.set_homing(2, cc.DONE, OFFSET)
    core.put_reference(3, _ref(HOME))
    assert core.measurement(3, y) == ANSWER
    assert core.n["refused"] == 2 and core.n["samples"] == 1
    # calibrated: the measured angle is encoder + offset; Kalman restarted there
    np.testing.assert_allclose(core.e, 0.0, atol=1e-12)
    np.testing.assert_allclose(core.q_hat, HOME, atol=1e-12)
    with pytest.raises(ControllerError, match="phase"):
        core.set_homing(3, 42, OFFSET)


def test_answers_each_owned_sample_and_waits_for_its_reference(reg):
    core = _owned(reg)
    y = HOME - OFFSET
    assert core.measurement(99, y) == NOT_OWNER
    assert core.measurement(100, y, now=5.0) == WAIT  # q_r[100] not there: wait
    assert core.pending_k == 100 and core.n["waits"] == 1
    assert core.measurement(100, y) == WAIT          # republished sample: still waiting
    assert core.check_timeout(5.1) == NOTHING          # within reference_timeout
    assert core.put_reference(101, _ref(HOME)) == NOTHING  # not the one we wait for
    assert core.put_reference(100, _ref(HOME + 0.001)) == ANSWER
    assert core.k_last == 100 and core.pending_k == -1
    np.testing.assert_allclose(core.e, 0.001)
    assert core.measurement(100, y) == REPEAT          # duplicate: same command again
    assert core.measurement(99, y) == STALE
    assert core.measurement(101, y) == ANSWER          # reference already buffered
    np.testing.assert_allclose(core.e, 0.0, atol=1e-12)


def test_reference_timeout_holds_last_reference_at_rest_and_is_a_fault(reg):
    core = _owned(reg)
    y = HOME - OFFSET
    q1 = HOME + np.array([0.01, 0.02, 0.03])
    core.put_reference(100, _ref(q1, (1, 1, 1), (5, 5, 5)))
    assert core.measurement(100, y) == ANSWER
    assert core.fault is None and not core.fault_new and core.n["faults"] == 0
    assert core.measurement(101, y, now=10.0) == WAIT
    assert core.check_timeout(10.29) == NOTHING
    assert core.fault is None
    assert core.check_timeout(10.31) == ANSWER
    assert core.held and core.n["ref_timeouts"] == 1
    ev = _levels(core, "ref_timeout")
    assert ev[0][0] == "error" and "no q_r for sample 101 within reference_timeout 0.3 s" \
        in ev[0][2]
    np.testing.assert_array_equal(core.ref_used, _ref(q1))  # position held, at rest
    # a fault, for the trial runner: kind, sample, trial, the error line
    assert core.fault_new and core.n["faults"] == 1
    assert core.fault == {"kind": "ref_timeout", "k": 101, "trial_id": 1, "text": ev[0][2]}
    assert "no reference arrived after sample 100" in ev[0][2]
    assert "trial 1 (samples 100..149, pd) must be aborted" in ev[0][2]
    core.fault_new = False
    # later samples: held at once, no more waiting, even if references come back; the
    # fault stays for the rest of the trial
    core.put_reference(102, _ref(HOME))
    assert core.measurement(102, y) == ANSWER
    np.testing.assert_array_equal(core.ref_used, _ref(q1))
    assert core.fault["k"] == 101 and not core.fault_new
    for k in range(103, 160):  # to the trial's end and beyond: still the same fault
        assert core.measurement(k, y) == ANSWER
    assert core.fault["k"] == 101 and core.n["faults"] == 1
    # the next trial's segment clears it (not the count)
    core.set_trial(Trial(2, 200, 10, 0))
    core.put_reference(200, _ref(HOME))
    assert core.measurement(200, y) == ANSWER and core.seg_trial.trial_id == 2
    assert core.fault is None and core.n["faults"] == 1 and not core.held


def test_fault_outside_a_trial_has_no_trial_id(reg):
    core = _core(reg, timeout=0.3)
    core.set_homing(0, cc.DONE, OFFSET)
    core.add_schedule(0, OWNER_CONTROLLER)  # owning, no /trial: references are needed
    assert core.measurement(0, HOME - OFFSET, now=1.0) == WAIT
    assert core.check_timeout(1.5) == ANSWER
    assert core.fault["trial_id"] is None and core.fault["k"] == 0
    assert "no reference arrived at all" in core.fault["text"]
    assert "no trial running" in core.fault["text"]


def test_default_reference_timeout_is_2_s(reg):
    est = JointKalman(Ts, 1e-5, 10.0, delay=2)
    pd = PD()
    core = ControllerCore(ComputedTorque(reg, reg.base_params(), pd, est, DESC.tau_max), {0: pd})
    assert core.reference_timeout == cc.REFERENCE_TIMEOUT == 2.0


def test_lost_reference_is_not_substituted_the_sample_waits_then_faults(reg):
    core = _owned(reg)
    y = HOME - OFFSET
    r100 = _ref(HOME + 0.01, (0.5, 0, 0))
    core.put_reference(100, r100)
    assert core.measurement(100, y) == ANSWER
    tau100 = core.tau.copy()
    # rejected (NaN) message for 101 while waiting for it: known lost, still waiting
    assert core.measurement(101, y, now=1.0) == WAIT
    assert core.reference_rejected(101, "/q_r: data[2] (q2) is NaN") == NOTHING
    assert core.pending_k == 101 and core.n["ref_missing"] == 1
    ev = _levels(core, "ref_missing")
    assert ev[0][0] == "warn" and "q_r for sample 101 is lost (its /q_r was rejected: " \
        "/q_r: data[2] (q2) is NaN)" in ev[0][2] and "no other reference stands in" in ev[0][2]
    assert core.check_timeout(1.29) == NOTHING and core.fault is None
    # a valid one for 101 after all (a re-sent message): answered with it
    r101 = _ref(HOME + 0.02)
    assert core.put_reference(101, r101) == ANSWER
    np.testing.assert_array_equal(core.ref_used, r101)
    # rejected before it was needed: the sample waits all the same
    core.reference_rejected(102, "/q_r: data[1] (q1) is NaN")
    assert core.measurement(102, y, now=2.0) == WAIT and core.n["ref_missing"] == 2
    assert core.check_timeout(2.31) == ANSWER  # reference_timeout 0.3 s
    assert core.held and core.fault["kind"] == "ref_timeout" and core.fault["k"] == 102
    assert "its /q_r was rejected: /q_r: data[1] (q1) is NaN" in core.fault["text"]
    np.testing.assert_array_equal(core.ref_used, _ref(r101[:3]))  # held at rest
    assert not np.array_equal(core.ref_used, r100)
    # never arrived, but references REORDER_MARGIN later did: lost, waits, then a fault
    core = _owned(reg)
    core.put_reference(100, r100)
    assert core.measurement(100, y) == ANSWER
    np.testing.assert_array_equal(core.tau, tau100)
    assert core.measurement(101, y, now=5.0) == WAIT
    assert core.put_reference(101 + REORDER_MARGIN - 1, _ref(HOME)) == NOTHING
    assert core.n["ref_missing"] == 0
    assert core.put_reference(101 + REORDER_MARGIN, _ref(HOME)) == NOTHING
    assert core.n["ref_missing"] == 1 and core.pending_k == 101 and not core.held
    assert "references up to sample 121 did" in _levels(core, "ref_missing")[0][2]
    assert core.check_timeout(5.31) == ANSWER and core.held
    assert "it did not arrive, references up to sample 121 did" in core.fault["text"]
    np.testing.assert_array_equal(core.ref_used, _ref(r100[:3]))
    # already known lost when the sample comes: warned at once
    core = _owned(reg)
    for k in (100, 100 + REORDER_MARGIN + 1):
        core.put_reference(k, r100)
    assert core.measurement(100, y) == ANSWER
    assert core.measurement(101, y, now=1.0) == WAIT and core.n["ref_missing"] == 1
    assert core.measurement(101, y, now=1.1) == WAIT and core.n["ref_missing"] == 1


def test_after_the_trial_holds_the_final_reference_at_rest(reg):
    core = _owned(reg, k0=100, n=3)
    y = HOME - OFFSET
    for i, k in enumerate((100, 101, 102)):
        core.put_reference(k, _ref(HOME + 0.01 * (i + 1), (1, 2, 3), (4, 5, 6)))
        assert core.measurement(k, y) == ANSWER
    assert core.measurement(103, y) == ANSWER  # no q_r[103]: the trial is over
    np.testing.assert_array_equal(core.ref_used, _ref(HOME + 0.03))
    assert "ended" in _levels(core, "trial_end")[0][2]
    assert core.measurement(2000, y) == ANSWER and core.n["gaps"] == 1
    core.add_schedule(2001, OWNER_HOMING)
    assert core.measurement(2001, y) == NOT_OWNER and not core.owning


def test_trial_with_n_0_takes_its_length_from_the_accepted_status(reg):
    core = _owned(reg, k0=100, n=0)  # the runner's "whole plan"
    assert str(core.trial) == "trial 1 (samples 100..?, pd)"
    U = np.ones((3, 3))
    core.set_u_ilc(parse_u_ilc(U.ravel(), _dims(100, 3)))
    y = HOME - OFFSET
    core.put_reference(100, _ref(HOME + 0.01))
    assert core.measurement(100, y) == ANSWER
    np.testing.assert_array_equal(core.u, 1.0)   # k0 matches; length not known yet
    core.set_trial_length(2, 100, 3)             # another trial: ignored
    core.set_trial_length(1, 100, 3)
    assert core.trial.n == 3 and core.seg_trial is core.trial
    for k in (101, 102):
        core.put_reference(k, _ref(HOME + 0.02))
        assert core.measurement(k, y) == ANSWER
    assert core.measurement(103, y) == ANSWER    # after the end: held at rest, no u_ilc
    np.testing.assert_array_equal(core.ref_used, _ref(HOME + 0.02))
    np.testing.assert_array_equal(core.u, 0.0)
    assert core.n["segments"] == 1 and core.n["waits"] == 0
    # a u_ilc of another length than the accepted n: zero
    core = _owned(reg, k0=100, n=0)
    core.set_u_ilc(parse_u_ilc(np.ones(12), _dims(100, 4)))
    core.put_reference(100, _ref(HOME))
    core.measurement(100, y)
    core.set_trial_length(1, 100, 3)
    assert core.u_active is None
    assert any("does not match" in t for _, _, t in _levels(core, "u_ilc"))


def test_u_ilc_applied_by_sample_index_only_if_it_matches_the_trial(reg):
    n = 5
    U = np.arange(3.0 * n).reshape(n, 3)
    for k0_u, applied in ((100, True), (101, False)):
        core = _owned(reg, k0=100, n=n, kp=0.0, kd=0.0)
        core.set_u_ilc(parse_u_ilc(U.ravel(), _dims(k0_u, n)))
        y = HOME - OFFSET
        for k in range(100, 100 + n + 1):
            core.put_reference(k, _ref(HOME, qdd=(1.0, 2.0, 3.0)))
            assert core.measurement(k, y) == ANSWER
            want = U[k - 100] if (applied and k < 100 + n) else np.zeros(3)
            np.testing.assert_array_equal(core.u, want)
            if k < 100 + n:
                np.testing.assert_allclose(core.v, np.array([1.0, 2.0, 3.0]) + want)
        ev = _levels(core, "u_ilc")
        if applied:
            assert any("applying u_ilc" in t for _, _, t in ev)
        else:
            assert any(lvl == "error" and "does not match" in t for lvl, _, t in ev)


def test_feedback_per_trial_and_restart_at_the_next_trial(reg):
    core = _owned(reg, k0=100, n=2, fb=1)
    y = HOME - OFFSET
    for k in (100, 101):
        core.put_reference(k, _ref(HOME + 0.001))
        assert core.measurement(k, y) == ANSWER
    assert core.seg_feedback == 1
    # static gain 500 stand-in: w = 500 e, e = 0.001 (PD would add kp e + kd ed = 1 + ...)
    np.testing.assert_allclose(core.v, 500 * 0.001, rtol=1e-9)
    core.set_trial(Trial(2, 103, 2, 0))    # next trial while still owning
    assert core.measurement(102, y) == ANSWER  # hold after trial 1
    core.put_reference(103, _ref(HOME))
    assert core.measurement(103, y) == ANSWER
    assert core.seg_feedback == 0 and core.seg_trial.trial_id == 2 and core.n["segments"] == 2


def test_friction_speed_follows_the_law_of_each_trial(reg):
    core = _owned(reg, k0=100, n=2, fb=1,
                  friction_speeds={0: "reference", 1: "estimate"})
    y = HOME - OFFSET
    for k in (100, 101):
        core.put_reference(k, _ref(HOME))
        assert core.measurement(k, y) == ANSWER
    assert core.seg_feedback == 1 and core.ct.friction_speed == "estimate"
    core.set_trial(Trial(2, 103, 2, 0))
    assert core.measurement(102, y) == ANSWER
    core.put_reference(103, _ref(HOME))
    assert core.measurement(103, y) == ANSWER
    assert core.seg_feedback == 0 and core.ct.friction_speed == "reference"
    with pytest.raises(ControllerError, match="friction speeds"):
        _core(reg, friction_speeds={0: "measured"})


def test_homing_state_change_while_owning_keeps_the_latched_offset(reg):
    core = _owned(reg)
    y = HOME - OFFSET
    core.put_reference(100, _ref(HOME))
    core.measurement(100, y)
    core.set_homing(100, cc.PHASE_INDEX["idle"], [np.nan] * 3)
    assert _levels(core, "homing")[0][0] == "warn"
    core.put_reference(101, _ref(HOME))
    assert core.measurement(101, y) == ANSWER
    np.testing.assert_allclose(core.e, 0.0, atol=1e-12)


def test_the_core_has_no_substitute_for_a_bad_sample(reg):
    """Bad /joint_states never reach the core (the node's sample gate rejects them, no
    answer): no previous-torque answer exists any more."""
    assert not hasattr(cc, "HOLD_TORQUE") and not hasattr(ControllerCore, "bad_measurement")
    assert "bad_samples" not in cc.COUNTERS and "faults" in cc.COUNTERS


def test_the_plant_moving_on_abandons_and_the_wait_goes_on(reg):
    core = _owned(reg)
    y = HOME - OFFSET
    core.put_reference(100, _ref(HOME + 0.002))
    assert core.measurement(100, y) == ANSWER
    core.put_reference(101, _ref(HOME))
    assert core.measurement(101, y) == ANSWER and core.n["gaps"] == 0
    assert core.measurement(102, y, now=1.0) == WAIT
    core.put_reference(103, _ref(HOME))
    assert core.measurement(103, y, now=1.2) == ANSWER  # the plant went on without 102
    assert core.n["abandoned"] == 1 and "sample 102 abandoned" in _levels(core, "abandoned")[0][2]
    # the references stall and the plant keeps moving on (its own timeout; real time:
    # every tick): the wait is timed from the first sample that waited, not restarted
    assert core.measurement(104, y, now=2.0) == WAIT
    for i, k in enumerate(range(105, 110)):
        assert core.measurement(k, y, now=2.05 + 0.05 * i) == WAIT
        assert core.check_timeout(2.06 + 0.05 * i) == NOTHING
    assert core.n["abandoned"] == 6
    assert core.check_timeout(2.31) == ANSWER and core.fault["k"] == 109
    assert "waiting since sample 104" in core.fault["text"] and core.held
    # a new wait after an answered sample starts its own clock
    core = _owned(reg)
    core.put_reference(100, _ref(HOME))
    assert core.measurement(100, y) == ANSWER
    assert core.measurement(101, y, now=1.0) == WAIT
    core.put_reference(101, _ref(HOME))  # resolves it
    assert core.measurement(102, y, now=5.0) == WAIT
    assert core.check_timeout(5.29) == NOTHING and core.check_timeout(5.31) == ANSWER


def test_late_schedule_entry_is_reported(reg):
    core = _owned(reg)
    core.measurement(50, HOME - OFFSET)
    core.add_schedule(40, OWNER_NONE)
    assert core.n["late_schedule"] == 1
    assert "arrived late, at sample 50" in _levels(core, "schedule")[0][2]


def test_schedule_entry_for_the_current_unanswered_sample_is_in_time(reg):
    # the runner's [0, homing] while the plant waits at sample 0 for its first command
    core = _core(reg)
    assert core.measurement(0, HOME - OFFSET) == cc.NOT_OWNER
    core.add_schedule(0, OWNER_HOMING)
    assert core.n["late_schedule"] == 0 and not _levels(core, "schedule")
    # ... but an entry naming the controller for a sample it let pass is late
    core.add_schedule(0, OWNER_CONTROLLER)
    assert core.n["late_schedule"] == 1
    # and so is any entry for a sample the controller has answered
    core = _owned(reg, k0=100)
    core.put_reference(100, _ref(HOME))
    assert core.measurement(100, HOME - OFFSET) == ANSWER
    core.add_schedule(100, OWNER_HOMING)
    assert core.n["late_schedule"] == 1


def test_owning_before_the_trial_holds_where_ownership_began(reg):
    core = _owned(reg, k0=100)
    core.add_schedule(95, OWNER_CONTROLLER)
    y = HOME - OFFSET + 0.003
    assert core.measurement(95, y) == ANSWER
    np.testing.assert_allclose(core.ref_used, _ref(HOME + 0.003))
    core.put_reference(100, _ref(HOME))
    assert core.measurement(100, y) == ANSWER and core.seg_trial.trial_id == 1
    assert core.n["segments"] == 2


# ---------------------------------------------------- closed loop with the simulated plant
def _trajectory(span=(0.6, 0.5, 0.8), T=1.0, n_pre=100, n_post=400):
    """Rest at home, a cycloidal joint move (zero speed and acceleration at both ends),
    rest: (N, 9) [q_r, qd_r, qdd_r]."""
    span = np.asarray(span)
    n = int(round(T / Ts))
    s = np.arange(n + 1) / n
    q = HOME + span * (s - np.sin(2 * np.pi * s) / (2 * np.pi))[:, None]
    qd = span * ((1 - np.cos(2 * np.pi * s)) / T)[:, None]
    qdd = span * (2 * np.pi * np.sin(2 * np.pi * s) / T**2)[:, None]
    return np.vstack([np.tile(_ref(HOME), (n_pre, 1)), np.hstack([q, qd, qdd]),
                      np.tile(_ref(q[-1]), (n_post, 1))])


def _plant_loop(reg, feedback: int, seed: int = 0):
    """ControllerCore + ComputedTorque against rrr_sim's Plant (every effect on) as in the
    real loop: the plant's delay 2, the Kalman filter's known delayed input, encoder
    angles calibrated by the offset homing would find (the plant starts at home)."""
    from rrr_sim.plant import Plant, PlantConfig
    from rrr_sim.truth import nominal_truth
    # the plant with robot.yaml's inertials (the controller's model) and no motor ripple:
    # this checks the controller's loop, not the model error or the ripple that
    # identification and ILC (#10, #12) address (with both: PD RMS [1.8, 2.6, 2.9] mrad)
    cfg = PlantConfig.from_dict({"initial": {"q": HOME.tolist()}, "effects": {"cogging": False}})
    plant = Plant(cfg.with_overrides(nominal_truth(cfg)), seed=seed)
    assert all(plant.cfg.effect(e) for e in ("gravity", "friction", "stribeck", "flexibility",
                                              "delay", "quantisation", "disturbance"))
    est = JointKalman(Ts, 1e-5, 10.0, delay=2)
    feedbacks = {0: PD()}
    if feedback == 1:
        from rrr_control.hinf.config import load_controllers
        feedbacks[1] = DiscreteSISO(load_controllers())
    ct = ComputedTorque(reg, reg.base_params(), feedbacks[feedback], est, DESC.tau_max)
    core = ControllerCore(ct, feedbacks, feedback)
    R = _trajectory()
    m = plant.measure()
    core.set_homing(0, cc.DONE, HOME - m.q)  # the encoders read 0 at power-up
    core.add_schedule(0, OWNER_CONTROLLER)
    core.set_trial(Trial(1, 0, len(R), feedback))
    for k, r in enumerate(R):
        core.put_reference(k, r)
    E = np.zeros((len(R), 3))
    E_true = np.zeros((len(R), 3))
    for k in range(len(R)):
        assert core.measurement(k, m.q) == ANSWER
        E[k] = core.e
        E_true[k] = R[k, :3] - m.q_true
        m = plant.step(core.tau)
    assert core.n["saturated"] == 0
    return E, E_true


# RMS of e = q_r - q [rad] over the 1.5 s run, measured with seeds 0, 1, 2 (the same
# within 5 %): PD [1.01, 1.13, 1.97] mrad, H-inf (config/hinf.yaml of 1ed317e) [3.29,
# 0.92, 1.19] mrad; max |e| PD [2.8, 2.8, 3.8], H-inf [9.0, 3.2, 4.0] mrad. Bounds: 1.5x.
# The H-inf loop has less bandwidth on joint 1 (3.8 Hz crossover) and, at rest, hunts in
# a stick-slip limit cycle (its integral-like action against the plant's Stribeck
# friction, about +-5-9 mrad on joint 1 over seconds); PD sticks with a constant error.
RMS = {0: np.array([1.01e-3, 1.13e-3, 1.97e-3]), 1: np.array([3.29e-3, 0.92e-3, 1.19e-3])}
MAX = {0: np.array([2.8e-3, 2.8e-3, 3.8e-3]), 1: np.array([9.0e-3, 3.2e-3, 4.0e-3])}


@pytest.mark.parametrize("feedback", [0, 1], ids=["pd", "hinf"])
def test_closed_loop_tracks_the_plant(reg, feedback):
    E, E_true = _plant_loop(reg, feedback)
    rms = np.sqrt((E**2).mean(axis=0))
    assert np.all(rms < 1.5 * RMS[feedback]), rms
    assert np.all(np.abs(E).max(axis=0) < 1.5 * MAX[feedback]), np.abs(E).max(axis=0)
    # at rest at the end within a few mrad of the 0.5-0.8 rad move (PD has no integral
    # action: static friction the model does not know holds a small error)
    assert np.all(np.abs(E_true[-50:]).max(axis=0) < 4e-3), "did not arrive"
    # what the controller sees is the truth within a few encoder counts
    assert np.abs(E - E_true).max() < 5e-5
