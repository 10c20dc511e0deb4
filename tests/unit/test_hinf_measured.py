"""The loop on measured FRFs (rrr_control.hinf.measured, docs/hinf.md): checked against the
model loops whose state space is known (rrr_control.hinf.metrics.loop_metrics, the closed
loop's poles), sampled like a measurement (every 1 Hz from 1 to 250 Hz)."""
import numpy as np
import pytest

from rrr_control.hinf.config import load_controllers, load_settings
from rrr_control.hinf.measured import flex_from_frf, interpolate_plant, full_grid, measured_loop
from rrr_control.hinf.metrics import dfreq, loop_metrics, pd_controller
from rrr_control.hinf.model import discrete_plant

ct = pytest.importorskip("control")
F = np.arange(1.0, 251.0)


def _hinf(j):
    A, B, C, D = load_controllers()[j - 1][:4]
    return ct.ss(A, np.reshape(B, (-1, 1)), np.reshape(C, (1, -1)), np.reshape(D, (1, 1)), 0.001)


def test_torsion_mode_is_read_from_a_sampled_two_mass_frf():
    """The two-mass model at 28 Hz, ratio 4.5: anti-resonance 28/sqrt(4.5) = 13.2 Hz."""
    model = load_settings()[1][0]
    P = dfreq(discrete_plant(1, model), F)
    m = flex_from_frf(F, P)
    assert abs(m["f_p_hz"] - 28.0) <= 1.0
    assert abs(m["f_a_hz"] - 28.0 / np.sqrt(4.5)) <= 1.0
    assert 3.5 < m["ratio"] < 5.8            # 1 Hz lines: (28 ± 1)² / (13.2 ± 1)²
    # the gain ratio above / below the mode: the same ratio, blurred by the ZOH and by the
    # approach to the anti-resonance in the low band (a rougher second estimate)
    assert 3.5 < m["g_high"] / m["g_low"] < 6.5


@pytest.mark.parametrize("j, law", [(3, "hinf"), (3, "pd"), (2, "hinf")])
def test_margins_and_stability_from_sampled_lines_match_the_model_loop(j, law):
    settings = load_settings()
    model = settings[j][0]
    Pm, Pr = discrete_plant(j, model), discrete_plant(j, model, flexible=False)
    K = _hinf(j) if law == "hinf" else pd_controller()
    ref = loop_metrics(Pm * K)
    assert ref["stable"]
    got = measured_loop(F, dfreq(Pm, F), K, Pm, Pr)
    assert got["stable"] and got["winding_resolved"]
    assert abs(got["pm_deg"] - ref["pm_deg"]) < 1.0
    assert abs(got["modulus_margin"] - ref["modulus_margin"]) / ref["modulus_margin"] < 0.03
    assert abs(got["fc_hz"] - ref["fc_hz"]) / ref["fc_hz"] < 0.02


def test_a_measured_loop_that_encircles_minus_one_is_not_stable():
    """The PD with ten times the loop gain on the double integrator with the delay: the
    closed loop is unstable (spectral radius > 1); from the sampled lines the Nyquist count
    differs from the stable model loop's by whole turns."""
    model = load_settings()[3][0]
    Pm, Pr = discrete_plant(3, model), discrete_plant(3, model, flexible=False)
    K = pd_controller()
    assert not loop_metrics(Pm * K * 10.0)["stable"]
    got = measured_loop(F, 10.0 * dfreq(Pm, F), K, Pm, Pr)
    assert got["winding_resolved"] and not got["stable"]
    assert abs(abs(got["winding"] - got["winding_model"]) - round(abs(got["winding"] - got["winding_model"]))) < 0.05
    assert round(abs(got["winding"] - got["winding_model"])) >= 1


def test_interpolation_reproduces_the_model_between_lines_and_meets_it_outside():
    model = load_settings()[2][0]
    Pm, Pr = discrete_plant(2, model), discrete_plant(2, model, flexible=False)
    g = full_grid(F)
    Pi = interpolate_plant(F, dfreq(Pm, F), Pr, g, Pm)
    ref = dfreq(Pm, g)
    assert np.max(np.abs(Pi / ref - 1)) < 1e-3
    # a measurement 20 % low and 10 degrees late blends back to the model at the ends
    Pi2 = interpolate_plant(F, 0.8 * np.exp(-1j * np.radians(10)) * dfreq(Pm, F), Pr, g, Pm)
    assert abs(Pi2[0] / ref[0] - 1) < 1e-9 and abs(Pi2[-1] / ref[-1] - 1) < 1e-9
    inside = (g >= F[0]) & (g <= F[-1])
    assert np.allclose(np.abs(Pi2[inside] / ref[inside]), 0.8, rtol=1e-3)


def _friction_like(P):
    """A static posture's low band: friction lowers |P| below ~5 Hz (measured g_low 0.5-0.8)."""
    return P * np.where(F < 6.0, 0.6, 1.0)


@pytest.mark.parametrize("fp, ratio", [(23.0, 6.5), (28.0, 4.5), (40.0, 3.0)])
def test_family_members_are_the_modes_of_sampled_two_mass_frfs(fp, ratio):
    """family_modes_from_frf on two-mass FRFs of known resonance and inertia ratio, sampled
    every 1 Hz and with a friction-like low band: f_res to the line, the ratio from the
    level above the mode to within the ZOH's and the neighbouring lines' blur (10 %); the
    friction does not change it (it is not a ratio to the low band)."""
    from rrr_control.hinf.measured import family_modes_from_frf
    from rrr_control.hinf.model import Model

    m = Model(flex_hz=fp, flex_ratio=ratio, flex_zeta=0.03)
    P = dfreq(discrete_plant(1, m), F)
    (got,) = family_modes_from_frf(F, [P])
    assert abs(got[0] - fp) <= 1.0
    assert abs(got[1] / ratio - 1.0) < 0.10, got
    assert family_modes_from_frf(F, [_friction_like(P)]) == [got]
    # two postures with the same mode give one member
    assert family_modes_from_frf(F, [P, P.copy()]) == [got]


def test_family_modes_join_the_robustness_check():
    """A member of family_modes is a two-mass plant of its own (resonance, ratio) at every
    damper scale; a mode the controller cannot hold shows as an unstable worst case."""
    import dataclasses

    from rrr_control.hinf.metrics import analyse
    from rrr_control.hinf.model import family

    model = load_settings()[1][0]
    base = dataclasses.replace(model, family_modes=[])
    n0 = len(family(1, base))
    extra = dataclasses.replace(base, family_modes=[[23.0, 6.5], [60.0, 3.0]])
    assert len(family(1, extra)) == n0 + 2 * len(model.family_damping)
    P = discrete_plant(1, extra, mode=(23.0, 6.5))
    m = flex_from_frf(F, dfreq(P, F))
    assert abs(m["f_p_hz"] - 23.0) <= 1.0
    K = _hinf(1)
    assert analyse(1, K, extra)[1]["stable"]
    # the PD's derivative gain cannot hold a 23 Hz mode of ratio 8.5
    worse = dataclasses.replace(base, family_modes=[[23.0, 8.5]])
    assert not analyse(1, pd_controller(), worse)[1]["stable"]


def test_bad_family_modes_are_refused_naming_the_key():
    from rrr_control.hinf import HinfError
    from rrr_control.hinf.model import Model, _parse_dataclass

    for bad in ([[23.0]], [[23.0, 0.5]], [["a", 2.0]], "23,6"):
        with pytest.raises(HinfError, match="joint1.model.family_modes"):
            _parse_dataclass(Model, {"family_modes": bad}, "joint1.model")
