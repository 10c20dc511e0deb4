"""FRF estimation, the nominal FRF, model fit, ZPETC and the automatic Q (rrr_ilc cores),
each against an independent computation: a known discrete system, brute force, closed forms."""
import numpy as np
import pytest
import scipy.optimize
import scipy.signal

from rrr_ilc.fit import DiscreteModel, FitError, fit, fit_auto
from rrr_ilc.frf import Excitation, FrfError, closed_loop_frf, frf_ratio, line_spectrum, nominal_minmax
from rrr_ilc.qdesign import QFilter, criterion, design
from rrr_ilc.zpetc import zpetc

FS = 1000.0


def _known_filter():
    """A stable resonant discrete system: a 30 Hz resonance (zeta 0.05) and a 60 Hz notch."""
    w = 2 * np.pi * 30 / FS
    r = np.exp(-0.05 * w)
    a = [1, -2 * r * np.cos(w), r * r]
    b = np.convolve([1, -2 * np.cos(2 * np.pi * 60 / FS), 1], [1.0])
    b = b * np.sum(a) / np.sum(b)
    return np.asarray(b, float), np.asarray(a, float)


@pytest.mark.parametrize("kind", ["multisine", "random"])
def test_frf_recovers_a_known_discrete_system_with_coherence(kind):
    ex = Excitation(n_period=1000, periods=8, skip=1, f_lo_hz=1, f_hi_hz=300, rms=1.0,
                    shape="flat", kind=kind, seed=3)
    r = ex.signal()
    b, a = _known_filter()
    y = scipy.signal.lfilter(b, a, r)
    rng = np.random.default_rng(0)
    noise = 0.02 * rng.standard_normal(y.size)
    est = frf_ratio(line_spectrum(y + noise, ex), line_spectrum(r, ex), ex)
    _, truth = scipy.signal.freqz(b, a, worN=est.f_hz, fs=FS)
    rel = np.abs(est.H / truth - 1)
    good = np.abs(truth) > 0.2                  # away from the notch's zero
    # the noise per line is about 0.2 / (40 |H|) (0.02 per sample over 1000-sample periods,
    # 8 averaged, 300 lines of amplitude 0.08): 2.7 % rms where |H| = 0.2
    assert np.median(rel[good]) < 0.03
    if kind == "multisine":     # equal line amplitudes (the random kind's vary, Rayleigh)
        assert np.max(rel[good]) < 0.12
        assert np.max(np.abs(np.angle(est.H[good] / truth[good]))) < np.deg2rad(7)
    assert np.median(est.coherence[good]) > 0.99
    if kind == "multisine":
        assert np.min(est.coherence[good]) > 0.97
    # the stated sigma is honest: the error is within 4 sigma at nearly every line
    assert np.mean(np.abs(est.H - truth) < 4 * est.sigma + 1e-12) > 0.98
    # at the notch the output is noise: coherence falls
    k = int(np.argmin(np.abs(est.f_hz - 60)))
    assert est.coherence[k] < 0.5


