"""Learning over the node graph (docs/learning.md "Results", issue #12 item 7).

Runs the main job's learning (rrr_ilc.cli.main_job: the writing task, load rod, every
plant effect on, the identified model, lock-step, seed 0) with 10 learning trials per law
and 10 repeated trials with the learnt u (the non-reproducible floor), into
out/bench/learn/, then a PD session learning from the tip sensor (rrr-learn --learn-from
tip, 10 trials) into out/bench/learn/tip/. Rows, per law:

- the RMS reduction factor (trial 1 over trial k) of the worst joint and of the worst tip
  axis after each trial (every axis in the note; goal PD-ILC >= 30 within 6 trials);
- the trial from which every joint and tip axis stays within 1.2x of its final value;
- final error / non-reproducible floor, worst joint and tip axis (goal <= 1.2);
- H∞-ILC: final tip RMS, worst axis (goal <= 0.05 mm);
- the tip sensor: the true tip RMS (deflection included) of the last trial learnt from
  the tip sensor over the one learnt from the encoders, worst axis (goal < 1);
- the longest offline update of an 11.8 s trial (goal <= 1 s), beside the machine's speed
  (one pinocchio rnea call).

Every trial is simulated time: the RMS figures do not depend on the machine (only the
wall times do).
"""
from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
from bench import Row

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "bench" / "learn"
TRIALS, REPEAT = 10, 10
LABEL = {"pd": "PD-ILC", "hinf": "H∞-ILC"}


def _rnea_us() -> float:
    from rrr_kinematics.dynamics import Dynamics
    dyn = Dynamics()
    q = np.array([0.3, -1.0, 0.8])
    dyn.inverse_dynamics(q, q, q)
    t0 = time.perf_counter()
    for _ in range(2000):
        dyn.inverse_dynamics(q, q, q)
    return (time.perf_counter() - t0) / 2000 * 1e6


def _f(v, d=1) -> str:
    return " / ".join(f"{x:.{d}f}" for x in v)


def rows() -> list[Row]:
    from rrr_ilc.cli import learn, main_job

    shutil.rmtree(OUT, ignore_errors=True)
    t0 = time.perf_counter()
    code = main_job.main(["--out", str(OUT), "--trials", str(TRIALS), "--repeat", str(REPEAT),
                          "--seed", "0"])
    wall = time.perf_counter() - t0
    out = [Row(f"main job learning: {TRIALS} + {REPEAT} repeated trials per law (40 trials)",
               wall, "s wall", "", f"exit {code}, load avg {os.getloadavg()[0]:.1f}")]
    reps = json.loads((OUT / "report.json").read_text()) if (OUT / "report.json").exists() else {}
    for fb in ("pd", "hinf"):
        r = reps.get(fb)
        if not r or not r["trials"]:
            out.append(Row(f"{LABEL[fb]}: session", float("nan"), "", "", "no report"))
            continue
        E = np.array([t["rms_e_mrad"] for t in r["trials"]])
        T = np.array([t["tip_rms_mm"] for t in r["trials"]])
        for k in range(1, len(E)):
            rj, rt = E[0] / E[k], T[0] / T[k]
            target = ">= 30" if (fb == "pd" and k == 5) else ""
            out.append(Row(f"{LABEL[fb]}: reduction after trial {k + 1}, worst joint / tip axis",
                           float(min(rj.min(), rt.min())), "x", target,
                           f"joints {_f(rj)}, tip {_f(rt)}"))
        w = max(r["within_1_2_joint"] + r["within_1_2_tip"])
        out.append(Row(f"{LABEL[fb]}: trial from which every error is within 1.2x of its final",
                       float(w), "trial", "", f"joints {r['within_1_2_joint']}, tip "
                       f"{r['within_1_2_tip']}"))
        fl = r.get("floor")
        if fl:
            ratios = fl["joint"]["ratio"] + fl["tip"]["ratio"]
            out.append(Row(f"{LABEL[fb]}: final / non-reproducible floor, worst joint or tip axis",
                           float(max(ratios)), "ratio", "<= 1.2",
                           f"joints {_f(fl['joint']['ratio'], 2)}, tip {_f(fl['tip']['ratio'], 2)}; "
                           f"floor {_f(fl['joint']['floor'], 3)} mrad, {_f(fl['tip']['floor'], 3)} mm "
                           f"({fl['K']} trials)"))
            fin = np.asarray(fl["tip"]["final"])
        else:
            fin = T[-1]
        if fb == "hinf":
            out.append(Row("H∞-ILC: final tip RMS, worst axis", float(fin.max()), "mm", "<= 0.05",
                           f"x/y/z {_f(fin, 3)} (mean of the repeated trials)"))
        out.append(Row(f"{LABEL[fb]}: longest offline update (11.8 s trial, 3 joints)",
                       float(r["update_s_max"]), "s", "<= 1",
                       f"machine: one rnea {_rnea_us():.1f} us"))

    tip_dir = OUT / "tip"
    t0 = time.perf_counter()
    code = learn.main(["--feedback", "pd", "--trials", str(TRIALS), "--learn-from", "tip",
                       "--out", str(tip_dir), "--seed", "0", "--quiet"])
    out.append(Row(f"PD-ILC from the tip sensor: {TRIALS} trials", time.perf_counter() - t0,
                   "s wall", "", f"exit {code}"))
    tr = json.loads((tip_dir / "report.json").read_text())["trials"] if (
        tip_dir / "report.json").exists() else []
    if tr and reps.get("pd"):
        tip_true = np.asarray(tr[-1]["tip_rms_true_mm"])
        joint_true = np.asarray(reps["pd"]["trials"][-1]["tip_rms_true_mm"])
        out.append(Row("true tip RMS, learnt from the tip sensor / from the encoders, worst axis",
                       float((tip_true / joint_true).max()), "ratio", "< 1",
                       f"tip sensor {_f(tip_true, 3)} mm, encoders {_f(joint_true, 3)} mm "
                       f"(last trial each)"))
    return out
