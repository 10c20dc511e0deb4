"""rrr-frf: measure the frequency responses of the remaining dynamics over the node graph.

    rrr-frf [--load rod] [--feedback pd|hinf] [--postures source|quick] [--joints 1,2,3]
            [--out out/frf/<time>] [--resume] [--torque-share 0.6] [--periods 6]
            [--f-hi 250] [--low-boost 5] [bringup options: --mode --seed --set node.param=value --config]

docs/frf.md. Per experiment (one excited joint at one posture), one trial over the graph:

1. trajectory_node (``type: static``) moves from home to the posture and holds it; the
   runner sets ``static.q`` on the running node before each trial (the node validates the
   new plan first);
2. the trial's /u_ilc carries the excitation (a periodic multisine, rrr_ilc.frf.Excitation)
   on the excited joint, starting ``settle`` seconds after the posture is reached: it adds
   to the linearised input v of computed torque (docs/method.md §5.1), under the trial's
   feedback (PD or H∞);
3. from the bag alone: r = the u_ilc the controller applied (/controller/state; checked
   against what was sent), u = v − q̈_r (the total linearised input), q = q_r − e (the
   calibrated encoder angle); PS (every joint's angle, so the cross terms too), S and
   P = PS / S per excited line, with coherence (rrr_ilc.frf.closed_loop_frf). A trial
   that did not finish, saturated a motor or applied another u_ilc gives no FRF.

After all experiments, per joint: the average and min-max nominal FRFs of P and PS over the
postures, a parametric model of each fitted to the nominal (rrr_ilc.fit, delay explicit,
up to ``fit_hz``), the fit error per band, the largest cross coupling per band; Bode plots
of every posture with the nominal and the fit. Output (``--out``):

    manifest.json                 settings, experiments and their status (--resume)
    J<j>_P<nn>/bag, summary.json  the trial of each experiment
    J<j>_P<nn>/frf.npz            its FRFs (f_hz, PS (3, nf), S, P, coherences, sigmas)
    frf_J<j>.npz                  every posture of joint j, the nominal FRFs, the fits
    models.yaml                   the fitted models (input of rrr-ilc-design)
    bode_J<j>.png, cross_J<j>.png, report.md, report.json

Only the analysis reads the plant's truth: nothing here does.

Exit codes: 0 every experiment gave an FRF; 1 one failed (the others are kept: --resume
repeats it); 2 bad options or configuration.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import signal
import sys
import time
from pathlib import Path

import numpy as np

from rrr_bringup.bringup import add_graph_arguments, graph_overrides
from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import GraphError
from rrr_bringup.signals import exit_code_of, install_signal_handlers
from rrr_bringup.trial import (EXIT_ABORTED, EXIT_OK, TrialError, TrialRunner, TrialSpec,
                               error_exit_code)
from rrr_bringup.trial_plan import plan_n, trajectory_params
from rrr_bringup.trial_summary import summarise
from rrr_common.protocol import Ts
from rrr_ilc.frf import Excitation, FrfError, closed_loop_frf, cross_coupling

EXIT_CONFIG = 2
DEG = math.pi / 180
ANGLES = (0.0, 90.0, 180.0, 270.0)
#: fit band per joint [Hz] (the source: P⁰ good up to 70-90 Hz; joint 1's model to 70 Hz)
FIT_HZ = (70.0, 90.0, 90.0)
#: bands of the fit-error and cross-coupling tables [Hz]
BANDS = ((1.0, 10.0), (10.0, 30.0), (30.0, 70.0), (70.0, 150.0), (150.0, 250.0))
SETTLE_S = 1.0      # rest at the posture before the excitation starts
FRICTION_OVERRIDES = ["controller_node.pd_friction_speed=estimate"]
"""The FRF trials take the model's friction from the speed estimate with PD too: their
reference rests while the excitation runs (where ``reference`` takes the estimate anyway),
and the move to the posture then leaves the arm as the measured FRFs of the packaged
learning filters were taken (docs/method.md §5.1; with the reference's sign in the move the
joint-3 FRF of tests/integration/test_frf_graph.py came out 1.57x uneven over 3-15 Hz
against its bound of 1.5). A user's --set comes after and wins."""
TAIL_S = 0.3        # rest after it (the trial's last samples)
T_MOVE_S = 3.0      # home -> posture (trajectory.yaml static.t_move)


