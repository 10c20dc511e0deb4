"""H∞ joint controllers (docs/method.md §5.2): stored controllers, margins, re-derivation, sign, config errors."""
import dataclasses
import warnings

import numpy as np
import pytest

import rrr_control.hinf.compare
import rrr_control.hinf.config
import rrr_control.hinf.metrics
import rrr_control.hinf.model
import rrr_control.hinf.synthesis
from rrr_bringup import hinf_design, hinf_plant_check
from rrr_control import hinf
from rrr_control.feedback import DiscreteSISO

ct = pytest.importorskip("control")
from rrr_common.protocol import Ts  # noqa: E402


@pytest.fixture(scope="module")
def stored():
    return hinf.config.load_controllers()


@pytest.fixture(scope="module")
def results():
    return hinf.config.load_results()


@pytest.fixture(scope="module")
def settings():
    return hinf.config.load_settings()


@pytest.fixture(scope="module")
def designs(settings):
    return {j: hinf.synthesis.synthesize(j, settings[j][1], settings[j][0]) for j in hinf.JOINTS}


def _ss(ctl):
    A, B, C, D = ctl
    n = A.shape[0]
    return ct.ss(A, B.reshape(n, 1), C.reshape(1, n), [[D]], Ts)


def _simulate_double_integrator(ctl, n, r=0.0, d=0.0, delay=2, sign=1.0):
    """Joint as a double integrator, command applied `delay` samples late (docs/method.md §2, §7).

    w_k = sign·K e_k computed by DiscreteSISO from e_k = r − q_k; the acceleration acting
    over [k, k+1)·Ts is w_{k−delay} + d. Returns e (n,).
    """
    fb = DiscreteSISO([ctl] * 3)
    q = qd = 0.0
    pending = [0.0] * delay
    E = np.empty(n)
    for k in range(n):
        e = r - q
        E[k] = e
        w = sign * fb.step(np.full(3, e))[0]
        pending.append(w)
        a = pending.pop(0) + d
        q, qd = q + Ts * qd + 0.5 * Ts * Ts * a, qd + Ts * a
        if not np.isfinite(q) or abs(q) > 1e6:
            E[k:] = np.inf
            break
    return E


# ----------------------------------------------------------------------------- the design model

def test_discrete_plant_delay_convention():
    # impulse of w at k = 0 first shows in q at k = 3 (two samples of delay + ZOH)
    Pd = hinf.model.discrete_plant(2)
    _, y = ct.impulse_response(Pd, T=np.arange(8) * Ts)
    y = np.asarray(y).reshape(-1) * Ts  # impulse_response scales discrete impulses by 1/Ts
    assert np.all(np.abs(y[:3]) < 1e-15)
    assert y[3] == pytest.approx(Ts * Ts / 2, rel=1e-9)
    assert y[4] == pytest.approx(3 * Ts * Ts / 2, rel=1e-9)


def test_joint1_flexibility_resonance_and_antiresonance():
    m = hinf.model.default_settings()[1][0]
    P = hinf.model._flex_tf(m.flex_hz, m.flex_ratio, m.flex_zeta)
    fp = np.abs(P.poles()) / (2 * np.pi)
    fz = np.abs(P.zeros()) / (2 * np.pi)
    assert fp == pytest.approx([m.flex_hz] * 2, rel=1e-9)
    assert fz == pytest.approx([m.flex_hz / np.sqrt(m.flex_ratio)] * 2, rel=1e-9)
    assert abs(P(0)) == pytest.approx(1.0)              # rigid at low frequency
    assert abs(P(2j * np.pi * 1e4)) == pytest.approx(m.flex_ratio, rel=1e-3)  # motor only, high f


@pytest.mark.parametrize("joint", hinf.JOINTS)
def test_pole_shift_does_not_change_frf_above_0p1hz(joint):
    f = np.logspace(-1, np.log10(500), 400)
    s = 2j * np.pi * f
    P0 = hinf.model.design_model(joint, shift=0.0)(s)
    P1 = hinf.model.design_model(joint)(s)
    rel = np.abs(P1 / P0 - 1)
    assert np.max(rel) < 0.01
    assert np.max(rel[f >= 1.0]) < 1e-3
    # and it is a shift: the design model has no poles on the imaginary axis
    assert np.max(hinf.model.design_model(joint).poles().real) < 0


