"""The learning filter of a loop with a known controller, L = P⁰⁻¹ + K
(rrr_ilc.zpetc.PlusController, docs/frf.md §5): against closed forms and an independent
FFT filtering, and the packaged H∞ filters through their own load path."""
import numpy as np
import pytest

from rrr_common.protocol import Ts
from rrr_ilc.fit import DiscreteModel, FitError
from rrr_ilc.zpetc import PlusController, l_from_dict, zpetc

F = np.linspace(0.5, 499.0, 500)


def _double_integrator(delay=3):
    """ZOH of 1/s² with the loop delay: z^-d Ts²/2 (1 + z^-1) / (1 - z^-1)²."""
    return DiscreteModel(np.array([Ts**2 / 2, Ts**2 / 2]), np.array([1.0]), delay=delay, rigid=2)


def test_plant_inverse_with_rigid_poles_is_zero_phase():
    """ZPETC of the double integrator: its zero at z = -1 is phase-cancelled, so
    L P = |1 + e^{jw}|² / 4 = cos²(pi f Ts), real, exactly; without allow_rigid it refuses."""
    P = _double_integrator()
    L = zpetc(P, allow_rigid=True)
    LP = L.response(F) * P.response(F)
    assert np.max(np.abs(LP - np.cos(np.pi * F * Ts) ** 2)) < 1e-9
    with pytest.raises(FitError, match="rigid"):
        zpetc(P)


def _lag_pd():
    """A PD with a lag pole at 0.9 (fast: its transient dies within ~50 samples)."""
    import scipy.signal
    kp, kd = 1000.0, 2 * np.sqrt(1000.0)
    num = np.convolve([kp + kd / Ts, -kd / Ts], [1.0, -0.5])
    den = np.array([1.0, -0.9, 0.0])
    A, B, C, D = scipy.signal.tf2ss(num, den)
    return A, B.ravel(), C.ravel(), float(D.item()), num, den


def test_response_is_the_inverse_of_the_process_sensitivity():
    """L P S = (cos²(pi f Ts) + P K) / (1 + P K) (closed form from L = P⁻¹ + K with the
    phase-cancelled ZOH zero): 1 at low frequency, evaluated against P and K line by line."""
    P = _double_integrator()
    A, B, C, D, num, den = _lag_pd()
    L = PlusController(zpetc(P, allow_rigid=True), A, B, C, D)
    zi = np.exp(-2j * np.pi * F * Ts)
    Pf = P.response(F)
    Kf = np.polyval(num[::-1], zi) / np.polyval(den[::-1], zi)
    got = L.response(F) * Pf / (1 + Pf * Kf)
    ref = (np.cos(np.pi * F * Ts) ** 2 + Pf * Kf) / (1 + Pf * Kf)
    assert np.max(np.abs(got / ref - 1)) < 1e-8
    assert np.max(np.abs(got[F < 20] - 1)) < 0.01
    assert np.allclose(L.scaled(0.5).response(F), 0.5 * L.response(F))


def test_apply_matches_filtering_in_the_frequency_domain():
    """apply() on a smooth windowed signal against multiplication by response() on a
    zero-padded FFT grid (the non-causal advance included): within 1e-6 of the peak."""
    P = _double_integrator()
    A, B, C, D, *_ = _lag_pd()
    L = PlusController(zpetc(P, allow_rigid=True), A, B, C, D, alpha=0.8)
    n = 4000
    t = np.arange(n) * Ts
    rng = np.random.default_rng(3)
    x = sum(rng.normal() * np.sin(2 * np.pi * f * t + rng.uniform(0, 6)) for f in (0.7, 3, 11, 40))
    x *= np.sin(np.pi * np.arange(n) / (n - 1)) ** 4          # at rest at both ends
    x = np.r_[x, np.zeros(1000)]
    m = 4 * x.size
    f = np.fft.rfftfreq(m, Ts)
    f[0] = 1e-9   # the inverse's (1 - z^-1)² makes DC 0 anyway
    ref = np.fft.irfft(np.fft.rfft(x, m) * L.response(f), m)[:x.size]
    got = L.apply(x)
    assert np.max(np.abs(got - ref)) < 1e-6 * np.max(np.abs(ref))
    # columns are filtered independently
    two = L.apply(np.c_[x, 2 * x])
    assert np.allclose(two[:, 0], got) and np.allclose(two[:, 1], 2 * got)


