"""The H∞ (or any SISO) loop on *measured* plant FRFs (docs/hinf.md, "On the measured
frequency responses"). ROS-free: numpy in, numpy out.

A measured FRF (rrr-frf, docs/frf.md) is known only at its lines (1 Hz .. 250 Hz, every
1 Hz), so the loop L_l = P_l · K of posture l has no state space. Here:

- :func:`flex_from_frf` reads the torsion mode of one measured P: g(f) = |P| (2 pi f)² is 1
  for the rigid double integrator (the computed torque's ideal); the anti-resonance f_a is
  its minimum, the resonance f_p its maximum above f_a, and the two-mass model's inertia
  ratio is (f_p / f_a)² (docs/hinf.md, design model). The design model of joint 1 is then
  taken from the measured postures, not from the simulated plant's linearisation.
- :func:`measured_loop` gives the margins of L_l (rrr_control.hinf.metrics.frf_metrics) and
  its stability by the Nyquist argument relative to a model loop whose closed loop is known
  to be stable. The measured lines are 1 Hz apart (an octave at the bottom of the band, and
  too coarse for the phase of a loop with integral action), so P_l is taken onto a fine
  grid (:func:`interpolate_plant`): its ratio to the rigid double integrator with the loop
  delay, smooth except at the flexible modes, is interpolated between the lines and, outside
  them, blended into the model's so that both loops share their end points. Both loops then have the same open-loop poles (the
  double integrator's and the controller's), and their closed loops the same number of
  unstable poles if 1 + L winds the same number of times around 0 from 0.01 Hz to Nyquist.
  Where 1 + L_l turns by more than 60° between two grid points the count is not trusted
  (``winding_resolved`` false) and the loop is reported as not shown stable.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from rrr_control.hinf.metrics import dfreq, frf_metrics


def flex_from_frf(f_hz, P, band_a_hz=(6.0, 30.0), band_p_hz=(10.0, 80.0)) -> dict[str, float]:
    """Torsion mode of one measured plant FRF P (v -> q) on f_hz (module doc): f_a_hz,
    f_p_hz, ratio = (f_p / f_a)², and g_low / g_high, the level of |P| (2 pi f)² below the
    anti-resonance (2 .. f_a / 2) and above the resonance (1.5 f_p .. 2.5 f_p): their ratio
    is the two-mass model's high-frequency gain ratio, a second estimate of ``ratio``;
    ratio_high: the inertia ratio solved from the level above the resonance alone (the
    estimate :func:`family_modes_from_frf` uses)."""
    f = np.asarray(f_hz, float)
    g = np.abs(np.asarray(P)) * (2 * np.pi * f) ** 2
    ia = np.flatnonzero((f >= band_a_hz[0]) & (f <= band_a_hz[1]))
    if ia.size < 3:
        raise ValueError(f"the FRF has fewer than 3 lines in {band_a_hz} Hz")
    i_a = ia[int(np.argmin(g[ia]))]
    ip = np.flatnonzero((f > f[i_a]) & (f <= band_p_hz[1]))
    if ip.size < 3:
        raise ValueError(f"the FRF has fewer than 3 lines between {f[i_a]:g} and {band_p_hz[1]} Hz")
    i_p = ip[int(np.argmax(g[ip]))]
    fa, fp = float(f[i_a]), float(f[i_p])
    lo = (f >= 2.0) & (f <= max(fa / 2, 2.5))
    hi = (f >= 1.5 * fp) & (f <= 2.5 * fp)
    # above the mode the two-mass level is g = (r x - 1) / (x - 1), x = (f / f_p)² (damping
    # negligible there): it approaches r only slowly (1.26 r at 2 f_p for r = 4.5), so r is
    # solved from each line instead of read off the level
    x = (f[hi] / fp) ** 2
    r_hi = (g[hi] * (x - 1.0) + 1.0) / x
    return {"f_a_hz": fa, "f_p_hz": fp, "ratio": (fp / fa) ** 2,
            "g_low": float(np.median(g[lo])) if lo.any() else float("nan"),
            "g_high": float(np.median(g[hi])) if hi.any() else float("nan"),
            "ratio_high": float(np.median(r_hi)) if hi.any() else float("nan")}


def family_modes_from_frf(f_hz, P_list) -> list[list[float]]:
    """Joint 1's posture-family members [f_res_hz, ratio] from its measured plant FRFs, one
    per distinct measured mode (:class:`rrr_control.hinf.model.Model` ``family_modes``).

    f_res is the resonance f_p of :func:`flex_from_frf`; the inertia ratio r is its
    ``ratio_high``, from the level of |P| (2 pi f)² above the mode (1.5 .. 2.5 f_p): with
    the computed torque's inertia estimate the rigid loop is 1/s², and above the mode only
    the motor side moves, at r times the rigid gain once f >> f_p. Not (f_p / f_a)², which
    the 1 Hz lines and a second peak above the mode make unreliable (measured 3.1-24), nor a
    ratio to the level below the anti-resonance: below ~5 Hz friction lowers |P| of a
    static posture (g_low 0.5-0.8), which would overstate r. Rounded to 1 Hz and 0.1 (the
    data's resolution), duplicates dropped, sorted."""
    out = set()
    for P in P_list:
        m = flex_from_frf(f_hz, P)
        if np.isfinite(m["ratio_high"]) and m["ratio_high"] > 1.0:
            out.add((float(round(m["f_p_hz"])), float(round(m["ratio_high"], 1))))
    return [list(m) for m in sorted(out)]


def _winding(L) -> tuple[float, float]:
    """(turns of 1 + L around 0 along the samples, largest step of its angle [deg])."""
    ang = np.angle(1.0 + np.asarray(L))
    d = np.diff(ang)
    d = (d + np.pi) % (2 * np.pi) - np.pi
    return float(np.sum(d) / (2 * np.pi)), float(np.degrees(np.max(np.abs(d)))) if d.size else 0.0


def full_grid(f_hz, per_line: int = 20) -> np.ndarray:
    """The analysis grid of a measured loop: log-spaced from 0.01 Hz to the first line,
    ``per_line`` points per line interval across the measured band, log-spaced above."""
    f = np.asarray(f_hz, float)
    lo = np.logspace(-2, np.log10(f[0]), 400, endpoint=False)
    mid = np.interp(np.arange((f.size - 1) * per_line + 1) / per_line, np.arange(f.size), f)
    hi = np.logspace(np.log10(f[-1]), np.log10(499.9), 200)[1:]
    return np.concatenate([lo, mid, hi])


def interpolate_plant(f_hz, P, P_rigid, grid, P_model=None) -> np.ndarray:
    """The measured P on ``grid``: the ratio P / P_rigid to the rigid discrete double
    integrator with the loop delay (smooth away from the flexible modes, near 1 at low f) is
    interpolated by a cubic spline of its real and imaginary parts across the measured
    lines. Outside them it is blended, log-linearly in magnitude and phase, into the ratio
    of ``P_model`` (default: P_rigid itself): from the first line down to 0.01 Hz and from
    the last line up to Nyquist, so that the measured and the model loop start and end at
    the same point (their windings then differ by whole turns)."""
    import scipy.interpolate

    f = np.asarray(f_hz, float)
    grid = np.asarray(grid, float)
    ratio = np.asarray(P, complex) / dfreq(P_rigid, f)
    g = np.clip(grid, f[0], f[-1])
    r = (scipy.interpolate.CubicSpline(f, ratio.real)(g)
         + 1j * scipy.interpolate.CubicSpline(f, ratio.imag)(g))
    if P_model is None:
        m = np.ones(grid.size, complex)
        m_ends = np.ones(2, complex)
    else:
        m = dfreq(P_model, grid) / dfreq(P_rigid, grid)
        m_ends = dfreq(P_model, f[[0, -1]]) / dfreq(P_rigid, f[[0, -1]])
    for end, sel, w in ((0, grid < f[0], None), (1, grid > f[-1], None)):
        if not sel.any():
            continue
        lg = np.log(grid[sel])
        a, b = (np.log(grid[0]), np.log(f[0])) if end == 0 else (np.log(grid[-1]), np.log(f[-1]))
        w = (lg - a) / (b - a)          # 1 at the measured end, 0 at the grid's end
        dev = np.log(ratio[-end] / m_ends[end])   # the measurement's deviation at that end
        r[sel] = m[sel] * np.exp(w * dev)
    return dfreq(P_rigid, grid) * r


def measured_loop(f_hz, P, Kd, P_model, P_rigid) -> dict[str, Any]:
    """Margins and stability of the loop P · K on measured lines (module doc).

    f_hz, P: the measured plant FRF (increasing lines); Kd: the discrete controller
    (control.StateSpace or TransferFunction, dt = Ts); P_model: the discrete model plant
    whose loop P_model · K is known to be stable (closed-loop spectral radius < 1);
    P_rigid: the discrete double integrator with the loop delay (the interpolation's base).
    Margins: on the measured lines and on the interpolated grid (the worse of the two)."""
    f = np.asarray(f_hz, float)
    P = np.asarray(P, complex)
    m_lines = frf_metrics(f, P * dfreq(Kd, f))
    grid = full_grid(f)
    Kg = dfreq(Kd, grid)
    L = interpolate_plant(f, P, P_rigid, grid, P_model) * Kg
    m = frf_metrics(grid, L)
    for key in ("pm_deg", "gm_db", "gm_low_db", "modulus_margin", "delay_margin_s"):
        m[key] = min(m[key], m_lines[key])
    w_meas, step = _winding(L)
    w_mod, _ = _winding(dfreq(P_model, grid) * Kg)
    resolved = step < 60.0
    same = abs(w_meas - w_mod) < 0.25      # whole turns apart (same end points)
    return {**m, "winding": w_meas, "winding_model": w_mod, "max_step_deg": step,
            "winding_resolved": resolved, "stable": bool(resolved and same)}


def worst(loops: list[dict], labels: list) -> dict[str, Any]:
    """Worst margins over the measured postures, each with the posture it came from."""
    out: dict[str, Any] = {"n": len(loops), "stable": sum(bool(m["stable"]) for m in loops)}
    for key, pick in (("pm_deg", min), ("gm_db", min), ("modulus_margin", min),
                      ("delay_margin_s", min), ("fc_hz", min)):
        vals = [m[key] for m in loops]
        i = int(np.nanargmin(vals)) if pick is min else int(np.nanargmax(vals))
        out[key] = float(vals[i])
        out[key + "_posture"] = labels[i]
    out["fc_hz_max"] = float(np.nanmax([m["fc_hz"] for m in loops]))
    return out
