"""The nested waits of the graph and their order: one home for the start-up checks.

A node that waits for an input gives up after a timeout; the waits are nested, each
shorter than the one downstream of it, so the node closest to the cause gives up first
and names it (docs/architecture.md, "Timing"). :data:`CHAINS` lists them, upstream
first; a node's wait is the sum of its parameters (ik_node: the seed wait, then the
match hold):

1. ``ik_node.seed_timeout + ik_node.match_timeout`` < ``controller_node.reference_timeout``
   < ``plant_node.command_timeout`` < ``trial.fault_timeout`` (the trial runner's "no /e
   progress"; ``trial:`` block of config/bringup.yaml or ``--fault-timeout``);
2. ``homing_node.handover_timeout`` < ``plant_node.command_timeout``, if
   ``homing_node.hold_pace`` > 0 (the hand-over wait exists only then: lock-step).

``plant_node.recorder_timeout`` is in no chain: the plant holds for the recorder only while
the recorder is behind, so the hold ends when it catches up or stops (it says so: active 0,
also when it aborts a trial); the timeout bounds only a recorder that vanished without a
word, and is long (30 s) because a runner starved of CPU (two CPU hogs beside a test run)
took more than 2 s to take 200 samples.

Both modes: in lock-step the plant waits for /tau that long (then zero torque); in real
time it holds the last command that long, then zero: the controller's fault (which holds
the last reference at rest) must come first, and ik_node's waits before it
(config/bringup.yaml ``mode_overrides.realtime`` shortens all of them).

Checked where a value can be known:

- ``rrr-bringup`` and every :class:`rrr_bringup.graph.Graph` check every chain of the
  graph before starting it (parameter files, ``--set`` and mode overrides, else the node's
  declared default), exit code 2 naming both parameters; the trial runner checks its
  ``fault_timeout`` against the graph it starts;
- a node started alone (``ros2 run`` / its console script with ``--params-file``) checks
  its own waits against the other nodes' values in the parameter files on its own command
  line (a combined file for the whole graph, keyed ``/**/<node>``): :func:`own_problem`,
  a one-line error and exit code 2. Files that do not mention the other node: nothing to
  check (its values are not known there).

ROS-free (unit-tested without rclpy).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

TRIAL = "trial"
"""Pseudo node of the trial runner's waits (not a ROS node: no parameter files)."""


@dataclass(frozen=True)
class Wait:
    node: str
    params: tuple[str, ...]
    when: str | None = None  # a parameter of the same node: the wait exists only if > 0

    def label(self) -> str:
        return " + ".join(f"{self.node}.{p}" for p in self.params)


IK = Wait("ik_node", ("seed_timeout", "match_timeout"))
CONTROLLER = Wait("controller_node", ("reference_timeout",))
PLANT = Wait("plant_node", ("command_timeout",))
RUNNER = Wait(TRIAL, ("fault_timeout",))
HOMING = Wait("homing_node", ("handover_timeout",), when="hold_pace")

CHAINS = ((IK, CONTROLLER, PLANT, RUNNER), (HOMING, PLANT))
"""Every chain of nested waits, upstream first (module doc)."""

Value = Callable[[str, str], object]  # (node, parameter) -> value, None if unknown


def _num(v) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)


def wait_value(w: Wait, value: Value) -> float | None:
    """The length [s] of wait ``w`` (sum of its known positive parameters), None if none is
    known or the wait is switched off (``when`` parameter 0). A value <= 0 is left out:
    the node refuses it itself (or it means "no wait")."""
    if w.when is not None:
        on = _num(value(w.node, w.when))
        if on is not None and on <= 0:
            return None
    got = [v for v in (_num(value(w.node, p)) for p in w.params) if v is not None and v > 0]
    return sum(got) if got else None


def order_problems(value: Value, chains=CHAINS, involving: str | None = None) -> list[str]:
    """A message for each adjacent pair of known waits of ``chains`` that is not strictly
    increasing (``involving``: only pairs with that node on one side)."""
    out = []
    for chain in chains:
        known = [(w, wait_value(w, value)) for w in chain]
        known = [(w, v) for w, v in known if v is not None]
        for (wa, a), (wb, b) in zip(known, known[1:]):
            if involving is not None and involving not in (wa.node, wb.node):
                continue
            if not a < b:
                out.append(f"{wa.label()} = {a:g} s must be below {wb.label()} = {b:g} s "
                           "(the wait downstream would end first; order: "
                           + " < ".join(w.label() for w in chain) + ")")
    return out


# --- parameter files ------------------------------------------------------------------------
def file_param(paths, node: str, name: str):
    """The value ``name`` (dotted) has for node ``node`` in ROS parameter files ``paths``
    (the last file that sets it; keys ``/**``, ``/**/<node>``, ``<node>``, ``/<ns>/<node>``),
    None if none does."""
    import yaml

    found = None
    for path in paths:
        try:
            doc = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError):
            continue
        for key, val in doc.items() if isinstance(doc, dict) else ():
            last = str(key).rstrip("/").rsplit("/", 1)[-1]
            if last not in ("**", "*", node) or not isinstance(val, dict):
                continue
            cur = val.get("ros__parameters")
            for part in name.split("."):
                cur = cur.get(part) if isinstance(cur, dict) else None
            if cur is None and isinstance(val.get("ros__parameters"), dict):
                cur = val["ros__parameters"].get(name)  # written as a dotted key
            if cur is not None:
                found = cur
    return found


def params_files(argv) -> list[str]:
    """The ``--params-file`` paths of a command line (ROS arguments), in order."""
    argv = list(argv or ())
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == "--params-file"]


def node_argv(node_kwargs: dict) -> list[str]:
    """The command line a node's parameters come from: its ``cli_args`` (rrr-container),
    and the process's own unless ``use_global_arguments`` is False."""
    argv = list(node_kwargs.get("cli_args") or ())
    if node_kwargs.get("use_global_arguments", True):
        argv += list(sys.argv)
    return argv


def own_problem(node: str, own: dict, argv) -> str | None:
    """A node started alone: its waits (``own``: its parameter values) against the other
    nodes' values in the parameter files of ``argv``; the first problem, or None."""
    files = params_files(argv)

    def value(n: str, p: str):
        if n == node:
            return own.get(p)
        return file_param(files, n, p) if files and n != TRIAL else None

    problems = order_problems(value, involving=node)
    if not problems:
        return None
    return (problems[0] + "; the other value is from the parameter files "
            + ", ".join(files))


def check_own(node: str, own: dict, node_kwargs: dict) -> None:
    """In a node's constructor, after its parameters are declared: ValueError (the node
    exits with code 2, one line) if :func:`own_problem` finds one on its command line."""
    problem = own_problem(node, own, node_argv(node_kwargs))
    if problem:
        raise ValueError(problem)
