"""rrr_common in one process: topic table, QoS, message packing/validation, parameters.

(In tests/integration because rrr_common is ROS plumbing: these need rclpy, not DDS
traffic; they run in a second.)
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from rrr_common import qos
from rrr_common import topics as T
from rrr_common.protocol import JOINT_NAMES
from rrr_common.msgs import (ArrayPacker, CommandPacker, JointStatePacker, MessageError,
                             k_to_stamp, stamp_to_k, unpack_array, unpack_command,
                             unpack_joint_state)
from rrr_common.params import (Param, ParameterError, at_least, declare, greater_than,
                               length, one_of)
from rrr_kinematics.description import load_description


# --- topics and QoS -----------------------------------------------------------------------
def test_topic_table_is_consistent():
    names = [t.name for t in T.ALL]
    assert len(names) == len(set(names))
    assert T.JOINT_NAMES == tuple(load_description().joints)
    for t in T.ALL:
        assert t.name.startswith("/")
        assert t.ros_name == (t.name if t in (T.CLOCK, T.DIAGNOSTICS) else t.name[1:])
        if t.fields and t.qos is qos.STREAM or t is T.TAU:
            assert t.fields[0] == "k", t.name
    assert T.TAU.fields == ("k", "tau1", "tau2", "tau3")
    assert T.TAU.label == "k,tau1,tau2,tau3"


def test_qos_profiles():
    for p in (qos.STREAM, qos.COMMAND, qos.CLOCK, qos.STATUS, qos.TRIAL):
        assert p.reliability == ReliabilityPolicy.RELIABLE
    assert qos.STREAM.durability == DurabilityPolicy.VOLATILE
    assert qos.TRIAL.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert qos.STATUS.durability == DurabilityPolicy.TRANSIENT_LOCAL
    deep = qos.with_depth(qos.STREAM, 5000)
    assert deep.depth == 5000 and deep.reliability == qos.STREAM.reliability


# --- stamps ---------------------------------------------------------------------------------
@pytest.mark.parametrize("k", [0, 1, 999, 1000, 1001, 123456789])
def test_stamp_round_trip_is_exact(k):
    s = k_to_stamp(k)
    assert s.sec == k // 1000 and s.nanosec == (k % 1000) * 1_000_000
    assert stamp_to_k(s) == k


def test_stamp_off_the_grid_is_an_error():
    s = k_to_stamp(5)
    s.nanosec += 1
    with pytest.raises(MessageError, match=r"/joint_states: header.stamp .* not on the Ts"):
        stamp_to_k(s, "/joint_states")


# --- /tau -----------------------------------------------------------------------------------
def _cmd(data) -> Float64MultiArray:
    m = Float64MultiArray()
    m.data = [float(v) for v in data]
    return m


def test_command_round_trip_and_reuse():
    p = CommandPacker()
    m = p.pack(42, np.array([1.0, -2.0, 3.5]))
    assert m is p.pack(43, [0.0, 0.0, 0.0]) and list(m.data) == [43, 0, 0, 0]
    m = p.pack(42, np.array([1.0, -2.0, 3.5]))
    assert m.layout.dim[0].label == "k,tau1,tau2,tau3" and m.layout.dim[0].size == 4
    k, tau = unpack_command(m)
    assert k == 42 and isinstance(k, int) and tau.tolist() == [1.0, -2.0, 3.5]
    tau[0] = 99.0  # a copy: the message is not changed
    assert m.data[1] == 1.0


@pytest.mark.parametrize("data, message, k", [
    ([1, 2, 3], "/tau: data has 3 values, expected 4 = [k, tau1, tau2, tau3]", 1),
    ([], "/tau: data has 0 values, expected 4 = [k, tau1, tau2, tau3]", None),
    ([7, 1, 2, 3, 4], "/tau: data has 5 values, expected 4", 7),
    ([7, 1, math.nan, 3], "/tau: data[2] (tau2) is NaN", 7),
    ([7, 1, 2, -math.inf], "/tau: data[3] (tau3) is infinite", 7),
    ([-1, 1, 2, 3], "/tau: data[0] (k) = -1.0 is not a sample index", None),
    ([2.5, 1, 2, 3], "/tau: data[0] (k) = 2.5 is not a sample index", None),
    ([math.nan, 1, 2, 3], "/tau: data[0] (k) = nan is not a sample index", None),
])
def test_bad_commands_name_topic_and_field(data, message, k):
    with pytest.raises(MessageError) as ei:
        unpack_command(_cmd(data))
    assert str(ei.value).startswith(message), str(ei.value)
    assert isinstance(ei.value, ValueError) and ei.value.topic == "/tau"
    assert ei.value.k == k


def test_command_error_uses_the_resolved_name():
    with pytest.raises(MessageError, match=r"^/ns1/tau: data\[1\] \(tau1\) is NaN"):
        unpack_command(_cmd([3, math.nan, 0, 0]), name="/ns1/tau")


# --- arrays, joint states --------------------------------------------------------------------
def test_homing_sensor_array_allows_nan_latch_only():
    p = ArrayPacker(T.HOMING_SENSORS)
    m = p.pack(9, np.array([True, False, True]), np.zeros(3, bool), np.array([np.nan, 1.0, 2.0]))
    assert m.layout.dim[0].label.startswith("k,sensor1,sensor2,sensor3,z_pulse1")
    nan_ok = ("z_latch1", "z_latch2", "z_latch3")
    k, v = unpack_array(m, T.HOMING_SENSORS, nan_ok=nan_ok)
    assert k == 9 and v[:3].tolist() == [1, 0, 1] and math.isnan(v[6]) and v[7] == 1.0
    with pytest.raises(MessageError, match=r"/homing_sensors: data\[7\] \(z_latch1\) is NaN"):
        unpack_array(m, T.HOMING_SENSORS)
    with pytest.raises(ValueError, match="packed 7 values, expected 10"):
        p.pack(1, np.zeros(3), np.zeros(3))


def test_joint_state_round_trip():
    p = JointStatePacker()
    m = p.pack(1234, np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 3.0]), np.zeros(3))
    assert list(m.name) == list(JOINT_NAMES) and m.header.frame_id == ""
    k, q, qd, tau = unpack_joint_state(m)
    assert k == 1234 and q.tolist() == [0.1, 0.2, 0.3] and qd.tolist() == [1, 2, 3]
    assert tau.tolist() == [0, 0, 0]
    empty = JointStatePacker(velocity=False, effort=False).pack(1, [1.0, 2.0, 3.0])
    k, q, qd, tau = unpack_joint_state(empty)
    assert qd is None and tau is None


def test_bad_joint_states_name_the_field():
    p = JointStatePacker()
    m = p.pack(3, np.array([0.0, np.nan, 0.0]))
    with pytest.raises(MessageError, match=r"^/joint_states: position\[1\] \(joint2\) is NaN"):
        unpack_joint_state(m)
    m = JointStatePacker(names=("a", "b", "c")).pack(3, np.zeros(3))
    with pytest.raises(MessageError, match=r"/joint_states: name = \['a', 'b', 'c'\]"):
        unpack_joint_state(m)
    m = JointStatePacker().pack(3, np.zeros(3))
    m.velocity = [1.0, 2.0]
    with pytest.raises(MessageError, match=r"velocity has 2 values, expected 3"):
        unpack_joint_state(m)


# --- parameters -------------------------------------------------------------------------------
SPECS = (
    Param("mode", "lockstep", "mode", one_of("lockstep", "realtime")),
    Param("seed", 0, "seed", at_least(0)),
    Param("timeout", 0.5, "timeout [s]", greater_than(0.0)),
    Param("gains", [1.0, 2.0, 3.0], "gains", length(3)),
    Param("names", [], "names", type=Parameter.Type.STRING_ARRAY),
    Param("flag", True, "a flag"),
)


@pytest.fixture
def make_node():
    made = []

    def make(**overrides):
        ctx = Context()
        rclpy.init(context=ctx)
        node = Node("param_test", context=ctx, start_parameter_services=False,
                    parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
        made.append((ctx, node))
        return node

    yield make
    for ctx, node in made:
        node.destroy_node()
        ctx.try_shutdown()


def test_parameters_defaults_and_overrides(make_node):
    p = declare(make_node(), SPECS)
    assert (p.mode, p.seed, p.timeout, p.gains, p.names, p.flag) == \
        ("lockstep", 0, 0.5, [1.0, 2.0, 3.0], [], True)
    node = make_node(mode="realtime", seed=7, timeout=2, gains=[1, 2, 4], names=["x"])
    p = declare(node, SPECS)
    assert (p.mode, p.seed, p.timeout, p.gains, p.names) == \
        ("realtime", 7, 2.0, [1.0, 2.0, 4.0], ["x"])
    assert isinstance(p.timeout, float)
    d = node.describe_parameter("timeout")
    assert d.description == "timeout [s] (must be > 0)" and d.read_only


@pytest.mark.parametrize("overrides, message", [
    ({"mode": "fast"}, "parameter 'mode' must be one of 'lockstep', 'realtime', got 'fast'"),
    ({"seed": -1}, "parameter 'seed' must be >= 0, got -1"),
    ({"seed": 1.5}, "parameter 'seed' must be an integer, got 1.5 (double)"),
    ({"timeout": "x"}, "parameter 'timeout' must be a number, got 'x' (string)"),
    ({"timeout": math.nan}, "parameter 'timeout' must be finite, got nan"),
    ({"gains": [1.0, 2.0]}, "parameter 'gains' must have 3 values, got [1.0, 2.0]"),
    ({"names": [1, 2]}, "parameter 'names' must be a list of strings, got [1, 2]"),
    ({"flag": 1}, "parameter 'flag' must be a boolean, got 1 (integer)"),
    ({"sede": 3}, "parameter 'sede' is unknown to this node (known: flag, gains, mode,"),
])
def test_bad_parameters_name_parameter_and_rule(make_node, overrides, message):
    with pytest.raises(ParameterError) as ei:
        declare(make_node(**overrides), SPECS)
    assert str(ei.value).startswith(message), str(ei.value)
    assert isinstance(ei.value, ValueError)


# --- the fast spin path -------------------------------------------------------------------------
@pytest.fixture
def ctx():
    """An rclpy context of the test's own, shut down after it."""
    c = Context()
    rclpy.init(context=c)
    yield c
    c.try_shutdown()


