"""Run every benchmark module bench/bench_*.py and print one table.

Each module defines ``rows() -> list[Row]``. A row is one measured figure with its unit,
its target (a comparison string such as ">= 1e6" or "<= 20", or "" for information)
and whether the target is met. Benchmarks measure; they never fail the command unless
``--strict`` is given (shared, noisy machines: targets are read, not asserted).
"""
from __future__ import annotations

import argparse
import importlib.util
import operator
import os
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
_OPS = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt}


@dataclass
class Row:
    """One benchmark figure."""

    name: str
    value: float
    unit: str
    target: str = ""  # e.g. ">= 1000000"
    note: str = ""

    def status(self) -> str:
        if not self.target:
            return "info"
        op, ref = self.target.split()
        return "ok" if _OPS[op](self.value, float(ref)) else "MISS"


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = mod
    spec.loader.exec_module(mod)
    return mod


def _fmt(v: float) -> str:
    if v != v:
        return "nan"
    if abs(v) >= 1e5 or (0 < abs(v) < 1e-3):
        return f"{v:.3e}"
    return f"{v:.4g}"


def machine_speed() -> str:
    """The machine's speed right now, for every row of the table: one raw pinocchio rnea
    call of the arm's model (best of 5 x 2000 calls, µs) and the 1-minute load average.
    Figures from two machines compare through it (a machine twice as slow per rnea runs
    the graph about half as fast)."""
    import numpy as np
    import pinocchio as pin

    from rrr_kinematics.dynamics import Dynamics
    dyn = Dynamics()
    m, d = dyn.model, dyn.data
    q = np.array([0.3, -1.0, 0.8])
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(2000):
            pin.rnea(m, d, q, q, q)
        best = min(best, time.perf_counter() - t0)
    return f"rnea {best / 2000 * 1e6:.2f} µs, load {os.getloadavg()[0]:.1f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", default="", help="only modules whose name contains this")
    ap.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(HERE))
    rows: list[tuple[str, Row, str]] = []
    failed = False
    for path in sorted(HERE.glob("bench_*.py")):
        if args.k not in path.stem:
            continue
        speed = machine_speed()  # measured before each module: the load may change
        t0 = time.perf_counter()
        print(f"[bench] {path.stem} ... (machine: {speed})", file=sys.stderr, flush=True)
        try:
            for r in _load(path).rows():
                rows.append((path.stem[6:], r, speed))
        except Exception:  # a broken benchmark is reported as a row, the others still run
            traceback.print_exc()
            rows.append((path.stem[6:], Row("ERROR (see stderr)", float("nan"), "", ">= 0"),
                         speed))
            failed = True
        print(f"[bench] {path.stem} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    print(f"machine: {os.cpu_count()} CPUs; the machine column: one pinocchio rnea call and "
          "the load average, measured before each group")
    head = ("group", "benchmark", "value", "unit", "target", "status", "machine", "note")
    table = [head] + [(g, r.name, _fmt(r.value), r.unit, r.target, r.status(), m, r.note)
                      for g, r, m in rows]
    widths = [max(len(str(row[i])) for row in table) for i in range(len(head))]
    for i, row in enumerate(table):
        print("  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip())
        if i == 0:
            print("  ".join("-" * w for w in widths))
    missed = any(r.status() == "MISS" for _, r, _ in rows)
    return 1 if failed or (args.strict and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
