"""rrr-main, the main job (./run): learn the writing task with PD and with H∞ feedback.

    ./run [--trials 10] [--feedbacks pd,hinf] [--repeat 0] [--out out] [--text TEXT]
          [bringup options: --mode --seed --load --model --set node.param=value]

1. References, offline: the writing task and the circle through the inverse kinematics and
   the model's inverse dynamics, to out/references/ (rrr_bringup.demo.references).
2. One node graph (rrr_bringup's bringup.yaml, lock-step, seeded, the session waits of
   rrr-learn): the arm homes from the plant's random start, then a learning session per
   feedback law in turn (rrr_ilc.cli.learn.Learner: trial, bag, offline update from the
   bag, next trial; the arm homes before each trial), each in out/learn/<feedback>/ with
   its own report (rrr_ilc.learn_report). ``--repeat K`` adds K trials per law with the
   learnt u and no learning: the non-reproducible floor.
3. The comparison: out/report.md and out/report.json (RMS per trial, reduction factors,
   the trial from which each error stays within 1.2x of its final value, the offline
   update time, the source's figures beside ours) and out/learning.png (RMS per trial of
   both laws). README "Reading the report" explains it.

Every run starts the sessions afresh (out/learn/<feedback>/ is replaced). Exit code 0 if
everything ran; 1 a trial aborted or a session stopped (the message says which and why;
every complete trial stays in its folder); 2 a bad option or configuration; 130 / 143
interrupted.
"""
from __future__ import annotations

import argparse
import json
import shutil
import signal
import sys
import time
from pathlib import Path

import numpy as np

from rrr_bringup.bringup import add_graph_arguments
from rrr_bringup.demo import DemoError, references
from rrr_bringup.graph_config import GraphError
from rrr_bringup.signals import exit_code_of, install_signal_handlers
from rrr_bringup.trial import TrialError, TrialRunner, error_exit_code
from rrr_bringup.trial_plan import trajectory_params
from rrr_ilc.cli.learn import ConfigProblem, Learner, SessionOptions, graph_for, open_session
from rrr_ilc.learn_report import write_report

LABELS = {"pd": "PD", "hinf": "H∞"}
SOURCE = {
    "pd": "14 / 10 / 13x on the joints and 13 / 20 / 10x at the tip, in 7-8 trials "
          "(final errors above the non-reproducible floor, unexplained)",
    "hinf": "final tip RMS a few tenths of a mm per axis",
}
"""The source's figures (docs/learning.md "The source's results"), shown beside ours."""
GOALS = {"pd": "at least 30x smaller RMS on every joint and tip axis within 6 trials",
         "hinf": "final tip RMS at most 0.05 mm per axis"}


def _say(text: str) -> None:
    print(text, flush=True)


