"""H∞ feedback design, one SISO controller per joint (docs/method.md §5.2). ROS-free.

After the computed-torque linearisation (docs/method.md §5.1) each joint is, from the outer-loop
acceleration w_i to the measured angle q_i, a double integrator with the loop delay and,
in joint 1, the torsional base mode. Per joint this module

1. builds the continuous design model (:func:`design_model`): 1/(s+ε)² (the poles
   shifted by ε so that the H∞ Riccati equations have no imaginary-axis poles), times a
   Padé approximation of the delay, times (joint 1) the two-mass flexibility;
2. synthesises a mixed-sensitivity H∞ controller (:func:`synthesize`): W1 on S, W2 on
   KS, W3 on T (python-control's ``augw`` structure) plus an input-disturbance channel
   of weight ``wd`` (it also bounds the plant-input sensitivity G·S; see below): γ_opt
   by bisection as the smallest γ whose slycot SB10FD central controller stabilises the
   loop (:func:`_central`; a test that is sharp on every machine), then SB10FD's central
   controller at γ = gamma_rel·γ_opt;
3. reduces it by balanced truncation (``control.balred``) to the lowest order whose
   discrete frequency response stays within ``reduce_tol`` of the full one (the errors
   of the orders tried are kept, so that tests can check the choice has margin);
4. discretises it with Tustin at Ts = 1 ms, and evaluates the DISCRETE loop
   L = P_d K_d with P_d = ZOH(1/s² · flex) · z^-2 (the two-sample delay, exact), which
   is what the margins refer to.

Why the input-disturbance channel: the plain S/KS/T problem (``control.mixsyn``, i.e.
``wd = 0``) makes the controller cancel the plant's poles at −ε with zeros, so a
constant torque error (model error, friction) is rejected with a time constant of
1/ε ≈ 100 s. Weighting G·S forbids that cancellation.

Sign convention: the measurement of ``augw``'s generalised plant is v = r − y = e and
the controller output is u = K v, so w = K e with the negative-feedback loop
L = P K, S = 1/(1 + L) — exactly what :class:`rrr_control.feedback.DiscreteSISO` runs.

The stored controllers live in ``config/hinf.yaml`` (per joint: the settings used, the
results and the discrete A, B, C, D). :func:`load_controllers` returns them for
``DiscreteSISO``; ``rrr-hinf-design`` (:mod:`rrr_control.hinf_design`) re-derives them,
and :func:`compare_design` compares a re-derived design with a stored one by its loop
properties within :data:`CHECK_TOLERANCES` (``--check``, the tests).
"""
from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

Ts = 1e-3
JOINTS = (1, 2, 3)
#: default frequency grid of the discrete loop analysis [Hz]: 0.01 Hz .. just below Nyquist
_F_MIN, _N_GRID = 0.01, 4000


class HinfError(ValueError):
    """Bad H∞ settings/config content or a failed synthesis; the message names file, joint, key."""


def _ct():
    """python-control, imported lazily (a node that only loads controllers does not need it)."""
    import control

    return control


# --------------------------------------------------------------------------- settings

@dataclass
class Model:
    """Design model of one joint (docs/method.md §5.1, §7).

    delay_s: continuous-time delay of the design model (2 samples + half a sample of
    ZOH = 2.5 ms); pade_order: its Padé order; pole_shift: ε [rad/s] of 1/(s+ε)²;
    delay_samples: the exact delay of the discrete analysis loop. Joint 1 only:
    flex_hz/flex_ratio/flex_zeta: the torsion mode at the nominal posture (resonance
    frequency, inertia ratio (J_motor + J_link)/J_motor = (f_res/f_antires)², damping
    ratio of the resonance); synth_flex: include the mode in the synthesis model (else it
    is treated as uncertainty covered by W3); family_ratio/family_damping: posture
    family for the robustness check (inertia ratio at the same spring and damper, and a
    scale of the damper).
    """

    delay_s: float = 2.5e-3
    pade_order: int = 2
    pole_shift: float = 0.003
    delay_samples: int = 2
    flex_hz: float | None = None
    flex_ratio: float | None = None
    flex_zeta: float | None = None
    synth_flex: bool = False
    family_ratio: list[float] = field(default_factory=list)
    family_damping: list[float] = field(default_factory=list)


