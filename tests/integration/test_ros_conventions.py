"""ROS conventions over real DDS: ROS time, /diagnostics, start-up checks.

The full graph (every node in its own process) in lock-step:

- every node runs on ROS time from /clock (bringup sets ``use_sim_time``): the stamp of
  its /diagnostics (``node.get_clock().now()``) is the plant's /clock, within one sample;
- the wall-clock timers keep running when /clock stalls: homing_node (the torque owner)
  stopped with SIGSTOP, the plant waits for /tau and /clock stands still, yet every other
  node goes on publishing /diagnostics and the plant's command_timeout still fires
  (``timeouts`` counted, /clock then moves one sample per timeout);
- a node's /diagnostics carries exactly its /<node>/status dict (plant, controller), one
  KeyValue per field, with the level of rrr_common.diagnostics.status_level.

Nodes started alone (console scripts, no bringup) with one parameter file for the whole
graph: a wait that does not nest (rrr_common.waits) stops the node at once, exit code 2,
naming both parameters; the same file with consistent values starts it.
"""
from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import yaml

from rrr_bringup.graph import Graph
from rrr_common import topics as T
from rrr_common.diagnostics import flatten, status_level
from rrr_common.msgs import stamp_to_k
from rrr_common.paths import config_path
from rrr_common.testing.recorder import Recorder

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = [config_path(p, f) for p, f in (("rrr_sim", "plant_node.yaml"),
                                          ("rrr_control", "controller_node.yaml"),
                                          ("rrr_kinematics", "ik_node.yaml"),
                                          ("rrr_control", "homing_node.yaml"))]
LOGS = ROOT / "out" / "test-logs"
NODES = ("plant_node", "controller_node", "trajectory_node", "ik_node", "homing_node")


def _wait(cond, timeout: float, what: str):
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, what
        time.sleep(0.05)


def _latest(rec: Recorder, ns: str) -> dict:
    """node -> (k of its latest /diagnostics stamp, its DiagnosticStatus)."""
    out = {}
    for m in rec.messages(T.DIAGNOSTICS):
        for st in m.status:
            if st.name.startswith(ns + "/"):
                out[st.name[len(ns) + 1:]] = (stamp_to_k(m.header.stamp), st)
    return out


def _clock_k(rec: Recorder) -> int:
    raw = rec.raw(T.CLOCK)
    if not raw:
        return -1
    from rclpy.serialization import deserialize_message
    return stamp_to_k(deserialize_message(raw[-1], T.CLOCK.type).clock)


def test_nodes_run_on_sim_time_and_their_timers_on_wall_time(request, ns):
    g = Graph(mode="lockstep", seed=2, namespace=ns, compose=False, echo="none",
              log_dir=LOGS / request.node.name)
    assert all(n.params["use_sim_time"] is True for n in g.cfg.nodes)
    with g, Recorder([T.CLOCK, T.DIAGNOSTICS, T.PLANT_STATUS, T.CONTROLLER_STATUS],
                     namespace=ns) as rec:
        g.start()
        _wait(lambda: _clock_k(rec) > 1500 and set(NODES) <= set(_latest(rec, ns)), 90,
              f"no /clock past 1.5 s or not every node on /diagnostics: {_latest(rec, ns)}")
        # running: each node's stamp is sim time, not wall time (ROS time of the node)
        for node, (k, _) in _latest(rec, ns).items():
            assert 0 <= k <= _clock_k(rec) + 1, (node, k, _clock_k(rec))

        g.kill("homing_node", signal.SIGSTOP)   # the torque owner: the plant waits
        try:
            def plant_timeouts():
                st = rec.messages(T.PLANT_STATUS)
                return json.loads(st[-1].data)["timeouts"] if st else 0
            t0 = plant_timeouts()
            n_ctl = sum(1 for _ in rec.raw(T.CONTROLLER_STATUS))
            # the plant's watchdog (wall clock) fires although its /clock is stalled
            _wait(lambda: plant_timeouts() >= t0 + 2, 60, "the plant never timed out")
            k_clock = _clock_k(rec)
            latest = _latest(rec, ns)
            # the status timers ran on: the controller (1 s) published during the stall
            assert len(rec.raw(T.CONTROLLER_STATUS)) >= n_ctl + 2
            for node in ("plant_node", "controller_node", "trajectory_node", "ik_node"):
                k, _ = latest[node]
                assert abs(k - k_clock) <= 1, (node, k, k_clock)
        finally:
            g.kill("homing_node", signal.SIGCONT)

        # /diagnostics = /<node>/status: the same dict, one KeyValue per leaf
        for topic, node in ((T.PLANT_STATUS, "plant_node"),
                            (T.CONTROLLER_STATUS, "controller_node")):
            statuses = [json.loads(m.data) for m in rec.messages(topic)]
            diags = [st for m in rec.messages(T.DIAGNOSTICS) for st in m.status
                     if st.name == f"{ns}/{node}"]
            pairs = {tuple((kv.key, kv.value) for kv in st.values): st for st in diags}
            matched = 0
            for s in statuses:
                st = pairs.get(tuple(flatten(s)))
                if st is None:
                    continue
                matched += 1
                level, message = status_level(s)
                assert (st.level, st.message) == (bytes([level]), message), (node, st)
                assert st.hardware_id == ("rrr_sim" if node == "plant_node" else "")
            assert matched >= 2, f"{node}: none of {len(statuses)} statuses on /diagnostics"
        # the plant's timeouts made it WARN, naming them
        _, st = _latest(rec, ns)["plant_node"]
        assert st.level == bytes([1]) and "timeouts" in st.message, st


def _graph_file(path: Path, **changes) -> Path:
    """The shipped parameter files of plant, controller, ik and homing as one file."""
    doc = {}
    for f in SHIPPED:
        doc.update(yaml.safe_load(f.read_text()))
    for key, v in changes.items():
        node, param = key.split(".", 1)
        doc[f"/**/{node}"]["ros__parameters"][param] = v
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_node_alone_refuses_a_wait_its_params_file_contradicts(nodes):
    bad = _graph_file(nodes.dir / "graph_bad.yaml", **{"controller_node.reference_timeout": 4.0})
    for exe in ("controller_node", "plant_node"):  # each side of the pair knows the other
        p = nodes.start(exe, config=str(bad), name=exe)
        assert p.wait(timeout=60) == 2, p.log()[-2000:]
        assert ("controller_node.reference_timeout = 4 s must be below "
                "plant_node.command_timeout = 3 s") in p.log(), p.log()[-2000:]
    ok = _graph_file(nodes.dir / "graph_ok.yaml")
    c = nodes.start("controller_node", config=str(ok), name="controller_node")
    _wait(lambda: "ready" in c.log() or c.returncode is not None, 60, "controller never ready")
    assert c.returncode is None, c.log()[-2000:]
    assert c.stop() == 0