def test_closed_loop_estimate_recovers_the_plant_without_feedback_bias():
    """Double integrator with a two-sample delay under PD, excitation at v, noise on q:
    P = PS / S is unbiased; the direct estimate Q / U is not (noise returns through C)."""
    Ts = 1 / FS
    ex = Excitation(n_period=1000, periods=10, skip=2, f_lo_hz=1, f_hi_hz=200, rms=200.0,
                    shape="rising", f_knee_hz=10)
    r = ex.signal()
    n = r.size
    kp, kd = 1000.0, 2 * np.sqrt(1000.0)
    rng = np.random.default_rng(1)
    noise = 2e-5 * rng.standard_normal(n)
    q = np.zeros(n + 3)
    qd = 0.0
    u = np.zeros((n, 3))
    qm = np.zeros((n, 3))
    qprev = 0.0
    for k in range(n):
        meas = q[k] + noise[k]
        qdm = (meas - qprev) / Ts
        qprev = meas
        v = -(kp * meas + kd * qdm) + r[k]
        u[k, 0] = v
        qm[k, 0] = meas
        # the input acts two samples later (delay), exact ZOH double integrator
        acc = u[k - 2, 0] if k >= 2 else 0.0
        q[k + 1] = q[k] + Ts * qd + 0.5 * Ts * Ts * acc
        qd += Ts * acc
    cl = closed_loop_frf(r, u, qm, ex, joint=0)
    f = cl.P.f_hz
    zi = np.exp(-2j * np.pi * f / FS)
    truth = zi**2 * Ts * Ts / 2 * zi * (1 + zi) / (1 - zi) ** 2     # ZOH 1/s², delay 2
    good = cl.P.coherence > 0.9
    assert good.sum() > 0.8 * f.size
    assert np.median(np.abs(cl.P.H[good] / truth[good] - 1)) < 0.01
    # PS and S against the loop's closed form
    Cz = kp + kd * (1 - zi) / Ts
    S_true = 1 / (1 + truth * Cz)
    assert np.median(np.abs(cl.S.H / S_true - 1)) < 0.01
    assert np.median(np.abs(cl.PS[0].H / (truth * S_true) - 1)) < 0.01


def test_minmax_centre_is_the_smallest_covering_circle():
    rng = np.random.default_rng(4)
    for _ in range(20):
        pts = rng.standard_normal(7) + 1j * rng.standard_normal(7)
        c, r = nominal_minmax(pts[:, None])
        assert np.all(np.abs(pts - c[0]) <= r[0] * (1 + 1e-9))
        brute = scipy.optimize.minimize(lambda x: np.max(np.abs(pts - (x[0] + 1j * x[1]))),
                                        [pts.real.mean(), pts.imag.mean()], method="Nelder-Mead",
                                        options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 5000})
        assert r[0] <= brute.fun * (1 + 1e-6)
        assert r[0] >= brute.fun * (1 - 1e-3)


def test_fit_recovers_a_known_plant_with_delay_and_rigid_body_poles():
    """G = z^-2 · B / ((1 - z^-1)² A), A a 40 Hz resonance: fitted from its FRF with 1 %
    noise up to 120 Hz, the model matches the truth within 2 % where it was fitted."""
    w = 2 * np.pi * 40 / FS
    rr = np.exp(-0.08 * w)
    a = np.array([1, -2 * rr * np.cos(w), rr * rr])
    b = np.array([0.4, 0.3, 0.1]) * 1e-6
    true = DiscreteModel(b, a, delay=2, rigid=2)
    f = np.arange(1.0, 250.0)
    rng = np.random.default_rng(2)
    H = true.response(f) * (1 + 0.01 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)))
    res = fit(f, H, nb=2, na=2, delay=2, rigid=2, f_max_hz=120)
    m = f <= 120
    assert np.max(np.abs(res.model.response(f[m]) / true.response(f[m]) - 1)) < 0.02
    assert np.all(np.abs(res.model.poles) < 1)
    auto, table = fit_auto(f, H, delay=2, rigid=2, f_max_hz=120, max_order=4)
    assert auto.na >= 2 and np.median(auto.rel_error) < 0.03
    with pytest.raises(FitError):
        fit(f[:3], H[:3], nb=2, na=2)


def test_zpetc_of_a_model_with_an_unstable_zero_is_zero_phase():
    """G = z^-2 (1 - 0.5 z^-1)(1 + 1.6 z^-1) / A: the zero at -1.6 is unstable. L G must be
    |B_u|² / B_u(1)² (real, >= 0, 1 at DC), and L applied in time equals its response."""
    a = np.array([1.0, -1.2, 0.5])
    b = 0.3 * np.convolve([1, -0.5], [1, 1.6])
    g = DiscreteModel(b, a, delay=2)
    L = zpetc(g)
    f = np.linspace(0.5, 499, 400)
    prod = L.response(f) * g.response(f)
    zi = np.exp(-2j * np.pi * f / FS)
    bu = 1 + 1.6 * zi
    expected = np.abs(bu) ** 2 / 2.6**2
    assert np.max(np.abs(prod.imag)) < 1e-9
    np.testing.assert_allclose(prod.real, expected, rtol=1e-9)
    assert abs(L.response([0.0])[0] * g.response([0.0])[0] - 1) < 1e-12
    # in time: L applied to G's output of a smooth pulse equals the zero-phase filtered pulse
    n = 4000
    t = np.arange(n)
    x = np.exp(-0.5 * ((t - 2000) / 40.0) ** 2)
    y = scipy.signal.lfilter(np.r_[0, 0, b], a, x)
    back = L.apply(y)
    ref = np.convolve(x, np.convolve([1, 1.6], [1.6, 1])[::-1] / 2.6**2, mode="same")
    assert np.max(np.abs(back - ref)[200:-200]) < 1e-6 * np.max(np.abs(ref))


