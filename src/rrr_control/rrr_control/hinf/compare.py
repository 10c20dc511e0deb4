"""Re-derivation check: a re-derived design against the stored one by the loop
properties a user relies on (order, γ, crossover, margins, closed-loop S/T), within
:data:`CHECK_TOLERANCES` (``rrr-hinf-design --check``, tests/unit/test_hinf.py)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rrr_common.protocol import Ts
from rrr_control.hinf import _ct
from rrr_control.hinf.model import Model, _is_num, _settings_for, family, flex_key
from rrr_control.hinf.metrics import _N_GRID, _plant_frf, analyse, dfreq, freq_grid
from rrr_control.hinf.synthesis import HinfDesign


def frf_mismatch(ctl_a, ctl_b, f_hz: np.ndarray | None = None) -> float:
    """Max relative difference of two discrete (A, B, C, D) controllers' frequency responses.

    A diagnostic, not a re-derivation check: the controllers' own FRF carries the
    synthesis' round-off (see :data:`CHECK_TOLERANCES`, :func:`compare_design`)."""
    ct = _ct()
    f = freq_grid(800) if f_hz is None else f_hz
    resp = []
    for A, B, C, D in (ctl_a, ctl_b):
        n = np.atleast_2d(A).shape[0]
        resp.append(dfreq(ct.ss(A, np.reshape(B, (n, 1)), np.reshape(C, (1, n)), [[D]], Ts), f))
    return float(np.max(np.abs(resp[0] - resp[1]) / np.abs(resp[1])))


#: How far a re-derived design may be from the stored one (``rrr-hinf-design --check`` and
#: tests/unit/test_hinf.py). Not compared: the controller's realisation (A, B, C, D) or its
#: FRF, which carry the synthesis' round-off at very low frequency (see _NORM_SLACK) and
#: say little about the loop. Compared: what a user relies on, see :func:`compare_design`.
#:
#: Measured spread of the re-derivation, OpenBLAS kernels Haswell (this machine's default),
#: Sandybridge, Nehalem, Prescott, 1 and 2 threads, against the packaged hinf.yaml
#: (docs/hinf.md, "Re-deriving"): γ and γ_opt bit-identical; fc 5e-8 relative; PM 4e-7°;
#: GM 1.6e-6 dB; modulus margin 1.2e-8; closed-loop S/T 5.7e-5 (joints 2, 3), 6.3e-7
#: (joint 1); order identical. Worse case than measured: a bisection step inside the noise
#: band of the stability test moves γ_opt by up to ~2e-6 relative, which moves the worst-case
#: PM by ~1e-3°, the modulus margins by ~1.2e-5 and S/T by ~4e-5. Each tolerance is at least
#: 8x that and 35x the measured spread; together they still flag gamma_rel 1.05 -> 1.0505
#: (γ +0.05 %: S/T 9e-3, worst-case PM 0.2°) and a loop gain of +1 % (S/T 1.5e-2, GM
#: 0.09 dB), both tested.
CHECK_TOLERANCES = {
    "gamma": 1e-4,           # relative, γ and γ_opt
    "fc_hz": 1e-4,           # relative, first gain crossover
    "pm_deg": 0.01,          # absolute [deg], nominal and worst case over the family
    "gm_db": 0.01,           # absolute [dB], gain increase and decrease, nominal and worst case
    "modulus_margin": 1e-4,  # absolute, 1/max|S|, nominal and worst case
    "closed_loop": 2e-3,     # max relative change of S or T, see closed_loop_mismatch
}


@dataclass
class CheckItem:
    """One property compared by :func:`compare_design`.

    For a difference: ``diff`` = |derived − stored| (divided by |stored| if ``relative``),
    ``ok`` when it is within ``tol``. For a bound (``bound``): ``diff`` is the value that
    must stay within ``tol`` (the spectral radius: below 1; the closed-loop S/T mismatch,
    which has no stored value: ``stored`` None).
    """

    name: str
    stored: float | None
    derived: float
    diff: float
    tol: float
    ok: bool
    relative: bool = False
    bound: bool = False

    def __str__(self) -> str:
        flag = "" if self.ok else " DIFFERS"
        if self.stored is None:
            return f"{self.name}: {self.diff:.2g} (tolerance {self.tol:g}){flag}"
        if self.bound:
            return (f"{self.name}: stored {self.stored:.6g}, re-derived {self.derived:.6g} "
                    f"(both must be below {self.tol:g}){flag}")
        kind = "relative " if self.relative else ""
        return (f"{self.name}: stored {self.stored:.6g}, re-derived {self.derived:.6g}, "
                f"{kind}difference {self.diff:.2g} (tolerance {self.tol:g}){flag}")


