"""Where a late real-time tick comes from: the loop's recent callbacks (ROS-free core).

The fast spin loop (:mod:`rrr_common.node`) serves every hot subscription and timer of the
process in one thread, one callback at a time. A 1 kHz tick that runs late was held up by
one of three things, and :meth:`LoopTrace.cause` tells which:

1. **a callback** of the same loop was running when the tick fell due (its slot), or the
   loop, woken up, ran other ready callbacks before the timer (the loop serves ready
   subscriptions first): the cause is that callback, named ``<node> <topic or timer>``,
   or ``executor`` for the periodic drain (parameter services, QoS events, the other
   subscriptions);
2. **another thread or process held the core**: the loop thread was runnable but waited
   on the CPU's run queue for most of the lateness (the kernel's own account of it,
   ``/proc/thread-self/schedstat``, 2nd field): ``run queue`` (a higher or equal
   SCHED_FIFO thread, e.g. one of the process's own DDS threads, which inherit its
   priority, or a normal one when the loop is not real-time);
3. neither: the thread was not running and not waiting for the CPU, so the timer woke it
   late (kernel timer slack, an interrupt, a virtual CPU that was descheduled by its
   host): ``wake-up``.

The trace is a fixed ring of the last ``size`` callbacks (name id, start, end) in
``time.monotonic()`` seconds; recording one costs two list stores.
"""
from __future__ import annotations

import math
import os

import numpy as np

RUN_QUEUE = "run queue"
WAKE_UP = "wake-up"
EXECUTOR = "executor"

SCHEDSTAT = "/proc/thread-self/schedstat"


class SchedStat:
    """The calling thread's run-queue wait [s] so far (Linux schedstat; None elsewhere).

    Opened once per thread that reads it (a pread of an open procfs file, ~2 µs)."""

    def __init__(self, path: str = SCHEDSTAT):
        try:
            self._fd = os.open(path, os.O_RDONLY)
            self.wait_s()
        except (OSError, ValueError, IndexError):
            self._fd = None

    @property
    def available(self) -> bool:
        return self._fd is not None

    def wait_s(self) -> float | None:
        if self._fd is None:
            return None
        return int(os.pread(self._fd, 128, 0).split()[1]) * 1e-9

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class LoopTrace:
    """The last ``size`` callbacks of a spin loop; blames a late tick on one of them, the
    run queue or the wake-up (module doc)."""

    def __init__(self, size: int = 64):
        if size < 1 or size & (size - 1):
            raise ValueError(f"LoopTrace size must be a power of two >= 1, got {size}")
        self.size = size
        self._mask = size - 1
        self.names: list[str] = []
        self._ids: dict[str, int] = {}
        self.who = [0] * size
        self.t0 = [0.0] * size
        self.t1 = [0.0] * size
        self.n = 0   # callbacks recorded so far
        self.calls: list[int] = []     # per name id: callbacks run
        self.busy: list[float] = []    # per name id: their total time [s]
        self.longest: list[float] = [] # per name id: the longest call [s]

    def name_id(self, name: str) -> int:
        """A small integer for ``name`` (what :meth:`record` takes)."""
        i = self._ids.get(name)
        if i is None:
            i = self._ids[name] = len(self.names)
            self.names.append(name)
            self.calls.append(0)
            self.busy.append(0.0)
            self.longest.append(0.0)
        return i

    def record(self, who: int, t0: float, t1: float) -> None:
        """Callback ``who`` (a :meth:`name_id`) ran from t0 to t1 [s, monotonic]."""
        j = self.n & self._mask
        self.who[j], self.t0[j], self.t1[j] = who, t0, t1
        self.n += 1
        self.calls[who] += 1
        d = t1 - t0
        self.busy[who] += d
        if d > self.longest[who]:
            self.longest[who] = d

    def busy_us(self) -> dict[str, dict]:
        """Per callback name: ``calls``, ``mean_us`` (its mean duration) and ``max_us``
        (its longest call) since start, the busiest first: where the loop thread's time
        goes."""
        rows = sorted(((self.busy[i], self.calls[i], self.longest[i], name)
                       for i, name in enumerate(self.names) if self.calls[i]), reverse=True)
        return {name: {"calls": c, "mean_us": round(b / c * 1e6, 1),
                       "max_us": round(m * 1e6, 1)} for b, c, m, name in rows}

    def culprit(self, slot: float, now: float) -> str | None:
        """The callback that held the loop the longest between ``slot`` (when the tick
        fell due) and ``now`` (when it ran); None if none ran then (or the ring no longer
        reaches back to ``slot``). The running tick itself is not in the ring yet (a
        callback is recorded when it returns); the previous one is, and is the culprit
        when it overran the slot."""
        best, best_d = None, 0.0
        m = min(self.n, self.size)
        for back in range(1, m + 1):
            j = (self.n - back) & self._mask
            t0, t1 = self.t0[j], self.t1[j]
            if t1 <= slot:
                break  # the ring is in time order: everything older ended before the slot
            d = min(t1, now) - max(t0, slot)
            if d > best_d:
                best, best_d = self.who[j], d
        return None if best is None else self.names[best]

    def cause(self, slot: float, now: float, queued_s: float | None) -> str:
        """What made a tick due at ``slot`` run at ``now`` (module doc): the callback that
        held the loop longest in between; else ``run queue`` if the thread waited for the
        CPU for at least half the lateness (``queued_s``: its run-queue wait over the
        interval, None if unknown), else ``wake-up``."""
        name = self.culprit(slot, now)
        if name is not None:
            return name
        if queued_s is not None and queued_s >= 0.5 * (now - slot):
            return RUN_QUEUE
        return WAKE_UP


