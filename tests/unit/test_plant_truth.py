"""The plant's truth (rrr_sim.truth, plant.yaml truth) and motor cogging (docs/method.md §7.1, §7.2).

Expectations are computed here independently of the code under test: the parallel-axis
theorem by hand for a link's parts, pinocchio's RNEA on the plant's own model, the ripple
formula from the config's numbers, energy conservation of a conservative torque.
"""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from rrr_kinematics.description import load_description, urdf
from rrr_kinematics.dynamics import PARAM_NAMES, physical_params
from rrr_kinematics.regressor import BaseRegressor, sample_states
from rrr_sim.plant import Plant, PlantConfig, PlantConfigError
from rrr_sim.plant_config import EFFECTS, TRUTH_LINKS
from rrr_sim.plant_model import build_plant_model
from rrr_sim.truth import (nominal_truth, true_base_params, true_description,
                           true_physical_params)

from rrr_common.protocol import LOAD_CASES
from rrr_common.protocol import Ts as TS  # noqa: E402
OFF = {e: False for e in EFFECTS}


@pytest.fixture(scope="module")
def reg():
    return BaseRegressor()


def _nominal_cfg(d=None) -> PlantConfig:
    cfg = PlantConfig.from_dict(d or {})
    return cfg.with_overrides(nominal_truth(cfg))


def _inertias_equal(a: pin.Model, b: pin.Model):
    assert a.nbodies == b.nbodies
    for ia, ib in zip(a.inertias, b.inertias):
        assert ia.mass == ib.mass
        np.testing.assert_array_equal(ia.lever, ib.lever)
        np.testing.assert_array_equal(ia.inertia, ib.inertia)


# --------------------------------------------------------------------------------- truth

@pytest.mark.parametrize("load", LOAD_CASES)
def test_zero_deviations_give_robot_yaml_bit_exactly(load):
    cfg = _nominal_cfg({"robot": {"load": load}})
    rigid = Plant(cfg.with_overrides({"effects": {"flexibility": False}}))
    _inertias_equal(rigid.pm.model, pin.buildModelFromXML(urdf(load_description(), load)))
    # with the column flexibility: the same model as built from robot.yaml itself (split of
    # link 1, spring and damper from the same reference posture)
    flex = Plant(cfg)
    old = build_plant_model(load_description(load=load), load, cfg)
    _inertias_equal(flex.pm.model, old.model)
    assert flex.pm.stiffness == old.stiffness and flex.pm.damping == old.damping
    np.testing.assert_array_equal(true_physical_params(cfg)[:30],
                                  physical_params(load_description(), load)[:30])


def test_the_plant_is_built_from_the_truth_and_differs_from_robot_yaml():
    plant = Plant(PlantConfig.from_dict({"effects": {"flexibility": False}}))
    _inertias_equal(plant.pm.model, pin.buildModelFromXML(urdf(true_description(), "rod")))
    nominal = pin.buildModelFromXML(urdf(load_description(), "rod"))
    for i in (1, 2, 3):
        assert plant.pm.model.inertias[i].mass != nominal.inertias[i].mass


def test_truth_applies_the_documented_deviations():
    cfg = PlantConfig.load()
    truth = cfg.to_dict()["truth"]
    nom, tru = load_description(), true_description(cfg)
    n_parts = 0
    for link, pn, pt in zip(TRUTH_LINKS, nom.links, tru.links):
        for a, b in zip(pn, pt):
            dev = truth[link][a.name]
            n_parts += 1
            assert a.name == b.name and a.loads == b.loads
            assert b.mass == pytest.approx(a.mass * dev["mass_factor"], rel=1e-15)
            np.testing.assert_allclose(b.com - a.com, dev["com_shift"], atol=1e-15)
            np.testing.assert_allclose(np.diag(b.inertia), np.diag(a.inertia) * dev["inertia_factor"],
                                       rtol=1e-15)
            prod = [b.inertia[0, 1] - a.inertia[0, 1], b.inertia[0, 2] - a.inertia[0, 2],
                    b.inertia[1, 2] - a.inertia[1, 2]]
            np.testing.assert_allclose(prod, dev["inertia_products"], atol=1e-15)
            np.testing.assert_array_equal(b.inertia, b.inertia.T)
            ev = np.linalg.eigvalsh(b.inertia)
            assert ev.min() > 0 and 2 * ev.max() <= ev.sum()  # a physical rigid body
            # the sizes the config documents: weighed masses (rod, payload) within 1 %,
            # the others within 10 %; inertias within 10-30 %; com shifts below 3 cm
            lim = 0.01 if a.name in ("rod", "payload") else 0.10
            assert abs(dev["mass_factor"] - 1) <= lim
            assert np.all(np.abs(np.asarray(dev["inertia_factor"]) - 1) <= 0.30 + 1e-12)
            assert np.linalg.norm(dev["com_shift"]) < 0.03
            assert dev != {"mass_factor": 1.0, "com_shift": [0.0] * 3,
                           "inertia_factor": [1.0] * 3, "inertia_products": [0.0] * 3}
    assert n_parts == 6
    np.testing.assert_array_equal(tru.f_c, cfg.friction.f_c)
    np.testing.assert_array_equal(tru.b, cfg.friction.b)


