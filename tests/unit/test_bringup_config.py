"""rrr_bringup's graph configuration without starting anything: --set values, the lock-step
wait order across nodes, config errors with exit code 2."""
from __future__ import annotations

import pytest
import yaml
from rrr_common.protocol import LOAD_CASES, PLANT_MODES

from rrr_bringup.graph import Graph
from rrr_bringup.graph_config import (EXIT_CONFIG, GraphError, check_waits, load_config,
                                      node_param, parse_overrides, parse_value)
from rrr_common.paths import config_path
from rrr_common.waits import CHAINS, TRIAL

WAITS = tuple((w.node, w.params) for w in CHAINS[0] if w.node != TRIAL)  # ik < ctl < plant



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
    file_value = yaml.safe_load(config_path("rrr_sim", "plant_node.yaml").read_text())[
        "/**/plant_node"]["ros__parameters"]["command_timeout"]
    assert node_param(plant, "command_timeout") == file_value
    cfg = load_config(overrides=["plant_node.command_timeout=7.5"])
    assert node_param(_spec(cfg, "plant_node"), "command_timeout") == 7.5
    assert node_param(plant, "no_such_parameter") is None


@pytest.mark.parametrize("mode", PLANT_MODES)
def test_shipped_waits_are_in_order(mode):
    cfg = load_config(mode=mode)
    vals = [sum(node_param(_spec(cfg, n), p) for p in ps) for n, ps in WAITS]
    doc = yaml.safe_load(config_path("rrr_bringup", "bringup.yaml").read_text())
    vals.append(doc["trial"]["fault_timeout"])
    assert vals == sorted(vals) and len(set(vals)) == len(vals), vals


@pytest.mark.parametrize("i", range(len(WAITS) - 1))
def test_a_wait_above_the_next_one_downstream_is_refused(i):
    (na, (pa, *_)), (nb, (pb, *_)) = WAITS[i], WAITS[i + 1]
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
    # real time too (the plant holds the last command for command_timeout, then zero)
    rt = load_config(mode="realtime")
    above_rt = float(node_param(_spec(rt, nb), pb)) + 0.1
    with pytest.raises(GraphError) as ei:
        load_config(mode="realtime", overrides=[f"{na}.{pa}={above_rt}"])
    assert f"{na}.{pa}" in str(ei.value) and "realtime" in str(ei.value)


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

    doc = yaml.safe_load(config_path("rrr_bringup", "bringup.yaml").read_text())
    assert set(doc["trial"]) <= set(trial_cli.TRIAL_KEYS), "the shipped file is valid"
    doc["trial"]["lead"] = 500
    path = tmp_path / "bringup.yaml"
    path.write_text(yaml.safe_dump(doc))
    code = trial_cli.main(["--config", str(path), "--out", str(tmp_path / "o")])
    assert code == 2
    err = capsys.readouterr().err
    assert "unknown key(s) ['lead']" in err and "start_delay" in err


def test_homing_handover_wait_is_below_the_plant_command_timeout():
    assert any(c[0].node == "homing_node" for c in CHAINS)
    cfg = load_config(mode="lockstep")
    cmd = float(node_param(_spec(cfg, "plant_node"), "command_timeout"))
    assert float(node_param(_spec(cfg, "homing_node"), "handover_timeout")) < cmd
    with pytest.raises(GraphError) as ei:
        load_config(mode="lockstep", overrides=[f"homing_node.handover_timeout={cmd + 1}"])
    assert "homing_node.handover_timeout" in str(ei.value) and ei.value.returncode == 2


def test_homing_handover_wait_is_not_checked_without_hold_pace():
    # hold_pace 0 (real time): homing never holds a sample back, so no hand-over wait
    load_config(mode="lockstep", overrides=["homing_node.hold_pace=0.0",
                                            "homing_node.handover_timeout=10.0"])


def test_a_wait_the_config_does_not_set_is_the_node_default(tmp_path):
    # plant.yaml without command_timeout: the plant's declared default (0.5 s) is below the
    # controller's 2 s, which fails without the default (the chain skipped the plant)
    from rrr_sim.plant_node import PARAMS
    default = next(p.default for p in PARAMS if p.name == "command_timeout")
    doc = yaml.safe_load(config_path("rrr_sim", "plant_node.yaml").read_text())
    del doc["/**/plant_node"]["ros__parameters"]["command_timeout"]
    (tmp_path / "plant.yaml").write_text(yaml.safe_dump(doc))
    bring = yaml.safe_load(config_path("rrr_bringup", "bringup.yaml").read_text())
    for nd in bring["nodes"]:   # package:// references resolve from anywhere
        if nd["name"] == "plant_node":
            nd["params_file"] = str(tmp_path / "plant.yaml")
    with pytest.raises(GraphError) as ei:
        load_config(bring, mode="lockstep")
    assert f"plant_node.command_timeout = {default:g} s" in str(ei.value), str(ei.value)


