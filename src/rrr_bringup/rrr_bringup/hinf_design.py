"""rrr-hinf-design: re-derive the three H∞ joint controllers (docs/method.md §5.2) and report them.

    rrr-hinf-design [--config PATH] [--out PATH | --write-config] [--check] [--frf SESSION]

Reads the design settings (model, weights) per joint from ``--config`` (default: the
packaged config/hinf.yaml; joints or keys it lacks take the defaults of
:func:`rrr_control.hinf.model.default_settings`), synthesises, prints per joint the order, γ
and the margins of the discrete loop with the two-sample delay (and the source's PD on
the same loops for comparison), and writes the YAML to ``--out`` (default
out/hinf.yaml) or, with ``--write-config``, over the packaged file. ``--check`` writes
nothing and compares the re-derived design with the one stored in the config, by the
properties a user relies on (:func:`rrr_control.hinf.compare.compare_design`: order, γ, stability,
crossover, margins, closed-loop S/T, within :data:`rrr_control.hinf.compare.CHECK_TOLERANCES`),
and runs the MIMO check below on the stored controllers too. The controllers' matrices
and FRFs are not compared: round-off of another machine changes them without changing
the loop.

A MIMO check on rrr_sim's linearised arm (all couplings and the torsion mode, 576
postures) follows the table; the three controllers must keep every posture stable.
``--frf SESSION`` (an rrr-frf session, docs/frf.md) adds the check on the *measured* plant
FRFs of every posture (rrr_bringup.hinf_measured): margins, worst posture, Nyquist count,
joint 1's measured torsion modes against the design model; written to
``SESSION/hinf_measured/``. Where the H∞ loop's resolved Nyquist count differs from its
model's at a posture where the PD's (the law in the loop during the measurement, stable by
construction) holds, a warning names it; the data below a few Hz of a static posture are
friction-dominated, so this is a report, not a gate (docs/hinf.md).

Exit codes: 0 ok; 1 synthesis failed or a loop is unstable (message names the joint and
the reason, or the MIMO check); 2 bad arguments or unreadable/invalid config; 3 ``--check`` found a stored
design that differs from the re-derived one beyond a tolerance, or a stored controller
that leaves a posture of the MIMO check unstable.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from rrr_bringup.hinf_plant_check import plant_check
from rrr_control.hinf import JOINTS, HinfError
from rrr_control.hinf.compare import compare_design
from rrr_control.hinf.config import (default_config_path, load_controllers, load_results,
                                     load_settings, write_config)
from rrr_control.hinf.metrics import analyse, pd_controller
from rrr_control.hinf.synthesis import check_design, synthesize


def _fmt(v, spec):
    width = int(spec.split(".")[0] or 0)
    if isinstance(v, float) and math.isinf(v):
        return "inf".rjust(width)
    if isinstance(v, float) and math.isnan(v):
        return "-".rjust(width)
    return format(v, spec)


def format_table(designs, pd_rows=None) -> str:
    """The per-joint result table (nominal loop; joint 1 also worst case over its family)."""
    head = (f"{'joint':>5} {'order':>7} {'gamma':>7} {'fc[Hz]':>7} {'bw[Hz]':>7} {'GM[dB]':>7} "
            f"{'GMlow':>6} {'PM[deg]':>7} {'mod.m.':>7} {'|S|pk[dB]':>9}  loop")
    lines = [head, "-" * len(head)]
    for d in designs:
        m = d.metrics
        lines.append(f"{d.joint:>5} {f'{d.order_full}->{d.order}':>7} {d.gamma:7.3f} "
                     f"{_fmt(m['fc_hz'], '7.2f')} {_fmt(m['bw_hz'], '7.2f')} {_fmt(m['gm_db'], '7.1f')} "
                     f"{_fmt(m['gm_low_db'], '6.1f')} {_fmt(m['pm_deg'], '7.1f')} {m['modulus_margin']:7.3f} "
                     f"{m['s_peak_db']:9.2f}  nominal")
        if d.robust is not None:
            r = d.robust
            lines.append(f"{'':>5} {'':>7} {'':>7} {'':>7} {'':>7} {_fmt(r['gm_db'], '7.1f')} "
                         f"{'':>6} {_fmt(r['pm_deg'], '7.1f')} {r['modulus_margin']:7.3f} "
                         f"{r['s_peak_db']:9.2f}  worst of {r['n']} postures")
    if pd_rows:
        lines.append("")
        lines.append("source PD (Kp = 1000, Kd = 2 sqrt(1000), derivative by backward difference), "
                     "same discrete loops:")
        for joint, m, r in pd_rows:
            lines.append(f"{joint:>5} {'1':>7} {'-':>7} {_fmt(m['fc_hz'], '7.2f')} {_fmt(m['bw_hz'], '7.2f')} "
                         f"{_fmt(m['gm_db'], '7.1f')} {_fmt(m['gm_low_db'], '6.1f')} {_fmt(m['pm_deg'], '7.1f')} "
                         f"{m['modulus_margin']:7.3f} {m['s_peak_db']:9.2f}  nominal")
            if r is not None:
                lines.append(f"{'':>5} {'':>7} {'':>7} {'':>7} {'':>7} {_fmt(r['gm_db'], '7.1f')} "
                             f"{'':>6} {_fmt(r['pm_deg'], '7.1f')} {r['modulus_margin']:7.3f} "
                             f"{r['s_peak_db']:9.2f}  worst of {r['n']} postures")
    return "\n".join(lines)


#: perturbations of the MIMO plant check: (label, kwargs of hinf_plant_check.plant_check)
PLANT_CASES = (("nominal", {}), ("gain x2", {"gain": 2.0}), ("gain x0.5", {"gain": 0.5}),
               ("+1 sample", {"extra_delay": 1}), ("+2 samples", {"extra_delay": 2}))


def plant_check_report(controllers) -> tuple[str, int | None]:
    """(text, unstable postures of the nominal case): the MIMO loop on
    rrr_sim's linearised arm, H∞ vs the source PD."""
    pd = pd_controller()
    pd_ctl = (pd.A, pd.B.ravel(), pd.C.ravel(), float(pd.D.item()))
    rows, nominal_bad = [], None
    for label, kw in PLANT_CASES:
        h = plant_check(controllers, **kw)
        p = plant_check([pd_ctl] * 3, **kw)
        if not kw:
            nominal_bad = h["unstable"]
        rows.append(f"  {label:<11} H-inf {h['unstable']:>3}/{h['n']} unstable (worst radius "
                    f"{h['rho']:.4f} at {h['posture_deg']})   PD {p['unstable']:>3}/{p['n']} "
                    f"(worst {p['rho']:.4f} at {p['posture_deg']})")
    return ("MIMO check on rrr_sim's linearised arm (torsion mode, couplings; tau = Dbar w; "
            "postures (0, q2, q3) [deg], 15 deg grid):\n" + "\n".join(rows)), nominal_bad