def test_plain_mixsyn_needs_the_shift():
    # docs/method.md §8: mixsyn on the pure double integrator fails (imaginary-axis poles)
    m, w = hinf.model.default_settings()[2]
    plain = dataclasses.replace(w, wd=0.0, gamma_rel=1.0)
    with pytest.raises(hinf.HinfError, match="joint 2"):
        hinf.synthesis.synthesize(2, plain, dataclasses.replace(m, pole_shift=0.0))


def test_plain_mixsyn_cancels_the_plant_poles_input_disturbance_channel_does_not():
    m, w = hinf.model.default_settings()[2]
    eps = m.pole_shift
    plain = hinf.synthesis.synthesize(2, dataclasses.replace(w, wd=0.0, gamma_rel=1.0), m)
    ours = hinf.synthesis.synthesize(2, w, m)
    # plain S/KS/T: controller zeros sit on the plant poles at -eps ...
    assert np.min(np.abs(plain.K_full.zeros() + eps)) < 5 * eps
    # ... so the closed loop keeps a mode of time constant ~1/eps (or drifts unstable)
    assert plain.metrics["rho"] > 1 - Ts / 10.0
    # with the input-disturbance weight: no cancellation, slowest mode well below 1 s
    assert np.min(np.abs(ours.K_full.zeros() + eps)) > 100 * eps
    assert -Ts / np.log(ours.metrics["rho"]) < 1.0


# ----------------------------------------------------------------------------- stored controllers

@pytest.mark.parametrize("joint", hinf.JOINTS)
def test_stored_controller_stabilises_discrete_loop(stored, joint):
    Kd = _ss(stored[joint - 1])
    plants = [hinf.model.discrete_plant(joint)]
    plants += [hinf.model.discrete_plant(joint, **kw) for kw in hinf.model.family(joint)]
    for Pd in plants:
        cl = ct.feedback(Pd * Kd, 1)  # negative feedback, w = K e
        assert np.max(np.abs(cl.poles())) < 1.0
    # the opposite sign is unstable: the test can tell the conventions apart
    assert np.max(np.abs(ct.feedback(plants[0] * Kd, -1).poles())) > 1.0
    # the controller itself is stable (Tustin of a stable continuous controller)
    assert np.max(np.abs(np.linalg.eigvals(stored[joint - 1][0]))) < 1.0


# the design's requirements (docs/hinf.md, "Tuning for the task"): nominal lower bounds per
# joint: GM [dB], PM [deg], modulus margin (|S| peak <= 6.9 dB), crossover band [Hz]. The
# crossover band is where the tracking error of the writing task is at most the PD's
# (joint 1 at 3.8 Hz gave 4.5x the PD's RMS)
BOUNDS = {1: (9.0, 28.0, 0.5, (5.5, 8.0)), 2: (15.0, 30.0, 0.5, (7.5, 11.0)),
          3: (15.0, 30.0, 0.5, (7.5, 11.0))}


@pytest.mark.parametrize("joint", hinf.JOINTS)
def test_stored_controller_margins(stored, joint):
    gm, pm, mm, (f_lo, f_hi) = BOUNDS[joint]
    m, robust = hinf.metrics.analyse(joint, _ss(stored[joint - 1]))
    assert m["stable"]
    assert m["gm_db"] >= gm
    assert m["pm_deg"] >= pm
    assert m["modulus_margin"] >= mm
    assert m["gm_low_db"] >= 6.0  # conditionally stable (integral action): gain decrease margin
    assert f_lo <= m["fc_hz"] <= f_hi
    assert m["bw_hz"] > m["fc_hz"]
    if joint == 1:
        # worst case over the posture family of the torsion mode
        # worst case over the model's ratio family and the measured modes (docs/hinf.md)
        assert robust["stable"] and robust["n"] == 3 * (5 + len(hinf.model.MEASURED_MODES_J1))
        assert robust["pm_deg"] >= 25.0
        assert robust["gm_db"] >= 6.0
        assert robust["modulus_margin"] >= 0.45
    else:
        assert robust is None


def test_hinf_is_more_robust_than_pd_on_joint1(stored):
    # the source's PD on the same joint-1 family: barely stable; the H-inf controller is not
    _, pd_worst = hinf.metrics.analyse(1, hinf.metrics.pd_controller())
    _, hinf_worst = hinf.metrics.analyse(1, _ss(stored[0]))
    assert pd_worst["modulus_margin"] < 0.2
    assert hinf_worst["modulus_margin"] > 2.5 * pd_worst["modulus_margin"]


