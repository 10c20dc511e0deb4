"""The learning law, its guard, the session folder and the analysis (rrr_ilc, ROS-free),
against known systems and closed forms."""
import json

import numpy as np
import pytest
import scipy.signal

from rrr_ilc.fit import DiscreteModel
from rrr_ilc.laws import (Guard, IlcLaw, LearningError, band_rms, check_signal, error_rms,
                          growth, guard, lowered_cutoffs)
from rrr_ilc.learn_session import LearnSession
from rrr_ilc.learning_analysis import decompose, spectra
from rrr_ilc.qdesign import QFilter
from rrr_ilc.session import SessionError
from rrr_ilc.zpetc import zpetc

FS = 1000.0


def _plant():
    """A closed-loop-like PS: a 2nd-order low-pass (8 Hz, zeta 0.7) with a non-minimum-phase
    zero at -1.5 and three samples of delay, DC gain 1e-3 (rad per rad/s²)."""
    w = 2 * np.pi * 8 / FS
    r = np.exp(-0.7 * w)
    a = np.array([1, -2 * r * np.cos(w * np.sqrt(1 - 0.49)), r * r])
    b = np.convolve([1, 1.5], [1.0])
    b = b * 1e-3 * np.sum(a) / np.sum(b)
    return DiscreteModel(b, a, delay=3)


def _simulate(model, u):
    return scipy.signal.lfilter(np.r_[np.zeros(model.delay), model.b], model.a, u, axis=0)


def test_the_law_learns_a_known_system_to_what_q_leaves():
    """e_k = r - PS u_k with L = ZPETC(PS) and a 40 Hz Q: a smooth reference (content below
    5 Hz) is learnt 50 times down within 6 trials, and every trial is better than the one
    before."""
    model = _plant()
    n = 4000
    t = np.arange(n) / FS
    r1 = 1e-3 * (np.sin(2 * np.pi * 0.7 * t) + 0.5 * np.sin(2 * np.pi * 3.1 * t + 1)) * \
        np.sin(np.pi * t / t[-1]) ** 2
    r = np.column_stack([r1, 0.5 * r1, np.zeros(n)])
    law = IlcLaw({1: (zpetc(model), QFilter(40.0)), 2: (zpetc(model), QFilter(40.0))})
    u = np.zeros((n, 3))
    rms = []
    for _ in range(7):
        e = r - _simulate(model, u)
        rms.append(error_rms(e)[1])
        u = law.update(u, e)
    assert all(b < a for a, b in zip(rms, rms[1:]))
    assert rms[0] / rms[6] > 50
    assert np.all(u[:, 2] == 0)          # joint 3 has no filters: it does not learn


def test_bad_data_is_named_by_sample_and_joint():
    with pytest.raises(LearningError, match="trial sample 7, joint 2"):
        x = np.zeros((10, 3))
        x[7, 1] = np.nan
        check_signal(x, "e_k")
    with pytest.raises(LearningError, match=r"shape \(10, 2\)"):
        check_signal(np.zeros((10, 2)), "u_k")
    law = IlcLaw({1: (zpetc(_plant()), QFilter(40.0))})
    with pytest.raises(LearningError, match="e_k: shape"):
        law.update(np.zeros((10, 3)), np.zeros((11, 3)))


def test_guard_reverts_halves_and_stops():
    g = Guard(factor=1.5, min_gain=0.2, torque_share=0.5)
    d_max, tau_max = np.ones(3), np.full(3, 10.0)
    small = np.ones((5, 3))
    assert guard([1.0, 0.5], 1.0, small, d_max, tau_max, g)["action"] == "learn"
    d = guard([1.0, 0.5, 0.8], 1.0, small, d_max, tau_max, g)          # 0.8 > 1.5 x 0.5
    assert d["action"] == "revert" and d["gain"] == 0.5 and d["best"] == 1
    big = np.full((5, 3), 6.0)                                         # 6 N·m > 0.5 x 10
    d = guard([1.0, 0.5], 1.0, big, d_max, tau_max, g)
    assert d["action"] == "revert" and "joint 1" in d["reason"]
    assert guard([1.0, 2.0], 0.3, small, d_max, tau_max, g)["action"] == "stop"