def test_true_physical_params_by_the_parallel_axis_theorem():
    """Link 2 (beam + motor3) by hand: each true part's inertia moved to the link frame's
    origin, I_o = sum (I_c + m (|c|^2 1 - c c^T)), in pinocchio's parameter order."""
    cfg = PlantConfig.load()
    truth = cfg.to_dict()["truth"]["link2"]
    parts = {p.name: p for p in load_description().links[1]}
    m_tot, first, I_o = 0.0, np.zeros(3), np.zeros((3, 3))
    for name in ("beam", "motor3"):
        p, dev = parts[name], truth[name]
        m = p.mass * dev["mass_factor"]
        c = p.com + np.asarray(dev["com_shift"])
        Ic = p.inertia.copy()
        Ic[np.diag_indices(3)] *= dev["inertia_factor"]
        ixy, ixz, iyz = dev["inertia_products"]
        Ic += np.array([[0, ixy, ixz], [ixy, 0, iyz], [ixz, iyz, 0]])
        m_tot += m
        first += m * c
        I_o += Ic + m * (c @ c * np.eye(3) - np.outer(c, c))
    expect = [m_tot, *first, I_o[0, 0], I_o[0, 1], I_o[1, 1], I_o[0, 2], I_o[1, 2], I_o[2, 2]]
    for load in LOAD_CASES:
        pi = true_physical_params(cfg, load)
        assert PARAM_NAMES[10:20] == ("m2", "mx2", "my2", "mz2", "Ixx2", "Ixy2", "Iyy2", "Ixz2",
                                      "Iyz2", "Izz2")
        np.testing.assert_allclose(pi[10:20], expect, rtol=1e-13, atol=1e-16)
        np.testing.assert_array_equal(pi[30:33], cfg.friction.f_c)
        np.testing.assert_array_equal(pi[33:36], cfg.friction.b)
    # the load changes link 3 only: the payload's true mass
    d = true_physical_params(cfg, "rod_payload") - true_physical_params(cfg, "rod")
    assert d[20] == pytest.approx(0.45 * cfg.to_dict()["truth"]["link3"]["payload"]["mass_factor"])
    assert np.all(d[:20] == 0)


def test_true_base_params_reproduce_the_plants_inverse_dynamics(reg):
    for load in ("rod", "rod_payload"):
        cfg = PlantConfig.from_dict({"robot": {"load": load}, "effects": {"flexibility": False}})
        model = Plant(cfg).pm.model
        data = model.createData()
        p = true_base_params(reg, cfg)
        fc, b = cfg.friction.f_c, cfg.friction.b
        Q, QD, QDD = sample_states(50, seed=11)
        for q, qd, qdd in zip(Q, QD, QDD):
            tau = pin.rnea(model, data, q, qd, qdd) + fc * np.sign(qd) + b * qd
            np.testing.assert_allclose(reg.R(q, qd, qdd) @ p, tau, rtol=0, atol=1e-10)


def test_truth_makes_nominally_zero_base_params_nonzero(reg):
    p_nom, p_true = reg.base_params(), true_base_params(reg)
    zero = [n for n, v in zip(reg.names, p_nom) if v == 0.0]
    assert {"my2", "my3", "Ixy2", "Iyz2", "Ixy3", "Iyz3"} <= set(zero)
    for n in zero:
        k = reg.names.index(n)
        assert abs(p_true[k]) > 1e-4 * np.max(np.abs(p_true[:15])), n
    rel = np.abs(p_true - p_nom)[p_nom != 0] / np.abs(p_nom[p_nom != 0])
    assert np.all(rel > 0.01) and np.all(rel < 0.3)  # a CAD model's error, not a new robot


