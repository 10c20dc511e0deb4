"""The sample gate (rrr_common.samples, issue #8): which messages belong to a node's sample
stream. Checked against an independent expectation (a history-based restatement of the
rule, written here from the specification, not from the gate's incremental state), on
hand-made scenarios (the tester's 1e6-ahead NaN, repeated 50 times; a genuine jump;
duplicates of sample 0) and on random mixtures; plus the mapping of rrr_common.msgs
validation errors to reasons, the texts, ROS-freeness and the per-sample cost."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from rrr_common import samples as S
from rrr_common.samples import (ACCEPT, DUPLICATE, REJECT, RESYNCED, SampleGate, reason_of)

VERDICT = {ACCEPT: "accept", DUPLICATE: "duplicate", RESYNCED: "resync", REJECT: None}


def expected(ks, max_jump, resync):
    """The rule, restated over the whole history: returns (verdicts, k_last after each).

    accepted: every sample accepted so far; beyond: the samples beyond the window since
    the last accepted one. A sample beyond the window is taken when it and the resync - 1
    beyond-window samples before it are consecutive integers."""
    verdicts, lasts = [], []
    accepted: list[int] = []
    beyond: list[int] = []
    for k in ks:
        if k < 0:
            v = "index"
        elif not accepted:
            v = "accept"
        elif k == accepted[-1]:
            v = "duplicate"
        elif k < accepted[-1]:
            v = "past"
        elif k - accepted[-1] <= max_jump:
            v = "accept"
        else:
            beyond.append(k)
            tail = beyond[-resync:]
            run = len(tail) == resync and tail == list(range(tail[0], tail[0] + resync))
            v = "resync" if run else "future"
        if v in ("accept", "resync"):
            accepted.append(k)
            beyond = []
        verdicts.append(v)
        lasts.append(accepted[-1] if accepted else -1)
    return verdicts, lasts


def run_gate(ks, max_jump=S.MAX_JUMP, resync=S.RESYNC, gate=None):
    g = gate or SampleGate("/joint_states", max_jump, resync)
    verdicts, lasts = [], []
    for k in ks:
        r = g.admit(k)
        verdicts.append(VERDICT[r] or g.reason)
        lasts.append(g.k_last)
    return g, verdicts, lasts


def check(ks, max_jump=S.MAX_JUMP, resync=S.RESYNC):
    g, v, last = run_gate(ks, max_jump, resync)
    ev, elast = expected(ks, max_jump, resync)
    assert v == ev
    assert last == elast
    for reason in ("past", "future", "index"):
        assert g.rejected[reason] == ev.count(reason), reason
    assert g.duplicates == ev.count("duplicate") and g.resyncs == ev.count("resync")
    assert g.accepted == ev.count("accept") + ev.count("resync")
    return g, v


# ------------------------------------------------------------------------ scenarios
def test_a_clean_lockstep_stream_is_accepted_with_its_duplicates():
    ks = [0, 0, 0] + list(range(1, 2000))  # the plant republishes sample 0 at start
    g, v = check(ks)
    assert v[:3] == ["accept", "duplicate", "duplicate"] and set(v[3:]) == {"accept"}
    assert g.k_last == 1999 and g.total() == 0


def test_a_foreign_sample_far_ahead_never_moves_the_stream_once_or_repeated():
    k_now = 4654
    bad = k_now + 1_000_000
    for repeats in (1, 50):
        ks = list(range(k_now + 1)) + [bad] * repeats + list(range(k_now + 1, k_now + 100))
        g, v = check(ks)
        assert v.count("future") == repeats and g.rejected["future"] == repeats
        assert g.k_last == k_now + 99 and g.resyncs == 0
        # interleaved with the real stream, too
        ks = list(range(k_now + 1))
        for k in range(k_now + 1, k_now + 60):
            ks += [bad, k]
        g, v = check(ks)
        assert g.k_last == k_now + 59 and g.rejected["future"] == 59 and g.resyncs == 0


def test_a_genuine_jump_is_taken_after_resync_consecutive_samples():
    ks = list(range(100)) + [5000, 5001, 5002, 5003]
    g, v = check(ks)
    assert v[100:] == ["future", "future", "resync", "accept"]
    assert g.k_last == 5003 and g.resyncs == 1 and g.k_before == 99
    g, _, _ = run_gate(list(range(100)) + [5000, 5001, 5002])
    assert g.resync_text() == ("/joint_states: the stream jumped from sample 99 to 5002 (3 "
                               "consecutive samples beyond the window of 100); following it")
    # a foreign message between the jump's samples restarts the count; old samples and
    # duplicates do not break it
    ks = list(range(100)) + [5000, 9_000_000, 5001, 5002, 5003]
    _, v = check(ks)
    assert v[100:] == ["future", "future", "future", "future", "resync"]
    ks = list(range(100)) + [5000, 50, 99, 5001, 5002]
    _, v = check(ks)
    assert v[100:] == ["future", "past", "duplicate", "future", "resync"]
    # a consecutive run interrupted by a real sample starts over
    ks = list(range(100)) + [5000, 5001, 100, 5002, 5003]
    _, v = check(ks)
    assert v[100:] == ["future", "future", "accept", "future", "future"]


def test_an_announced_jump_is_taken_at_its_first_sample():
    """expect(k0): a trial's streams start at its k0 thousands of samples later; every
    sample of the new run counts, the first included (before: the first resync - 1 were
    rejected and a second trial was incomplete)."""
    g = SampleGate("/q_r", max_jump=1000)
    for k in range(3128, 3200):
        g.admit(k)
    g.expect(21173)
    assert [VERDICT[g.admit(k)] for k in (21173, 21174, 21175)] == ["resync", "accept",
                                                                    "accept"]
    assert g.k_last == 21175 and g.resyncs == 1 and g.k_before == 3199
    # the announcement is used once, and only within [k0, k0 + max_jump]
    g.expect(40000)
    assert g.admit(39999) == REJECT and g.reason == "future"    # before the announced k0
    assert g.admit(41001) == REJECT and g.reason == "future"    # beyond k0 + max_jump
    assert VERDICT[g.admit(41000)] == "resync"
    assert g.admit(60000) == REJECT                              # no announcement left
    # within the window the announcement changes nothing; it cannot make a past sample new
    g.expect(41005)
    assert VERDICT[g.admit(41001)] == "accept" and g.admit(30000) == REJECT
    with pytest.raises(ValueError, match="expect"):
        g.expect(-1)


def test_window_edges_past_and_negative():
    g, v = check([10, 10 + S.MAX_JUMP, 10 + 2 * S.MAX_JUMP + 1, 9, -1, 10 + S.MAX_JUMP])
    assert v == ["accept", "accept", "future", "past", "index", "duplicate"]
    g, v = check([5, 7, 6, 8], max_jump=2)
    assert v == ["accept", "accept", "past", "accept"]
    # the first sample anchors wherever it is; before it nothing is past
    g, v = check([123456, 123457])
    assert v == ["accept", "accept"]


def test_malformed_rejections_change_nothing():
    g = SampleGate("/ns/joint_states")
    for k in range(10):
        g.admit(k)
    g.admit(5000)
    g.admit(5001)  # two of a resync run
    for reason in ("nan", "size", "index", "names"):
        assert g.reject(reason, "position[1] (joint2)", "is NaN", k=5002) == REJECT
    assert g.k_last == 9 and g.counts() == {"nan": 1, "size": 1, "index": 1, "names": 1,
                                            "past": 0, "future": 2}
    assert g.admit(5002) == RESYNCED  # the run went on through the malformed ones
    with pytest.raises(ValueError, match="unknown rejection reason"):
        g.reject("weird", "x", "y")


@pytest.mark.parametrize("seed", range(6))
def test_random_mixtures_match_the_expectation(seed):
    rng = np.random.default_rng(seed)
    max_jump = int(rng.choice([1, 3, 100]))
    resync = int(rng.choice([2, 3, 5]))
    ks, k = [], int(rng.integers(0, 1000))
    foreign = int(rng.integers(10**5, 10**7))
    for _ in range(3000):
        u = rng.random()
        if u < 0.70:
            k += 1
            ks.append(k)
        elif u < 0.75:
            ks.append(k)                                   # duplicate
        elif u < 0.82:
            ks.append(foreign)                             # the same foreign message
        elif u < 0.86:
            ks.append(int(rng.integers(0, 10**7)))         # random foreign ones
        elif u < 0.90:
            ks.append(k - int(rng.integers(1, 50)))        # old ones
        elif u < 0.93:
            ks.append(k + int(rng.integers(1, 3 * max_jump + 2)))  # near-future ones
        elif u < 0.95:
            k += int(rng.integers(max_jump + 1, 10**4))    # a genuine jump
            for j in range(resync + int(rng.integers(0, 3))):
                ks.append(k + j)
            k += resync
        elif u < 0.96:
            ks.append(-int(rng.integers(1, 1000)))
        else:
            k += int(rng.integers(2, max_jump + 1))        # a small gap
            ks.append(k)
    check(ks, max_jump, resync)


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="resync must be a whole number >= 2"):
        SampleGate("/x", resync=1)
    with pytest.raises(ValueError, match="max_jump"):
        SampleGate("/x", max_jump=0)


# ------------------------------------------------------------------- texts, reasons
def test_texts_name_topic_field_and_k():
    g = SampleGate("/ns/joint_states")
    g.admit(4654)
    g.admit(1_004_654)
    assert g.text() == ("/ns/joint_states: header.stamp (k) = 1004654 is 1000000 samples ahead "
                        "of the stream (latest sample 4654, window 100; a jump is taken after "
                        "3 consecutive samples); rejected")
    g.admit(17)
    assert g.text() == ("/ns/joint_states: header.stamp (k) = 17 is behind the stream (latest "
                        "sample 4654); rejected")
    g.reject("nan", "position[0] (joint1)", "is NaN", k=1_004_654)
    assert g.text() == "/ns/joint_states: position[0] (joint1) is NaN (sample 1004654); rejected"
    h = SampleGate("/ns/homing_sensors", k_field="data[0]")
    h.admit(3)
    h.admit(1)
    assert h.text().startswith("/ns/homing_sensors: data[0] (k) = 1 is behind")


def test_reasons_of_the_validation_errors_of_rrr_common_msgs():
    from rrr_common import topics as T
    from rrr_common.msgs import MessageError, unpack_array, unpack_joint_state, JointStatePacker
    from std_msgs.msg import Float64MultiArray

    def err(fn, *a, **kw):
        with pytest.raises(MessageError) as ei:
            fn(*a, **kw)
        return ei.value

    def arr(values):
        m = Float64MultiArray()
        m.data = [float(v) for v in values]
        return m

    cases = [
        (err(unpack_array, arr([1, 2, 3]), T.TAU), "size"),
        (err(unpack_array, arr([1, 2, float("nan"), 3]), T.TAU), "nan"),
        (err(unpack_array, arr([1, 2, float("-inf"), 3]), T.TAU), "nan"),
        (err(unpack_array, arr([float("nan"), 2, 1, 3]), T.TAU), "nan"),
        (err(unpack_array, arr([float("inf"), 2, 1, 3]), T.TAU), "nan"),
        (err(unpack_array, arr([-1, 2, 1, 3]), T.TAU), "index"),
        (err(unpack_array, arr([1.5, 2, 1, 3]), T.TAU), "index"),
    ]
    pk = JointStatePacker()
    m = pk.pack(7, [0.0, float("nan"), 0.0])
    cases.append((err(unpack_joint_state, m), "nan"))
    m = pk.pack(7, [0.0, 0.0, 0.0])
    m.header.stamp.nanosec += 1
    cases.append((err(unpack_joint_state, m), "index"))
    m = JointStatePacker().pack(7, [0.0, 0.0, 0.0])
    m.position = [0.0, 0.0]
    cases.append((err(unpack_joint_state, m), "size"))
    m = JointStatePacker(names=("a", "b", "c")).pack(7, [0.0, 0.0, 0.0])
    cases.append((err(unpack_joint_state, m), "names"))
    for ex, want in cases:
        assert reason_of(ex.field, str(ex)) == want, str(ex)
        g = SampleGate(ex.topic)
        g.reject_error(ex)
        assert g.rejected[want] == 1 and g.k == ex.k
        assert g.text() == f"{ex}" + (f" (sample {ex.k})" if ex.k is not None else "") \
            + "; rejected", g.text()


# ---------------------------------------------------------------------- properties
def test_the_gate_is_ros_free():
    code = "import sys, rrr_common.samples; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)  # a hang guard, not a speed requirement
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


