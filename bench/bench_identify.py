"""Identification over the node graph (docs/identification.md, issue #10 item 8), per load.

Runs ``rrr-identify --all-loads`` (lock-step, seed 0, the packaged exciting trajectory and
identify.yaml) into out/bench/identify/, with the writing-task validation, and reports per
load:

- trials until every significant base parameter is within 2 % of the plant's true value
  (goal <= 5; the source's arm needed 8);
- the final relative error of the worst significant base parameter (every parameter's
  final error is in out/bench/identify/<load>/report.md);
- the identified model's torque prediction on the writing task against the applied torque,
  NRMSE per joint (goal <= 5 %);
- the writing task with PD computed torque: true tip RMS (x/y/z) with the identified model
  over the one with the plant's true model, worst axis (goal <= 1.1), and the nominal
  model's ratio beside it.

Every trial is simulated time (lock-step): the figures do not depend on the machine; the
wall time of the whole run (info) does, with the machine's lock-step rate beside it.
"""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
from bench import Row
from rrr_common.protocol import LOAD_CASES

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "bench" / "identify"


def rows() -> list[Row]:
    from rrr_ilc.cli import identify
    from rrr_ilc.identify_report import relative_error

    shutil.rmtree(OUT, ignore_errors=True)
    t0 = time.perf_counter()
    code = identify.main(["--all-loads", "--out", str(OUT), "--seed", "0", "--quiet"])
    wall = time.perf_counter() - t0
    out = [Row("rrr-identify --all-loads (3 sessions + 9 validation trials)", wall, "s wall", "",
               f"exit {code}, load avg {os.getloadavg()[0]:.1f}")]
    for load in LOAD_CASES:
        path = OUT / load / "report.json"
        if not path.exists():
            out.append(Row(f"{load}: session", float("nan"), "", ">= 0", "no report (see stderr)"))
            continue
        r = json.loads(path.read_text())
        truth = np.asarray(r["truth"])
        sig = np.asarray(r["significant"])
        rel = np.abs(relative_error(r["estimates"][-1], truth))
        tt = r["trials_to_tolerance"]
        worst_i = int(np.flatnonzero(sig)[np.argmax(rel[sig])])
        out.append(Row(f"{load}: trials until every significant parameter within 2 %",
                       float(tt) if tt is not None else float("nan"), "trials", "<= 5",
                       f"{int(sig.sum())} of {len(sig)} significant; {len(r['trials'])} trials run"
                       + ("" if tt is not None else "; not reached")))
        out.append(Row(f"{load}: worst significant final error", rel[worst_i] * 100, "%", "<= 2",
                       f"{r['names'][worst_i]}"))
        med = float(np.median(rel[sig]) * 100)
        out.append(Row(f"{load}: median significant final error", med, "%", "", ""))
        val = r.get("validation")
        if not val:
            continue
        nr = np.asarray(val["torque"]["nrmse"]) * 100
        floor = np.asarray(val.get("truth_nrmse") or [np.nan] * 3) * 100
        choice = r.get("model_choice")
        for j in range(3):
            out.append(Row(f"{load}: writing torque NRMSE joint {j + 1}", nr[j], "%", "<= 5",
                           f"model {choice or 'none accepted'}; the true parameters' {floor[j]:.1f} %"))
        if not val["identified"].get("tip_error_true") and not val["identified"].get("tip_error"):
            out.append(Row(f"{load}: writing tip RMS identified / true model (worst axis)",
                           float("nan"), "ratio", "<= 1.1",
                           f"not run: {r.get('model_problem') or 'no model accepted'}"))
            continue
        tips = {m: np.asarray((val[m].get("tip_error_true") or val[m]["tip_error"])["rms"])
                for m in ("nominal", "identified", "plant_truth")}
        ratio = tips["identified"] / tips["plant_truth"]
        out.append(Row(f"{load}: writing tip RMS identified / true model (worst axis)",
                       float(ratio.max()), "ratio", "<= 1.1",
                       "identified " + "/".join(f"{x * 1e3:.3f}" for x in tips["identified"])
                       + " mm, true " + "/".join(f"{x * 1e3:.3f}" for x in tips["plant_truth"])
                       + " mm, nominal " + "/".join(f"{x * 1e3:.3f}" for x in tips["nominal"])
                       + f" mm (nominal/true {float((tips['nominal'] / tips['plant_truth']).max()):.2f})"))
    return out
