"""The settle rule of the learning law (rrr_ilc.laws.settled_gain, docs/learning.md §4).

Against a known system: with an ideal learning filter (L P S = 1) the error of trial k is
its reproducible part r_k plus white non-reproducible noise n_k, and the update leaves
r_{k+1} = r_k − gain (r_k + n_k). The stationary RMS is then sqrt(2 / (2 − gain)) times the
noise RMS (the closed form the rule is built on), and the settle rule brings the error of
a session within 1.1x of the floor where a constant gain 1 stays at 1.41x.
"""
import numpy as np
import pytest

from rrr_ilc.laws import Guard, settled_gain


def test_gain_kept_while_the_error_falls_and_halved_when_it_stalls():
    g = Guard(settle=0.8, settle_min_gain=0.25)
    assert settled_gain([1.0], 1.0, g) == (1.0, "")                  # nothing to compare
    assert settled_gain([1.0, 0.5], 1.0, g) == (1.0, "")             # fell to 0.5 <= 0.8
    assert settled_gain([1.0, 0.8], 1.0, g) == (1.0, "")             # exactly 0.8: kept
    gain, why = settled_gain([1.0, 0.9], 1.0, g)
    assert gain == 0.5 and "settled" in why and "1 -> 0.5" in why
    assert settled_gain([1.0, 0.95], 0.4, g)[0] == 0.25              # never below the minimum
    assert settled_gain([1.0, 0.95], 0.25, g) == (0.25, "")
    assert settled_gain([1.0, 0.95], 0.2, g) == (0.2, "")            # a guard's lower gain stays
    assert settled_gain([1.0, 1.2], 1.0, Guard(settle=0.0)) == (1.0, "")   # 0: off


def _session(gains_from, n_trials, rng, n=4000, sigma=1.0, r0=20.0, g=None):
    """RMS of every trial of the known system; the gain of each update from ``gains_from``
    (a constant) or, if ``g`` is given, from the settle rule starting at 1."""
    r = r0 * np.sin(np.linspace(0, 6 * np.pi, n))
    gain = 1.0 if g is not None else gains_from
    rms = []
    for _ in range(n_trials):
        e = r + sigma * rng.standard_normal(n)
        rms.append(float(np.sqrt(np.mean(e ** 2))))
        r = r - gain * e
        if g is not None:
            gain, _ = settled_gain(rms, gain, g)
    return np.array(rms), gain


@pytest.mark.parametrize("gain", [1.0, 0.5, 0.25])
def test_constant_gain_settles_at_the_closed_form_ratio(gain):
    rng = np.random.default_rng(1)
    rms, _ = _session(gain, 400, rng)
    ratio = float(np.sqrt(np.mean(rms[100:] ** 2)))     # sigma = 1: the ratio to the floor
    assert ratio == pytest.approx(np.sqrt(2 / (2 - gain)), rel=0.02)


def test_the_settle_rule_brings_a_session_close_to_the_floor():
    rng = np.random.default_rng(2)
    g = Guard(settle=0.8, settle_min_gain=0.25)
    ratios, gains = [], []
    for _ in range(20):
        rms, gain = _session(None, 12, rng, g=g)
        ratios.append(np.sqrt(np.mean(rms[-3:] ** 2)))
        gains.append(gain)
    const = [np.sqrt(np.mean(_session(1.0, 12, rng)[0][-3:] ** 2)) for _ in range(20)]
    assert all(x == 0.25 for x in gains)                     # it settled every time
    assert np.mean(ratios) < 1.12                            # the bound at 0.25 is 1.069
    assert np.mean(const) == pytest.approx(np.sqrt(2), rel=0.05)   # gain 1 stays at 1.41
