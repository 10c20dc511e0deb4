"""Mixed-sensitivity H∞ synthesis of one joint (rrr_control.hinf overview, steps 2-4):
γ_opt by bisection with slycot's central controller, balanced-truncation reduction and
Tustin discretisation; :class:`HinfDesign` holds the result."""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from rrr_common.protocol import Ts
from rrr_control.hinf import HinfError, JOINTS, _ct
from rrr_control.hinf.model import (Model, Weights, _check_joint, _parse_dataclass, _settings_for,
                                    default_settings, design_model, generalized_plant,
                                    make_weights)
from rrr_control.hinf.metrics import analyse, dfreq, freq_grid


@dataclass
class HinfDesign:
    """Result of :func:`synthesize` for one joint.

    A, B, C, D: the discrete controller (x⁺ = A x + B e, w = C x + D e, Ts = 1 ms);
    gamma: the γ bound of the central controller (gamma_rel·gamma_opt); gamma_opt:
    the optimal γ; gamma_achieved: ‖T_zw‖∞ with the full-order continuous controller;
    order_full/order: before/after reduction; K_full/K_reduced: continuous controllers;
    reduce_errors: (order, relative FRF error or None) of the truncations tried, see
    :func:`reduce_controller`;
    metrics: :func:`loop_metrics` of the nominal discrete loop with the delay; robust:
    :func:`worst_case` over the posture family (joint 1) or None.
    """

    joint: int
    model: Model
    weights: Weights
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: float
    gamma: float
    gamma_opt: float
    gamma_achieved: float
    order_full: int
    order: int
    metrics: dict
    robust: dict | None
    K_full: Any = None
    K_reduced: Any = None
    reduce_errors: list = field(default_factory=list)

    @property
    def controller(self):
        """(A, B, C, D) as DiscreteSISO takes it."""
        return self.A, self.B, self.C, self.D

    def discrete(self):
        """The discrete controller as a ct.StateSpace (dt = Ts)."""
        return _ct().ss(self.A, self.B.reshape(-1, 1), self.C.reshape(1, -1), [[self.D]], Ts)


def _partition(P, nmeas: int, ncon: int):
    m1, p1 = P.ninputs - ncon, P.noutputs - nmeas
    A, B, C, D = (np.asarray(x, float) for x in (P.A, P.B, P.C, P.D))
    return A, B[:, :m1], B[:, m1:], C[:p1], C[p1:], D[:p1, :m1], D[:p1, m1:], D[p1:, :m1], D[p1:, m1:]


def _closed_loop(P, K, nmeas: int, ncon: int):
    """(A, B, C, D) of the LFT of P with u = K y (P's D22 must be 0)."""
    A, B1, B2, C1, C2, D11, D12, D21, D22 = _partition(P, nmeas, ncon)
    if np.any(D22 != 0):
        raise HinfError("generalised plant with D22 != 0 is not supported")
    Ak, Bk, Ck, Dk = (np.asarray(x, float) for x in (K.A, K.B, K.C, K.D))
    Acl = np.block([[A + B2 @ Dk @ C2, B2 @ Ck], [Bk @ C2, Ak]])
    Bcl = np.vstack([B1 + B2 @ Dk @ D21, Bk @ D21])
    Ccl = np.hstack([C1 + D12 @ Dk @ C2, D12 @ Ck])
    Dcl = D11 + D12 @ Dk @ D21
    return Acl, Bcl, Ccl, Dcl


#: relative slack of the ‖T_zw‖∞ < γ part of the admissibility test (:func:`_central`).
#: The central controller's gain below ~0.1 rad/s is set by near-cancelling pole/zero
#: pairs at W1's slow poles (ω_i·1e-3 and the double pole ω_b·√a_s), and W1·G·S·wd at DC
#: is one of the two active peaks of T_zw. Round-off there differs between BLAS kernels and
#: moves the achieved norm: measured over the OpenBLAS kernels Haswell, Sandybridge,
#: Nehalem, Prescott and 100 γ from γ_opt to +10 %, ‖T_zw‖∞ exceeded γ by up to 5.2e-3
#: (relative), at isolated γ and mostly within 3e-4 of γ_opt, where the true gap is ~0. A
#: strict norm < γ therefore flipped at random just above γ_opt and the bisection ended
#: anywhere in a band of ±0.4 % (docs/hinf.md). 2e-2 is 4x the measured excess; the slack
#: only guards against a stabilising controller that misses γ grossly.
_NORM_SLACK = 2e-2


