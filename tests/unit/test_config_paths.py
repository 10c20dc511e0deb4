"""Config files are found from any working directory (rrr_common.paths, issue #9): in the
package directory of an editable install, in share/<pkg>/config of a ROS install (ament
index), and by the console scripts' own lookups (bringup graph, trial defaults, the
core configs) run from a directory that is not the checkout."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rrr_common.protocol import LOAD_CASES
from rrr_common.paths import (PackageFileError, config_dir, config_path, package_share,
                              resolve)

ROOT = Path(__file__).resolve().parents[2]
#: package -> the config files it owns (its core configs, its nodes' ROS parameter files)
OWNED = {
    "rrr_kinematics": ["robot.yaml", "ik_node.yaml"],
    "rrr_sim": ["plant.yaml", "plant_node.yaml"],
    "rrr_trajectory": ["trajectory.yaml", "trajectory_node.yaml", "exciting.yaml"],
    "rrr_control": ["hinf.yaml", "controller_node.yaml", "homing_node.yaml",
                    *(f"model_identified_{load}.yaml" for load in LOAD_CASES)],
    "rrr_bringup": ["bringup.yaml", "fastdds.xml"],
    "rrr_ilc": ["identify.yaml", "ilc_filters.yaml", "ilc_node.yaml"],
}


def test_each_package_owns_its_config_files_and_there_is_one_copy_of_each():
    for pkg, names in OWNED.items():
        d = ROOT / "src" / pkg / pkg / "config"
        assert sorted(p.name for p in d.iterdir() if p.is_file()) == sorted(names), pkg
    assert not list(ROOT.glob("config/*")), "files in the old top-level config/"
    everywhere = [p.name for p in (ROOT / "src").glob("*/*/config/*") if p.is_file()]
    assert len(everywhere) == len(set(everywhere)), sorted(everywhere)


def test_lookup_from_another_working_directory_finds_the_package_files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    for pkg, names in OWNED.items():
        assert config_dir(pkg) == ROOT / "src" / pkg / pkg / "config"   # editable install
        for n in names:
            assert config_path(pkg, n).is_file()
    assert resolve("package://rrr_sim/config/plant_node.yaml") == \
        ROOT / "src/rrr_sim/rrr_sim/config/plant_node.yaml"
    assert resolve("rel/x.yaml") == tmp_path / "rel/x.yaml"
    assert resolve("rel/x.yaml", base=Path("/b")) == Path("/b/rel/x.yaml")


def test_missing_files_and_bad_references_are_named():
    with pytest.raises(PackageFileError, match=r"'nope.yaml' of package rrr_sim not found: "
                                               r".*rrr_sim/config/nope.yaml"):
        config_path("rrr_sim", "nope.yaml")
    with pytest.raises(PackageFileError, match="rrr_no_such_pkg"):
        package_share("rrr_no_such_pkg")
    with pytest.raises(PackageFileError, match=r"package://<package>/<path>"):
        resolve("package://rrr_sim")


def _ament_prefix(tmp_path: Path, pkg: str, files: dict[str, str]) -> Path:
    """A ROS install prefix as colcon leaves it: the ament index marker and share/<pkg>."""
    prefix = tmp_path / "install"
    marker = prefix / "share/ament_index/resource_index/packages" / pkg
    marker.parent.mkdir(parents=True)
    marker.write_text("")
    for rel, text in files.items():
        (prefix / "share" / pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (prefix / "share" / pkg / rel).write_text(text)
    return prefix


def test_a_ros_install_is_found_through_the_ament_index(tmp_path, monkeypatch):
    prefix = _ament_prefix(tmp_path, "rrr_sim", {"config/plant_node.yaml": "x: 1\n"})
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    monkeypatch.chdir(tmp_path)
    assert package_share("rrr_sim") == prefix / "share/rrr_sim"
    assert config_path("rrr_sim", "plant_node.yaml").read_text() == "x: 1\n"
    assert resolve("package://rrr_sim/config/plant_node.yaml") == \
        prefix / "share/rrr_sim/config/plant_node.yaml"
    # a package the index does not have: its package directory, as without ROS
    assert config_dir("rrr_control") == ROOT / "src/rrr_control/rrr_control/config"


def test_a_share_without_config_falls_back_to_the_package(tmp_path, monkeypatch):
    prefix = _ament_prefix(tmp_path, "rrr_sim", {"package.xml": "<package/>"})
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    assert config_dir("rrr_sim") == ROOT / "src/rrr_sim/rrr_sim/config"


def test_console_script_lookups_work_from_another_directory(tmp_path):
    """In a fresh interpreter started in tmp_path (as a user's shell would): the graph of
    rrr-bringup / rrr-trial --bringup, the trial defaults, the core configs and the DDS
    profile are all found, and are the package files."""
    code = textwrap.dedent("""
        import json, os
        from rrr_bringup import graph, graph_config, trial_cli
        from rrr_control.hinf import config as hinf
        from rrr_kinematics.description import default_description_path
        from rrr_sim.plant_config import default_config_path as plant
        from rrr_trajectory.plan import default_config_path as traj
        cfg = graph_config.load_config()
        print(json.dumps({
            "cwd": os.getcwd(), "source": cfg.source,
            "params": {n.name: [str(p) for p in n.params_files] for n in cfg.nodes},
            "trial": trial_cli._trial_defaults(None),
            "core": [str(f()) for f in (hinf.default_config_path, default_description_path,
                                        plant, traj)],
            "dds": graph.ensure_env({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"})
                   ["FASTRTPS_DEFAULT_PROFILES_FILE"]}))
    """)
    env = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert Path(got["cwd"]) == tmp_path
    assert got["source"] == str(ROOT / "src/rrr_bringup/rrr_bringup/config/bringup.yaml")
    want = {"plant_node": "rrr_sim", "controller_node": "rrr_control",
            "trajectory_node": "rrr_trajectory", "ik_node": "rrr_kinematics",
            "homing_node": "rrr_control"}
    assert got["params"] == {n: [str(ROOT / f"src/{p}/{p}/config/{n}.yaml")]
                             for n, p in want.items()}
    assert got["trial"] and {"start_delay", "margin", "fault_timeout"} <= set(got["trial"])
    assert all(Path(p).is_file() and Path(p).is_relative_to(ROOT / "src") for p in got["core"])
    assert got["dds"] == str(ROOT / "src/rrr_bringup/rrr_bringup/config/fastdds.xml")


def test_bringup_params_files_relative_to_the_config_file(tmp_path, monkeypatch):
    from rrr_bringup.graph_config import GraphError, load_config
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "mine.yaml").write_text(   # its waits nest with the ik_node file's
        "/**/plant_node:\n  ros__parameters: {command_timeout: 3.0}\n")
    (tmp_path / "cfg" / "graph.yaml").write_text(
        "nodes:\n  - name: plant_node\n    params_file: mine.yaml\n"
        "  - name: ik_node\n    params_file: package://rrr_kinematics/config/ik_node.yaml\n")
    monkeypatch.chdir(tmp_path)
    cfg = load_config("cfg/graph.yaml")
    assert [n.params_files for n in cfg.nodes] == [
        [tmp_path / "cfg" / "mine.yaml"], [config_path("rrr_kinematics", "ik_node.yaml")]]
    (tmp_path / "cfg" / "bad.yaml").write_text(
        "nodes:\n  - name: plant_node\n    params_file: package://rrr_sim/config/nope.yaml\n")
    with pytest.raises(GraphError, match=r"params file .*rrr_sim/config/nope.yaml of "
                                         r"plant_node not found"):
        load_config(tmp_path / "cfg" / "bad.yaml")


def test_the_dds_profile_is_well_formed_xml_with_its_settings():
    """The packaged Fast DDS profile parses with a strict XML parser (Fast DDS's own parser
    accepts more: the file once had '--' inside a comment, which XML forbids) and holds
    what its comment and docs/interfaces.md ("Transport") say: the default participant
    profile with UDPv4 on 127.0.0.1 as its only own transport, and 50 ms heartbeats."""
    import xml.etree.ElementTree as ET
    from rrr_bringup.graph import DDS_PROFILE
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(DDS_PROFILE).getroot()   # raises ParseError on malformed XML
    prof = root.find("f:profiles", ns)
    (desc,) = prof.findall("f:transport_descriptors/f:transport_descriptor", ns)
    assert desc.findtext("f:type", namespaces=ns) == "UDPv4"
    assert [a.text for a in desc.findall("f:interfaceWhiteList/f:address", ns)] == ["127.0.0.1"]
    (part,) = prof.findall("f:participant", ns)
    assert part.get("is_default_profile") == "true"
    rtps = part.find("f:rtps", ns)
    assert rtps.findtext("f:useBuiltinTransports", namespaces=ns) == "false"
    assert [t.text for t in rtps.findall("f:userTransports/f:transport_id", ns)] == \
        [desc.findtext("f:transport_id", namespaces=ns)]
    (writer,) = prof.findall("f:data_writer", ns)
    hb = writer.find("f:times/f:heartbeatPeriod", ns)
    assert (int(hb.findtext("f:sec", namespaces=ns)), int(hb.findtext("f:nanosec", namespaces=ns))) \
        == (0, 50_000_000)
