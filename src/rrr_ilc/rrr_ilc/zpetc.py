"""The learning filter L: a stable inverse of a discrete model by ZPETC (docs/frf.md). ROS-free.

For G(z) = z^-d B(z^-1) / A(z^-1) (rrr_ilc.fit.DiscreteModel with rigid = 0, e.g. the
nominal process sensitivity P⁰S), split B = B_s · B_u into the factors of its stable zeros
(inside the unit circle) and the others (on or outside it). Zero Phase Error Tracking Control (Tomizuka, 1987):

    L(z) = z^d · A(z^-1) · B_u(z) / (B_s(z^-1) · B_u(1)²)

inverts the poles and the stable zeros, and cancels the phase of the unstable zeros:

    L G = B_u(z) B_u(z^-1) / B_u(1)² = |B_u(e^jw)|² / B_u(1)²       (real, >= 0, 1 at DC)

A complex pair of zeros in the ring ``ring_radius`` <= |z| < 1/``radius`` (a lightly
damped anti-resonance that the fit put just outside or just inside the circle) is not
phase-cancelled: |B_u|² / B_u(1)² of such a pair is ~|1 - z|⁻⁴ times larger at high
frequency than at DC (10⁴-10⁵ for an anti-resonance at 10-20 Hz), which no Q could
tame. Such a pair is moved to radius ``ring_radius`` (0.995, the same angle) and inverted
like a stable zero; the gain is kept at DC (the pair's factor is scaled to its DC value).
L G then has |.| ≈ 1 away from the anti-resonance (within 1 % and 10° of phase 10 Hz from
it, the phase error falling with the distance), and a dip of a few Hz around it where the
model's zero is not cancelled: the Q design sees both through the measured postures
(docs/frf.md §4).

A real zero in that ring (0.995 <= z < 1/0.98) is the zero at z = 1 of a loop with
integral action (its PS vanishes at DC), which a fit places a hair inside or outside the
circle. Phase cancellation would divide by B_u(1)² ≈ 0, and inverting a zero outside the
circle is unstable; L inverts it as the leaky integrator 1 / (1 - leak_radius z^-1)
(0.999) instead, so L G is close to the first-order high-pass (1 - z^-1) / (1 - 0.999 z^-1),
corner (1 - 0.999) fs / 2 pi = 0.16 Hz: zero at DC (where the feedback's integral action
already removes a constant error), within 4 % of 1 from 5 Hz on.

L is non-causal (z^d and B_u(z) use later samples), so it is applied offline to a whole
recorded signal (:meth:`Zpetc.apply`): the causal part A / B_s by scipy.signal.lfilter from
rest, then the advance, a finite impulse response read forward; samples after the end of
the signal are taken as zero (an error at rest after the trial).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from rrr_ilc.fit import DiscreteModel, FitError

#: zeros with |z| >= this are treated as unstable (their phase is cancelled, not inverted)
STABLE_RADIUS = 0.98
#: radius a near-circle zero pair is moved to before it is inverted (module doc)
RING_RADIUS = 0.995
#: pole of the leaky integrator that inverts the integral action's zero near z = 1 (module doc)
LEAK_RADIUS = 0.999
#: zeros near z = 1 at an angle below this [rad] (0.16 Hz at 1 kHz, the leaky integrator's
#: corner) are taken as real: a double real zero comes out of np.roots as such a pair
NEAR_REAL_RAD = 1e-3


@dataclass
class Zpetc:
    """L = z^advance · num(z^-1) / den(z^-1) · fir(z) (see module doc).

    num: A(z^-1) / B_u(1)², den: B_s(z^-1) (den[0] != 0), fir: B_u(z)'s coefficients of
    z^0, z^1, ... (the non-causal FIR), advance: d."""

    num: np.ndarray
    den: np.ndarray
    fir: np.ndarray
    advance: int
    fs: float = 1000.0

    def response(self, f_hz) -> np.ndarray:
        z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) / self.fs)
        zi = 1 / z
        return (z**self.advance * np.polyval(self.num[::-1], zi) / np.polyval(self.den[::-1], zi)
                * np.polyval(self.fir[::-1], z))

    def apply(self, x) -> np.ndarray:
        """L applied to x (n,) or (n, m) along axis 0 (see module doc)."""
        x = np.asarray(x, dtype=float)
        y = scipy.signal.lfilter(self.num, self.den, x, axis=0)
        n = x.shape[0]
        out = np.zeros_like(y)
        for k, c in enumerate(self.fir):
            s = k + self.advance
            if s < n:
                out[:n - s] += c * y[s:]
        return out

    def scaled(self, alpha: float) -> "Zpetc":
        """alpha · L."""
        return Zpetc(self.num * alpha, self.den, self.fir, self.advance, self.fs)

    def to_dict(self) -> dict:
        return {"num": [float(v) for v in self.num], "den": [float(v) for v in self.den],
                "fir": [float(v) for v in self.fir], "advance": int(self.advance),
                "fs": float(self.fs)}

    @classmethod
    def from_dict(cls, d: dict, where: str = "L") -> "Zpetc":
        try:
            z = cls(np.asarray(d["num"], float), np.asarray(d["den"], float),
                    np.asarray(d["fir"], float), int(d["advance"]), float(d.get("fs", 1000.0)))
        except (KeyError, TypeError, ValueError) as ex:
            raise FitError(f"{where}: needs num, den, fir, advance: {ex}") from None
        if z.den.size == 0 or z.den[0] == 0 or not np.all(np.isfinite(np.r_[z.num, z.den, z.fir])):
            raise FitError(f"{where}: den[0] must be non-zero and every coefficient finite")
        if np.any(np.abs(np.roots(z.den)) >= 1) if z.den.size > 1 else False:
            raise FitError(f"{where}: den has roots on or outside the unit circle (L unstable)")
        return z


def zpetc(model: DiscreteModel, radius: float = STABLE_RADIUS,
          ring_radius: float = RING_RADIUS, leak_radius: float = LEAK_RADIUS,
          allow_rigid: bool = False) -> Zpetc:
    """ZPETC of ``model`` (rigid = 0 unless ``allow_rigid``; poles inside the unit circle).
    Zeros inside the unit circle are inverted, except those in the ring ``ring_radius`` <=
    |z| < 1/``radius``: complex pairs there are moved to ``ring_radius`` and inverted, real
    positive ones are inverted as a leaky integrator; the rest are phase-cancelled (module
    doc). With ``allow_rigid`` the rigid-body poles at z = 1 become the finite differences
    (1 - z^-1)^rigid of the inverse: the plant's own inverse, for :class:`PlusController`."""
    if model.rigid and not allow_rigid:
        raise FitError("ZPETC needs a model without rigid-body poles at z = 1 (invert P S, not P)")
    if model.poles.size and np.max(np.abs(model.poles)) >= 1:
        raise FitError(f"ZPETC needs stable poles; the model has |p| = {np.max(np.abs(model.poles)):.4f}")
    b = np.asarray(model.b, float)
    # leading zero coefficients of B(z^-1) are extra delay
    lead = 0
    while lead < len(b) - 1 and b[lead] == 0:
        lead += 1
    b = b[lead:]
    gain = b[0]
    roots = np.roots(b) if len(b) > 1 else np.zeros(0)
    mag = np.abs(roots)
    # a pair within NEAR_REAL_RAD of the real axis next to z = 1 is a double real zero split
    # by round-off (a controller's double pole at 0.06 Hz, as a zero of P S): real, not a pair
    cplx = (np.abs(roots.imag) > 1e-9) & ~((roots.real > 0) & (np.abs(np.angle(roots)) < NEAR_REAL_RAD))
    in_ring = (mag >= ring_radius) & (mag < 1 / radius)
    ring = roots[cplx & in_ring]
    near_one = roots[~cplx & in_ring & (roots.real > 0)]       # integral action's zero at 1
    stable = roots[(mag < 1) & ~(cplx & in_ring) & ~(~cplx & in_ring & (roots.real > 0))]
    unstable = roots[~np.isin(roots, ring) & ~np.isin(roots, stable) & ~np.isin(roots, near_one)]
    moved = ring_radius * np.exp(1j * np.angle(ring))
    # keep the DC gain: prod(1 - z_i) over the ring over prod(1 - moved_i) (real for pairs)
    dc = float(np.real(np.prod(1 - ring) / np.prod(1 - moved))) if ring.size else 1.0
    leaky = np.full(near_one.size, leak_radius)   # 1 / (1 - r z^-1): a leaky integrator
    bs = gain * dc * np.atleast_1d(np.real(np.poly(np.r_[stable, moved, leaky])))  # B_s(z^-1)
    bu = np.atleast_1d(np.real(np.poly(unstable)))               # B_u(z^-1) = prod(1 - z_i z^-1)
    bu1 = float(np.sum(bu))
    if abs(bu1) < 1e-12:
        raise FitError("the model has a zero at z = 1: no inverse at DC")
    num = np.asarray(model.a, float)
    for _ in range(model.rigid):
        num = np.convolve(num, [1.0, -1.0])
    num = num / bu1**2
    # B_u(z) = sum bu_k z^k: the FIR read forward
    return Zpetc(num, bs, bu.copy(), model.delay + lead, model.fs)