@dataclass
class Weights:
    """Mixed-sensitivity weights of one joint (frequencies in Hz).

    W1 (on S) = ((s/√m_s + ω_b)/(s + ω_b √a_s))² · (s + ω_i)/(s + ω_i·1e-3):
      |S| ≲ γ(f/fb)² below fb (like the double integrator's PD), |S| ≤ γ·m_s at high
      frequency, and integral action below fi.
    W2 (on KS) = 1/kmax: bounds the controller gain at high frequency.
    W3 (on T) = ((s + ω_t/√m_t)/(√a_t s + ω_t))^n_t · bump: T rolls off above ft; the
      optional bump (peak filter (s² + 2 bump_zn ω s + ω²)/(s² + 2 bump_zd ω s + ω²) at
      bump_hz, gain bump_zn/bump_zd) covers the torsion mode as multiplicative
      uncertainty (joint 1: 25-35 Hz; joints 2, 3: the coupled mode at 30-50 Hz).
    wd: weight of an acceleration disturbance at the plant input (0 = plain mixsyn).
    gamma_rel: the central controller is computed at γ = gamma_rel·γ_opt (≥ 1; 1 with
      wd = 0 means control.mixsyn's optimal controller).
    reduce_tol: balanced truncation keeps the lowest order whose discrete frequency
      response deviates by less than this (relative, 0.01 Hz .. Nyquist); 0 = no reduction.
    """

    fb_hz: float = 4.5
    m_s: float = 2.0
    a_s: float = 1e-4
    fi_hz: float = 1.1
    kmax: float = 1e5
    ft_hz: float = 25.0
    m_t: float = 2.0
    a_t: float = 1e-2
    n_t: int = 2
    bump_hz: float | None = None
    bump_zn: float = 1.0
    bump_zd: float = 0.3
    wd: float = 30.0
    gamma_rel: float = 1.05
    reduce_tol: float = 0.01


def _typed_fields(cls):
    return {f.name: f for f in fields(cls)}


def _parse_dataclass(cls, d, where: str):
    if d is None:
        d = {}
    if not isinstance(d, dict):
        raise HinfError(f"{where} must be a mapping, got {d!r}")
    known = _typed_fields(cls)
    out = {}
    for key, val in d.items():
        if key not in known:
            raise HinfError(f"{where}.{key} is not a known key (known: {sorted(known)})")
        default = getattr(cls(), key)
        if key in ("family_ratio", "family_damping"):
            if not isinstance(val, list) or not all(_is_num(v) and v > 0 for v in val):
                raise HinfError(f"{where}.{key} must be a list of positive numbers, got {val!r}")
            out[key] = [float(v) for v in val]
        elif key == "synth_flex":
            if not isinstance(val, bool):
                raise HinfError(f"{where}.{key} must be true or false, got {val!r}")
            out[key] = val
        elif key in ("pade_order", "delay_samples", "n_t"):
            if isinstance(val, bool) or not isinstance(val, int) or val < 0:
                raise HinfError(f"{where}.{key} must be an integer >= 0, got {val!r}")
            out[key] = val
        else:
            nullable = default is None or key in ("flex_hz", "flex_ratio", "flex_zeta", "bump_hz")
            if val is None and nullable:
                out[key] = None
                continue
            if not _is_num(val):
                raise HinfError(f"{where}.{key} must be a finite number, got {val!r}")
            val = float(val)
            if key in ("pole_shift", "wd", "reduce_tol", "delay_s", "flex_zeta"):
                if val < 0:
                    raise HinfError(f"{where}.{key} must be >= 0, got {val!r}")
            elif val <= 0:
                raise HinfError(f"{where}.{key} must be > 0, got {val!r}")
            out[key] = val
    obj = cls(**out)
    if isinstance(obj, Weights) and obj.gamma_rel < 1.0:
        raise HinfError(f"{where}.gamma_rel must be >= 1, got {obj.gamma_rel!r}")
    if isinstance(obj, Model) and obj.flex_hz is not None:
        if obj.flex_ratio is None or obj.flex_ratio <= 1 or obj.flex_zeta is None:
            raise HinfError(f"{where}: flex_hz needs flex_ratio > 1 and flex_zeta")
    return obj