@pytest.mark.parametrize("override, key", [
    ({"truth": {"link2": {"beam": {"mass_factor": 0.0}}}}, "truth.link2.beam.mass_factor must be > 0"),
    ({"truth": {"link2": {"beam": {"massfactor": 1.0}}}}, "truth.link2.beam.massfactor is not a known key"),
    ({"truth": {"link3": {"rod": {"com_shift": [0.0, 0.0]}}}}, "truth.link3.rod.com_shift must be a list of 3"),
    ({"truth": {"link4": {}}}, "truth.link4 is not a known key"),
    ({"truth": {"link1": {"column": 1.0}}}, "truth.link1.column must be a mapping"),
    ({"cogging": {"orders": [[2, 4], [2], [2]]}}, "cogging.weights[0] must have one entry per order"),
    ({"cogging": {"orders": [[0, 8, 16], [2, 6, 12], [2, 4, 8]]}}, "cogging.orders[0][0] must be >= 1"),
    ({"cogging": {"amplitude_fraction": [0.02, -0.01, 0.02]}}, "cogging.amplitude_fraction[1] must be >= 0"),
    ({"cogging": {"weights": [[0, 0, 0], [1, 1, 1], [1, 1, 1]]}}, "cogging.weights[0] must not all be 0"),
    ({"cogging": {"phase": [[0, 0], [0, 0, 0], [0, 0, 0]]}}, "cogging.phase[0] must have one entry"),
])
def test_bad_truth_or_cogging_config_names_the_key(override, key):
    with pytest.raises(PlantConfigError) as exc:
        PlantConfig.from_dict(override)
    assert key in str(exc.value)


@pytest.mark.parametrize("override, key", [
    ({"link2": {"beam": {"inertia_factor": [1.0, 1.0, 20.0]}}}, "truth.link2.beam: the true inertia"),
    ({"link1": {"column": {"inertia_products": [0.3, 0.0, 0.0]}}}, "truth.link1.column: the true inertia"),
    ({"link2": {"bracket": {"mass_factor": 1.0, "com_shift": [0, 0, 0], "inertia_factor": [1, 1, 1],
                            "inertia_products": [0, 0, 0]}}}, "truth.link2.bracket is not a part of link2"),
])
def test_unphysical_or_unknown_true_part_is_an_error_naming_it(override, key):
    cfg = PlantConfig.from_dict({"truth": override})  # shapes fine: physics checked on use
    for build in (lambda: true_description(cfg), lambda: Plant(cfg)):
        with pytest.raises(PlantConfigError) as exc:
            build()
        assert key in str(exc.value)


def test_start_box_is_held_by_static_friction_with_truth_and_cogging():
    """The config's promise (plant.yaml initial): anywhere in [q_min, q_max] the true gravity
    and the ripple stay within the static friction, so the arm stays put with the motors off."""
    cfg = PlantConfig.load()
    plant = Plant(cfg.with_overrides({"effects": {"flexibility": False}}))
    model, data = plant.pm.model, plant.pm.model.createData()
    grid = [np.linspace(lo, hi, n) for lo, hi, n in zip(cfg.initial.q_min, cfg.initial.q_max, (4, 40, 13))]
    worst = np.zeros(3)
    for q1 in grid[0]:
        for q2 in grid[1]:
            for q3 in grid[2]:
                q = np.array([q1, q2, q3])
                net = plant.cogging_torque(q) - pin.computeGeneralizedGravity(model, data, q)
                worst = np.maximum(worst, np.abs(net) / cfg.friction.f_s)
    assert np.all(worst < 0.95), worst
    # and in the simulation (all effects on): no joint moves over 1 s from rest
    for seed in range(6):
        p = Plant(cfg, seed=seed)
        q0 = p.measure().q_true.copy()
        for _ in range(1000):
            m = p.step(np.zeros(3))
        np.testing.assert_array_equal(m.q_true, q0)


# ------------------------------------------------------------------------------- cogging

def _hand_ripple(cfg: PlantConfig, theta) -> np.ndarray:
    c = cfg.to_dict()["cogging"]
    tau_nom = load_description().tau_max
    out = np.zeros(3)
    for i in range(3):
        w = np.array(c["weights"][i], dtype=float)
        amp = c["amplitude_fraction"][i] * tau_nom[i] * w / w.sum()
        for a, n, ph in zip(amp, c["orders"][i], c["phase"][i]):
            out[i] += a * math.sin(n * theta[i] + ph)
    return out


