"""Trial analysis maths (rrr_bringup.analysis) and the bag writer (rrr_bringup.recorder).

Expectations are derived independently of the code under test: RMS/max of signals whose
values are known in closed form, the tip error from docs/method.md §2.3's forward kinematics
written out here, saturation counts by construction, and a bag written through the
rosbags typestore and read back.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rrr_bringup import analysis
from rrr_common.protocol import JOINT_NAMES
from rrr_bringup.recorder import (BagWriter, float64_array_values, joint_state_fields,
                                  k_of_float64_array, k_of_joint_state, read_back_counts,
                                  typestore)

# docs/method.md §2.2 DH values
A2, A3, D1, O = 0.2, 0.415, 0.56, 0.169 + 0.09


def fk_spec(q):
    """docs/method.md §2.3 forward kinematics, written out independently of rrr_kinematics."""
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
             name=list(JOINT_NAMES), position=np.asarray(q, dtype=float),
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
    """docs/method.md §8: rclpy's CDR of a JointState with empty velocity/effort does not decode in
    rosbags; the writer detects it and writes typestore-serialised bytes instead."""
    serialization = pytest.importorskip("rclpy.serialization")
    from sensor_msgs.msg import JointState

    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = 2, 5_000_000
    m.name = list(JOINT_NAMES)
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


# --- garbage in the bag (issue #8): rejected rows, duplicates, re-analysis, completeness -----
F64_T, JS_T = _type("std_msgs", "Float64MultiArray"), _type("sensor_msgs", "JointState")
TAU_MAX = [60.0, 30.0, 15.0]


def _trial_rows(k0, n, seed=11):
    """The controller's own rows of a trial: q_r, e, tau (N·m, within the limits), q."""
    rng = np.random.default_rng(seed)
    q_r = np.column_stack([np.linspace(0.0, 0.4, n), np.full(n, -1.0), np.full(n, 1.2)])
    e = rng.normal(scale=1e-4, size=(n, 3))
    tau = rng.uniform(-0.5, 0.5, size=(n, 3)) * np.array(TAU_MAX)
    return q_r, e, tau


def _write_trial(path, k0, n, extra=(), skip=(), events=True):
    """A trial bag with every sample of /joint_states, /tau, /q_r, /e (except the (topic, i)
    in ``skip``) and the ``extra`` messages (topic, bag sample, CDR bytes) after them."""
    q_r, e, tau = _trial_rows(k0, n)
    bag = BagWriter(path)
    for topic, t in (("/trial", F64_T), ("/schedule", F64_T), ("/e", F64_T), ("/q_r", F64_T),
                     ("/tau", F64_T), ("/joint_states", JS_T)):
        bag.add_topic(topic, t)
    if events:
        bag.write("/trial", k0, _cdr_array([1.0, k0, n, 0.0], "trial_id,k0,n,feedback"))
        bag.write("/schedule", k0, _cdr_array([k0, 2.0], "k_from,owner"))
    for i in range(n):
        k = k0 + i
        if ("/e", i) not in skip:
            bag.write("/e", k, _cdr_array([k, *e[i]]))
        if ("/q_r", i) not in skip:
            bag.write("/q_r", k, _cdr_array([k, *q_r[i], 0, 0, 0, 0, 0, 0], "k,q1"))
        if ("/tau", i) not in skip:
            bag.write("/tau", k, _cdr_array([k, *tau[i]], "k,tau1,tau2,tau3"))
        if ("/joint_states", i) not in skip:
            bag.write("/joint_states", k, _cdr_joint_state(k, q_r[i] - e[i]))
    for topic, k, raw in extra:
        bag.write(topic, k, raw)
    bag.close()
    return q_r, e, tau


def _rms(x):
    return np.sqrt(np.mean(np.asarray(x) ** 2, axis=0))


