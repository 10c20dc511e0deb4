"""The frequency-domain learning law and its divergence guard (docs/learning.md). ROS-free.

Per joint j, after trial k with feedforward u_k (the u_ilc the controller added to the
linearised input v, [rad/s²]) and recorded error e_k = q_r − q [rad]:

    u_{k+1} = Q_j ( u_k + gain · L_j e_k )

with L_j the ZPETC inverse of the nominal process sensitivity and Q_j the zero-phase
robustness filter of rrr-ilc-design (rrr_ilc.zpetc, rrr_ilc.qdesign; docs/frf.md). Both
are applied offline to the whole trial: L non-causally (it reads later samples), Q forward
and backward. With L ≈ (PS)⁻¹ the error of the next trial is e_{k+1} ≈ Q (1 − gain · L PS) e_k
plus what Q leaves out and the non-reproducible part; it converges where |Q (1 − L PS)| < 1.

The divergence guard (:func:`guard`) decides what the next trial runs with:

- a trial whose error RMS (the root of the sum over joints of the squared per-joint RMS)
  exceeds ``factor`` times the best so far: the next trial runs the best trial's u again
  and the gain is halved (the learning law then restarts from the best u with half the
  step); below ``min_gain`` the session stops;
- an error that grows in a frequency band above 10 Hz (:data:`GROWTH_BANDS_HZ`): its RMS
  in the band more than ``growth`` times the previous trial's *and* the first trial's (what
  feedback alone left): learning excites what the single-joint criterion did not see (the
  coupling between the joints, the source's 28 Hz vibrations). Every joint whose Q
  cut-off lies above 0.7 times the band's lower edge gets that cut-off (its notches above
  it dropped; never below ``min_cutoff_hz``), and the update is computed again with the
  lowered Q: the source's remedy by hand, made a rule;
- an update whose feedforward would need more than ``torque_share`` of a motor's limit on
  its own (|u_j| · max D_jj along the reference): the update is not taken, the best u is
  kept and the gain halved, for the same reason.

The settle rule (:func:`settled_gain`) lowers the gain once learning has stopped paying: a
trial whose error RMS is above ``settle`` times the previous trial's (it removed less than
1 − settle of it) halves the gain of the next update, never below ``settle_min_gain``. Once
the reproducible error is gone, the update only feeds the non-reproducible part e_n of the
last trial back: with L = (PS)⁻¹ and gain γ the next error is e_n,k+1 − γ e_n,k plus what
the earlier updates left, and the stationary RMS is sqrt(2 / (2 − γ)) times the
non-reproducible floor (1.41 at γ = 1, 1.15 at 0.5, 1.07 at 0.25; docs/learning.md §4).
"""
from __future__ import annotations

from dataclasses import dataclass

import dataclasses

import numpy as np

from rrr_ilc.qdesign import QFilter
from rrr_ilc.zpetc import Zpetc


class LearningError(ValueError):
    """Data the law cannot learn from (non-finite, wrong shape); names what and where."""


