"""A node started from a directory that is not the checkout, with ``--ros-args
--params-file`` of its package's installed config (rrr_common.paths.config_path, as
``$(ros2 pkg prefix rrr_sim)/share/rrr_sim/config/plant_node.yaml`` on a ROS install),
runs with that file's values (issue #9). The whole graph from another directory:
test_trial_faults.py's ``rrr-trial --bringup`` runs in a temporary directory."""
from __future__ import annotations

import time

import rclpy
import yaml
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter_client import AsyncParameterClient

from rrr_common.paths import config_path
from rrr_sim import plant_node

#: [s] wall bounds of a hung start (not speed requirements)
DISCOVERY_TIMEOUT = 60.0


def test_plant_node_runs_from_another_directory_with_its_installed_params_file(nodes,
                                                                               tmp_path):
    params = config_path("rrr_sim", "plant_node.yaml")
    doc = yaml.safe_load(params.read_text())["/**/plant_node"]["ros__parameters"]
    default = next(p.default for p in plant_node.PARAMS if p.name == "command_timeout")
    assert doc["command_timeout"] != default, "the file's value must differ to tell them apart"
    p = nodes.start("plant_node", config=str(params), cwd=tmp_path)
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = Node("param_probe", namespace=nodes.ns, context=ctx,
                    start_parameter_services=False)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        client = AsyncParameterClient(node, f"{nodes.ns}/plant_node")
        assert client.wait_for_services(timeout_sec=DISCOVERY_TIMEOUT), p.log()
        # asked again each second: Fast DDS may drop the reply to a just-matched client
        # (rrr_bringup.trial.TrialRunner._ask)
        end = time.monotonic() + DISCOVERY_TIMEOUT
        while True:
            fut = client.get_parameters(["command_timeout", "mode", "publish_true_state"])
            ex.spin_until_future_complete(fut, timeout_sec=1.0)
            if fut.done() or time.monotonic() > end:
                break
        assert fut.done(), p.log()
        values = [v.double_value if v.type == 3 else v.string_value if v.type == 4
                  else v.bool_value for v in fut.result().values]
        node.destroy_node()
    finally:
        ctx.try_shutdown()
    assert p.returncode is None, p.log()
    assert values == [doc["command_timeout"], doc["mode"], doc["publish_true_state"]]
    assert p.stop() == 0, p.log()
    assert "plant ready at sample 0" in p.log()