def _check(prog: str, config, designs) -> int:
    """--check: the stored design against the re-derived one (exit 0, 2 or 3)."""
    try:
        stored = load_controllers(config)
        results = load_results(config)
    except HinfError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    bad = []
    for d, ctl in zip(designs, stored):
        items = compare_design(d, ctl, results[d.joint])
        differ = [it for it in items if not it.ok]
        if not differ:
            closest = max((it for it in items if it.tol > 0 and not it.name.startswith("spectral")),
                          key=lambda it: it.diff / it.tol)
            print(f"check joint {d.joint}: all {len(items)} properties of the stored design "
                  f"within tolerance (closest to its tolerance: {closest})")
        else:
            print(f"check joint {d.joint}: {len(differ)} of {len(items)} properties of the stored "
                  "design out of tolerance:")
        for it in differ:
            print(f"check joint {d.joint}: {it}")
            bad.append(f"joint {d.joint} {it.name.split(' (')[0]}")
    mimo = plant_check(stored)
    print(f"check MIMO, stored controllers: {mimo['unstable']}/{mimo['n']} postures "
          f"unstable (worst radius {mimo['rho']:.4f} at {mimo['posture_deg']})")
    if mimo["unstable"]:
        bad.append(f"stored controllers: {mimo['unstable']} unstable postures")
    if bad:
        print(f"{prog}: the stored design differs from the re-derived one ({', '.join(bad)}; "
              "tolerances: rrr_control.hinf.compare.CHECK_TOLERANCES); re-run with "
              "--write-config",
              file=sys.stderr)
        return 3
    return 0


