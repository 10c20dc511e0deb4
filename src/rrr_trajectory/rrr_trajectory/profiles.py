"""Rest-to-rest motion laws and the two start-up segments (docs/method.md §3.1).

A *path* is any object with ``duration`` [s], ``sample(t) -> (9,)`` (one sample, plain
``math``: for the 1 kHz node) and ``evaluate(t (N,)) -> (N, 9)`` (numpy, a whole trial),
giving the same numbers. A tip path's 9-vector is [x, y, z, ẋ, ẏ, ż, ẍ, ÿ, z̈] in the base
frame (m, m/s, m/s²); ``JointMove`` gives the joint 9-vector [q, qd, qdd] instead. Outside
[0, duration] a path holds its end point at rest.

Two normalised laws s(τ), τ ∈ [0, 1], s(0) = 0, s(1) = 1, with s', s'' = 0 at both ends:
- cycloidal (docs/method.md §3.1's cosine velocity profile): s = τ − sin(2πτ)/(2π),
  s' = 1 − cos(2πτ) (peak 2), s'' = 2π sin(2πτ) (peak 2π);
- quintic (minimum jerk): s = 10τ³ − 15τ⁴ + 6τ⁵ (peak s' 15/8, peak s'' 10/√3).
"""
from __future__ import annotations

import math

import numpy as np

from .checks import vec3
from .errors import TrajectoryError

TWO_PI = 2.0 * math.pi


def cycloidal(tau: float) -> tuple[float, float, float]:
    """(s, s', s'') of the cycloidal law at τ (clamped to [0, 1]); derivatives per unit τ."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    a = TWO_PI * tau
    return tau - math.sin(a) / TWO_PI, 1.0 - math.cos(a), TWO_PI * math.sin(a)


def cycloidal_v(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised ``cycloidal`` (same clamping)."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    a = TWO_PI * tau
    s = tau - np.sin(a) / TWO_PI
    sd = 1.0 - np.cos(a)
    sdd = TWO_PI * np.sin(a)
    end = (tau <= 0.0) | (tau >= 1.0)  # exact rest at the ends (sin(2π) is not 0 in floats)
    sd = np.where(end, 0.0, sd)
    sdd = np.where(end, 0.0, sdd)
    s = np.where(tau >= 1.0, 1.0, np.where(tau <= 0.0, 0.0, s))
    return s, sd, sdd


def quintic(tau: float) -> tuple[float, float, float]:
    """(s, s', s'') of the quintic law at τ (clamped to [0, 1])."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    return (t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau)),
            t2 * (30.0 + tau * (-60.0 + 30.0 * tau)),
            tau * (60.0 + tau * (-180.0 + 120.0 * tau)))


def quintic_v(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised ``quintic`` (same clamping)."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = tau * tau
    return (t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau)),
            t2 * (30.0 + tau * (-60.0 + 30.0 * tau)),
            tau * (60.0 + tau * (-180.0 + 120.0 * tau)))


def _vec3(v, name: str) -> tuple[float, float, float]:
    a = vec3(v, name)
    return float(a[0]), float(a[1]), float(a[2])


def _positive(v, name: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{name} must be a number, got {v!r}") from None
    if not (math.isfinite(x) and x > 0.0):
        raise TrajectoryError(f"{name} must be > 0, got {v!r}")
    return x


class _RestToRest:
    """a + (b − a) s(t/T): a straight move between two 3-vectors, at rest at both ends."""

    _law = staticmethod(cycloidal)
    _law_v = staticmethod(cycloidal_v)

    def __init__(self, start, end, duration: float, names: tuple[str, str, str]):
        self.start = _vec3(start, names[0])
        self.end = _vec3(end, names[1])
        self.duration = _positive(duration, names[2])
        self._delta = tuple(e - s for s, e in zip(self.start, self.end))

    def sample(self, t: float) -> np.ndarray:
        T = self.duration
        s, sd, sdd = self._law(t / T)
        sd /= T
        sdd /= T * T
        a, d = self.start, self._delta
        return np.array([a[0] + d[0] * s, a[1] + d[1] * s, a[2] + d[2] * s,
                         d[0] * sd, d[1] * sd, d[2] * sd,
                         d[0] * sdd, d[1] * sdd, d[2] * sdd])

    def evaluate(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float).reshape(-1)
        T = self.duration
        s, sd, sdd = self._law_v(t / T)
        d = np.asarray(self._delta)
        out = np.empty((t.size, 9))
        out[:, 0:3] = np.asarray(self.start) + s[:, None] * d
        out[:, 3:6] = (sd / T)[:, None] * d
        out[:, 6:9] = (sdd / (T * T))[:, None] * d
        return out


class Line(_RestToRest):
    """Straight tip line p0 → p1 in ``duration`` with the cycloidal law (docs/method.md §3.1):
    p = p0 + (p1 − p0)(τ − sin(2πτ)/(2π)), τ = t/T; peak speed 2L/T, peak accel 2πL/T²."""

    def __init__(self, p0, p1, duration: float = 1.0):
        super().__init__(p0, p1, duration, ("line.p0", "line.p1", "line.duration"))

    @property
    def length(self) -> float:
        return math.sqrt(sum(d * d for d in self._delta))


class JointMove(_RestToRest):
    """Joint-space move q0 → q1 in ``duration`` with the quintic law (docs/method.md §3.1):
    zero qd and qdd at both ends. ``sample``/``evaluate`` give joint 9-vectors [q, qd, qdd]."""

    _law = staticmethod(quintic)
    _law_v = staticmethod(quintic_v)

    def __init__(self, q0, q1, duration: float = 0.5):
        super().__init__(q0, q1, duration, ("startup.q_home", "startup.q_start", "startup.t_joint"))