#: relative resolution of the γ_opt bisection. The stability test is exact to ~1e-6
#: relative around γ_opt (measured: right on all four kernels at ±1e-6, wrong on some at
#: ±1e-7), so γ_opt is reproducible to ~2e-6 even if a bisection step falls inside that band.
_GAMMA_RTOL = 1e-6


def _central(P, gamma: float, nmeas: int, ncon: int):
    """SB10FD's central controller at gamma: (K, ‖T_zw‖∞), or None if not admissible.

    Admissible here means: SB10FD solves, the closed loop is internally stable, and its
    H-infinity norm is below gamma·(1 + _NORM_SLACK). The decisive part is stability: as
    γ falls through γ_opt, a pole of the central controller runs through infinity (the
    coupling condition ρ(X∞Y∞) < γ² fails) and the closed loop gets a pole at +2·10³ rad/s
    (γ_opt − 1 %) to +10⁹ rad/s (γ_opt − 1e-7), a transition that is the same on every
    machine to ~1e-6 relative (see _GAMMA_RTOL). The norm test alone is not: it reaches
    equality at γ_opt, and the achieved norm carries round-off (see _NORM_SLACK).
    """
    from slycot import sb10fd

    try:
        Ak, Bk, Ck, Dk, _rc = sb10fd(P.nstates, P.ninputs, P.noutputs, ncon, nmeas, gamma,
                                     P.A, P.B, P.C, P.D)
    except Exception:  # slycot's arithmetic errors: not admissible at this gamma
        return None
    K = _ct().ss(Ak, Bk, Ck, Dk)
    Acl, Bcl, Ccl, Dcl = _closed_loop(P, K, nmeas, ncon)
    if not np.all(np.isfinite(Acl)) or np.max(np.linalg.eigvals(Acl).real) >= 0:
        return None
    norm = _hinf_norm(Acl, Bcl, Ccl, Dcl)
    return (K, norm) if norm < gamma * (1.0 + _NORM_SLACK) else None


def _hinf_norm(A, B, C, D) -> float:
    from slycot import ab13dd

    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    return float(ab13dd("C", "I", "N", "D", n, m, p, A, np.eye(n), B, C, D)[0])


def _hinf_central(P, nmeas: int, ncon: int, gamma_rel: float, rtol: float = _GAMMA_RTOL):
    """(K, gamma, gamma_opt, achieved norm): bisection for γ_opt, central controller at γ.

    γ_opt is the smallest γ (to ``rtol``) at which :func:`_central` is admissible, i.e.
    the central controller stabilises. The controller is SB10FD's at γ = gamma_rel·γ_opt.
    """
    hi = 1.0
    while _central(P, hi, nmeas, ncon) is None:
        hi *= 2.0
        if hi > 1e8:
            raise HinfError("no admissible gamma below 1e8 (weights infeasible?)")
    lo = 0.0
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if _central(P, mid, nmeas, ncon) is None:
            lo = mid
        else:
            hi = mid
    gamma_opt = hi
    gamma = gamma_rel * gamma_opt
    res = _central(P, gamma, nmeas, ncon)
    if res is None:
        raise HinfError(f"the central controller at gamma = {gamma:.6g} is not admissible")
    return res[0], gamma, gamma_opt, res[1]


