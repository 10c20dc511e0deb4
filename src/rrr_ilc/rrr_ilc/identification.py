"""Identification of the base parameters p (docs/identification.md, docs/method.md §4.3). ROS-free.

Two estimators of the same p (tau = R(q, qd, qdd) p, rrr_kinematics.regressor):

- :class:`BatchAdaptive`, the batch adaptive law of Hamamoto and Sugie (2001) run by
  repeated trials: trial k applies tau = Kp e + Kd ed + R_r p_k (R_r = R(q_r, qd_r, qdd_r),
  the reference only), and after the trial

      p_{k+1} = p_k + K_r <R_r, ed_k + beta s(e_k)>,    <U, V> = sum_n U_n^T V_n Ts.

  :func:`convergence_condition` checks the gains against the condition derived in
  docs/identification.md ("Convergence condition").
- :func:`least_squares`, ordinary or weighted least squares on recorded samples (the
  cross-check), with :func:`estimate_states` to reconstruct q, qd, qdd offline from the
  quantised encoder angles.

:func:`torque_nrmse` scores a model's torque prediction against the applied torque.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from rrr_common.protocol import Ts as TS_DEFAULT
from rrr_kinematics.dynamics import Dynamics

#: s(e) = a tanh(e / a): the derivative of the potential S(e) = a^2 log cosh(e / a).
#: Slope 1 at e = 0 (so beta s(e) ~ beta e for small errors), |s(e)| < a (saturation level a).
SATURATION = "a*tanh(e/a)"

#: a parameter is refused when its largest torque contribution over the reference,
#: max_{n, j} |R_r[n, j, i] p_i| / tau_max_j, exceeds this factor (docs/identification.md)
BOUND_FACTOR = 10.0


class IdentificationError(ValueError):
    """Bad input to or a failed step of the identification; names field, sample, joint,
    trial or parameter."""


def saturation(e, a: float) -> np.ndarray:
    """s(e) = a tanh(e / a) per element [rad]: slope 1 at 0, saturates at +-a."""
    return a * np.tanh(np.asarray(e, dtype=float) / a)


def inner(U, V, Ts: float = TS_DEFAULT) -> np.ndarray:
    """<U, V> = sum over samples of U_n^T V_n * Ts: the trial integral of U^T V.

    U (N, 3, m) or (N, 3), V (N, 3, l) or (N, 3): (m, l), (m,) or a number."""
    return np.tensordot(np.asarray(U, dtype=float), np.asarray(V, dtype=float),
                        axes=([0, 1], [0, 1])) * Ts


# ------------------------------------------------------------------------------ trial data
@dataclass
class TrialData:
    """What one trial recorded, each (N, 3): reference q_r, qd_r, qdd_r; e = q_r - q (q the
    encoder angle), ed = qd_r - qd_hat (the controller's Kalman estimate), tau the torque
    commanded at each sample, q_hat and qd_hat the estimates; Ts the sample time [s]."""

    q_r: np.ndarray
    qd_r: np.ndarray
    qdd_r: np.ndarray
    e: np.ndarray
    ed: np.ndarray
    tau: np.ndarray
    q_hat: np.ndarray
    qd_hat: np.ndarray
    Ts: float = TS_DEFAULT

    ARRAYS = ("q_r", "qd_r", "qdd_r", "e", "ed", "tau", "q_hat", "qd_hat")

    @property
    def n(self) -> int:
        return int(np.shape(self.q_r)[0])

    def check(self) -> "TrialData":
        """Arrays as float (N, 3), all the same N >= 1, finite; Ts > 0. Raises
        IdentificationError naming the field, sample and joint. Returns self."""
        if not (isinstance(self.Ts, (int, float)) and np.isfinite(self.Ts) and self.Ts > 0):
            raise IdentificationError(f"TrialData.Ts must be a positive number, got {self.Ts!r}")
        n = None
        for name in self.ARRAYS:
            try:
                a = np.asarray(getattr(self, name), dtype=float)
            except (TypeError, ValueError):
                raise IdentificationError(f"TrialData.{name}: not an array of numbers") from None
            if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] < 1:
                raise IdentificationError(f"TrialData.{name}: shape must be (N, 3), got {a.shape}")
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise IdentificationError(f"TrialData.{name}: {a.shape[0]} samples, q_r has {n}")
            bad = np.argwhere(~np.isfinite(a))
            if bad.size:
                k, j = bad[0]
                raise IdentificationError(f"TrialData.{name}: sample {k}, joint {j + 1} is not "
                                          f"finite ({a[k, j]}; {len(bad)} such values)")
            setattr(self, name, a)
        return self


# ------------------------------------------------------------------ convergence condition
def loop_response_matrix(R_r, D, Kp, Kd, beta: float, Ts: float = TS_DEFAULT, b=None,
                         delay: int = 0) -> np.ndarray:
    """M = <R_r, G R_r> (m, m) of the linearised PD loop (docs/identification.md):

        D(t) edd + (Kd + b) ed + Kp e = w(t - delay Ts),    y = ed + beta e,   e(0) = ed(0) = 0,

    driven by each column of R_r (N, 3, m) as the torque error w. D (3, 3) constant or
    (N, 3, 3) along the reference; Kp, Kd, b (3,). Semi-implicit Euler at Ts (one step per
    sample, all m columns at once). Column i of M is <R_r, y_i>: so dp_{k+1} = (I - K_r M) dp_k."""
    R_r = np.asarray(R_r, dtype=float)
    N, _, m = R_r.shape
    D = np.asarray(D, dtype=float)
    if D.shape not in ((3, 3), (N, 3, 3)):
        raise IdentificationError(f"loop_response_matrix: D must be (3, 3) or ({N}, 3, 3), "
                                  f"got {D.shape}")
    Dinv = np.broadcast_to(np.linalg.inv(D), (N, 3, 3))
    kp = np.asarray(Kp, dtype=float).reshape(3, 1)
    kd = (np.asarray(Kd, dtype=float) + (0.0 if b is None else np.asarray(b, dtype=float))).reshape(3, 1)
    e = np.zeros((3, m))
    ed = np.zeros((3, m))
    Y = np.empty((N, 3, m))
    for n in range(N):
        Y[n] = ed + beta * e
        w = R_r[n - delay] if n >= delay else 0.0
        ed = ed + Ts * (Dinv[n] @ (w - kd * ed - kp * e))
        e = e + Ts * ed
    return np.einsum("njk,njl->kl", R_r, Y) * Ts


@dataclass
class ConvergenceReport:
    """Result of :func:`convergence_condition`; ``ok``: the guaranteed (sufficient)
    condition holds and, if M was given, the linear model's spectral radius is < 1."""

    ok: bool
    passive: bool            # beta D(t) < Kd + b over the reference (every eigenvalue)
    passivity_margin: float  # min_t lambda_min(Kd + b - beta D(t)) [N·m·s/rad]
    rho: float               # min(min_j Kp_j / beta, passivity_margin) [N·m·s/rad]
    gamma: float             # lambda_max(L_r^1/2 K_r L_r^1/2) of the given K_r (nan: none)
    gamma_max: float         # 2 rho: K_r <= gamma L_r^-1 converges for 0 < gamma < gamma_max
    spectral_radius: float   # of I - K_r M, M from loop_response_matrix (nan: not given)
    text: str = ""


def convergence_condition(Kp, Kd, beta: float, D, L_r=None, K_r=None, b=None,
                          M=None) -> ConvergenceReport:
    """Evaluate the convergence condition of docs/identification.md for gains Kp, Kd (3,)
    [N·m/rad, N·m·s/rad], beta [1/s] and the inertia D (3, 3) or (N, 3, 3) along the reference
    (an upper bound of the true one: scale the nominal by its uncertainty). b (3,) the viscous
    friction the loop certainly has (default 0). With L_r and K_r (m, m): the gain test
    0 < gamma(K_r) < 2 rho; with M (loop_response_matrix) also rho(I - K_r M)."""
    kp = np.broadcast_to(np.asarray(Kp, dtype=float), (3,))
    kd = np.broadcast_to(np.asarray(Kd, dtype=float), (3,))
    bb = np.zeros(3) if b is None else np.broadcast_to(np.asarray(b, dtype=float), (3,))
    problems = []
    if not np.all(kp > 0):
        problems.append(f"Kp must be > 0 per joint, got {kp.tolist()}")
    if not np.all(kd > 0):
        problems.append(f"Kd must be > 0 per joint, got {kd.tolist()}")
    if not (np.isfinite(beta) and beta > 0):
        problems.append(f"beta must be > 0, got {beta}")
    D = np.asarray(D, dtype=float)
    Ds = D[None] if D.ndim == 2 else D
    lam = np.linalg.eigvalsh(np.diag(kd + bb)[None] - beta * Ds)    # (N, 3) ascending
    margin = float(lam[:, 0].min())
    passive = margin > 0
    rho = float(min(np.min(kp) / beta, margin)) if beta > 0 else float("nan")
    gamma = float("nan")
    srad = float("nan")
    if K_r is not None and L_r is not None:
        L = np.asarray(L_r, dtype=float)
        w, V = np.linalg.eigh(L)
        if w[0] <= 0:
            problems.append("L_r is singular: the reference does not excite every parameter")
        else:
            Lh = (V * np.sqrt(w)) @ V.T
            S = Lh @ np.asarray(K_r, dtype=float) @ Lh
            ev = np.linalg.eigvalsh(0.5 * (S + S.T))
            gamma = float(ev[-1])
            if ev[0] <= 0:
                problems.append(f"K_r is not positive definite (L_r-scaled eigenvalue {ev[0]:.3g})")
    if M is not None and K_r is not None:
        A = np.eye(len(M)) - np.asarray(K_r, dtype=float) @ np.asarray(M, dtype=float)
        srad = float(np.max(np.abs(np.linalg.eigvals(A))))
    if not passive:
        problems.append(f"not passive: beta D exceeds Kd + b (margin {margin:.3g} N·m·s/rad; "
                        f"need beta < Kd/D per joint)")
    if np.isfinite(gamma) and passive and not gamma < 2 * rho:
        problems.append(f"gain too large: gamma = {gamma:.4g} >= gamma_max = 2 rho = {2 * rho:.4g}")
    if np.isfinite(srad) and srad >= 1.0:
        problems.append(f"the linear model diverges: spectral radius of I - K_r M = {srad:.4g} >= 1")
    ok = not problems
    text = (f"passivity margin min(Kd + b - beta D) = {margin:.4g} N·m·s/rad, "
            f"rho = min(Kp/beta, margin) = {rho:.4g}, gamma = {gamma:.4g}, "
            f"gamma_max = {2 * rho:.4g}, spectral radius(I - K_r M) = {srad:.4g}: "
            + ("ok" if ok else "; ".join(problems)))
    return ConvergenceReport(ok, passive, margin, rho, gamma, 2 * rho, srad, text)


GAIN_RULES = ("passive", "model")
"""How BatchAdaptive derives K_r: ``passive`` K_r = gamma L_r^-1 (the guaranteed condition
0 < gamma < 2 rho), ``model`` K_r = gamma M_nominal^-1 (one Gauss-Newton step of the nominal
loop model; checked over an uncertainty set, docs/identification.md "Model gain")."""

ROBUST_RADIUS_MAX = 0.5
"""The model gain is refused unless the spectral radius of I - K_r M stays below this over
the uncertainty set (the error must at least halve per trial in every checked model)."""


def robust_radius(R_r, K_r, D, Kp, Kd, beta, Ts, b, delay, inertia_margin):
    """(max spectral radius of I - K_r M, number of models) over the loop models M of
    :func:`loop_response_matrix` with inertia D/margin, D, D*margin, viscous friction 0 and
    b, delay and delay + 2 samples: the linear recursion dp_{k+1} = (I - K_r M) dp_k converges
    for every one of them if the result is below 1."""
    worst, n = 0.0, 0
    m = K_r.shape[0]
    for f in (1.0 / inertia_margin, 1.0, inertia_margin):
        for bb in (np.zeros(3), np.asarray(b, dtype=float)):
            for d in (delay, delay + 2):
                M = loop_response_matrix(R_r, f * np.asarray(D), Kp, Kd, beta, Ts, bb, d)
                worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(np.eye(m) - K_r @ M)))))
                n += 1
    return worst, n


