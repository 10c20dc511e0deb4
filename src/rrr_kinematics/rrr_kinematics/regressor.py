"""Base-parameter regressor of the RRR arm: tau = R(q, qd, qdd) p (docs/method.md §4.2).

Full model: tau = Y(q, qd, qdd) pi, with Y (3, 36) = [pinocchio's joint-torque regressor
(3, 30) | diag(sign qd) | diag(qd)] and pi the 36 physical parameters (dynamics.PARAM_NAMES:
per body m, m c, inertia about the body frame origin in pinocchio's order, then Coulomb
and viscous friction). Many columns of Y are zero or linear combinations of others, so pi
is not identifiable; the base parameters p = K_b pi are (Gautier's numerical method):

    W = [Y(s_1); ...; Y(s_N)]                (random states, seeded)
    W P = Q [R1 R2]                         (QR with column pivoting, rank m from |R_ii|)
    W P_2 = W P_1 R1^-1 R2   =>   p = [I, R1^-1 R2] P^T pi = K_b pi,   R = Y P_1.

The pivoted QR fixes the rank m. Which m columns represent the base set is a choice
(any m independent ones will do); by default (``prefer="classic"``) they are picked
greedily in CLASSIC_ORDER, which gives the textbook grouping (Iyy_j, mz_j, m_j fold into
the others); ``prefer="pivot"`` keeps the pivot's choice. Either way beta solves
W_dep = W_base beta and p reproduces RNEA + friction to machine precision.

Y depends on the geometry only (not on masses), so which columns are base, and K_b, are
the same for every load case. Base columns are listed in pi's order (link 1 first,
friction last).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import scipy.linalg

from .description import RobotDescription, load_description
from .dynamics import (N_INERTIAL, N_JOINTS, N_PARAMS, PARAM_NAMES, Dynamics, DynamicsError,
                       as_samples, as_vector, build_model, physical_params)


def _classic_order() -> list[int]:
    """Preference for base columns: friction, then per link Izz, Ixx, Ixy, Ixz, Iyz, mx, my,
    and last Iyy, mz, m of every link. Greedy selection in this order gives the classic
    grouping (Khalil & Gautier): Iyy_j, mz_j, m_j fold into the kept parameters, e.g.
    Izz1 + Iyy2 + Iyy3 + ..., Ixx3 - Iyy3, mx2 + a2 m3."""
    idx = {n: i for i, n in enumerate(PARAM_NAMES)}
    first = [f"{p}{j}" for j in range(1, N_JOINTS + 1)
             for p in ("Izz", "Ixx", "Ixy", "Ixz", "Iyz", "mx", "my")]
    last = [f"{p}{j}" for j in range(1, N_JOINTS + 1) for p in ("Iyy", "mz", "m")]
    return list(range(N_INERTIAL, N_PARAMS)) + [idx[n] for n in first + last]


#: column preference of BaseRegressor(prefer="classic"), indices into PARAM_NAMES
CLASSIC_ORDER = _classic_order()


def sample_states(n: int, seed: int = 0, qd_scale: float = 2.0, qdd_scale: float = 5.0):
    """n random (q, qd, qdd) triples, each (n, 3): q uniform on [-pi, pi), qd and qdd normal."""
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (n, N_JOINTS)), qd_scale * rng.standard_normal((n, N_JOINTS)),
            qdd_scale * rng.standard_normal((n, N_JOINTS)))


class BaseRegressor:
    """R(q, qd, qdd) (3, m) and the map K_b (m, 36) from physical to base parameters.

    ``m`` counts the base parameters including the 6 friction ones. ``rtol`` is the rank
    threshold relative to the largest |R_ii| of the pivoted QR; ``coef_tol`` drops
    coefficients of K_b smaller than that (they are round-off: the exact ones are
    products of DH lengths).
    """

    def __init__(self, desc: RobotDescription | None = None, load: str | None = None,
                 n_samples: int = 2000, seed: int = 0, rtol: float = 1e-9, coef_tol: float = 1e-9,
                 prefer: str = "classic"):
        if n_samples < 20:
            raise DynamicsError(f"BaseRegressor: n_samples must be >= 20, got {n_samples}")
        self.desc = desc if desc is not None else load_description()
        self.load = load or self.desc.load
        self.model = build_model(self.desc, self.load)  # Y needs the geometry only
        self.data = self.model.createData()
        W = self.full_stack(*sample_states(n_samples, seed)).reshape(-1, N_PARAMS)
        _, r, piv = scipy.linalg.qr(W, mode="economic", pivoting=True)
        diag = np.abs(np.diag(r))
        m = int(np.sum(diag > rtol * diag[0]))
        #: |R_ii| / |R_00| of the pivoted QR, in pivot order (documents the rank decision)
        self.r_diag = diag / diag[0]
        #: ratio of the smallest kept to the largest dropped |R_ii| (inf: nothing dropped)
        self.rank_gap = float(diag[m - 1] / diag[m]) if m < N_PARAMS and diag[m] > 0 else np.inf
        if prefer == "classic":
            base = self._preferred_base(W, rtol * diag[0])
            if len(base) != m:  # cannot happen for a sane tolerance; fail loudly, not silently
                raise DynamicsError(f"BaseRegressor: preferred-order selection found {len(base)} "
                                    f"base columns, pivoted QR rank is {m}; adjust rtol={rtol}")
        elif prefer == "pivot":
            base = np.sort(piv[:m])
        else:
            raise DynamicsError(f"BaseRegressor: prefer must be 'classic' or 'pivot', got {prefer!r}")
        dep = np.setdiff1d(np.arange(N_PARAMS), base)
        beta = np.linalg.lstsq(W[:, base], W[:, dep], rcond=None)[0]  # W_dep = W_base beta
        beta[np.abs(beta) < coef_tol] = 0.0
        resid = np.max(np.abs(W[:, dep] - W[:, base] @ beta), initial=0.0)
        #: max |W_dep - W_base beta| relative to max |W| (round-off; checks coef_tol too)
        self.residual = float(resid / np.max(np.abs(W)))
        if self.residual > 1e-8:
            raise DynamicsError(f"BaseRegressor: dependent columns are not reproduced "
                                f"(relative residual {self.residual:.1e}); check rtol/coef_tol")
        K_b = np.zeros((m, N_PARAMS))
        K_b[:, base] = np.eye(m)
        K_b[:, dep] = beta
        self.m = m
        #: indices into pi (and into the columns of Y) of the base columns, ascending
        self.columns = base
        #: (m, 36): p = K_b pi
        self.K_b = K_b
        #: indices into pi of the columns that are combinations of base ones (or zero)
        self.dependent = dep
        self._inertial_cols = self.columns[self.columns < N_INERTIAL]
        self._n_inertial = len(self._inertial_cols)
        if self.m - self._n_inertial != 2 * N_JOINTS:
            raise DynamicsError("BaseRegressor: friction columns are not all independent; "
                                "the sample set does not excite the model")
        rows = np.arange(N_JOINTS)  # flat positions of diag(sign qd), diag(qd) in R (3, m)
        self._fc_flat = rows * self.m + self._n_inertial + rows
        self._b_flat = self._fc_flat + N_JOINTS
        self.names = tuple(self._name(k) for k in range(m))

    @staticmethod
    def _preferred_base(W: np.ndarray, tol: float) -> np.ndarray:
        """Base columns chosen greedily in CLASSIC_ORDER (QR without pivoting of the
        reordered W: a column is kept if its |R_kk| exceeds tol), ascending."""
        r = scipy.linalg.qr(W[:, CLASSIC_ORDER], mode="r")[0]
        keep = np.abs(np.diag(r)) > tol
        return np.sort(np.asarray(CLASSIC_ORDER)[keep])

    # ---- regressors --------------------------------------------------------------------
    def Y(self, q, qd, qdd) -> np.ndarray:
        """Full regressor (3, 36): tau = Y pi (RNEA + friction)."""
        try:
            y = pin.computeJointTorqueRegressor(self.model, self.data, q, qd, qdd)
        except Exception:
            q, qd, qdd = (as_vector(k, v, where="BaseRegressor.Y: ")
                          for k, v in (("q", q), ("qd", qd), ("qdd", qdd)))
            y = pin.computeJointTorqueRegressor(self.model, self.data, q, qd, qdd)
        qd = np.asarray(qd, dtype=float)
        return np.hstack([y, np.diag(np.sign(qd)), np.diag(qd)])

    def R(self, q, qd, qdd) -> np.ndarray:
        """Base regressor (3, m): tau = R p."""
        try:
            y = pin.computeJointTorqueRegressor(self.model, self.data, q, qd, qdd)
        except Exception:
            q, qd, qdd = (as_vector(k, v, where="BaseRegressor.R: ")
                          for k, v in (("q", q), ("qd", qd), ("qdd", qdd)))
            y = pin.computeJointTorqueRegressor(self.model, self.data, q, qd, qdd)
        out = np.zeros(N_JOINTS * self.m)
        out.reshape(N_JOINTS, self.m)[:, :self._n_inertial] = y.take(self._inertial_cols, axis=1)
        out[self._fc_flat] = np.sign(qd)
        out[self._b_flat] = qd
        return out.reshape(N_JOINTS, self.m)

    def full_stack(self, Q, QD, QDD) -> np.ndarray:
        """(N, 3, 36) full regressors of N samples."""
        Q, QD, QDD = self._samples("full_stack", Q, QD, QDD)
        return np.array([self.Y(*s) for s in zip(Q, QD, QDD)]).reshape(-1, N_JOINTS, N_PARAMS)

    def R_stack(self, Q, QD, QDD, flat: bool = False) -> np.ndarray:
        """(N, 3, m) base regressors of N samples; ``flat``: (3N, m), rows sample-major
        (row 3k + i is joint i of sample k), the stacked matrix of identification."""
        Q, QD, QDD = self._samples("R_stack", Q, QD, QDD)
        out = np.array([self.R(*s) for s in zip(Q, QD, QDD)]).reshape(-1, N_JOINTS, self.m)
        return out.reshape(-1, self.m) if flat else out

    def torque(self, q, qd, qdd, p) -> np.ndarray:
        """R(q, qd, qdd) p: the model torque for base parameters p (e.g. identified ones)."""
        return self.R(q, qd, qdd) @ p

    # ---- parameters --------------------------------------------------------------------
    def base_params(self, source=None, load: str | None = None) -> np.ndarray:
        """p (m,) = K_b pi. ``source``: a physical pi (36,), a Dynamics (its model and
        friction), or a RobotDescription (None: this regressor's) with ``load``."""
        if isinstance(source, Dynamics):
            pi = source.physical_params()
        elif source is None or isinstance(source, RobotDescription):
            desc = source if source is not None else self.desc
            pi = physical_params(desc, load or (self.load if source is None else desc.load))
        else:
            pi = as_vector("pi", source, N_PARAMS, where="BaseRegressor.base_params: ")
        return self.K_b @ pi

    def combination(self, k: int) -> list[tuple[float, str]]:
        """Base parameter k as [(coefficient, physical name), ...], leading term first."""
        row = self.K_b[k]
        lead = int(self.columns[k])
        terms = [(1.0, PARAM_NAMES[lead])]
        terms += [(float(row[j]), PARAM_NAMES[j]) for j in np.flatnonzero(row) if j != lead]
        return terms

    def _name(self, k: int) -> str:
        out = ""
        for coef, name in self.combination(k):
            if not out:
                out = name
                continue
            mag = "" if abs(abs(coef) - 1.0) < 1e-12 else f"{abs(coef):.6g} "
            out += f" {'-' if coef < 0 else '+'} {mag}{name}"
        return out

    @staticmethod
    def _samples(name, Q, QD, QDD):
        q = as_samples("Q", Q, where=f"BaseRegressor.{name}: ")
        n = q.shape[0]
        return (q, as_samples("QD", QD, n, where=f"BaseRegressor.{name}: "),
                as_samples("QDD", QDD, n, where=f"BaseRegressor.{name}: "))