def test_cogging_law_is_the_configured_harmonics():
    cfg = PlantConfig.load()
    plant = Plant(cfg)
    rng = np.random.default_rng(4)
    for _ in range(20):
        th = rng.uniform(-10, 10, 3)
        np.testing.assert_allclose(plant.cogging_torque(th), _hand_ripple(cfg, th), rtol=0, atol=1e-13)
    # periodic in the motor angle with the lowest common period 2 pi / gcd(orders)
    th = rng.uniform(-3, 3, 3)
    for i, orders in enumerate(cfg.cogging.orders):
        period = 2 * math.pi / math.gcd(*orders)
        shifted = th.copy()
        shifted[i] += period
        assert plant.cogging_torque(shifted)[i] == pytest.approx(plant.cogging_torque(th)[i], abs=1e-12)
    # the knob: the sum of the harmonic amplitudes is amplitude_fraction x the nominal torque
    for i, harmonics in enumerate(plant.cogging_harmonics):
        total = sum(a for _, a, _ in harmonics)
        assert total == pytest.approx(cfg.cogging.amplitude_fraction[i] * load_description().tau_max[i])
        assert min(n for n, _, _ in harmonics) >= 2  # no once-per-revolution (gravity-like) term
    off = Plant(cfg.with_overrides({"effects": {"cogging": False}}))
    np.testing.assert_array_equal(off.cogging_torque(th), np.zeros(3))
    zero = Plant(cfg.with_overrides({"cogging": {"amplitude_fraction": [0.0, 0.0, 0.0]}}))
    np.testing.assert_array_equal(zero.cogging_torque(th), np.zeros(3))
    with pytest.raises(ValueError, match="theta_motor"):
        plant.cogging_torque([0.0, np.nan, 0.0])


def test_cogging_accelerates_the_arm_from_rest_and_is_not_in_the_measured_torque():
    """From rest with zero command: qd after one sample = Ts M^-1 tau_cog(q0) + O(Ts^2),
    on the motor side; Measurement.tau stays the command (0)."""
    q0 = np.array([0.3, -0.4, 1.1])
    cfg = PlantConfig.from_dict({"effects": {**OFF, "cogging": True}, "initial": {"q": q0.tolist()}})
    plant = Plant(cfg)
    model = plant.pm.model
    M = pin.crba(model, model.createData(), q0)
    M = np.triu(M) + np.triu(M, 1).T
    expect = TS * np.linalg.solve(M, _hand_ripple(cfg, q0))
    m = plant.step(np.zeros(3))
    np.testing.assert_array_equal(m.tau, np.zeros(3))
    np.testing.assert_allclose(m.qd_true, expect, rtol=2e-3)
    assert np.all(np.abs(expect) > 1e-5)
    # off: nothing moves
    still = Plant(cfg.with_overrides({"effects": {"cogging": False}})).step(np.zeros(3))
    np.testing.assert_array_equal(still.qd_true, np.zeros(3))


def test_cogging_acts_after_saturation_and_delay():
    """A saturated, delayed command: the ripple still adds (physics, not command)."""
    q0 = [0.3, -0.4, 1.1]
    base = {"effects": {**OFF, "saturation": True, "delay": True}, "initial": {"q": q0}}
    runs = {}
    for cog in (False, True):
        plant = Plant(PlantConfig.from_dict({**base, "effects": {**base["effects"], "cogging": cog}}))
        ms = [plant.step([100.0, -50.0, 20.0]) for _ in range(5)]
        runs[cog] = ms
        assert plant.saturation_count == 5
        np.testing.assert_array_equal(ms[-1].tau, [60.0, -30.0, 15.0])  # the clipped command
        np.testing.assert_array_equal(ms[1].tau, [0.0, 0.0, 0.0])  # delay 2: not yet applied
    # during the delay only the ripple acts; afterwards both differ by it
    assert np.all(runs[False][1].qd_true == 0) and np.all(runs[True][1].qd_true != 0)
    assert np.all(runs[True][-1].qd_true != runs[False][-1].qd_true)


def test_cogging_is_conservative_energy_check():
    """Cogging is -dU/dtheta of U = sum A/n cos(n theta + phase): with everything else off
    (no gravity, friction, flexibility) and zero torque, KE + U stays constant while KE
    itself swings (RK4 with the ripple in every stage). The arm is launched by a pulse."""
    cfg = PlantConfig.from_dict({"effects": {**OFF, "cogging": True},
                                 "cogging": {"amplitude_fraction": [0.05, 0.05, 0.05]},
                                 "initial": {"q": [0.2, 0.4, -0.3]}})
    plant = Plant(cfg)
    model = plant.pm.model
    data = model.createData()

    def energy():
        q, v = plant.state()
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        U = sum(a / n * math.cos(n * q[i] + ph)
                 for i, h in enumerate(plant.cogging_harmonics) for n, a, ph in h)
        return 0.5 * v @ M @ v, U

    for _ in range(50):
        plant.step([4.0, 2.0, 1.0])
    E = []
    for _ in range(2000):
        plant.step(np.zeros(3))
        E.append(energy())
    E = np.array(E)
    total = E.sum(axis=1)
    assert np.ptp(E[:, 0]) > 0.05 * E[0, 0]  # the ripple does real work on the arm
    assert np.ptp(total) < 1e-6 * np.ptp(E[:, 0])