def test_fast_spin_serves_hot_and_other_subscriptions_and_timers(ctx):
    import threading

    from rrr_common.node import spin, subscription
    node = Node("spin_test", namespace="/spin_test", context=ctx,
                start_parameter_services=False)
    got = {"hot": [], "other": [], "timer": 0}
    deep = qos.with_depth(qos.STREAM, 1000)  # no reader-side drops if this thread lags
    hot = subscription(node, T.TAU, lambda m: got["hot"].append(int(m.data[0])), deep)
    subscription(node, T.E, lambda m: got["other"].append(int(m.data[0])), deep)

    def tick():
        got["timer"] += 1
    node.create_timer(0.01, tick)
    node.hot_subscriptions = [hot]
    node.exit_code = None
    src = Node("spin_src", namespace="/spin_test", context=ctx,
               start_parameter_services=False)
    pub_hot = src.create_publisher(T.TAU.type, T.TAU.ros_name, deep)
    pub_other = src.create_publisher(T.E.type, T.E.ros_name, deep)
    thread = threading.Thread(target=spin, args=(node,), daemon=True)
    thread.start()
    end = time.monotonic() + 10
    while (pub_hot.get_subscription_count() == 0 or pub_other.get_subscription_count() == 0
           ) and time.monotonic() < end:
        time.sleep(0.01)
    cmd, err = CommandPacker(), ArrayPacker(T.E)
    n = 300  # more than the executor could serve at one callback per 10 ms poll
    for k in range(n):
        pub_hot.publish(cmd.pack(k, np.zeros(3)))
        pub_other.publish(err.pack(k, np.zeros(3)))
        time.sleep(0.0002)
    while (len(got["hot"]) < n or len(got["other"]) < n) and time.monotonic() < end:
        time.sleep(0.01)
    node.exit_code = 0
    thread.join(timeout=5)
    assert not thread.is_alive()
    assert (len(got["hot"]), len(got["other"])) == (n, n)
    assert got["hot"] == list(range(n)) and got["other"] == list(range(n))
    assert got["timer"] > 0


