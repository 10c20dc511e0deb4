"""Scoring and report of an identification session (docs/identification.md). ROS-free.

The plant's truth enters here only: :func:`evaluation_truth` reads the true base
parameters of the simulated plant (``rrr_sim.truth``) to score the estimates; a real robot
has no such thing, and nothing the session estimates depends on it.

Definitions (also in the report):

- relative error of base parameter i: (p̂_i − p_i) / |p_i|;
- significant: its torque contribution on the exciting trajectory,
  RMS_t(R[:, j, i] p_i) on the joint j where it is largest, is at least ``significance``
  (default 1 %) of that joint's RMS model torque RMS_t(R p)_j. The others (zero in
  truth, or too small to matter) are scored by the same torque measure of their error;
- trials to tolerance: the first trial after which every significant parameter is
  within ``tolerance`` (2 %) of its true value and stays there for the rest of the
  session (None if never).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def evaluation_truth(reg, graph, load: str) -> np.ndarray:
    """The plant's true base parameters (m,) for the graph's plant config and ``load``."""
    from rrr_sim.plant_config import PlantConfig
    from rrr_sim.truth import true_base_params
    from rrr_bringup.trial_plan import trajectory_params
    path = trajectory_params(graph, node="plant_node").get("plant_config") or None
    cfg = PlantConfig.load(path)
    return true_base_params(reg, cfg, load)


def torque_share(reg, p, Q, QD, QDD) -> np.ndarray:
    """(m,) each parameter's largest per-joint torque share RMS_t(R_ji p_i) / RMS_t(R p)_j."""
    W = reg.R_stack(Q, QD, QDD)                         # (N, 3, m)
    tau = np.einsum("nim,m->ni", W, p)
    rms_tau = np.sqrt(np.mean(tau**2, axis=0))          # (3,)
    contrib = np.sqrt(np.mean((W * p[None, None, :])**2, axis=0))   # (3, m)
    return np.max(contrib / np.where(rms_tau > 0, rms_tau, 1.0)[:, None], axis=0)