# ------------------------------------------------------------------------ batch adaptive
class BatchAdaptive:
    """Hamamoto-Sugie batch adaptive identification (docs/identification.md).

    ``gain``: the adaptation gain K_r as an (m, m) matrix, a number gamma (K_r = gamma
    L_r^-1), or None (gamma = rho of the convergence condition: the middle of the
    guaranteed interval (0, 2 rho), which needs Kp and Kd; gains that are not passive are
    refused). An explicit gain is kept as given: check ``.report.ok``. ``reference`` (Q, QD, QDD) of
    the trial (every sample; the trial's reference is compared with it at each update);
    without it, the first update's q_r, qd_r, qdd_r fix it. ``dynamics`` (default: the
    nominal model of the regressor's description and load) gives the inertia D(q_r) for the
    condition, times ``inertia_margin`` (the truth may be heavier). ``b`` (3,) viscous
    friction counted as damping in the condition (default none). ``tau_max`` (3,) for the
    parameter bound (default the description's). ``delay`` [samples] of the torque path in
    the linear model (only the spectral radius uses it).
    """

    def __init__(self, regressor, beta: float, a: float, gain=None, Kp=None, Kd=None,
                 reference=None, Ts: float = TS_DEFAULT, dynamics: Dynamics | None = None,
                 inertia_margin: float = 1.3, b=None, tau_max=None, delay: int = 0,
                 gain_rule: str = "passive"):
        self.reg = regressor
        if gain_rule not in GAIN_RULES:
            raise IdentificationError(f"BatchAdaptive: gain_rule must be one of {GAIN_RULES}, "
                                      f"got {gain_rule!r}")
        self.gain_rule = gain_rule
        if gain_rule == "model" and (Kp is None or Kd is None or np.ndim(gain) > 0):
            raise IdentificationError("BatchAdaptive: gain_rule 'model' needs Kp, Kd and a "
                                      "number (or None) as gain")
        if not (np.isfinite(beta) and beta > 0):
            raise IdentificationError(f"BatchAdaptive: beta must be > 0 [1/s], got {beta}")
        if not (np.isfinite(a) and a > 0):
            raise IdentificationError(f"BatchAdaptive: a must be > 0 [rad], got {a}")
        if not Ts > 0:
            raise IdentificationError(f"BatchAdaptive: Ts must be > 0, got {Ts}")
        self.beta = float(beta)
        self.a = float(a)
        self.Ts = float(Ts)
        self.Kp = None if Kp is None else np.broadcast_to(np.asarray(Kp, dtype=float), (3,)).copy()
        self.Kd = None if Kd is None else np.broadcast_to(np.asarray(Kd, dtype=float), (3,)).copy()
        if gain is None and (self.Kp is None or self.Kd is None):
            raise IdentificationError("BatchAdaptive: gain=None derives K_r from the convergence "
                                      "condition and needs Kp and Kd")
        self.gain = gain
        self.dynamics = dynamics
        self.inertia_margin = float(inertia_margin)
        self.b = None if b is None else np.broadcast_to(np.asarray(b, dtype=float), (3,)).copy()
        desc_tau = getattr(getattr(regressor, "desc", None), "tau_max", (np.inf,) * 3)
        self.tau_max = np.broadcast_to(np.asarray(desc_tau if tau_max is None else tau_max,
                                                  dtype=float), (3,)).copy()
        self.delay = int(delay)
        self.K_r = None if (gain is None or np.ndim(gain) == 0) else self._matrix(gain)
        self.robust = None
        self.R_r = self.L_r = self.D_r = self.bound = self.report = None
        self.reference = None
        if reference is not None:
            self.set_reference(*reference)

    def _matrix(self, gain) -> np.ndarray:
        K = np.asarray(gain, dtype=float)
        if K.shape != (self.reg.m, self.reg.m) or not np.all(np.isfinite(K)):
            raise IdentificationError(f"BatchAdaptive: gain must be a number or a finite "
                                      f"({self.reg.m}, {self.reg.m}) matrix, got shape {K.shape}")
        return K

    # ---- reference, K_r, bound, condition ------------------------------------------------
    def set_reference(self, Q, QD, QDD) -> None:
        """Regressor along the reference R_r (N, 3, m), L_r = <R_r, R_r>, K_r, the parameter
        bound and the convergence report (``.report``)."""
        try:
            R_r = self.reg.R_stack(Q, QD, QDD)
        except ValueError as exc:
            raise IdentificationError(f"BatchAdaptive reference: {exc}") from None
        self.reference = tuple(np.array(x, dtype=float).reshape(-1, 3) for x in (Q, QD, QDD))
        self.R_r = R_r
        self.L_r = inner(R_r, R_r, self.Ts)
        w = np.linalg.eigvalsh(self.L_r)
        #: condition number of L_r (inf: singular, the reference does not excite every p_i)
        self.L_r_cond = float(w[-1] / w[0]) if w[0] > 0 else float("inf")
        if not np.isfinite(self.L_r_cond) or self.L_r_cond > 1e12:
            weak = self.reg.names[int(np.argmin(np.diag(self.L_r)))]
            raise IdentificationError(f"BatchAdaptive: L_r = <R_r, R_r> is singular (condition "
                                      f"{self.L_r_cond:.3g}); the reference does not excite "
                                      f"every base parameter (weakest: '{weak}')")
        dyn = self.dynamics if self.dynamics is not None else Dynamics(self.reg.desc, self.reg.load)
        self.D_r = self.inertia_margin * dyn.D_batch(self.reference[0])
        # bound_i: |p_i| whose largest torque share over the reference is BOUND_FACTOR x tau_max
        share = np.max(np.abs(R_r) / self.tau_max[None, :, None], axis=(0, 1))
        with np.errstate(divide="ignore"):
            self.bound = np.where(share > 0, BOUND_FACTOR / share, np.inf)
        L_inv = np.linalg.inv(self.L_r)
        if self.gain_rule == "model":
            gamma = 1.0 if self.gain is None else float(self.gain)
            b_nom = dyn.b if self.b is None else self.b
            self.M_nominal = loop_response_matrix(R_r, dyn.D_batch(self.reference[0]), self.Kp,
                                                  self.Kd, self.beta, self.Ts, b_nom, self.delay)
            self.K_r = gamma * np.linalg.inv(self.M_nominal)
            self.robust = robust_radius(R_r, self.K_r, dyn.D_batch(self.reference[0]), self.Kp,
                                        self.Kd, self.beta, self.Ts, b_nom, self.delay,
                                        self.inertia_margin)
        elif self.gain is None or np.ndim(self.gain) == 0:
            if self.gain is None:
                rep = convergence_condition(self.Kp, self.Kd, self.beta, self.D_r, b=self.b)
                if not rep.ok:
                    raise IdentificationError(f"BatchAdaptive: no gain converges for these "
                                              f"gains: {rep.text}")
                gamma = rep.rho
            else:
                gamma = float(self.gain)
            self.K_r = gamma * L_inv
            self.K_r = 0.5 * (self.K_r + self.K_r.T)
        self.report = None
        if self.Kp is not None and self.Kd is not None:
            M = loop_response_matrix(R_r, self.D_r, self.Kp, self.Kd, self.beta, self.Ts,
                                     self.b, self.delay)
            self.M = M
            self.report = convergence_condition(self.Kp, self.Kd, self.beta, self.D_r,
                                                self.L_r, self.K_r, self.b, M)
            if self.gain_rule == "model":
                worst, cases = self.robust
                ok = worst < ROBUST_RADIUS_MAX
                self.report = ConvergenceReport(
                    ok, self.report.passive, self.report.passivity_margin, self.report.rho,
                    self.report.gamma, self.report.gamma_max, worst,
                    f"model gain K_r = gamma M_nominal^-1: spectral radius of I - K_r M at most "
                    f"{worst:.3g} over {cases} loop models (inertia x 1/{self.inertia_margin:g}.."
                    f"{self.inertia_margin:g}, viscous friction 0..nominal, delay "
                    f"{self.delay}..{self.delay + 2} samples): "
                    + ("ok" if ok else f"not below {ROBUST_RADIUS_MAX:g}, refused"))

    # ---- the law ---------------------------------------------------------------------------
    def initial(self) -> np.ndarray:
        """p_0 = 0 (the first trial runs on PD alone)."""
        return np.zeros(self.reg.m)

    def feedforward(self, p, Q, QD, QDD) -> np.ndarray:
        """tau_ff = R(q_r, qd_r, qdd_r) p for every sample, (N, 3) [N·m]."""
        p = self._p(p, "feedforward")
        if self.R_r is not None and self.reference is not None and \
                np.shape(Q) == self.reference[0].shape and np.array_equal(Q, self.reference[0]) \
                and np.array_equal(QD, self.reference[1]) and np.array_equal(QDD, self.reference[2]):
            return self.R_r @ p
        try:
            return self.reg.R_stack(Q, QD, QDD) @ p
        except ValueError as exc:
            raise IdentificationError(f"BatchAdaptive.feedforward: {exc}") from None

    def signal(self, data: TrialData) -> np.ndarray:
        """dy = ed + beta s(e), (N, 3)."""
        return data.ed + self.beta * saturation(data.e, self.a)

    def update(self, p, data: TrialData, trial: int | None = None) -> np.ndarray:
        """p_{k+1} = p_k + K_r <R_r, ed + beta s(e)>. Raises IdentificationError when a value
        is not finite or |p_i| exceeds bound_i (the caller keeps p)."""
        where = f"trial {trial}" if trial is not None else "update"
        p = self._p(p, where)
        data.check()
        if self.reference is None:
            self.set_reference(data.q_r, data.qd_r, data.qdd_r)
        ref = self.reference
        if data.n != len(ref[0]):
            raise IdentificationError(f"{where}: {data.n} samples, the reference has {len(ref[0])}")
        for name, mine in zip(("q_r", "qd_r", "qdd_r"), ref):
            dev = np.abs(getattr(data, name) - mine)
            if dev.max() > 1e-9 * (1.0 + np.abs(mine).max()):
                k, j = np.unravel_index(np.argmax(dev), dev.shape)
                raise IdentificationError(f"{where}: {name} differs from the reference at sample "
                                          f"{k}, joint {j + 1} ({dev[k, j]:.3g}): another trajectory")
        if abs(data.Ts - self.Ts) > 1e-12:
            raise IdentificationError(f"{where}: Ts {data.Ts} differs from the law's {self.Ts}")
        step = self.K_r @ inner(self.R_r, self.signal(data), self.Ts)
        p_next = p + step
        names = self.reg.names
        bad = np.flatnonzero(~np.isfinite(p_next))
        if bad.size:
            raise IdentificationError(f"{where}: parameter '{names[bad[0]]}' would be "
                                      f"{p_next[bad[0]]} (not finite); p kept")
        over = np.flatnonzero(np.abs(p_next) > self.bound)
        if over.size:
            i = over[np.argmax(np.abs(p_next[over]) / self.bound[over])]
            raise IdentificationError(f"{where}: parameter '{names[i]}' would be {p_next[i]:.4g}, "
                                      f"beyond its bound {self.bound[i]:.4g} ({BOUND_FACTOR:g} x "
                                      f"tau_max over the reference); p kept")
        return p_next

    def _p(self, p, where) -> np.ndarray:
        p = np.asarray(p, dtype=float)
        if p.shape != (self.reg.m,):
            raise IdentificationError(f"{where}: p must have {self.reg.m} values, got {p.shape}")
        bad = np.flatnonzero(~np.isfinite(p))
        if bad.size:
            raise IdentificationError(f"{where}: p['{self.reg.names[bad[0]]}'] is not finite")
        return p