def test_fast_spin_defers_background_work_while_the_gate_is_closed(ctx):
    """A node's hot timer runs whatever its background_gate() says; another timer runs
    only while the gate is open, or once it has waited MAX_DEFER; the executor's work (a
    parameter service request, found by the ExecutorProbe) is served either way."""
    import threading

    from rcl_interfaces.srv import GetParameters
    from rclpy.executors import SingleThreadedExecutor

    from rrr_common.node import MAX_DEFER, spin, subscription
    node = Node("gate_test", namespace="/gate_test", context=ctx)
    node.declare_parameter("answer", 42)
    calls = {"hot": 0, "bg": []}
    gate = {"open": True}
    node.hot_subscriptions = [subscription(node, T.TAU, lambda m: None)]

    def hot():
        calls["hot"] += 1

    node.hot_timers = [node.create_timer(0.001, hot)]
    node.create_timer(0.005, lambda: calls["bg"].append((time.monotonic(), gate["open"])))
    node.background_gate = lambda: gate["open"]
    node.exit_code = None
    thread = threading.Thread(target=spin, args=(node,), daemon=True)
    thread.start()
    asker = Node("gate_asker", namespace="/gate_test", context=ctx)
    client = asker.create_client(GetParameters, "/gate_test/gate_test/get_parameters")
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(asker)
    assert client.wait_for_service(timeout_sec=10)

    def ask() -> float:
        t0 = time.monotonic()
        fut = client.call_async(GetParameters.Request(names=["answer"]))
        ex.spin_until_future_complete(fut, timeout_sec=5)
        assert fut.done() and fut.result().values[0].integer_value == 42
        return time.monotonic() - t0

    time.sleep(0.3)
    open_calls = sum(1 for _, g in calls["bg"])
    ask_open = ask()
    gate["open"] = False
    t_closed, hot0, n0 = time.monotonic(), calls["hot"], len(calls["bg"])
    time.sleep(0.4)
    ask_closed = ask()
    time.sleep(0.1)
    closed = [t for t, g in calls["bg"][n0:] if not g and t > t_closed + MAX_DEFER]
    gate["open"] = True
    window = time.monotonic() - t_closed
    time.sleep(0.2)
    node.exit_code = 0
    thread.join(timeout=5)
    assert not thread.is_alive()
    assert open_calls >= 0.3 / 0.005 * 0.5, calls["bg"][:5]   # ran at its period
    assert calls["hot"] - hot0 >= 0.5 * 0.5 / 0.001           # the hot timer went on
    gaps = np.diff(closed)
    assert len(closed) >= 5 and np.all(gaps >= 0.8 * MAX_DEFER), gaps  # held back
    assert len(closed) <= window / MAX_DEFER + 2, (len(closed), window)
    assert sum(1 for t, g in calls["bg"] if g and t > t_closed) > 10  # open again
    assert ask_open < 1.0 and ask_closed < 1.0, (ask_open, ask_closed)