def postures(kind: str, joints) -> list[tuple[int, tuple[float, float, float]]]:
    """(joint 0-based, q [rad]) of every experiment. ``source``: joint 1 at the 16 postures
    q2, q3 in {0, 90, 180, 270} deg; joint 2 at q3 in those four (q2 = 0); joint 3 at q2 in
    those four (q3 = 90 deg); q1 = 0 throughout (it does not change the dynamics).
    ``quick``: two postures per joint (a check that the chain works)."""
    a = ANGLES if kind == "source" else (0.0, 90.0)
    out = []
    for j in joints:
        if j == 0:
            qs = [(0.0, q2, q3) for q2 in a for q3 in (a if kind == "source" else (90.0,))]
        elif j == 1:
            qs = [(0.0, 0.0, q3) for q3 in a]
        else:
            qs = [(0.0, q2, 90.0) for q2 in a]
        out += [(j, tuple(v * DEG for v in q)) for q in qs]
    return out


def excitation_for(joint: int, load: str, qs, share: float, base: Excitation) -> Excitation:
    """The excitation of ``joint`` with its RMS [rad/s²] chosen so that the model torque
    D_jj(q) · r stays within ``share`` of the motor limit at its peak, at every posture
    (nominal inertia of the load; the feedback adds to it, so keep share well below 1)."""
    from rrr_kinematics.dynamics import Dynamics
    dyn = Dynamics(load=load)
    d_max = max(float(dyn.D(np.asarray(q))[joint, joint]) for q in qs)
    unit = Excitation(**{**base.to_dict(), "rms": 1.0})
    crest = float(np.max(np.abs(unit.period())))
    tau_max = float(dyn.tau_max[joint])
    rms = share * tau_max / (crest * d_max)
    return Excitation(**{**base.to_dict(), "rms": rms})


def _say(quiet: bool, text: str) -> None:
    if not quiet:
        print(text, flush=True)


def read_experiment(bag, u_sent: np.ndarray, joint: int, i0: int, ex: Excitation, meta: dict):
    """The closed-loop FRFs of one experiment's bag (FrfError naming the problem)."""
    from rrr_bringup.analysis import load_bag
    from rrr_ilc.identify_data import NEEDED
    td = load_bag(bag, topics=NEEDED)
    for base in NEEDED:
        missing = td.missing(base)
        if missing:
            raise FrfError(f"{bag}: {base} lacks {len(missing)} of {td.n} samples (first k = "
                           f"{missing[0]}): the trial is incomplete, no FRF from it")
    q9, ctrl = td.arrays["q_r9"], td.arrays["ctrl12"]
    r = ctrl[:, 9 + joint]
    bad = np.flatnonzero(r != u_sent[:, joint])
    if bad.size:
        raise FrfError(f"{bag}: the controller applied u_ilc {r[bad[0]]!r} at trial sample "
                       f"{int(bad[0])}, {u_sent[bad[0], joint]!r} was sent")
    u = ctrl[:, 6:9] - q9[:, 6:9]
    q = q9[:, 0:3] - td.e
    w = slice(i0, i0 + ex.n)
    return closed_loop_frf(r[w], u[w], q[w], ex, joint, meta), td


