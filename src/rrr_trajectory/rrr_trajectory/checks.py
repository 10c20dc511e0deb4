"""Checks of trajectory parameters: a clear TrajectoryError naming the parameter."""
from __future__ import annotations

import math

import numpy as np

from .errors import TrajectoryError


def number(v, name: str, positive: bool = False) -> float:
    """``v`` as a finite float (and > 0 if ``positive``); booleans are not numbers."""
    if isinstance(v, bool):
        raise TrajectoryError(f"{name} must be a number, got {v!r}")
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{name} must be a number, got {v!r}") from None
    if not math.isfinite(x) or (positive and x <= 0.0):
        raise TrajectoryError(f"{name} must be {'> 0' if positive else 'finite'}, got {v!r}")
    return x


def vec3(v, name: str) -> np.ndarray:
    """``v`` as 3 finite floats (array of shape (3,))."""
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{name} must be 3 numbers, got {v!r}") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise TrajectoryError(f"{name} must be 3 finite numbers, got {v!r}")
    return a
