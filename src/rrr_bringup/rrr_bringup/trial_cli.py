"""The trial runner: home, run a trial, record it to a bag, hand back to homing, summarise.

    rrr-trial [--attach | --bringup] --trajectory writing|circle
              [--feedback pd|hinf|torque_pd[,...]] [--trials N] [--out out/trials/<name>]
              [--start-delay 500] [--margin 500] [--fault-timeout 5]
              [bringup options: --mode --seed --load --model --set node.param=value]

Starts (``--bringup``) or attaches to (``--attach``) the graph and runs the trials with
:class:`rrr_bringup.trial.TrialRunner` (its docstring: the protocol, faults, exit codes).

Output folder ``--out`` (default out/trials/<trajectory>-<time>): one sub-folder per trial
``NN_<trajectory>_<feedback>/`` with ``bag/`` (metadata.yaml + bag.mcap), summary.json,
summary.md, errors.png, tip_path.png; plus summary.json / summary.md of all trials and
(with --bringup) logs/<process>.log. docs/trials.md has the details.

``--load`` / ``--model`` (rrr_bringup.bringup): with --bringup they set plant_node.load and
controller_node.load together, and controller_node.model_params; with --attach the running
nodes must already have them (checked over their parameter services, else exit 2).
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

import yaml

from rrr_bringup import analysis
from rrr_bringup.bringup import add_graph_arguments, graph_overrides
from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import GraphError, default_config_path
from rrr_common.paths import resolve
from rrr_bringup.signals import exit_code_of, install_signal_handlers, signal_name
from rrr_bringup.trial import (EXIT_ABORTED, EXIT_OK, EXIT_REFUSED, TrialError, TrialResult,
                               TrialRunner, TrialSpec, run_trials)
from rrr_bringup.trial_plan import plan_n, trajectory_params
from rrr_bringup.trial_summary import summarise_all
from rrr_common.protocol import FEEDBACK_IDS


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-trial", description=__doc__.splitlines()[0])
    how = ap.add_mutually_exclusive_group()
    how.add_argument("--attach", action="store_true",
                     help="use a graph that is already running (default)")
    how.add_argument("--bringup", action="store_true",
                     help="start the graph (--config; default rrr_bringup's config/bringup.yaml)")
    ap.add_argument("--trajectory", choices=("writing", "circle"), default="writing")
    ap.add_argument("--feedback", default="pd",
                    help="pd | hinf | torque_pd, or a comma list cycled over the trials "
                         "(pd,hinf); torque_pd: the identification law, its /tau_ff comes "
                         "from rrr-identify (without one: zero feedforward, an error logged)")
    ap.add_argument("--trials", type=int, default=1, help="number of trials (default 1)")
    ap.add_argument("--n", type=int, default=None,
                    help="samples per trial (default: the plan's length)")
    ap.add_argument("--out", default=None, help="output folder (default out/trials/<traj>-<time>)")
    ap.add_argument("--start-delay", type=int, default=None,
                    help="k0 = k_done + start_delay [samples] (500)")
    ap.add_argument("--margin", type=int, default=None,
                    help="hand back to homing at k0 + n + margin [samples] (500)")
    ap.add_argument("--fault-timeout", type=float, default=None,
                    help="wall seconds without /e progress that abort a trial (5)")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    ap.add_argument("--no-plots", action="store_true",
                    help="no PNGs per trial (summary.json/md and the bag as always; "
                         "`python -m rrr_bringup.analysis <trial folder>` makes them "
                         "later); saves about 2 s a trial")
    add_graph_arguments(ap)
    args = ap.parse_args(argv)
    fbs = [f.strip() for f in args.feedback.split(",") if f.strip()]
    bad = [f for f in fbs if f not in FEEDBACK_IDS]
    if bad or not fbs:
        ap.error(f"--feedback: {bad or args.feedback!r} not one of {', '.join(FEEDBACK_IDS)}")
    if args.trials < 1:
        ap.error("--trials must be >= 1")
    out = Path(args.out or Path("out") / "trials" /
               f"{args.trajectory}-{time.strftime('%Y%m%d-%H%M%S')}")
    tcfg = _trial_defaults(args.config)
    if tcfg is None:
        print(f"rrr-trial: --config {args.config}: bringup config not found", file=sys.stderr)
        return EXIT_REFUSED
    unknown = sorted(set(tcfg) - set(TRIAL_KEYS))
    if unknown:  # e.g. a renamed key (lead is start_delay now): never silently ignored
        print(f"rrr-trial: the trial: block of the bringup config has unknown key(s) "
              f"{unknown}; known: {list(TRIAL_KEYS)}", file=sys.stderr)
        return EXIT_REFUSED
    start_delay = (args.start_delay if args.start_delay is not None
                   else int(tcfg.get("start_delay", 500)))
    margin = args.margin if args.margin is not None else int(tcfg.get("margin", 500))
    fault = args.fault_timeout if args.fault_timeout is not None else \
        float(tcfg.get("fault_timeout", 5.0))
    specs = [TrialSpec(args.trajectory, fbs[i % len(fbs)]) for i in range(args.trials)]
    graph = None
    runner = None
    results: list[TrialResult] = []
    install_signal_handlers()
    try:
        n = args.n or 0
        if args.bringup:
            overrides = graph_overrides(args) + [f"trajectory_node.type={args.trajectory}"]
            graph = Graph(args.config, mode=args.mode, seed=args.seed, overrides=overrides,
                          namespace=args.namespace, log_dir=args.log_dir or out / "logs",
                          echo="warn", compose=args.compose)
            if graph.mode == "realtime" and args.start_delay is None:
                start_delay = max(start_delay, 2000)
            n = n or plan_n(trajectory_params(graph))
        runner = TrialRunner(graph, namespace=args.namespace, start_delay=start_delay,
                             margin=margin, fault_timeout=fault, progress=not args.quiet,
                             plots=not args.no_plots)
        with runner:
            if graph is not None:  # the runner listens before homing can finish
                print(f"[trial] starting the graph ({graph.mode}, seed {graph.seed}): "
                      + graph.describe_processes(), flush=True)
                graph.start(wait=False)  # start-up deaths: seen while homing
            else:
                params = runner.remote_params("trajectory_node")
                if params.get("type") and params["type"] != args.trajectory:
                    raise TrialError(f"--attach: the running trajectory_node has type "
                                     f"{params['type']!r}, not {args.trajectory!r} (restart it "
                                     f"with -p type:={args.trajectory})", EXIT_REFUSED)
                n = n or plan_n(params) if params else n
                _check_attached(runner, args)
            results = run_trials(runner, specs, out, n=n or None, analyse=False)
        if graph is not None:
            graph.stop()  # before the analysis: it would compete with the graph for CPU
        summarise_all(results, out, plots=not args.no_plots)
    except TrialError as ex:
        print(f"rrr-trial: {ex}", file=sys.stderr)
        return ex.code
    except GraphError as ex:
        print(f"rrr-trial: {ex}", file=sys.stderr)
        return EXIT_REFUSED if ex.returncode == 2 else EXIT_ABORTED
    except KeyboardInterrupt as ex:  # SIGINT or SIGTERM: bags closed, summaries written
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one must not cut the clean-up
        if graph is not None:
            graph.stop()
        started = runner.results if runner is not None else []
        try:
            summarise_all(started, out, plots=False) if started else None
        except Exception as sx:  # the summaries of each trial are written already
            print(f"rrr-trial: summary of all trials: {sx}", file=sys.stderr)
        print(f"rrr-trial: interrupted ({signal_name(ex)}); "
              + (f"bags and summaries in {out}/" if started else "no trial started"),
              file=sys.stderr)
        return exit_code_of(ex)
    finally:
        if graph is not None:
            graph.stop()
    rows = [r.summary for r in results]
    print(analysis.trial_table(rows))
    print(f"[trial] outputs in {out}/ (summary.md, <trial>/bag"
          + (")" if args.no_plots else ", <trial>/*.png)"))
    bad = [r for r in results if not r.ok]
    if bad:
        print(f"rrr-trial: trial {bad[0].spec.name or bad[0].trial_id} {bad[0].status}: "
              f"{bad[0].reason}", file=sys.stderr)
        return EXIT_ABORTED
    return EXIT_OK


def _check_attached(runner, args) -> None:
    """--attach with --load / --model: the running nodes must have them (a TrialError,
    exit 2, names the node, the parameter and both values)."""
    want = {}
    if args.load is not None:
        want[("plant_node", "load")] = args.load
        want[("controller_node", "load")] = args.load
    if args.model is not None:
        want[("controller_node", "model_params")] = args.model
    for node in sorted({n for n, _ in want}):
        params = runner.remote_params(node, prefixes=("load", "model_params"))
        for (n, name), value in want.items():
            if n != node:
                continue
            if name not in params:
                raise TrialError(f"--attach: {node} did not report its parameter {name!r} "
                                 f"(is it running?); cannot check {name} = {value!r}",
                                 EXIT_REFUSED)
            have = params[name]
            if name == "load" and have == "":
                have = "'' (its config's default)"
            if params[name] != value:
                raise TrialError(f"--attach: the running {node} has {name} = {have}, not "
                                 f"{value!r} (restart the graph with --load / --model, or "
                                 f"rrr-trial --bringup)", EXIT_REFUSED)


TRIAL_KEYS = ("start_delay", "margin", "fault_timeout")
"""Keys of the ``trial:`` block of the bringup config (defaults of the runner's options)."""


def _trial_defaults(config) -> dict | None:
    """The ``trial:`` block of the bringup config ({} if none); None if an explicitly
    given config does not exist (exit 2, like every bad argument)."""
    path = resolve(config) if config else default_config_path()
    if config and not path.exists():
        return None
    try:
        doc = yaml.safe_load(path.read_text()) or {}
        return dict(doc.get("trial") or {})
    except (OSError, yaml.YAMLError):
        return {}


if __name__ == "__main__":
    sys.exit(main())