def test_round_trip_and_bad_stored_filters_are_named():
    P = _double_integrator()
    A, B, C, D, *_ = _lag_pd()
    L = PlusController(zpetc(P, allow_rigid=True), A, B, C, D, alpha=0.7)
    back = l_from_dict(L.to_dict())
    assert isinstance(back, PlusController)
    assert np.allclose(back.response(F), L.response(F), rtol=1e-12)
    d = L.to_dict()
    d["controller"]["A"] = [[1.5, 0.0], [0.0, 0.1]]
    with pytest.raises(FitError, match="unit circle"):
        l_from_dict(d, "joint 2 L")
    d = L.to_dict()
    d["controller"]["B"] = [1.0]
    with pytest.raises(FitError, match="joint 2 L.controller"):
        l_from_dict(d, "joint 2 L")
    del d["inverse"]
    with pytest.raises(FitError, match="joint 2 L"):
        l_from_dict(d, "joint 2 L")


def test_packaged_hinf_filters_load_and_invert_the_design_loop():
    """The packaged H∞ learning filters are PlusControllers with the packaged H∞ controller
    inside (the same A, B, C, D), and L P⁰S⁰ of the design loop is within 5 % of 1 from 1 to
    20 Hz (joint 1: to 3 Hz, 10 Hz below its anti-resonance at 13.2 Hz, which lies in ZPETC's ring and is
    inverted at radius 0.995, which leaves a dip around it, rrr_ilc.zpetc)."""
    ct = pytest.importorskip("control")
    from rrr_control.hinf.config import load_controllers
    from rrr_control.hinf.metrics import dfreq
    from rrr_control.hinf.model import discrete_plant
    from rrr_ilc.filters import load_filters

    filt = load_filters("hinf")
    ctl = load_controllers()
    for j, (L, _Q) in filt.items():
        f = np.linspace(1.0, 3.0 if j == 1 else 20.0, 60)
        assert isinstance(L, PlusController)
        assert np.allclose(L.A, np.asarray(ctl[j - 1][0]))
        A, B, Cc, D = ctl[j - 1][:4]
        K = ct.ss(A, np.reshape(B, (-1, 1)), np.reshape(Cc, (1, -1)), [[D]], Ts)
        Pf = dfreq(discrete_plant(j), f)
        LPS = L.response(f) / L.alpha * Pf / (1 + Pf * dfreq(K, f))
        assert np.max(np.abs(LPS - 1)) < 0.05, j


def test_controller_part_is_the_state_space_run_from_rest():
    """The FFT convolution of apply() against scipy.signal.dlsim of the controller (the
    state-space recursion itself), with the packaged joint-1 H∞ controller (slow poles up to
    25 s): within 1e-9 of the peak over a 12 s record."""
    import scipy.signal
    from rrr_control.hinf.config import load_controllers

    A, B, C, D = (np.asarray(v, float) for v in load_controllers()[0][:4])
    inv = zpetc(_double_integrator(), allow_rigid=True)
    L = PlusController(inv, A, B.ravel(), C.ravel(), float(D))
    rng = np.random.default_rng(5)
    x = np.cumsum(rng.normal(size=12000)) * 1e-5
    ref_k = scipy.signal.dlsim((A, B.reshape(-1, 1), C.reshape(1, -1), np.array([[float(D)]]), Ts),
                               x)[1].ravel()
    got_k = L.apply(x) - inv.apply(x)
    assert np.max(np.abs(got_k - ref_k)) < 1e-9 * np.max(np.abs(ref_k))
