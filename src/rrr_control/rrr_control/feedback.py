"""Feedback laws w(e) of the computed-torque loop (docs/method.md §5.1, §5.2).

Both act per joint on the tracking error e = q_r − q and return the outer-loop
acceleration w [rad/s²] that is added to the reference acceleration before the
inverse model. ``PD`` is the source's w = K_p e + K_d ė; ``DiscreteSISO`` runs one
discrete-time state-space controller per joint (the H∞ controllers, designed at
1 kHz by :mod:`rrr_control.hinf`).
"""
from __future__ import annotations

import numpy as np


class FeedbackError(ValueError):
    """A bad feedback parameter; the message names it and the joint."""


class PD:
    """w = K_p e + K_d ė per joint (docs/method.md §5.1; source gains K_p = 1000, K_d = 2·sqrt(1000))."""

    def __init__(self, kp=(1000.0,) * 3, kd=(2 * 1000.0**0.5,) * 3):
        self.kp = np.broadcast_to(np.asarray(kp, dtype=float), (3,)).copy()
        self.kd = np.broadcast_to(np.asarray(kd, dtype=float), (3,)).copy()
        for name, g in (("kp", self.kp), ("kd", self.kd)):
            for j in range(3):
                if not (np.isfinite(g[j]) and g[j] >= 0):
                    raise FeedbackError(f"{name} of joint {j + 1} must be finite and >= 0, got {g[j]}")

    def reset(self) -> None:
        pass

    def step(self, e, ed) -> np.ndarray:
        return self.kp * e + self.kd * ed


class DiscreteSISO:
    """Three SISO discrete state-space controllers x⁺ = A x + B e, w = C x + D e.

    ``controllers`` is a list of three (A, B, C, D) tuples (any order per joint). The
    speed error is not used: the controller sees e only, as designed.
    """

    def __init__(self, controllers):
        if len(controllers) != 3:
            raise FeedbackError(f"need one controller per joint (3), got {len(controllers)}")
        self._ss = []
        for j, (A, B, C, D) in enumerate(controllers):
            A = np.atleast_2d(np.asarray(A, dtype=float))
            n = A.shape[0]
            B = np.asarray(B, dtype=float).reshape(n)
            C = np.asarray(C, dtype=float).reshape(n)
            D = float(np.asarray(D, dtype=float).reshape(()))
            if A.shape != (n, n):
                raise FeedbackError(f"controller of joint {j + 1}: A must be square, got {A.shape}")
            if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(C))
                    and np.isfinite(D)):
                raise FeedbackError(f"controller of joint {j + 1}: non-finite matrix entries")
            self._ss.append((A, B, C, D))
        self.reset()

    @property
    def orders(self) -> list[int]:
        return [ss[0].shape[0] for ss in self._ss]

    def reset(self) -> None:
        self._x = [np.zeros(ss[0].shape[0]) for ss in self._ss]

    def step(self, e, ed=None) -> np.ndarray:
        w = np.empty(3)
        for j, (A, B, C, D) in enumerate(self._ss):
            x = self._x[j]
            w[j] = C @ x + D * e[j]
            self._x[j] = A @ x + B * e[j]
        return w