def test_event_rows_with_nan_inf_or_out_of_range_are_rejected_and_reported(tmp_path):
    k0, n = 3000, 50
    nan, inf = float("nan"), float("inf")
    extra = [("/schedule", k0 + 3, _cdr_array([nan, 2.0], "k_from,owner")),
             ("/schedule", k0 + 4, _cdr_array([inf, 1.0], "k_from,owner")),
             ("/schedule", k0 + 5, _cdr_array([k0 + 5, 7.0], "k_from,owner")),   # no such owner
             ("/schedule", k0 + 6, _cdr_array([k0 + 6], "k_from")),              # one value
             ("/trial", k0 + 7, _cdr_array([2.0, nan, n, 0.0], "trial_id,k0,n,feedback")),
             ("/trial", k0 + 8, _cdr_array([3.0, -5.0, n, 0.0], "trial_id,k0,n,feedback"))]
    q_r, e, _ = _write_trial(tmp_path / "bag", k0, n, extra)
    td = analysis.load_bag(tmp_path / "bag")          # window from the valid /trial
    assert (td.k0, td.n) == (k0, n)
    assert [k for k, _ in td.events["/schedule"]] == [k0]
    s = analysis.summarize_trial(td, tau_max=TAU_MAX)
    assert s["samples"] == n and s["complete"]
    assert s["joint_error"]["rms"] == pytest.approx(_rms(e))
    rej = s["rejected"]
    assert rej["/schedule"]["count"] == 4 and rej["/trial"]["count"] == 2
    assert rej["/schedule"]["reasons"]["nonfinite"]["count"] == 2
    assert rej["/schedule"]["reasons"]["out_of_range"]["count"] == 1
    assert rej["/schedule"]["reasons"]["wrong_size"]["count"] == 1
    assert "data[0] (k_from)" in rej["/schedule"]["reasons"]["nonfinite"]["first"]
    assert "data[1] (owner)" in rej["/schedule"]["reasons"]["out_of_range"]["first"]
    assert "data[1] (k0)" in rej["/trial"]["reasons"]["nonfinite"]["first"]
    assert "data[1] (k0)" in rej["/trial"]["reasons"]["out_of_range"]["first"]
    # the same through the runner's entry point (no ValueError -> "0/n samples")
    s2 = analysis.analyse_folder(tmp_path, tmp_path / "bag", {"k0": k0, "n": n}, plots=False)
    assert s2["samples"] == n and s2["rejected"] == rej


def test_stream_rows_of_wrong_size_bad_k_or_outside_the_window_are_rejected(tmp_path):
    k0, n = 7000, 60
    nan = float("nan")
    extra = [("/joint_states", k0 + 3, _cdr_joint_state(k0 + 3, [0.1, 0.2])),   # 2 positions
             ("/tau", k0 + 4, _cdr_array([k0 + 4, 1.0, 2.0], "k,tau1,tau2")),   # 2 values
             ("/e", k0 + 5, _cdr_array([nan, 1.0, 1.0, 1.0])),                  # k is NaN
             ("/e", k0 + 6, _cdr_array([k0 + 6.5, 1.0, 1.0, 1.0])),             # k not integer
             ("/e", k0 + n, _cdr_array([k0 + n + 2, 1.0, 1.0, 1.0])),           # after the window
             ("/e", k0 + 8, _cdr_array([k0 + 8, nan, 1.0, 1.0])),               # e1 is NaN
             ("/q_r", k0 + 9, _cdr_array([k0 + 9, *[float("inf")] * 9]))]
    # the samples whose only row is a bad one are missing: /joint_states k0+3, /e k0+8
    skip = {("/joint_states", 3), ("/e", 8)}
    q_r, e, tau = _write_trial(tmp_path / "bag", k0, n, extra, skip)
    td = analysis.load_bag(tmp_path / "bag")
    s = analysis.summarize_trial(td, tau_max=TAU_MAX)
    keep = np.ones(n, dtype=bool)
    keep[8] = False
    assert s["samples"] == n - 1
    assert s["joint_error"]["rms"] == pytest.approx(_rms(e[keep]))
    assert np.array_equal(td.tau_cmd, tau)              # the 2-value /tau row changed nothing
    assert np.array_equal(td.q_r, q_r)                  # nor the inf /q_r row
    rej = s["rejected"]
    assert rej["/joint_states"]["reasons"]["wrong_size"]["count"] == 1
    assert "position" in rej["/joint_states"]["reasons"]["wrong_size"]["first"]
    assert str(k0 + 3) in rej["/joint_states"]["reasons"]["wrong_size"]["first"]
    assert rej["/tau"]["reasons"]["wrong_size"]["count"] == 1
    assert {r: v["count"] for r, v in rej["/e"]["reasons"].items()} == {
        "bad_k": 2, "outside_window": 1, "nonfinite_value": 1}
    assert "data[1] (e1)" in rej["/e"]["reasons"]["nonfinite_value"]["first"]
    assert rej["/q_r"]["reasons"]["nonfinite_value"]["count"] == 1
    assert s["streams"]["/joint_states"]["missing"] == 1
    assert s["streams"]["/joint_states"]["first_missing"] == k0 + 3
    assert s["streams"]["/e"]["first_missing"] == k0 + 8
    assert s["streams"]["/tau"]["missing"] == 0 and s["streams"]["/q_r"]["missing"] == 0
    assert not s["complete"]


