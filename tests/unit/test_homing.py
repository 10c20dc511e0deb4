"""Homing core (rrr_control.homing, docs/method.md §5.3) closed on the plant core, no ROS:
Plant -> JointKalman (no input) -> Homing.step -> Plant.step.

Starts anywhere: true start angles uniform on the whole circle and a random encoder offset
per seed (PlantConfig overrides; plant.yaml's own start ranges lie just above the sensors).
Bounds checked, and why:
- at done ‖e‖ < tol = half a count, i.e. zero counts on every joint (‖e‖ < 1e-5 rad of docs/method.md §5.3);
- true motor angle within one count of home (mod 2π): the reading and the Z-pulse latch are
  quantised on the same count grid, so zero counts leaves |q_motor − home| < 1 count;
- true link angle (joint 1 includes the column twist, which rings after the last
  micro-steps and is invisible to the motor-side encoder) within 3 counts at done, and the
  calibration q_enc + offset within 3 counts of the true link angle. The 20-seed figures
  are in bench/bench_homing.py.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml

from rrr_common.paths import config_path
from rrr_control.estimator import JointKalman
from rrr_control.homing import (DESCRIPTIONS, NO_ROD_JOINT3, PHASE_INDEX, PHASES, Homing,
                                HomingConfig, HomingError)
from rrr_sim.plant import Plant, PlantConfig

HOME = np.array([0.0, -math.pi / 2, 0.0])
COUNT = 1e-5


def wrap(x):
    return (np.asarray(x) + math.pi) % (2 * math.pi) - math.pi


def plant_anywhere(seed: int) -> Plant:
    rng = np.random.default_rng(1000 + seed)
    cfg = PlantConfig.load().with_overrides({
        "initial": {"q_min": [-math.pi] * 3, "q_max": [math.pi] * 3},
        "encoder": {"offset": rng.uniform(-50.0, 50.0, 3).tolist()}})
    return Plant(cfg, seed=seed)


def run(plant: Plant, homing: Homing | None = None, t_max: float = 30.0, after: float = 0.0,
        sensor_mask=(True, True, True), z_mask=(True, True, True), hook=None) -> dict:
    """Close the loop until done + ``after`` s, failed, or t_max. ``hook(k, homing, m)`` may
    return "skip" to leave out the homing step of that sample (a rejected message: the
    previous torque is applied)."""
    h = homing or Homing(HomingConfig())
    if homing is None or h.phase == "idle":
        h.start()
    kf = JointKalman(1e-3, 1e-5, 10.0, delay=2, use_input=False)
    m = plant.measure()
    smask, zmask = np.array(sensor_mask), np.array(z_mask)
    tau = np.zeros(3)
    out = {"k_done": None, "phases": []}
    for _ in range(int(t_max * 1000)):
        _, qd = kf.update(m.q)
        if hook is None or hook(m.k, h, m) != "skip":
            tau = h.step(m.k, m.q, qd, m.homing_sensor & smask, m.z_pulse & zmask,
                         np.where(zmask, m.z_latch, np.nan))
        assert np.all(np.isfinite(tau)), f"non-finite torque at sample {m.k}"
        if not out["phases"] or out["phases"][-1][1] != h.phase:
            out["phases"].append((m.k, h.phase))
        if h.phase == "failed":
            break
        if h.phase == "done":
            if out["k_done"] is None:
                out["k_done"] = m.k
                out["e_done"] = float(np.linalg.norm(h.q_r - m.q))
                out["counts_done"] = np.round((h.q_r - m.q) / COUNT)
                out["motor_done"] = wrap(m.q_true - HOME)
                out["link_done"] = wrap(m.q_link_true - HOME)
                out["cal_done"] = wrap(m.q + h.offset - m.q_link_true)
            if m.k >= out["k_done"] + after * 1000:
                break
        m = plant.step(tau)
    out.update(phase=h.phase, reason=h.reason, homing=h, m=m,
               e_end=float(np.linalg.norm(h.q_r - m.q)))
    return out


def check_homed(r: dict) -> None:
    assert r["phase"] == "done", f"ended {r['phase']}: {r['reason']} ({r['phases']})"
    assert r["e_done"] < 1e-5 and not r["counts_done"].any(), r["counts_done"]
    assert np.all(np.abs(r["motor_done"]) < COUNT), r["motor_done"] / COUNT
    assert np.all(np.abs(r["link_done"]) < 3 * COUNT), r["link_done"] / COUNT
    assert np.all(np.abs(r["cal_done"]) < 3 * COUNT), r["cal_done"] / COUNT


# ---------------------------------------------------------------------- closed loop

@pytest.mark.parametrize("seed", [0, 4, 11])
def test_homes_from_anywhere_to_zero_counts(seed):
    r = run(plant_anywhere(seed), after=0.5)
    check_homed(r)
    assert r["k_done"] * 1e-3 < 12.0  # two turns of search at 2 rad/s + ~2.5 s of holds
    assert r["e_end"] < 1e-5  # done keeps holding: still zero counts 0.5 s later
    order = [p for _, p in r["phases"]]
    assert order == ["search_sensor", "hold_sensor", "search_z", "hold_z", "move_home",
                     "hold_home", "done"]


@pytest.mark.parametrize("load", ["no_rod", "rod_payload"])
def test_homes_every_load_case(load):
    plant = Plant(PlantConfig.load().with_overrides({"robot": {"load": load}}), seed=6)
    r = run(plant, Homing(HomingConfig().for_load(load)))
    check_homed(r)


def test_no_rod_load_takes_joint_3_from_the_table():
    cfg = HomingConfig().for_load("no_rod")
    for name, v in NO_ROD_JOINT3.items():
        assert getattr(cfg, name)[2] == v and np.array_equal(
            getattr(cfg, name)[:2], getattr(HomingConfig(), name)[:2])
    assert HomingConfig().for_load("rod").to_dict() == HomingConfig().to_dict()
    with pytest.raises(HomingError, match="load must be one of"):
        HomingConfig().for_load("anvil")


def test_homes_with_extra_delay_and_missed_commands():
    """A real-time loop whose commands come a sample late, some not at all (the plant
    holds the last command): two samples of extra delay, 10 % of the samples missed."""
    plant = plant_anywhere(3)
    h = Homing(HomingConfig())
    h.start()
    kf = JointKalman(1e-3, 1e-5, 10.0, delay=2, use_input=False)
    rng = np.random.default_rng(0)
    fifo, applied = [np.zeros(3)] * 2, np.zeros(3)
    m = plant.measure()
    for _ in range(30000):
        _, qd = kf.update(m.q)
        fifo.append(h.step(m.k, m.q, qd, m.homing_sensor, m.z_pulse, m.z_latch))
        late = fifo.pop(0)
        if rng.random() >= 0.1:
            applied = late
        if h.phase in ("done", "failed"):
            break
        m = plant.step(applied)
    assert h.phase == "done", h.reason
    assert not np.round((h.q_r - m.q) / COUNT).any()


def test_homes_from_the_packaged_start_range():
    r = run(Plant(PlantConfig.load(), seed=3))
    check_homed(r)


def test_offset_calibrates_the_encoder_to_the_absolute_angle():
    plant = plant_anywhere(7)
    r = run(plant)
    check_homed(r)
    h, m = r["homing"], r["m"]
    # push joint 1 elsewhere (open loop): the offset still calibrates the encoder
    for _ in range(300):
        m = plant.step(np.array([3.0, 0.0, 0.0]))
    for _ in range(700):
        m = plant.step(np.zeros(3))
    assert abs(wrap(m.q_link_true[0] - HOME[0])) > 0.01  # it did move
    np.testing.assert_array_less(np.abs(wrap(m.q + h.offset - m.q_true)), COUNT)


def test_restart_midway_homes_again():
    plant = Plant(PlantConfig.load(), seed=2)
    h = Homing(HomingConfig())
    restarted = []

    def hook(k, homing, m):
        if homing.phase == "move_home" and not restarted:
            restarted.append(k)
            homing.start()  # e.g. ownership regained: from wherever the arm is

    r = run(plant, h, hook=hook)
    assert restarted
    check_homed(r)
    assert [p for _, p in r["phases"]].count("search_sensor") == 2


def test_a_lost_z_pulse_flag_is_found_from_the_latch():
    """The node skips the homing step of a sample whose message was rejected: a Z-pulse
    flag in it is lost, the new latched angle still shows the pulse."""
    skipped = []

    def hook(k, homing, m):
        if homing.phase == "search_z" and m.z_pulse.any() and len(skipped) < 3:
            skipped.append(k)
            return "skip"
        return None

    r = run(Plant(PlantConfig.load(), seed=5), hook=hook)
    assert skipped
    check_homed(r)


# --------------------------------------------------------------------- failure paths

@pytest.mark.parametrize("joint", [1, 2, 3])
def test_no_sensor_fails_naming_the_joint(joint):
    mask = [True, True, True]
    mask[joint - 1] = False
    h = Homing(HomingConfig(search_timeout=2.0))  # the packaged start: near the sensors
    r = run(Plant(PlantConfig.load(), seed=1), h, t_max=4.0, sensor_mask=mask)
    assert r["phase"] == "failed"
    assert f"no sensor detection for joint(s) {joint} " in r["reason"]
    assert "search_timeout" in r["reason"]
    # failed: no torque any more
    assert not h.step(0, np.zeros(3), np.zeros(3), [True] * 3, [False] * 3, [0.0] * 3).any()
    assert not h.active


def test_no_z_pulse_fails_naming_the_joint():
    h = Homing(HomingConfig(search_timeout=2.0))
    r = run(Plant(PlantConfig.load(), seed=1), h, t_max=8.0, z_mask=(True, True, False))
    assert r["phase"] == "failed"
    assert "no Z-pulse for joint(s) 3 " in r["reason"]


def test_hold_timeout_fails_with_the_error():
    # an unreachable tolerance for the sensor hold
    h = Homing(HomingConfig(tol_search=1e-9, hold_timeout=0.5))
    r = run(plant_anywhere(0), h, t_max=15.0)
    assert r["phase"] == "failed"
    assert r["reason"].startswith("hold_sensor: ‖e‖ = ") and "hold_timeout = 0.5 s" in r["reason"]


@pytest.mark.parametrize("over, words", [
    ({"kp": [130.0, -1.0, 50.0]}, "kp of joint 2 must be > 0"),
    ({"kd_hold": [20.0, 15.0, -4.0]}, "kd_hold of joint 3 must be >= 0"),
    ({"search_speed": [2.0, float("nan"), 2.0]}, "search_speed of joint 2 must be finite"),
    ({"delta": [0.0, 0.0]}, "delta must be a number or a list of 3 numbers"),
    ({"home": "down"}, "home must be a number or a list of 3 numbers"),
    ({"tol": 0.0}, "tol must be a finite number > 0"),
    ({"tol": 1e-5}, "tol must be below one encoder count"),
    ({"move_time": float("inf")}, "move_time must be a finite number > 0"),
    ({"settle_samples": 0}, "settle_samples must be a whole number >= 1"),
    ({"stick_samples": 2.5}, "stick_samples must be a whole number >= 1"),
    ({"release_ratio": 1.5}, "release_ratio must be a finite number in (0, 1]"),
    ({"sequential": "yes"}, "sequential must be true or false"),
    ({"gate_tol": True}, "gate_tol must be a finite number > 0"),
    ({"pulse_amp": [0.0, 0.0, -0.01]}, "pulse_amp of joint 3 must be >= 0"),
    ({"kpp": 1.0}, "kpp is not a homing parameter"),
])
def test_bad_config_names_the_parameter_and_joint(over, words):
    with pytest.raises(HomingError) as err:
        HomingConfig.from_dict(over)
    assert words in str(err.value)
    assert err.value.name == next(iter(over))
    if "kpp" not in over:
        with pytest.raises(HomingError, match=err.value.name):  # the constructor validates
            Homing(HomingConfig(**over))


# ------------------------------------------------------------------------ bookkeeping

def test_phases_and_states():
    assert PHASES[0] == "idle" and PHASES[PHASE_INDEX["done"]] == "done"
    h = Homing()
    assert h.phase == "idle" and not h.active and h.phase_index == 0
    assert not h.step(0, np.zeros(3), np.zeros(3), [False] * 3, [False] * 3, [np.nan] * 3).any()
    h.start()
    assert h.active and h.phase_index == PHASE_INDEX["search_sensor"]
    tau = h.step(0, np.full(3, 5.0), np.zeros(3), [False] * 3, [False] * 3, [np.nan] * 3)
    assert h.phase == "search_sensor" and np.all(np.isfinite(tau)) and h.offset is None


def test_config_file_is_the_defaults():
    """HomingConfig is the one home of the homing defaults and their descriptions:
    homing_node declares each field as a parameter with that default and description,
    and config/homing_node.yaml (the user's file, with the reasons) holds exactly the node's
    parameters at their defaults."""
    from rrr_control.homing_node import PARAMS

    declared = {p.name: p for p in PARAMS}
    cfg = HomingConfig().to_dict()
    for name, f in ((f.name, f) for f in dataclasses.fields(HomingConfig)):
        assert declared[name].default == cfg[name], name
        assert declared[name].description == f.metadata["doc"] == DESCRIPTIONS[name], name
    doc = yaml.safe_load(config_path("rrr_control", "homing_node.yaml").read_text())
    params = dict(doc["/**/homing_node"]["ros__parameters"])
    assert set(params) == set(declared), "homing.yaml keys vs homing_node's parameters"
    assert params == {name: p.default for name, p in declared.items()}


def test_delta_is_the_plant_calibration():
    cfg = PlantConfig.load()
    np.testing.assert_allclose(HomingConfig().delta, HOME - cfg.homing_z_angles(), atol=1e-12)
    np.testing.assert_allclose(HomingConfig().home, HOME, atol=0)


# --- the lock-step hand-over (homing_node holds a sample back for the runner's entry) ---------
def test_handover_waits_only_just_before_an_unscheduled_trial():
    from rrr_common.protocol import Schedule
    from rrr_control.homing import HANDOVER_WAIT, handover_pending

    def sched(*k_from):  # entries [k_from, homing]: only their k_from matter here
        return Schedule((k, 1) for k in k_from)

    k0 = 5000
    older = (0, 100)                     # [0, homing], an older entry
    assert not handover_pending(k0 - HANDOVER_WAIT - 1, k0, sched(*older))  # too early
    assert handover_pending(k0 - HANDOVER_WAIT, k0, sched(*older))          # from here: wait
    assert handover_pending(k0 - 1, k0, sched(*older))
    assert not handover_pending(k0, k0, sched(*older))                # k0 passed: no trial
    assert not handover_pending(k0 - 10, None, sched(*older))         # no /trial at all
    assert not handover_pending(k0 - 10, k0, sched(*older, k0))       # [k0, controller] came
    assert not handover_pending(k0 - 10, k0, sched(*older, k0 - 5))   # any entry up to k0
    assert handover_pending(k0 - 10, k0, sched(*older, k0 + 1))       # one after k0: not it
    assert handover_pending(k0 - 10, k0, sched(0, k0 - 20))           # an entry already past


def test_runner_guard_is_below_the_handover_wait():
    from rrr_bringup.trial import GUARD_MAX
    from rrr_control.homing import HANDOVER_WAIT

    # homing holds at k0 - HANDOVER_WAIT, so an accepted trial is never "start_delay too short"
    assert GUARD_MAX < HANDOVER_WAIT


def test_trial_wait_starts_trial_wait_samples_after_an_awaited_done():
    from rrr_control.homing import TRIAL_WAIT, trial_pending

    k_done = 2497
    assert not trial_pending(k_done + TRIAL_WAIT - 1, k_done, -1)   # still answering
    assert trial_pending(k_done + TRIAL_WAIT, k_done, -1)            # from here: wait
    assert trial_pending(k_done + 10 * TRIAL_WAIT, k_done, -1)       # (a late announcement)
    assert not trial_pending(k_done + TRIAL_WAIT, k_done, None)      # nobody awaits
    assert not trial_pending(k_done + TRIAL_WAIT, None, -1)          # not done
    # the runner awaits a done after its last hand-back: an older done is not the one
    assert not trial_pending(k_done + TRIAL_WAIT, k_done, k_done)
    assert trial_pending(k_done + TRIAL_WAIT, k_done, k_done - 1)


def test_start_delay_leaves_room_for_both_halves_of_the_handover():
    """The runner calls k0 = k_done + d late if the plant is past k0 - d//2 when it sees
    the done: homing holds at k_done + TRIAL_WAIT (the plant then stands at most one
    sample further), and the schedule wait must begin after that hold."""
    from rrr_control.homing import HANDOVER_WAIT, TRIAL_WAIT, start_delay_problem

    def fits(d):   # written out from the two conditions, not from the function
        k_done = 1000
        k0 = k_done + d
        plant_at_most = k_done + TRIAL_WAIT + 1
        return plant_at_most <= k0 - d // 2 and k0 - HANDOVER_WAIT > k_done + TRIAL_WAIT

    for d in range(0, 1200):
        assert (start_delay_problem(d) is None) == fits(d), d
    assert start_delay_problem(500) is None                     # the shipped default
    assert "start_delay = 100 samples is too short" in start_delay_problem(100)