class LatencyHistogram:
    """Percentiles of a latency [s] recorded once per tick, cheap enough for a 1 kHz loop.

    Bins of ``resolution`` (1 µs) up to ``span`` (10 ms); a longer value is kept exactly.
    :meth:`add` is one index and one increment; :meth:`summary` one cumulative sum over
    the bins (~30 µs). (Percentiles of a ring of the last 32768 values by ``np.percentile``
    took 2.2 ms per status, every 0.1 s in the real-time loop: 8-11 % of its late ticks.)
    A percentile is the upper edge of the bin it falls in: at most ``resolution`` above the
    exact order statistic, never below it."""

    def __init__(self, resolution: float = 1e-6, span: float = 10e-3):
        if not (resolution > 0 and span > resolution):
            raise ValueError(f"LatencyHistogram: need 0 < resolution < span, got "
                             f"{resolution!r}, {span!r}")
        self.resolution = resolution
        self._scale = 1.0 / resolution
        self.nbins = int(round(span / resolution))
        self.counts = np.zeros(self.nbins, dtype=np.int64)
        self.over: list[float] = []   # values >= span, exact
        self.n = 0
        self.max = 0.0
        self.total = 0.0              # the sum of the values (the mean)

    def add(self, x: float) -> None:
        """One value [s] (negative ones count as 0)."""
        i = int(x * self._scale)
        if i < self.nbins:
            self.counts[i if i > 0 else 0] += 1
        else:
            self.over.append(x)
        if x > self.max:
            self.max = x
        self.total += x
        self.n += 1

    def percentile(self, p: float, _cum=None) -> float:
        """The p-th percentile [s] (0 < p <= 100; NaN if empty), see the class doc."""
        if self.n == 0:
            return math.nan
        rank = max(1, math.ceil(p / 100.0 * self.n))  # the rank-th smallest value
        cum = np.cumsum(self.counts) if _cum is None else _cum
        if rank <= cum[-1]:
            return (int(np.searchsorted(cum, rank)) + 1) * self.resolution
        return sorted(self.over)[rank - int(cum[-1]) - 1]

    def summary(self, scale: float = 1e6) -> dict:
        """{mean, p50, p99, p99.9, max} in units of 1/``scale`` s (µs by default),
        rounded to 0.1; {} if empty."""
        if self.n == 0:
            return {}
        out = {"mean": round(self.total / self.n * scale, 1)}
        cum = np.cumsum(self.counts)  # once for the three
        out |= {key: round(self.percentile(p, cum) * scale, 1)
               for key, p in (("p50", 50.0), ("p99", 99.0), ("p99.9", 99.9))}
        out["max"] = round(self.max * scale, 1)
        return out
