"""Repeated circles in the vertical plane y = y_c (docs/method.md §3.2).

x = r cos φ, y = y_c, z = A + r sin φ. Per circle (duration tf, local time τ) φ follows a
trapezoidal speed profile: accelerate for k tf, constant φ̇ = c2 = V/r, decelerate for k tf,
with V = 2πr / (tf (1 − k)) and c1 = V / (k tf r):

    τ ∈ [0, k tf]:            φ = c1 τ²/2,               φ̇ = c1 τ,          φ̈ = c1
    τ ∈ (k tf, (1 − k) tf]:   φ = c2 τ − c2 k tf / 2,    φ̇ = c2,            φ̈ = 0
    τ ∈ ((1 − k) tf, tf]:     φ = 2π − c1 (tf − τ)²/2,   φ̇ = c1 (tf − τ),   φ̈ = −c1

The deceleration branch is the mirror image of the acceleration one. Checked: at τ = k tf
both first branches give φ = c2 k tf/2 and φ̇ = c2 (c1 k tf = c2); at τ = (1 − k) tf the
middle branch gives c2 tf (1 − 3k/2) and the last 2π − c2 k tf/2, equal because
c2 tf (1 − k) = 2π by the choice of V. So φ is C¹, φ(tf) = 2π, and the peak tip speed is V.

Direction: "ccw" is φ increasing (counter-clockwise in the x–z plane drawn with x to the
right and z up, i.e. as seen looking along +y; the angular momentum about the centre has
y-component −r² φ̇ < 0); "cw" multiplies φ and its derivatives by −1; "alternate" runs
circle 0 ccw, circle 1 cw, and so on. Every circle starts and ends at rest at φ = 0, the
point (r, y_c, A).
"""
from __future__ import annotations

import math
from numbers import Integral

import numpy as np

from .errors import TrajectoryError
from .checks import number as _number

TWO_PI = 2.0 * math.pi
DIRECTIONS = ("ccw", "cw", "alternate")


class Circle:
    """``n_circles`` circles of radius ``r`` [m] about (0, y_c, A), each ``tf`` [s] long,
    with acceleration fraction ``k`` ∈ (0, 0.5]. See the module docstring (docs/method.md §3.2).
    Defaults are those of config/trajectory.yaml except n_circles (1 here, 3 there)."""

    def __init__(self, r: float = 0.1, tf: float = 2.0, k: float = 0.2, A: float = 0.5,
                 y_c: float = -0.45, n_circles: int = 1, direction: str = "ccw"):
        self.r = _number(r, "circle.r")
        self.tf = _number(tf, "circle.tf")
        self.k = _number(k, "circle.k")
        self.A = _number(A, "circle.A")
        self.y_c = _number(y_c, "circle.y_c")
        if self.r <= 0.0:
            raise TrajectoryError(f"circle.r must be > 0 m, got {r!r}")
        if self.tf <= 0.0:
            raise TrajectoryError(f"circle.tf must be > 0 s, got {tf!r}")
        if not 0.0 < self.k <= 0.5:
            raise TrajectoryError(f"circle.k must be in (0, 0.5], got {k!r}")
        if isinstance(n_circles, bool) or not isinstance(n_circles, Integral) or n_circles < 1:
            raise TrajectoryError(f"circle.n_circles must be an integer >= 1, got {n_circles!r}")
        if direction not in DIRECTIONS:
            raise TrajectoryError(f"circle.direction must be one of {DIRECTIONS}, got {direction!r}")
        self.n_circles = int(n_circles)
        self.direction = direction
        self.V = TWO_PI * self.r / (self.tf * (1.0 - self.k))
        self.c1 = self.V / (self.k * self.tf * self.r)
        self.c2 = self.V / self.r
        self.duration = self.n_circles * self.tf

    @property
    def start(self) -> tuple[float, float, float]:
        """The tip position at φ = 0 (start and end of every circle)."""
        return (self.r, self.y_c, self.A)

    # -- phase ------------------------------------------------------------------------
    def _local(self, t: float) -> tuple[int, float]:
        """(circle index f, local time τ) for t clamped to [0, duration]."""
        tf = self.tf
        if t <= 0.0:
            return 0, 0.0
        if t >= self.duration:
            return self.n_circles - 1, tf
        f = min(int(t // tf), self.n_circles - 1)
        return f, t - f * tf

    def phase(self, t: float) -> tuple[float, float, float]:
        """(φ, φ̇, φ̈) at path time t, signed by the direction; φ accumulates over circles
        (ccw: φ = 2π f + φ_local), alternate restarts from 0 each circle."""
        f, tau = self._local(t)
        tf, k, c1, c2 = self.tf, self.k, self.c1, self.c2
        if tau <= k * tf:
            ph, phd, phdd = 0.5 * c1 * tau * tau, c1 * tau, c1
        elif tau <= (1.0 - k) * tf:
            ph, phd, phdd = c2 * tau - 0.5 * c2 * tf * k, c2, 0.0
        else:
            rem = tf - tau
            ph, phd, phdd = TWO_PI - 0.5 * c1 * rem * rem, c1 * rem, -c1
        if self.direction == "alternate":
            sign = 1.0 if f % 2 == 0 else -1.0
        else:
            ph += TWO_PI * f
            sign = 1.0 if self.direction == "ccw" else -1.0
        return sign * ph, sign * phd, sign * phdd

    def phase_v(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised ``phase``."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)
        tf, k, c1, c2 = self.tf, self.k, self.c1, self.c2
        f = np.minimum(np.floor(t / tf), self.n_circles - 1)
        tau = t - f * tf
        acc = tau <= k * tf
        mid = ~acc & (tau <= (1.0 - k) * tf)
        # otherwise: deceleration (the last branch of each np.where)
        rem = tf - tau
        ph = np.where(acc, 0.5 * c1 * tau * tau,
                      np.where(mid, c2 * tau - 0.5 * c2 * tf * k, TWO_PI - 0.5 * c1 * rem * rem))
        phd = np.where(acc, c1 * tau, np.where(mid, c2, c1 * rem))
        phdd = np.where(acc, c1, np.where(mid, 0.0, -c1))
        if self.direction == "alternate":
            sign = np.where(f % 2 == 0, 1.0, -1.0)
        else:
            ph = ph + TWO_PI * f
            sign = 1.0 if self.direction == "ccw" else -1.0
        return sign * ph, sign * phd, sign * phdd

    # -- tip ----------------------------------------------------------------------------
    def sample(self, t: float) -> np.ndarray:
        """Tip 9-vector at path time t (docs/method.md §3.2)."""
        ph, phd, phdd = self.phase(t)
        r = self.r
        c, s = math.cos(ph), math.sin(ph)
        w2 = phd * phd
        return np.array([r * c, self.y_c, self.A + r * s,
                         -r * s * phd, 0.0, r * c * phd,
                         -r * (c * w2 + s * phdd), 0.0, r * (c * phdd - s * w2)])

    def evaluate(self, t) -> np.ndarray:
        """Tip 9-vectors (N, 9) at path times t (N,)."""
        ph, phd, phdd = self.phase_v(t)
        r = self.r
        c, s = np.cos(ph), np.sin(ph)
        w2 = phd * phd
        out = np.zeros((ph.size, 9))
        out[:, 0] = r * c
        out[:, 1] = self.y_c
        out[:, 2] = self.A + r * s
        out[:, 3] = -r * s * phd
        out[:, 5] = r * c * phd
        out[:, 6] = -r * (c * w2 + s * phdd)
        out[:, 8] = r * (c * phdd - s * w2)
        return out