def run_experiments(args, out: Path, excitations, manifest: dict) -> str:
    """Run the experiments not yet done; returns '' or why the session stopped."""
    from rrr_ilc.cli.identify import SESSION_WAITS
    graph = Graph(args.config, mode=args.mode, seed=args.seed,
                  overrides=SESSION_WAITS + ["trajectory_node.type=static",
                             f"trajectory_node.static.t_move={T_MOVE_S}"]
                  + FRICTION_OVERRIDES
                  + [f"trajectory_node.static.t_hold={manifest['t_hold_s']}"]
                  + graph_overrides(args), namespace=args.namespace, log_dir=out / "logs",
                  echo="warn", compose=args.compose)
    params = trajectory_params(graph)
    todo = [e for e in manifest["experiments"] if e["status"] != "ok"]
    if not todo:
        return ""
    stop = ""
    with graph, TrialRunner(graph, progress=not args.quiet, fault_timeout=40.0) as runner:
        graph.start(wait=False)
        for num, e in enumerate(todo):
            j, q, name = e["joint"] - 1, tuple(e["q"]), e["name"]
            ex = excitations[j]
            folder = out / name
            if folder.exists():   # a failed attempt: keep it aside, its bag name is taken
                shutil.move(str(folder), str(out / f"{name}.failed-{time.strftime('%H%M%S')}"))
            runner.set_remote_params({"static.q": [float(v) for v in q]})
            n = plan_n({**params, "static.q": list(q)})
            i0 = int(round((T_MOVE_S + SETTLE_S) / Ts))
            u = np.zeros((n, 3))
            u[i0:i0 + ex.n, j] = ex.signal()
            tid = e["index"]
            _say(args.quiet, f"[frf] {name}: joint {j + 1} at q = "
                             f"{np.round(np.degrees(q), 1).tolist()} deg, rms {ex.rms:.3g} rad/s²")
            res = runner.run_trial(TrialSpec("static", args.feedback, n=n, name=name,
                                             trial_id=tid, u_ilc=u), out, analyse=False)
            if res.ok and num + 1 < len(todo):
                runner.announce(todo[num + 1]["index"])   # homing holds for it meanwhile
            summarise(res, plots=False)
            if not res.ok:
                e["status"], e["reason"] = "failed", f"trial {res.status}: {res.reason}"
                stop = f"{name}: {e['reason']}"
                _write_manifest(out, manifest)
                break
            sat = (res.summary.get("saturation") or {}).get("samples") or 0
            try:
                if sat:
                    raise FrfError(f"{sat} samples saturated a motor: the response is not "
                                   "linear; lower --torque-share")
                cl, _ = read_experiment(res.bag, u, j, i0, ex,
                                        {"q": list(q), "name": name, "feedback": args.feedback})
            except (FrfError, ValueError) as ex_:
                e["status"], e["reason"] = "failed", str(ex_)
                stop = f"{name}: {ex_}"
                _write_manifest(out, manifest)
                break
            save_experiment(folder / "frf.npz", cl)
            e["status"], e["reason"] = "ok", ""
            e["median_coherence"] = float(np.median(cl.PS[j].coherence))
            _write_manifest(out, manifest)
            _say(args.quiet, f"[frf] {name}: median coherence {e['median_coherence']:.4f}, "
                             f"|P| at 10 Hz {abs(np.interp(10, cl.P.f_hz, np.abs(cl.P.H))):.3g}")
    return stop


def save_experiment(path: Path, cl) -> None:
    np.savez(path, f_hz=cl.S.f_hz, PS=np.array([f.H for f in cl.PS]),
             PS_coherence=np.array([f.coherence for f in cl.PS]),
             PS_sigma=np.array([f.sigma for f in cl.PS]), S=cl.S.H, S_coherence=cl.S.coherence,
             P=cl.P.H, P_coherence=cl.P.coherence, P_sigma=cl.P.sigma, joint=cl.joint,
             meta=json.dumps(cl.P.meta))


def load_experiment(path: Path) -> dict:
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    d["meta"] = json.loads(str(d["meta"]))
    d["joint"] = int(d["joint"])
    return d


def _write_manifest(out: Path, manifest: dict) -> None:
    tmp = out / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=2) + "\n")
    tmp.replace(out / "manifest.json")


