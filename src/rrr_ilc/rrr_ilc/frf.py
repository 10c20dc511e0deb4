"""Frequency-response measurement from periodic excitation (docs/frf.md). ROS-free.

The excitation r is added to the linearised input v of one joint (the channel u_ilc uses,
docs/method.md §5.1) while the arm holds a static posture under computed torque and
feedback C. In the closed loop the excitation reaches the plant input as the total
linearised input u = S r and the angle as q = P S r, so

    PS = Q / R,   S = U / R,   P = PS / S

at every excited frequency line (Q, U, R the DFTs, averaged over periods): the plant P
follows without the bias a direct estimate Q / U would get from the feedback (the noise
in q returns through C into u). The cross terms (excite joint i, measure joint j) come
from the same trial.

The excitation is periodic (a multisine, or a periodic random signal), so its DFT over a
whole number of periods has no leakage; the first ``skip`` periods (the transient) are
dropped. Per line, the spread over periods gives the coherence

    gamma^2 = |mean_p Y_p|^2 / mean_p |Y_p|^2      (1: every period the same, 0: noise)

and the standard deviation of the mean. scipy.signal.csd/coherence (Welch) are the tools
for non-periodic data; with a periodic excitation the per-period DFT is exact and Welch's
windows would only smear the lines, so it is done here with numpy's FFT.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SHAPES = ("flat", "rising")
KINDS = ("multisine", "random")


class FrfError(ValueError):
    """Bad excitation settings or data; names the field and the value."""


@dataclass
class Excitation:
    """A periodic excitation of one joint's linearised input [rad/s²].

    n_period: samples per period (frequency resolution fs / n_period); periods: recorded
    periods, skip: leading periods dropped as transient (both of the signal's length
    (skip + periods) * n_period); f_lo_hz .. f_hi_hz: the excited band (every line in it);
    rms: RMS of the signal [rad/s²]; shape: amplitude per line ``flat`` or ``rising``
    (proportional to f above f_knee_hz: the double integrator's response falls with f², so
    this keeps the angle's response above the encoder's quantisation at high frequency);
    low_boost: the amplitude of the lines at or below f_boost_hz is multiplied by this (the
    few low lines cost little RMS, and a larger motion there keeps the response above the
    friction's stick-slip, which otherwise makes the low-frequency response amplitude
    dependent: docs/frf.md §2);
    kind: ``multisine`` (Schroeder phases: low crest factor) or ``random`` (random phases
    and Rayleigh amplitudes, one period repeated); seed: of the random kind's draw.
    """

    n_period: int = 1000
    periods: int = 6
    skip: int = 1
    f_lo_hz: float = 1.0
    f_hi_hz: float = 250.0
    rms: float = 30.0
    shape: str = "rising"
    f_knee_hz: float = 20.0
    low_boost: float = 1.0
    f_boost_hz: float = 10.0
    kind: str = "multisine"
    seed: int = 0
    fs: float = 1000.0

    def check(self) -> None:
        nyq = self.fs / 2
        df = self.fs / max(self.n_period, 1)
        if self.n_period < 16:
            raise FrfError(f"n_period {self.n_period}: at least 16 samples per period")
        if self.periods < 2:
            raise FrfError(f"periods {self.periods}: at least 2 (the coherence needs a spread)")
        if self.skip < 0:
            raise FrfError(f"skip {self.skip}: must be >= 0")
        if not (0 < self.f_lo_hz <= self.f_hi_hz < nyq):
            raise FrfError(f"band {self.f_lo_hz}..{self.f_hi_hz} Hz: need 0 < f_lo <= f_hi < "
                           f"{nyq:g} Hz (Nyquist)")
        if self.f_hi_hz - self.f_lo_hz < df and round(self.f_lo_hz / df) * df < self.f_lo_hz:
            raise FrfError(f"band {self.f_lo_hz}..{self.f_hi_hz} Hz holds no line of the "
                           f"{df:g} Hz grid (n_period {self.n_period})")
        if not (np.isfinite(self.rms) and self.rms > 0):
            raise FrfError(f"rms {self.rms}: must be a positive finite number [rad/s²]")
        if self.shape not in SHAPES:
            raise FrfError(f"shape {self.shape!r}: one of {', '.join(SHAPES)}")
        if self.kind not in KINDS:
            raise FrfError(f"kind {self.kind!r}: one of {', '.join(KINDS)}")
        if self.shape == "rising" and not self.f_knee_hz > 0:
            raise FrfError(f"f_knee_hz {self.f_knee_hz}: must be > 0")
        if not (np.isfinite(self.low_boost) and self.low_boost >= 1):
            raise FrfError(f"low_boost {self.low_boost}: must be >= 1")
        if not (np.isfinite(self.f_boost_hz) and self.f_boost_hz >= 0):
            raise FrfError(f"f_boost_hz {self.f_boost_hz}: must be >= 0")

    @property
    def lines(self) -> np.ndarray:
        """DFT bins (of one period) that are excited."""
        df = self.fs / self.n_period
        lo = int(np.ceil(self.f_lo_hz / df - 1e-9))
        hi = int(np.floor(self.f_hi_hz / df + 1e-9))
        return np.arange(max(lo, 1), hi + 1)

    @property
    def f_hz(self) -> np.ndarray:
        return self.lines * self.fs / self.n_period

    @property
    def n(self) -> int:
        """Samples of the whole signal."""
        return (self.skip + self.periods) * self.n_period

    def period(self) -> np.ndarray:
        """One period (n_period,) [rad/s²] with RMS ``rms``."""
        self.check()
        lines = self.lines
        f = self.f_hz
        amp = np.ones(len(lines))
        if self.shape == "rising":
            amp = np.maximum(1.0, f / self.f_knee_hz)
        amp = np.where(f <= self.f_boost_hz + 1e-9, amp * self.low_boost, amp)
        if self.kind == "multisine":
            # Schroeder phases for an arbitrary amplitude spectrum: low crest factor
            p = amp**2 / np.sum(amp**2)
            phase = -2 * np.pi * np.cumsum(np.concatenate(([0.0], np.cumsum(p)[:-1])))
        else:
            rng = np.random.default_rng(self.seed)
            phase = rng.uniform(0, 2 * np.pi, len(lines))
            amp = amp * rng.rayleigh(1.0, len(lines))
        spec = np.zeros(self.n_period // 2 + 1, dtype=complex)
        spec[lines] = amp * np.exp(1j * phase)
        x = np.fft.irfft(spec, n=self.n_period)
        return x * (self.rms / np.sqrt(np.mean(x**2)))

    def signal(self) -> np.ndarray:
        """The whole excitation (n,) [rad/s²]: (skip + periods) repetitions of one period."""
        return np.tile(self.period(), self.skip + self.periods)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, d: dict) -> "Excitation":
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise FrfError(f"unknown excitation field(s) {sorted(unknown)}; known: "
                           f"{sorted(cls.__dataclass_fields__)}")
        ex = cls(**d)
        ex.check()
        return ex


@dataclass
class LineSpectrum:
    """The period-averaged DFT of a signal at the excited lines: mean (nf,) complex, the
    per-period spread ``var`` (nf,) (variance of one period's DFT), ``periods``."""

    mean: np.ndarray
    var: np.ndarray
    periods: int


def line_spectrum(x, ex: Excitation, what: str = "signal") -> LineSpectrum:
    """Per-period DFTs of x (the excitation's n samples or more, aligned with it) at the
    excited lines, after dropping ``skip`` periods. Raises FrfError naming ``what``."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise FrfError(f"{what}: expected one signal (n,), got shape {x.shape}")
    if x.shape[0] < ex.n:
        raise FrfError(f"{what}: {x.shape[0]} samples, the excitation needs {ex.n}")
    bad = np.flatnonzero(~np.isfinite(x[:ex.n]))
    if bad.size:
        raise FrfError(f"{what}: non-finite value at sample {int(bad[0])}")
    per = x[ex.skip * ex.n_period:ex.n].reshape(ex.periods, ex.n_period)
    per = per - per.mean(axis=1, keepdims=True)    # offsets and drift per period
    X = np.fft.rfft(per, axis=1)[:, ex.lines]
    mean = X.mean(axis=0)
    var = np.mean(np.abs(X - mean) ** 2, axis=0) * ex.periods / (ex.periods - 1)
    return LineSpectrum(mean, var, ex.periods)


@dataclass
class Frf:
    """A measured frequency response H = Y / R at frequencies f_hz (nf,).

    coherence: |mean Y|² / mean |Y|² per line (periodic excitation); sigma: standard
    deviation of H from the spread over periods (complex: of its modulus); name: e.g.
    ``PS_11`` (output 1, input 1), meta: posture etc.
    """

    f_hz: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    sigma: np.ndarray
    name: str = ""
    meta: dict = field(default_factory=dict)


def frf_ratio(y: LineSpectrum, r: LineSpectrum, ex: Excitation, name: str = "") -> Frf:
    """H = mean Y / mean R at the excited lines, with the coherence of Y (the excitation is
    known exactly, so its own spread is round-off) and the standard deviation of H."""
    if np.any(np.abs(r.mean) == 0):
        raise FrfError(f"{name or 'FRF'}: the reference signal has no power at an excited line")
    H = y.mean / r.mean
    power = np.abs(y.mean) ** 2 + y.var * (y.periods - 1) / y.periods
    coh = np.where(power > 0, np.abs(y.mean) ** 2 / np.where(power > 0, power, 1), 0.0)
    sigma = np.sqrt(y.var / y.periods) / np.abs(r.mean)
    return Frf(ex.f_hz.copy(), H, np.clip(coh, 0.0, 1.0), sigma, name)


@dataclass
class ClosedLoopFrf:
    """The closed-loop estimates of one excited joint i: PS[j] (j = 0..2, output joint j's
    angle), S (own linearised input), P = PS[i] / S."""

    joint: int
    PS: list[Frf]
    S: Frf
    P: Frf


def closed_loop_frf(r, u, q, ex: Excitation, joint: int, meta: dict | None = None) -> ClosedLoopFrf:
    """FRFs of a trial that excited ``joint`` (0-based) with r (n,) [rad/s²]: u (n, 3) the
    total linearised input [rad/s²] the controller applied, q (n, 3) the measured angles
    [rad], all aligned sample by sample."""
    u = np.asarray(u, dtype=float)
    q = np.asarray(q, dtype=float)
    if u.ndim != 2 or u.shape[1] != 3 or q.ndim != 2 or q.shape[1] != 3:
        raise FrfError(f"u and q must be (n, 3), got {u.shape} and {q.shape}")
    if not 0 <= joint <= 2:
        raise FrfError(f"joint {joint}: 0, 1 or 2")
    R = line_spectrum(r, ex, "excitation r")
    meta = dict(meta or {}, joint=joint + 1)
    PS = [frf_ratio(line_spectrum(q[:, j], ex, f"q{j + 1}"), R, ex, f"PS_{j + 1}{joint + 1}")
          for j in range(3)]
    S = frf_ratio(line_spectrum(u[:, joint], ex, f"u{joint + 1}"), R, ex, f"S_{joint + 1}")
    for f in (*PS, S):
        f.meta = dict(meta)
    own = PS[joint]
    P = Frf(own.f_hz, own.H / S.H, np.minimum(own.coherence, S.coherence),
            np.abs(own.H / S.H) * np.hypot(own.sigma / np.abs(own.H), S.sigma / np.abs(S.H)),
            f"P_{joint + 1}", dict(meta))
    return ClosedLoopFrf(joint, PS, S, P)


def nominal_average(H: np.ndarray) -> np.ndarray:
    """The average over postures of H (n_postures, nf) complex (docs/method.md §6.2)."""
    return np.mean(np.asarray(H), axis=0)


def nominal_minmax(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre and radius of the smallest circle in the complex plane that covers every
    posture's H[:, f], per frequency (H (n_postures, nf)): the min-max nominal FRF.
    Welzl's algorithm on each frequency's points (exact; a handful of points)."""
    H = np.asarray(H, dtype=complex)
    centre = np.empty(H.shape[1], dtype=complex)
    radius = np.empty(H.shape[1])
    for i in range(H.shape[1]):
        centre[i], radius[i] = _min_circle(list(H[:, i]))
    return centre, radius


def _circle2(a, b):
    c = (a + b) / 2
    return c, abs(a - c)


def _circle3(a, b, c):
    ax, ay, bx, by, cx, cy = a.real, a.imag, b.real, b.imag, c.real, c.imag
    d = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    if abs(d) < 1e-300:   # collinear: the widest pair's circle
        return max((_circle2(a, b), _circle2(a, c), _circle2(b, c)), key=lambda t: t[1])
    ux = ((ax**2 + ay**2) * (by - cy) + (bx**2 + by**2) * (cy - ay) + (cx**2 + cy**2) * (ay - by)) / d
    uy = ((ax**2 + ay**2) * (cx - bx) + (bx**2 + by**2) * (ax - cx) + (cx**2 + cy**2) * (bx - ax)) / d
    o = complex(ux, uy)
    return o, abs(a - o)


def _inside(c, p, tol=1e-12):
    return abs(p - c[0]) <= c[1] * (1 + tol) + 1e-300


def _min_circle(pts):
    """Smallest enclosing circle (iterative Welzl, deterministic order)."""
    c = (pts[0], 0.0)
    for i in range(1, len(pts)):
        if _inside(c, pts[i]):
            continue
        c = (pts[i], 0.0)
        for j in range(i):
            if _inside(c, pts[j]):
                continue
            c = _circle2(pts[i], pts[j])
            for k in range(j):
                if not _inside(c, pts[k]):
                    c = _circle3(pts[i], pts[j], pts[k])
    return c


def cross_coupling(PS: list[Frf], joint: int, bands_hz, k_sigma: float = 3.0) -> list[dict]:
    """The largest |PS_ji| / |PS_ii| (j != i) per band [lo, hi) Hz for excited ``joint``,
    over the lines where the cross term is measured (|PS_ji| > k_sigma · its sigma); where it
    is not, the other joints' motion is not caused by the excitation (friction, noise) and
    only bounds the coupling: ``floor`` is the largest k_sigma · sigma_ji / |PS_ii| there."""
    own = np.abs(PS[joint].H)
    f = PS[joint].f_hz
    out = []
    for lo, hi in bands_hz:
        m = (f >= lo) & (f < hi)
        worst, at, by, floor = 0.0, None, None, 0.0
        for j, fr in enumerate(PS):
            if j == joint or not m.any():
                continue
            sig = np.abs(fr.H[m]) > k_sigma * fr.sigma[m]
            ratio = np.where(sig, np.abs(fr.H[m]) / own[m], 0.0)
            floor = max(floor, float(np.max(np.where(~sig, k_sigma * fr.sigma[m] / own[m], 0.0))))
            i = int(np.argmax(ratio))
            if ratio[i] > worst:
                worst, at, by = float(ratio[i]), float(f[m][i]), j + 1
        out.append({"band_hz": [lo, hi], "max_ratio": worst, "at_hz": at, "output_joint": by,
                    "floor": floor})
    return out
