"""rrr_common.waits: the order of the nested waits, and what a node started alone can check
from the parameter files on its command line (no ROS)."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from rrr_common.paths import config_path
from rrr_common.waits import (CHAINS, check_own, file_param, node_argv, order_problems,
                              own_problem, params_files)

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = [config_path(p, f) for p, f in (("rrr_sim", "plant_node.yaml"),
                                          ("rrr_control", "controller_node.yaml"),
                                          ("rrr_kinematics", "ik_node.yaml"),
                                          ("rrr_control", "homing_node.yaml"))]


def _combined(tmp_path, **changes) -> Path:
    """One parameter file for the whole graph (the shipped files merged), ``changes``
    {"node.param": value} applied."""
    doc = {}
    for f in SHIPPED:
        doc.update(yaml.safe_load(f.read_text()))
    for key, v in changes.items():
        node, param = key.split(".", 1)
        doc[f"/**/{node}"]["ros__parameters"][param] = v
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_order_problems_names_both_sides_and_skips_unknown_or_switched_off_waits():
    vals = {("ik_node", "seed_timeout"): 0.5, ("ik_node", "match_timeout"): 0.5,
            ("controller_node", "reference_timeout"): 0.9, ("plant_node", "command_timeout"): 3}
    problems = order_problems(lambda n, p: vals.get((n, p)))
    assert len(problems) == 1
    assert problems[0].startswith("ik_node.seed_timeout + ik_node.match_timeout = 1 s must be "
                                  "below controller_node.reference_timeout = 0.9 s")
    vals[("controller_node", "reference_timeout")] = 1.5
    assert order_problems(lambda n, p: vals.get((n, p))) == []
    # a chain with a gap compares the known neighbours; homing off when hold_pace is 0
    vals = {("ik_node", "seed_timeout"): 4.0, ("plant_node", "command_timeout"): 3.0,
            ("homing_node", "handover_timeout"): 9.0, ("homing_node", "hold_pace"): 0.0}
    assert [p.split(" = ")[0] for p in order_problems(lambda n, p: vals.get((n, p)))] == [
        "ik_node.seed_timeout + ik_node.match_timeout"]
    vals[("homing_node", "hold_pace")] = 0.001
    assert len(order_problems(lambda n, p: vals.get((n, p)))) == 2
    assert {w.node for c in CHAINS for w in c} == {"ik_node", "controller_node", "plant_node",
                                                   "homing_node", "trial"}


def test_params_files_and_node_argv():
    argv = ["x", "--ros-args", "-r", "__ns:=/a", "--params-file", "a.yaml", "-p", "k:=1",
            "--params-file", "b.yaml"]
    assert params_files(argv) == ["a.yaml", "b.yaml"]
    assert node_argv({"cli_args": ["--params-file", "c.yaml"],
                      "use_global_arguments": False}) == ["--params-file", "c.yaml"]


def test_file_param_reads_the_node_section(tmp_path):
    path = _combined(tmp_path)
    assert file_param([path], "plant_node", "command_timeout") == 3.0
    assert file_param([path], "ik_node", "seed_timeout") == 0.5
    assert file_param([path], "trajectory_node", "lead") is None


def test_a_node_alone_checks_its_waits_against_its_params_files(tmp_path):
    ok = _combined(tmp_path)
    argv = ["controller_node", "--ros-args", "--params-file", str(ok)]
    assert own_problem("controller_node", {"reference_timeout": 2.0}, argv) is None
    text = own_problem("controller_node", {"reference_timeout": 5.0}, argv)
    assert text.startswith("controller_node.reference_timeout = 5 s must be below "
                           "plant_node.command_timeout = 3 s") and str(ok) in text
    # upstream too: ik's waits above the controller's value in the file
    assert "ik_node.seed_timeout" in own_problem(
        "ik_node", {"seed_timeout": 1.5, "match_timeout": 0.5}, argv)
    # the plant knows the homing node's hand-over wait from the same file
    bad = _combined(tmp_path, **{"homing_node.handover_timeout": 4.0})
    assert "homing_node.handover_timeout = 4 s" in own_problem(
        "plant_node", {"command_timeout": 3.0}, ["--params-file", str(bad)])
    # its own file only: the other nodes' values are unknown, nothing to refuse
    own_only = ["--params-file", str(config_path("rrr_control", "controller_node.yaml"))]
    assert own_problem("controller_node", {"reference_timeout": 50.0}, own_only) is None
    with pytest.raises(ValueError, match="must be below"):
        check_own("controller_node", {"reference_timeout": 5.0},
                  {"cli_args": argv, "use_global_arguments": False})
