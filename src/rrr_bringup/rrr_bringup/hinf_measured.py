"""The H∞ controllers and the source's PD on the plant FRFs measured over the graph
(rrr-frf, docs/frf.md): ``rrr-hinf-design --frf <session>`` (docs/hinf.md, "On the measured
frequency responses").

Per joint and measured posture l: the loop P_l · K (rrr_control.hinf.measured.measured_loop):
gain crossover, phase and gain margins, modulus margin, and whether its Nyquist count equals
the design model's (stable) one; the worst posture of each figure. For joint 1 also the
torsion mode read from each measured P (anti-resonance, resonance, inertia ratio) against
the design model's posture family. Output: printed table, ``<session>/hinf_measured/``
report.md, report.json, loops_J<j>.png (|S| of every posture, H∞ and PD).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rrr_control.hinf import _ct
from rrr_control.hinf.measured import flex_from_frf, measured_loop, worst
from rrr_control.hinf.metrics import dfreq, pd_controller
from rrr_control.hinf.model import discrete_plant


def _ss(ctl):
    A, B, C, D = ctl[:4]
    ct = _ct()
    return ct.ss(np.asarray(A, float), np.asarray(B, float).reshape(-1, 1),
                 np.asarray(C, float).reshape(1, -1), np.asarray(D, float).reshape(1, 1), 0.001)


def _labels(q):
    return [np.round(np.degrees(x)).astype(int).tolist() for x in q]


def analyse_session(frf_dir: Path, controllers, settings) -> dict:
    """Every measured joint of the session: H∞ (``controllers``: (A, B, C, D) per joint) and
    PD loops per posture, worst cases, joint 1's measured torsion modes."""
    out = {"frf_session": str(frf_dir), "joints": {}}
    pd = pd_controller()
    for j in (1, 2, 3):
        path = frf_dir / f"frf_J{j}.npz"
        if not path.exists():
            continue
        with np.load(path) as z:
            f, P, q = z["f_hz"], z["P"], z["q"]
        model = settings[j][0]
        Pm = discrete_plant(j, model)
        Pr = discrete_plant(j, model, flexible=False)
        labels = _labels(q)
        dj = {"postures_deg": labels}
        for name, K in (("hinf", _ss(controllers[j - 1])), ("pd", pd)):
            loops = [measured_loop(f, p, K, Pm, Pr) for p in P]
            dj[name] = {"worst": worst(loops, labels),
                        "loops": [{k: v for k, v in m.items() if k != "crossovers_hz"}
                                  for m in loops]}
            dj[name]["_S"] = [1 / (1 + p * dfreq(K, f)) for p in P]
        if j == 1:
            modes = []
            for p, lab in zip(P, labels):
                try:
                    modes.append({"posture_deg": lab, **flex_from_frf(f, p)})
                except ValueError as ex:
                    modes.append({"posture_deg": lab, "error": str(ex)})
            dj["torsion_modes"] = modes
            dj["design_model"] = {"flex_hz": model.flex_hz, "flex_ratio": model.flex_ratio,
                                  "family_ratio": list(model.family_ratio),
                                  "family_modes": [list(m) for m in model.family_modes]}
        dj["_f"] = f
        out["joints"][j] = dj
    return out


def _fmt_w(w: dict) -> str:
    return (f"{w['stable']}/{w['n']} shown stable; fc {w['fc_hz']:.2f}-{w['fc_hz_max']:.2f} Hz; "
            f"PM {w['pm_deg']:.1f} deg at {w['pm_deg_posture']}; GM {w['gm_db']:.1f} dB at "
            f"{w['gm_db_posture']}; modulus margin {w['modulus_margin']:.3f} at "
            f"{w['modulus_margin_posture']}")