def predict_report(trial: Path, designs, settings, config=None) -> str:
    """The joint-error RMS of a recorded trial and, predicted from it
    (rrr_control.hinf.predict), under the designed controllers: a table."""
    import json

    from rrr_bringup import analysis
    from rrr_bringup.hinf_measured import _ss
    from rrr_control.hinf.predict import predict_error, rms
    from rrr_control.hinf.model import discrete_plant

    s = json.loads((trial / "summary.json").read_text())
    fb = s.get("feedback")
    if fb == "pd":
        k_from = [pd_controller()] * 3
    elif fb == "hinf":
        k_from = [_ss(c) for c in load_controllers(config)]
    else:
        raise ValueError(f"its feedback is {fb!r}; a prediction needs a pd or hinf trial")
    if s.get("status") != "finished":
        raise ValueError(f"the trial is {s.get('status')!r}, not finished: its error is not a "
                         "whole trial's")
    data = analysis.load_bag(Path(s["bag"]) if Path(s["bag"]).is_absolute() else trial / "bag",
                             s["k0"], s["n"], topics=("/e",))
    lines = [f"Predicted from {trial} ({s['n']} samples, {fb} feedback; SISO, "
             "rrr_control.hinf.predict):",
             f"{'joint':>5} {'recorded ' + fb + ' [mrad]':>20} {'H-inf designed [mrad]':>22} {'ratio':>6}"]
    for j, d in zip(JOINTS, designs):
        e = data.e[:, j - 1]
        if not np.all(np.isfinite(e)):
            raise ValueError(f"joint {j}: the bag lacks samples of /e")
        got = predict_error(e, discrete_plant(j, settings[j][0]), k_from[j - 1], d.discrete())
        lines.append(f"{j:>5} {rms(e) * 1e3:20.3f} {rms(got) * 1e3:22.3f} "
                     f"{rms(got) / rms(e):6.2f}")
    return "\n".join(lines)