def reduce_controller(K, tol: float, *, errors: list | None = None):
    """Lowest-order balanced truncation of K whose discrete FRF is within ``tol`` of K's.

    The error is the maximum relative deviation of the Tustin discretisations on 800
    points, 0.01 Hz .. Nyquist. ``errors`` (optional list) receives (order, error) of every
    order tried, lowest first, up to the chosen one (error None: balred failed or the
    truncation is unstable); :func:`synthesize` keeps them in ``HinfDesign.reduce_errors``
    and the tests check that the chosen order is not at the edge of ``tol``, so that
    another machine's round-off cannot flip the choice.
    """
    ct = _ct()
    if tol <= 0 or K.nstates <= 1:
        return K
    f = freq_grid(800)
    ref = dfreq(ct.c2d(K, Ts, "tustin"), f)
    for order in range(1, K.nstates):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                Kr = ct.balred(K, order)
        except Exception:
            Kr = None
        if Kr is None or np.any(Kr.poles().real >= 0):
            if errors is not None:
                errors.append((order, None))
            continue
        err = float(np.max(np.abs(dfreq(ct.c2d(Kr, Ts, "tustin"), f) - ref) / np.abs(ref)))
        if errors is not None:
            errors.append((order, err))
        if err < tol:
            return Kr
    return K


def synthesize(joint: int, weights: Weights | dict | None = None,
               model: Model | dict | None = None) -> HinfDesign:
    """H∞ mixed-sensitivity controller of one joint, discretised at 1 kHz (see module doc).

    Raises HinfError naming the joint when the synthesis fails.
    """
    ct = _ct()
    _check_joint(joint)
    if isinstance(weights, dict):
        weights = _parse_dataclass(Weights, weights, f"joint{joint}.weights")
    if isinstance(model, dict):
        model = _parse_dataclass(Model, model, f"joint{joint}.model")
    model, weights = _settings_for(joint, model, weights)
    G = design_model(joint, model, flexible=model.synth_flex)
    W1, W2, W3 = make_weights(weights)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # python-control's connect() deprecation inside augw
        try:
            P = generalized_plant(G, W1, W2, W3, weights.wd)
            if weights.wd == 0 and weights.gamma_rel == 1.0:
                K, _cl, (gamma, _rc) = ct.mixsyn(G, W1, W2, W3)
                gamma_opt = gamma
                gamma_achieved = _hinf_norm(*_closed_loop(P, ct.ss(K), 1, 1))
            else:
                K, gamma, gamma_opt, gamma_achieved = _hinf_central(P, 1, 1, weights.gamma_rel)
        except Exception as exc:
            raise HinfError(f"joint {joint}: H-infinity synthesis failed: "
                            f"{' '.join(str(exc).split())}") from exc
    K = ct.ss(K)
    if np.any(K.poles().real >= 0):
        pole = K.poles()[np.argmax(K.poles().real)]
        raise HinfError(f"joint {joint}: the H-infinity controller is unstable (pole {pole:.4g});"
                        " balanced reduction and Tustin need a stable controller")
    reduce_errors: list = []
    Kr = reduce_controller(K, weights.reduce_tol, errors=reduce_errors)
    Kd = ct.c2d(Kr, Ts, "tustin")
    nominal, robust = analyse(joint, Kd, model)
    return HinfDesign(joint=joint, model=model, weights=weights,
                      A=np.asarray(Kd.A, float), B=np.asarray(Kd.B, float).reshape(-1),
                      C=np.asarray(Kd.C, float).reshape(-1), D=float(np.asarray(Kd.D).item()),
                      gamma=float(gamma), gamma_opt=float(gamma_opt),
                      gamma_achieved=gamma_achieved, order_full=K.nstates, order=Kr.nstates,
                      metrics=nominal, robust=robust, K_full=K, K_reduced=Kr,
                      reduce_errors=reduce_errors)


def check_design(d: HinfDesign) -> list[str]:
    """Reasons a design is not acceptable (empty = fine): every loop must be stable."""
    bad = []
    if not d.metrics["stable"]:
        bad.append(f"joint {d.joint}: nominal discrete loop unstable (spectral radius "
                   f"{d.metrics['rho']:.6f})")
    if d.robust is not None and not d.robust["stable"]:
        bad.append(f"joint {d.joint}: unstable for a member of the posture family "
                   f"(spectral radius {d.robust['rho']:.6f})")
    return bad


def design_all(settings: dict[int, tuple[Model, Weights]] | None = None) -> list[HinfDesign]:
    """Synthesise the three joints (``settings`` default: :func:`default_settings`)."""
    settings = settings or default_settings()
    return [synthesize(j, settings[j][1], settings[j][0]) for j in JOINTS]
