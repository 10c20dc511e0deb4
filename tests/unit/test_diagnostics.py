"""rrr_common.diagnostics: a node's status dict -> the fields of a DiagnosticStatus (level
rule, flattened key/values), without ROS."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from rrr_common.diagnostics import (ERROR, OK, WARN, WARN_COUNTERS, diagnostic_fields,
                                    flatten, status_level)

CONTROLLER_LIKE = {
    "node": "controller_node", "cause": "period", "k": 1234, "owning": True,
    "trial": {"id": 1, "k0": 1000, "n": 500, "feedback": 0}, "held": False,
    "fault": None, "faults": 0,
    "rejected": {"joint_states": {"nan": 0, "size": 0}, "q_r": {"nan": 0}},
    "rejected_total": 0, "timing_us": {}, "ratio": 0.25, "label": "a,b",
    "list": [1, 2],
}


def test_leaf_values_are_what_json_dumps_writes():
    """flatten's fast paths for numbers give json.dumps' text, bools and non-finite
    floats included."""
    import math
    leaves = [0, -7, 2**70, True, False, None, 0.25, -0.0, 1e-300, 1.5e300, 1 / 3,
              math.nan, math.inf, -math.inf, [1, 2.5], {"a": 1}]
    got = dict(flatten({f"v{i}": v for i, v in enumerate(leaves)}))
    assert got.pop("v15.a") == "1"
    assert list(got.values()) == [json.dumps(v) for v in leaves[:-1]]
    assert dict(flatten({"s": "text"})) == {"s": "text"}  # strings without quotes


def test_flatten_joins_nested_keys_and_writes_json_values():
    got = dict(flatten(CONTROLLER_LIKE))
    assert got["node"] == "controller_node"          # strings as they are
    assert got["k"] == "1234" and got["ratio"] == "0.25"
    assert got["owning"] == "true" and got["held"] == "false" and got["fault"] == "null"
    assert got["trial.k0"] == "1000" and got["trial.feedback"] == "0"
    assert got["rejected.joint_states.nan"] == "0" and got["rejected.q_r.nan"] == "0"
    assert got["timing_us"] == "{}" and got["list"] == "[1, 2]"
    assert "trial" not in got and "rejected" not in got  # only leaves
    # every leaf once, in the dict's order; reading the values back gives the status
    leaves = []

    def walk(d, prefix=""):
        for key, v in d.items():
            if isinstance(v, dict) and v:
                walk(v, f"{prefix}{key}.")
            else:
                leaves.append((f"{prefix}{key}", v))
    walk(CONTROLLER_LIKE)
    pairs = flatten(CONTROLLER_LIKE)
    assert [k for k, _ in pairs] == [k for k, _ in leaves]
    for (_, text), (_, v) in zip(pairs, leaves):
        assert (text if isinstance(v, str) else json.loads(text)) == v


def test_level_ok_without_problems():
    assert status_level(CONTROLLER_LIKE) == (OK, "ok")


@pytest.mark.parametrize("key", WARN_COUNTERS)
def test_each_warn_counter_above_zero_warns_and_is_named(key):
    level, text = status_level({**CONTROLLER_LIKE, key: 3})
    assert level == WARN and f"{key} 3" in text


def test_a_nested_count_warns_by_its_sum():
    s = {**CONTROLLER_LIKE, "rejected": {"joint_states": {"nan": 2, "size": 1},
                                         "q_r": {"nan": 1}}}
    assert status_level(s) == (WARN, "rejected 4")
    # counters that are not problems do not warn
    assert status_level({**CONTROLLER_LIKE, "samples": 10, "stale": 5, "saturated": 2})[0] == OK


def test_an_active_fault_or_failed_homing_is_an_error():
    fault = {"kind": "ref_timeout", "k": 3589, "trial_id": 1, "text": "no q_r for sample 3589"}
    level, text = status_level({**CONTROLLER_LIKE, "fault": fault, "faults": 1})
    assert level == ERROR and "no q_r for sample 3589" in text
    assert status_level({"node": "homing_node", "phase": "failed"})[0] == ERROR
    assert status_level({"node": "homing_node", "phase": "done"})[0] == OK


def test_diagnostic_fields():
    f = diagnostic_fields("/ns/plant_node", "rrr_sim", {"k": 5, "timeouts": 1})
    assert f == {"level": WARN, "name": "/ns/plant_node", "message": "timeouts 1",
                 "hardware_id": "rrr_sim", "values": [("k", "5"), ("timeouts", "1")]}


def test_the_mapping_imports_no_rclpy():
    code = ("import sys, rrr_common.diagnostics as d; d.diagnostic_fields('n', '', {'a': 1}); "
            "print('rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "False"
