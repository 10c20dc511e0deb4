"""Which /p_r, /clock and /trial messages trajectory_node and ik_node take (issue #8):
the ROS-free checks (rrr_kinematics.ik_stream: check_p_r, check_q_r, SampleWindow;
rrr_trajectory.stream: pace_sample, parse_trial, k0_refusal), and ik_node's waits against
the controller's reference_timeout.
"""
from __future__ import annotations

import math

import pytest

from rrr_common.samples import SampleError, SampleWindow, sample_index
from rrr_kinematics.ik_stream import P_R_FIELDS, check_p_r, check_q_r
from rrr_trajectory.stream import (PACE_WINDOW, k0_refusal, pace_sample, pace_window,
                                   parse_trial)

ROW = [100.0, 0.1, -0.45, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]


def reasons(gate: SampleWindow) -> list:
    return [(k, reason) for k, _, reason, _ in gate.take_rejected()]


# ---------------------------------------------------------------------- SampleWindow
def test_window_accepts_the_stream_and_rejects_duplicates_and_lone_jumps():
    g = SampleWindow(50, 3, anchor_first=True)
    assert g.offer(1000) == [(1000, None)]           # anchors anywhere
    assert g.offer(1001, "a") == [(1001, "a")]
    assert g.offer(1040) == [(1040, None)]           # a reader that skipped samples
    assert g.offer(1040) == [] and reasons(g) == [(1040, "duplicate")]
    assert g.offer(10**7) == []                      # a lone message from the far future
    assert g.offer(1041) == [(1041, None)]           # ... rejected by the next sample
    assert reasons(g) == [(10**7, "future")]
    assert g.offer(500) == [] and g.offer(1042) == [(1042, None)]
    assert reasons(g) == [(500, "past")]
    assert g.k_last == 1042 and g.resyncs == 0
    for _ in range(5):                               # the same foreign message, repeated
        g.offer(9000)
    assert g.offer(1043) == [(1043, None)] and g.k_last == 1043
    assert [r for _, r in reasons(g)] == ["future"] * 5


def test_window_follows_a_confirmed_jump_in_either_direction():
    g = SampleWindow(50, 3)
    g.offer(100)
    assert g.offer(5000, "x") == [] and g.offer(5001, "y") == []
    assert g.offer(5002, "z") == [(5000, "x"), (5001, "y"), (5002, "z")]
    assert g.k_last == 5002 and g.resyncs == 1 and reasons(g) == []
    assert [g.offer(k) for k in (20, 21, 22)][-1] == [(20, None), (21, None), (22, None)]
    assert g.k_last == 22 and g.resyncs == 2        # a restarted stream, after confirmation
    # an interrupted run is rejected; the new one stands on its own
    assert g.offer(900) == [] and g.offer(901) == [] and g.offer(7000) == []
    assert reasons(g) == [(900, "future"), (901, "future")]
    assert g.offer(23) == [(23, None)] and reasons(g) == [(7000, "future")]


def test_window_without_an_anchor_waits_for_consecutive_samples():
    g = SampleWindow(50, 3, anchor_first=False)
    assert g.offer(7, "a") == [] and g.offer(8, "b") == []
    assert g.offer(9, "c") == [(7, "a"), (8, "b"), (9, "c")] and g.resyncs == 0
    # no time limit: a run waits however long its next sample takes (a starved process)
    slow = SampleWindow(50, 3, anchor_first=False)
    assert slow.offer(123, "x") == [] and slow.run == [(123, "x")] and reasons(slow) == []
    assert slow.offer(124, "y") == [] and slow.offer(125, "z") == [(123, "x"), (124, "y"),
                                                                   (125, "z")]
    # a lone first message is rejected once the stream shows it does not belong
    lone = SampleWindow(50, 3, anchor_first=False)
    lone.offer(10**7)
    assert [lone.offer(k) for k in (7, 8, 9)][-1] == [(7, None), (8, None), (9, None)]
    assert reasons(lone) == [(10**7, "unconfirmed")] and lone.k_last == 9


def test_window_texts_and_arguments():
    g = SampleWindow(100, 3, field="data[0] (k)")
    g.offer(4654)
    g.offer(1004654)
    g.offer(4655)
    (_, _, reason, text), = g.take_rejected()
    assert reason == "future" and text == (
        "data[0] (k) = 1004654 is 1000000 samples ahead of the stream (latest sample 4654, "
        "window 100) and fewer than 3 consecutive samples followed it")
    with pytest.raises(ValueError, match="confirm must be a whole number >= 2"):
        SampleWindow(100, 1)
    with pytest.raises(ValueError, match="window must be a whole number >= 1"):
        SampleWindow(0)