def test_stored_results_match_stored_matrices(stored):
    # the result block of hinf.yaml describes the stored controller (not a stale one)
    import yaml

    data = yaml.safe_load(hinf.config.default_config_path().read_text())
    for j in hinf.JOINTS:
        m, _ = hinf.metrics.analyse(j, _ss(stored[j - 1]))
        res = data[f"joint{j}"]["result"]
        assert res["order"] == stored[j - 1][0].shape[0]
        assert res["pm_deg"] == pytest.approx(m["pm_deg"], abs=0.05)
        assert res["gm_db"] == pytest.approx(m["gm_db"], abs=0.05)
        assert res["modulus_margin"] == pytest.approx(m["modulus_margin"], abs=1e-3)
        assert res["fc_hz"] == pytest.approx(m["fc_hz"], rel=1e-3)


@pytest.mark.parametrize("joint", hinf.JOINTS)
def test_rederive_reproduces_stored_design(stored, results, designs, joint):
    # the properties a user relies on (order, gamma, stability, crossover, margins nominal
    # and worst case, closed-loop S/T), within hinf.compare.CHECK_TOLERANCES (their comment gives
    # the spread measured over BLAS kernels) - not the realisation or the controller's FRF
    d = designs[joint]
    items = hinf.compare.compare_design(d, stored[joint - 1], results[joint])
    assert {"order", "gamma", "gamma_opt", "fc_hz", "pm_deg", "gm_db", "modulus_margin"} <= {
        it.name for it in items}
    assert any(it.name.startswith("closed-loop S/T") for it in items)
    assert (joint == 1) == any(it.name.startswith("worst_case.") for it in items)
    bad = [str(it) for it in items if not it.ok]
    assert not bad, f"joint {joint}: " + "; ".join(bad)
    assert d.gamma >= d.gamma_opt
    # the central controller's bound holds up to the round-off slack of its low-frequency part
    assert d.gamma_achieved <= d.gamma * (1 + hinf.synthesis._NORM_SLACK)


def _generalized_plant(joint, settings):
    model, weights = settings[joint]
    G = hinf.model.design_model(joint, model, flexible=model.synth_flex)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return hinf.model.generalized_plant(G, *hinf.model.make_weights(weights), weights.wd)


@pytest.mark.parametrize("joint", [1, 2])
def test_admissibility_is_monotone_around_gamma_opt(designs, settings, joint):
    # the bisection's test must not flip at random just above gamma_opt (a strict
    # norm < gamma test did, differently on each BLAS kernel, between gamma_opt and
    # +3 %): above the stability edge every gamma is admissible, below none is
    P = _generalized_plant(joint, settings)
    g_opt = designs[joint].gamma_opt
    for x in (-3e-2, -1e-2, -1e-3, -1e-4):
        assert hinf.synthesis._central(P, g_opt * (1 + x), 1, 1) is None, x
    for x in np.geomspace(1e-5, 0.1, 25):
        res = hinf.synthesis._central(P, g_opt * (1 + x), 1, 1)
        assert res is not None, x
        assert res[1] < g_opt * (1 + x) * (1 + hinf.synthesis._NORM_SLACK)


@pytest.mark.parametrize("joint", hinf.JOINTS)
def test_reduction_order_is_not_at_the_tolerance_edge(designs, joint):
    # the chosen order's error is well inside reduce_tol and every lower order's well
    # outside, so round-off of another machine cannot change the order
    d = designs[joint]
    tol = d.weights.reduce_tol
    orders = [o for o, _ in d.reduce_errors]
    assert orders == list(range(1, d.order + 1))
    *lower, (order, err) = d.reduce_errors
    assert order == d.order and err < tol / 2
    for o, e in lower:
        assert e is None or e > 2 * tol, (o, e)


def test_check_flags_a_small_design_change(stored, results, designs, settings):
    # the tolerances are tight enough to see a material change: gamma 0.05 % higher, or
    # a loop gain 1 % higher, is flagged by several properties
    m, w = settings[2]
    d = hinf.synthesis.synthesize(2, dataclasses.replace(w, gamma_rel=w.gamma_rel * 1.0005), m)
    bad = {it.name for it in hinf.compare.compare_design(d, stored[1], results[2]) if not it.ok}
    assert {"gamma", "pm_deg"} <= bad and any(n.startswith("closed-loop S/T") for n in bad)
    for j in (1, 2):
        A, B, C, D = stored[j - 1]
        louder = (A, B, 1.01 * C, 1.01 * D)
        bad = {it.name for it in hinf.compare.compare_design(designs[j], louder, results[j]) if not it.ok}
        assert "gm_db" in bad and any(n.startswith("closed-loop S/T") for n in bad), (j, bad)
    # and the same design passes (the test of the comparison itself)
    assert all(it.ok for it in hinf.compare.compare_design(designs[2], stored[1], results[2]))