def test_zpetc_inverts_a_near_circle_anti_resonance_instead_of_cancelling_its_phase():
    """A lightly damped zero pair at 14 Hz just outside the circle (|z| = 1.001, what a fit
    of joint 1's anti-resonance gives) and a stable real zero. Phase cancellation would make
    |L G| = |B_u|² / B_u(1)² ~ 10⁴ at high frequency; moved inside and inverted, more than
    10 Hz from 14 Hz |L G| is within 1 % of 1 and its phase within 10° (|1 - L G| < 0.2,
    learning converges there), 1 at DC, |L G| <= 1.01 everywhere, and L is stable."""
    th = 2 * np.pi * 14 / FS
    zr = 1.001 * np.exp(1j * th)
    pair = np.real(np.poly([zr, np.conj(zr)]))
    a = np.array([1.0, -1.5, 0.6])
    b = 0.2 * np.convolve(pair, [1, -0.3])
    g = DiscreteModel(b, a, delay=2)
    L = zpetc(g)
    assert np.all(np.abs(np.roots(L.den)) < 1)
    f = np.linspace(0.2, 499, 2000)
    lg = L.response(f) * g.response(f)
    far = np.abs(f - 14) > 10
    assert np.max(np.abs(np.abs(lg[far]) - 1)) < 0.01
    assert np.max(np.abs(np.angle(lg[far]))) < np.radians(10)
    assert np.max(np.abs(1 - lg[far])) < 0.2
    assert np.max(np.abs(lg)) < 1.01
    assert abs(L.response([0.0])[0] * g.response([0.0])[0] - 1) < 1e-9
    # the dip: at 14 Hz the model's zero is not cancelled (|L G| well below 1)
    assert abs(L.response([14.0])[0] * g.response([14.0])[0]) < 0.3


@pytest.mark.parametrize("z0", [0.999, 1.0, 1.004])
def test_zpetc_of_the_integral_actions_zero_is_a_leaky_integrator(z0):
    """PS of a loop with integral action vanishes at DC: a fitted real zero at z0 near 1
    (inside, on or outside the circle) becomes 1 / (1 - 0.999 z^-1) in L, so L G is the
    high-pass (1 - z0 z^-1) / (1 - 0.999 z^-1): |L G - 1| = |z0 - 0.999| / |1 - 0.999
    e^-jw| (the fit's zero, not L, sets how far from 1), for z0 = 1 within 4 % from 5 Hz
    on and 0 at DC; L is stable (phase-cancelling would divide by B_u(1)² ~ 1e-5)."""
    a = np.array([1.0, -1.6, 0.65])
    b = 0.01 * np.convolve([1, -z0], [1, 0.4])
    g = DiscreteModel(b, a, delay=3)
    L = zpetc(g)
    f = np.linspace(0.01, 499, 5000)
    lg = L.response(f) * g.response(f)
    zi = np.exp(-2j * np.pi * f / FS)
    np.testing.assert_allclose(lg, (1 - z0 * zi) / (1 - 0.999 * zi), rtol=1e-9)
    bound = np.abs(z0 - 0.999) / np.abs(1 - 0.999 * zi[f >= 5])
    assert np.all(np.abs(lg[f >= 5] - 1) <= bound * (1 + 1e-9) + 1e-9)
    if z0 == 1.0:
        assert abs(L.response([0.0])[0] * g.response([0.0])[0]) < 1e-9
        assert np.max(np.abs(lg[f >= 5] - 1)) < 0.04
    assert np.all(np.abs(np.roots(L.den)) < 1)


