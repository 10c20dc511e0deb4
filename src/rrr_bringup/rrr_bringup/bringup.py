"""Bring up the RRR node graph as processes (there is no `ros2 launch` in the wheels).

    rrr-bringup [--config FILE] [--mode lockstep|realtime] [--seed N]
                [--load no_rod|rod|rod_payload] [--model identified|nominal|plant_truth|PATH]
                [--set node.param=value ...] [--namespace /ns] [--log-dir DIR] [--quiet]
                [--separate]

Starts every node of the bringup config (default: rrr_bringup's config/bringup.yaml,
found by :mod:`rrr_common.paths` from any working directory) in order, a node alone as
``.venv/bin/<exe> --ros-args [-r __ns:=NS] --params-file <file> [-p name:=value ...]``, a
``processes:`` group (per mode, default ``loop``: every node in lock-step; plant,
controller, homing in real time) as one
``rrr-container --node <exe> --ros-args ...`` process started where its last member is
listed (``--separate``: every node alone, the plant first), with the project's DDS
environment (scripts/env.sh: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_DOMAIN_ID,
RMW_IMPLEMENTATION; set here when unset). Each process's output (stdout and stderr,
merged) is read by a thread, prefixed ``[name]`` and echoed, and written to
``<log dir>/<name>.log`` (``loop.log`` for the group). Ctrl-C / SIGTERM stops every
process cleanly: SIGINT to each, wait ``stop_grace`` seconds, then SIGKILL. If a process
dies, the others are stopped and the command exits non-zero naming the process, its
nodes, its exit code and its last log lines (a bad parameter: exit code 2 and the node's
one-line message).

The graph itself (processes, watching, stopping) is :class:`rrr_bringup.graph.Graph`; the
configuration and its checks are :mod:`rrr_bringup.graph_config`. ``--load`` sets the
load case on plant_node and controller_node together (a graph whose two loads differ is
refused, exit 2); ``--model`` sets controller_node.model_params.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import EXIT_CONFIG, EXIT_NODE_DIED, GraphError, load_overrides
from rrr_common.protocol import LOAD_CASES, PLANT_MODES


def add_graph_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--config", default=None,
                    help="bringup config (default: rrr_bringup's config/bringup.yaml)")
    ap.add_argument("--mode", choices=PLANT_MODES, help="plant mode (default: config)")
    ap.add_argument("--seed", type=int, help="seed of the plant (default: config)")
    ap.add_argument("--load", choices=LOAD_CASES, default=None,
                    help="load case of the arm, on plant_node and controller_node (default: "
                         "the configs': robot.yaml's)")
    ap.add_argument("--model", default=None, metavar="identified|nominal|plant_truth|PATH",
                    help="controller_node.model_params (default: the config's, identified)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="parameter override, repeatable (e.g. plant_node.command_timeout=0.2)")
    ap.add_argument("--namespace", default=None, help="ROS namespace of the whole graph")
    ap.add_argument("--log-dir", default=None, help="write <process>.log files here")
    ap.add_argument("--separate", dest="compose", action="store_false", default=None,
                    help="every node in its own process (ignore the config's processes: groups)")


def graph_overrides(args) -> list[str]:
    """The --set items of the parsed graph arguments: --load and --model first, so an
    explicit --set still wins."""
    return load_overrides(args.load, args.model) + list(args.overrides)


class _Stop(Exception):
    pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-bringup", description=__doc__.splitlines()[0])
    add_graph_arguments(ap)
    ap.add_argument("--quiet", action="store_true", help="echo only warnings and errors")
    args = ap.parse_args(argv)
    stop = threading.Event()

    def on_signal(signum, _frame):
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        g = Graph(args.config, mode=args.mode, seed=args.seed, overrides=graph_overrides(args),
                  namespace=args.namespace, log_dir=args.log_dir,
                  echo="warn" if args.quiet else "all", compose=args.compose)
    except GraphError as ex:
        print(f"rrr-bringup: {ex}", file=sys.stderr)
        return EXIT_CONFIG
    print(f"[bringup] {g.mode}, seed {g.seed}, ROS_DOMAIN_ID {g.env['ROS_DOMAIN_ID']}, "
          f"processes: {g.describe_processes()}", flush=True)
    code = 0
    try:
        try:
            g.start(wait=False)
        except GraphError as ex:  # a node died before the last ones could start
            print(f"rrr-bringup: {ex}", file=sys.stderr)
            return EXIT_CONFIG if ex.returncode == EXIT_CONFIG else EXIT_NODE_DIED
        ready_thread_err: list[BaseException] = []

        def ready():
            try:
                g.wait_ready(g.cfg.startup_timeout)
                print("[bringup] all nodes up", flush=True)
            except BaseException as ex:  # reported by the loop below
                ready_thread_err.append(ex)

        threading.Thread(target=ready, daemon=True).start()
        while not stop.is_set():
            dead = g.dead_nodes()
            if dead:
                time.sleep(0.2)  # let the reader threads catch the last lines
                d = g.dead_nodes()[0]
                print(f"rrr-bringup: {d.describe()}", file=sys.stderr)
                code = EXIT_CONFIG if d.returncode == EXIT_CONFIG else EXIT_NODE_DIED
                break
            if ready_thread_err and isinstance(ready_thread_err[0], GraphError) \
                    and not g.dead_nodes():
                print(f"rrr-bringup: {ready_thread_err[0]}", file=sys.stderr)
                code = EXIT_NODE_DIED
                break
            stop.wait(0.2)
    finally:
        codes = g.stop()
        bad = {n: c for n, c in codes.items() if c not in (0, None, -signal.SIGINT)}
        if code == 0 and bad:
            print(f"[bringup] stopped; exit codes {bad}", file=sys.stderr)
        else:
            print("[bringup] stopped", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
