"""Per-call cost of the dynamics core and the base regressor (docs/method.md §4.1, §4.2, §8).

Information rows only: the 1 kHz loop needs these to be a few µs, and docs/method.md §8 gives the
raw pinocchio figures (rnea about 0.7 µs, aba about 1.4 µs) to compare the glue against.
"""
from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from bench import Row
from rrr_kinematics.dynamics import Dynamics
from rrr_kinematics.regressor import BaseRegressor, sample_states

N = 2000
REPEAT = 5


def _per_call_us(fn, samples) -> float:
    """Best of REPEAT passes over the samples, µs per call."""
    best = np.inf
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        for s in samples:
            fn(*s)
        best = min(best, time.perf_counter() - t0)
    return best / len(samples) * 1e6


def rows() -> list[Row]:
    dyn = Dynamics(load="rod")
    t0 = time.perf_counter()
    reg = BaseRegressor()
    t_build = time.perf_counter() - t0
    q, qd, qdd = sample_states(N, seed=1)
    tau = dyn.inverse_dynamics_batch(q, qd, qdd)
    s3 = list(zip(q, qd, qdd))
    s_tau = list(zip(q, qd, tau))
    m, d = dyn.model, dyn.data
    p = reg.base_params(dyn)
    out = [
        Row("rnea per call", _per_call_us(lambda a, b, c: pin.rnea(m, d, a, b, c), s3), "µs",
            note="raw pin.rnea"),
        Row("aba per call", _per_call_us(lambda a, b, c: pin.aba(m, d, a, b, c), s_tau), "µs",
            note="raw pin.aba"),
        Row("Dynamics.inverse_dynamics per call", _per_call_us(dyn.inverse_dynamics, s3), "µs",
            note="rnea + friction"),
        Row("Dynamics.forward_dynamics per call", _per_call_us(dyn.forward_dynamics, s_tau), "µs",
            note="aba(tau - friction)"),
        Row("Dynamics.computed_torque per call", _per_call_us(dyn.computed_torque, s3), "µs"),
        Row("Dynamics.D per call", _per_call_us(lambda a, b, c: dyn.D(a), s3), "µs",
            note="crba, symmetrised"),
        Row("BaseRegressor.R per sample", _per_call_us(reg.R, s3), "µs", note=f"3 x {reg.m}"),
        Row("BaseRegressor R p per sample",
            _per_call_us(lambda a, b, c: reg.R(a, b, c) @ p, s3), "µs", note="identified-model torque"),
        Row("BaseRegressor build", t_build * 1e3, "ms", note="2000 samples, QR"),
    ]
    t0 = time.perf_counter()
    reg.R_stack(q, qd, qdd)
    out.append(Row("BaseRegressor.R_stack per sample", (time.perf_counter() - t0) / N * 1e6, "µs",
                   note=f"N = {N}"))
    return out
