"""Computed-torque controller core: exact model linearises, parameters file round trip."""
import numpy as np
import pytest

from rrr_control.computed_torque import (ComputedTorque, ModelError, load_model_params,
                                         save_model_params)
from rrr_control.estimator import JointKalman
from rrr_control.feedback import PD
from rrr_kinematics import load_description
from rrr_kinematics.dynamics import Dynamics
from rrr_kinematics.regressor import BaseRegressor

from rrr_common.protocol import Ts  # noqa: E402


@pytest.fixture(scope="module")
def reg():
    return BaseRegressor()


def _closed_loop(reg, p_model, n=1500, res=1e-5, delay=0, friction_speed="estimate"):
    """Constant-acceleration steps of the true (pinocchio) dynamics; smooth joint reference."""
    desc = load_description()
    dyn = Dynamics(desc)
    ct = ComputedTorque(reg, p_model, PD(), JointKalman(Ts, res, 10.0, delay=delay), desc.tau_max,
                        friction_speed=friction_speed)
    t = np.arange(n) * Ts
    w = 2 * np.pi * 0.5
    amp = np.array([0.4, 0.3, 0.5])
    q0 = np.array([0.0, -1.0, 1.2])
    Qr = q0 + amp * np.sin(w * t)[:, None]
    QDr = amp * w * np.cos(w * t)[:, None]
    QDDr = -amp * w * w * np.sin(w * t)[:, None]
    q, qd = q0.copy(), amp * w
    ct.reset(q0, qd)
    errs = []
    for k in range(n):
        y = np.round(q / res) * res
        tau = ct.step(y, np.concatenate([Qr[k], QDr[k], QDDr[k]]))
        errs.append(ct.e.copy())
        qdd = dyn.forward_dynamics(q, qd, tau)
        q = q + Ts * qd + 0.5 * Ts * Ts * qdd  # constant acceleration over the sample
        qd = qd + Ts * qdd
    return np.array(errs)


COUNT = 1e-5  # encoder resolution of _closed_loop (res) [rad]


def test_exact_model_tracks_closely(reg):
    e = np.abs(_closed_loop(reg, reg.base_params()))
    t = np.arange(len(e)) * Ts
    settled = t >= 0.2  # start transient: ~6 closed-loop time constants 1/sqrt(kp) = 32 ms
    # All joints reverse at t = 0.5 s and 1.5 s (qd_r ~ cos(pi t)). Away from them (>= 0.2 s,
    # the reversal transient has decayed to < 1 count) the exact model linearises the loop:
    # what is left is encoder quantisation, e = q_r - y holds up to 0.5 count of it directly
    # and the estimator turns it into a little tracking noise. Measured 1.3-1.7 counts over
    # 160 runs with the start moved by 0.01-0.1 count or the model parameters by 1e-6..1e-5
    # relative (each run bit-identical on the OpenBLAS kernels Haswell, Sandybridge, Nehalem,
    # Prescott and with 2 CPU hogs): bound 5 counts, 3x the worst. The whole model 1 % off
    # gives ~40 counts; any one nonzero base parameter 10 % off, 5.5-505 counts.
    away = settled & (np.minimum(np.abs(t - 0.5), np.abs(t - 1.5)) >= 0.2)
    assert e[away].max() < 5 * COUNT, e[away].max() / COUNT
    # At a reversal the model's Coulomb term f_c sign(qd_hat) has the wrong sign for the 0-4
    # samples in which the speed estimate (about +-1 count/ms of quantisation noise) and the
    # true speed differ in sign: torque kicks of up to 2 f_c whose (critically damped)
    # response peaks ~30 ms later. Which samples flip, and so whether the kicks of the three
    # joints add up or cancel, is decided by single encoder counts: the runs above gave
    # 3.2, 6.5-7.0 or 18.4 counts (one flipped count moves it between these). Bound 60
    # counts, 3.3x the worst seen; the whole model 3 % off gives > 120 counts, 10 % > 370.
    assert e[settled].max() < 60 * COUNT, e[settled].max() / COUNT


