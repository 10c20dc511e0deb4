"""MIMO check of the H∞ (or any SISO) joint controllers on rrr_sim's linearised arm: all
couplings and the torsion mode, over a posture grid (``rrr-hinf-design``, tests).

Here, with the tools, because it needs both rrr_control's controllers and rrr_sim's plant
(rrr_control does not depend on rrr_sim)."""
from __future__ import annotations

import functools
from typing import Any

import numpy as np
from rrr_common.protocol import Ts
from rrr_control.hinf.model import _check_joint


#: posture grid (q2, q3) [deg] of :func:`plant_check`: 15° steps over the full circle
PLANT_GRID = tuple((a, b) for a in range(0, 360, 15) for b in range(0, 360, 15))


@functools.lru_cache(maxsize=2)
def _sim(truth: bool = False):
    """rrr_sim's plant (gravity and friction off = ideally compensated) and the model D̄.

    ``truth`` False (default): the plant's rigid body is robot.yaml's model (rrr_sim.truth.
    nominal_truth), the model the designs are made from, so the check sees the torsion mode
    and the couplings but no parameter error; True: the plant's true inertials (rrr_sim.truth,
    docs/method.md §7.1), i.e. also the mismatch between D̄ and the true D."""
    from rrr_kinematics.dynamics import Dynamics  # (pinocchio: imported on first use)
    from rrr_sim.plant import Plant, PlantConfig
    from rrr_sim.truth import nominal_truth
    cfg = PlantConfig.from_dict({"effects": {"gravity": False, "friction": False,
                                             "stribeck": False}})
    if not truth:
        cfg = cfg.with_overrides(nominal_truth(cfg))
    return Plant(cfg, seed=0), Dynamics()


@functools.lru_cache(maxsize=2048)
def _sim_discrete(q2_deg: float, q3_deg: float, truth: bool = False):
    """ZOH discretisation (Ad, Bd, C) from w (3,) to the encoder angles at posture (0, q2, q3).

    The computed-torque law τ = D̄(q) w (+ the compensated terms) makes w the input;
    gravity and friction are off because ḡ and τ̄_f cancel them (docs/method.md §5.1).
    """
    from scipy.linalg import expm

    plant, dyn = _sim(truth)
    q = np.radians([0.0, q2_deg, q3_deg])
    A, B, C, _D = plant.linearize(q)
    Bw = B @ dyn.D(q)
    n = A.shape[0]
    M = expm(np.block([[A, Bw], [np.zeros((3, n + 3))]]) * Ts)
    return M[:n, :n], M[:n, n:], np.asarray(C, float)


def plant_frf(joint: int, posture_deg, f_hz, truth: bool = False) -> np.ndarray:
    """Continuous FRF from w_i to q_i of rrr_sim's linearisation at (0, q2, q3) [deg]:
    (G(jω) D̄(q))_ii with the other joints free (no delay); ``truth`` as in _sim."""
    _check_joint(joint)
    plant, dyn = _sim(truth)
    q = np.radians([0.0, *posture_deg])
    G = plant.frf(q, f_hz)
    return (G @ dyn.D(q))[:, joint - 1, joint - 1]


def _mimo_radius(q2, q3, ctls, delay: int, gain: float, truth: bool = False) -> float:
    Ap, Bp, Cp = _sim_discrete(float(q2), float(q3), bool(truth))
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
                extra_delay: int = 0, truth: bool = False) -> dict[str, Any]:
    """MIMO closed loop of the three controllers on rrr_sim's linearised arm.

    Per posture (0, q2, q3) [deg]: the exact ZOH discretisation of the linearisation
    (torsion mode and all couplings, from w through τ = D̄ w), 2 + ``extra_delay`` samples
    of delay on each input, w = gain·diag(K_i) e. Returns the worst closed-loop spectral
    radius, its posture and the number of unstable postures. ``truth``: the plant's true
    inertials instead of robot.yaml's (see _sim).
    """
    delay = 2 + int(extra_delay)
    radii = [(_mimo_radius(a, b, controllers, delay, gain, truth), (a, b)) for a, b in postures]
    worst = max(radii)
    return dict(n=len(radii), unstable=sum(r >= 1.0 for r, _ in radii), rho=worst[0],
                posture_deg=worst[1], gain=gain, extra_delay=int(extra_delay), truth=bool(truth))
