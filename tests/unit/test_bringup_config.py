"""rrr_bringup's graph configuration without starting anything: --set values, the lock-step
wait order across nodes, config errors with exit code 2."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import (EXIT_CONFIG, LOCKSTEP_CHAINS, LOCKSTEP_WAITS, GraphError,
                                      check_waits, load_config, node_param, parse_overrides,
                                      parse_value)

ROOT = Path(__file__).resolve().parents[2]


def _spec(cfg, name):
    return next(n for n in cfg.nodes if n.name == name)


def test_empty_set_value_is_the_empty_string_not_null():
    assert parse_value("") == ""
    assert parse_overrides(["trajectory_node.writing.text="]) == {
        "trajectory_node": {"writing.text": ""}}
    cfg = load_config(overrides=["trajectory_node.writing.text="])
    assert node_param(_spec(cfg, "trajectory_node"), "writing.text") == ""


@pytest.mark.parametrize("value", ["null", "~"])
def test_null_set_value_is_refused_with_exit_code_2(value):
    with pytest.raises(GraphError) as ei:
        parse_overrides([f"trajectory_node.writing.text={value}"])
    assert ei.value.returncode == EXIT_CONFIG and "writing.text" in str(ei.value)


def test_node_param_reads_files_and_overrides():
    cfg = load_config()
    plant = _spec(cfg, "plant_node")
    file_value = yaml.safe_load((ROOT / "config" / "plant.yaml").read_text())[
        "/**/plant_node"]["ros__parameters"]["command_timeout"]
    assert node_param(plant, "command_timeout") == file_value
    cfg = load_config(overrides=["plant_node.command_timeout=7.5"])
    assert node_param(_spec(cfg, "plant_node"), "command_timeout") == 7.5
    assert node_param(plant, "no_such_parameter") is None


def test_shipped_lockstep_waits_are_in_order():
    cfg = load_config(mode="lockstep")
    vals = [sum(node_param(_spec(cfg, n), p) for p in ps) for n, ps in LOCKSTEP_WAITS]
    assert vals == sorted(vals) and len(set(vals)) == len(vals), vals


@pytest.mark.parametrize("i", range(len(LOCKSTEP_WAITS) - 1))
def test_a_wait_above_the_next_one_downstream_is_refused(i):
    (na, (pa, *_)), (nb, (pb, *_)) = LOCKSTEP_WAITS[i], LOCKSTEP_WAITS[i + 1]
    cfg = load_config(mode="lockstep")
    above = float(node_param(_spec(cfg, nb), pb)) + 0.5
    with pytest.raises(GraphError) as ei:
        load_config(mode="lockstep", overrides=[f"{na}.{pa}={above}"])
    msg = str(ei.value)
    assert ei.value.returncode == EXIT_CONFIG
    assert f"{na}.{pa}" in msg and f"{nb}.{pb}" in msg and "below" in msg, msg
    # the sum of a node's waits counts (ik_node: seed wait, then match hold)
    if i == 0:
        ctl = float(node_param(_spec(cfg, "controller_node"), "reference_timeout"))
        with pytest.raises(GraphError):
            load_config(mode="lockstep", overrides=[f"ik_node.seed_timeout={ctl * 0.6}",
                                                    f"ik_node.match_timeout={ctl * 0.6}"])
    # real time: nothing waits in lock-step, so no order is imposed
    load_config(mode="realtime", overrides=[f"{na}.{pa}={above}"])


def test_check_waits_ignores_values_the_node_itself_refuses():
    cfg = load_config(mode="lockstep", overrides=["plant_node.command_timeout=-1.0"])
    check_waits(cfg.nodes, "lockstep", "<test>")  # the plant refuses -1 with its own message


def test_missing_config_is_exit_code_2(tmp_path):
    with pytest.raises(GraphError) as ei:
        Graph(tmp_path / "nope.yaml")
    assert ei.value.returncode == EXIT_CONFIG and "not found" in str(ei.value)


def test_rrr_trial_missing_config_exits_2(tmp_path, capsys):
    from rrr_bringup import trial_cli

    code = trial_cli.main(["--config", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "o")])
    assert code == 2
    assert "nope.yaml" in capsys.readouterr().err


def test_rrr_trial_unknown_trial_key_exits_2(tmp_path, capsys):
    """A key of the trial: block that the runner does not know (e.g. the old name lead of
    start_delay) is an error naming it, never silently ignored."""
    from rrr_bringup import trial_cli

    doc = yaml.safe_load((ROOT / "config" / "bringup.yaml").read_text())
    assert set(doc["trial"]) <= set(trial_cli.TRIAL_KEYS), "the shipped file is valid"
    doc["trial"]["lead"] = 500
    path = tmp_path / "bringup.yaml"
    path.write_text(yaml.safe_dump(doc))
    code = trial_cli.main(["--config", str(path), "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err
    assert "unknown key(s) ['lead']" in err and "start_delay" in err


def test_homing_handover_wait_is_below_the_plant_command_timeout():
    assert any(c[0][0] == "homing_node" for c in LOCKSTEP_CHAINS)
    cfg = load_config(mode="lockstep")
    cmd = float(node_param(_spec(cfg, "plant_node"), "command_timeout"))
    assert float(node_param(_spec(cfg, "homing_node"), "handover_timeout")) < cmd
    with pytest.raises(GraphError) as ei:
        load_config(mode="lockstep", overrides=[f"homing_node.handover_timeout={cmd + 1}"])
    assert "homing_node.handover_timeout" in str(ei.value) and ei.value.returncode == 2