# ----------------------------------------------------------------------- least squares
def least_squares(regressor, Q, QD, QDD, TAU, weights=None) -> tuple[np.ndarray, np.ndarray]:
    """p and its covariance (m, m) from the stacked R(q_n, qd_n, qdd_n) p = tau_n.

    ``weights`` None: OLS, cov = s^2 (W^T W)^-1 with s^2 = RSS / (3N - m). "wls": the
    two-step weighted LS (an OLS pass, then each joint weighted by 1 / its residual variance
    sigma_j^2; cov = (W^T Sigma^-1 W)^-1 with the estimated sigma_j). An array (3,) or
    (N, 3) of weights (inverse variances): cov = s_w^2 (W^T Omega W)^-1, s_w^2 the weighted
    RSS / (3N - m)."""
    try:
        W = regressor.R_stack(Q, QD, QDD, flat=True)
        tau = np.asarray(TAU, dtype=float)
        if tau.shape != (W.shape[0] // 3, 3):
            raise IdentificationError(f"least_squares: TAU must have shape ({W.shape[0] // 3}, 3), "
                                      f"got {tau.shape}")
    except IdentificationError:
        raise
    except ValueError as exc:
        raise IdentificationError(f"least_squares: {exc}") from None
    bad = np.argwhere(~np.isfinite(tau))
    if bad.size:
        raise IdentificationError(f"least_squares: TAU sample {bad[0][0]}, joint {bad[0][1] + 1} "
                                  "is not finite")
    N, m = tau.shape[0], regressor.m
    dof = 3 * N - m
    if dof <= 0:
        raise IdentificationError(f"least_squares: {N} samples give {3 * N} equations for {m} "
                                  "parameters")
    y = tau.reshape(-1)
    if isinstance(weights, str):
        if weights != "wls":
            raise IdentificationError(f"least_squares: weights must be None, 'wls' or an array, "
                                      f"got {weights!r}")
        p0, _ = _wls(W, y, np.ones(3 * N), dof, m)
        r = (y - W @ p0).reshape(N, 3)
        var = np.sum(r * r, axis=0) / (N - m / 3.0)
        if not np.all(var > 0):
            j = int(np.argmin(var))
            raise IdentificationError(f"least_squares: joint {j + 1} has zero residual variance; "
                                      "WLS weights undefined (use OLS)")
        p, cov = _wls(W, y, np.tile(1.0 / var, N), None, m)
        return p, cov
    if weights is None:
        return _wls(W, y, np.ones(3 * N), dof, m)
    w = np.asarray(weights, dtype=float)
    if w.shape == (3,):
        w = np.tile(w, N)
    elif w.shape == (N, 3):
        w = w.reshape(-1)
    else:
        raise IdentificationError(f"least_squares: weights must have shape (3,) or ({N}, 3), "
                                  f"got {w.shape}")
    if not np.all(np.isfinite(w) & (w > 0)):
        raise IdentificationError("least_squares: weights must be finite and > 0")
    return _wls(W, y, w, dof, m)


def _wls(W, y, w, dof, m):
    """Weighted LS by lstsq of sqrt(w)-scaled rows; cov = s^2 (W^T Omega W)^-1 (s^2 = 1
    when dof is None: the weights are the inverse variances)."""
    sw = np.sqrt(w)
    A = W * sw[:, None]
    p, _, rank, sv = np.linalg.lstsq(A, y * sw, rcond=None)
    if rank < m:
        raise IdentificationError(f"least_squares: the samples excite only {rank} of {m} "
                                  "parameters (rank-deficient regressor)")
    s2 = 1.0 if dof is None else float(np.sum((sw * (y - W @ p)) ** 2) / dof)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    cov = (Vt.T / s**2) @ Vt * s2
    return p, cov


def estimate_states(q, Ts: float = TS_DEFAULT, cutoff_hz: float = 20.0, order: int = 4):
    """(Q, QD, QDD) each (N, 3) from encoder angles q (N, 3), offline.

    Zero-phase low-pass (Butterworth of ``order``, cut-off ``cutoff_hz``, applied forwards
    and backwards by scipy.signal.filtfilt, odd extension of ten cut-off periods at the ends:
    no lag, the magnitude squared), then second-order
    central differences (numpy.gradient; one-sided at the ends). 20 Hz: twice the exciting
    trajectory's 10 Hz band (docs/method.md §4.4) and below the 28 Hz column mode; the
    quantisation noise (resolution / sqrt(12)) is removed above it."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 3:
        raise IdentificationError(f"estimate_states: q must have shape (N, 3), got {q.shape}")
    if not (0 < cutoff_hz < 0.5 / Ts):
        raise IdentificationError(f"estimate_states: cutoff_hz must be in (0, {0.5 / Ts}), "
                                  f"got {cutoff_hz}")
    bad = np.argwhere(~np.isfinite(q))
    if bad.size:
        raise IdentificationError(f"estimate_states: sample {bad[0][0]}, joint {bad[0][1] + 1} "
                                  "is not finite")
    b, a = scipy.signal.butter(order, cutoff_hz, fs=1.0 / Ts)
    if q.shape[0] <= 3 * max(len(a), len(b)):
        raise IdentificationError(f"estimate_states: {q.shape[0]} samples are too few for the filter")
    # odd extension over ten cut-off periods at each end (filtfilt's default 3 (order + 1)
    # samples leave edge transients of 1e-4 rad that the differences amplify)
    pad = min(q.shape[0] - 1, int(np.ceil(10.0 / (cutoff_hz * Ts))))
    Qf = scipy.signal.filtfilt(b, a, q, axis=0, padlen=pad)
    QD = np.gradient(Qf, Ts, axis=0)
    QDD = np.gradient(QD, Ts, axis=0)
    return Qf, QD, QDD


def torque_nrmse(tau_pred, tau_meas) -> np.ndarray:
    """Per joint RMS(tau_pred - tau_meas) / RMS(tau_meas), (3,): the relative size of the
    prediction error (0 = exact; the issue's goal <= 0.05). Inputs (N, 3)."""
    pred = np.asarray(tau_pred, dtype=float)
    meas = np.asarray(tau_meas, dtype=float)
    if pred.shape != meas.shape or pred.ndim != 2 or pred.shape[1] != 3:
        raise IdentificationError(f"torque_nrmse: shapes must be equal (N, 3), got {pred.shape} "
                                  f"and {meas.shape}")
    rms_meas = np.sqrt(np.mean(meas**2, axis=0))
    if not np.all(rms_meas > 0):
        j = int(np.argmin(rms_meas))
        raise IdentificationError(f"torque_nrmse: measured torque of joint {j + 1} is zero")
    return np.sqrt(np.mean((pred - meas) ** 2, axis=0)) / rms_meas


__all__ = ["IdentificationError", "TrialData", "BatchAdaptive", "ConvergenceReport",
           "convergence_condition", "loop_response_matrix", "least_squares", "estimate_states",
           "torque_nrmse", "saturation", "inner", "SATURATION", "BOUND_FACTOR"]


def least_squares_fixed(regressor, Q, QD, QDD, TAU, fixed, p_fixed) -> np.ndarray:
    """Two-step WLS (as ``least_squares(weights="wls")``) of the parameters not ``fixed``,
    the ``fixed`` ones (bool mask (m,)) held at their ``p_fixed`` values (a prior, e.g. the
    nominal model, for the combinations the trajectory hardly excites: fitted freely they
    take up unmodelled torque and can make D(q) indefinite). Returns p (m,)."""
    fixed = np.asarray(fixed, dtype=bool)
    p_fixed = np.asarray(p_fixed, dtype=float)
    if fixed.shape != (regressor.m,) or p_fixed.shape != (regressor.m,):
        raise IdentificationError(f"least_squares_fixed: fixed and p_fixed must have "
                                  f"{regressor.m} entries, got {fixed.shape}, {p_fixed.shape}")
    W = regressor.R_stack(Q, QD, QDD, flat=True)
    tau = np.asarray(TAU, dtype=float)
    if tau.shape != (W.shape[0] // 3, 3) or not np.all(np.isfinite(tau)):
        raise IdentificationError(f"least_squares_fixed: TAU must be finite, shape "
                                  f"({W.shape[0] // 3}, 3), got {tau.shape}")
    N = tau.shape[0]
    free = ~fixed
    if 3 * N <= int(free.sum()):
        raise IdentificationError(f"least_squares_fixed: {N} samples for {int(free.sum())} "
                                  "free parameters")
    y = tau.reshape(-1) - W[:, fixed] @ p_fixed[fixed]
    Wf = W[:, free]
    p0 = np.linalg.lstsq(Wf, y, rcond=None)[0]
    r = (y - Wf @ p0).reshape(N, 3)
    var = np.mean(r * r, axis=0)
    if not np.all(var > 0):
        raise IdentificationError("least_squares_fixed: a joint has zero residual variance")
    sw = np.sqrt(np.tile(1.0 / var, N))
    p = p_fixed.copy()
    p[free] = np.linalg.lstsq(Wf * sw[:, None], y * sw, rcond=None)[0]
    return p