def _plant_frfs(joint: int, model: Model, n_grid: int = _N_GRID) -> list[np.ndarray]:
    """Discrete plant FRFs on ``freq_grid(n_grid)``: nominal, then the posture family."""
    out = []
    for kw in [{}] + family(joint, model):
        out.append(_plant_frf(flex_key(model, **kw), model.delay_samples, n_grid))
    return out


def _ctl_ss(ctl):
    A, B, C, D = ctl
    n = np.atleast_2d(A).shape[0]
    return _ct().ss(np.atleast_2d(A), np.reshape(B, (n, 1)), np.reshape(C, (1, n)),
                    [[float(D)]], Ts)


def closed_loop_mismatch(joint: int, ctl_a, ctl_b, model: Model | None = None) -> float:
    """How far controller a's closed loops are from controller b's (both (A, B, C, D)).

    Max over the nominal plant and the posture family and over 0.01 Hz .. Nyquist of
    |S_a − S_b| / min(|S_b|, |T_b|). As S + T = 1, |ΔS| = |ΔT|, so this is the relative
    change of S where |S| < |T| (below the crossover: disturbance rejection, tracking) and
    of T where |T| < |S| (above: noise, roll-off over the torsion mode).
    """
    model, _ = _settings_for(joint, model)
    f = freq_grid()
    Ka, Kb = dfreq(_ctl_ss(ctl_a), f), dfreq(_ctl_ss(ctl_b), f)
    worst = 0.0
    for Pf in _plant_frfs(joint, model, f.size):
        Sa, Sb = 1.0 / (1.0 + Pf * Ka), 1.0 / (1.0 + Pf * Kb)
        rel = np.abs(Sa - Sb) / np.minimum(np.abs(Sb), np.abs(1.0 - Sb))
        worst = max(worst, float(np.max(rel)))
    return worst


def _item(name, stored, derived, tol, relative=False) -> CheckItem:
    stored, derived = float(stored), float(derived)
    if stored == derived:  # also both inf (no phase crossover)
        diff = 0.0
    elif not (math.isfinite(stored) and math.isfinite(derived)):
        diff = math.inf
    else:
        diff = abs(derived - stored) / (abs(stored) if relative else 1.0)
    return CheckItem(name, stored, derived, diff, tol, bool(diff <= tol), relative)


def compare_design(d: HinfDesign, stored_ctl, stored_result: dict | None = None,
                   tolerances: dict | None = None) -> list[CheckItem]:
    """Compare a re-derived design with a stored controller (A, B, C, D) and its stored
    ``result`` block (for γ; None or {} skips γ), property by property.

    Items: the order (equal); γ and γ_opt (relative); stability of the stored controller's
    nominal and family loops; first gain crossover (relative); phase margin, gain margins
    up and down, modulus margin (absolute), nominal and, for joint 1, the worst case over
    the posture family; the closed-loop S/T mismatch (:func:`closed_loop_mismatch`).
    Tolerances: ``tolerances`` over :data:`CHECK_TOLERANCES`. The margins of the stored
    controller are computed from its matrices here, not read from the result block.
    """
    tol = {**CHECK_TOLERANCES, **(tolerances or {})}
    j = d.joint
    stored_order = np.atleast_2d(stored_ctl[0]).shape[0]
    items = [CheckItem("order", stored_order, d.order, abs(d.order - stored_order), 0,
                       d.order == stored_order)]
    res = stored_result or {}
    for key in ("gamma", "gamma_opt"):
        if _is_num(res.get(key)):
            items.append(_item(key, res[key], getattr(d, key), tol["gamma"], relative=True))
    nominal, robust = analyse(j, _ctl_ss(stored_ctl), d.model)
    rho = max(nominal["rho"], robust["rho"] if robust else 0.0)
    rho_d = max(d.metrics["rho"], d.robust["rho"] if d.robust else 0.0)
    items.append(CheckItem("spectral radius (closed loop, nominal and family)", rho, rho_d,
                           max(rho, rho_d), 1.0, rho < 1.0 and rho_d < 1.0, bound=True))
    items.append(_item("fc_hz", nominal["fc_hz"], d.metrics["fc_hz"], tol["fc_hz"],
                       relative=True))
    for key, tkey in (("pm_deg", "pm_deg"), ("gm_db", "gm_db"), ("gm_low_db", "gm_db"),
                      ("modulus_margin", "modulus_margin")):
        items.append(_item(key, nominal[key], d.metrics[key], tol[tkey]))
    if robust is not None and d.robust is not None:
        for key, tkey in (("pm_deg", "pm_deg"), ("gm_db", "gm_db"),
                          ("modulus_margin", "modulus_margin")):
            items.append(_item(f"worst_case.{key}", robust[key], d.robust[key], tol[tkey]))
    cl = closed_loop_mismatch(j, d.controller, stored_ctl, d.model)
    items.append(CheckItem("closed-loop S/T (max relative change of S or T)", None, cl, cl,
                           tol["closed_loop"], cl <= tol["closed_loop"], bound=True))
    return items