def test_a_duplicated_k_never_replaces_or_averages_the_controllers_row(tmp_path):
    """Another publisher's /tau for a controller-owned sample, after or before the
    controller's row: the sample is ambiguous (left out, reported), never replaced; an
    identical repeat (the controller re-answering a sample) is kept and counted."""
    k0, n = 9000, 40
    q_r, e, tau = _trial_rows(k0, n)
    injected = [100.0, -100.0, 100.0]                   # saturating in every joint
    bag = BagWriter(tmp_path / "bag")
    for topic, t in (("/trial", F64_T), ("/e", F64_T), ("/q_r", F64_T), ("/tau", F64_T),
                     ("/joint_states", JS_T)):
        bag.add_topic(topic, t)
    bag.write("/trial", k0, _cdr_array([1.0, k0, n, 0.0]))
    for i in range(n):
        k = k0 + i
        if i == 7:   # injected before the controller's row
            bag.write("/tau", k, _cdr_array([k, *injected]))
        bag.write("/tau", k, _cdr_array([k, *tau[i]]))
        if i in (5, 30):   # injected after it
            bag.write("/tau", k, _cdr_array([k, *injected]))
        if i == 9:   # the controller's row again, identical
            bag.write("/tau", k, _cdr_array([k, *tau[i]]))
        bag.write("/e", k, _cdr_array([k, *e[i]]))
        if i == 12:
            bag.write("/e", k, _cdr_array([k, 0.5, 0.5, 0.5]))
        bag.write("/q_r", k, _cdr_array([k, *q_r[i], 0, 0, 0, 0, 0, 0]))
        bag.write("/joint_states", k, _cdr_joint_state(k, q_r[i] - e[i]))
    bag.close()
    td = analysis.load_bag(tmp_path / "bag")
    s = analysis.summarize_trial(td, tau_max=TAU_MAX)
    amb = [5, 7, 30]
    ok = np.ones(n, dtype=bool)
    ok[amb] = False
    assert np.array_equal(td.tau_cmd[ok], tau[ok])
    assert np.isnan(td.tau_cmd[amb]).all()
    assert td.tau_cmd[9] == pytest.approx(tau[9])
    assert s["saturation"]["samples"] == 0               # the injected 100 N·m never counted
    d = s["duplicates"]["/tau"]
    assert (d["rows"], d["identical"], d["conflicting"]) == (4, 1, 3)
    assert d["conflicting_k"] == [k0 + i for i in amb]
    assert s["duplicates"]["/e"]["conflicting_k"] == [k0 + 12]
    keep = np.ones(n, dtype=bool)
    keep[12] = False
    assert s["samples"] == n - 1
    assert s["joint_error"]["max"] == pytest.approx(np.abs(e[keep]).max(axis=0))
    assert s["streams"]["/tau"]["missing"] == len(amb) and not s["complete"]


RUNNER_META = {"name": "01_circle_pd", "trial_id": 1, "trajectory": "circle", "feedback": "pd",
               "k_done": 2500, "offset": [0.01, -0.02, 0.03], "start_delay": 500, "margin": 500,
               "namespace": "", "mode": "lockstep", "seed": 4, "duration_s": 0.06,
               "plan_duration_s": 0.06, "status": "finished", "reason": "",
               "wall_time_s": 1.25, "rate_hz": 1800.5, "note": "a note",
               "plant": {"samples": 60, "rejected": 0, "stale": 0, "timeouts": 0,
                         "saturated": 0, "window": [2990, 3070], "mode": "lockstep"}}


@pytest.mark.parametrize("legacy", [False, True])
def test_reanalysis_keeps_every_field_of_the_runner(tmp_path, legacy):
    k0, n = 3000, 60
    _write_trial(tmp_path / "bag", k0, n)
    meta = {**RUNNER_META, "k0": k0, "n": n}
    s1 = analysis.analyse_folder(tmp_path, tmp_path / "bag", meta, plots=False)
    first = json.loads((tmp_path / "summary.json").read_text())
    assert {k: first[k] for k in meta} == meta and s1["complete"]
    if legacy:   # a trial folder written before meta.json existed: summary.json only
        (tmp_path / analysis.META_FILE).unlink()
    assert analysis.main([str(tmp_path), "--no-plots"]) == 0
    again = json.loads((tmp_path / "summary.json").read_text())
    assert again == first
    assert analysis.main([str(tmp_path / "bag"), "--no-plots"]) == 0   # the bag's path
    assert json.loads((tmp_path / "summary.json").read_text()) == first


