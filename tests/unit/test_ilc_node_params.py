"""ilc_node's shipped parameter file (rrr_ilc config/ilc_node.yaml) declares exactly the
node's parameters with its defaults, and every default passes its own rule; the node's
namespace comes from the command line's ``-r __ns:=``."""
from __future__ import annotations

import yaml

from rrr_common.params import check_value
from rrr_common.paths import config_path
from rrr_ilc import ilc_node


def test_params_file_matches_the_declared_parameters():
    doc = yaml.safe_load(config_path("rrr_ilc", "ilc_node.yaml").read_text())
    values = doc["/**/ilc_node"]["ros__parameters"]
    specs = {p.name: p for p in ilc_node._params()}
    assert sorted(values) == sorted(specs)
    for name, p in specs.items():
        assert values[name] == p.default, name
        check_value(p, p.default)


def test_rules_refuse_what_the_session_cannot_run():
    specs = {p.name: p for p in ilc_node._params()}
    import pytest
    from rrr_common.params import ParameterError
    for name, bad in (("trials", 0), ("repeat", 1), ("feedback", "lqr"), ("gain", 0.0),
                      ("gain", 1.5), ("guard_factor", 1.0), ("learn_from", "camera"),
                      ("load", "anvil"), ("trajectory", "square")):
        with pytest.raises(ParameterError, match=f"parameter '{name}'"):
            check_value(specs[name], bad)


def test_namespace_from_the_command_line():
    assert ilc_node._namespace(["--ros-args", "-r", "__ns:=/robot1", "-p", "x:=1"]) == "/robot1"
    assert ilc_node._namespace(["--ros-args", "--remap", "__ns:=/a"]) == "/a"
    assert ilc_node._namespace(["--ros-args", "-r", "foo:=bar"]) == ""
    assert ilc_node._namespace([]) == ""