@pytest.mark.parametrize("joint", hinf.JOINTS)
def test_reduction_keeps_the_frequency_response(designs, joint):
    d = designs[joint]
    full = ct.c2d(d.K_full, Ts, "tustin")
    f = hinf.metrics.freq_grid(500)
    ref = hinf.metrics.dfreq(full, f)
    assert np.max(np.abs(hinf.metrics.dfreq(d.discrete(), f) - ref) / np.abs(ref)) < d.weights.reduce_tol
    assert d.order <= d.order_full


@pytest.mark.parametrize("joint", hinf.JOINTS)
def test_continuous_sign_convention(designs, joint):
    # mixsyn/augw convention: measurement e = r - y, u = K e -> negative feedback of P K
    d = designs[joint]
    P = hinf.model.design_model(joint, d.model, flexible=d.model.synth_flex)
    assert np.max(ct.feedback(P * d.K_full, 1).poles().real) < 0
    assert np.max(ct.feedback(P * d.K_full, -1).poles().real) > 0


# ----------------------------------------------------------------------------- rrr_sim's arm

def test_joint1_design_model_is_the_plant_linearisation_at_the_reference_posture():
    # rrr_sim's column mode at reference_q (0, 0, 90 deg), w -> q1 = (G Dbar)_11
    f = np.array([1.0, 5.0, 10.0, 13.0, 20.0, 26.0, 28.0, 30.0, 40.0, 100.0])
    P = hinf_plant_check.plant_frf(1, (0.0, 90.0), f)
    M = hinf.model.design_model(1, shift=0.0, delay=False)(2j * np.pi * f)
    assert np.max(np.abs(P / M - 1)) < 0.01


@pytest.mark.parametrize("case", [{}, {"gain": 2.0}, {"gain": 0.5}, {"extra_delay": 1}])
def test_stored_controllers_stabilise_the_linearised_arm_at_every_posture(stored, case):
    r = hinf_plant_check.plant_check(stored, **case)
    assert r["n"] == 576
    assert r["unstable"] == 0 and r["rho"] < 1.0


def test_plant_check_finds_the_pd_unstable_postures():
    # the check can fail: the source PD destabilises the torsion mode with the upper arm
    # vertical and the elbow stretched or folded
    pd = hinf.metrics.pd_controller()
    ctl = (pd.A, pd.B.ravel(), pd.C.ravel(), float(pd.D.item()))
    r = hinf_plant_check.plant_check([ctl] * 3)
    assert r["unstable"] > 0 and r["posture_deg"][0] in (90, 270)
    assert hinf_plant_check.plant_check([ctl] * 3, extra_delay=1)["unstable"] > 100


# ----------------------------------------------------------------------------- time domain

@pytest.mark.parametrize("joint", hinf.JOINTS)
def test_step_is_tracked_with_w_equals_K_e(stored, joint):
    r = 1e-3
    E = _simulate_double_integrator(stored[joint - 1], 6000, r=r)
    assert np.all(np.isfinite(E))
    assert abs(E[-1]) < 1e-3 * r              # error -> 0
    assert np.min(E) > -0.8 * r               # overshoot of q below 80 %
    assert np.max(np.abs(E[-1000:])) < 1e-2 * r
    # the opposite sign does not track (diverges)
    E_bad = _simulate_double_integrator(stored[joint - 1], 2000, r=r, sign=-1.0)
    assert not np.all(np.abs(E_bad[-100:]) < r)


@pytest.mark.parametrize("joint", hinf.JOINTS)
def test_constant_acceleration_error_is_rejected(stored, joint):
    # integral action: a constant model error (1 rad/s² at the plant input) leaves no error
    E = _simulate_double_integrator(stored[joint - 1], 8000, d=1.0)
    peak = np.max(np.abs(E))
    assert peak > 0
    assert abs(E[-1]) < 1e-2 * peak