def test_reanalysis_that_fails_leaves_the_summary_alone(tmp_path, capsys):
    k0, n = 3000, 20
    _write_trial(tmp_path / "bag", k0, n)
    analysis.analyse_folder(tmp_path, tmp_path / "bag", {**RUNNER_META, "k0": k0, "n": n},
                            plots=False)
    before = (tmp_path / "summary.json").read_text()
    (tmp_path / "bag" / "metadata.yaml").write_text("not: [a bag")
    assert analysis.main([str(tmp_path), "--no-plots"]) == 1
    assert (tmp_path / "summary.json").read_text() == before
    assert str(tmp_path) in capsys.readouterr().err


def test_completeness_counts_only_finite_unambiguous_samples_of_the_window(tmp_path):
    k0, n = 4000, 80
    nan = float("nan")
    garbage = [("/e", k0 + 10, _cdr_array([k0 + 10, nan, nan, nan])),       # a NaN /e row
               ("/tau", k0 + 11, _cdr_array([k0 + 11, 1.0])),                # a short /tau
               ("/q_r", k0 - 1, _cdr_array([k0 - 1, *[0.0] * 9])),          # before the window
               ("/joint_states", k0 + 12, _cdr_joint_state(k0 + 12, [0.0, 0.0]))]
    # every sample is there except those whose only row is garbage, and /q_r k0+40, k0+41
    skip = {("/e", 10), ("/tau", 11), ("/joint_states", 12), ("/q_r", 40), ("/q_r", 41)}
    _write_trial(tmp_path / "a", k0, n, garbage, skip)
    c = analysis.completeness(tmp_path / "a", k0, n)
    assert not c["complete"]
    got = {b: (v["held"], v["missing"], v["first_missing"]) for b, v in c["streams"].items()}
    assert got == {"/e": (n - 1, 1, k0 + 10), "/tau": (n - 1, 1, k0 + 11),
                   "/joint_states": (n - 1, 1, k0 + 12), "/q_r": (n - 2, 2, k0 + 40)}
    assert c["rejected"]["/q_r"]["reasons"]["outside_window"]["count"] == 1
    s = analysis.summarize_trial(analysis.load_bag(tmp_path / "a", k0, n), tau_max=TAU_MAX)
    assert s["complete"] is False and s["streams"] == c["streams"]
    # the same garbage beside complete streams: complete; a required stream absent: not
    _write_trial(tmp_path / "b", k0, n, garbage)
    assert analysis.completeness(tmp_path / "b", k0, n)["complete"] is True
    s = analysis.summarize_trial(analysis.load_bag(tmp_path / "b", k0, n), tau_max=TAU_MAX)
    assert s["complete"] is True
    skip_tau = {("/tau", i) for i in range(n)}
    _write_trial(tmp_path / "c", k0, n, skip=skip_tau)
    c = analysis.completeness(tmp_path / "c", k0, n)
    assert c["complete"] is False
    assert c["streams"]["/tau"] == {"rows": 0, "held": 0, "missing": n, "first_missing": k0}


def test_completeness_names_a_bad_window():
    with pytest.raises(ValueError, match=r"n = 0"):
        analysis.completeness("/nonexistent", 10, 0)
    with pytest.raises(ValueError, match=r"k0 = -1"):
        analysis.completeness("/nonexistent", -1, 10)


def test_joint_states_read_from_the_bytes_equal_the_typestore_decoding():
    ts = typestore()
    Time, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    JS = ts.types["sensor_msgs/msg/JointState"]
    cases = [("", list(JOINT_NAMES), [0.1, -0.2, 0.3], [1.0, 2.0, 3.0], [4, 5, 6]),
             ("base_ü", ["a"], [0.5, 0.25], [], []),
             ("x" * 7, [], [], [1.5], [2.5, 3.5, 4.5, 5.5])]
    for frame, names, pos, vel, eff in cases:
        msg = JS(header=H(stamp=Time(sec=12, nanosec=345_000_000), frame_id=frame), name=names,
                 position=np.asarray(pos, float), velocity=np.asarray(vel, float),
                 effort=np.asarray(eff, float))
        raw = bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
        sec, nsec, p, v, f = joint_state_fields(raw)
        assert (sec, nsec) == (12, 345_000_000)
        assert (list(p), list(v), list(f)) == (pos, vel, [float(x) for x in eff])
    with pytest.raises(Exception):
        joint_state_fields(raw[:-8])


