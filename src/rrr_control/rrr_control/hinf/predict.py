"""Predict a trial's tracking error under another joint feedback from a recorded trial
(docs/hinf.md, "Tuning for the task"). ROS-free: numpy in, numpy out.

In the computed-torque loop each joint sees, from the outer-loop acceleration w to q, the
plant P (double integrator, loop delay, torsion mode); what the model does not cancel
(inertia and friction errors, ripple, flexibility) acts like an acceleration disturbance d,
so the error is e = −P S d with S = 1/(1 + P K). The same trial (same reference, same
disturbance, to first order) under another controller K' then has
E'(f) = E(f) · S'(f) / S(f). This is SISO and linear: it ignores the coupling between the
joints and that d itself depends a little on the error; it needs no model of d. Measured on
the writing task (PD recorded, H∞ predicted): within 5 % of the H∞ trial's RMS per joint.
"""
from __future__ import annotations

import numpy as np

from rrr_common.protocol import Ts
from rrr_control.hinf.metrics import dfreq


def sensitivity_ratio(P, K_from, K_to, f_hz) -> np.ndarray:
    """S_to / S_from = (1 + P K_from) / (1 + P K_to) on f_hz (discrete systems, dt = Ts)."""
    Pf = dfreq(P, f_hz)
    return (1.0 + Pf * dfreq(K_from, f_hz)) / (1.0 + Pf * dfreq(K_to, f_hz))


def predict_error(e, P, K_from, K_to) -> np.ndarray:
    """The error series of one joint under K_to, from ``e`` (1-D, one sample per Ts) recorded
    under K_from on the plant P (module doc). The series is zero-padded to twice its length
    before the FFT, so that the filter's response runs out into the padding instead of
    wrapping around onto the start; a trial that starts and ends at rest (e ≈ 0 there)
    gives a clean prediction. Non-finite samples raise ValueError naming the first."""
    e = np.asarray(e, float)
    if e.ndim != 1 or e.size < 2:
        raise ValueError(f"e must be a 1-D series of at least 2 samples, got shape {e.shape}")
    bad = np.flatnonzero(~np.isfinite(e))
    if bad.size:
        raise ValueError(f"e has {bad.size} non-finite samples (first: sample {bad[0]})")
    n = e.size
    m = 2 * n
    f = np.fft.rfftfreq(m, Ts)
    f[0] = 1e-3 * f[1]   # the double integrator's pole at z = 1: DC as the limit f -> 0
    r = sensitivity_ratio(P, K_from, K_to, f)
    return np.fft.irfft(np.fft.rfft(e, m) * r, m)[:n]


def rms(x) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x * x)))
