"""The full node graph (rrr_bringup's bringup.yaml) over DDS: lock-step rate, real-time timing,
tracking errors, and where the time goes.

1. Lock-step, seed 0: home, then the writing task with PD and with H∞ (rrr-demo's
   trials); then PD again on a graph with the real-time process layout (trajectory_node
   and ik_node in processes of their own, docs/trials.md "Process layout"), and PD with
   the in-process handoff off (RRR_LOCAL_HANDOFF=0, rrr_common.handoff): the ratios of
   the rates, measured in one run, and whether the trials' arrays are identical.
   Rate = trial samples / wall time between the trial's first and last /e
   (the recorder of the trial runner is on, as in every real trial). Per-node CPU share
   during the trials from /proc/<pid>/stat (utime + stime) and the plant's own
   breakdown (step / publish / wait per sample, /plant/status timing_us).
2. Real time, seed 0: home, then a 12.5 s trial (1.5 s start-up + 5 circles of 2.2 s);
   share of samples on time = 1 − (late + missed) / samples from the plant's counters
   over the trial (late: tick > 0.5 ms past its slot; missed: no /tau for the sample at
   its tick, the previous command held). Beside it, in the same run: the machine's bare
   1 kHz loop, the same trial with the samples between the loop process's nodes going
   through DDS (RRR_LOCAL_HANDOFF=0, rrr_common.handoff), and with the loop process
   publishing synchronously (the real-time environment's RMW_FASTRTPS_PUBLICATION_MODE
   overridden).
3. RMS joint and tip errors of the two writing trials (information: the controllers'
   quality, not a speed).

Logs and bags: out/bench-logs/graph/.
"""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import yaml
from bench import Row
from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import default_config_path
from rrr_bringup.trial import TrialError, TrialRunner, TrialSpec
from rrr_bringup.trial_plan import plan_n, trajectory_params
from rrr_bringup.trial_summary import summarise

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "bench-logs" / "graph"
NS = f"/bench_graph{os.getpid()}"
TICK = os.sysconf("SC_CLK_TCK")
# 12.5 s: 1.5 s start-up segment + 5 circles of 2.2 s
TARGET_RATE = 2000   # [samples/s] lock-step, the full graph recording, a quiet 2-core machine
RT_CIRCLE = ["trajectory_node.type=circle", "trajectory_node.circle.n_circles=5",
             "trajectory_node.circle.tf=2.2"]


def _cpu_s(pid: int) -> float:
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / TICK
    except (OSError, IndexError, ValueError):
        return float("nan")


class _CpuMeter:
    """CPU seconds of every node process and this process between "start" and "end"."""

    def __init__(self, graph: Graph):
        self.graph = graph
        self.acc: dict[str, float] = {}
        self.wall = 0.0
        self._c0 = None

    def _now(self) -> dict[str, float]:
        c = {n: _cpu_s(p.pid) for n, p in self.graph.procs.items()}
        c["trial runner"] = _cpu_s(os.getpid())
        return c

    def __call__(self, event: str, _k: int) -> None:
        if event == "start":
            self._c0, self._t0 = self._now(), time.monotonic()
        elif event == "end" and self._c0 is not None:
            c1 = self._now()
            for n, v in c1.items():
                self.acc[n] = self.acc.get(n, 0.0) + v - self._c0[n]
            self.wall += time.monotonic() - self._t0
            self._c0 = None

    def shares(self) -> dict[str, float]:
        """Percent of one core per process, over the measured windows."""
        return {n: 100.0 * v / self.wall for n, v in self.acc.items()} if self.wall else {}


def _realtime_layout() -> dict:
    """bringup.yaml with the real-time process layout in both modes (trajectory_node and
    ik_node in processes of their own): the lock-step comparison row."""
    doc = yaml.safe_load(default_config_path().read_text())
    doc["processes"] = doc["processes"]["realtime"]
    return doc