@pytest.mark.parametrize("scale", [1.0, 1 + 1e-6, 1 + 1e-5])
def test_reference_friction_has_no_reversal_kicks(reg, scale):
    # friction_speed = reference: the model's Coulomb term takes sign(qd_r), which changes
    # where the true speed does (to within the tracking error), so the reversals' torque
    # kicks of the test above are gone and the whole settled trial stays within the
    # quantisation bound (measured 1.37 counts for each scale; estimate: 6.9-18.4 counts).
    e = np.abs(_closed_loop(reg, scale * reg.base_params(), friction_speed="reference"))
    assert e[200:].max() < 5 * COUNT, e[200:].max() / COUNT


def test_reference_friction_is_the_model_coulomb_term_of_qd_r(reg):
    desc = load_description()
    p = reg.base_params()
    f_c = np.array([p[reg.names.index(f"fc{j}")] for j in (1, 2, 3)])
    q, y_prev = np.array([0.3, -0.8, 1.0]), np.array([0.3, -0.8, 1.0])
    ref = np.concatenate([q, [0.5, -0.2, 0.0], [1.0, -2.0, 3.0]])
    taus = {}
    for mode in ("estimate", "reference"):
        ct = ComputedTorque(reg, p, PD(), JointKalman(Ts, 1e-5, delay=0), desc.tau_max,
                            friction_speed=mode)
        ct.reset(y_prev, np.array([-0.1, 0.3, 0.2]))     # estimate's signs differ from q̇_r's
        taus[mode] = ct.step(q, ref)
        qd_hat = ct.qd_hat
    # joints 1, 2 move (the reference's sign), joint 3's reference rests (the estimate's)
    moving = ref[3:6] != 0
    assert list(moving) == [True, True, False] and np.all(np.sign(qd_hat) != np.sign(ref[3:6]))
    np.testing.assert_allclose(taus["reference"] - taus["estimate"],
                               np.where(moving, f_c * (np.sign(ref[3:6]) - np.sign(qd_hat)), 0.0),
                               atol=1e-12)
    with pytest.raises(ModelError, match="friction_speed"):
        ComputedTorque(reg, p, PD(), JointKalman(Ts, 1e-5, delay=0), desc.tau_max,
                       friction_speed="measured")


def test_wrong_model_tracks_worse(reg):
    good = np.max(np.abs(_closed_loop(reg, reg.base_params())[200:]))
    bad = np.max(np.abs(_closed_loop(reg, 0.5 * reg.base_params())[200:]))
    assert bad > 5 * good


def test_torque_equals_inverse_dynamics_at_zero_error(reg):
    desc = load_description()
    ct = ComputedTorque(reg, reg.base_params(), PD(), JointKalman(Ts, 1e-5, delay=0), desc.tau_max)
    q = np.array([0.3, -0.8, 1.0])
    ct.reset(q)
    tau = ct.step(q, np.concatenate([q, np.zeros(3), [1.0, -2.0, 3.0]]))
    np.testing.assert_allclose(tau, Dynamics(desc).inverse_dynamics(q, np.zeros(3), [1.0, -2.0, 3.0]),
                               atol=1e-9)


def test_params_file_round_trip_and_errors(reg, tmp_path):
    p = reg.base_params(load="rod_payload")
    f = tmp_path / "model.yaml"
    save_model_params(f, reg, p, note="test")
    np.testing.assert_array_equal(load_model_params(reg, f), p)
    f.write_text("base_parameters: {foo: 1}\n")
    with pytest.raises(ModelError, match="missing"):
        load_model_params(reg, f)
    with pytest.raises(ModelError, match="cannot read"):
        load_model_params(reg, tmp_path / "nope.yaml")


# ------------------------------------------------------------- model words and files
from rrr_common.protocol import LOAD_CASES  # noqa: E402
from rrr_control.computed_torque import (identified_model_path, read_model_info,  # noqa: E402
                                         resolve_model)