# ----------------------------------------------------------------------- /p_r, /q_r
def test_check_p_r_names_the_first_problem():
    assert check_p_r(ROW) == (100, 1)
    assert check_p_r(ROW[:10] + [0.0]) == (100, 0)
    cases = [
        (ROW[:9], "size", 100, "data has 9 values, expected 11 = [k, x, y, z, xd, yd, zd, "
                               "xdd, ydd, zdd, ik]"),
        ([100.5] + ROW[1:], "index", None, "data[0] (k) = 100.5 is not a sample index"),
        ([-1.0] + ROW[1:], "index", None, "data[0] (k) = -1.0 is not a sample index"),
        ([math.nan] + ROW[1:], "index", None, "data[0] (k) = nan is not a sample index"),
        (ROW[:3] + [math.nan] + ROW[4:], "nan", 100, "data[3] (z) is NaN"),
        (ROW[:8] + [math.inf] + ROW[9:], "nan", 100, "data[8] (ydd) is infinite"),
        (ROW[:10] + [math.nan], "nan", 100, "data[10] (ik) is NaN"),
        (ROW[:10] + [2.0], "flag", 100, "data[10] (ik) = 2.0 is not 0 or 1"),
    ]
    for data, reason, k, text in cases:
        with pytest.raises(SampleError) as exc:
            check_p_r(data, P_R_FIELDS)
        assert (exc.value.reason, exc.value.k) == (reason, k), data
        assert str(exc.value).startswith(text), str(exc.value)


def test_check_q_r_and_sample_index():
    assert check_q_r([5.0] + [0.1] * 9) == 5
    with pytest.raises(SampleError, match="data has 9 values"):
        check_q_r([5.0] + [0.1] * 8)
    with pytest.raises(SampleError, match=r"data\[2\] is NaN"):
        check_q_r([5.0, 0.1, math.nan] + [0.1] * 7)
    assert [sample_index(v) for v in (0.0, 3.0, 3.5, -1.0, math.nan, math.inf, 1e16)] == \
        [0, 3, None, None, None, None, None]


# ------------------------------------------------------------------- /clock, /trial
def test_pace_sample_accepts_sample_times_only():
    assert pace_sample(3, 128_000_000) == 3128
    assert pace_sample(0, 0) == 0
    for sec, nsec in ((1, 10_500_000), (1, 1_500_000_000), (-1, 0), (0, 999_999_999)):
        with pytest.raises(SampleError) as exc:
            pace_sample(sec, nsec, "/x/clock")
        assert exc.value.reason == "stamp"
        assert str(exc.value).startswith(f"/x/clock: stamp {sec}.{nsec:09d} s is not a sample")
    g = pace_window("/clock")
    assert g.window == PACE_WINDOW and g.anchor_first


def test_parse_trial():
    t = parse_trial([4.0, 1000.0, 0.0, 1.0])
    assert tuple(t) == (4, 1000, 0, 1) and isinstance(t.k0, int)
    for data, reason, text in (
            ([1.0, 1000.0, 0.0], "size", "/trial: data has 3 values, expected 4 = "
                                         "[trial_id, k0, n, feedback]"),
            ([math.nan, 1000.0, 0.0, 0.0], "nan", "/trial: data[0] (trial_id) = nan is not "
                                                  "finite"),
            ([1.0, math.inf, 0.0, 0.0], "nan", "/trial: data[1] (k0) = inf is not finite"),
            ([1.0, -5.0, 0.0, 0.0], "index", "/trial: k0 = -5.0 is not an integer >= 0"),
            ([1.0, 5.0, 2.5, 0.0], "index", "/trial: n = 2.5 is not an integer >= 0")):
        with pytest.raises(SampleError) as exc:
            parse_trial(data)
        assert exc.value.reason == reason and str(exc.value) == text


def test_k0_refusal():
    assert k0_refusal(3129, 3128, -1, 100000) is None
    cond, text = k0_refusal(3128, 3832, -1, 100000, "/clock")
    assert cond == "late" and text == ("k0 = 3128 is not after the plant's current sample "
                                       "3832 (/clock): the trial would start late")
    assert k0_refusal(3128, 3128, -1, 100000)[0] == "late"
    assert k0_refusal(5000, 3000, 5000, 100000)[0] == "overlap"
    cond, text = k0_refusal(10**9, 3000, -1, 100000)
    assert cond == "future" and "more than k0_max_ahead = 100000" in text
    assert k0_refusal(103000, 3000, -1, 100000) is None


# ------------------------------------------------------------ ik_node's waits (defect 3)
def test_ik_node_waits_are_well_below_the_controllers_reference_timeout():
    """Lock-step: the controller waits reference_timeout for q_r[k]; a sample waits in
    ik_node at most seed_timeout + match_timeout while its consumer is connected."""
    from rrr_control.controller_core import REFERENCE_TIMEOUT
    from rrr_kinematics.ik_node import PARAMS
    p = {q.name: q for q in PARAMS}
    total = p["seed_timeout"].default + p["match_timeout"].default
    assert total <= REFERENCE_TIMEOUT / 2, (total, REFERENCE_TIMEOUT)
    for name in ("seed_timeout", "match_timeout"):
        assert "below controller_node.reference_timeout" in p[name].description, name
        assert "seed_timeout + match_timeout" in p[name].description, name
    assert p["q_r_subscribers"].default == ["controller_node"]