def _lockstep(config=None, feedbacks=("pd", "hinf"), tag="lockstep",
              env: dict | None = None) -> tuple[list, dict, dict]:
    """The writing trial(s) in lock-step; ``env``: variables over this process's
    environment for the graph's processes."""
    g = Graph(config, mode="lockstep", seed=0, overrides=["trajectory_node.type=writing"],
              namespace=f"{NS}_{tag}", log_dir=OUT / tag / "logs", echo="none",
              env={**os.environ, **env} if env else None)
    n = plan_n(trajectory_params(g))
    meter = _CpuMeter(g)
    results = []
    with g, TrialRunner(g, progress=False) as runner:
        runner.hooks.append(meter)
        g.start(wait=False)
        for fb in feedbacks:
            r = runner.run_trial(TrialSpec("writing", fb, n=n), OUT / tag, analyse=False)
            results.append(r)
            if not r.ok:
                break
        for r in results:
            summarise(r, plots=False)
    return results, meter.shares(), _plant_timing(results[0]) if results else {}


def _same_arrays(a, b) -> bool:
    """The two trials' recorded arrays are bit-identical (NaN where nothing was recorded)."""
    from rrr_bringup.analysis import load_bag

    ta, tb = load_bag(a.bag, a.k0, a.n), load_bag(b.bag, b.k0, b.n)
    return ta.arrays.keys() == tb.arrays.keys() and all(
        np.array_equal(ta.arrays[k], tb.arrays[k], equal_nan=True) for k in ta.arrays
        if isinstance(ta.arrays[k], np.ndarray))


def _plant_timing(res) -> dict:
    from rrr_bringup.analysis import load_bag

    try:
        td = load_bag(res.bag, res.k0, res.n)
    except (ValueError, OSError):
        return {}
    sts = [v for _k, v in td.events.get("/plant/status", []) if isinstance(v, dict)]
    return sts[-1].get("timing_us", {}) if sts else {}


def _realtime(env: dict | None = None, tag: str = "realtime"):
    """(trial result or None, error text, the plant's last status); ``env``: variables
    over this process's environment for the graph's processes."""
    g = Graph(mode="realtime", seed=0, overrides=RT_CIRCLE, namespace=f"{NS}_{tag}",
              log_dir=OUT / tag / "logs", echo="none",
              env={**os.environ, **env} if env else None)
    n = plan_n(trajectory_params(g))
    with g, TrialRunner(g, progress=False, start_delay=2000) as runner:
        g.start(wait=False)
        try:
            r = runner.run_trial(TrialSpec("circle", "pd", n=n), OUT / tag,
                                 analyse=False)
            err = "" if r.ok else f"{r.status}: {r.reason}"
        except TrialError as ex:
            r, err = None, str(ex)
        last = runner.plant_statuses[-1] if runner.plant_statuses else {}
    if r is not None:
        summarise(r, plots=False)
    return r, err, last


_BASELINE = """
import os, sys, time
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
    fifo = 1
except (OSError, AttributeError):
    fifo = 0
n = int(sys.argv[1]); late = 0; worst = 0.0
nxt = time.monotonic() + 0.001
for _ in range(n):
    d = nxt - time.monotonic()
    if d > 0:
        time.sleep(d)
    b = time.monotonic() - nxt
    late += b > 0.0005
    worst = max(worst, b)
    nxt += 0.001
    if b > 0.1:
        nxt = time.monotonic() + 0.001
print(n, late, worst, fifo)
"""


def _plant_counts(r) -> dict | None:
    """The plant's counters over trial ``r`` (None without a trial)."""
    return ((r.summary or {}).get("plant") or r.meta.get("plant")) if r is not None else None


def _on_time(c: dict) -> float:
    """Share [%] of samples on time, 1 - (late + missed) / samples, from plant counters."""
    bad = c.get("late", 0) + c.get("missed", 0)
    return 100.0 * (1.0 - min(bad, c["samples"]) / c["samples"])


def _machine_baseline(n: int = 12500) -> tuple[float, str]:
    """The machine's own real-time ceiling: a bare Python 1 kHz sleep loop (no ROS, no
    work), SCHED_FIFO 50 as the graph's loop gets when permitted; share of ticks within
    0.5 ms of their slot (the plant's late threshold)."""
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", _BASELINE, str(n)], capture_output=True,
                       text=True, timeout=n / 1000 * 3 + 30)
    try:
        total, late, worst, fifo = r.stdout.split()
        total, late = int(total), int(late)
    except ValueError:
        return float("nan"), f"failed: {r.stderr.strip()[-120:]}"
    share = 100.0 * (1 - late / total)
    return share, (f"{late} of {total} ticks > 0.5 ms late, worst {float(worst) * 1e3:.1f} ms; "
                   f"{'SCHED_FIFO 50' if fifo == '1' else 'normal priority'}")


