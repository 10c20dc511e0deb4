"""Several RRR nodes in one process and one loop (composition; rclpy has no component
container of its own).

    rrr-container --node plant_node --ros-args --params-file PLANT_YAML -p seed:=3 \\
                  --node controller_node --ros-args --params-file CONTROLLER_YAML

(PLANT_YAML: rrr_sim's installed config/plant_node.yaml, CONTROLLER_YAML: rrr_control's
config/controller_node.yaml; ``rrr_common.paths.config_path`` finds them.)

Each ``--node EXE`` names a node's console script (``plant_node``, ``controller_node``,
...); the arguments up to the next ``--node`` are that node's own ROS arguments (its
``--ros-args`` with remaps, params files and ``-p`` overrides; nothing is shared between
the nodes). The nodes are the same classes as in their own processes
(``NODE_CLASS`` of the module behind the console script), built in order, and spun
together by :func:`rrr_common.node.run_nodes`: one wait set serves every node's
per-sample subscriptions and timers. Their topics are the same DDS topics as ever, so
recorders, ``ros2 topic echo`` and nodes in other processes see no difference.

Why: on the 2-core machine the lock-step loop plant → controller → plant costs two
cross-process wake-ups per sample; in one process (Fast DDS delivers between
publishers and readers of the same process without the shared-memory transport) there
is no context switch on the critical path. It is what ros2_control does with a robot's
hardware interface and its controllers. ``rrr-bringup`` composes the nodes listed in a
``processes:`` group of rrr_bringup's config/bringup.yaml this way (lock-step: the whole
graph, which also saves the reference nodes' wake-ups; real time: plant, controller and
homing).

Exit codes as for one node: 2 if a node's parameters are bad (the message names the
node and the parameter), 1 on a bug, 0 on SIGINT/SIGTERM or when a node finishes
(the plant after ``max_samples``: the whole process ends).
"""
from __future__ import annotations

import importlib
import sys
from importlib.metadata import entry_points

from rrr_common.node import EXIT_CONFIG, run_nodes

USAGE = ("usage: rrr-container --node EXE [--ros-args ...] [--node EXE [--ros-args ...]] ...\n"
         "  EXE: a node's console script (plant_node, controller_node, homing_node, "
         "trajectory_node, ik_node)")


class ContainerError(ValueError):
    """Bad command line or unknown node executable."""


def split_nodes(argv: list[str]) -> list[tuple[str, list[str]]]:
    """``[--node EXE args...]...`` -> [(EXE, args)], args being the node's own ROS args."""
    if not argv or argv[0] != "--node":
        raise ContainerError("the first argument must be --node EXE")
    out: list[tuple[str, list[str]]] = []
    for tok in argv:
        if tok == "--node":
            out.append(("", []))
        elif not out[-1][0]:
            if tok.startswith("-"):
                raise ContainerError(f"--node must be followed by an executable name, got {tok!r}")
            out[-1] = (tok, [])
        else:
            out[-1][1].append(tok)
    if not out[-1][0]:
        raise ContainerError("--node at the end without an executable name")
    return out


def node_class(exe: str):
    """The node class behind console script ``exe`` (its module's ``NODE_CLASS``)."""
    eps = [ep for ep in entry_points(group="console_scripts") if ep.name == exe]
    if not eps:
        raise ContainerError(f"--node {exe}: no console script {exe!r} is installed")
    module = importlib.import_module(eps[0].value.split(":")[0])
    cls = getattr(module, "NODE_CLASS", None)
    if cls is None:
        raise ContainerError(f"--node {exe}: {eps[0].value.split(':')[0]} is not an RRR node "
                             "module (it has no NODE_CLASS)")
    return cls


def _factory(cls, node_args: list[str]):
    def make():
        return cls(cli_args=node_args, use_global_arguments=False)
    return make


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    prog, rest = "rrr-container", argv[1:]
    if not rest or rest[0] in ("-h", "--help"):
        print(__doc__.split("\n\n")[1] if rest else USAGE, file=sys.stderr if not rest else
              sys.stdout)
        return 0 if rest else EXIT_CONFIG
    try:
        specs = split_nodes(rest)
        factories = []
        for exe, node_args in specs:
            cls = node_class(exe)
            name = getattr(sys.modules[cls.__module__], "NAME", exe)
            factories.append((name, _factory(cls, node_args)))
    except ContainerError as ex:
        print(f"{prog}: {ex}\n{USAGE}", file=sys.stderr)
        return EXIT_CONFIG
    return run_nodes(factories, [prog], prog=prog)


if __name__ == "__main__":
    sys.exit(main())