def test_the_trial_runner_wait_is_the_outermost():
    cfg = load_config(mode="lockstep")
    cmd = float(node_param(_spec(cfg, "plant_node"), "command_timeout"))
    check_waits(cfg.nodes, "lockstep", "<test>", {"fault_timeout": cmd + 1})
    with pytest.raises(GraphError) as ei:
        check_waits(cfg.nodes, "lockstep", "<test>", {"fault_timeout": cmd})
    assert "trial.fault_timeout" in str(ei.value) and "plant_node.command_timeout" in str(
        ei.value)


def test_rrr_trial_refuses_a_fault_timeout_below_the_plant_wait(tmp_path, capsys):
    from rrr_bringup import trial_cli

    code = trial_cli.main(["--bringup", "--fault-timeout", "1.0", "--out", str(tmp_path / "o"),
                       "--trajectory", "circle"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "plant_node.command_timeout = 3 s must be below trial.fault_timeout = 1 s" in err, err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").glob("01_*"))


def test_use_sim_time_follows_the_mode():
    assert all(n.params["use_sim_time"] is True for n in load_config(mode="lockstep").nodes)
    assert all(n.params["use_sim_time"] is False for n in load_config(mode="realtime").nodes)
    spec = _spec(load_config(mode="lockstep"), "controller_node")
    assert "use_sim_time:=true" in spec.ros_args()


# ------------------------------------------------------------------ load and model choice
def test_load_sets_plant_and_controller_together():
    import argparse

    from rrr_bringup.bringup import add_graph_arguments, graph_overrides
    from rrr_bringup.graph_config import effective_loads

    ap = argparse.ArgumentParser()
    add_graph_arguments(ap)
    args = ap.parse_args(["--load", "rod_payload", "--model", "plant_truth",
                          "--set", "controller_node.model_params=nominal"])
    cfg = load_config(overrides=graph_overrides(args))
    assert node_param(_spec(cfg, "plant_node"), "load") == "rod_payload"
    assert node_param(_spec(cfg, "controller_node"), "load") == "rod_payload"
    # an explicit --set wins over --model
    assert node_param(_spec(cfg, "controller_node"), "model_params") == "nominal"
    assert effective_loads(cfg.nodes) == {"plant_node": "rod_payload",
                                          "controller_node": "rod_payload"}
    # the shipped graph: both '' -> robot.yaml's load (the plant config's robot.load is null)
    from rrr_kinematics.description import load_description
    assert set(effective_loads(load_config().nodes).values()) == {load_description().load}
    assert node_param(_spec(load_config(), "controller_node"), "model_params") == "identified"


@pytest.mark.parametrize("overrides, plant, ctl", [
    (["plant_node.load=no_rod"], "no_rod", "rod"),
    (["controller_node.load=rod_payload"], "rod", "rod_payload"),
    (["plant_node.load=rod", "controller_node.load=no_rod"], "rod", "no_rod")])
def test_a_graph_whose_plant_and_controller_loads_differ_is_refused(overrides, plant, ctl):
    with pytest.raises(GraphError) as ei:
        load_config(overrides=overrides)
    assert ei.value.returncode == EXIT_CONFIG
    assert (f"plant_node runs load {plant!r} but controller_node load {ctl!r}"
            in str(ei.value)) and "--load" in str(ei.value)


def test_rrr_trial_feedback_accepts_torque_pd_and_names_the_choices(tmp_path, capsys):
    from rrr_bringup import trial_cli

    with pytest.raises(SystemExit) as ei:
        trial_cli.main(["--feedback", "pd,lqr", "--out", str(tmp_path / "o")])
    assert ei.value.code == 2
    assert "['lqr'] not one of pd, hinf, torque_pd" in capsys.readouterr().err
    # torque_pd passes the option check: the next error is the missing config
    code = trial_cli.main(["--feedback", "torque_pd", "--config", str(tmp_path / "nope.yaml"),
                           "--out", str(tmp_path / "o")])
    assert code == 2 and "nope.yaml" in capsys.readouterr().err


@pytest.mark.parametrize("load", LOAD_CASES)
def test_homing_node_follows_the_plants_load(load):
    """--load sets plant_node and controller_node; homing_node's '' follows the plant's
    load (its no_rod joint-3 gains: HomingConfig.for_load), and the shipped graph's too."""
    from rrr_bringup.graph_config import load_overrides
    from rrr_kinematics.description import load_description
    cfg = load_config(overrides=load_overrides(load))
    assert node_param(_spec(cfg, "homing_node"), "load") == load
    assert node_param(_spec(load_config(), "homing_node"), "load") == load_description().load


def test_a_homing_load_other_than_the_plants_is_refused():
    with pytest.raises(GraphError) as ei:
        load_config(overrides=["plant_node.load=no_rod", "controller_node.load=no_rod",
                               "homing_node.load=rod"])
    assert ei.value.returncode == EXIT_CONFIG
    assert "plant_node runs load 'no_rod' but homing_node.load is 'rod'" in str(ei.value)
    # set to the plant's own load it is accepted
    load_config(overrides=["plant_node.load=no_rod", "controller_node.load=no_rod",
                           "homing_node.load=no_rod"])


def _groups(cfg):
    return [[n.name for n in p.nodes] for p in cfg.process_specs()]


def test_the_process_layout_follows_the_mode():
    """bringup.yaml: lock-step composes the whole graph into one process; real time keeps
    trajectory_node and ik_node in processes of their own (off the SCHED_FIFO loop)."""
    loop3 = {"plant_node", "controller_node", "homing_node"}
    ls = load_config(mode="lockstep")
    assert list(ls.processes) == ["loop"]
    assert set(ls.processes["loop"]) == loop3 | {"trajectory_node", "ik_node"}
    assert len(_groups(ls)) == 1
    rt = load_config(mode="realtime")
    assert set(rt.processes["loop"]) == loop3
    assert sorted(map(sorted, _groups(rt))) == sorted(
        [sorted(loop3), ["ik_node"], ["trajectory_node"]])
    for mode in PLANT_MODES:   # --separate: every node alone
        assert all(len(g) == 1 for g in _groups(load_config(mode=mode, compose=False)))


def test_only_the_real_time_loop_gets_the_real_time_environment():
    """The loop process of real-time mode (SCHED_FIFO) publishes asynchronously and keeps
    BLAS single-threaded unless the environment says otherwise; lock-step has no
    real-time process."""
    from rrr_bringup.graph import REALTIME_ENV, realtime_env
    rt = {p.name: p.rt_priority for p in load_config(mode="realtime").process_specs()}
    assert rt["loop"] == 50 and rt["trajectory_node"] == 0 and rt["ik_node"] == 0
    assert all(p.rt_priority == 0 for p in load_config(mode="lockstep").process_specs())
    env = realtime_env({"PATH": "/bin", "OMP_NUM_THREADS": "4",
                        "RMW_FASTRTPS_PUBLICATION_MODE": ""})
    assert env["PATH"] == "/bin" and env["OMP_NUM_THREADS"] == "4"   # the user's own
    assert env["RMW_FASTRTPS_PUBLICATION_MODE"] == "ASYNCHRONOUS"    # empty: unset
    assert env["OPENBLAS_NUM_THREADS"] == REALTIME_ENV["OPENBLAS_NUM_THREADS"] == "1"


def _doc(processes):
    doc = yaml.safe_load(config_path("rrr_bringup", "bringup.yaml").read_text())
    doc["processes"] = processes
    return doc


def test_process_groups_for_both_modes_or_per_mode():
    both = {"pair": ["plant_node", "controller_node"]}
    for mode in PLANT_MODES:
        assert load_config(_doc(both), mode=mode).processes == both
    per = {"lockstep": both}   # a mode left out composes nothing
    assert load_config(_doc(per), mode="lockstep").processes == both
    assert load_config(_doc(per), mode="realtime").processes == {}


@pytest.mark.parametrize("processes, words", [
    ({"lockstep": {"loop": ["plant_node"]}, "pair": ["plant_node", "ik_node"]},
     ["either a layout per mode", "pair"]),
    ({"realtime": ["plant_node", "ik_node"]}, ["processes.realtime must be a mapping"]),
    ({"lockstep": {"loop": ["plant_node", "no_node"]}}, ["no node 'no_node'"]),
    ({"realtime": {"loop": ["plant_node", "no_node"]}}, ["no node 'no_node'"]),  # not running
    ({"lockstep": {"a": ["plant_node", "ik_node"], "b": ["ik_node", "homing_node"]}},
     ["ik_node is in both a and b"]),
])
def test_a_bad_process_layout_is_refused_naming_the_key(processes, words):
    with pytest.raises(GraphError) as ei:
        load_config(_doc(processes), mode="lockstep")
    assert all(w in str(ei.value) for w in words), str(ei.value)
