"""Trial analysis maths (rrr_bringup.analysis) and the bag writer (rrr_bringup.recorder).

Expectations are derived independently of the code under test: RMS/max of signals whose
values are known in closed form, the tip error from SPEC §1.2's forward kinematics
written out here, saturation counts by construction, and a bag written through the
rosbags typestore and read back.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from rrr_bringup import analysis
from rrr_bringup.recorder import (BagWriter, float64_array_values, k_of_float64_array,
                                  k_of_joint_state, read_back_counts, typestore)

# SPEC §1.1 DH values
A2, A3, D1, O = 0.2, 0.415, 0.56, 0.169 + 0.09


def fk_spec(q):
    """SPEC §1.2 forward kinematics, written out independently of rrr_kinematics."""
    q = np.atleast_2d(q)
    t1, t2, t3 = q[:, 0], q[:, 1], q[:, 2]
    rho = A3 * np.cos(t2 + t3) + A2 * np.cos(t2)
    x = np.cos(t1) * rho + O * np.sin(t1)
    y = np.sin(t1) * rho - O * np.cos(t1)
    z = A3 * np.sin(t2 + t3) + A2 * np.sin(t2) + D1
    return np.stack([x, y, z], axis=1)


def test_fk_spec_matches_the_documented_stretched_pose():
    assert np.allclose(fk_spec([0.0, 0.0, 0.0])[0], [0.615, -0.259, 0.56])


def test_rms_and_max_of_known_signals():
    t = np.arange(1000) * 1e-3
    sine = 0.3 * np.sin(2 * np.pi * 5 * t)       # whole periods: RMS = A / sqrt(2)
    const = np.full_like(t, -0.2)                  # RMS = |c|, max = |c|
    ramp = np.linspace(-1.0, 1.0, 1001)[:1000]     # max |x| = 1 (at the first sample)
    x = np.stack([sine, const, ramp], axis=1)
    assert analysis.rms(x) == pytest.approx([0.3 / math.sqrt(2), 0.2,
                                             math.sqrt(np.mean(ramp ** 2))], rel=1e-12)
    assert analysis.max_abs(x) == pytest.approx([0.3 * np.abs(np.sin(2 * np.pi * 5 * t)).max(),
                                                 0.2, 1.0])


def test_missing_samples_are_left_out_not_zero_filled():
    x = np.array([[1.0], [np.nan], [-3.0]])
    assert analysis.rms(x)[0] == pytest.approx(math.sqrt((1 + 9) / 2))
    assert analysis.max_abs(x)[0] == 3.0


def test_tip_error_is_fk_difference_per_axis():
    rng = np.random.default_rng(7)
    q_r = rng.uniform([-1, -2, 0.3], [1, -0.5, 2.5], size=(50, 3))
    e = rng.normal(scale=1e-3, size=(50, 3))
    got = analysis.tip_error(q_r, q_r - e)
    assert got.shape == (50, 3)
    assert np.allclose(got, fk_spec(q_r) - fk_spec(q_r - e), atol=1e-14)


def test_summary_of_a_joint1_error_is_a_horizontal_tip_error():
    # q = (0, 0, 0): tip at (0.615, -0.259, 0.56); an error e1 on joint 1 only rotates the
    # tip about the z axis: dz = 0 exactly, and |dp| = 2 r sin(e1/2) with r = |(x, y)|.
    n = 200
    q_r = np.zeros((n, 3))
    e1 = 1e-3 * np.sin(np.linspace(0, 2 * np.pi, n, endpoint=False))
    e = np.column_stack([e1, np.zeros(n), np.zeros(n)])
    s = analysis.summarize(e, q_r)
    assert s["samples"] == n
    assert s["joint_error"]["rms"] == pytest.approx([1e-3 / math.sqrt(2), 0, 0], abs=1e-15)
    r = math.hypot(0.615, 0.259)
    chord = 2 * r * np.abs(np.sin(e1 / 2))
    assert s["tip_error"]["max_norm"] == pytest.approx(chord.max(), rel=1e-9)
    assert s["tip_error"]["rms"][2] == pytest.approx(0.0, abs=1e-15)
    assert s["tip_error"]["rms_norm"] == pytest.approx(math.sqrt(np.mean(chord ** 2)), rel=1e-9)
    assert s["tip_error_true"] is None and s["saturation"] is None


def test_true_tip_error_and_saturation_counts():
    n = 10
    q_r = np.tile([0.2, -1.0, 1.2], (n, 1))
    tip_true = fk_spec(q_r) + np.array([0.001, -0.002, 0.0])   # FK(q_r) − tip = (−1, 2, 0) mm
    tau = np.zeros((n, 3))
    tau[2] = [61.0, 0.0, 0.0]      # joint 1 over 60
    tau[5] = [0.0, -30.5, 15.5]    # joints 2 and 3 over, same sample
    tau[7] = [60.0, 30.0, 15.0]    # exactly at the limits: not saturated
    s = analysis.summarize(np.zeros((n, 3)), q_r, tip_true=tip_true, tau_cmd=tau,
                           tau_max=[60.0, 30.0, 15.0])
    assert s["tip_error_true"]["rms"] == pytest.approx([0.001, 0.002, 0.0], abs=1e-12)
    assert s["tip_error_true"]["max_norm"] == pytest.approx(math.hypot(0.001, 0.002))
    assert s["saturation"] == {"samples": 2, "per_joint": [1, 1, 1]}


def test_shape_mismatch_is_an_error_naming_both():
    with pytest.raises(ValueError, match="e has shape"):
        analysis.summarize(np.zeros((5, 3)), np.zeros((4, 3)))


def test_compare_table_has_ratio_column():
    a = {"joint_error": {"rms": [2e-3, 1e-3, 1e-3], "max": [1, 1, 1]},
         "tip_error": {"rms": [1e-3, 1e-3, 1e-3], "max": [1, 1, 1]},
         "tip_error_true": None, "saturation": {"samples": 0}}
    b = {**a, "joint_error": {"rms": [1e-3, 1e-3, 1e-3], "max": [1, 1, 1]}}
    t = analysis.compare_table({"PD": a, "H∞": b})
    row = next(line for line in t.splitlines() if line.startswith("| joint e1 RMS"))
    assert row.split("|")[2].strip() == "2.000" and row.split("|")[4].strip() == "2.00"


# --- the bag: CDR helpers, writer, read back, load_bag ---------------------------------------
def _cdr_array(values, label="k,e1,e2,e3"):
    ts = typestore()
    M = ts.types["std_msgs/msg/Float64MultiArray"]
    L = ts.types["std_msgs/msg/MultiArrayLayout"]
    D = ts.types["std_msgs/msg/MultiArrayDimension"]
    msg = M(layout=L(dim=[D(label=label, size=len(values), stride=len(values))], data_offset=0),
            data=np.asarray(values, dtype=np.float64))
    return bytes(ts.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"))


def _cdr_joint_state(k, q):
    ts = typestore()
    Time = ts.types["builtin_interfaces/msg/Time"]
    H = ts.types["std_msgs/msg/Header"]
    JS = ts.types["sensor_msgs/msg/JointState"]
    msg = JS(header=H(stamp=Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000), frame_id=""),
             name=["joint1", "joint2", "joint3"], position=np.asarray(q, dtype=float),
             velocity=np.zeros(3), effort=np.zeros(3))
    return bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


@pytest.mark.parametrize("label", ["", "k", "k,e1,e2,e3", "k,x,y,z,xd,yd,zd,xdd,ydd,zdd,ik"])
def test_k_is_read_from_the_cdr_bytes(label):
    raw = _cdr_array([123456.0, 1.5, -2.0], label=label)
    assert k_of_float64_array(raw) == 123456
    assert float64_array_values(raw) == (123456.0, 1.5, -2.0)
    assert k_of_joint_state(_cdr_joint_state(7001, [0, 0, 0])) == 7001


class _FakeType:  # BagWriter needs the rclpy class only for its name (and the fallback)
    pass


def _type(pkg, name):
    return type(name, (_FakeType,), {"__module__": f"{pkg}.msg._x"})


def test_bag_round_trip_and_summary(tmp_path):
    k0, n = 5000, 400
    rng = np.random.default_rng(3)
    q_r = np.column_stack([np.linspace(0, 0.5, n), np.full(n, -1.0), np.full(n, 1.2)])
    e = rng.normal(scale=1e-4, size=(n, 3))
    F64, JS = _type("std_msgs", "Float64MultiArray"), _type("sensor_msgs", "JointState")
    bag = BagWriter(tmp_path / "bag")
    for topic, t in (("/ns/e", F64), ("/ns/q_r", F64), ("/ns/trial", F64),
                     ("/ns/joint_states", JS)):
        bag.add_topic(topic, t)
    bag.write("/ns/trial", k0, _cdr_array([1.0, k0, n, 0.0], "trial_id,k0,n,feedback"))
    for i in range(n):
        if i == 17:  # one lost sample on /e
            continue
        k = k0 + i
        bag.write("/ns/e", k, _cdr_array([k, *e[i]]))
        bag.write("/ns/q_r", k, _cdr_array([k, *q_r[i], 0, 0, 0, 0, 0, 0], "k,q1"))
        bag.write("/ns/joint_states", k, _cdr_joint_state(k, q_r[i] - e[i]))
    bag.close()
    assert read_back_counts(tmp_path / "bag") == {"/ns/trial": 1, "/ns/e": n - 1,
                                                  "/ns/q_r": n - 1, "/ns/joint_states": n - 1}
    td = analysis.load_bag(tmp_path / "bag")
    assert (td.k0, td.n, td.namespace) == (k0, n, "/ns")
    assert td.missing("/e") == [k0 + 17]
    s = analysis.summarize_trial(td, tau_max=[60, 30, 15])
    keep = np.ones(n, dtype=bool)
    keep[17] = False
    assert s["samples"] == n - 1 and not s["complete"]
    assert s["joint_error"]["rms"] == pytest.approx(np.sqrt(np.mean(e[keep] ** 2, axis=0)))
    tip = fk_spec(q_r[keep]) - fk_spec(q_r[keep] - e[keep])
    assert s["tip_error"]["rms"] == pytest.approx(np.sqrt(np.mean(tip ** 2, axis=0)), rel=1e-9)
    # bag timestamps are sample times k·Ts
    from rosbags.rosbag2 import Reader
    with Reader(tmp_path / "bag") as r:
        stamps = {c.topic: t for c, t, _ in r.messages() if c.topic == "/ns/trial"}
        assert r.start_time == k0 * 1_000_000
    assert stamps["/ns/trial"] == k0 * 1_000_000


def test_existing_bag_folder_is_refused(tmp_path):
    (tmp_path / "bag").mkdir()
    with pytest.raises(RuntimeError, match="exists already"):
        BagWriter(tmp_path / "bag")


def test_joint_state_with_empty_arrays_is_reserialised(tmp_path):
    """SPEC §7: rclpy's CDR of a JointState with empty velocity/effort does not decode in
    rosbags; the writer detects it and writes typestore-serialised bytes instead."""
    serialization = pytest.importorskip("rclpy.serialization")
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = 2, 5_000_000
    m.name = ["joint1", "joint2", "joint3"]
    m.position = [0.1, 0.2, 0.3]
    raw = serialization.serialize_message(m)
    bag = BagWriter(tmp_path / "bag")
    bag.add_topic("/joint_states", JointState)
    bag.write("/joint_states", k_of_joint_state(raw), raw)
    bag.close()
    assert bag.reserialised == ["/joint_states"]
    from rosbags.rosbag2 import Reader
    with Reader(tmp_path / "bag") as r:
        (conn, t, data), = list(r.messages())
    msg = typestore().deserialize_cdr(data, conn.msgtype)
    assert t == 2005 * 1_000_000 and list(msg.position) == [0.1, 0.2, 0.3]
    assert len(msg.velocity) == 0
