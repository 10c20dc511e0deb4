"""H∞ design settings and plant models (rrr_control.hinf overview): :class:`Model`,
:class:`Weights` and their defaults, the continuous design model, the exact discrete plant
with the loop delay, the posture family of joint 1, the mixed-sensitivity weights and the
generalised plant of the synthesis."""
from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field, fields

import numpy as np
from rrr_common.protocol import Ts
from rrr_control.hinf import HinfError, JOINTS, _ct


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
    scale of the damper); family_modes: further members [resonance f_res_hz, inertia
    ratio], each its own two-mass mode (at flex_zeta), e.g. the modes measured over the
    graph (``rrr-hinf-design --family-from-frf``, docs/hinf.md); every member is also
    taken at each family_damping scale.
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
    family_modes: list[list[float]] = field(default_factory=list)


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
        if key == "family_modes":
            if not isinstance(val, list) or not all(
                    isinstance(m, list) and len(m) == 2 and all(_is_num(v) for v in m)
                    and m[0] > 0 and m[1] > 1 for m in val):
                raise HinfError(f"{where}.{key} must be a list of [f_res_hz > 0, ratio > 1] "
                                f"pairs, got {val!r}")
            out[key] = [[float(m[0]), float(m[1])] for m in val]
        elif key in ("family_ratio", "family_damping"):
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


#: joint 1's torsion modes [f_res_hz, ratio] measured over the graph at the source's 16
#: postures (``rrr-frf --feedback pd``, then ``rrr-hinf-design --family-from-frf``;
#: docs/hinf.md): part of the shipped posture family, so that the design is robust over
#: the measured modes as well as over the model's ratio family
MEASURED_MODES_J1 = ((23.0, 4.9), (23.0, 5.1), (25.0, 4.8), (25.0, 4.9), (26.0, 6.5),
                     (37.0, 3.6), (41.0, 3.4), (62.0, 2.4), (64.0, 2.3), (74.0, 2.1))


def default_settings() -> dict[int, tuple[Model, Weights]]:
    """The design settings used when no hinf.yaml gives them (the shipped design)."""
    m1 = Model(flex_hz=28.0, flex_ratio=4.5, flex_zeta=0.03, synth_flex=False,
               family_ratio=[2.5, 3.5, 4.5, 5.5, 6.5], family_damping=[0.67, 1.0, 1.67],
               family_modes=[list(m) for m in MEASURED_MODES_J1])
    # tuned for the tracking error of the writing task (docs/hinf.md, "Tuning for the task"):
    # |S| small where the task's error lives (0.2-3 Hz, integral action up to fi), the
    # torsion mode gain-stabilised by W3's roll-off from ft and its bump at 27 Hz
    # reduce_tol: the chosen order far from the tolerance's edge (reduction errors: joint 1
    # order 7 1.4e-2, 9 1.6e-2, 10 ~0; joints 2, 3 order 8 6.4e-2, 9 5.6e-3), so that
    # another machine's round-off cannot flip the order (tests/unit/test_hinf.py)
    w1 = Weights(fb_hz=6.0, m_s=1.4, fi_hz=6.0, ft_hz=12.0, bump_hz=27.0, bump_zn=2.0,
                 bump_zd=0.5, wd=10.0, reduce_tol=0.005)
    # joints 2, 3: the torsion mode couples into them with the upper arm vertical (30-50 Hz
    # in rrr_sim's linearisation, see plant_check): W3's bump at 40 Hz (peak 10) covers it
    w23 = Weights(fb_hz=6.0, fi_hz=3.0, ft_hz=25.0, bump_hz=40.0, bump_zn=3.0, bump_zd=0.3,
                  reduce_tol=0.02)
    return {1: (m1, w1), 2: (Model(), w23), 3: (Model(), dataclasses.replace(w23))}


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


def flex_key(model: Model, ratio: float | None = None, damping_scale: float = 1.0,
             mode: tuple | list | None = None):
    """The hashable torsion-mode key of one plant (None: rigid): the nominal mode, a member of
    the ratio family (``ratio``, at the nominal spring) or a mode of its own (``mode`` =
    (f_res_hz, ratio)), with the damper scaled by ``damping_scale``."""
    if model.flex_hz is None:
        return None
    if mode is not None:
        return (float(mode[0]), float(mode[1]), model.flex_zeta, None, damping_scale)
    return (model.flex_hz, model.flex_ratio, model.flex_zeta, ratio, damping_scale)


def discrete_plant(joint: int, model: Model | None = None, *, flexible: bool = True,
                   ratio: float | None = None, damping_scale: float = 1.0,
                   mode: tuple | list | None = None):
    """Discrete analysis plant P_d(z) = ZOH(1/s² · flex) · z^-delay_samples (no shift).

    The command w_k acts over [k, k+1)·Ts after ``delay_samples`` samples, so it first
    shows in the measured angle of sample k + delay_samples + 1 (docs/method.md §2, §7).
    ``ratio``/``damping_scale``/``mode`` pick a member of the joint-1 posture family
    (:func:`flex_key`).
    """
    model, _ = _settings_for(joint, model)
    flex = flex_key(model, ratio, damping_scale, mode) if flexible else None
    return _discrete_plant(flex, model.delay_samples)


@functools.lru_cache(maxsize=256)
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


def family(joint: int, model: Model | None = None) -> list[dict]:
    """The posture family of the robustness check: kwargs for :func:`discrete_plant`."""
    model, _ = _settings_for(joint, model)
    if model.flex_hz is None:
        return []
    scales = model.family_damping or [1.0]
    return ([dict(ratio=r, damping_scale=c) for r in model.family_ratio for c in scales]
            + [dict(mode=tuple(m), damping_scale=c) for m in model.family_modes for c in scales])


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