def test_step_on_flexible_joint1_family(stored):
    # the torsion mode does not ring: step through the discrete plant of every posture
    Kd = _ss(stored[0])
    t = np.arange(4000) * Ts
    for kw in [{}] + hinf.model.family(1):
        T = ct.feedback(hinf.model.discrete_plant(1, **kw) * Kd, 1)
        _, y = ct.step_response(T, T=t)
        y = np.asarray(y).reshape(-1)
        assert abs(y[-1] - 1) < 1e-3
        assert np.max(np.abs(y)) < 1.8


# ----------------------------------------------------------------------------- config errors


def _write(tmp_path, text):
    p = tmp_path / "hinf.yaml"
    p.write_text(text)
    return p


def _cfg(j2_controller="{A: [[0.5]], B: [1.0], C: [1.0], D: 0.0}", ts="0.001"):
    ok = "{A: [[0.5]], B: [1.0], C: [1.0], D: 0.0}"
    return (f"Ts: {ts}\njoint1: {{controller: {ok}}}\njoint2: {{controller: {j2_controller}}}\n"
            f"joint3: {{controller: {ok}}}\n")


def test_load_controllers_default_is_the_packaged_file(stored):
    assert len(stored) == 3
    for A, B, C, D in stored:
        assert A.shape[0] == A.shape[1] == B.shape[0] == C.shape[0]
        assert isinstance(D, float)
    assert DiscreteSISO(stored).orders == [A.shape[0] for A, *_ in stored]


def test_load_controllers_minimal_valid_file(tmp_path):
    ctl = hinf.config.load_controllers(_write(tmp_path, _cfg()))
    assert ctl[1][0].shape == (1, 1)


@pytest.mark.parametrize("text, words", [
    (_cfg(j2_controller="{A: [[0.5, 0.1]], B: [1.0], C: [1.0], D: 0.0}"), ["joint2", "controller.A", "square"]),
    (_cfg(j2_controller="{A: [[0.5]], B: [1.0, 2.0], C: [1.0], D: 0.0}"), ["joint2", "controller.B", "shape"]),
    (_cfg(j2_controller="{A: [[0.5]], B: [1.0], C: [1.0]}"), ["joint2", "controller.D", "missing"]),
    (_cfg(j2_controller="{A: [[.nan]], B: [1.0], C: [1.0], D: 0.0}"), ["joint2", "controller.A", "non-finite"]),
    (_cfg(j2_controller="{A: [[x]], B: [1.0], C: [1.0], D: 0.0}"), ["joint2", "controller.A"]),
    (_cfg(j2_controller="{A: [[1.5]], B: [1.0], C: [1.0], D: 0.0}"), ["joint2", "controller.A", "unit"]),
    (_cfg(j2_controller="{A: [[0.5]], B: [1.0], C: [1.0], D: [1.0, 2.0]}"), ["joint2", "controller.D", "scalar"]),
    (_cfg(j2_controller="[1, 2]"), ["joint2.controller", "mapping"]),
    (_cfg(ts="0.002"), ["Ts", "0.001"]),
    ("Ts: 0.001\njoint1: {controller: {A: [[0.5]], B: [1.0], C: [1.0], D: 0.0}}\n", ["joint2", "missing"]),
    ("- just\n- a list\n", ["top level"]),
    ("joint1: {controller: [\n", ["not valid YAML"]),
])
def test_bad_config_raises_clear_error(tmp_path, text, words):
    path = _write(tmp_path, text)
    with pytest.raises(hinf.HinfError) as info:
        hinf.config.load_controllers(path)
    msg = str(info.value)
    assert str(path) in msg
    for w in words:
        assert w in msg
    assert isinstance(info.value, ValueError)


def test_missing_config_file(tmp_path):
    with pytest.raises(hinf.HinfError, match="cannot read"):
        hinf.config.load_controllers(tmp_path / "nope.yaml")


def test_bad_settings_name_the_key(tmp_path):
    path = _write(tmp_path, "Ts: 0.001\njoint3: {weights: {fb_hz: -1}}\n")
    with pytest.raises(hinf.HinfError, match=r"joint3\.weights\.fb_hz must be > 0"):
        hinf.config.load_settings(path)
    path = _write(tmp_path, "Ts: 0.001\njoint1: {model: {flexx: 1}}\n")
    with pytest.raises(hinf.HinfError, match=r"joint1\.model\.flexx is not a known key"):
        hinf.config.load_settings(path)
    # a partial settings file takes the defaults for everything else
    path = _write(tmp_path, "Ts: 0.001\njoint2: {weights: {fb_hz: 4.0}}\n")
    s = hinf.config.load_settings(path)
    assert s[2][1].fb_hz == 4.0 and s[3] == hinf.model.default_settings()[3]


