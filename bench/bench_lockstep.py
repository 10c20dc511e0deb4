"""Lock-step speed of plant_node ↔ a controller over DDS, and real-time mode timing.

Starts rrr_sim's plant_node and rrr_common's pd_test_node (each its own process, as in
a real run; its own namespace, so other graphs on the domain do not interfere) and
lets them run ``SIM_SECONDS`` of simulated time in lock-step. The achieved rate is
samples / wall time from the first command to the last sample. The breakdown comes
from the plant's own counters (``/plant/status`` timing_us, per sample):

- step: the plant core (rrr_sim.plant.Plant.step);
- publish: packing + publishing /clock, /joint_states, /homing_sensors, /sim/* (the
  controller already works on /joint_states during the later publishes);
- wait: from the end of publishing sample k to the /tau callback of sample k: DDS both
  ways, the controller's executor and callback, the plant's take of the message;
- pd callback: the PD node's own callback (unpack, PD law, pack, publish), median.

Logs: out/bench-logs/lockstep/. The machine's load average is in the notes: the figures
are for whatever else runs on this 2-core machine at the time.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from bench import Row

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
LOGS = ROOT / "out" / "bench-logs" / "lockstep"
SIM_SECONDS = 10.0
TARGET_RATE = 3000   # [samples/s] issue #13


def _start(exe: str, ns: str, params: dict, log: Path, env: dict) -> subprocess.Popen:
    # the test-only PD node is not a console script: `python -m rrr_common.testing.pd_node`
    cmd = ([sys.executable, "-m", "rrr_common.testing.pd_node"] if exe == "pd_test_node"
           else [str(BIN / exe)])
    args = [*cmd, "--ros-args", "-r", f"__ns:={ns}"]
    for key, val in params.items():
        args += ["-p", f"{key}:={val}"]
    return subprocess.Popen(args, stdout=open(log, "wb"), stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, env=env, cwd=ROOT)


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _final_status(log: Path) -> dict:
    for line in reversed(log.read_text(errors="replace").splitlines()):
        if "finished at sample" in line and "{" in line:
            return json.loads(line[line.index("{"):])
    raise RuntimeError(f"plant_node did not finish; see {log}")


def run_pair(tag: str, plant: dict, env_extra: dict | None = None, timeout: float = 120.0):
    """(plant status, PD record) of one plant + PD run."""
    LOGS.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0",
               **(env_extra or {}))
    ns = f"/bench{os.getpid()}_{tag}"
    record = LOGS / f"{tag}_pd.npz"
    record.unlink(missing_ok=True)
    plant_log, pd_log = LOGS / f"{tag}_plant.log", LOGS / f"{tag}_pd.log"
    pd = _start("pd_test_node", ns, {"record": str(record)}, pd_log, env)
    pl = _start("plant_node", ns, plant, plant_log, env)
    try:
        pl.wait(timeout=timeout)
    finally:
        _stop(pl)
        _stop(pd)
    status = _final_status(plant_log)
    rec = dict(np.load(record)) if record.exists() else {}
    return status, rec


def rows() -> list[Row]:
    load = os.getloadavg()[0]
    n = int(round(SIM_SECONDS / 1e-3))
    s, rec = run_pair("fast", {"max_samples": n})
    rate = s["mean_rate_hz"]
    tm = s["timing_us"]
    cb = float(np.median(rec["cb_us"])) if rec else float("nan")
    note = f"{n} samples, load avg {load:.1f}"
    out = [
        Row("lock-step rate (plant + PD node, fast path)", rate, "samples/s",
            f">= {TARGET_RATE}", note),
        Row("lock-step period per sample", 1e6 / rate if rate else float("nan"), "µs", "",
            "1 / rate"),
        Row("  plant core step", tm["step"], "µs", "", "Plant.step, mean"),
        Row("  plant publish (5 topics)", tm["publish"], "µs", "", "mean"),
        Row("  wait for /tau (DDS + controller)", tm["wait"], "µs", "", "mean"),
        Row("  PD node callback", cb, "µs", "", "median, inside 'wait'"),
        Row("lock-step faults (timeouts + rejected)", s["timeouts"] + s["rejected"], "",
            "<= 0", ""),
    ]
    # the same with rclpy's SingleThreadedExecutor only (what the fast path saves)
    n_plain = n // 2
    s2, _ = run_pair("plain", {"max_samples": n_plain}, {"RRR_PLAIN_EXECUTOR": "1"})
    out.append(Row("lock-step rate, plain SingleThreadedExecutor", s2["mean_rate_hz"],
                   "samples/s", "", f"{n_plain} samples, RRR_PLAIN_EXECUTOR=1"))
    # real time: 2 s at 1 kHz wall clock
    n_rt = 2000
    s3, _ = run_pair("realtime", {"max_samples": n_rt, "mode": "realtime"})
    out += [
        Row("real-time late ticks", 100.0 * s3["late"] / n_rt, "%", "",
            f"> 0.5 ms past the slot, {n_rt} samples"),
        Row("real-time missed commands", 100.0 * s3["missed"] / n_rt, "%", "",
            "no /tau for the current sample at the tick (ZOH)"),
    ]
    return out


if __name__ == "__main__":
    for r in rows():
        print(f"{r.name:50s} {r.value:10.1f} {r.unit:10s} {r.target:8s} {r.note}")