def check_signal(x, name: str, n: int | None = None) -> np.ndarray:
    """x as a finite (n, 3) float array, or LearningError naming the first bad sample and
    joint."""
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3 or (n is not None and a.shape[0] != n):
        want = f"({n}, 3)" if n is not None else "(n, 3)"
        raise LearningError(f"{name}: shape {a.shape}, expected {want}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        i, j = bad[0]
        raise LearningError(f"{name}: non-finite value {a[i, j]!r} at trial sample {int(i)}, "
                            f"joint {int(j) + 1} ({len(bad)} in all)")
    return a


@dataclass
class IlcLaw:
    """u_{k+1} = Q (u_k + gain · L e_k) per joint (module doc). ``filters``: {joint 1..3:
    (Zpetc, QFilter)}; joints missing from it do not learn (their u stays 0)."""

    filters: dict[int, tuple[Zpetc, QFilter]]
    gain: float = 1.0

    def cutoffs(self) -> dict[int, float]:
        return {j: Q.cutoff_hz for j, (_, Q) in self.filters.items()}

    def with_cutoffs(self, cutoffs: dict[int, float]) -> "IlcLaw":
        """The law with these Q cut-offs (notches at or above a new cut-off dropped)."""
        out = {}
        for j, (L, Q) in self.filters.items():
            fc = float(cutoffs.get(j, Q.cutoff_hz))
            if fc == Q.cutoff_hz:
                out[j] = (L, Q)
            else:
                out[j] = (L, dataclasses.replace(Q, cutoff_hz=fc,
                                                 notches=[n for n in Q.notches if n[0] < fc]))
        return IlcLaw(out, self.gain)

    def update(self, u, e, gain: float | None = None) -> np.ndarray:
        u = check_signal(u, "u_k")
        e = check_signal(e, "e_k", u.shape[0])
        g = self.gain if gain is None else float(gain)
        out = np.zeros_like(u)
        for j in range(3):
            f = self.filters.get(j + 1)
            if f is None:
                continue
            L, Q = f
            out[:, j] = Q.apply(u[:, j] + g * L.apply(e[:, j]))
        return out


def error_rms(e) -> tuple[np.ndarray, float]:
    """(RMS per joint, the root of their sum of squares) of e (n, 3)."""
    r = np.sqrt(np.mean(np.asarray(e, float) ** 2, axis=0))
    return r, float(np.sqrt(np.sum(r**2)))


def torque_need(u, d_max) -> np.ndarray:
    """|u_j| · max D_jj [N·m] per joint: the torque the feedforward asks for on its own."""
    return np.max(np.abs(np.asarray(u, float)), axis=0) * np.asarray(d_max, float)


#: bands of the growth rule [Hz] (module doc)
GROWTH_BANDS_HZ = ((10.0, 20.0), (20.0, 30.0), (30.0, 45.0), (45.0, 60.0), (60.0, 90.0),
                   (90.0, 150.0))


def band_rms(e, bands=GROWTH_BANDS_HZ, fs: float = 1000.0) -> np.ndarray:
    """RMS of each column of e (n, m) in each band [lo, hi) Hz (Parseval on the whole
    signal's DFT): (m, n_bands)."""
    e = np.asarray(e, float)
    n = e.shape[0]
    X = np.fft.rfft(e, axis=0)
    f = np.fft.rfftfreq(n, 1 / fs)
    p = np.abs(X) ** 2 / n**2
    p[1:] *= 2                                 # one-sided
    if n % 2 == 0:
        p[-1] /= 2
    return np.array([[np.sqrt(np.sum(p[(f >= lo) & (f < hi), j])) for lo, hi in bands]
                     for j in range(e.shape[1])])


def growth(e_first, e_prev, e_now, factor: float, bands=GROWTH_BANDS_HZ) -> list[tuple]:
    """(joint 1-based, (lo, hi), now, prev, first) of every band where e_now's RMS exceeds
    ``factor`` times both e_prev's and e_first's (module doc)."""
    a, b, c = band_rms(e_first, bands), band_rms(e_prev, bands), band_rms(e_now, bands)
    out = []
    for j in range(c.shape[0]):
        for i, band in enumerate(bands):
            if c[j, i] > factor * b[j, i] and c[j, i] > factor * a[j, i]:
                out.append((j + 1, band, float(c[j, i]), float(b[j, i]), float(a[j, i])))
    return out


def lowered_cutoffs(cutoffs: dict[int, float], grown: list[tuple], min_cutoff_hz: float
                    ) -> dict[int, float]:
    """The Q cut-offs after the growth rule (module doc): {} if none changes."""
    if not grown:
        return {}
    lo = min(g[1][0] for g in grown)
    target = max(min_cutoff_hz, np.floor(0.7 * lo * 2 + 1e-9) / 2)   # on the 0.5 Hz grid
    return {j: float(target) for j, fc in cutoffs.items() if fc > target}


@dataclass
class Guard:
    """Settings of :func:`guard` (module doc)."""

    factor: float = 1.5
    min_gain: float = 0.1
    torque_share: float = 0.5
    growth: float = 1.5
    min_cutoff_hz: float = 5.0
    settle: float = 0.8
    settle_min_gain: float = 0.25


def settled_gain(rms_total: list[float], gain: float, g: Guard) -> tuple[float, str]:
    """The gain of the next update by the settle rule (module doc), from the total error RMS
    of every complete trial so far (the last one just run): (gain, '' or why it fell).
    ``g.settle`` 0 switches the rule off."""
    if g.settle <= 0 or len(rms_total) < 2 or gain <= g.settle_min_gain:
        return gain, ""
    last, prev = rms_total[-1], rms_total[-2]
    if last <= g.settle * prev:
        return gain, ""
    new = max(g.settle_min_gain, gain / 2)
    return new, (f"settled: trial error RMS {last:.4g} is above {g.settle:g} x the previous "
                 f"trial's ({prev:.4g}): gain {gain:g} -> {new:g}")


def guard(rms_total: list[float], gain: float, u_next, d_max, tau_max, g: Guard) -> dict:
    """What the next trial runs with, from the total error RMS of every complete trial so
    far (the last one just run), the current gain and the update u_next.

    Returns {"action": "learn" | "revert" | "stop", "gain": next gain, "best": index of the
    best trial, "reason": text}. ``revert``: run the best trial's u again with the halved
    gain (its update is discarded); ``stop``: the gain would fall below g.min_gain."""
    best = int(np.argmin(rms_total))
    last = rms_total[-1]
    reason = ""
    if len(rms_total) > 1 and last > g.factor * rms_total[best]:
        reason = (f"trial error RMS {last:.4g} exceeds {g.factor:g} x the best "
                  f"({rms_total[best]:.4g}, trial {best + 1})")
    else:
        need = torque_need(u_next, d_max)
        over = np.flatnonzero(need > g.torque_share * np.asarray(tau_max, float))
        if over.size:
            j = int(over[0])
            reason = (f"the update needs {need[j]:.3g} N·m of feedforward torque on joint "
                      f"{j + 1}, above {g.torque_share:g} of its limit {tau_max[j]:g} N·m")
    if not reason:
        return {"action": "learn", "gain": gain, "best": best, "reason": ""}
    new_gain = gain / 2
    if new_gain < g.min_gain:
        return {"action": "stop", "gain": new_gain, "best": best,
                "reason": reason + f"; the gain would fall to {new_gain:.3g} < {g.min_gain:g}"}
    return {"action": "revert", "gain": new_gain, "best": best,
            "reason": reason + f": back to trial {best + 1}'s u, gain {gain:g} -> {new_gain:g}"}