def report(res: dict) -> tuple[str, str]:
    """(printed text, markdown) of :func:`analyse_session`'s result."""
    lines = [f"Loops on the measured plant FRFs of {res['frf_session']} (worst over postures):"]
    md = ["# H∞ and PD on the measured plant FRFs", "",
          f"FRF session {res['frf_session']}. Per posture l the loop P_l K on the measured lines "
          "(interpolated between them for the Nyquist count, rrr_control.hinf.measured). "
          "\"Shown stable\": the count equals the design model's and every step of 1 + L was "
          "resolved (< 60 deg); a loop the 1 Hz lines cannot resolve is not shown stable.", "",
          "The PD was in the loop while the FRFs were measured, so it was stable at every "
          "posture: where its count is not shown stable, the data (1 Hz lines, friction at "
          "low frequency) cannot decide.", "",
          "| joint | law | shown stable | fc [Hz] | worst PM [deg] (posture) | worst GM [dB] | "
          "worst modulus margin (posture) |", "|---|---|---|---|---|---|---|"]
    for j, dj in res["joints"].items():
        for name in ("hinf", "pd"):
            w = dj[name]["worst"]
            lines.append(f"  joint {j} {name:<4}: {_fmt_w(w)}")
            md.append(f"| {j} | {name} | {w['stable']}/{w['n']} | {w['fc_hz']:.2f}-"
                      f"{w['fc_hz_max']:.2f} | {w['pm_deg']:.1f} ({w['pm_deg_posture']}) | "
                      f"{w['gm_db']:.1f} | {w['modulus_margin']:.3f} "
                      f"({w['modulus_margin_posture']}) |")
        unresolved = [dj["postures_deg"][i] for i, m in enumerate(dj["hinf"]["loops"])
                      if not m["winding_resolved"]]
        if unresolved:
            lines.append(f"  joint {j}: H-inf loops not resolved by the 1 Hz lines at "
                         f"{len(unresolved)} postures (e.g. {unresolved[0]})")
    if 1 in res["joints"] and "torsion_modes" in res["joints"][1]:
        dj = res["joints"][1]
        ok = [m for m in dj["torsion_modes"] if "ratio" in m]
        if ok:
            r = [m["ratio_high"] for m in ok]
            fa = [m["f_a_hz"] for m in ok]
            fp = [m["f_p_hz"] for m in ok]
            dm = dj["design_model"]
            fm = dm.get("family_modes") or []
            covered = ("; its family_modes: " + (f"{len(fm)} members, {min(m[0] for m in fm):g}-"
                                                 f"{max(m[0] for m in fm):g} Hz, ratio "
                                                 f"{min(m[1] for m in fm):g}-{max(m[1] for m in fm):g}"
                                                 if fm else "none (rrr-hinf-design --family-from-frf)"))
            txt = (f"joint 1 torsion mode, measured over {len(ok)} postures: anti-resonance "
                   f"{min(fa):g}-{max(fa):g} Hz, resonance {min(fp):g}-{max(fp):g} Hz, inertia "
                   f"ratio (from the level above the mode) {min(r):.1f}-{max(r):.1f} (median "
                   f"{np.median(r):.1f}); design model: {dm['flex_hz']:g} Hz, ratio "
                   f"{dm['flex_ratio']:g}, ratio family "
                   f"{min(dm['family_ratio'] or [0]):g}-{max(dm['family_ratio'] or [0]):g}" + covered)
            lines.append("  " + txt)
            md += ["", txt, "", "| posture [deg] | anti-resonance [Hz] | resonance [Hz] | "
                   "ratio (level above the mode) | (f_p / f_a)² |", "|---|---|---|---|---|"]
            md += [f"| {m['posture_deg']} | {m['f_a_hz']:g} | {m['f_p_hz']:g} | "
                   f"{m['ratio_high']:.2f} | {m['ratio']:.2f} |" for m in ok]
    md += ["", *(f"![joint {j}](loops_J{j}.png)" for j in res["joints"]), ""]
    return "\n".join(lines), "\n".join(md) + "\n"


def write(res: dict, dst: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    dst.mkdir(parents=True, exist_ok=True)
    for j, dj in res["joints"].items():
        f = dj["_f"]
        fig, axs = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
        for ax, name in zip(axs, ("hinf", "pd")):
            for S in dj[name]["_S"]:
                ax.semilogx(f, 20 * np.log10(np.abs(S)), lw=0.7)
            ax.set_title(f"joint {j}, {name}: |S| = |1/(1 + P_l K)| per posture")
            ax.set_xlabel("f [Hz]")
            ax.grid(True, which="both", lw=0.3)
        axs[0].set_ylabel("dB")
        fig.tight_layout()
        fig.savefig(dst / f"loops_J{j}.png", dpi=110)
        plt.close(fig)
    text, md = report(res)
    (dst / "report.md").write_text(md)
    pub = {"frf_session": res["frf_session"], "joints": {
        j: {k: ({kk: vv for kk, vv in v.items() if not kk.startswith("_")}
                if isinstance(v, dict) else v)
            for k, v in dj.items() if not k.startswith("_")}
        for j, dj in res["joints"].items()}}
    (dst / "report.json").write_text(json.dumps(pub, indent=2, default=float) + "\n")