def test_band_rms_and_the_growth_rule():
    n = 5000
    t = np.arange(n) / FS
    x = np.column_stack([0.3 * np.sin(2 * np.pi * 70 * t), np.zeros(n), np.zeros(n)])
    b = band_rms(x)
    i70 = 4                                          # (60, 90)
    assert abs(b[0, i70] - 0.3 / np.sqrt(2)) < 1e-6 and np.all(np.delete(b[0], i70) < 1e-6)
    quiet = 1e-3 * np.random.default_rng(0).standard_normal((n, 3))
    grown = growth(quiet, quiet, quiet + x, 1.5)
    assert [(j, band) for j, band, *_ in grown] == [(1, (60.0, 90.0))]
    assert growth(quiet, quiet, quiet * 1.2, 1.5) == []
    new = lowered_cutoffs({1: 9.5, 2: 90.0, 3: 90.0}, grown, 5.0)
    assert new == {2: 42.0, 3: 42.0}            # 0.7 x 60 Hz; joint 1 is below already
    law = IlcLaw({2: (zpetc(_plant()), QFilter(90.0, notches=[(16.0, 2.0), (50.0, 2.0)]))})
    low = law.with_cutoffs(new)
    assert low.filters[2][1].cutoff_hz == 42.0 and low.filters[2][1].notches == [(16.0, 2.0)]


def test_session_folder_resumes_from_the_last_complete_trial(tmp_path):
    cfg = {"feedback": "pd", "trajectory": "writing", "gain": 1.0}
    s = LearnSession(tmp_path / "s", cfg, 20)
    assert np.all(s.load_u(1) == 0)
    st = s.state()
    assert (st["next"], st["u_from"]) == (1, 1)
    s.begin(1, 1)
    s.complete(1, np.ones((20, 3)), np.full((20, 3), 2.0), 2, 1.0, {"rms_total": 1.0})
    s.begin(2, 2)                       # killed during trial 2
    s2 = LearnSession(tmp_path / "s", cfg, 20)
    st = s2.state()
    assert (st["next"], st["u_from"]) == (3, 2)
    assert [t["status"] for t in s2.trials] == ["ok", "failed"]
    assert "never learnt from" in s2.trials[1]["note"]
    assert np.all(s2.load_u(2) == 2.0)
    with pytest.raises(SessionError, match="key 'gain'"):
        LearnSession(tmp_path / "s", {**cfg, "gain": 0.5}, 20)
    np.save(tmp_path / "s" / "u_002.npy", np.full((20, 3), np.inf))
    with pytest.raises(SessionError, match="non-finite"):
        s2.load_u(2)
    json.loads((tmp_path / "s" / "manifest.json").read_text())   # never torn


def test_decomposition_recovers_the_repeated_part_and_the_noise_floor():
    rng = np.random.default_rng(1)
    n, K = 5000, 10
    t = np.arange(n) / FS
    rep = np.column_stack([np.sin(2 * np.pi * 2 * t), 0.5 * np.cos(2 * np.pi * 5 * t)])
    sigma = np.array([0.2, 0.05])
    trials = [rep + sigma * rng.standard_normal((n, 2)) for _ in range(K)]
    d = decompose(trials)
    assert np.allclose(d["rms_nrep"], sigma, rtol=0.02)
    assert np.allclose(d["rms_rep"], np.sqrt(np.mean(rep**2, axis=0)), rtol=0.02)
    f, p = spectra(trials[0])
    # white noise of sigma: a one-sided PSD of sigma² / (fs / 2) away from the sines
    far = (f > 50) & (f < 400)
    assert np.allclose(np.median(p[far], axis=0), sigma**2 / (FS / 2), rtol=0.15)
