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
    floor.png                       with repeated trials (rrr-learn --repeat K): the spectra
                                    of their reproducible part, of the non-reproducible
                                    floor and of one repeated trial's error, per joint / axis

The decomposition (rrr_ilc.learning_analysis.decompose) uses the K latest ``repeat``
trials that ran the same u: "final error" is the mean over them of one trial's RMS (the
error the learnt u leaves), "floor" the non-reproducible RMS of one trial; their ratio says
how much of the final error learning could still remove (1: none, it does not repeat).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rrr_ilc.learning_analysis import decompose, spectra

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
    floor = _floor(folder, man)
    if floor:
        rep["floor"] = floor
    (folder / "report.json").write_text(json.dumps(rep, indent=2) + "\n")
    (folder / "report.md").write_text(_markdown(rep))
    return rep


def _repeat_errors(folder: Path, t: dict):
    """(joint e, tip error from the encoders, true tip error) of a trial, (n, 3) each [rad,
    m], from its bag (rrr_bringup.analysis)."""
    from rrr_bringup.analysis import load_bag, tip_error
    td = load_bag(folder / f"trial_{t['k']:03d}" / "bag")
    q_r = td.q_r
    enc = tip_error(q_r, q_r - td.e)
    from rrr_kinematics.kinematics import forward
    true = forward(q_r) - td.tip_true if td.tip_true is not None else None
    return td.e, enc, true


def _floor(folder: Path, man: dict) -> dict | None:
    """The decomposition of the latest group of repeated trials (module doc), or None."""
    reps = [t for t in man["trials"] if t["status"] == "repeat"]
    if not reps:
        return None
    group = [t for t in reps if t["u_from"] == reps[-1]["u_from"]]
    if len(group) < 2:
        return None
    sigs = [_repeat_errors(folder, t) for t in group]
    out = {"K": len(group), "u_file": group[-1]["u_file"], "trials": [t["k"] for t in group]}
    psd = {}
    for name, idx, scale in (("joint", 0, 1e3), ("tip", 1, 1e3), ("tip_true", 2, 1e3)):
        if any(s[idx] is None for s in sigs):
            continue
        d = decompose([s[idx] for s in sigs])
        final = d["rms_trials"].mean(axis=0)
        out[name] = {"final": (final * scale).tolist(), "floor": (d["rms_nrep"] * scale).tolist(),
                     "rep": (d["rms_rep"] * scale).tolist(),
                     "ratio": (final / d["rms_nrep"]).tolist()}
        f, p_rep = spectra(d["e_rep"])
        p_n = np.mean([spectra(x)[1] for x in d["e_nrep"]], axis=0) * d["K"] / (d["K"] - 1)
        _, p_one = spectra(sigs[-1][idx])
        psd[name] = (f, p_rep, p_n, p_one)
    _floor_plot(folder, psd)
    return out


def _floor_plot(folder: Path, psd: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = list(psd)
    fig, axs = plt.subplots(len(rows), 3, figsize=(13, 3 * len(rows)), squeeze=False)
    labels = {"joint": ("e", "rad²/Hz"), "tip": ("tip (encoders) ", "m²/Hz"),
              "tip_true": ("tip (true) ", "m²/Hz")}
    for r, name in enumerate(rows):
        f, p_rep, p_n, p_one = psd[name]
        for j in range(3):
            ax = axs[r, j]
            ax.semilogy(f, p_one[:, j], lw=0.6, label="one repeated trial")
            ax.semilogy(f, p_rep[:, j], lw=0.8, label="reproducible (mean)")
            ax.semilogy(f, p_n[:, j], lw=0.8, label="non-reproducible (floor)")
            ax.set_xlim(0, 100)
            lab = labels[name]
            ax.set_title(f"{lab[0]}{j + 1 if name == 'joint' else 'xyz'[j]} [{lab[1]}]", fontsize=9)
            ax.grid(True, which="both", lw=0.3)
        axs[r, 0].legend(fontsize=7)
    for ax in axs[-1]:
        ax.set_xlabel("f [Hz]")
    fig.tight_layout()
    fig.savefig(folder / "floor.png", dpi=110)
    plt.close(fig)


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
    fl = rep.get("floor")
    if fl:
        lines += ["", f"## Reproducible and non-reproducible error ({fl['K']} repeated trials "
                  f"with {fl['u_file']}, no learning)", "",
                  "| | final (mean RMS of one trial) | reproducible part | non-reproducible "
                  "floor | final / floor |", "|---|---|---|---|---|"]
        units = {"joint": ("e", "mrad", "123"), "tip": ("tip", "mm", "xyz"),
                 "tip_true": ("true tip", "mm", "xyz")}
        for name, (lab, unit, axes) in units.items():
            if name not in fl:
                continue
            d = fl[name]
            for j in range(3):
                lines.append(f"| {lab} {axes[j]} [{unit}] | {d['final'][j]:.4f} | {d['rep'][j]:.4f} "
                             f"| {d['floor'][j]:.4f} | {d['ratio'][j]:.2f} |")
        worst = max(max(fl[n]["ratio"]) for n in units if n in fl)
        lines += ["", ("Every final error is within 1.2x of the non-reproducible floor: what "
                       "is left does not repeat from trial to trial, so no learning law can "
                       "remove it.") if worst <= 1.2 else
                  (f"The final error is above the floor (worst ratio {worst:.2f}): the "
                   "reproducible part (column 3) is what learning left; floor.png shows at "
                   "which frequencies (where it is above the floor's spectrum)."),
                  "", "![floor](floor.png)"]
    for r in rep["trials"]:
        if r["reason"]:
            lines.append(f"- trial {r['trial']}: guard {r['action']}: {r['reason']}")
    for f in rep["failed"]:
        lines.append(f"- trial #{f['k']} not learnt from: {f['note']}")
    lines += ["", "![rms](rms_per_trial.png)", "", "![errors](errors_time.png)", "",
              "![u](u_learnt.png)", ""]
    return "\n".join(lines) + "\n"