def test_in_process_handoff_delivers_each_sample_once_and_dds_still_carries_it(ctx):
    """Two nodes spun in one loop (as composed in the real-time loop process): the
    reader's hot raw subscription gets every sample of the writer once, in order, handed
    over in the loop (its DDS copies dropped); another participant still gets every
    sample over DDS, and its own messages (a duplicate, a new one) reach the reader."""
    import threading

    from rrr_common.node import spin
    deep = qos.with_depth(qos.STREAM, 1000)
    writer = Node("ho_writer", namespace="/ho_test", context=ctx,
                  start_parameter_services=False)
    reader = Node("ho_reader", namespace="/ho_test", context=ctx,
                  start_parameter_services=False)
    got = []
    sub = reader.create_subscription(T.TAU.type, T.TAU.ros_name,
                                     lambda b: got.append(bytes(b)), deep, raw=True)
    reader.hot_subscriptions = [sub]
    reader.handoff = None         # the loop's Handoff, for the counters
    pub = writer.create_publisher(T.TAU.type, T.TAU.ros_name, deep)
    cmd, n, sent = CommandPacker(), 400, []
    from rclpy.serialization import serialize_message

    def tick():
        if len(sent) < n and pub.get_subscription_count() >= 2:
            b = serialize_message(cmd.pack(len(sent), np.full(3, 0.5)))
            sent.append(b)
            pub.publish(b)
    tick_timer = writer.create_timer(0.001, tick)
    writer.hot_timers = [tick_timer]
    writer.local_handoff = True
    for nd in (writer, reader):
        nd.exit_code = None
    # another participant: a DDS reader and a foreign writer
    other = Context()
    rclpy.init(context=other)
    try:
        far = Node("ho_far", namespace="/ho_test", context=other,
                   start_parameter_services=False)
        far_got = []
        far.create_subscription(T.TAU.type, T.TAU.ros_name,
                                lambda b: far_got.append(bytes(b)), deep, raw=True)
        far_pub = far.create_publisher(T.TAU.type, T.TAU.ros_name, deep)
        from rclpy.executors import SingleThreadedExecutor
        ex = SingleThreadedExecutor(context=other)
        ex.add_node(far)
        thread = threading.Thread(target=spin, args=([writer, reader],), daemon=True)
        thread.start()
        end = time.monotonic() + 30
        while (len(far_got) < n or len(got) < n) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        while far_pub.get_subscription_count() < 2 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        foreign = [sent[5], serialize_message(cmd.pack(n + 7, np.zeros(3)))]
        for b in foreign:
            far_pub.publish(b)
        while len(got) < n + 2 and time.monotonic() < end:
            time.sleep(0.01)
        time.sleep(0.2)  # nothing more may come
        writer.exit_code = 0
        thread.join(timeout=5)
        assert not thread.is_alive()
        ho = reader.handoff
        assert ho is not None and ("ho_writer", "/ho_test/tau", "ho_reader") in ho.edges
        assert got[:n] == sent, "each sample once, in order"
        assert got[n:] == foreign, got[n:]   # the foreign duplicate and the new one
        assert far_got[:n] == sent           # DDS still carries every sample
        assert ho.dropped[id(sub)] == n and ho.lost[id(sub)] == 0, (ho.dropped, ho.lost)
    finally:
        other.try_shutdown()