def _is_num(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def default_settings() -> dict[int, tuple[Model, Weights]]:
    """The design settings used when no hinf.yaml gives them (the shipped design)."""
    m1 = Model(flex_hz=28.0, flex_ratio=4.5, flex_zeta=0.03, synth_flex=False,
               family_ratio=[2.5, 3.5, 4.5, 5.5, 6.5], family_damping=[0.67, 1.0, 1.67])
    w1 = Weights(fb_hz=3.0, m_s=1.4, fi_hz=0.75, ft_hz=6.0, bump_hz=27.0, bump_zn=2.0,
                 bump_zd=0.5, wd=10.0)
    # joints 2, 3: the torsion mode couples into them with the upper arm vertical (30-50 Hz
    # in rrr_sim's linearisation, see plant_check): W3's bump at 40 Hz covers it
    w23 = Weights(fb_hz=4.0, fi_hz=1.0, ft_hz=25.0, bump_hz=40.0, bump_zn=1.5, bump_zd=0.3)
    return {1: (m1, w1), 2: (Model(), w23), 3: (Model(), dataclasses.replace(w23))}


# --------------------------------------------------------------------------- models

def _flex_tf(fp_hz: float, ratio: float, zeta: float, ratio_new: float | None = None,
             damping_scale: float = 1.0):
    """Two-mass torsion mode from w to the motor angle, normalised to 1 at low frequency.

    Motor inertia J_m (encoder side), link side J_l = (ratio − 1) J_m, spring k and damper
    c between them (docs/method.md §7, rrr_sim's column mode). With a = J_l/J_m, k' = k/J_m,
    c' = c/J_m and r = 1 + a:  q_m/w = r (a s² + c' s + k') / (s² (a s² + c' r s + k' r)).
    (fp_hz, ratio, zeta) fix k', c' at the nominal posture; ``ratio_new`` moves the link
    inertia (posture, load) at the same spring, ``damping_scale`` scales the damper.
    """
    ct = _ct()
    s = ct.tf("s")
    a = ratio - 1.0
    wp = 2 * np.pi * fp_hz
    kp = wp**2 * a / ratio
    cp = 2 * zeta * a * wp / ratio * damping_scale
    if ratio_new is not None:
        a = ratio_new - 1.0
    r = 1.0 + a
    return r * (a * s**2 + cp * s + kp) / (a * s**2 + cp * r * s + kp * r)


def _settings_for(joint: int, model: Model | None, weights: Weights | None = None):
    _check_joint(joint)
    m0, w0 = default_settings()[joint]
    return (model if model is not None else m0), (weights if weights is not None else w0)


def _check_joint(joint):
    if joint not in JOINTS:
        raise HinfError(f"joint must be 1, 2 or 3, got {joint!r}")


def design_model(joint: int, model: Model | None = None, *, flexible: bool = True,
                 shift: float | None = None, delay: bool = True):
    """Continuous design plant from w_i to q_i (ct.StateSpace).

    1/(s + ε)² with ε = ``shift`` (default model.pole_shift), times the Padé delay
    (``delay``), times the joint-1 torsion mode if the model has one and ``flexible``.
    """
    ct = _ct()
    model, _ = _settings_for(joint, model)
    eps = model.pole_shift if shift is None else float(shift)
    s = ct.tf("s")
    P = 1 / (s + eps) ** 2
    if flexible and model.flex_hz is not None:
        P = P * _flex_tf(model.flex_hz, model.flex_ratio, model.flex_zeta)
    if delay and model.delay_s > 0 and model.pade_order > 0:
        num, den = ct.pade(model.delay_s, model.pade_order)
        P = P * ct.tf(num, den)
    return ct.ss(P)


def discrete_plant(joint: int, model: Model | None = None, *, flexible: bool = True,
                   ratio: float | None = None, damping_scale: float = 1.0):
    """Discrete analysis plant P_d(z) = ZOH(1/s² · flex) · z^-delay_samples (no shift).

    The command w_k acts over [k, k+1)·Ts after ``delay_samples`` samples, so it first
    shows in the measured angle of sample k + delay_samples + 1 (docs/method.md §2, §7).
    ``ratio``/``damping_scale`` pick a member of the joint-1 posture family.
    """
    model, _ = _settings_for(joint, model)
    flex = None
    if flexible and model.flex_hz is not None:
        flex = (model.flex_hz, model.flex_ratio, model.flex_zeta, ratio, damping_scale)
    return _discrete_plant(flex, model.delay_samples)


@functools.lru_cache(maxsize=64)
def _discrete_plant(flex, delay_samples):
    ct = _ct()
    s = ct.tf("s")
    P = 1 / s**2
    if flex is not None:
        P = P * _flex_tf(*flex)
    Pd = ct.c2d(ct.ss(P), Ts, "zoh")
    if delay_samples:
        Pd = Pd * ct.tf([1.0], [1.0] + [0.0] * delay_samples, Ts)
    return ct.ss(Pd)


@functools.lru_cache(maxsize=64)
def _plant_frf(flex, delay_samples, n_grid):
    return dfreq(_discrete_plant(flex, delay_samples), freq_grid(n_grid))


def family(joint: int, model: Model | None = None) -> list[dict]:
    """The posture family of the robustness check: kwargs for :func:`discrete_plant`."""
    model, _ = _settings_for(joint, model)
    if model.flex_hz is None:
        return []
    return [dict(ratio=r, damping_scale=c) for r in model.family_ratio
            for c in (model.family_damping or [1.0])]


# --------------------------------------------------------------------------- weights

def make_weights(w: Weights):
    """(W1, W2, W3) as continuous transfer functions (see :class:`Weights`)."""
    ct = _ct()
    s = ct.tf("s")
    wb, wi, wt = 2 * np.pi * w.fb_hz, 2 * np.pi * w.fi_hz, 2 * np.pi * w.ft_hz
    W1 = ((s / math.sqrt(w.m_s) + wb) / (s + wb * math.sqrt(w.a_s))) ** 2
    W1 = W1 * (s + wi) / (s + wi * 1e-3)
    W2 = ct.tf([1.0 / w.kmax], [1.0])
    n = max(int(w.n_t), 1)
    W3 = ((s + wt / w.m_t ** (1 / n)) / (w.a_t ** (1 / n) * s + wt)) ** n
    if w.bump_hz is not None:
        wn = 2 * np.pi * w.bump_hz
        W3 = W3 * (s**2 + 2 * w.bump_zn * wn * s + wn**2) / (s**2 + 2 * w.bump_zd * wn * s + wn**2)
    return W1, W2, W3


def generalized_plant(G, W1, W2, W3, wd: float):
    """Generalised plant, inputs [r, d, u], outputs [z1, z2, z3, e].

    z1 = W1 e, z2 = W2 u, z3 = W3 y, e = r − y, y = G (u + wd·d): augw's S/KS/T
    structure plus the input-disturbance column d (omitted when wd = 0).
    """
    ct = _ct()
    blocks = [ct.ss(G, inputs="ut", outputs="y", name="G"),
              ct.ss(W1, inputs="e", outputs="z1", name="W1"),
              ct.ss(W2, inputs="u", outputs="z2", name="W2"),
              ct.ss(W3, inputs="y", outputs="z3", name="W3"),
              ct.summing_junction(inputs=["r", "-y"], output="e", name="sum_e")]
    if wd > 0:
        blocks += [ct.summing_junction(inputs=["u", "dw"], output="ut", name="sum_u"),
                   ct.ss([], [], [], [[wd]], inputs="d", outputs="dw", name="Wd")]
        inputs = ["r", "d", "u"]
    else:
        blocks += [ct.summing_junction(inputs=["u"], output="ut", name="sum_u")]
        inputs = ["r", "u"]
    return ct.ss(ct.interconnect(blocks, inplist=inputs, outlist=["z1", "z2", "z3", "e"]))


# --------------------------------------------------------------------------- analysis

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

    rho: spectral radius of the closed loop (< 1 = stable); fc_hz: first gain crossover;
    bw_hz: first frequency where |T| < 1/√2; pm_deg: smallest distance of the phase to
    −180° over all gain crossovers; gm_db: smallest gain increase to instability over
    the phase crossovers with |L| < 1 (inf if none); gm_low_db: the same for a gain
    decrease (crossovers with |L| > 1; conditionally stable loops); modulus_margin:
    1/max|S| (the distance of L to −1); s_peak_db: max|S| in dB.
    """
    ct = _ct()
    f = freq_grid() if f_hz is None else np.asarray(f_hz, dtype=float)
    Lf = dfreq(L, f) if L_frf is None else np.asarray(L_frf)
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
    cl = ct.feedback(ct.ss(L), 1)
    rho = float(np.max(np.abs(cl.poles()))) if cl.nstates else 0.0
    smax = float(np.max(np.abs(S)))
    return dict(rho=rho, stable=rho < 1.0,
                fc_hz=crossings[0] if crossings else float("nan"),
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
        flex = None
        if model.flex_hz is not None:
            flex = (model.flex_hz, model.flex_ratio, model.flex_zeta, kw.get("ratio"),
                    kw.get("damping_scale", 1.0))
        Pf = _plant_frf(flex, model.delay_samples, f.size)
        return loop_metrics(Pd * Kd, f, L_frf=Pf * Kf)

    nominal = one()
    fam = family(joint, model)
    if not fam:
        return nominal, None
    return nominal, worst_case([one(**kw) for kw in fam])


# --------------------------------------------------------------------------- plant check

#: posture grid (q2, q3) [deg] of :func:`plant_check`: 15° steps over the full circle
PLANT_GRID = tuple((a, b) for a in range(0, 360, 15) for b in range(0, 360, 15))


@functools.lru_cache(maxsize=1)
def _sim():
    """rrr_sim's plant (gravity and friction off = ideally compensated) and the model D̄."""
    try:
        from rrr_kinematics.dynamics import Dynamics
        from rrr_sim.plant import Plant, PlantConfig
    except ImportError as exc:  # pragma: no cover - the workspace installs both
        raise HinfError(f"plant check needs rrr_sim and rrr_kinematics ({exc})") from exc
    cfg = PlantConfig.from_dict({"effects": {"gravity": False, "friction": False,
                                             "stribeck": False}})
    return Plant(cfg, seed=0), Dynamics()


@functools.lru_cache(maxsize=1024)
def _sim_discrete(q2_deg: float, q3_deg: float):
    """ZOH discretisation (Ad, Bd, C) from w (3,) to the encoder angles at posture (0, q2, q3).

    The computed-torque law τ = D̄(q) w (+ the compensated terms) makes w the input;
    gravity and friction are off because ḡ and τ̄_f cancel them (docs/method.md §5.1).
    """
    from scipy.linalg import expm

    plant, dyn = _sim()
    q = np.radians([0.0, q2_deg, q3_deg])
    A, B, C, _D = plant.linearize(q)
    Bw = B @ dyn.D(q)
    n = A.shape[0]
    M = expm(np.block([[A, Bw], [np.zeros((3, n + 3))]]) * Ts)
    return M[:n, :n], M[:n, n:], np.asarray(C, float)


def plant_frf(joint: int, posture_deg, f_hz) -> np.ndarray:
    """Continuous FRF from w_i to q_i of rrr_sim's linearisation at (0, q2, q3) [deg]:
    (G(jω) D̄(q))_ii with the other joints free (no delay)."""
    _check_joint(joint)
    plant, dyn = _sim()
    q = np.radians([0.0, *posture_deg])
    G = plant.frf(q, f_hz)
    return (G @ dyn.D(q))[:, joint - 1, joint - 1]


def _mimo_radius(q2, q3, ctls, delay: int, gain: float) -> float:
    Ap, Bp, Cp = _sim_discrete(float(q2), float(q3))
    n, nd = Ap.shape[0], 3 * delay
    Ad = np.zeros((nd, nd))
    Bd = np.zeros((nd, 3))
    Cd = np.zeros((3, nd))
    for i in range(3):  # per joint a delay line w_k -> w_{k-delay}
        o = i * delay
        Bd[o, i] = 1.0
        Cd[i, o + delay - 1] = 1.0
        for k in range(1, delay):
            Ad[o + k, o + k - 1] = 1.0
    from scipy.linalg import block_diag

    Ak = block_diag(*[np.atleast_2d(c[0]) for c in ctls])
    Bk = block_diag(*[np.reshape(c[1], (-1, 1)) for c in ctls])
    Ck = gain * block_diag(*[np.reshape(c[2], (1, -1)) for c in ctls])
    Dk = gain * np.diag([float(c[3]) for c in ctls])
    nk = Ak.shape[0]
    Acl = np.zeros((n + nd + nk, n + nd + nk))
    # x+ = Ap x + Bp (delayed w); d+ = Ad d + Bd w; xk+ = Ak xk + Bk e; e = -q, w = Ck xk + Dk e
    Acl[:n, :n] = Ap
    Acl[:n, n:n + nd] = Bp @ Cd
    Acl[n:n + nd, :n] = -Bd @ Dk @ Cp
    Acl[n:n + nd, n:n + nd] = Ad
    Acl[n:n + nd, n + nd:] = Bd @ Ck
    Acl[n + nd:, :n] = -Bk @ Cp
    Acl[n + nd:, n + nd:] = Ak
    return float(np.max(np.abs(np.linalg.eigvals(Acl))))


def plant_check(controllers, postures=PLANT_GRID, *, gain: float = 1.0,
                extra_delay: int = 0) -> dict[str, Any]:
    """MIMO closed loop of the three controllers on rrr_sim's linearised arm.

    Per posture (0, q2, q3) [deg]: the exact ZOH discretisation of the linearisation
    (torsion mode and all couplings, from w through τ = D̄ w), 2 + ``extra_delay`` samples
    of delay on each input, w = gain·diag(K_i) e. Returns the worst closed-loop spectral
    radius, its posture and the number of unstable postures.
    """
    delay = 2 + int(extra_delay)
    radii = [(_mimo_radius(a, b, controllers, delay, gain), (a, b)) for a, b in postures]
    worst = max(radii)
    return dict(n=len(radii), unstable=sum(r >= 1.0 for r, _ in radii), rho=worst[0],
                posture_deg=worst[1], gain=gain, extra_delay=int(extra_delay))


# --------------------------------------------------------------------------- synthesis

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


# --------------------------------------------------------------------------- config I/O

def default_config_path() -> Path:
    """The hinf.yaml shipped with rrr_control (works for pip and colcon installs)."""
    return Path(str(resources.files("rrr_control") / "config" / "hinf.yaml"))


def _read_yaml(path) -> tuple[Path, dict]:
    path = Path(path) if path is not None else default_config_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise HinfError(f"{path}: cannot read H-infinity config ({exc.strerror or exc})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise HinfError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from exc
    if not isinstance(data, dict):
        raise HinfError(f"{path}: top level must be a mapping with Ts and joint1..joint3")
    if "Ts" in data and (not _is_num(data["Ts"]) or abs(float(data["Ts"]) - Ts) > 1e-12):
        raise HinfError(f"{path}: Ts must be {Ts}, got {data['Ts']!r}")
    return path, data


def _joint_entry(path, data, j) -> dict:
    key = f"joint{j}"
    entry = data.get(key)
    if not isinstance(entry, dict):
        raise HinfError(f"{path}: {key} is missing or not a mapping")
    return entry


def load_settings(path=None) -> dict[int, tuple[Model, Weights]]:
    """Per joint (Model, Weights) from hinf.yaml (defaults for a joint or key not given)."""
    if path is None and not default_config_path().exists():
        return default_settings()
    path, data = _read_yaml(path)
    out = {}
    defaults = default_settings()
    for j in JOINTS:
        entry = data.get(f"joint{j}")
        if entry is None:
            out[j] = defaults[j]
            continue
        if not isinstance(entry, dict):
            raise HinfError(f"{path}: joint{j} must be a mapping")
        m0, w0 = defaults[j]
        md = {**asdict(m0), **(entry.get("model") or {})}
        wdct = {**asdict(w0), **(entry.get("weights") or {})}
        try:
            out[j] = (_parse_dataclass(Model, md, f"joint{j}.model"),
                      _parse_dataclass(Weights, wdct, f"joint{j}.weights"))
        except HinfError as exc:
            raise HinfError(f"{path}: {exc}") from None
    return out


def _matrix(path, where, val, shape):
    arr = None
    try:
        arr = np.array(val, dtype=float)
    except (TypeError, ValueError):
        pass
    if arr is None or arr.dtype == object:
        raise HinfError(f"{path}: {where} must be numbers, got {val!r:.80}")
    if shape == ():
        if arr.size != 1:
            raise HinfError(f"{path}: {where} must be a scalar, got shape {arr.shape}")
        arr = arr.reshape(())
    elif arr.shape != shape:
        raise HinfError(f"{path}: {where} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise HinfError(f"{path}: {where} has non-finite entries")
    return arr


def load_controllers(path=None) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """The three stored discrete controllers as (A, B, C, D) tuples for DiscreteSISO.

    ``path`` defaults to the packaged config/hinf.yaml. Bad content raises HinfError
    naming the file, the joint and the key.
    """
    path, data = _read_yaml(path)
    out = []
    for j in JOINTS:
        entry = _joint_entry(path, data, j)
        ctl = entry.get("controller")
        if not isinstance(ctl, dict):
            raise HinfError(f"{path}: joint{j}.controller is missing or not a mapping")
        for key in ("A", "B", "C", "D"):
            if key not in ctl:
                raise HinfError(f"{path}: joint{j}.controller.{key} is missing")
        A = np.array([], dtype=float)
        try:
            A = np.array(ctl["A"], dtype=float)
        except (TypeError, ValueError):
            raise HinfError(f"{path}: joint{j}.controller.A must be a square matrix of numbers") from None
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
            raise HinfError(f"{path}: joint{j}.controller.A must be a non-empty square matrix, "
                            f"got shape {A.shape}")
        n = A.shape[0]
        A = _matrix(path, f"joint{j}.controller.A", ctl["A"], (n, n))
        B = _matrix(path, f"joint{j}.controller.B", ctl["B"], (n,))
        C = _matrix(path, f"joint{j}.controller.C", ctl["C"], (n,))
        D = float(_matrix(path, f"joint{j}.controller.D", ctl["D"], ()))
        if "order" in ctl and ctl["order"] != n:
            raise HinfError(f"{path}: joint{j}.controller.order is {ctl['order']!r} but A is {n}x{n}")
        if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
            raise HinfError(f"{path}: joint{j}.controller.A has eigenvalues on or outside the unit "
                            "circle (the stored H-infinity controllers are stable)")
        out.append((A, B, C, D))
    return out


def _clean(v):
    """Plain python floats/lists for YAML."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return _clean(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else (str(v))
    return v


_HEADER = """\
# H-infinity feedback controllers, one SISO per joint (docs/method.md §5.2), w = K e (e = q_r - q).
# Generated by `rrr-hinf-design` (rrr_control.hinf_design) - do not edit the controller
# blocks by hand: change model/weights and re-derive. Per joint:
#   model      design model (rrr_control.hinf.Model): delay, Pade order, pole shift, and
#              for joint 1 the torsion mode and the posture family of the robustness check
#   weights    mixed-sensitivity weights (rrr_control.hinf.Weights), frequencies in Hz
#   result     gamma and the DISCRETE loop L = ZOH(P) z^-2 K(z) at Ts = 1 ms: crossover,
#              bandwidth (|T| = -3 dB), margins; worst_case = over the posture family
#   controller discrete state space at Ts: x+ = A x + B e, w = C x + D e
# See docs/hinf.md.
"""


def design_to_dict(d: HinfDesign) -> dict:
    """One joint's YAML entry: model, weights, result, controller."""
    m = d.metrics
    result = dict(gamma=d.gamma, gamma_opt=d.gamma_opt, gamma_achieved=d.gamma_achieved,
                  order_full=d.order_full, order=d.order, fc_hz=m["fc_hz"], bw_hz=m["bw_hz"],
                  gm_db=m["gm_db"], gm_low_db=m["gm_low_db"], pm_deg=m["pm_deg"],
                  modulus_margin=m["modulus_margin"], s_peak_db=m["s_peak_db"],
                  delay_margin_ms=1e3 * m["delay_margin_s"], closed_loop_radius=m["rho"])
    if d.robust is not None:
        r = d.robust
        result["worst_case"] = dict(members=r["n"], closed_loop_radius=r["rho"], pm_deg=r["pm_deg"],
                                    gm_db=r["gm_db"], modulus_margin=r["modulus_margin"],
                                    s_peak_db=r["s_peak_db"], delay_margin_ms=1e3 * r["delay_margin_s"])
    ctl = dict(order=d.order, A=d.A, B=d.B, C=d.C, D=d.D)
    return _clean(dict(model=asdict(d.model), weights=asdict(d.weights), result=result,
                       controller=ctl))


def write_config(designs: list[HinfDesign], path) -> Path:
    """Write hinf.yaml (header comment + Ts + joint1..joint3)."""
    path = Path(path)
    data = {"Ts": Ts}
    for d in designs:
        data[f"joint{d.joint}"] = design_to_dict(d)
    body = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=10_000)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(_HEADER + body)
    return path


def design_all(settings: dict[int, tuple[Model, Weights]] | None = None) -> list[HinfDesign]:
    """Synthesise the three joints (``settings`` default: :func:`default_settings`)."""
    settings = settings or default_settings()
    return [synthesize(j, settings[j][1], settings[j][0]) for j in JOINTS]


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


# --------------------------------------------------------------------------- re-derivation check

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
        flex = None
        if model.flex_hz is not None:
            flex = (model.flex_hz, model.flex_ratio, model.flex_zeta, kw.get("ratio"),
                    kw.get("damping_scale", 1.0))
        out.append(_plant_frf(flex, model.delay_samples, n_grid))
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


def load_results(path=None) -> dict[int, dict]:
    """Per joint the stored ``result`` block of hinf.yaml ({} where a joint has none)."""
    path, data = _read_yaml(path)
    out = {}
    for j in JOINTS:
        entry = data.get(f"joint{j}")
        res = entry.get("result") if isinstance(entry, dict) else None
        out[j] = res if isinstance(res, dict) else {}
    return out