def test_nonfinite_velocity_rejects_a_joint_state_an_empty_one_does_not(tmp_path):
    ts = typestore()
    Time, H = ts.types["builtin_interfaces/msg/Time"], ts.types["std_msgs/msg/Header"]
    JS = ts.types["sensor_msgs/msg/JointState"]

    def js(k, vel):
        m = JS(header=H(stamp=Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000), frame_id=""),
               name=list(JOINT_NAMES), position=np.array([0.1, 0.2, 0.3]),
               velocity=np.asarray(vel, float), effort=np.zeros(3))
        return bytes(ts.serialize_cdr(m, "sensor_msgs/msg/JointState"))

    bag = BagWriter(tmp_path / "bag")
    bag.add_topic("/joint_states", JS_T)
    bag.add_topic("/e", F64_T)
    for k in (100, 101, 102):
        bag.write("/e", k, _cdr_array([k, 0.0, 0.0, 0.0]))
    bag.write("/joint_states", 100, js(100, []))
    bag.write("/joint_states", 101, js(101, [0.0, float("nan"), 0.0]))
    bag.write("/joint_states", 102, js(102, [1.0, 2.0, 3.0]))
    bag.close()
    td = analysis.load_bag(tmp_path / "bag")
    assert (td.k0, td.n) == (100, 3)                     # from the /e span: no /trial
    assert td.seen["/joint_states"].tolist() == [True, False, True]
    assert np.isnan(td.arrays["js_qd"][0]).all() and td.arrays["js_qd"][2].tolist() == [1, 2, 3]
    r = td.rejected["/joint_states"]["reasons"]["nonfinite_value"]
    assert r["count"] == 1 and "velocity[1] = NaN" in r["first"] and "101" in r["first"]


def test_ownership_of_the_window_follows_the_schedule_entries(tmp_path):
    """The entry with the largest k_from <= k names the owner; ties: the later entry."""
    k0, n = 6000, 50
    extra = [("/schedule", k0 + 30, _cdr_array([k0 + 30, 1.0])),
             ("/schedule", k0 + 40, _cdr_array([k0 + 40, 2.0])),
             ("/schedule", k0 + 40, _cdr_array([k0 + 40, 1.0]))]
    _write_trial(tmp_path / "bag", k0, n, extra)        # writes [k0, 2] first
    s = analysis.summarize_trial(analysis.load_bag(tmp_path / "bag"), tau_max=TAU_MAX)
    assert s["ownership"] == {"none": 0, "homing": n - 30, "controller": 30,
                              "first_not_controller": k0 + 30, "entries": 4}
    assert analysis.ownership([], k0, n) is None


def test_fields_the_runner_sets_after_the_analysis_survive_a_reanalysis(tmp_path):
    k0, n = 3000, 30
    _write_trial(tmp_path / "bag", k0, n, skip={("/tau", 4)})
    s = analysis.analyse_folder(tmp_path, tmp_path / "bag", {**RUNNER_META, "k0": k0, "n": n},
                                plots=False)
    assert s["complete"] is False and s["status"] == "finished"
    fields = {"status": "incomplete", "reason": f"/tau misses k = {k0 + 4}"}
    s = analysis.update_meta(tmp_path, fields)
    assert {k: s[k] for k in fields} == fields
    assert "incomplete" in (tmp_path / "summary.md").read_text()
    assert analysis.main([str(tmp_path), "--no-plots"]) == 0
    again = json.loads((tmp_path / "summary.json").read_text())
    assert {k: again[k] for k in fields} == fields and again["trial_id"] == RUNNER_META["trial_id"]


def test_a_sample_whose_only_row_is_nan_is_missing_and_the_trial_not_complete(tmp_path):
    k0, n = 2000, 30
    extra = [("/e", k0 + 6, _cdr_array([k0 + 6, float("nan"), 0.0, 0.0]))]
    _write_trial(tmp_path / "bag", k0, n, extra, skip={("/e", 6)})
    s = analysis.summarize_trial(analysis.load_bag(tmp_path / "bag"), tau_max=TAU_MAX)
    assert s["recorded"]["/e"] == n - 1 and s["missing"]["/e"] == [k0 + 6]
    assert s["complete"] is False and s["samples"] == n - 1
