"""Exceptions of the trajectory package."""
from __future__ import annotations


class TrajectoryError(ValueError):
    """A bad trajectory parameter, or a plan that violates a limit.

    The message names the parameter (``circle.r``) or the sample (index k, time t = k Ts)
    and the condition. ``sample``/``t`` are set when a sample is at fault, else None.
    """

    def __init__(self, message: str, *, sample: int | None = None, t: float | None = None,
                 condition: str | None = None):
        super().__init__(message)
        self.sample = sample
        self.t = t
        self.condition = condition
