"""rrr-ilc-design: the learning filters L and Q of every joint from a measured FRF session.

    rrr-ilc-design --frf out/frf/<session> [--out DIR] [--margin 0.5] [--write-config]
    rrr-ilc-design --measure [rrr-frf options ...] [--write-config]
    rrr-ilc-design --check [--frf DIR]

docs/frf.md. Per joint j, from the session of rrr-frf (its feedback, its load):

1. L = ZPETC of the fitted nominal process sensitivity P⁰S (models.yaml ``model_PS``,
   rrr_ilc.zpetc): poles and stable zeros inverted, the phase of the others cancelled;
2. Q = 4th-order Butterworth, zero-phase, plus notches, chosen automatically
   (rrr_ilc.qdesign.design): the largest cut-off up to the band the model was fitted in
   (models.yaml ``fit_hz``: 70, 90, 90 Hz), with the fewest and narrowest notches,
   such that |Q (1 − L PS_l)| <= margin at every line for *every* measured posture l, and
   above the measured band with PS bounded by its 1/f² decay. The frequency and posture that
   stop the cut-off from rising are printed;
3. plots: ``convergence_J<j>.png`` (|Q (1 − L PS_l)| per posture against the margin, and
   |1 − L PS_l| without Q) and ``nyquist_J<j>.png`` (Q (1 − L PS_l) in the complex plane
   with the margin's circle, like the source's figures); ``filters.yaml`` and
   ``design.json`` in ``--out`` (default ``<session>/ilc_design``).

``--write-config`` stores the filters in rrr_ilc's packaged ``config/ilc_filters.yaml``
under the session's feedback (what the learning session loads); ``--check`` designs again
from the session named in that file and compares (exit 3 if they differ beyond the stated
tolerances: cut-off within one grid step, the same notches within one step, L's response
within 1e-3 relative: a re-measured session on another CPU differs in the last bits). ``--measure`` runs rrr-frf first (one command from the graph to the
filters).

Exit codes: 0 designed (and checked); 1 the FRF session is incomplete or a design failed;
2 bad options; 3 --check found a difference.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from rrr_ilc.fit import DiscreteModel, FitError
from rrr_ilc.qdesign import MARGIN, QDesignError, design
from rrr_ilc.filters import packaged_path
from rrr_ilc.zpetc import PlusController, l_from_dict, zpetc

EXIT_FAIL, EXIT_BAD, EXIT_DIFF = 1, 2, 3
#: scalings of the ZPETC inverse tried, largest first (L = alpha ZPETC, docs/frf.md §5)
ALPHAS = (1.0, 0.9, 0.8, 0.7, 0.6, 0.5)
STEP_HZ = 0.5
#: the source's hand-tuned cut-offs [Hz] (docs/method.md §6.4), for the comparison
SOURCE_Q = {"pd": {"first": [25.0, 70.0, 60.0], "final": [18.0, 25.0, 27.0],
                   "final_notches": "28 Hz in Q2 and Q3"},
            "hinf": {"final": [None, 20.0, 20.0], "final_notches": "15 Hz in all three"}}


def _design_plant(joint: int) -> DiscreteModel:
    """The H∞ design's discrete plant of ``joint`` (rrr_control.hinf.model.discrete_plant: ZOH
    of the double integrator, joint 1 with the nominal torsion mode, the loop delay) as a
    DiscreteModel with its two rigid-body poles at z = 1 (rigid = 2) divided out of A."""
    from rrr_control.hinf import _ct
    from rrr_control.hinf.model import discrete_plant

    tf = _ct().tf(discrete_plant(joint))
    num = np.asarray(tf.num[0][0], float)
    den = np.asarray(tf.den[0][0], float)
    # coefficients of z^n ... z^0 over the same power: as polynomials in z^-1 with den's
    # degree; leading (near-)zeros of num are the delay
    num = np.r_[np.zeros(den.size - num.size), num] / den[0]
    den = den / den[0]
    a, rem = np.polydiv(den, [1.0, -2.0, 1.0])     # (1 - z^-1)²: the double integrator
    if np.max(np.abs(rem)) > 1e-9:
        raise ValueError(f"joint {joint}: the H-inf design plant has no double pole at z = 1")
    tol = 1e-12 * np.max(np.abs(num))
    lead = int(np.argmax(np.abs(num) > tol))
    return DiscreteModel(num[lead:], a / a[0], delay=lead, rigid=2)


def _nominal(feedback: str, j: int, m: dict):
    """(L before scaling, the nominal P⁰S model for the report, where it comes from). With
    the PD: ZPETC of the fit of the measured P S (models.yaml model_PS). With H∞:
    L = P⁰⁻¹ + K (rrr_ilc.zpetc.PlusController), P⁰ the H∞ design's plant model, K the
    packaged controller. Why not a fit of the measured P S: the controller's integral action
    and slow poles (0.006-0.06 Hz) shape P S below the measured band, where an order-5 fit
    cannot follow (designed from model_PS, |1 − L PS| was 0.86-0.88 at 1 Hz, although the
    measured P S K there is 0.91-0.99 at ±7° over all 16 postures); not the fitted P: joint
    1's, averaged over torsion modes from 23 to 74 Hz, gives an unstable loop with the
    controller. The measured P S of every posture then checks this nominal model through the
    Q criterion, as with the PD."""
    if feedback == "hinf":
        from rrr_control.hinf.config import load_controllers

        plant = _design_plant(j)
        A, B, C, D = load_controllers()[j - 1][:4]
        try:
            inv = zpetc(plant, allow_rigid=True)
        except FitError as ex:
            raise ValueError(f"joint {j}: {ex}") from None
        L0 = PlusController(inv, np.asarray(A, float), np.asarray(B, float).ravel(),
                            np.asarray(C, float).ravel(), float(D))
        return L0, plant, "H-inf design plant inverse + the packaged H-inf controller"
    if "model_PS" not in m:
        raise ValueError(f"joint {j}: the FRF session has no fitted P⁰S model")
    mod = DiscreteModel.from_dict(m["model_PS"], f"joint {j} model_PS")
    return zpetc(mod), mod, "model_PS"


def design_session(frf_dir: Path, margin: float = MARGIN) -> dict:
    """The design of every joint of an FRF session (raises ValueError naming the problem)."""
    models = yaml.safe_load((frf_dir / "models.yaml").read_text())
    out = {"load": models["load"], "feedback": models["feedback"], "frf_session": str(frf_dir),
           "margin": margin, "joints": {}}
    for j, m in sorted(models["joints"].items(), key=lambda kv: int(kv[0])):
        j = int(j)
        L0, mod, source = _nominal(models["feedback"], j, m)
        with np.load(frf_dir / f"frf_J{j}.npz") as z:
            f, PS, q = z["f_hz"], z["PS"], z["q"]
        # the cut-off is never above the band the nominal model was fitted and checked in
        # (the source's rule, docs/method.md §6.4): models.yaml's fit_hz
        f_max = float(m.get("fit_hz", 150.0))
        # L = alpha ZPETC: alpha = 1 unless no cut-off meets the criterion at the lowest
        # lines (where Q = 1 cannot help); then the largest alpha in steps of 0.1 that does
        d, first_err = None, None
        for alpha in ALPHAS:
            L = L0.scaled(alpha)
            Lf = L.response(f)
            try:
                d = design(f, PS, Lf, margin=margin, step_hz=STEP_HZ, f_max_hz=f_max,
                           L_func=lambda fa, L=L: L.response(fa))
                break
            except QDesignError as ex:
                first_err = first_err or ex
        if d is None:
            p = getattr(first_err, "posture", None)
            where = "" if p is None else f" ({np.round(np.degrees(q[p]), 1).tolist()} deg)"
            raise QDesignError(f"joint {j}: {first_err}{where}, also with L scaled down to "
                               f"{ALPHAS[-1]:g}") from None
        out["joints"][j] = {
            "L": L.to_dict(), "Q": d.q.to_dict(), "P0S": mod.to_dict(), "P0S_from": source,
            "alpha": alpha,
            "worst": d.crit.worst, "worst_at_hz": d.crit.at_hz,
            "worst_posture_deg": None if d.crit.posture is None else
            np.round(np.degrees(q[d.crit.posture]), 1).tolist(),
            "no_notch_cutoff_hz": d.no_notch.cutoff_hz,
            "limit": None if d.limit is None else {
                **d.limit, "posture_deg": None if d.limit["posture"] is None else
                np.round(np.degrees(q[d.limit["posture"]]), 1).tolist()},
            "postures": len(q), "tried": d.tried, "f_max_hz": f_max,
            "pass_band_hz": d.pass_band_hz, "no_notch_pass_band_hz": d.no_notch_pass_band_hz}
        out["joints"][j]["_plot"] = (f, PS, Lf, d.q, q)
    return out


def _plots(dst: Path, des: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    for j, dj in des["joints"].items():
        f, PS, Lf, q, postures = dj["_plot"]
        Qf = q.response(f)
        fig, ax = plt.subplots(figsize=(9, 4.5))
        for i, ps in enumerate(PS):
            ax.semilogx(f, np.abs(1 - Lf * ps), color="0.7", lw=0.6,
                        label="|1 − L PS_l| (no Q)" if i == 0 else None)
            ax.semilogx(f, np.abs(Qf * (1 - Lf * ps)), lw=0.8,
                        label=f"{np.round(np.degrees(postures[i])).astype(int).tolist()}"
                        if len(PS) <= 8 else None)
        ax.axhline(des["margin"], color="r", ls="--", label=f"margin {des['margin']}")
        ax.semilogx(f, Qf, "k:", lw=1, label="|Q|")
        notch = ", ".join(f"{a:g} Hz/{b:g}" for a, b in q.notches) or "none"
        ax.set_title(f"joint {j}: |Q (1 − L PS_l)| over {len(PS)} postures; Q {q.cutoff_hz:g} Hz, "
                     f"notches {notch}")
        ax.set_ylim(0, 2)
        ax.set_xlabel("f [Hz]")
        ax.legend(fontsize=6, ncol=2)
        fig.tight_layout()
        fig.savefig(dst / f"convergence_J{j}.png", dpi=110)
        plt.close(fig)
        fig, ax = plt.subplots(figsize=(5, 5))
        t = np.linspace(0, 2 * np.pi, 200)
        ax.plot(des["margin"] * np.cos(t), des["margin"] * np.sin(t), "r--", lw=1)
        for ps in PS:
            z = Qf * (1 - Lf * ps)
            ax.plot(z.real, z.imag, lw=0.6)
        ax.set_aspect("equal")
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.set_title(f"joint {j}: Q (1 − L PS_l), every posture")
        fig.tight_layout()
        fig.savefig(dst / f"nyquist_J{j}.png", dpi=110)
        plt.close(fig)


def _public(des: dict) -> dict:
    return {**des, "joints": {j: {k: v for k, v in d.items() if not k.startswith("_")}
                              for j, d in des["joints"].items()}}


def _report(des: dict) -> str:
    fb = des["feedback"]
    src = SOURCE_Q.get(fb, {})
    lines = [f"# Learning filters: load {des['load']}, feedback {fb}", "",
             f"From the FRF session {des['frf_session']}; criterion |Q (1 − L PS_l)| <= "
             f"{des['margin']} at every measured posture.", "",
             "| joint | Q cut-off [Hz] | notches [Hz / width] | pass band [Hz] | without notches "
             "[Hz] | worst | at [Hz] | posture [deg] | next cut-off fails at | source (final) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for j, d in des["joints"].items():
        lim = d["limit"]
        nxt = "the fit band's top" if lim is None else (
            f"{lim['next_cutoff_hz']:g} Hz: {lim['worst']:.3f} at {lim['at_hz']:g} Hz, "
            + ("above the band" if lim["posture_deg"] is None else f"posture {lim['posture_deg']}"))
        fin = (src.get("final") or [None] * 3)[int(j) - 1]
        lines.append(f"| {j} | {d['Q']['cutoff_hz']:g} | "
                     f"{', '.join(f'{a:g}/{b:g}' for a, b in d['Q']['notches']) or '-'} | "
                     f"{d['pass_band_hz']:.1f} | {d['no_notch_cutoff_hz']:g} | {d['worst']:.3f} | {d['worst_at_hz']:g} | "
                     f"{d['worst_posture_deg']} | {nxt} | {fin if fin is not None else '-'} |")
    lines += ["", "Pass band: the width of the frequencies where |Q| >= 0.5 (where learning acts); "
              "a notched design is taken only if it widens it by 3 Hz or more.", "",
              f"Source ({fb}): {src}", ""]
    return "\n".join(lines) + "\n"


def write_config(des: dict, path: Path) -> None:
    doc = yaml.safe_load(path.read_text()) if path.exists() else None
    doc = doc or {"note": "learning filters per feedback law (rrr-ilc-design --write-config); "
                          "re-derive: rrr-ilc-design --measure --feedback <law> --write-config"}
    doc.setdefault("designs", {})
    pub = _public(des)
    doc["designs"][des["feedback"]] = {
        "load": des["load"], "frf_session": des["frf_session"], "margin": des["margin"],
        "written": time.strftime("%Y-%m-%d %H:%M:%S"),
        "joints": {int(j): {"L": d["L"], "Q": d["Q"], "P0S": d["P0S"], "worst": d["worst"],
                            "worst_at_hz": d["worst_at_hz"]}
                   for j, d in pub["joints"].items()}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def check(des: dict, path: Path) -> list[str]:
    """Differences between a fresh design and the stored one ([] = the same)."""
    doc = yaml.safe_load(path.read_text())
    stored = doc["designs"][des["feedback"]]["joints"]
    diffs = []
    for j, d in _public(des)["joints"].items():
        s = stored.get(int(j))
        if s is None:
            diffs.append(f"joint {j}: not in {path}")
            continue
        if abs(s["Q"]["cutoff_hz"] - d["Q"]["cutoff_hz"]) > STEP_HZ + 1e-9:
            diffs.append(f"joint {j}: Q cut-off {d['Q']['cutoff_hz']} Hz, stored {s['Q']['cutoff_hz']}")
        if len(s["Q"]["notches"]) != len(d["Q"]["notches"]) or any(
                abs(a[0] - b[0]) > STEP_HZ + 1e-9 for a, b in zip(s["Q"]["notches"], d["Q"]["notches"])):
            diffs.append(f"joint {j}: notches {d['Q']['notches']}, stored {s['Q']['notches']}")
        f = np.linspace(0.5, 200, 400)
        a, b = l_from_dict(d["L"]).response(f), l_from_dict(s["L"]).response(f)
        rel = float(np.max(np.abs(a - b) / np.abs(b)))
        if rel > 1e-3:
            diffs.append(f"joint {j}: L differs by {rel:.2e} (relative) from the stored one")
    return diffs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-ilc-design", description=__doc__.splitlines()[0])
    ap.add_argument("--frf", default=None, help="FRF session folder (rrr-frf --out)")
    ap.add_argument("--measure", action="store_true",
                    help="run rrr-frf first (the options after -- go to it)")
    ap.add_argument("--out", default=None, help="output folder (default <session>/ilc_design)")
    ap.add_argument("--margin", type=float, default=MARGIN)
    ap.add_argument("--write-config", action="store_true",
                    help="store the filters in rrr_ilc's packaged config/ilc_filters.yaml")
    ap.add_argument("--check", action="store_true",
                    help="design again from the stored session and compare (exit 3 if not equal)")
    args, rest = ap.parse_known_args(argv)
    if rest and not args.measure:
        ap.error(f"unknown arguments {rest} (rrr-frf options need --measure)")
    if not 0 < args.margin < 1:
        ap.error(f"--margin {args.margin}: must be in (0, 1)")
    frf_dir = Path(args.frf) if args.frf else None
    if args.measure:
        from rrr_ilc.cli import frf as frf_cmd
        frf_dir = frf_dir or Path("out") / "frf" / time.strftime("%Y%m%d-%H%M%S")
        code = frf_cmd.main([*rest, "--out", str(frf_dir)])
        if code != 0:
            print(f"rrr-ilc-design: rrr-frf exited {code}", file=sys.stderr)
            return EXIT_FAIL
    if args.check and frf_dir is None:
        try:
            doc = yaml.safe_load(packaged_path().read_text())
            frf_dir = Path(next(iter(doc["designs"].values()))["frf_session"])
        except (OSError, KeyError, StopIteration, TypeError) as ex:
            print(f"rrr-ilc-design: {packaged_path()}: no stored design to check ({ex})",
                  file=sys.stderr)
            return EXIT_BAD
    if frf_dir is None:
        ap.error("--frf DIR or --measure")
    if not (frf_dir / "models.yaml").exists():
        hint = (" (out/ is not committed: measure it again with rrr-ilc-design --measure "
                "--check, about 10 minutes)") if args.check and not frf_dir.exists() else ""
        print(f"rrr-ilc-design: {frf_dir} has no models.yaml (not an rrr-frf session, or "
              f"its analysis did not finish){hint}", file=sys.stderr)
        return EXIT_BAD
    try:
        des = design_session(frf_dir, args.margin)
    except (ValueError, FitError, QDesignError, OSError, KeyError) as ex:
        print(f"rrr-ilc-design: {frf_dir}: {ex}", file=sys.stderr)
        return EXIT_FAIL
    dst = Path(args.out) if args.out else frf_dir / "ilc_design"
    dst.mkdir(parents=True, exist_ok=True)
    _plots(dst, des)
    pub = _public(des)
    (dst / "design.json").write_text(json.dumps(pub, indent=2, default=float) + "\n")
    (dst / "report.md").write_text(_report(pub))
    write_config(des, dst / "filters.yaml")
    for j, d in pub["joints"].items():
        lim = d["limit"]
        why = f"the fit band's top ({d['f_max_hz']:g} Hz)" if lim is None else (
            f"at {lim['next_cutoff_hz']:g} Hz the worst is {lim['worst']:.3f} at "
            f"{lim['at_hz']:g} Hz, " + ("above the measured band" if lim["posture_deg"] is None
                                        else f"posture {lim['posture_deg']} deg"))
        print(f"[ilc-design] joint {j}: Q {d['Q']['cutoff_hz']:g} Hz, notches "
              f"{d['Q']['notches'] or 'none'} (without notches {d['no_notch_cutoff_hz']:g} Hz); "
              f"worst |Q(1 - L PS)| {d['worst']:.3f} at {d['worst_at_hz']:g} Hz; limit: {why}")
    print(f"[ilc-design] report: {dst}/report.md")
    if args.check:
        diffs = check(des, packaged_path())
        for d in diffs:
            print(f"rrr-ilc-design: check: {d}", file=sys.stderr)
        if diffs:
            return EXIT_DIFF
        print("[ilc-design] check: the stored filters are re-derived")
    if args.write_config:
        write_config(des, packaged_path())
        print(f"[ilc-design] wrote {packaged_path()} ({des['feedback']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