def _ps_family(scales, f, delay_s=2.5e-3, resonance=True):
    """A family of closed loops: plant 1 / s² with a resonance near 28 Hz (moved by the
    posture's scale), the delay, PD feedback."""
    out = []
    for s in scales:
        w = 2 * np.pi * 28 * s
        wz = w / 1.2
        p = (1 / (2j * np.pi * f) ** 2) * ((2j * np.pi * f) ** 2 + 2 * 0.02 * wz * 2j * np.pi * f + wz**2) \
            / ((2j * np.pi * f) ** 2 + 2 * 0.02 * w * 2j * np.pi * f + w**2) * (w / wz) ** 2
        if not resonance:
            p = 1 / (2j * np.pi * f) ** 2
        p = p * np.exp(-2j * np.pi * f * delay_s)
        c = 1000 + 2 * np.sqrt(1000) * 2j * np.pi * f
        out.append(p / (1 + p * c))
    return np.array(out)


def test_automatic_q_meets_the_criterion_and_a_breaking_posture_is_reported():
    f = np.arange(1.0, 251.0)
    PS = _ps_family([1.0, 0.9, 1.1], f)
    # L: the inverse of a model without the resonance and with 1.5 ms of delay instead of
    # 2.5 (the phase error alone exceeds the margin above about 80 Hz); above the band, L's
    # own high gain is bound by the criterion
    L = 1 / _ps_family([1.0], f, delay_s=1.5e-3, resonance=False)[0]
    d = design(f, PS, L, L_func=lambda fa: np.abs(L[-1]) * (fa / f[-1]) ** 2)
    assert d.crit.worst <= 0.5
    # notches are taken only where they widen the band in which learning acts
    assert (not d.q.notches and d.pass_band_hz == d.no_notch_pass_band_hz) or \
        d.pass_band_hz >= d.no_notch_pass_band_hz + 3.0
    c = criterion(d.q, f, PS, L)
    assert np.max(c.curves) <= 0.5 + 1e-12
    # the limit is real: a slightly higher cut-off (same notches) violates
    assert d.limit is not None and d.limit["worst"] > 0.5
    assert d.limit["next_cutoff_hz"] > d.q.cutoff_hz
    # a new posture with the resonance moved further breaks the chosen Q, and is named
    PS2 = np.vstack([PS, _ps_family([0.75], f)])
    c2 = criterion(d.q, f, PS2, L)
    assert c2.worst > 0.5 and c2.posture == 3
    d2 = design(f, PS2, L, L_func=lambda fa: np.abs(L[-1]) * (fa / f[-1]) ** 2)
    assert d2.crit.worst <= 0.5
    assert np.max(criterion(d2.q, f, PS2, L).curves) <= 0.5 + 1e-12
    assert d.q.cutoff_hz < 80 and d2.q.cutoff_hz < 80     # the delay's mismatch binds
    # zero phase in time: Q applied to a sine in the pass-band keeps its phase
    t = np.arange(3000) / FS
    x = np.sin(2 * np.pi * 2 * t)
    y = QFilter(20.0).apply(x)
    assert np.max(np.abs(y - x)[300:-300]) < 0.01


def test_excitation_settings_are_checked_by_name():
    with pytest.raises(FrfError, match="f_hi"):
        Excitation(f_hi_hz=600).check()
    with pytest.raises(FrfError, match="periods"):
        Excitation(periods=1).check()
    with pytest.raises(FrfError, match="unknown excitation"):
        Excitation.from_dict({"rms": 1.0, "bogus": 2})
    ex = Excitation(rms=5.0)
    s = ex.signal()
    assert s.size == ex.n and abs(np.sqrt(np.mean(s**2)) - 5.0) < 1e-9
    with pytest.raises(FrfError, match="sample 7"):
        bad = s.copy()
        bad[7] = np.nan
        line_spectrum(bad, ex, "q1")