def test_real_time_plant_composed_with_a_responder_has_every_tick_answered(ctx):
    """The real-time plant asks for the in-process handoff; composed with a node that
    answers each /joint_states at once (raw, as the controller), every tick that was on
    time finds its sample answered: the answer comes in the same loop wake-up as the
    tick, so a missed sample can only be a slot stepped in a late tick's catch-up, however
    loaded the machine (through DDS it can come after the next tick)."""
    import threading

    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from rrr_common.msgs import stamp_to_k
    from rrr_common.node import spin
    from rrr_sim.plant_node import PlantNode

    n = 1500
    plant = PlantNode(context=ctx, namespace="/rt_ho", parameter_overrides=[
        Parameter("mode", value="realtime"), Parameter("max_samples", value=n)])
    assert plant.local_handoff
    responder = Node("responder", namespace="/rt_ho", context=ctx,
                     start_parameter_services=False)
    pub = responder.create_publisher(T.TAU.type, T.TAU.ros_name, T.TAU.qos)
    cmd = CommandPacker()

    def answer(data):
        k = stamp_to_k(deserialize_message(data, JointState).header.stamp)
        pub.publish(serialize_message(cmd.pack(k, np.zeros(3))))
    responder.hot_subscriptions = [responder.create_subscription(
        T.JOINT_STATES.type, T.JOINT_STATES.ros_name, answer, T.JOINT_STATES.qos, raw=True)]
    responder.exit_code = None
    thread = threading.Thread(target=spin, args=([plant, responder],), daemon=True)
    thread.start()
    thread.join(timeout=60)
    assert not thread.is_alive() and plant.exit_code == 0
    s = plant.status()
    assert s["samples"] == n and s["timeouts"] == 0, s
    assert s["missed"] == s["missed_catch_up"], s      # every tick on time was answered
    assert s["loop_us"]["responder joint_states in process"]["calls"] >= n, s["loop_us"]
    print(f"real time, composed: late {s['late']}, missed {s['missed']} (all in catch-ups)")