@pytest.mark.parametrize("load", LOAD_CASES)
def test_nominal_and_identified_words(load):
    reg = BaseRegressor(load_description(load=load))
    p, what = resolve_model(reg, "nominal", load)
    np.testing.assert_array_equal(p, reg.base_params(load=load))
    assert what.startswith("nominal") and load in what
    # the packaged identified model of the load: a file of that load, its source stated
    path = identified_model_path(load)
    assert path.name == f"model_identified_{load}.yaml" and path.is_file()
    info = read_model_info(path)
    assert info["load"] == load and info["source"] in ("identified", "nominal")
    p_id, what = resolve_model(reg, "identified", load)
    np.testing.assert_array_equal(p_id, load_model_params(reg, path, load))
    assert str(path) in what and f"source {info['source']}" in what
    if info["source"] == "nominal":  # until rrr-identify --write-packaged replaces it
        np.testing.assert_allclose(p_id, p, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("load", LOAD_CASES)
def test_plant_truth_word_is_the_true_base_parameters(load):
    """plant_truth = K_b pi_true of the packaged plant config (rrr_sim.truth)."""
    from rrr_sim.truth import true_physical_params
    reg = BaseRegressor(load_description(load=load))
    p, what = resolve_model(reg, "plant_truth", load)
    np.testing.assert_allclose(p, reg.base_params(true_physical_params(None, load)),
                               rtol=1e-12, atol=1e-15)
    assert what.startswith("plant_truth")
    # the truth differs from the nominal model (else there is nothing to identify)
    assert np.max(np.abs(p - reg.base_params(load=load))) > 1e-3


def test_model_file_load_source_note_and_its_checks(reg, tmp_path):
    p = reg.base_params(load="rod")
    f = tmp_path / "m.yaml"
    save_model_params(f, reg, p, note="a test", load="rod", source="identified")
    assert read_model_info(f) == {"load": "rod", "source": "identified", "note": "a test"}
    np.testing.assert_array_equal(load_model_params(reg, f, "rod"), p)
    np.testing.assert_array_equal(resolve_model(reg, str(f), "rod")[0], p)
    with pytest.raises(ModelError, match=r"m.yaml: the file models load 'rod', the controller's "
                                         r"load is 'no_rod'"):
        resolve_model(reg, str(f), "no_rod")
    text = f.read_text()
    f.write_text(text.replace("load: rod", "load: heavy"))
    with pytest.raises(ModelError, match=r"load = 'heavy' is not one of"):
        load_model_params(reg, f, "rod")
    f.write_text(text.replace("source: identified", "source: 3"))
    with pytest.raises(ModelError, match=r"source must be text"):
        load_model_params(reg, f, "rod")
    with pytest.raises(ModelError, match=r"is empty"):
        resolve_model(reg, "", "rod")
    with pytest.raises(ModelError, match=r"load 'big' is not one of"):
        resolve_model(reg, "nominal", "big")
    with pytest.raises(ModelError, match=r"need 21 finite"):
        save_model_params(f, reg, np.full(reg.m, np.nan))


@pytest.mark.parametrize("load", LOAD_CASES)
def test_mass_matrix_check_against_crba_and_a_negative_inertia(load, tmp_path):
    """mass_matrix_problem: the nominal model passes; with its inertial parameters negated
    (D -> -D: D is linear in them) it is refused, and the eigenvalue it reports is minus
    the largest eigenvalue of pinocchio's D(q) (Dynamics, another algorithm: CRBA) over the
    same grid; a model file with such parameters is refused when loaded."""
    import re
    from rrr_control.computed_torque import MASS_MATRIX_GRID, mass_matrix_problem, save_model_params
    reg = BaseRegressor(load=load)
    dyn = Dynamics(load=load)
    p = reg.base_params(load=load)
    assert mass_matrix_problem(reg, p) is None
    friction = np.array([n.startswith("fc") or n in ("b1", "b2", "b3") for n in reg.names])
    bad = np.where(friction, p, -p)
    problem = mass_matrix_problem(reg, bad)
    assert problem and "not positive definite" in problem, problem
    a = np.linspace(-np.pi, np.pi, MASS_MATRIX_GRID, endpoint=False)
    lam_max = max(np.linalg.eigvalsh(dyn.D(np.array([0.0, q2, q3]))).max() for q2 in a for q3 in a)
    reported = float(re.search(r"smallest eigenvalue (\S+) kg", problem).group(1))
    assert reported == pytest.approx(-lam_max, rel=1e-3), (reported, lam_max)
    f = tmp_path / "bad.yaml"
    save_model_params(f, reg, bad, load=load)
    with pytest.raises(ModelError, match="not positive definite"):
        load_model_params(reg, f, load=load)
