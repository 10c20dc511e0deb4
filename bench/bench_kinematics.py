"""Benchmarks of the kinematics core (docs/method.md §2.4): the vectorised tip -> joint map over a
whole trial and the per-sample IKSolver of the 1 kHz IK node."""
from __future__ import annotations

import time

import numpy as np

from bench import Row
from rrr_kinematics import IKSolver, tip_to_joint


def _circle(n: int) -> np.ndarray:
    """n samples of [p, pd, pdd] on circles in the x-z plane (r 0.1 m, centre y 0.45, z 0.5)."""
    t = np.arange(n) * 1e-3
    w = 2 * np.pi / 2.0
    phi = w * t
    r = 0.1
    X = np.zeros((n, 9))
    X[:, 0] = r * np.cos(phi)
    X[:, 1] = 0.45
    X[:, 2] = 0.5 + r * np.sin(phi)
    X[:, 3] = -r * w * np.sin(phi)
    X[:, 5] = r * w * np.cos(phi)
    X[:, 6] = -r * w * w * np.cos(phi)
    X[:, 8] = -r * w * w * np.sin(phi)
    return X


def _best(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def rows() -> list[Row]:
    n = 100_000
    X = _circle(n)
    tip_to_joint(X[:10])  # warm up (loads the description)
    t_vec = _best(lambda: tip_to_joint(X), 7)

    solver = IKSolver()
    m = 20_000
    samples = list(X[:m])  # (9,) ndarrays, as the node gets them from a message

    def run():
        solver.reset()
        solve = solver.solve
        for x in samples:
            solve(x)

    t_scalar = _best(run, 5) / m
    return [
        Row("tip_to_joint vectorised", n / t_vec, "samples/s", ">= 1000000",
            f"best of 7, {n} samples, incl. validation"),
        Row("IKSolver.solve scalar", t_scalar * 1e6, "µs/sample", "<= 20",
            f"best of 5 runs of {m} samples, (9,) ndarray in and out"),
    ]