def significant(reg, truth, Q, QD, QDD, threshold: float) -> np.ndarray:
    """(m,) bool: parameters whose true torque share is >= threshold (module doc)."""
    stride = max(1, Q.shape[0] // 2000)
    return torque_share(reg, np.asarray(truth, float), Q[::stride], QD[::stride],
                        QDD[::stride]) >= threshold


def relative_error(p, truth) -> np.ndarray:
    truth = np.asarray(truth, float)
    return (np.asarray(p, float) - truth) / np.where(np.abs(truth) > 0, np.abs(truth), 1.0)


def trials_to_tolerance(estimates, truth, sig, tolerance: float) -> int | None:
    """First trial number after which every significant parameter stays within tolerance."""
    ok = [bool(np.all(np.abs(relative_error(p, truth)[sig]) <= tolerance)) for _, p in estimates]
    for i in range(len(ok)):
        if all(ok[i:]):
            return int(estimates[i][0])
    return None


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_convergence(report: dict, path: Path) -> Path:
    """Estimate / truth per significant parameter over the trials (like the source's
    parameter-convergence figures), and the worst relative error."""
    plt = _plt()
    truth = np.asarray(report["truth"])
    est = np.asarray(report["estimates"])
    trials = np.asarray(report["trials"])
    sig = np.asarray(report["significant"])
    x = np.concatenate([[0], trials])
    est0 = np.vstack([np.zeros(truth.size), est])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for i in np.flatnonzero(sig):
        a1.plot(x, est0[:, i] / truth[i], marker="o", ms=3, label=report["names"][i][:24])
    a1.axhline(1.0, color="k", lw=0.8)
    a1.set_ylabel("estimate / true value")
    a1.set_title(f"{report['load']}: significant base parameters over the trials (p_0 = 0)")
    a1.legend(fontsize=6, ncol=3)
    worst = [np.max(np.abs(relative_error(p, truth)[sig])) for p in est]
    a2.semilogy(trials, np.asarray(worst) * 100, marker="o")
    a2.axhline(report["tolerance"] * 100, color="r", ls="--", lw=0.8,
               label=f"tolerance {report['tolerance'] * 100:g} %")
    a2.set_xlabel("trial")
    a2.set_ylabel("worst significant error [%]")
    a2.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_validation_torque(report: dict, path: Path) -> Path:
    plt = _plt()
    tq = report["validation"]["torque"]
    t = np.asarray(tq["t"])
    pred, applied = np.asarray(tq["pred"]), np.asarray(tq["applied"])
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(t, applied[:, j], lw=0.8, label="applied (command)")
        ax.plot(t, pred[:, j], lw=0.8, label="model R(q, qd, qdd) p̂")
        ax.set_ylabel(f"tau{j + 1} [N·m]")
        ax.set_title(f"joint {j + 1}: NRMSE {tq['nrmse'][j] * 100:.2f} %", fontsize=9)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{report['load']}: validation on the {report.get('validation_trajectory', 'writing')} task")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _pct(v) -> str:
    return f"{v * 100:+.2f} %"


def _mm(s) -> str:
    if not s:
        return "-"
    r = s.get("rms")
    return "/".join(f"{x * 1e3:.3f}" for x in r) if r else "-"


def write_report(folder: Path, report: dict, reg) -> list[Path]:
    """report.json, report.md and the plots of one session in ``folder``."""
    folder = Path(folder)
    truth = np.asarray(report["truth"])
    est = np.asarray(report["estimates"])
    final = est[-1]
    rel = relative_error(final, truth)
    report["final_relative_error"] = rel.tolist()
    files = [folder / "report.json", folder / "report.md"]
    lines = [f"# Identification, load {report['load']}", "",
             f"Session folder `{report['session']}`; trials {report['trials'][0]}-"
             f"{report['trials'][-1]}; {report['condition']}.", ""]
    if report.get("stop_reason"):
        lines += [f"**Stopped:** {report['stop_reason']}", ""]
    if report.get("model_problem"):
        lines += [f"**The final estimate is refused as a model** (controller_node would not load "
                  f"it; its validation trial is not run and --write-packaged leaves the packaged "
                  f"model as it is): {report['model_problem']}", ""]
    tt = report["trials_to_tolerance"]
    lines += [f"Trials until every significant base parameter is within "
              f"{report['tolerance'] * 100:g} % of its true value: "
              f"**{tt if tt is not None else 'not reached'}**.", "",
              "| # | base parameter | true | estimate | error | OLS | WLS | significant |",
              "|---|---|---|---|---|---|---|---|"]
    ols = np.asarray(report["least_squares"]["ols"]["p"])
    wls = np.asarray(report["least_squares"]["wls"]["p"])
    for i, name in enumerate(report["names"]):
        lines.append(f"| {i} | `{name}` | {truth[i]:.5g} | {final[i]:.5g} | {_pct(rel[i])} | "
                     f"{ols[i]:.5g} ({_pct(relative_error(ols, truth)[i])}) | "
                     f"{wls[i]:.5g} ({_pct(relative_error(wls, truth)[i])}) | "
                     f"{'yes' if report['significant'][i] else 'no'} |")
    lines.append("")
    val = report.get("validation")
    if val:
        nr = val["torque"]["nrmse"]
        lines += ["## Validation", ""]
        cands = val.get("candidates") or {}
        if cands:
            probs = report.get("model_problems") or {}
            lines += ["Torque prediction on the writing-task trial with the nominal model "
                      "(NRMSE = RMS(R p̂ − applied) / RMS(applied), per joint); the load's "
                      "model is the accepted candidate with the least mean NRMSE:", "",
                      "| candidate | NRMSE j1 / j2 / j3 | |", "|---|---|---|"]
            for k, v in cands.items():
                mark = ("**chosen**" if k == val.get("choice") else
                        ("refused: D not positive definite" if probs.get(k) else ""))
                lines.append(f"| {k} | " + " / ".join(f"{x * 100:.2f} %" for x in v)
                             + f" | {mark} |")
            if val.get("truth_nrmse"):
                lines.append("| plant truth (the floor: ripple, Stribeck) | " + " / ".join(
                    f"{x * 100:.2f} %" for x in val["truth_nrmse"]) + " | evaluation only |")
            lines.append("")
        lines += ["Torque prediction of the load's model against the torque applied in "
                  f"the {val['torque'].get('trial', 'identified')} model's trial "
                  "(NRMSE = RMS(pred − applied) / RMS(applied), per joint): "
                  + ", ".join(f"{x * 100:.2f} %" for x in nr) + ".", "",
                  "| model | joint RMS e1/e2/e3 [mrad] | tip RMS x/y/z [mm] (encoders) | "
                  "true tip RMS x/y/z [mm] |", "|---|---|---|---|"]
        for label in ("nominal", "identified", "plant_truth"):
            v = val[label]
            je = v.get("joint_error") or {}
            jr = "/".join(f"{x * 1e3:.3f}" for x in je.get("rms", [])) or "-"
            shown = f"identified ({val.get('choice')})" if label == "identified" else label
            lines.append(f"| {shown} | {jr} | {_mm(v.get('tip_error'))} | "
                         f"{_mm(v.get('tip_error_true'))} |")
        lines.append("")
        files.append(plot_validation_torque(report, folder / "validation_torque.png"))
    files.append(plot_convergence(report, folder / "convergence.png"))
    lines += ["Plots: `convergence.png`" + (", `validation_torque.png`" if val else "") + "."]
    (folder / "report.md").write_text("\n".join(lines) + "\n")
    (folder / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    return files


def write_summary_all(out: Path, reports: list[dict]) -> Path:
    """summary.md / summary.json over the loads of one rrr-identify run."""
    out = Path(out)
    lines = ["# Identification sessions", "",
             "| load | trials to tolerance | worst significant error | torque NRMSE j1/j2/j3 | "
             "true tip RMS x/y/z [mm]: nominal / identified / true model |", "|---|---|---|---|---|"]
    for r in reports:
        truth = np.asarray(r["truth"])
        sig = np.asarray(r["significant"])
        worst = float(np.max(np.abs(relative_error(r["estimates"][-1], truth)[sig])))
        val = r.get("validation") or {}
        nr = "/".join(f"{x * 100:.2f} %" for x in val["torque"]["nrmse"]) if val else "-"
        tips = " / ".join(_mm((val.get(m) or {}).get("tip_error_true"))
                          for m in ("nominal", "identified", "plant_truth")) if val else "-"
        lines.append(f"| {r['load']} | {r['trials_to_tolerance']} | {worst * 100:.2f} % | {nr} | {tips} |")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    (out / "summary.json").write_text(json.dumps(
        [{k: r[k] for k in ("load", "trials_to_tolerance", "session", "model_file")} for r in reports],
        indent=1) + "\n")
    return out / "summary.md"
