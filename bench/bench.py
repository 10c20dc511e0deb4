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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", default="", help="only modules whose name contains this")
    ap.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(HERE))
    rows: list[tuple[str, Row]] = []
    failed = False
    for path in sorted(HERE.glob("bench_*.py")):
        if args.k not in path.stem:
            continue
        t0 = time.perf_counter()
        print(f"[bench] {path.stem} ...", file=sys.stderr, flush=True)
        try:
            for r in _load(path).rows():
                rows.append((path.stem[6:], r))
        except Exception:  # a broken benchmark is reported as a row, the others still run
            traceback.print_exc()
            rows.append((path.stem[6:], Row("ERROR (see stderr)", float("nan"), "", ">= 0")))
            failed = True
        print(f"[bench] {path.stem} done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    head = ("group", "benchmark", "value", "unit", "target", "status", "note")
    table = [head] + [(g, r.name, _fmt(r.value), r.unit, r.target, r.status(), r.note) for g, r in rows]
    widths = [max(len(str(row[i])) for row in table) for i in range(len(head))]
    for i, row in enumerate(table):
        print("  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip())
        if i == 0:
            print("  ".join("-" * w for w in widths))
    missed = any(r.status() == "MISS" for _, r in rows)
    return 1 if failed or (args.strict and missed) else 0


if __name__ == "__main__":
    sys.exit(main())
