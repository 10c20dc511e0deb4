"""Rigid-body dynamics of the RRR arm on pinocchio, plus the friction model (docs/method.md §4.1).

    D(q) qdd + C(q, qd) qd + g(q) + tau_f(qd) = tau,    tau_f = f_c sign(qd) + b qd

The pinocchio model is built from the generated URDF (``description.urdf``), so geometry
and inertials come from robot.yaml only. Nothing here hand-writes rigid-body dynamics:
D is CRBA, C is pinocchio's Coriolis matrix (the one with D' - 2C skew-symmetric), g is
the generalised gravity, inverse dynamics is RNEA and forward dynamics is ABA.

One ``Dynamics`` holds one ``pin.Data``: an instance is not thread-safe, use one per
thread. Per-sample methods take and return (3,) arrays and keep the numpy glue thin (they
run in the 1 kHz loop); the ``*_batch`` methods take (N, 3) arrays and validate them.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from .description import RobotDescription, load_description, urdf

N_JOINTS = 3
#: pinocchio's order of a body's 10 inertial parameters (``Inertia.toDynamicParameters``):
#: mass, first moments m*c, and the inertia tensor about the body (joint) frame origin,
#: I = I_c + m S(c)^T S(c), in the order xx, xy, yy, xz, yz, zz.
INERTIAL_PARAM_ORDER = ("m", "mx", "my", "mz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
#: names of the 36 physical parameters pi: 10 per body (body i = link i, 1-based), then
#: Coulomb fc1..fc3 and viscous b1..b3 friction.
PARAM_NAMES = tuple(f"{p}{i}" for i in range(1, N_JOINTS + 1) for p in INERTIAL_PARAM_ORDER) + \
    tuple(f"fc{i}" for i in range(1, N_JOINTS + 1)) + tuple(f"b{i}" for i in range(1, N_JOINTS + 1))
N_INERTIAL = 10 * N_JOINTS
N_PARAMS = N_INERTIAL + 2 * N_JOINTS


_LOWER = np.tril_indices(N_JOINTS, -1)
_UPPER = (_LOWER[1], _LOWER[0])


class DynamicsError(ValueError):
    """Bad input to the dynamics: the message names the argument, and the sample or joint."""


def as_vector(name: str, v, n: int = N_JOINTS, where: str = "") -> np.ndarray:
    """``v`` as a finite float (n,) array, else a DynamicsError naming ``name``."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise DynamicsError(f"{where}{name} must be {n} numbers, got {v!r}") from None
    if a.shape != (n,):
        raise DynamicsError(f"{where}{name} must have shape ({n},), got {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise DynamicsError(f"{where}{name}[{bad[0]}] (joint {bad[0] + 1}) is not finite: {a[bad[0]]}")
    return a


def as_samples(name: str, v, n: int | None = None, where: str = "") -> np.ndarray:
    """``v`` as a finite float (N, 3) array (a single (3,) sample becomes (1, 3))."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise DynamicsError(f"{where}{name} must be an (N, 3) array of numbers") from None
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != N_JOINTS:
        raise DynamicsError(f"{where}{name} must have shape (N, {N_JOINTS}), got {np.shape(v)}")
    if n is not None and a.shape[0] != n:
        raise DynamicsError(f"{where}{name} has {a.shape[0]} samples, expected {n}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        k, j = bad[0]
        raise DynamicsError(f"{where}{name}: sample {k}, joint {j + 1} is not finite: {a[k, j]}")
    return a


def inertial_params(mass: float, com, inertia_com) -> np.ndarray:
    """The 10 parameters of one body in pinocchio's order (INERTIAL_PARAM_ORDER) from its
    mass, com and inertia about the com, all in the body frame."""
    c = np.asarray(com, dtype=float)
    i_o = np.asarray(inertia_com, dtype=float) + mass * (c @ c * np.eye(3) - np.outer(c, c))
    return np.array([mass, *(mass * c), i_o[0, 0], i_o[0, 1], i_o[1, 1], i_o[0, 2], i_o[1, 2], i_o[2, 2]])


def physical_params(desc: RobotDescription | None = None, load: str | None = None,
                    f_c=None, b=None) -> np.ndarray:
    """The 36 physical parameters pi (PARAM_NAMES) of a load case, straight from the
    description (not from pinocchio, so tests can cross-check the URDF). Friction from
    the description unless overridden."""
    desc = desc if desc is not None else load_description()
    load = load or desc.load
    pi = [inertial_params(*desc.link_inertial(i, load)) for i in range(N_JOINTS)]
    f_c = desc.f_c if f_c is None else as_vector("f_c", f_c)
    b = desc.b if b is None else as_vector("b", b)
    return np.concatenate(pi + [f_c, b])


def build_model(desc: RobotDescription | None = None, load: str | None = None) -> pin.Model:
    """pinocchio model of the arm for a load case (fixed base, gravity -9.81 z)."""
    desc = desc if desc is not None else load_description()
    model = pin.buildModelFromXML(urdf(desc, load or desc.load))
    if model.nq != N_JOINTS or model.nv != N_JOINTS:
        raise DynamicsError(f"URDF of {desc.source or 'description'} gave nq={model.nq}, "
                            f"nv={model.nv}; expected {N_JOINTS}")
    return model


class Dynamics:
    """Model of docs/method.md §4.1 for one load case: pinocchio rigid body + Coulomb/viscous friction.

    ``f_c``/``b`` override the description's friction (e.g. identified values); change them
    later with ``set_friction``.
    """

    def __init__(self, desc: RobotDescription | None = None, load: str | None = None,
                 f_c=None, b=None):
        desc = desc if desc is not None else load_description()
        self.load = load or desc.load
        self.desc = desc.with_load(self.load)
        self.model = build_model(self.desc, self.load)
        self.data = self.model.createData()
        self.tau_max = np.array(self.desc.tau_max, dtype=float)
        self.f_c = np.array(self.desc.f_c, dtype=float)
        self.b = np.array(self.desc.b, dtype=float)
        self.set_friction(f_c, b)

    # ---- parameters --------------------------------------------------------------------
    def set_friction(self, f_c=None, b=None) -> None:
        """Override Coulomb ``f_c`` and/or viscous ``b`` (N·m, N·m·s/rad, per joint)."""
        if f_c is not None:
            self.f_c = as_vector("f_c", f_c, where="Dynamics.set_friction: ")
        if b is not None:
            self.b = as_vector("b", b, where="Dynamics.set_friction: ")

    def physical_params(self) -> np.ndarray:
        """pi (36,) of this model as pinocchio sees it (model.inertias) + current friction."""
        pi = [self.model.inertias[i].toDynamicParameters() for i in range(1, N_JOINTS + 1)]
        return np.concatenate(pi + [self.f_c, self.b])

    # ---- per sample (thin glue; bad shapes surface as DynamicsError) -------------------
    @staticmethod
    def _args(name, **vecs):
        """Called only after pinocchio rejected the arguments: validated (3,) arrays, or a
        DynamicsError naming the bad one."""
        return [as_vector(k, v, where=f"Dynamics.{name}: ") for k, v in vecs.items()]

    def D(self, q) -> np.ndarray:
        """Inertia matrix (3, 3), CRBA; the lower triangle is copied from the upper one (the
        part CRBA computes), so D is exactly symmetric."""
        try:
            m = pin.crba(self.model, self.data, q)
        except Exception:
            m = pin.crba(self.model, self.data, *self._args("D", q=q))
        m[_LOWER] = m[_UPPER]
        return m

    def C(self, q, qd) -> np.ndarray:
        """Coriolis/centripetal matrix (3, 3), pinocchio's: D'(q, qd) - 2 C is skew-symmetric."""
        try:
            return pin.computeCoriolisMatrix(self.model, self.data, q, qd).copy()
        except Exception:
            return pin.computeCoriolisMatrix(self.model, self.data, *self._args("C", q=q, qd=qd)).copy()

    def c(self, q, qd) -> np.ndarray:
        """Coriolis/centripetal torque C(q, qd) qd, as nonLinearEffects - g."""
        try:
            nle = pin.nonLinearEffects(self.model, self.data, q, qd)
        except Exception:
            q, qd = self._args("c", q=q, qd=qd)
            nle = pin.nonLinearEffects(self.model, self.data, q, qd)
        return nle - pin.computeGeneralizedGravity(self.model, self.data, q)

    def g(self, q) -> np.ndarray:
        """Gravity torque g(q) (3,)."""
        try:
            return pin.computeGeneralizedGravity(self.model, self.data, q).copy()
        except Exception:
            return pin.computeGeneralizedGravity(self.model, self.data, *self._args("g", q=q)).copy()

    def tau_f(self, qd) -> np.ndarray:
        """Friction torque f_c sign(qd) + b qd (sign(0) = 0)."""
        qd = np.asarray(qd, dtype=float)
        return self.f_c * np.sign(qd) + self.b * qd

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """tau = RNEA(q, qd, qdd) + tau_f(qd)."""
        try:
            tau = pin.rnea(self.model, self.data, q, qd, qdd)
        except Exception:
            q, qd, qdd = self._args("inverse_dynamics", q=q, qd=qd, qdd=qdd)
            tau = pin.rnea(self.model, self.data, q, qd, qdd)
        return tau + self.tau_f(qd)

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """qdd = ABA(q, qd, tau - tau_f(qd))."""
        try:
            return pin.aba(self.model, self.data, q, qd, tau - self.tau_f(qd))
        except Exception:
            q, qd, tau = self._args("forward_dynamics", q=q, qd=qd, tau=tau)
            return pin.aba(self.model, self.data, q, qd, tau - self.tau_f(qd))

    def computed_torque(self, q, qd, v) -> np.ndarray:
        """D(q) v + c(q, qd) + g(q) + tau_f(qd), evaluated as RNEA(q, qd, v) + tau_f(qd)
        (docs/method.md §5.1 with v = qdd_r + w + u_ilc): one O(n) pass, no matrices."""
        return self.inverse_dynamics(q, qd, v)

    # ---- vectorised over (N, 3) samples ------------------------------------------------
    def _batch(self, fn, name, **arrays):
        arrs = []
        n = None
        for k, v in arrays.items():
            arrs.append(as_samples(k, v, n, where=f"Dynamics.{name}: "))
            n = arrs[0].shape[0]
        return [fn(*row) for row in zip(*arrs)], arrs

    def D_batch(self, Q) -> np.ndarray:
        """(N, 3, 3) inertia matrices."""
        out, _ = self._batch(self.D, "D_batch", Q=Q)
        return np.array(out).reshape(-1, N_JOINTS, N_JOINTS)

    def C_batch(self, Q, QD) -> np.ndarray:
        """(N, 3, 3) Coriolis matrices."""
        out, _ = self._batch(self.C, "C_batch", Q=Q, QD=QD)
        return np.array(out).reshape(-1, N_JOINTS, N_JOINTS)

    def c_batch(self, Q, QD) -> np.ndarray:
        """(N, 3) Coriolis/centripetal torques."""
        out, _ = self._batch(self.c, "c_batch", Q=Q, QD=QD)
        return np.array(out).reshape(-1, N_JOINTS)

    def g_batch(self, Q) -> np.ndarray:
        """(N, 3) gravity torques."""
        out, _ = self._batch(self.g, "g_batch", Q=Q)
        return np.array(out).reshape(-1, N_JOINTS)

    def tau_f_batch(self, QD) -> np.ndarray:
        """(N, 3) friction torques."""
        return self.tau_f(as_samples("QD", QD, where="Dynamics.tau_f_batch: "))

    def inverse_dynamics_batch(self, Q, QD, QDD) -> np.ndarray:
        """(N, 3) joint torques for (N, 3) q, qd, qdd."""
        m, d = self.model, self.data
        out, (_, qd, _) = self._batch(lambda q, v, a: pin.rnea(m, d, q, v, a),
                                      "inverse_dynamics_batch", Q=Q, QD=QD, QDD=QDD)
        return np.array(out).reshape(-1, N_JOINTS) + self.tau_f(qd)

    def forward_dynamics_batch(self, Q, QD, TAU) -> np.ndarray:
        """(N, 3) joint accelerations for (N, 3) q, qd, tau."""
        out, _ = self._batch(self.forward_dynamics, "forward_dynamics_batch", Q=Q, QD=QD, TAU=TAU)
        return np.array(out).reshape(-1, N_JOINTS)

    def computed_torque_batch(self, Q, QD, V) -> np.ndarray:
        """(N, 3) computed torques RNEA(q, qd, v) + tau_f(qd)."""
        return self.inverse_dynamics_batch(Q, QD, V)
