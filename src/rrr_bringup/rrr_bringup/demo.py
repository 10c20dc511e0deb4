"""rrr-demo: the writing task once with PD and once with H∞ feedback, without learning.

The simulated RRR stack with the default configuration (the main job, ./run, is rrr-main:
rrr_ilc.cli.main_job, learning sessions).

1. References, offline: the default writing task and circle through the inverse
   kinematics and the model's inverse dynamics, to out/references/ (CSV and plots).
2. The node graph (rrr_bringup's bringup.yaml: plant, controller, trajectory, IK, homing nodes
   as processes over DDS on localhost), lock-step, seeded: the arm homes from the
   plant's random start, then the writing task runs once with PD and once with H∞
   feedback (homing again in between, so both start from identical initial conditions).
   Each trial is recorded to a rosbag2 (MCAP) folder with its summary and plots in
   out/trials/<NN>_writing_<feedback>/.
3. The comparison PD vs H∞ (joint and tip error RMS / max) as out/summary.md and
   out/summary.json, plots out/compare_errors.png and out/compare_tip_path.png.

Exit code 0 if everything ran; otherwise 1 (a node died, a trial aborted) or 2 (a bad
option or configuration), with a message saying what failed.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from rrr_bringup import offline
from rrr_common.protocol import FEEDBACK_HINF, FEEDBACK_NAMES, FEEDBACK_PD


def references(out: Path, text: str | None, load: str, tag: str = "[demo] 1/3") -> list[str]:
    """Stage 1: the writing task and the circle, offline (rrr_bringup.offline), to
    out/references/; the files written."""
    from rrr_trajectory import TrajectoryError

    print(f"{tag} writing task and circle references -> {out}/references/", flush=True)
    files = []
    for kind in ("writing", "circle"):
        cfg = {"type": kind}
        if kind == "writing" and text is not None:
            cfg["writing"] = {"text": text}
        try:
            s = offline.run(cfg, out / "references" / kind, kind, load)
        except (TrajectoryError, ValueError) as exc:
            raise DemoError(f"{kind} references: {exc}", 2) from None
        print(f"{tag.split()[0]} {kind:8s} {s['duration']:6.3f} s  peak tip speed {s['peak_tip_speed']:.3f} "
              f"m/s  peak |tau| {np.array2string(s['peak_tau'], precision=2)} N·m (limits "
              f"{s['tau_max']})")
        files += [str(f) for f in s["files"]]
    return files


class DemoError(RuntimeError):
    def __init__(self, message: str, code: int = 1):
        self.code = code
        super().__init__(message)


def _stage2(out: Path, args) -> tuple[dict, dict]:
    """Bring up the graph, run the writing task with PD and H∞; returns (summaries, data)."""
    from rrr_bringup import analysis
    from rrr_bringup.graph import Graph
    from rrr_bringup.graph_config import GraphError
    from rrr_bringup.trial import TrialError, TrialRunner, TrialSpec
    from rrr_bringup.trial_plan import plan_n, trajectory_params
    from rrr_bringup.trial_summary import summarise

    from rrr_bringup.graph_config import load_overrides

    # --load / --model first, then the writing task, then the user's --set (which wins)
    overrides = [*load_overrides(args.load, args.model), "trajectory_node.type=writing"]
    if args.text is not None:
        overrides.append(f"trajectory_node.writing.text={args.text}")
    overrides += args.overrides
    trials_dir = out / "trials"
    # the computed-torque laws (torque_pd is the identification trials' law: rrr-identify)
    feedbacks = [FEEDBACK_NAMES[FEEDBACK_PD], FEEDBACK_NAMES[FEEDBACK_HINF]]
    names = [f"{i + 1:02d}_writing_{fb}" for i, fb in enumerate(feedbacks)]
    for nm in names:  # a previous run's trial folders (bags cannot be overwritten)
        shutil.rmtree(trials_dir / nm, ignore_errors=True)
    try:
        graph = Graph(args.config, mode=args.mode, seed=args.seed, overrides=overrides,
                      log_dir=out / "logs", echo="warn", compose=args.compose)
    except GraphError as ex:
        raise DemoError(f"bringup config: {ex}", 2) from None
    n = plan_n(trajectory_params(graph))
    print(f"[demo] 2/3 node graph ({graph.mode}, seed {graph.seed}, ROS_DOMAIN_ID "
          f"{graph.env['ROS_DOMAIN_ID']}): {graph.describe_processes()}; logs in {out}/logs/",
          flush=True)
    print(f"[demo]     writing task: {n} samples ({n / 1000:.3f} s) per trial, PD then H∞",
          flush=True)
    summaries: dict[str, dict] = {}
    data = {}
    t0 = time.monotonic()
    start_delay = 2000 if graph.mode == "realtime" else 500
    with graph, TrialRunner(graph, start_delay=start_delay) as runner:
        try:
            graph.start(wait=False)  # the runner watches start-up and homing
            results = []
            for fb, nm in zip(feedbacks, names):
                r = runner.run_trial(TrialSpec("writing", fb, n=n or None, name=nm), trials_dir,
                                     analyse=False)  # analysed below: homing goes on meanwhile
                results.append((fb, r))
                if not r.ok:
                    summarise(r, plots=False)
                    raise DemoError(f"trial {nm} {r.status}: {r.reason} (bag and summary in "
                                    f"{r.folder})")
                print(f"[demo]     {nm}: recorded {r.n} samples at {r.meta['rate_hz']:.0f} "
                      f"samples/s", flush=True)
        except TrialError as ex:
            raise DemoError(f"trial: {ex}", ex.code) from None
        except GraphError as ex:
            raise DemoError(f"bringup: {ex}", 2 if ex.returncode == 2 else 1) from None
    print(f"[demo]     graph stopped; {time.monotonic() - t0:.0f} s for homing and both trials",
          flush=True)
    for fb, r in results:  # ROS-free: after the graph stopped
        s = summarise(r)
        summaries[fb] = s
        print(f"[demo]     {r.folder.name}: {s['samples']}/{s['n']} samples, tip RMS "
              + "/".join(f"{v * 1e3:.3f}" for v in s["tip_error"]["rms"]) + " mm", flush=True)
        data[fb] = analysis.load_bag(Path(s["bag"]), s["k0"], s["n"])
    return summaries, data


def _stage3(out: Path, summaries: dict, data: dict) -> list[str]:
    from rrr_bringup import analysis

    print(f"[demo] 3/3 comparison PD vs H∞ -> {out}/summary.md", flush=True)
    labels = {"pd": "PD", "hinf": "H∞"}
    table = analysis.compare_table({labels[k]: v for k, v in summaries.items()})
    per_trial = analysis.trial_table(list(summaries.values()))
    md = out / "summary.md"
    md.write_text("# Writing task, PD vs H∞ (simulated plant, lock-step)\n\n" + table +
                  "\nTip error = FK(q_r) − FK(q) (q = q_r − e); true tip = FK(q_r) − /sim/tip_true."
                  "\n\n## Trials\n\n" + per_trial)
    js = out / "summary.json"
    js.write_text(json.dumps(summaries, indent=2, default=analysis._json_default) + "\n")
    series = {labels[k]: v for k, v in data.items()}
    f1 = analysis.plot_errors(series, out / "compare_errors.png",
                              "writing task: joint and tip errors, PD vs H∞")
    f2 = analysis.plot_tip_path(series, out / "compare_tip_path.png",
                                "writing task: tip path, PD vs H∞")
    print(table)
    return [str(md), str(js), str(f1), str(f2)]


def main(argv=None) -> int:
    from rrr_bringup.bringup import add_graph_arguments

    ap = argparse.ArgumentParser(prog="rrr-demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out", help="output folder (default: out/)")
    ap.add_argument("--text", help="text of the writing task (default: config)")
    ap.add_argument("--references-only", action="store_true",
                    help="stage 1 only (no node graph)")
    add_graph_arguments(ap)
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    files: list[str] = []
    from rrr_bringup.signals import exit_code_of, install_signal_handlers

    install_signal_handlers()  # SIGTERM like Ctrl-C: the bag closed, the summary written
    try:
        files += references(out, args.text, args.load or "rod")
        if not args.references_only:
            summaries, data = _stage2(out, args)
            for s in summaries.values():
                files += [s["bag"], *s.get("plots", []),
                          str(Path(s["bag"]).parent / "summary.md")]
            files += _stage3(out, summaries, data)
    except DemoError as ex:
        print(f"[demo] FAILED: {ex}", file=sys.stderr)
        return ex.code
    except KeyboardInterrupt as ex:
        print(f"[demo] interrupted ({ex or 'SIGINT'}); what was recorded is in {out}/trials/",
              file=sys.stderr)
        return exit_code_of(ex)
    print(f"[demo] done in {time.monotonic() - t0:.0f} s; outputs:")
    for f in files:
        print(f"[demo]   {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