def _realtime_variant(label: str, env: dict, tag: str) -> Row:
    """One row: the real-time trial again with ``env`` over the graph's environment."""
    r, err, _last = _realtime(env, tag)
    c = _plant_counts(r)
    if r is None or not r.ok or not c or not c.get("samples"):
        return Row(label, float("nan"), "%", "", f"no trial: {err[:160]}")
    causes = dict(sorted((c.get("late_causes") or {}).items(), key=lambda kv: -kv[1])[:3])
    return Row(label, _on_time(c), "%", "",
               f"late {c.get('late')}, missed {c.get('missed')} ({c.get('missed_catch_up')} "
               f"in catch-ups); most late ticks: "
               + "; ".join(f"{k} {v}" for k, v in causes.items()))


def rows() -> list[Row]:
    shutil.rmtree(OUT, ignore_errors=True)
    OUT.mkdir(parents=True)
    load = os.getloadavg()[0]
    out: list[Row] = []
    res, shares, timing = _lockstep()
    pd = res[0] if res else None
    if pd is None or not pd.ok:
        why = pd.reason if pd is not None else "no trial"
        return [Row("full graph lock-step (writing, PD)", float("nan"), "samples/s",
                    f">= {TARGET_RATE}", f"FAILED: {why}")]
    where = ", ".join(f"{n.replace('_node', '')} {v:.0f}" for n, v in
                      sorted(shares.items(), key=lambda kv: -kv[1]))
    out.append(Row("full graph lock-step rate (writing, PD, recorded)", pd.meta["rate_hz"],
                   "samples/s", f">= {TARGET_RATE}",
                   f"quiet 2-core machine (issue #13; loaded: 1.5x real time); {pd.n} samples, "
                   f"load avg {load:.1f}"))
    if len(res) > 1 and res[1].ok:
        out.append(Row("full graph lock-step rate (writing, H∞, recorded)",
                       res[1].meta["rate_hz"], "samples/s", "", ""))
    # the same PD trial with the samples between the composed nodes going through DDS
    # (rrr_common.handoff off): the ratio in one run, and the arrays must not change
    dds, _, _ = _lockstep(None, ("pd",), "lockstep_dds", env={"RRR_LOCAL_HANDOFF": "0"})
    if dds and dds[0].ok:
        same = _same_arrays(pd, dds[0])
        out.append(Row("  the same, without the in-process handoff", dds[0].meta["rate_hz"],
                       "samples/s", "", f"{pd.meta['rate_hz'] / dds[0].meta['rate_hz']:.2f}x "
                       "slower than with it; results " + ("bit-identical" if same else "DIFFER")))
    else:
        why = dds[0].reason if dds else "no trial"
        out.append(Row("  the same, without the in-process handoff", float("nan"),
                       "samples/s", "", f"FAILED: {why}"))
    alt, alt_shares, _ = _lockstep(_realtime_layout(), ("pd",), "lockstep_rt_layout")
    if alt and alt[0].ok:
        same = _same_arrays(pd, alt[0])
        where_alt = ", ".join(f"{n.replace('_node', '')} {v:.0f}" for n, v in
                              sorted(alt_shares.items(), key=lambda kv: -kv[1]))
        out.append(Row("  the same, real-time layout (reference nodes alone)",
                       alt[0].meta["rate_hz"], "samples/s", "",
                       f"{pd.meta['rate_hz'] / alt[0].meta['rate_hz']:.2f}x slower than the "
                       f"lock-step layout; CPU % {where_alt}; results "
                       + ("bit-identical" if same else "DIFFER")))
    else:
        why = alt[0].reason if alt else "no trial"
        out.append(Row("  the same, real-time layout (reference nodes alone)", float("nan"),
                       "samples/s", "", f"FAILED: {why}"))
    out.append(Row("  CPU % of one core per process during the trials", sum(shares.values()),
                   "% total", "", where))
    if timing:
        out.append(Row("  plant per sample: step / publish / wait", timing.get("wait", 0.0),
                       "µs wait", "", f"step {timing.get('step')} µs, publish "
                       f"{timing.get('publish')} µs (5 topics, every subscriber), wait "
                       f"{timing.get('wait')} µs (DDS + controller)"))
    for r in res:
        if not r.ok:
            continue
        s = r.summary
        lab = {"pd": "PD", "hinf": "H∞"}[r.spec.feedback]
        je, te = s["joint_error"]["rms"], s["tip_error"]["rms"]
        out.append(Row(f"writing task joint RMS e1/e2/e3, {lab}", max(je) * 1e3, "mrad max",
                       "", "/".join(f"{v * 1e3:.3f}" for v in je) + " mrad"))
        out.append(Row(f"writing task tip RMS x/y/z, {lab}", s["tip_error"]["rms_norm"] * 1e3,
                       "mm |.|", "", "/".join(f"{v * 1e3:.3f}" for v in te) + " mm"))
    base, base_note = _machine_baseline()
    out.append(Row("machine: bare 1 kHz sleep loop, ticks on time (12.5 s)", base, "%", "",
                   base_note + " (the ceiling of the row below)"))
    rt, err, last = _realtime()
    pc = _plant_counts(rt)
    if rt is not None and rt.ok and pc and pc.get("samples"):
        share = _on_time(pc)
        tm = last.get("timing_us") or {}
        tl, ans = tm.get("tick_late") or {}, tm.get("answer") or {}
        where = (f"; tick lateness p50 {tl.get('p50')} / p99 {tl.get('p99')} / max "
                 f"{tl.get('max')} µs, sample -> /tau p50 {ans.get('p50')} / p99 "
                 f"{ans.get('p99')} µs") if tl else ""
        out.append(Row("real-time samples on time (12.5 s trial)", share, "%", ">= 99.9",
                       f"{pc['samples']} samples: late {pc.get('late')}, missed "
                       f"{pc.get('missed')} ({pc.get('missed_catch_up')} in catch-ups after "
                       f"a late tick), timeouts {pc.get('timeouts')}{where}"))
    else:
        note = f"no trial: {err[:160]}"
        v = float("nan")
        if last.get("samples"):  # the plant's counters over what did run (homing)
            v = _on_time(last)
            note += (f"; over the {last['samples']} samples that ran: late {last.get('late')},"
                     f" missed {last.get('missed')}, timeouts {last.get('timeouts')}")
        out.append(Row("real-time samples on time (12.5 s trial)", v, "%", ">= 99.9", note))
    # over the trial; without one, over what ran (the plant's last status)
    causes = (pc or {}).get("late_causes") if pc and rt is not None and rt.ok \
        else last.get("late_causes")
    if causes is not None:
        causes = dict(sorted(causes.items(), key=lambda kv: -kv[1]))
        out.append(Row("  late ticks by cause (rrr_common.looptrace)", sum(causes.values()),
                       "ticks", "", "; ".join(f"{c} {v}" for c, v in causes.items())
                       or "none late"))
    busy = last.get("loop_us") or {}
    if busy:
        top = list(busy.items())[:5]
        out.append(Row("  loop thread: busiest callbacks (mean per call)", top[0][1]["mean_us"],
                       "µs", "", "; ".join(f"{c} {v['mean_us']:.0f} µs x {v['calls']}"
                                           for c, v in top)))
    # the same trial without the in-process handoff (rrr_common.handoff: plant, controller
    # and homing hand their samples over through DDS) and with the loop's writers
    # publishing synchronously (as before the real-time environment,
    # rrr_bringup.graph.REALTIME_ENV): the share each way, in the same run
    for label, env, tag in (
            ("  the same, without the in-process handoff", {"RRR_LOCAL_HANDOFF": "0"},
             "realtime_dds"),
            ("  the same, the loop publishing synchronously",
             {"RMW_FASTRTPS_PUBLICATION_MODE": "SYNCHRONOUS"}, "realtime_sync")):
        out.append(_realtime_variant(label, env, tag))
    return out


if __name__ == "__main__":
    for r in rows():
        print(r)
