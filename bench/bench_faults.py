"""The fault suites' counts (issue #13 item 3-4; docs/faults.md).

Runs the two fault suites over real DDS, as CI does, and counts their cases from pytest's
JUnit report (out/bench/faults/junit.xml):

- message faults, tests/integration/test_fault_injection.py: a NaN, an Inf, a wrong size,
  a past / future / duplicate sample index and a 10x flood on every topic a node subscribes
  to; a case passes when the message was rejected and counted by every subscriber, named
  in a throttled log line, and never reached /tau (docs/faults.md "Cases");
- process faults, tests/integration/test_process_faults.py: every process killed mid-trial
  (SIGKILL, SIGTERM), a stalled plant, the runner killed, Ctrl-C in every phase; a case
  passes when it ended in the state docs/faults.md "Process faults" states for it.

Rows per suite: the cases tried, those that behaved as designed (passed), the failures
(failed or errored; skipped ones are counted apart: the suites skip none). Each case's
measured outcome is in out/test-logs/<suite>/outcomes.md.
"""
from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from bench import Row

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "bench" / "faults"
SUITES = {"message faults": "tests/integration/test_fault_injection.py",
          "process faults": "tests/integration/test_process_faults.py"}


def _counts(junit: Path) -> dict[str, int]:
    """tests / failures / errors / skipped summed over the report's test suites."""
    root = ET.parse(junit).getroot()
    suites = [root] if root.tag == "testsuite" else list(root.iter("testsuite"))
    keys = ("tests", "failures", "errors", "skipped")
    return {k: sum(int(s.get(k, 0)) for s in suites) for k in keys}


def rows() -> list[Row]:
    OUT.mkdir(parents=True, exist_ok=True)
    out = []
    for label, path in SUITES.items():
        junit = OUT / (Path(path).stem + ".xml")
        junit.unlink(missing_ok=True)
        log = OUT / (Path(path).stem + ".log")
        with open(log, "w") as f:
            r = subprocess.run([sys.executable, "-m", "pytest", path, "-q", "-p",
                                "no:cacheprovider", f"--junitxml={junit}"], cwd=ROOT,
                               stdout=f, stderr=subprocess.STDOUT, env=os.environ.copy())
        if not junit.exists():
            raise RuntimeError(f"{path}: pytest wrote no report (exit {r.returncode}; "
                               f"see {log})")
        c = _counts(junit)
        bad = c["failures"] + c["errors"]
        ran = c["tests"] - c["skipped"]
        where = f"{path}; outcomes: out/test-logs/{Path(path).stem}/outcomes.md"
        out += [
            Row(f"{label}: cases tried", c["tests"], "cases", note=where),
            Row(f"{label}: as designed", ran - bad, "cases", f">= {c['tests']}",
                note="rejected and counted / ended as documented" + (
                    f"; {c['skipped']} skipped" if c["skipped"] else "")),
            Row(f"{label}: failures", bad, "cases", "<= 0",
                note=f"log: {log.relative_to(ROOT)}" if bad else ""),
        ]
    return out