@dataclass
class PlusController:
    """L = alpha · (P⁰⁻¹ + K): the learning filter of a loop whose controller K is known
    exactly (docs/frf.md §5, the H∞ laws). (P⁰S⁰)⁻¹ = (1 + P⁰K)/P⁰ = P⁰⁻¹ + K, so the
    inverse of the process sensitivity is the plant's own ZPETC inverse (``inverse``, of a
    model with its rigid-body poles: :func:`zpetc` with allow_rigid) plus the controller
    itself, run as its state space from rest (x⁺ = A x + B e, y = C x + D e). Nothing of
    high order is rooted or turned into a polynomial: the controller's slow poles, which
    cluster within 4e-4 of z = 1, would lose their places in a transfer function's
    coefficients (np.roots of one put them 3e-3 off)."""

    inverse: Zpetc
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: float
    alpha: float = 1.0

    @property
    def fs(self) -> float:
        return self.inverse.fs

    def _k_response(self, f_hz) -> np.ndarray:
        z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float)) / self.fs)
        n = self.A.shape[0]
        M = z[:, None, None] * np.eye(n)[None] - self.A[None]
        x = np.linalg.solve(M, np.broadcast_to(self.B.reshape(1, n, 1).astype(complex), (z.size, n, 1)))
        return (self.C.reshape(1, 1, n) @ x)[:, 0, 0] + self.D

    def response(self, f_hz) -> np.ndarray:
        return self.alpha * (self.inverse.response(f_hz) + self._k_response(f_hz))

    def impulse(self, n: int) -> np.ndarray:
        """The controller's first n impulse-response samples: D, C B, C A B, ..."""
        h = np.empty(n)
        v = self.B.astype(float).copy()
        if n:
            h[0] = self.D
        for k in range(1, n):
            h[k] = self.C @ v
            v = self.A @ v
        return h

    def apply(self, x) -> np.ndarray:
        """L applied to x (n,) or (n, m) along axis 0. The controller part is the
        convolution with its impulse response over the whole record (from rest; exact up to
        round-off: its slowest pole, 25 s, does not decay within a trial, so nothing is
        truncated), by FFT: one state-space recursion of n steps for any number of columns."""
        x = np.asarray(x, dtype=float)
        y = self.inverse.apply(x)
        n = x.shape[0]
        h = self.impulse(n)
        X = x.reshape(n, -1)
        Y = scipy.signal.fftconvolve(X, h[:, None], axes=0)[:n]
        return self.alpha * (y + Y.reshape(x.shape))

    def scaled(self, alpha: float) -> "PlusController":
        return PlusController(self.inverse, self.A, self.B, self.C, self.D, self.alpha * alpha)

    def to_dict(self) -> dict:
        return {"kind": "inverse_plus_controller", "alpha": float(self.alpha),
                "inverse": self.inverse.to_dict(),
                "controller": {"A": self.A.tolist(), "B": self.B.ravel().tolist(),
                               "C": self.C.ravel().tolist(), "D": float(self.D)}}

    @classmethod
    def from_dict(cls, d: dict, where: str = "L") -> "PlusController":
        try:
            inv = Zpetc.from_dict(d["inverse"], f"{where}.inverse")
            c = d["controller"]
            A = np.asarray(c["A"], float)
            B, C = np.asarray(c["B"], float).ravel(), np.asarray(c["C"], float).ravel()
            D, alpha = float(c["D"]), float(d.get("alpha", 1.0))
        except (KeyError, TypeError, ValueError) as ex:
            raise FitError(f"{where}: needs inverse and controller (A, B, C, D): {ex}") from None
        n = A.shape[0] if A.ndim == 2 else -1
        if A.ndim != 2 or A.shape != (n, n) or B.size != n or C.size != n:
            raise FitError(f"{where}.controller: A must be n x n and B, C of length n")
        if not np.all(np.isfinite(np.r_[A.ravel(), B, C, D, alpha])):
            raise FitError(f"{where}.controller: every entry must be finite")
        if n and np.max(np.abs(np.linalg.eigvals(A))) >= 1:
            raise FitError(f"{where}.controller: A has eigenvalues on or outside the unit circle")
        return cls(inv, A, B, C, D, alpha)


def l_from_dict(d: dict, where: str = "L"):
    """A stored L: :class:`PlusController` if its ``kind`` says so, else :class:`Zpetc`."""
    if isinstance(d, dict) and d.get("kind") == "inverse_plus_controller":
        return PlusController.from_dict(d, where)
    return Zpetc.from_dict(d, where)