def test_executor_probe_sees_guard_conditions_and_keeps_their_trigger(ctx):
    from rclpy.executors import SingleThreadedExecutor

    from rrr_common.node import ExecutorProbe, _drain
    node = Node("probe_test", namespace="/probe_test", context=ctx,
                start_parameter_services=False)
    fired = []
    gc = node.create_guard_condition(lambda: fired.append(1))
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    probe = ExecutorProbe(ex, [node], [])
    _drain(ex)                      # what adding the node left ready
    assert not probe.ready()
    gc.trigger()
    assert probe.ready()            # the probe's wait took the trigger ...
    _drain(ex)
    assert fired == [1]             # ... and gave it back: the executor ran it
    assert not probe.ready()


# --- rrr-container: several nodes in one process ----------------------------------------------
def test_container_splits_the_command_line_per_node():
    from rrr_common.container import ContainerError, split_nodes
    argv = ["--node", "plant_node", "--ros-args", "-p", "seed:=3",
            "--node", "controller_node", "--ros-args", "--params-file", "c.yaml"]
    assert split_nodes(argv) == [("plant_node", ["--ros-args", "-p", "seed:=3"]),
                                 ("controller_node", ["--ros-args", "--params-file", "c.yaml"])]
    assert split_nodes(["--node", "ik_node"]) == [("ik_node", [])]
    for bad, message in ((["plant_node"], "the first argument must be --node EXE"),
                         (["--node", "--ros-args"], "must be followed by an executable name"),
                         (["--node", "ik_node", "--node"], "--node at the end")):
        with pytest.raises(ContainerError, match=message):
            split_nodes(bad)


def test_container_names_an_unknown_or_non_node_executable():
    from rrr_common.container import ContainerError, node_class
    from rrr_sim.plant_node import PlantNode
    assert node_class("plant_node") is PlantNode
    with pytest.raises(ContainerError, match="no console script 'no_such_node'"):
        node_class("no_such_node")
    with pytest.raises(ContainerError, match="is not an RRR node module"):
        node_class("rrr-bringup")   # a console script, but not a node


def test_container_bad_parameter_exits_2_naming_the_node(tmp_path):
    import subprocess
    import sys
    from pathlib import Path
    exe = Path(sys.executable).parent / "rrr-container"
    p = subprocess.run([str(exe), "--node", "plant_node", "--ros-args", "-r", "__ns:=/ct_bad",
                        "-p", "command_timeout:=-1.0", "--node", "ik_node", "--ros-args",
                        "-r", "__ns:=/ct_bad"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("plant_node: parameter "
                                                        "'command_timeout'"), p.stderr
    assert "Traceback" not in p.stderr + p.stdout
    q = subprocess.run([str(exe), "--node", "nope"], capture_output=True, text=True, timeout=60)
    assert q.returncode == 2 and "no console script 'nope'" in q.stderr


def test_drain_period_is_the_longest_asked_for():
    from types import SimpleNamespace as NS
    from rrr_common.node import drain_period
    assert drain_period([NS(), NS(drain_period=None)]) == 0.01
    assert drain_period([NS(drain_period=0.05), NS(), NS(drain_period=0.5)]) == 0.5
