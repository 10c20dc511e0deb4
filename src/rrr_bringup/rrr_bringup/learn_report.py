"""The report of a learning session (rrr-learn, docs/learning.md), from its folder alone:
the manifest, the e_k files (taken from the bags) and the trials' summaries (the tip
errors: from the encoders through the forward kinematics, and the plant's true tip for
evaluation). ROS-free.

    report.md, report.json          RMS per trial, reduction factors, trial within 1.2x of
                                    the final value, the guard's decisions
    rms_per_trial.png               joint and tip RMS over the trials (log scale)
    errors_time.png                 e of trials 1, 2 and the last, per joint (left) and
                                    their auto power spectra (Welch, right)
    u_learnt.png                    the feedforward of the last trial, per joint
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rrr_ilc.learning_analysis import spectra

from rrr_common.protocol import Ts as TS


def _ok(manifest: dict) -> list[dict]:
    return [t for t in manifest["trials"] if t["status"] == "ok"]


def within(values, factor: float = 1.2) -> int | None:
    """1-based index of the first trial from which every later value stays within
    ``factor`` of the last one (None if no trials)."""
    v = np.asarray(values, float)
    if v.size == 0:
        return None
    final = v[-1]
    for i in range(v.size):
        if np.all(v[i:] <= factor * final):
            return i + 1
    return v.size


def write_report(folder) -> dict:
    folder = Path(folder)
    man = json.loads((folder / "manifest.json").read_text())
    ok = _ok(man)
    cfg = man["config"]
    rep = {"folder": str(folder), "feedback": cfg["feedback"], "trajectory": cfg["trajectory"],
           "load": cfg["load"], "trials": [], "failed": [
               {"k": t["k"], "note": t.get("note", "")} for t in man["trials"]
               if t["status"] == "failed"]}
    for i, t in enumerate(ok):
        rep["trials"].append({"trial": i + 1, "k": t["k"], "rms_e_mrad": [v * 1e3 for v in t["rms_e"]],
                              "tip_rms_mm": [v * 1e3 for v in t["tip_rms"]] if t.get("tip_rms") else None,
                              "tip_rms_true_mm": [v * 1e3 for v in t["tip_rms_true"]]
                              if t.get("tip_rms_true") else None,
                              "gain": t["gain"], "action": t["action"], "reason": t["reason"],
                              "update_s": t["update_s"]})
    if ok:
        E = np.array([r["rms_e_mrad"] for r in rep["trials"]])
        rep["reduction_joint"] = (E[0] / E[-1]).tolist()
        rep["within_1_2_joint"] = [within(E[:, j]) for j in range(3)]
        tips = [r["tip_rms_mm"] for r in rep["trials"]]
        if all(tips):
            T = np.array(tips)
            rep["reduction_tip"] = (T[0] / T[-1]).tolist()
            rep["within_1_2_tip"] = [within(T[:, j]) for j in range(3)]
        tt = [r["tip_rms_true_mm"] for r in rep["trials"]]
        if all(tt):
            TT = np.array(tt)
            rep["reduction_tip_true"] = (TT[0] / TT[-1]).tolist()
        rep["update_s_max"] = max(r["update_s"] for r in rep["trials"])
        _plots(folder, man, ok, rep)
    (folder / "report.json").write_text(json.dumps(rep, indent=2) + "\n")
    (folder / "report.md").write_text(_markdown(rep))
    return rep


def _plots(folder: Path, man: dict, ok: list[dict], rep: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    trials = np.arange(1, len(ok) + 1)
    E = np.array([r["rms_e_mrad"] for r in rep["trials"]])
    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    for j in range(3):
        axs[0].semilogy(trials, E[:, j], "o-", label=f"e{j + 1}")
    axs[0].set_title("joint error RMS per trial [mrad]")
    tips = [r["tip_rms_mm"] for r in rep["trials"]]
    if all(tips):
        T = np.array(tips)
        for j, ax_name in enumerate("xyz"):
            axs[1].semilogy(trials, T[:, j], "o-", label=f"tip {ax_name} (encoders)")
    tt = [r["tip_rms_true_mm"] for r in rep["trials"]]
    if all(tt):
        TT = np.array(tt)
        for j, ax_name in enumerate("xyz"):
            axs[1].semilogy(trials, TT[:, j], "x--", label=f"tip {ax_name} (true)")
    axs[1].set_title("tip error RMS per trial [mm]")
    for ax in axs:
        ax.set_xlabel("trial")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{rep['trajectory']}, {rep['feedback']}: learning session")
    fig.tight_layout()
    fig.savefig(folder / "rms_per_trial.png", dpi=110)
    plt.close(fig)

    picks = sorted({0, min(1, len(ok) - 1), len(ok) - 1})
    es = {i: np.load(folder / f"e_{ok[i]['k']:03d}.npy") for i in picks}
    fig, axs = plt.subplots(3, 2, figsize=(12, 8))
    for j in range(3):
        for i, e in es.items():
            t = np.arange(e.shape[0]) * TS
            axs[j, 0].plot(t, e[:, j] * 1e3, lw=0.6, label=f"trial {i + 1}")
            f, p = spectra(e[:, j:j + 1])
            axs[j, 1].semilogy(f, p[:, 0], lw=0.6, label=f"trial {i + 1}")
        axs[j, 0].set_ylabel(f"e{j + 1} [mrad]")
        axs[j, 1].set_ylabel(f"PSD e{j + 1} [rad²/Hz]")
        axs[j, 1].set_xlim(0, 100)
        axs[j, 0].legend(fontsize=7)
    axs[2, 0].set_xlabel("t [s]")
    axs[2, 1].set_xlabel("f [Hz]")
    fig.tight_layout()
    fig.savefig(folder / "errors_time.png", dpi=110)
    plt.close(fig)

    u = np.load(folder / ok[-1]["u_file"])
    fig, ax = plt.subplots(figsize=(10, 3.5))
    t = np.arange(u.shape[0]) * TS
    for j in range(3):
        ax.plot(t, u[:, j], lw=0.7, label=f"u_ilc{j + 1}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("rad/s²")
    ax.set_title(f"feedforward of the last trial (#{ok[-1]['k']})")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(folder / "u_learnt.png", dpi=110)
    plt.close(fig)


def _markdown(rep: dict) -> str:
    lines = [f"# Learning session: {rep['trajectory']}, {rep['feedback']}, load {rep['load']}", "",
             f"Folder {rep['folder']}. Joint errors from the bags (e = q_r − q); tip errors "
             "from the trials' summaries (encoders through the forward kinematics, and the "
             "plant's true tip, for evaluation only).", "",
             "| trial | RMS e1 / e2 / e3 [mrad] | tip x / y / z [mm] | true tip x / y / z [mm] "
             "| gain | guard |", "|---|---|---|---|---|---|"]
    for r in rep["trials"]:
        f3 = lambda v: " / ".join(f"{x:.4f}" for x in v) if v else "-"  # noqa: E731
        lines.append(f"| {r['trial']} (#{r['k']}) | {f3(r['rms_e_mrad'])} | {f3(r['tip_rms_mm'])} "
                     f"| {f3(r['tip_rms_true_mm'])} | {r['gain']:g} | {r['action']} |")
    if rep.get("reduction_joint"):
        lines += ["", "Reduction factor, first over last trial: joints "
                  + " / ".join(f"{v:.1f}" for v in rep["reduction_joint"])
                  + ("; tip " + " / ".join(f"{v:.1f}" for v in rep["reduction_tip"])
                     if rep.get("reduction_tip") else "")
                  + ("; true tip " + " / ".join(f"{v:.1f}" for v in rep["reduction_tip_true"])
                     if rep.get("reduction_tip_true") else ""),
                  "", "Trial from which the RMS stays within 1.2x of the last trial's: joints "
                  + " / ".join(str(v) for v in rep["within_1_2_joint"])
                  + ("; tip " + " / ".join(str(v) for v in rep["within_1_2_tip"])
                     if rep.get("within_1_2_tip") else ""),
                  "", f"Longest offline update: {rep['update_s_max']:.3f} s."]
    for r in rep["trials"]:
        if r["reason"]:
            lines.append(f"- trial {r['trial']}: guard {r['action']}: {r['reason']}")
    for f in rep["failed"]:
        lines.append(f"- trial #{f['k']} not learnt from: {f['note']}")
    lines += ["", "![rms](rms_per_trial.png)", "", "![errors](errors_time.png)", "",
              "![u](u_learnt.png)", ""]
    return "\n".join(lines) + "\n"