def compare(out: Path, reps: dict[str, dict]) -> tuple[list[str], str]:
    """out/report.md, out/report.json and out/learning.png from the sessions' reports:
    (the files, the comparison table)."""
    (out / "report.json").write_text(json.dumps(reps, indent=2) + "\n")
    lines = ["# The writing task learnt with PD and with H∞ feedback", "",
             "Simulated plant with every effect on, lock-step, seeded; each session's own "
             "report (per-trial table, error plots and spectra, the learnt u) is in "
             "learn/<feedback>/report.md. Joint error e = q_r − q from the encoders; tip "
             "error from the encoders through the forward kinematics; true tip from the "
             "plant's tip sensor (deflection included).", "",
             "| | trials | first RMS e1 / e2 / e3 [mrad] | last | reduction | within 1.2x "
             "from trial | first tip x / y / z [mm] | last | reduction | last true tip [mm] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    head = len(lines) - 2
    f = lambda v, d=3: " / ".join(f"{x:.{d}f}" for x in v) if v else "-"  # noqa: E731
    for fb, r in reps.items():
        tr = r["trials"]
        if not tr:
            lines.append(f"| {LABELS[fb]} | 0 | - | - | - | - | - | - | - | - |")
            continue
        lines.append(
            f"| {LABELS[fb]} | {len(tr)} | {f(tr[0]['rms_e_mrad'])} | {f(tr[-1]['rms_e_mrad'])} "
            f"| {f(r.get('reduction_joint'), 1)} | {' / '.join(map(str, r['within_1_2_joint']))} "
            f"| {f(tr[0]['tip_rms_mm'])} | {f(tr[-1]['tip_rms_mm'])} "
            f"| {f(r.get('reduction_tip'), 1)} | {f(tr[-1]['tip_rms_true_mm'])} |")
    table = "\n".join(lines[head:])
    lines += ["", "Goals and the source:", ""]
    for fb, r in reps.items():
        lines.append(f"- {LABELS[fb]}-ILC: goal {GOALS[fb]}; source: {SOURCE[fb]}. Longest "
                     f"offline update {r.get('update_s_max', float('nan')):.2f} s.")
        fl = r.get("floor")
        if fl and "joint" in fl:
            lines.append(f"  Final / non-reproducible floor ({fl['K']} repeated trials): joints "
                         f"{f(fl['joint']['ratio'], 2)}"
                         + (f", tip {f(fl['tip']['ratio'], 2)}" if "tip" in fl else ""))
        for t in r["trials"]:
            if t["reason"]:
                lines.append(f"  - trial {t['trial']}: {t['action']}: {t['reason']}")
    lines += ["", "![learning](learning.png)", ""]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    _plot(out / "learning.png", reps)
    return [str(out / "report.md"), str(out / "report.json"), str(out / "learning.png")], table


def _plot(path: Path, reps: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.2))
    styles = {"pd": "o-", "hinf": "s--"}
    for fb, r in reps.items():
        tr = r["trials"]
        if not tr:
            continue
        x = np.arange(1, len(tr) + 1)
        E = np.array([t["rms_e_mrad"] for t in tr])
        for j in range(3):
            axs[0].semilogy(x, E[:, j], styles[fb], ms=3, label=f"{LABELS[fb]} e{j + 1}")
        if all(t["tip_rms_mm"] for t in tr):
            T = np.array([t["tip_rms_mm"] for t in tr])
            for j in range(3):
                axs[1].semilogy(x, T[:, j], styles[fb], ms=3, label=f"{LABELS[fb]} tip {'xyz'[j]}")
    axs[0].set_title("joint error RMS per trial [mrad]")
    axs[1].set_title("tip error RMS per trial [mm]")
    for ax in axs:
        ax.set_xlabel("trial")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="./run", description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=10,
                    help="learning trials per feedback law (default 10, as in the source)")
    ap.add_argument("--feedbacks", default="pd,hinf", help="laws in turn (default pd,hinf)")
    ap.add_argument("--repeat", type=int, default=0, metavar="K",
                    help="then K trials per law with the learnt u, no learning (the floor)")
    ap.add_argument("--out", default="out", help="output folder (default: out/)")
    ap.add_argument("--text", help="text of the writing task (default: config)")
    add_graph_arguments(ap)
    args = ap.parse_args(argv)
    fbs = [f.strip() for f in args.feedbacks.split(",") if f.strip()]
    if not fbs or any(f not in LABELS for f in fbs) or len(set(fbs)) != len(fbs):
        ap.error(f"--feedbacks {args.feedbacks!r}: pd and/or hinf, each once")
    if args.trials < 1:
        ap.error(f"--trials {args.trials}: at least 1")
    if args.repeat < 0 or args.repeat == 1:
        ap.error(f"--repeat {args.repeat}: 0 or at least 2")
    if args.text is not None:
        args.overrides = [f"trajectory_node.writing.text={args.text}", *args.overrides]
    load = args.load or "rod"
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    install_signal_handlers()
    files: list[str] = []
    stop = ""
    try:
        files += references(out, args.text, load, tag="[main] 1/3")
        graph, overrides = graph_for(args, out / "logs", "writing")
        params = trajectory_params(graph)
        sessions = {}
        for fb in fbs:
            folder = out / "learn" / fb
            shutil.rmtree(folder, ignore_errors=True)
            opts = SessionOptions(feedback=fb, trajectory="writing", load=load, seed=args.seed)
            sessions[fb] = (opts, open_session(folder, opts, params, False, overrides))
        n = sessions[fbs[0]][1][0].n
        _say(f"[main] 2/3 node graph ({graph.mode}, seed {graph.seed}, ROS_DOMAIN_ID "
             f"{graph.env['ROS_DOMAIN_ID']}): {graph.describe_processes()}; writing task "
             f"{n} samples ({n / 1000:.3f} s); {args.trials} learning trials with "
             + " then ".join(LABELS[f] for f in fbs) + (f", {args.repeat} repeated each"
                                                          if args.repeat else ""))
        with graph, TrialRunner(graph, progress=False, plots=False, fault_timeout=40.0) as runner:
            graph.start(wait=False)
            for i, fb in enumerate(fbs):
                opts, (session, law, g, d_max, tau_max) = sessions[fb]
                learner = Learner(session, law, runner, vars(opts), d_max, tau_max, g,
                                  say=lambda text: _say(text.replace("[learn]", "[main]")))
                stop = learner.session(args.trials, args.repeat, then_more=i + 1 < len(fbs))
                if stop:
                    stop = f"{LABELS[fb]} session: {stop}"
                    break
        _say(f"[main]     graph stopped; {time.monotonic() - t0:.0f} s so far")
    except (ConfigProblem, DemoError) as ex:
        print(f"[main] FAILED: {ex}", file=sys.stderr)
        return 2
    except (TrialError, GraphError) as ex:
        print(f"[main] FAILED: {ex}", file=sys.stderr)
        return error_exit_code(ex)
    except KeyboardInterrupt as ex:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(f"[main] interrupted ({ex or 'SIGINT'}); every complete trial is in "
              f"{out}/learn/<feedback>/", file=sys.stderr)
        return exit_code_of(ex)
    _say(f"[main] 3/3 reports -> {out}/report.md")
    reps = {}
    for fb in fbs:
        folder = out / "learn" / fb
        if (folder / "manifest.json").exists():
            reps[fb] = write_report(folder)
            files.append(str(folder / "report.md"))
    written, table = compare(out, reps)
    files += written
    print(table)
    if stop:
        print(f"[main] FAILED: {stop}", file=sys.stderr)
        return 1
    _say(f"[main] done in {time.monotonic() - t0:.0f} s; outputs:")
    for f in files:
        _say(f"[main]   {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
