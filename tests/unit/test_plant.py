"""The simulated plant (rrr_sim.plant, docs/method.md §7). Expectations are derived independently of the
plant's code: scipy solve_ivp on pinocchio's ABA, finite-difference linearisations built
here, the docs/method.md §2.3 closed-form kinematics, and the config's own numbers.

Accuracy report (what chose integration.method = rk4, substeps = 1; see test names):
- all effects off: max |q - solve_ivp(DOP853, 1e-12)| ~ 4e-8 rad over 1.5 s of a vigorous
  torque profile (Heun at 1 substep: 1e-3 rad, at 4 substeps: 8e-5 rad);
- all effects on, PD tracking with reversals: 1 vs 16 substeps differ by < 5e-5 rad (a few
  encoder counts; friction stick/slip events are resolved to the step, first order);
- the 28 Hz mode: the simulated impulse response matches the linearisation to < 1 %.
"""
from __future__ import annotations

import math
import subprocess
import sys
import textwrap

import numpy as np
import pinocchio as pin
import pytest
import yaml
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete

from rrr_kinematics.description import load_description, urdf
from rrr_sim.plant import Measurement, Plant, PlantConfig, PlantConfigError, frf, linearize
from rrr_sim.plant_config import EFFECTS, default_config_path
from rrr_sim.truth import true_description

from rrr_common.protocol import Ts as TS  # noqa: E402
OFF = {e: False for e in EFFECTS}
HOME = np.array([0.0, -math.pi / 2, 0.0])
PITCH = 2 * math.pi / 60


def make(d=None, seed=0) -> Plant:
    return Plant(PlantConfig.from_dict(d or {}), seed=seed)


def quiet(**effects) -> dict:
    """All effects on except the random ones, plus overrides."""
    return {"effects": {"disturbance": False, "random_start": False, **effects}}


# ------------------------------------------------------------------------- configuration

def test_packaged_config_loads_and_round_trips():
    cfg = PlantConfig.load()
    assert cfg.Ts == TS and cfg.delay_samples == 2
    assert all(cfg.effect(e) for e in EFFECTS)
    again = PlantConfig.from_dict(cfg.to_dict())
    assert again.to_dict() == cfg.to_dict()
    assert yaml.safe_load(default_config_path().read_text())["flexibility"]["frequency_hz"] == 28.0
    assert np.allclose(cfg.encoder.resolution, 1e-5) and cfg.encoder.z_per_rev == 60


@pytest.mark.parametrize("override, key", [
    ({"flexibility": {"frequency_hz": 0.0}}, "flexibility.frequency_hz must be > 0"),
    ({"flexibility": {"frequency_hz": "fast"}}, "flexibility.frequency_hz must be a number"),
    ({"effects": {"gravityy": True}}, "effects.gravityy"),
    ({"effects": {"delay": "yes"}}, "effects.delay"),
    ({"encoder": {"resolution": [1e-5, 1e-5]}}, "encoder.resolution"),
    ({"encoder": {"resolution": [1e-5, 0.0, 1e-5]}}, "encoder.resolution[1]"),
    ({"friction": {"f_s": [1.9, 0.5, 0.46]}}, "friction.f_s[1]"),
    ({"integration": {"method": "euler"}}, "integration.method"),
    ({"integration": {"substeps": 0}}, "integration.substeps"),
    ({"delay_samples": -1}, "delay_samples"),
    ({"delay_samples": 1.5}, "delay_samples"),
    ({"initial": {"q": [0.0, "a", 0.0]}}, "initial.q[1]"),
    ({"initial": {"q_min": [1.0, 0.0, 0.0], "q_max": [0.0, 0.0, 0.0]}}, "initial.q_min[0]"),
    ({"homing_sensor": {"width": [0.2, 0.03, 0.03]}}, "homing_sensor.width[0]"),
    ({"robot": {"load": "anvil"}}, "robot.load"),
    ({"Ts": True}, "Ts"),
    ({"Ts": 0.002}, "Ts must be <= 0.001"),  # the graph's Ts (rrr_common.protocol)
    ({"tip_sensor": 3}, "tip_sensor must be a mapping"),
    ({"nonsense": 1}, "nonsense is not a known key"),
])
def test_bad_config_names_the_key(override, key):
    with pytest.raises(PlantConfigError) as err:
        PlantConfig.from_dict(override)
    assert key in str(err.value)
    assert isinstance(err.value, ValueError)


def test_impossible_motor_side_inertia_is_a_config_error():
    with pytest.raises(PlantConfigError, match="flexibility.motor_side_inertia"):
        make({"flexibility": {"motor_side_inertia": 0.5}})