# ----------------------------------------------------------------------------- the command

def test_cli_writes_a_loadable_config(tmp_path, designs, capsys):
    out = tmp_path / "hinf_out.yaml"
    assert hinf_design.main(["--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "gamma" in text and "PM[deg]" in text and f"worst of {3 * (5 + len(hinf.model.MEASURED_MODES_J1))} postures" in text
    fresh, fresh_results = hinf.config.load_controllers(out), hinf.config.load_results(out)
    for j in hinf.JOINTS:  # the written design is the synthesised one (and so the stored one)
        items = hinf.compare.compare_design(designs[j], fresh[j - 1], fresh_results[j])
        assert all(it.ok for it in items), [str(it) for it in items if not it.ok]
        assert fresh_results[j]["order"] == fresh[j - 1][0].shape[0]
    # --check against the file just written: matches, says so per joint
    assert hinf_design.main(["--config", str(out), "--check"]) == 0
    text = capsys.readouterr().out
    for j in hinf.JOINTS:
        assert f"check joint {j}: " in text and "DIFFERS" not in text
    assert "check MIMO, stored controllers: 0/576" in text


def test_cli_check_detects_a_changed_controller(tmp_path, capsys):
    import yaml

    data = yaml.safe_load(hinf.config.default_config_path().read_text())
    data["joint3"]["controller"]["D"] *= 1.1
    path = tmp_path / "changed.yaml"
    path.write_text(yaml.safe_dump(data))
    assert hinf_design.main(["--config", str(path), "--check"]) == 3
    cap = capsys.readouterr()
    differs = [line for line in cap.out.splitlines() if line.endswith("DIFFERS")]
    assert differs and all(line.startswith("check joint 3: ") for line in differs)
    assert any("closed-loop S/T" in line for line in differs)
    assert "differs from the re-derived one" in cap.err and "joint 3" in cap.err


def test_cli_synthesis_failure_exit_1(tmp_path, capsys):
    path = _write(tmp_path, "Ts: 0.001\njoint2: {model: {pole_shift: 0.0}, "
                            "weights: {wd: 0.0, gamma_rel: 1.0}}\n")
    assert hinf_design.main(["--config", str(path), "--out", str(tmp_path / "x.yaml")]) == 1
    err = capsys.readouterr().err
    assert "synthesis failed" in err and "joint 2" in err
    assert not (tmp_path / "x.yaml").exists()


def test_cli_rejects_controllers_that_destabilise_the_arm(tmp_path, capsys):
    # joints 2/3 without the 40 Hz bump: fine on the SISO model, unstable on rrr_sim's arm
    path = _write(tmp_path, "Ts: 0.001\njoint2: {weights: {fb_hz: 4.5, fi_hz: 1.125, bump_hz: null}}\n"
                            "joint3: {weights: {fb_hz: 4.5, fi_hz: 1.125, bump_hz: null}}\n")
    out = tmp_path / "x.yaml"
    assert hinf_design.main(["--config", str(path), "--out", str(out)]) == 1
    assert "destabilise" in capsys.readouterr().err
    assert not out.exists()


def test_cli_bad_config_exit_2(tmp_path, capsys):
    path = _write(tmp_path, "Ts: 0.001\njoint2: {weights: {kmax: zero}}\n")
    assert hinf_design.main(["--config", str(path)]) == 2
    assert "joint2.weights.kmax" in capsys.readouterr().err


def test_rrr_control_does_not_import_rrr_sim():
    """The plant check (rrr_sim) lives with the tools (rrr_bringup.hinf_plant_check):
    rrr_control's modules import no rrr_sim, at the top or inside a function, with one
    exception: controller_node.model_params = plant_truth (evaluation only) reads the
    plant's true parameters, ``rrr_sim.truth``, lazily in computed_torque.resolve_model."""
    import ast
    from pathlib import Path

    import rrr_control
    root = Path(rrr_control.__file__).parent
    found = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                    [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            found += [f"{path.name}:{node.lineno} {m}" for m in mods
                      if m.split(".")[0] == "rrr_sim"]
    assert root.name == "rrr_control" and (root / "hinf" / "config.py").exists()
    allowed = [f for f in found if f.startswith("computed_torque.py:") and
               f.endswith(" rrr_sim.truth")]
    assert len(allowed) == 1, found  # the plant_truth word
    assert not [f for f in found if f not in allowed], found
