"""rrr_common.looptrace: blaming a late tick on a callback, the run queue or the wake-up."""
from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from rrr_common.looptrace import RUN_QUEUE, WAKE_UP, LoopTrace, SchedStat


def _trace(events, size=64):
    tr = LoopTrace(size)
    for name, t0, t1 in events:
        tr.record(tr.name_id(name), t0, t1)
    return tr


def test_the_callback_running_at_the_slot_is_blamed():
    tr = _trace([("a", 0.0, 0.1), ("ctrl /joint_states", 0.9, 1.7), ("b", 1.7, 1.75)])
    assert tr.cause(slot=1.0, now=1.8, queued_s=0.0) == "ctrl /joint_states"


def test_the_longest_of_the_callbacks_run_before_the_timer_is_blamed():
    # the loop woke at the slot and served ready subscriptions first
    tr = _trace([("x", 0.0, 0.5), ("short", 1.0, 1.1), ("long", 1.1, 1.6), ("short", 1.6, 1.7)])
    assert tr.cause(slot=1.0, now=1.7, queued_s=0.0) == "long"


def test_only_the_overlap_with_the_late_interval_counts():
    # "before" ran mostly before the slot: 0.1 s of it overlaps; "after" 0.2 s
    tr = _trace([("before", 0.0, 1.1), ("after", 1.2, 1.4)])
    assert tr.cause(slot=1.0, now=1.5, queued_s=None) == "after"


def test_no_callback_then_run_queue_or_wake_up_by_the_kernel_account():
    tr = _trace([("old", 0.0, 0.5)])
    assert tr.cause(slot=1.0, now=1.8, queued_s=0.6) == RUN_QUEUE     # waited >= half
    assert tr.cause(slot=1.0, now=1.8, queued_s=0.3) == WAKE_UP       # waited < half
    assert tr.cause(slot=1.0, now=1.8, queued_s=None) == WAKE_UP      # not known
    assert LoopTrace().cause(1.0, 1.8, 0.0) == WAKE_UP                # nothing recorded


def test_the_ring_keeps_the_last_callbacks_only():
    events = [(f"c{i}", i * 1.0, i * 1.0 + 0.9) for i in range(100)]
    tr = _trace(events, size=16)
    assert tr.n == 100
    assert tr.culprit(slot=98.5, now=99.2) == "c98"  # 0.4 s of c98, 0.2 of c99
    assert tr.culprit(slot=10.5, now=10.8) is None   # long gone from the ring
    assert tr.culprit(slot=99.95, now=100.0) is None  # idle after the last one


def test_names_get_one_id_each():
    tr = LoopTrace()
    assert tr.name_id("a") == tr.name_id("a") != tr.name_id("b")


@pytest.mark.parametrize("size", [0, 3, 100])
def test_the_ring_size_must_be_a_power_of_two(size):
    with pytest.raises(ValueError, match="power of two"):
        LoopTrace(size)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux schedstat")
def test_schedstat_sees_the_run_queue_wait_a_competitor_causes():
    """Independent check of the kernel account: this thread and a busy child on one CPU
    share it, so this thread waits on the run queue for a good part of the time it wants
    to run; alone on that CPU (no child) it hardly waits."""
    st = SchedStat()
    if not st.available:
        pytest.skip("no /proc/thread-self/schedstat")
    cpu = sorted(os.sched_getaffinity(0))[-1]
    old = os.sched_getaffinity(0)

    def busy_wait_share(seconds: float) -> float:
        q0, t0 = st.wait_s(), time.monotonic()
        while time.monotonic() - t0 < seconds:
            pass
        return (st.wait_s() - q0) / (time.monotonic() - t0)

    os.sched_setaffinity(0, {cpu})
    try:
        hog = subprocess.Popen([sys.executable, "-c",
                                f"import os; os.sched_setaffinity(0, {{{cpu}}})\n"
                                "while True: pass"])
        try:
            time.sleep(0.3)  # the child runs
            shared = busy_wait_share(1.0)
        finally:
            hog.kill()
            hog.wait()
    finally:
        os.sched_setaffinity(0, old)
    st.close()
    # CFS gives two equal CPU-bound tasks about half each: this one waits ~50 % of the
    # wall time (more with other load on that CPU); 15 % leaves room for a busy machine
    assert shared > 0.15, f"run-queue wait share {shared:.3f} with a competitor on CPU {cpu}"
    assert st.wait_s() is None and not st.available


def test_busy_time_per_callback():
    tr = _trace([("a", 0.0, 0.001), ("b", 0.001, 0.004), ("a", 0.004, 0.007)])
    assert tr.busy_us() == {"a": {"calls": 2, "mean_us": 2000.0, "max_us": 3000.0},
                            "b": {"calls": 1, "mean_us": 3000.0, "max_us": 3000.0}}
    assert list(tr.busy_us()) == ["a", "b"]  # the busiest (total time) first


def test_histogram_percentiles_match_the_exact_order_statistics_within_one_bin():
    """Against numpy's nearest-rank percentile ('inverted_cdf') of the same values: the
    histogram's is the upper edge of its bin, so 0 <= hist - exact < 1 µs; values beyond
    the span (kept exactly) give the exact order statistic."""
    import numpy as np
    from rrr_common.looptrace import LatencyHistogram
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.gamma(2.0, 60e-6, 20000),          # typical lateness
                        rng.uniform(0.5e-3, 3e-3, 300),        # late ticks
                        rng.uniform(12e-3, 40e-3, 30),         # beyond the 10 ms span
                        [-2e-6, 0.0]])                         # early / exact
    h = LatencyHistogram()
    for v in x:
        h.add(float(v))
    assert h.n == x.size and h.max == x.max()
    for p in (50.0, 99.0, 99.9, 99.95, 100.0):
        exact = float(np.percentile(np.maximum(x, 0.0), p, method="inverted_cdf"))
        got = h.percentile(p)
        if exact >= 10e-3:
            assert got == exact, p
        else:
            assert 0.0 <= got - exact < 1e-6 + 1e-15, (p, got, exact)
    s = h.summary()
    assert set(s) == {"mean", "p50", "p99", "p99.9", "max"} and s["max"] == round(x.max() * 1e6, 1)
    assert s["mean"] == pytest.approx(x.mean() * 1e6, abs=0.06)
    assert LatencyHistogram().summary() == {}
    with pytest.raises(ValueError, match="resolution"):
        LatencyHistogram(resolution=0.0)