def test_load_merges_a_partial_file(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("effects: {disturbance: false}\ndelay_samples: 3\n")
    cfg = PlantConfig.load(path)
    assert cfg.delay_samples == 3 and not cfg.effect("disturbance") and cfg.effect("friction")
    bad = tmp_path / "bad.yaml"
    bad.write_text("encoder: {offset: [0, 0]}\n")
    with pytest.raises(PlantConfigError, match=r"bad.yaml: encoder.offset"):
        PlantConfig.load(bad)
    with pytest.raises(PlantConfigError, match="cannot read"):
        PlantConfig.load(tmp_path / "missing.yaml")


def test_core_does_not_import_rclpy():
    code = "import sys, rrr_sim.plant; assert 'rclpy' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


# ----------------------------------------------------------------------- rigid dynamics

def _aba_reference(model, q0, torques):
    data = model.createData()
    x = np.r_[q0, np.zeros(3)]
    out = [x]
    for tau in torques:
        sol = solve_ivp(lambda t, y: np.concatenate([y[3:], pin.aba(model, data, y[:3], y[3:], tau)]),
                        (0.0, TS), x, method="DOP853", rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
        out.append(x)
    return np.array(out)


def _profile(n):
    t = np.arange(n) * TS
    return np.stack([3 * np.sin(2 * np.pi * 0.9 * t), 2.0 + 6 * np.sin(2 * np.pi * 1.3 * t),
                     np.cos(2 * np.pi * 1.7 * t)], axis=1)


@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize("method, substeps, tol", [("rk4", 1, 2e-7), ("heun", 4, 3e-4)])
def test_all_effects_off_is_pinocchio_aba(gravity, method, substeps, tol):
    q0 = np.array([0.2, -1.2, 0.5])
    model = pin.buildModelFromXML(urdf(true_description(), "rod"))  # the plant's true arm
    if not gravity:
        model.gravity = pin.Motion.Zero()
    torques = _profile(1500)
    ref = _aba_reference(model, q0, torques)
    plant = make({"effects": {**OFF, "gravity": gravity}, "initial": {"q": q0.tolist()},
                  "integration": {"method": method, "substeps": substeps}}, seed=7)
    got = [np.r_[plant.measure().q_true, plant.measure().qd_true]]
    for k, tau in enumerate(torques):
        m = plant.step(tau)
        assert m.k == k + 1 and m.t == pytest.approx((k + 1) * TS)
        np.testing.assert_array_equal(m.tau, tau)  # no delay, no saturation
        np.testing.assert_array_equal(m.q, m.q_true - q0)  # no quantisation, offset 0
        got.append(np.r_[m.q_true, m.qd_true])
    got = np.array(got)
    assert np.ptp(ref[:, :3], axis=0).min() > 1.0  # a real motion, not a near-rest
    assert np.abs(got[:, :3] - ref[:, :3]).max() < tol
    assert np.abs(got[:, 3:] - ref[:, 3:]).max() < 20 * tol


def test_flexible_model_rigid_limit_is_the_true_model():
    plant = make()
    pm = plant.pm
    assert pm.nv == 4 and pm.twist == 1 and pm.enc == (0, 2, 3)
    rigid = pin.buildModelFromXML(urdf(true_description(), "rod"))  # robot.yaml + truth
    rd, fd = rigid.createData(), pm.model.createData()
    rng = np.random.default_rng(3)
    idx = np.ix_(pm.enc, pm.enc)
    for _ in range(10):
        q = rng.uniform(-math.pi, math.pi, 3)
        M3 = pin.crba(rigid, rd, q)
        M4 = pin.crba(pm.model, fd, pm.full_q(q))
        M3, M4 = np.triu(M3) + np.triu(M3, 1).T, np.triu(M4) + np.triu(M4, 1).T
        np.testing.assert_allclose(M4[idx], M3, atol=1e-12)
        g3 = pin.computeGeneralizedGravity(rigid, rd, q)
        g4 = pin.computeGeneralizedGravity(pm.model, fd, pm.full_q(q))
        np.testing.assert_allclose(g4[list(pm.enc)], g3, atol=1e-12)
        assert abs(g4[pm.twist]) < 1e-12  # vertical axis: no gravity on the twist


# ------------------------------------------------------------------- flexibility, FRFs

def _fd_linearize(plant, q, eps=1e-6):
    """Finite differences of the continuous smooth dynamics, built here from the config."""
    pm, cfg = plant.pm, plant.cfg
    model = pm.model
    data = model.createData()
    enc, tw = list(pm.enc), pm.twist
    b = np.asarray(cfg.friction.b)
    x0 = np.zeros(8)
    x0[enc] = q
    u0 = pin.rnea(model, data, x0[:4], np.zeros(4), np.zeros(4))[enc]  # gravity compensation

    def f(x, u):
        qq, vv = x[:4], x[4:]
        Q = np.zeros(4)
        Q[enc] = u0 + u - b * vv[enc]
        Q[tw] = -pm.stiffness * qq[tw] - pm.damping * vv[tw]
        return np.concatenate([vv, pin.aba(model, data, qq, vv, Q)])

    A = np.zeros((8, 8))
    B = np.zeros((8, 3))
    for j in range(8):
        dx = np.zeros(8)
        dx[j] = eps
        A[:, j] = (f(x0 + dx, np.zeros(3)) - f(x0 - dx, np.zeros(3))) / (2 * eps)
    for j in range(3):
        du = np.zeros(3)
        du[j] = eps
        B[:, j] = (f(x0, du) - f(x0, -du)) / (2 * eps)
    C = np.zeros((3, 8))
    C[[0, 1, 2], enc] = 1.0
    return A, B, C


def _g11(A, B, C, f_hz):
    w = 2 * np.pi * f_hz
    return np.array([(C[0] @ np.linalg.solve(1j * wi * np.eye(len(A)) - A, B[:, 0])) for wi in w])


def _peak(G, f_hz, fmin=5.0):
    """Frequency of the largest |G| w^2 (the resonance above the double integrator)."""
    mag = np.abs(G) * (2 * np.pi * f_hz) ** 2
    mag[f_hz < fmin] = 0.0
    return f_hz[np.argmax(mag)]


def test_joint1_resonance_near_28hz_and_moves_with_posture():
    plant = make()
    f = np.arange(1.0, 100.0, 0.01)
    peaks = {}
    for name, q in {"reference": (0, 0, math.pi / 2), "stretched": (0, 0, 0),
                    "folded": (0, 0, math.pi)}.items():
        A, B, C = _fd_linearize(plant, np.array(q, dtype=float))
        G = _g11(A, B, C, f)
        peaks[name] = _peak(G, f)
        assert 25.0 <= peaks[name] <= 31.0, (name, peaks[name])
        # the plant's own (analytic) linearisation and FRF agree with the finite differences
        Ga = plant.frf(q, f)[:, 0, 0]
        np.testing.assert_allclose(np.abs(Ga), np.abs(G), rtol=1e-4)
    assert abs(peaks["reference"] - 28.0) < 0.3
    assert abs(peaks["stretched"] - peaks["folded"]) > 0.5  # moves with q2, q3
    # below the resonance joint 1 is a double integrator with the rigid D11 (4 Hz: above the
    # pendulum modes, below the anti-resonance ~11 Hz)
    rigid = pin.buildModelFromXML(urdf(true_description(), "rod"))
    D11 = pin.crba(rigid, rigid.createData(), np.zeros(3))[0, 0]
    G4 = plant.frf((0, 0, 0), [2.0])[0, 0, 0]
    assert abs(1 / (abs(G4) * (2 * np.pi * 2.0) ** 2) / D11 - 1) < 0.05


def test_reference_mode_is_the_configured_frequency_and_damping():
    plant = make()
    pm = plant.pm
    q = pm.full_q(np.array([0.0, 0.0, math.pi / 2]))
    M = pin.crba(pm.model, pm.model.createData(), q)
    M = np.triu(M) + np.triu(M, 1).T
    K = np.zeros((4, 4))
    K[1, 1] = pm.stiffness
    w2 = np.linalg.eigvals(np.linalg.solve(M, K)).real.max()
    assert math.sqrt(w2) / (2 * math.pi) == pytest.approx(28.0, rel=1e-9)
    m_modal = 1 / np.linalg.inv(M)[1, 1]
    assert pm.damping / (2 * math.sqrt(pm.stiffness * m_modal)) == pytest.approx(0.03, rel=1e-9)


def test_simulated_impulse_response_matches_linearisation():
    """The integrator reproduces the ~28 Hz mode: plant vs the exactly discretised linear
    model after a small torque pulse, compared on the oscillation (the response minus its
    rigid-body drift). RK4 at 1 substep: ~0.1 %; Heun at 1 substep would be ~6 %."""
    d = {"effects": {**OFF, "flexibility": True}, "initial": {"q": [0.0, 0.0, math.pi / 2]}}
    plant = make(d)
    A, B, C, D = plant.linearize([0.0, 0.0, math.pi / 2])
    Ad, Bd, Cd, _, _ = cont2discrete((A, B, C, D), TS, method="zoh")
    x = np.zeros(A.shape[0])
    q0 = plant.measure().q[0]
    sim, lin = [], []
    for k in range(600):
        tau = np.array([0.5, 0.0, 0.0]) if k == 0 else np.zeros(3)
        sim.append(plant.step(tau).q[0] - q0)
        x = Ad @ x + Bd @ tau
        lin.append((Cd @ x)[0])
    sim, lin = np.array(sim), np.array(lin)
    t = np.arange(600)
    drift = np.polyval(np.polyfit(t[300:], lin[300:], 1), t)  # the mode has decayed by then
    osc = np.abs(lin - drift)[:100].max()
    assert osc > 1e-6
    assert np.abs(sim - lin).max() < 0.01 * osc


def test_locked_joints_and_function_api():
    A, B, C, D = linearize([0.0, 0.0, 0.0])
    assert A.shape == (8, 8) and B.shape == (8, 3) and C.shape == (3, 8) and D.shape == (3, 3)
    A, B, C, D = linearize([0.0, 0.0, 0.0], locked=(1, 2))
    assert A.shape == (4, 4) and not C[1:].any()
    f = np.arange(5.0, 100.0, 0.01)
    # upper arm vertical: the free shoulder couples with the twist (mode ~50 Hz); with joints
    # 2, 3 held (friction, stiff control) it is back near 28 Hz
    free = _peak(frf([0.0, math.pi / 2, 0.0], f)[:, 0, 0], f)
    held = _peak(frf([0.0, math.pi / 2, 0.0], f, locked=(1, 2))[:, 0, 0], f)
    assert free > 40.0 and 25.0 <= held <= 32.0
    rigid = PlantConfig.from_dict({"effects": {"flexibility": False}})
    assert linearize([0.0, 0.0, 0.0], rigid)[0].shape == (6, 6)


def test_base_mode_resonance_does_not_move():
    """The stator-on-a-spring alternative: with motor torque internal the mode is the base's."""
    plant = make({"flexibility": {"mode": "base"}})
    assert plant.pm.twist == 0 and plant.pm.enc == (1, 2, 3)
    f = np.arange(5.0, 100.0, 0.01)
    a = _peak(plant.frf((0, 0, 0), f)[:, 0, 0], f)
    b = _peak(plant.frf((0, 0, math.pi), f)[:, 0, 0], f)
    assert abs(a - b) < 0.05 and abs(a - 28.0) < 0.5


# ------------------------------------------------------------------------- torque path

@pytest.mark.parametrize("delay", [0, 2])
def test_delay_first_changes_the_angle_at_k_plus_delay_plus_1(delay):
    d = {"delay_samples": delay}  # all effects on, disturbance included (same seed twice)
    k0, n = 10, 30
    runs = []
    for step in (0.0, 5.0):
        plant = make(d, seed=3)
        ms = [plant.measure()]
        for k in range(n):
            ms.append(plant.step(np.array([0.0, 0.0, step if k >= k0 else 0.0])))
        runs.append(ms)
    q_diff = [k for k in range(n + 1) if not np.array_equal(runs[0][k].q, runs[1][k].q)]
    tau_diff = [k for k in range(n + 1) if not np.array_equal(runs[0][k].tau, runs[1][k].tau)]
    assert q_diff[0] == k0 + delay + 1
    assert tau_diff[0] == k0 + delay + 1 and runs[1][k0 + delay + 1].tau[2] == 5.0


def test_saturation_clips_and_counts():
    plant = make({"delay_samples": 0, **quiet()})
    m = plant.step([100.0, -50.0, 15.0])
    np.testing.assert_array_equal(m.tau, [60.0, -30.0, 15.0])
    assert plant.saturation_count == 1
    plant.step([1.0, 2.0, -15.0])
    assert plant.saturation_count == 1
    plant.step([0.0, 0.0, -15.5])
    plant.step([0.0, 30.1, 0.0])
    assert plant.saturation_count == 3
    p2 = make({"delay_samples": 0, "saturation": {"tau_max": [10.0, 10.0, 10.0]}})
    np.testing.assert_array_equal(p2.step([20.0, -20.0, 5.0]).tau, [10.0, -10.0, 5.0])
    p3 = make({"delay_samples": 0, "effects": {"saturation": False}})
    np.testing.assert_array_equal(p3.step([100.0, 0.0, 0.0]).tau, [100.0, 0.0, 0.0])
    assert p3.saturation_count == 0


@pytest.mark.parametrize("bad", [[1.0, 2.0], [[1.0], [2.0], [3.0]], [1.0, 2.0, 3.0, 4.0], 1.0,
                                 [0.0, float("nan"), 0.0], [float("inf"), 0.0, 0.0], "abc",
                                 None, [0.0, "x", 0.0]])
def test_bad_tau_raises_and_leaves_the_state(bad):
    plant = make()
    plant.step([0.1, 0.2, 0.3])
    q, v = plant.state()
    with pytest.raises(ValueError):
        plant.step(bad)
    assert plant.k == 1
    q2, v2 = plant.state()
    np.testing.assert_array_equal(q, q2)
    np.testing.assert_array_equal(v, v2)
    assert np.all(np.isfinite(plant.step([0.0, 0.0, 0.0]).q_true))


# ---------------------------------------------------------------------------- encoders

def test_encoder_reads_offset_at_power_up_whatever_the_true_angle():
    cfg = PlantConfig.from_dict({"encoder": {"offset": [0.1, -0.2, 0.3]}})
    starts = []
    for seed in range(4):
        m = Plant(cfg, seed=seed).measure()
        np.testing.assert_array_equal(m.q, [0.1, -0.2, 0.3])
        np.testing.assert_array_equal(m.counts, [0, 0, 0])
        assert m.counts.dtype == np.int64 and m.k == 0 and m.t == 0.0
        assert np.all(m.q_true >= cfg.initial.q_min) and np.all(m.q_true <= cfg.initial.q_max)
        starts.append(m.q_true)
    assert len({tuple(s) for s in starts}) == 4  # unknown: different per seed


def _slow_sweep(plant, joint, speed, n, kp=40.0):
    """Drive one joint at a constant speed with a velocity loop on the true speed (test only)."""
    ms = [plant.measure()]
    integ = 0.0
    g = np.array([1.0, 0.5, 0.2])
    hold = ms[0].q_true.copy()
    for _ in range(n):
        m = ms[-1]
        e = speed - m.qd_true[joint]
        integ += e * TS
        # hold the other joints at their start (friction alone does not: the true links 2
        # and 3 are heavier than robot.yaml's, rrr_sim.truth)
        tau = -g * 20 * m.qd_true - g * 1000 * (m.q_true - hold)
        tau[joint] = kp * e + 400 * integ
        ms.append(plant.step(tau))
    return ms


def test_quantisation_step_is_the_resolution():
    for res in (1e-5, 2e-4):
        d = {**quiet(random_start=True), "delay_samples": 0,
             "encoder": {"resolution": [res] * 3, "offset": [0.5, 0.0, 0.0]}}
        plant = make(d, seed=2)
        q0 = plant.measure().q_true.copy()
        ms = _slow_sweep(plant, 2, 0.005, 1500)
        q = np.array([m.q for m in ms])
        qt = np.array([m.q_true for m in ms])
        c = np.array([m.counts for m in ms])
        off = np.array([0.5, 0.0, 0.0])
        np.testing.assert_allclose(q, off + c * res, atol=1e-12)
        assert np.all(np.abs((q - off) - (qt - q0)) < res + 1e-12)
        steps = np.abs(np.diff(q[:, 2]))
        steps = steps[steps > 0.5 * res]
        assert steps.size > 10 and steps.min() == pytest.approx(res, rel=1e-6)
        assert np.allclose(steps / res, np.round(steps / res), atol=1e-6)
    # off: the reading is continuous
    plant = make({**quiet(quantisation=False), "delay_samples": 0})
    ms = _slow_sweep(plant, 2, 0.05, 200)
    q = ms[-1].q[2] / 1e-5
    assert abs(q - round(q)) > 1e-6


def test_z_pulses_every_6_degrees_and_latch_is_exact():
    d = {**quiet(random_start=True), "delay_samples": 0}
    plant = make(d, seed=5)
    z_phase = plant.cfg.encoder.z_phase
    th0 = plant.measure().q_true.copy()
    res = 1e-5
    ms = _slow_sweep(plant, 2, 0.6, 1200)
    ms = ms + _slow_sweep(plant, 2, -0.6, 1200)[1:]
    assert np.all(np.isnan(ms[0].z_latch))
    latches = []
    crossings = 0
    for a, b in zip(ms[:-1], ms[1:]):
        lo, hi = sorted((a.q_true[2], b.q_true[2]))
        n = np.arange(math.ceil((lo - z_phase[2]) / PITCH), math.floor((hi - z_phase[2]) / PITCH) + 1)
        crossed = n.size > 0 and not (lo == hi)
        assert bool(b.z_pulse[2]) == crossed
        assert not b.z_pulse[0] and not b.z_pulse[1]
        if crossed:
            crossings += 1
            angle = z_phase[2] + n[-1 if b.q_true[2] > a.q_true[2] else 0] * PITCH
            assert abs(b.z_latch[2] - (angle - th0[2])) < res  # quantised exact crossing
            latches.append((round((angle - z_phase[2]) / PITCH), b.z_latch[2]))
        else:
            np.testing.assert_array_equal(b.z_latch[2], a.z_latch[2])
    assert crossings >= 10
    by_pulse = {}
    for n, val in latches:
        by_pulse.setdefault(n, []).append(val)
    assert any(len(v) >= 2 for v in by_pulse.values())  # pulses passed both ways
    assert all(len(set(v)) == 1 for v in by_pulse.values())  # same pulse, same latched count
    vals = np.array(sorted(v[0] for v in by_pulse.values()))
    np.testing.assert_allclose(vals / res, np.round(vals / res), atol=1e-6)  # on the count grid
    assert np.all(np.abs(np.diff(vals) - PITCH) <= res + 1e-12)  # every 6 degrees


def test_homing_sensors_windows_and_link1_gate():
    plant = make(quiet())
    hs = plant.cfg.homing_sensor
    c, w, gate = np.asarray(hs.centre), np.asarray(hs.width), hs.link1_gate

    def seen(q):
        return plant.reset(q0=q).homing_sensor.tolist()

    assert seen(c) == [True, True, True]
    assert seen(c + 2 * math.pi * np.array([1, -1, 2])) == [True, True, True]  # mod 2 pi
    assert seen(c + [0, w[1] / 2 + 1e-3, 0]) == [True, False, True]
    assert seen(c + [0, 0, -w[2] / 2 - 1e-3]) == [True, True, False]
    assert seen(c + [0, w[1] / 2 - 1e-3, -w[2] / 2 + 1e-3]) == [True, True, True]
    assert seen(c + [w[0] / 2 + 0.01, 0, 0]) == [False, True, True]   # inside the gate only
    assert seen(c + [gate / 2 + 1e-3, 0, 0]) == [False, False, False]  # 2, 3 masked
    assert seen(c + [math.pi, 0, 0]) == [False, False, False]


def test_homing_geometry_documented_in_plant_yaml():
    cfg = PlantConfig.load()
    delta = np.array([0.0437, 0.0281, 0.0619])
    np.testing.assert_allclose(cfg.homing_z_angles(), HOME - delta, atol=1e-12)
    hs = cfg.homing_sensor
    upper = np.asarray(hs.centre) + np.asarray(hs.width) / 2
    lower = upper - np.asarray(hs.width)
    z = cfg.homing_z_angles()
    assert np.all(lower > z) and np.all(upper < z + PITCH)  # between two Z-pulses
    np.testing.assert_allclose(upper - z, PITCH / 2, atol=1e-9)
    # the default start lies above each sensor, less than a turn away, for a negative move
    assert np.all(np.asarray(cfg.initial.q_min) > upper)
    assert np.all(np.asarray(cfg.initial.q_max) < upper + 1.0)


# ------------------------------------------------------------------------------ friction

def _joint1_only(extra=None):
    d = {"effects": {**OFF, "friction": True, "stribeck": True}, "initial": {"q": [0.0, 0.0, 0.0]}}
    for k, v in (extra or {}).items():
        d.setdefault(k, {}).update(v)
    return make(d)


def test_sticks_below_breakaway_and_slides_above():
    fs = PlantConfig.load().friction.f_s
    plant = _joint1_only()
    q0 = plant.measure().q_true.copy()
    for _ in range(500):
        m = plant.step([0.95 * fs[0], 0.95 * fs[1], -0.95 * fs[2]])
    np.testing.assert_array_equal(m.q_true, q0)  # exactly, no creep
    np.testing.assert_array_equal(m.qd_true, 0.0)
    plant = _joint1_only()
    for _ in range(100):
        m = plant.step([1.05 * fs[0], 0.0, 0.0])
    assert m.qd_true[0] > 1e-3 and m.q_true[0] > q0[0]


def _friction_law(fr, i, v):
    return (fr.f_c[i] + (fr.f_s[i] - fr.f_c[i]) * math.exp(-(v / fr.v_s[i]) ** 2)) + fr.b[i] * v


@pytest.mark.parametrize("v_target", [0.01, 0.02, 0.3])
def test_sliding_friction_is_stribeck_coulomb_viscous(v_target):
    """Mean torque needed to turn joint 1 at constant speed equals the configured law; at low
    speed it is well above what a Coulomb + viscous model gives (docs/method.md §7)."""
    plant = _joint1_only()
    fr = plant.cfg.friction
    ms = _slow_sweep(plant, 0, v_target, 3000, kp=300.0)
    tail = ms[-1000:]
    assert np.allclose([m.qd_true[0] for m in tail], v_target, atol=2e-3 * max(1, v_target / 0.1))
    tau = np.mean([m.tau[0] for m in tail])
    assert tau == pytest.approx(_friction_law(fr, 0, v_target), rel=0.01)
    if v_target < fr.v_s[0]:
        assert tau > 1.2 * (fr.f_c[0] + fr.b[0] * v_target)


def test_default_power_up_is_held_by_friction():
    for seed in range(3):
        plant = make({}, seed=seed)  # all effects on: gravity, disturbance, flexibility
        m0 = plant.measure()
        for _ in range(1000):
            m = plant.step(np.zeros(3))
        np.testing.assert_array_equal(m.q, m0.q)
        np.testing.assert_array_equal(m.q_true, m0.q_true)
    assert plant.friction_fallbacks == 0


# ------------------------------------------------------------------- closed-loop accuracy

def _pd_run(substeps, n=2000):
    d = {**quiet(quantisation=False), "integration": {"substeps": substeps},
         "initial": {"q": [0.3, -1.52, 0.03]}}
    plant = make(d)
    m = plant.measure()
    q0 = m.q_true.copy()
    amp, fq = np.array([0.3, 0.4, 0.5]), np.array([0.7, 0.9, 1.1])
    out = []
    for k in range(n):
        t = k * TS
        r = q0 + amp * np.sin(2 * np.pi * fq * t)
        rd = amp * 2 * np.pi * fq * np.cos(2 * np.pi * fq * t)
        g = plant.equilibrium(q0 + m.q)[1]
        tau = np.array([0.45, 0.15, 0.05]) * (1000 * (r - q0 - m.q) + 63 * (rd - m.qd_true)) + g
        m = plant.step(tau)
        out.append(m.q_true)
    return np.array(out)


def test_one_substep_is_accurate_in_closed_loop():
    ref, one = _pd_run(16), _pd_run(1)
    count = 1e-5  # encoder resolution (plant.yaml; test_packaged_config_loads_and_round_trips)
    # Requirement: the default 1 substep per sample stays within 10 encoder counts of a
    # 16-substep run through friction reversals and stick/slip under PD tracking. The
    # difference is integration error, not amplified round-off: the 1-substep error is
    # first order (friction events resolved to the step; vs 64 substeps: 1 -> 4.7e-5,
    # 2 -> 2.0e-5, 4 -> 1.5e-5 rad). Measured 4.570e-5 on the OpenBLAS kernels Haswell,
    # Sandybridge, Nehalem, Prescott (Haswell's trajectories differ from the others' in the
    # last bits; the max agrees to 4 digits) and with 2 CPU hogs; seeds do not enter (no
    # random effects: seeds 0, 1, 3, 7 bit-identical); 4.35e-5..4.68e-5 with the start moved
    # by 1-100 counts (50 starts). The 5.3e-5 headroom is > 15x that spread. Fails if the
    # friction impulse's position update is dropped (6.5e-4).
    assert np.abs(ref - one).max() < 10 * count


# -------------------------------------------------------------------------- randomness

def _trajectory(plant, n=300):
    rows = []
    for k in range(n):
        m = plant.step(np.array([2.0 * math.sin(k / 40), 1.0, -0.3]))
        rows.append(np.r_[m.q, m.q_true, m.qd_true, m.tip_true, plant.tau_disturbance])
    return np.array(rows)


def test_same_seed_is_bit_identical_different_seed_differs():
    cfg = PlantConfig.load()
    a = _trajectory(Plant(cfg, seed=11))
    b = _trajectory(Plant(cfg, seed=11))
    np.testing.assert_array_equal(a, b)
    p = Plant(cfg, seed=12)
    c = _trajectory(p)
    assert not np.array_equal(a, c)
    p.reset(seed=11)
    np.testing.assert_array_equal(_trajectory(p), a)
    # same start, different seeds: the disturbances alone make the runs differ
    fixed = cfg.with_overrides({"initial": {"q": [0.3, -1.53, 0.03]}})
    x, y = _trajectory(Plant(fixed, seed=1)), _trajectory(Plant(fixed, seed=2))
    assert not np.array_equal(x[:, 3:6], y[:, 3:6])
    assert np.abs(x[:, 3:6] - y[:, 3:6]).max() < 1e-2  # small disturbances


def test_no_randomness_means_no_seed_dependence():
    cfg = PlantConfig.from_dict({"effects": {**OFF, "gravity": True, "friction": True,
                                             "flexibility": True}})
    np.testing.assert_array_equal(_trajectory(Plant(cfg, seed=1)), _trajectory(Plant(cfg, seed=99)))
    cfg = PlantConfig.from_dict(quiet())
    np.testing.assert_array_equal(_trajectory(Plant(cfg, seed=1)), _trajectory(Plant(cfg, seed=99)))


def test_disturbance_level_and_bandwidth():
    d = {"effects": {**OFF, "disturbance": True}}
    plant = make(d, seed=4)
    cfg = plant.cfg
    w = np.array([plant.step(np.zeros(3)) and plant.tau_disturbance for _ in range(20000)])
    np.testing.assert_allclose(w.std(axis=0), cfg.disturbance.torque_std, rtol=0.1)
    a = math.exp(-2 * math.pi * cfg.disturbance.bandwidth_hz * TS)
    r1 = [np.corrcoef(w[:-1, i], w[1:, i])[0, 1] for i in range(3)]
    np.testing.assert_allclose(r1, a, atol=0.02)
    np.testing.assert_array_equal(make({"effects": OFF}).tau_disturbance, 0.0)


def test_reset_returns_to_sample_zero():
    plant = make({}, seed=8)
    m0 = plant.measure()
    assert isinstance(m0, Measurement) and plant.k == 0 and plant.t == 0.0
    for _ in range(50):
        plant.step([1.0, 0.0, 0.0])
    assert plant.k == 50 and plant.t == pytest.approx(0.05)
    m = plant.reset(seed=8)
    assert plant.k == 0 and plant.saturation_count == 0
    np.testing.assert_array_equal(m.q_true, m0.q_true)
    assert plant.measure() is m
    m2 = plant.reset()  # continues the random stream: a new unknown start
    assert not np.array_equal(m2.q_true, m0.q_true)
    np.testing.assert_array_equal(m2.q, [0.0, 0.0, 0.0])


# ------------------------------------------------------------------------------- tip

def _spec_fk(q, a2=0.2, a3=0.415, d1=0.56, o=0.259):
    rho = a3 * math.cos(q[1] + q[2]) + a2 * math.cos(q[1])
    return np.array([math.cos(q[0]) * rho + o * math.sin(q[0]),
                     math.sin(q[0]) * rho - o * math.cos(q[0]),
                     a3 * math.sin(q[1] + q[2]) + a2 * math.sin(q[1]) + d1])


def test_tip_sensor_is_kinematics_plus_rod_bending():
    d = {**quiet(flexibility=False), "delay_samples": 0, "initial": {"q": [0.4, -0.3, 1.2]}}
    plant = make({**d, "tip_sensor": {"compliance": 0.0}})
    m = plant.measure()
    np.testing.assert_allclose(m.tip_true, _spec_fk(m.q_link_true), atol=1e-12)
    kin = pin.buildModelFromXML(urdf(load_description(), "rod"))
    kd = kin.createData()
    pin.framesForwardKinematics(kin, kd, m.q_link_true)
    np.testing.assert_allclose(m.tip_true, kd.oMf[kin.getFrameId("tip")].translation, atol=1e-12)
    comp = 2.5e-5
    plant = make({**d, "tip_sensor": {"compliance": comp}})
    m = plant.step([0.0, 0.0, 4.0])
    eps = 1e-7
    dp = (_spec_fk(m.q_link_true + [0, 0, eps]) - _spec_fk(m.q_link_true - [0, 0, eps])) / (2 * eps)
    expect = _spec_fk(m.q_link_true) - comp * 4.0 * dp / np.linalg.norm(dp)
    np.testing.assert_allclose(m.tip_true, expect, atol=1e-9)
    assert make({"effects": {"tip_sensor": False}}).measure().tip_true is None


def test_flexibility_shows_in_link_angle_not_encoder():
    plant = make({**quiet(), "delay_samples": 0})
    for _ in range(20):
        m = plant.step([5.0, 0.0, 0.0])
    twist = m.q_link_true[0] - m.q_true[0]
    assert 1e-5 < abs(twist) < 1e-2
    np.testing.assert_array_equal(m.q_link_true[1:], m.q_true[1:])
    assert isinstance(plant.state()[0], np.ndarray) and plant.state()[0].shape == (4,)


def test_measurement_shared_arrays_are_read_only():
    m = make().measure()
    for arr in (m.z_pulse, m.z_latch):
        with pytest.raises(ValueError):
            arr[0] = 1
    m.q[0] = 1.0  # fresh arrays are writable


def test_docstring_example_runs():
    code = textwrap.dedent("""
        import numpy as np
        from rrr_sim.plant import Plant, PlantConfig
        plant = Plant(PlantConfig.load(), seed=0)
        m0 = plant.measure()
        m1 = plant.step(np.zeros(3))
        assert m1.k == 1
    """)
    subprocess.run([sys.executable, "-c", code], check=True)