def analyse(out: Path, manifest: dict, quiet: bool = False) -> dict:
    """Nominal FRFs, fits, fit errors, cross coupling, plots and the report of a session."""
    import yaml
    from rrr_ilc.fit import FitError, band_errors, fit_auto
    from rrr_ilc.frf import nominal_average, nominal_minmax
    delay = int(manifest["delay_samples"]) + 1   # the loop's samples + the hold's one
    report = {"load": manifest["load"], "feedback": manifest["feedback"], "joints": {},
              "excitations": manifest["excitations"], "delay_fit": delay}
    models = {"load": manifest["load"], "feedback": manifest["feedback"],
              "session": str(out), "joints": {}}
    for j in sorted({e["joint"] for e in manifest["experiments"]}):
        exps = [e for e in manifest["experiments"] if e["joint"] == j and e["status"] == "ok"]
        if not exps:
            continue
        data = [load_experiment(out / e["name"] / "frf.npz") for e in exps]
        f = data[0]["f_hz"]
        P = np.array([d["P"] for d in data])
        PS = np.array([d["PS"][j - 1] for d in data])
        coh = np.array([d["PS_coherence"][j - 1] for d in data])
        nomP, nomPS = nominal_average(P), nominal_average(PS)
        mmP, radP = nominal_minmax(P)
        mmPS, radPS = nominal_minmax(PS)
        fit_hz = FIT_HZ[j - 1]
        w = np.min(coh, axis=0)
        rep = {"postures_deg": [np.round(np.degrees(e["q"]), 1).tolist() for e in exps],
               "fit_hz": fit_hz, "median_coherence": float(np.median(coh))}
        fits = {}
        for label, H, rigid in (("P", nomP, 2), ("PS", nomPS, 0)):
            try:
                res, table = fit_auto(f, H, delay=delay, rigid=rigid, weight=w, f_max_hz=fit_hz)
            except FitError as ex:
                rep[f"fit_{label}"] = {"error": str(ex)}
                continue
            fits[label] = res
            rep[f"fit_{label}"] = {"order": res.na, "orders": table,
                                   "bands": band_errors(res, [(lo, min(hi, fit_hz))
                                                              for lo, hi in BANDS if lo < fit_hz]),
                                   "median_rel_error": float(np.median(res.rel_error)),
                                   "max_rel_error": float(np.max(res.rel_error))}
        cross = [cross_coupling([_Frf(f, d["PS"][i], d["PS_sigma"][i]) for i in range(3)],
                                j - 1, BANDS) for d in data]
        rep["cross_coupling"] = [max((c[b] for c in cross), key=lambda x: x["max_ratio"])
                                 | {"posture_deg": rep["postures_deg"][
                                     int(np.argmax([c[b]["max_ratio"] for c in cross]))]}
                                 for b in range(len(BANDS))]
        rep["spread"] = {"P_rel_radius_median": float(np.median(radP / np.abs(mmP))),
                         "PS_rel_radius_median": float(np.median(radPS / np.abs(mmPS)))}
        report["joints"][str(j)] = rep
        np.savez(out / f"frf_J{j}.npz", f_hz=f, P=P, PS=PS, coherence=coh, nominal_P=nomP,
                 nominal_PS=nomPS, minmax_P=mmP, minmax_PS=mmPS, radius_P=radP,
                 radius_PS=radPS, q=np.array([e["q"] for e in exps]),
                 fit_P=fits["P"].model.response(f) if "P" in fits else np.full(f.shape, np.nan),
                 fit_PS=fits["PS"].model.response(f) if "PS" in fits else np.full(f.shape, np.nan))
        models["joints"][j] = {
            "postures": [list(map(float, e["q"])) for e in exps], "fit_hz": fit_hz,
            **{f"model_{k}": v.model.to_dict() for k, v in fits.items()}}
        _plot_joint(out, j, f, P, PS, nomP, nomPS, fits, rep["postures_deg"], data)
    (out / "models.yaml").write_text(yaml.safe_dump(models, sort_keys=False))
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    (out / "report.md").write_text(_report_md(report, manifest))
    return report


class _Frf:
    def __init__(self, f, H, sigma):
        self.f_hz, self.H, self.sigma = f, H, sigma


def _plot_joint(out, j, f, P, PS, nomP, nomPS, fits, labels, data) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for col, (name, H, nom, key) in enumerate((("P (v → q)", P, nomP, "P"),
                                               ("PS (r → q)", PS, nomPS, "PS"))):
        for i, h in enumerate(H):
            ax[0, col].loglog(f, np.abs(h), lw=0.6, alpha=0.6)
            ax[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(h))), lw=0.6, alpha=0.6)
        ax[0, col].loglog(f, np.abs(nom), "k", lw=1.5, label="average")
        ax[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(nom))), "k", lw=1.5)
        if key in fits:
            m = fits[key].model.response(f)
            ax[0, col].loglog(f, np.abs(m), "r--", lw=1.2, label=f"fit (order {fits[key].na})")
            ax[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(m))), "r--", lw=1.2)
        ax[0, col].set_title(f"joint {j}: {name}, {len(H)} postures")
        ax[0, col].legend(fontsize=8)
        ax[1, col].set_xlabel("f [Hz]")
    ax[0, 0].set_ylabel("|.| [rad/(rad/s²)]")
    ax[1, 0].set_ylabel("phase [deg]")
    fig.tight_layout()
    fig.savefig(out / f"bode_J{j}.png", dpi=110)
    plt.close(fig)
    fig, a = plt.subplots(figsize=(8, 4))
    for d, lab in zip(data, labels):
        for i in range(3):
            if i != j - 1:
                a.loglog(f, np.abs(d["PS"][i] / d["PS"][j - 1]), lw=0.6,
                         label=f"q{i + 1}/q{j} at {lab}" if len(data) <= 4 else None)
    a.set_title(f"cross coupling: |PS_ij / PS_jj|, joint {j} excited")
    a.set_xlabel("f [Hz]")
    if len(data) <= 4:
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f"cross_J{j}.png", dpi=110)
    plt.close(fig)


