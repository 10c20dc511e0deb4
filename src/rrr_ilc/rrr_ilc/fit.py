"""Parametric discrete-time SISO models fitted to a measured FRF (docs/frf.md). ROS-free.

Model (z = exp(j 2 pi f Ts)):

    G(z) = z^-d · B(z^-1) / ((1 - z^-1)^r · A(z^-1)),   A(0) = 1

with the delay d [samples] and r rigid-body poles at z = 1 given (the plant P after the
linearisation: r = 2; the closed-loop process sensitivity PS: r = 0), so only the
remaining dynamics B / A are fitted, to H~ = G · z^d · (1 - z^-1)^r.

Why here and not a library: python-control has no FRF fit (python-control issue #550),
scipy has no invfreqz (scipy issue #4497), slycot's sb10yd fits only stable minimum-phase
models (a non-minimum-phase fit is what ZPETC is for); scikit-rf's VectorFitting fits
continuous pole-residue models through its Network class, and the fixed delay and
rigid-body factor would have to be worked around. So: Sanathanan-Koerner iterations
(a linear least-squares problem per iteration, numpy) started from Levy's estimate, then
refined by scipy.optimize.least_squares on the relative error log(G / H), weighted by the
coherence. Unstable poles of A are reflected into the unit circle (a model for ZPETC must
have stable poles) and the refinement repeated.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize


class FitError(ValueError):
    """A fit that cannot be made (too few lines, bad orders, non-finite data)."""


@dataclass
class DiscreteModel:
    """G(z) = z^-delay · (b[0] + b[1] z^-1 + ...) / ((1 - z^-1)^rigid · (1 + a[1] z^-1 + ...)).

    b, a: coefficient arrays (a[0] = 1); fs: sample rate [Hz]."""

    b: np.ndarray
    a: np.ndarray
    delay: int = 0
    rigid: int = 0
    fs: float = 1000.0

    def response(self, f_hz) -> np.ndarray:
        """G at f_hz (complex)."""
        zi = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) / self.fs)
        return (zi**self.delay * np.polyval(self.b[::-1], zi) / np.polyval(self.a[::-1], zi)
                / (1 - zi) ** self.rigid)

    @property
    def poles(self) -> np.ndarray:
        """Roots in z of A (the rigid-body poles at 1 not included)."""
        return np.roots(self.a) if len(self.a) > 1 else np.zeros(0)

    @property
    def zeros(self) -> np.ndarray:
        """Roots in z of B."""
        b = np.trim_zeros(self.b, "f")
        return np.roots(b) if len(b) > 1 else np.zeros(0)

    def to_dict(self) -> dict:
        return {"b": [float(x) for x in self.b], "a": [float(x) for x in self.a],
                "delay": int(self.delay), "rigid": int(self.rigid), "fs": float(self.fs)}

    @classmethod
    def from_dict(cls, d: dict, where: str = "model") -> "DiscreteModel":
        try:
            m = cls(np.asarray(d["b"], dtype=float), np.asarray(d["a"], dtype=float),
                    int(d.get("delay", 0)), int(d.get("rigid", 0)), float(d.get("fs", 1000.0)))
        except (KeyError, TypeError, ValueError) as ex:
            raise FitError(f"{where}: needs b, a (lists of numbers), delay, rigid, fs: {ex}") from None
        if m.a.size == 0 or m.a[0] != 1.0 or m.b.size == 0:
            raise FitError(f"{where}: a must start with 1 and b must not be empty")
        if not (np.all(np.isfinite(m.a)) and np.all(np.isfinite(m.b))):
            raise FitError(f"{where}: non-finite coefficient")
        return m


@dataclass
class FitResult:
    model: DiscreteModel
    nb: int
    na: int
    rel_error: np.ndarray      # |G / H - 1| per line of the fit band
    f_hz: np.ndarray           # the fit band's lines
    iterations: int


def _basis(zi, n):
    return zi[:, None] ** np.arange(n + 1)[None, :]


def _sk(Ht, zi, w, nb, na, iters):
    """Sanathanan-Koerner: minimise sum w |B - Ht A|^2 / |A_prev|^2, a0 = 1."""
    Zb = _basis(zi, nb)
    Za = _basis(zi, na)[:, 1:]
    prev = np.ones(len(zi), dtype=complex)
    b = a = None
    for _ in range(iters):
        s = w / np.abs(prev)
        M = np.hstack([Zb, -Ht[:, None] * Za]) * s[:, None]
        rhs = Ht * s
        Mr = np.vstack([M.real, M.imag])
        rr = np.concatenate([rhs.real, rhs.imag])
        sol, *_ = np.linalg.lstsq(Mr, rr, rcond=None)
        b, a = sol[:nb + 1], np.concatenate(([1.0], sol[nb + 1:]))
        new = Za @ a[1:] + 1.0 if na else np.ones(len(zi), dtype=complex)
        if np.allclose(new, prev, rtol=1e-10, atol=1e-12):
            break
        prev = new
    return b, a


def _stabilise(a, radius=0.999):
    """Reflect roots of A outside |z| < radius into the circle (1 / conj(p))."""
    if len(a) <= 1:
        return a
    r = np.roots(a)
    out = np.abs(r) >= radius
    if not out.any():
        return a
    r[out] = 1 / np.conj(r[out])
    r = np.where(np.abs(r) >= radius, r / np.abs(r) * radius * 0.999, r)
    return np.real(np.poly(r))


def fit(f_hz, H, nb: int, na: int, delay: int = 0, rigid: int = 0, fs: float = 1000.0,
        weight=None, f_max_hz: float | None = None, sk_iterations: int = 30) -> FitResult:
    """Fit G (see module doc) with orders nb (numerator), na (denominator) to H at f_hz,
    lines below f_max_hz only; weight (nf,) >= 0 (e.g. the coherence; default 1) times
    1/|H| (relative error)."""
    f = np.asarray(f_hz, dtype=float)
    H = np.asarray(H, dtype=complex)
    if f.shape != H.shape or f.ndim != 1:
        raise FitError(f"f_hz {f.shape} and H {H.shape} must be one-dimensional and alike")
    if nb < 0 or na < 0:
        raise FitError(f"orders nb {nb}, na {na} must be >= 0")
    m = np.isfinite(H) & (np.abs(H) > 0) & (f > 0)
    if f_max_hz is not None:
        m &= f <= f_max_hz
    w = np.ones_like(f) if weight is None else np.asarray(weight, dtype=float)
    m &= w > 0
    npar = nb + 1 + na
    if m.sum() < npar + 1:
        raise FitError(f"{int(m.sum())} usable lines below {f_max_hz} Hz for {npar} parameters")
    f, H, w = f[m], H[m], w[m]
    zi = np.exp(-2j * np.pi * f / fs)
    Ht = H * zi ** (-delay) * (1 - zi) ** rigid
    wr = w / np.abs(Ht)
    b, a = _sk(Ht, zi, wr, nb, na, sk_iterations)
    a = _stabilise(a)

    def model(x):
        bb, aa = x[:nb + 1], np.concatenate(([1.0], x[nb + 1:]))
        return np.polyval(bb[::-1], zi) / np.polyval(aa[::-1], zi)

    sw = np.sqrt(w)

    def resid(x):
        r = np.log(model(x) / Ht)
        return np.concatenate([sw * r.real, sw * r.imag])

    it = 0
    x = np.concatenate([b, a[1:]])
    for it in range(1, 4):
        sol = scipy.optimize.least_squares(resid, x, method="lm", xtol=1e-12, ftol=1e-12,
                                           max_nfev=2000 * len(x))
        a_new = _stabilise(np.concatenate(([1.0], sol.x[nb + 1:])))
        x = np.concatenate([sol.x[:nb + 1], a_new[1:]])
        if np.allclose(a_new[1:], sol.x[nb + 1:]):
            break
    bb, aa = x[:nb + 1], np.concatenate(([1.0], x[nb + 1:]))
    mod = DiscreteModel(bb, aa, delay, rigid, fs)
    err = np.abs(mod.response(f) / H - 1)
    return FitResult(mod, nb, na, err, f, it)


def fit_auto(f_hz, H, delay: int = 0, rigid: int = 0, fs: float = 1000.0, weight=None,
             f_max_hz: float | None = None, max_order: int = 8,
             tolerance: float = 0.25) -> tuple[FitResult, list[dict]]:
    """Fits of equal orders n = 1 .. max_order (nb = na = n); the lowest order whose median
    relative error is at most (1 + ``tolerance``) times the best order's (or below 0.02).
    Returns the choice and every order's summary."""
    results, table = [], []
    for n in range(1, max_order + 1):
        try:
            r = fit(f_hz, H, n, n, delay, rigid, fs, weight, f_max_hz)
        except (FitError, np.linalg.LinAlgError, ValueError) as ex:
            table.append({"order": n, "error": str(ex)})
            continue
        results.append(r)
        table.append({"order": n, "median_rel_error": float(np.median(r.rel_error)),
                      "max_rel_error": float(np.max(r.rel_error))})
    if not results:
        raise FitError("no order could be fitted: " + "; ".join(t.get("error", "") for t in table))
    best = min(float(np.median(r.rel_error)) for r in results)
    for r in results:
        if float(np.median(r.rel_error)) <= max(best * (1 + tolerance), 0.02):
            return r, table
    return results[-1], table


def band_errors(res: FitResult, bands_hz) -> list[dict]:
    """Median and max relative fit error per band [lo, hi) Hz."""
    out = []
    for lo, hi in bands_hz:
        m = (res.f_hz >= lo) & (res.f_hz < hi)
        out.append({"band_hz": [lo, hi],
                    "median_rel_error": float(np.median(res.rel_error[m])) if m.any() else None,
                    "max_rel_error": float(np.max(res.rel_error[m])) if m.any() else None})
    return out

