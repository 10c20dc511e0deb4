"""Loop analysis of the discrete H∞/PD loop L = P_d K_d with the two-sample delay
(rrr_control.hinf overview): the frequency grid, discrete responses, margins, crossover,
bandwidth, the worst case over the posture family, and the source's PD for comparison."""
from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from rrr_common.protocol import Ts
from rrr_control.hinf import _ct
from rrr_control.hinf.model import (Model, _discrete_plant, _settings_for, discrete_plant, family,
                                    flex_key)


#: default frequency grid of the discrete loop analysis [Hz]: 0.01 Hz .. just below Nyquist
_F_MIN, _N_GRID = 0.01, 4000


@functools.lru_cache(maxsize=256)
def _plant_frf(flex, delay_samples, n_grid):
    return dfreq(_discrete_plant(flex, delay_samples), freq_grid(n_grid))


def freq_grid(n: int = _N_GRID) -> np.ndarray:
    """Analysis grid [Hz], log-spaced from 0.01 Hz to just below Nyquist."""
    return np.logspace(np.log10(_F_MIN), np.log10(0.4999 / Ts), n)


def dfreq(sys, f_hz) -> np.ndarray:
    """Complex frequency response of a discrete SISO system at f_hz (z = e^{jωTs}).

    Vectorised C (zI − A)⁻¹ B + D (one batched solve), for state-space or transfer
    function input.
    """
    z = np.exp(2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float)) * Ts)
    ss = _ct().ss(sys)
    A, B, C, D = (np.asarray(x, float) for x in (ss.A, ss.B, ss.C, ss.D))
    n = A.shape[0]
    if n == 0:
        return np.full(z.shape, D.item(), dtype=complex)
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B[None].astype(complex), (z.size, n, 1)))
    return (C[None] @ x)[:, 0, 0] + D.item()


def _interp_x(f, y, i):
    """Log-frequency where y crosses 0 between samples i and i+1 (linear interpolation)."""
    y0, y1 = y[i], y[i + 1]
    t = 0.0 if y1 == y0 else y0 / (y0 - y1)
    return float(np.exp(np.log(f[i]) + t * (np.log(f[i + 1]) - np.log(f[i])))), t


def loop_metrics(L, f_hz: np.ndarray | None = None, *, L_frf: np.ndarray | None = None
                 ) -> dict[str, Any]:
    """Stability and margins of the discrete SISO loop L (negative feedback).

    ``L_frf`` (optional): L's frequency response on ``f_hz``, if already known.

    rho: spectral radius of the closed loop (< 1 = stable); the rest: :func:`frf_metrics`.
    """
    ct = _ct()
    f = freq_grid() if f_hz is None else np.asarray(f_hz, dtype=float)
    Lf = dfreq(L, f) if L_frf is None else np.asarray(L_frf)
    cl = ct.feedback(ct.ss(L), 1)
    rho = float(np.max(np.abs(cl.poles()))) if cl.nstates else 0.0
    return dict(rho=rho, stable=rho < 1.0, **frf_metrics(f, Lf))


def frf_metrics(f_hz, Lf) -> dict[str, Any]:
    """Margins of a loop known only by its frequency response Lf on f_hz (increasing; a
    measured loop has no state space): fc_hz: first gain crossover; bw_hz: first frequency
    where |T| < 1/√2; pm_deg: smallest distance of the phase to −180° over all gain
    crossovers; gm_db: smallest gain increase to instability over the phase crossovers with
    |L| < 1 (inf if none); gm_low_db: the same for a gain decrease (crossovers with |L| > 1;
    conditionally stable loops); modulus_margin: 1/max|S| (the distance of L to −1);
    s_peak_db: max|S| in dB; delay_margin_s. Crossings are interpolated between samples in
    log frequency."""
    f = np.asarray(f_hz, dtype=float)
    Lf = np.asarray(Lf)
    mag = np.abs(Lf)
    ph = np.degrees(np.unwrap(np.angle(Lf)))
    S = 1.0 / (1.0 + Lf)
    T = Lf * S
    lm = np.log(mag)
    ic = np.where(np.sign(lm[:-1]) * np.sign(lm[1:]) < 0)[0]
    crossings, pms, dms = [], [], []
    for i in ic:
        fx, t = _interp_x(f, lm, i)
        phx = ph[i] + t * (ph[i + 1] - ph[i])
        crossings.append(fx)
        pm = (phx + 180.0 + 180.0) % 360.0 - 180.0  # phase above -180 deg, in [-180, 180)
        pms.append(abs(pm))
        dms.append((pm if pm > 0 else pm + 360.0) / 360.0 / fx)
    psi = (ph + 180.0 + 180.0) % 360.0 - 180.0  # phase relative to -180 deg, in [-180, 180)
    ip = np.where((np.sign(psi[:-1]) * np.sign(psi[1:]) < 0) & (np.abs(np.diff(psi)) < 90))[0]
    gm_up, gm_low = [], []
    for i in ip:
        _, t = _interp_x(f, psi, i)
        lmx = lm[i] + t * (lm[i + 1] - lm[i])
        db = 20 * lmx / np.log(10)
        (gm_up if db < 0 else gm_low).append(abs(db))
    below = np.where(np.abs(T) < 1 / np.sqrt(2))[0]
    smax = float(np.max(np.abs(S)))
    return dict(fc_hz=crossings[0] if crossings else float("nan"),
                crossovers_hz=crossings,
                bw_hz=float(f[below[0]]) if below.size else float("nan"),
                pm_deg=min(pms) if pms else float("inf"),
                gm_db=min(gm_up) if gm_up else float("inf"),
                gm_low_db=min(gm_low) if gm_low else float("inf"),
                modulus_margin=1.0 / smax, s_peak_db=20 * np.log10(smax),
                delay_margin_s=min(dms) if dms else float("inf"))


def worst_case(metrics: list[dict]) -> dict[str, Any]:
    """Worst values over a list of :func:`loop_metrics` results."""
    return dict(rho=max(m["rho"] for m in metrics), stable=all(m["stable"] for m in metrics),
                pm_deg=min(m["pm_deg"] for m in metrics), gm_db=min(m["gm_db"] for m in metrics),
                delay_margin_s=min(m["delay_margin_s"] for m in metrics),
                modulus_margin=min(m["modulus_margin"] for m in metrics),
                s_peak_db=max(m["s_peak_db"] for m in metrics), n=len(metrics))


def pd_controller(kp: float = 1000.0, kd: float = 2 * math.sqrt(1000.0)):
    """The source's PD w = Kp e + Kd ė as a discrete system, ė by backward difference."""
    ct = _ct()
    return ct.ss(ct.tf([kp + kd / Ts, -kd / Ts], [1.0, 0.0], Ts))


def analyse(joint: int, Kd, model: Model | None = None) -> tuple[dict, dict | None]:
    """(nominal metrics, worst case over the posture family or None) of w = K_d e."""
    model, _ = _settings_for(joint, model)
    f = freq_grid()
    Kf = dfreq(Kd, f)

    def one(**kw):
        Pd = discrete_plant(joint, model, **kw)
        Pf = _plant_frf(flex_key(model, **kw), model.delay_samples, f.size)
        return loop_metrics(Pd * Kd, f, L_frf=Pf * Kf)

    nominal = one()
    fam = family(joint, model)
    if not fam:
        return nominal, None
    return nominal, worst_case([one(**kw) for kw in fam])