def _report_md(rep: dict, manifest: dict) -> str:
    lines = [f"# FRF measurement: load {rep['load']}, feedback {rep['feedback']}", "",
             f"Session {manifest.get('out')}; {sum(e['status'] == 'ok' for e in manifest['experiments'])}"
             f" of {len(manifest['experiments'])} experiments; measured in "
             f"{manifest.get('wall_s', float('nan')):.0f} s wall time. Fit delay "
             f"{rep['delay_fit']} samples.", ""]
    for j, r in rep["joints"].items():
        lines += [f"## Joint {j}", "",
                  f"{len(r['postures_deg'])} postures (q deg): {r['postures_deg']}; median "
                  f"coherence {r['median_coherence']:.4f}; spread over postures (min-max "
                  f"radius / |centre|, median): P {r['spread']['P_rel_radius_median']:.3f}, PS "
                  f"{r['spread']['PS_rel_radius_median']:.3f}.", ""]
        for label in ("P", "PS"):
            fr = r.get(f"fit_{label}", {})
            if "error" in fr:
                lines += [f"Fit of {label}: failed: {fr['error']}", ""]
                continue
            lines += [f"Fit of the nominal {label} (order {fr['order']}, up to {r['fit_hz']:g} Hz):"
                      f" median relative error {fr['median_rel_error']:.4f}, max "
                      f"{fr['max_rel_error']:.4f}", "", "| band [Hz] | median | max |",
                      "|---|---|---|"]
            lines += [f"| {b['band_hz'][0]:g}-{b['band_hz'][1]:g} | {b['median_rel_error']:.4f} | "
                      f"{b['max_rel_error']:.4f} |" for b in fr["bands"]
                      if b["median_rel_error"] is not None]
            lines.append("")
        lines += ["Largest cross coupling |PS_ij / PS_jj| (i ≠ j) per band, over the lines where "
                  "the cross term stands out of its noise (> 3 sigma); floor: the largest "
                  "3 sigma / |PS_jj| of the other lines (motion not caused by the excitation):",
                  "", "| band [Hz] | ratio | at [Hz] | output joint | posture [deg] | floor |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {c['band_hz'][0]:g}-{c['band_hz'][1]:g} | {c['max_ratio']:.4f} | "
                  f"{c['at_hz']} | {c['output_joint']} | {c['posture_deg']} | {c['floor']:.4f} |"
                  for c in r["cross_coupling"]]
        lines += ["", f"![bode](bode_J{j}.png)", ""]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-frf", description=__doc__.splitlines()[0])
    ap.add_argument("--feedback", choices=("pd", "hinf"), default="pd")
    ap.add_argument("--postures", choices=("source", "quick"), default="source")
    ap.add_argument("--joints", default="1,2,3", help="excited joints, e.g. 1,3")
    ap.add_argument("--out", default=None, help="session folder (default out/frf/<time>)")
    ap.add_argument("--resume", action="store_true", help="continue the session in --out")
    ap.add_argument("--torque-share", type=float, default=0.6,
                    help="peak model torque of the excitation as a share of the motor limit")
    ap.add_argument("--periods", type=int, default=6, help="recorded periods (1 s each)")
    ap.add_argument("--f-hi", type=float, default=250.0, help="top of the excited band [Hz]")
    ap.add_argument("--low-boost", type=float, default=5.0,
                    help="amplitude factor of the lines up to 10 Hz (above friction's stick-slip)")
    ap.add_argument("--analyse-only", action="store_true",
                    help="no trials: analyse the experiments in --out again")
    ap.add_argument("--quiet", action="store_true")
    add_graph_arguments(ap)
    args = ap.parse_args(argv)
    try:
        joints = sorted({int(x) - 1 for x in args.joints.split(",") if x.strip()})
        if not joints or any(j not in (0, 1, 2) for j in joints):
            raise ValueError
    except ValueError:
        ap.error(f"--joints {args.joints!r}: a comma-separated list of 1, 2, 3")
    if not 0 < args.torque_share <= 0.8:
        ap.error(f"--torque-share {args.torque_share}: must be in (0, 0.8]")
    if (args.resume or args.analyse_only) and not args.out:
        ap.error("--resume and --analyse-only need --out")
    load = args.load or "rod"
    args.load = load
    out = Path(args.out or Path("out") / "frf" / time.strftime("%Y%m%d-%H%M%S"))
    mf = out / "manifest.json"
    try:
        if mf.exists():
            if not (args.resume or args.analyse_only):
                print(f"rrr-frf: {out} holds a session already: --resume continues it",
                      file=sys.stderr)
                return EXIT_CONFIG
            manifest = json.loads(mf.read_text())
            if manifest["load"] != load or manifest["feedback"] != args.feedback:
                print(f"rrr-frf: {out} was measured with load {manifest['load']}, feedback "
                      f"{manifest['feedback']}; not {load}, {args.feedback}", file=sys.stderr)
                return EXIT_CONFIG
            excitations = [Excitation.from_dict(d) for d in manifest["excitations"]]
        else:
            if args.analyse_only:
                print(f"rrr-frf: no session in {out}", file=sys.stderr)
                return EXIT_CONFIG
            base = Excitation(periods=args.periods, f_hi_hz=args.f_hi, low_boost=args.low_boost)
            base.check()
            exps = postures(args.postures, joints)
            excitations = [excitation_for(j, load, [q for jj, q in exps if jj == j] or
                                          [(0.0, 0.0, math.pi / 2)], args.torque_share, base)
                           for j in range(3)]
            cp = trajectory_params(Graph(args.config, overrides=graph_overrides(args)),
                                   node="controller_node")
            manifest = {"load": load, "feedback": args.feedback, "out": str(out),
                        "postures": args.postures, "torque_share": args.torque_share,
                        "delay_samples": int(cp.get("delay_samples", 2)),
                        "excitations": [e.to_dict() for e in excitations],
                        "t_hold_s": SETTLE_S + excitations[0].n * Ts + TAIL_S,
                        "experiments": [{"index": i + 1, "joint": j + 1, "q": list(q),
                                         "name": f"J{j + 1}_P{i + 1:02d}", "status": "pending"}
                                        for i, (j, q) in enumerate(exps)]}
            out.mkdir(parents=True, exist_ok=True)
            _write_manifest(out, manifest)
    except (FrfError, ValueError, KeyError) as ex:
        print(f"rrr-frf: {ex}", file=sys.stderr)
        return EXIT_CONFIG
    install_signal_handlers()
    t0 = time.monotonic()
    stop = ""
    try:
        if not args.analyse_only:
            stop = run_experiments(args, out, excitations, manifest)
            manifest["wall_s"] = manifest.get("wall_s", 0.0) + time.monotonic() - t0
            _write_manifest(out, manifest)
    except (TrialError, GraphError) as ex:
        print(f"rrr-frf: {ex}", file=sys.stderr)
        return error_exit_code(ex)
    except KeyboardInterrupt as ex:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(f"rrr-frf: interrupted ({ex or 'SIGINT'}); {out} keeps every finished "
              "experiment (continue with --resume)", file=sys.stderr)
        return exit_code_of(ex)
    rep = analyse(out, manifest, args.quiet)
    _say(args.quiet, f"[frf] report: {out}/report.md")
    if stop:
        print(f"rrr-frf: stopped: {stop} (--resume repeats it)", file=sys.stderr)
        return EXIT_ABORTED
    return EXIT_OK if rep["joints"] else EXIT_ABORTED


if __name__ == "__main__":
    sys.exit(main())