def _family_from_frf(session: Path, settings):
    """settings with joint 1's model.family_modes taken from the session's measured FRFs."""
    import dataclasses

    from rrr_control.hinf.measured import family_modes_from_frf

    path = session / "frf_J1.npz"
    if not path.exists():
        raise ValueError(f"no joint-1 FRFs ({path.name}): measure joint 1 (rrr-frf --joints 1)")
    with np.load(path) as z:
        modes = family_modes_from_frf(z["f_hz"], z["P"])
        n = len(z["P"])
    if not modes:
        raise ValueError("no torsion mode found in the joint-1 FRFs")
    model, weights = settings[1]
    print(f"joint 1 posture family: {len(modes)} measured modes from {n} postures of {session} "
          "[f_res Hz, ratio]: " + ", ".join(f"[{f:g}, {r:g}]" for f, r in modes))
    return {**settings, 1: (dataclasses.replace(model, family_modes=modes), weights)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-hinf-design", description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", type=Path, default=None,
                    help="hinf.yaml to take the design settings (and, for --check, the stored "
                         "controllers) from; default: the packaged config/hinf.yaml")
    dest = ap.add_mutually_exclusive_group()
    dest.add_argument("--out", type=Path, default=None,
                      help="where to write the re-derived hinf.yaml (default out/hinf.yaml)")
    dest.add_argument("--write-config", action="store_true",
                      help="overwrite the packaged config/hinf.yaml")
    ap.add_argument("--check", action="store_true",
                    help="write nothing; compare the re-derived controllers with the stored ones")
    ap.add_argument("--frf", type=Path, default=None,
                    help="an rrr-frf session: check the controllers on its measured plant FRFs")
    ap.add_argument("--family-from-frf", type=Path, default=None, metavar="SESSION",
                    help="an rrr-frf session: joint 1's posture family gets the torsion modes "
                         "measured at its postures (model.family_modes), then the synthesis")
    ap.add_argument("--predict", type=Path, default=None, metavar="TRIAL",
                    help="a recorded trial folder (rrr-trial, rrr-demo): predict its joint-error RMS "
                         "under the designed controllers from its error under its own feedback")
    args = ap.parse_args(argv)
    if args.predict is not None and not (args.predict / "summary.json").exists():
        ap.error(f"--predict {args.predict}: not a trial folder (no summary.json)")
    for opt, path in (("--frf", args.frf), ("--family-from-frf", args.family_from_frf)):
        if path is not None and not (path / "models.yaml").exists():
            ap.error(f"{opt} {path}: not an analysed rrr-frf session (no models.yaml)")

    prog = "rrr-hinf-design"
    try:
        settings = load_settings(args.config)
    except HinfError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    if args.family_from_frf is not None:
        try:
            settings = _family_from_frf(args.family_from_frf, settings)
        except (OSError, KeyError, ValueError) as exc:
            print(f"{prog}: --family-from-frf {args.family_from_frf}: {exc}", file=sys.stderr)
            return 2

    designs = []
    t0 = time.perf_counter()
    for j in JOINTS:
        model, weights = settings[j]
        try:
            d = synthesize(j, weights, model)
        except HinfError as exc:
            print(f"{prog}: synthesis failed: {exc}", file=sys.stderr)
            return 1
        bad = check_design(d)
        if bad:
            print(f"{prog}: synthesis failed: " + "; ".join(bad), file=sys.stderr)
            return 1
        designs.append(d)
    elapsed = time.perf_counter() - t0

    pd_rows = []
    for j in JOINTS:
        nominal, robust = analyse(j, pd_controller(), settings[j][0])
        pd_rows.append((j, nominal, robust))
    print("H-infinity joint controllers, discrete loop L = ZOH(P) z^-2 K(z), Ts = 1 ms "
          f"(synthesis {elapsed:.1f} s)")
    print(format_table(designs, pd_rows))
    report, plant_bad = plant_check_report([d.controller for d in designs])
    print(report)
    if plant_bad:
        print(f"{prog}: synthesis failed: the controllers destabilise rrr_sim's linearised arm at "
              f"{plant_bad} postures (see the MIMO check above)", file=sys.stderr)
        return 1

    if args.frf is not None:
        from rrr_bringup import hinf_measured
        res = hinf_measured.analyse_session(args.frf, [d.controller for d in designs], settings)
        text, _ = hinf_measured.report(res)
        print(text)
        dst = args.frf / "hinf_measured"
        hinf_measured.write(res, dst)
        print(f"measured-FRF report: {dst}/report.md")
        # the data decide only where the PD count, the law in the loop while measuring (stable
        # by construction), is resolved and stable; elsewhere they are not conclusive
        seen = [(j, dj["postures_deg"][i]) for j, dj in res["joints"].items()
                for i, (m, p) in enumerate(zip(dj["hinf"]["loops"], dj["pd"]["loops"]))
                if m["winding_resolved"] and not m["stable"] and p["stable"]]
        if seen:
            print(f"{prog}: warning: on the measured FRFs the H-inf loop winds differently from "
                  f"its model at {len(seen)} postures where the PD count holds (e.g. joint "
                  f"{seen[0][0]} at {seen[0][1]} deg): see docs/hinf.md on the measured "
                  "frequency responses", file=sys.stderr)

    if args.predict is not None:
        try:
            print(predict_report(args.predict, designs, settings, args.config))
        except (OSError, KeyError, ValueError, HinfError) as exc:
            print(f"{prog}: --predict {args.predict}: {exc}", file=sys.stderr)
            return 2

    if args.check:
        return _check(prog, args.config, designs)

    out = default_config_path() if args.write_config else (args.out or Path("out/hinf.yaml"))
    try:
        write_config(designs, out)
    except OSError as exc:
        print(f"{prog}: cannot write {out}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
