"""Closed-form kinematics of the RRR arm (docs/method.md §2.3-§2.4): FK, IK, J, dJ/dt, tip -> joint.

ROS-free and pinocchio-free. Geometry comes from the robot description (robot.yaml via
``load_description()``); the module-level functions use the packaged description, loaded
once, and ``Kinematics(desc)`` serves any other one.

Conventions (docs/development.md): ``q``, ``qd``, ``qdd`` joint angle/speed/acceleration,
``p``, ``pd``, ``pdd`` tip position/speed/acceleration in the base frame; per sample (3,)
or (9,) = [p, pd, pdd] / [q, qd, qdd], trajectories (N, 3) / (N, 9).

Branches of the inverse (docs/method.md §2.4): ``elbow="down"`` takes sin q3 = +sqrt(1 - K²)
(q3 in [0, π]), ``"up"`` the negative root; ``waist="front"`` takes
rho = +sqrt(x² + y² - o²), ``"back"`` the negative root (q1 about π further round).

Continuity: the joints have unlimited range, so q1 (and q2, which can pass ±π on a
continuous path) are unwrapped along the samples of a trajectory: each sample differs from
the previous one by less than π. ``q1_ref`` picks the 2π multiple of q1 nearest to a
reference (a scalar: the start of the trajectory / the previous q1; an (N,) array: per
sample). Without it, the first sample's q1 and q2 lie in (-π, π].

Margins: ``tip_to_joint`` and ``IKSolver`` need J⁻¹, so they reject samples with
|sin q3| < ``Margins.min_sin_q3`` or |rho| < ``Margins.min_rho``, and samples within
``Margins.reach`` metres of the reach spheres (|(rho, z - d1)| = a2 + a3 and |a2 - a3|).
``inverse`` needs only a real solution: by default it rejects only unreachable positions
(``NO_MARGINS``); pass ``margins=Margins()`` to apply the same checks. Whole trajectories
are validated before anything is returned; the error names the first bad sample.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .description import DescriptionError, RobotDescription, load_description
from .errors import (AXIS_SINGULAR, BEYOND_REACH, ELBOW_SINGULAR, INSIDE_CYLINDER, INSIDE_REACH,
                     InputError, KinematicsError, NonFiniteError, SingularityError,
                     UnreachableError)

__all__ = ["Margins", "NO_MARGINS", "Kinematics", "IKSolver", "default_kinematics", "forward",
           "inverse", "jacobian", "jacobian_dot", "tip_to_joint", "ELBOWS", "WAISTS"]

TWO_PI = 2.0 * math.pi
ELBOWS = ("down", "up")      # sin q3 >= 0 / <= 0
WAISTS = ("front", "back")   # rho >= 0 / <= 0
_K_TOL = 1e-12               # |cos q3| may exceed the bound by rounding (e.g. stretched arm)


@dataclass(frozen=True)
class Margins:
    """Distances from the singularities and the workspace boundary that a sample must keep.

    min_sin_q3: minimum |sin q3| (elbow stretched or folded, docs/method.md §2.4), dimensionless.
    min_rho: minimum |rho| [m], rho = in-plane horizontal reach (tip near the joint-1 axis).
    reach: minimum distance [m] of |(rho, z - d1)| inside the outer reach sphere a2 + a3 and
        outside the inner one |a2 - a3|. Off by default: the reach spheres are exactly the
        elbow singularity, which min_sin_q3 already guards (|sin q3| >= 0.05 keeps the tip
        0.17 mm inside the outer sphere and 0.48 mm outside the inner one); any reach margin
        of a millimetre or more is the stricter of the two. Use it to state the margin in
        metres instead.
    """

    min_sin_q3: float = 0.05
    min_rho: float = 0.02
    reach: float = 0.0

    def __post_init__(self):
        for name in ("min_sin_q3", "min_rho", "reach"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise InputError(f"Margins.{name} must be a number, got {v!r}")
            if not math.isfinite(v) or v < 0:
                raise InputError(f"Margins.{name} must be finite and >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.min_sin_q3 >= 1.0:
            raise InputError(f"Margins.min_sin_q3 must be < 1, got {self.min_sin_q3!r}")


NO_MARGINS = Margins(0.0, 0.0, 0.0)


def _branch(elbow, waist) -> tuple[float, float]:
    if elbow not in ELBOWS:
        raise InputError(f"elbow must be one of {ELBOWS}, got {elbow!r}")
    if waist not in WAISTS:
        raise InputError(f"waist must be one of {WAISTS}, got {waist!r}")
    return (1.0 if elbow == "down" else -1.0), (1.0 if waist == "front" else -1.0)


def _margins(margins, default: Margins) -> Margins:
    if margins is None:
        return default
    if isinstance(margins, Margins):
        return margins
    if isinstance(margins, dict):
        try:
            return Margins(**margins)
        except TypeError as exc:
            raise InputError(f"margins: {exc}") from None
    raise InputError(f"margins must be a Margins (or a dict of its fields), got {margins!r}")


def _array(v, name: str, width: int) -> tuple[np.ndarray, bool]:
    """v as a float (N, width) array and whether it was a single (width,) sample."""
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be an array of numbers, got {type(v).__name__}") from None
    if a.ndim == 1 and a.shape[0] == width:
        return a.reshape(1, width), True
    if a.ndim == 2 and a.shape[1] == width:
        return a, False
    raise InputError(f"{name} must have shape ({width},) or (N, {width}), got {a.shape}")


def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(c):.6g}" for c in v) + ")"


class Kinematics:
    """Closed-form kinematics for one robot description (docs/method.md §2.2 DH structure)."""

    def __init__(self, desc: RobotDescription | None = None):
        desc = load_description() if desc is None else desc
        alpha, a, d = (np.asarray(desc.alpha, float), np.asarray(desc.a, float),
                       np.asarray(desc.d, float))
        if (abs(alpha[0] - math.pi / 2) > 1e-12 or abs(alpha[1]) > 1e-12 or abs(alpha[2]) > 1e-12
                or abs(a[0]) > 1e-12):
            raise DescriptionError(
                f"{desc.source or 'robot description'}: the closed-form kinematics needs "
                f"dh.alpha = [pi/2, 0, 0] and dh.a[0] = 0 (docs/method.md §2.2), got alpha={alpha.tolist()}, "
                f"a={a.tolist()}")
        if not (a[1] > 0 and a[2] > 0):
            raise DescriptionError(f"{desc.source or 'robot description'}: dh.a[1] and dh.a[2] "
                                   f"must be > 0, got {a.tolist()}")
        self.desc = desc
        self.d1 = float(d[0])
        self.a2 = float(a[1])
        self.a3 = float(a[2])
        self.o = float(d[1] + d[2])
        self.o2 = self.o * self.o
        self.sumsq = self.a2 * self.a2 + self.a3 * self.a3
        self.two_a2a3 = 2.0 * self.a2 * self.a3
        self.a2a3 = self.a2 * self.a3

    def __repr__(self) -> str:
        return (f"Kinematics(d1={self.d1}, a2={self.a2}, a3={self.a3}, o={self.o}, "
                f"source={self.desc.source!r})")

    # ------------------------------------------------------------------ forward, Jacobians
    def _trig(self, q):
        q1, q2, q3 = q[:, 0], q[:, 1], q[:, 2]
        c1, s1 = np.cos(q1), np.sin(q1)
        c2, s2 = np.cos(q2), np.sin(q2)
        q23 = q2 + q3
        u = self.a3 * np.cos(q23)   # a3 cos(q2 + q3)
        w3 = self.a3 * np.sin(q23)  # a3 sin(q2 + q3)
        rho = self.a2 * c2 + u
        h = self.a2 * s2 + w3       # z - d1
        return c1, s1, rho, h, u, w3

    def forward(self, q) -> np.ndarray:
        """Tip position(s) p (3,) / (N, 3) of joint angles q (3,) / (N, 3) (docs/method.md §2.3)."""
        q, single = _array(q, "q", 3)
        c1, s1, rho, h, _, _ = self._trig(q)
        p = np.empty_like(q)
        p[:, 0] = c1 * rho + self.o * s1
        p[:, 1] = s1 * rho - self.o * c1
        p[:, 2] = h + self.d1
        return p[0] if single else p

    def jacobian(self, q) -> np.ndarray:
        """J = dp/dq, (3, 3) / (N, 3, 3)."""
        q, single = _array(q, "q", 3)
        c1, s1, rho, h, u, w3 = self._trig(q)
        J = np.zeros((q.shape[0], 3, 3))
        J[:, 0, 0] = -(s1 * rho - self.o * c1)   # -y
        J[:, 1, 0] = c1 * rho + self.o * s1      # x
        J[:, 0, 1] = -c1 * h
        J[:, 1, 1] = -s1 * h
        J[:, 2, 1] = rho
        J[:, 0, 2] = -c1 * w3
        J[:, 1, 2] = -s1 * w3
        J[:, 2, 2] = u
        return J[0] if single else J

    def jacobian_dot(self, q, qd) -> np.ndarray:
        """dJ/dt along a motion with joint speeds qd, (3, 3) / (N, 3, 3)."""
        q, single = _array(q, "q", 3)
        qd, single_d = _array(qd, "qd", 3)
        if qd.shape != q.shape:
            raise InputError(f"q and qd must have the same shape, got {q.shape} and {qd.shape}")
        c1, s1, rho, h, u, w3 = self._trig(q)
        qd1, qd2, qd3 = qd[:, 0], qd[:, 1], qd[:, 2]
        qd23 = qd2 + qd3
        x = c1 * rho + self.o * s1
        y = s1 * rho - self.o * c1
        xd = -y * qd1 - c1 * h * qd2 - c1 * w3 * qd3
        yd = x * qd1 - s1 * h * qd2 - s1 * w3 * qd3
        hd = rho * qd2 + u * qd3          # d/dt (z - d1)
        rhod = -h * qd2 - w3 * qd3        # d/dt rho
        Jd = np.zeros((q.shape[0], 3, 3))
        Jd[:, 0, 0] = -yd
        Jd[:, 1, 0] = xd
        Jd[:, 0, 1] = s1 * qd1 * h - c1 * hd
        Jd[:, 1, 1] = -c1 * qd1 * h - s1 * hd
        Jd[:, 2, 1] = rhod
        Jd[:, 0, 2] = s1 * qd1 * w3 - c1 * u * qd23
        Jd[:, 1, 2] = -c1 * qd1 * w3 - s1 * u * qd23
        Jd[:, 2, 2] = -w3 * qd23
        return Jd[0] if single else Jd

    # ------------------------------------------------------------------ validation
    def _k_bounds(self, m: Margins) -> tuple[float, float]:
        """Bounds of K = cos q3 equivalent to the reach margin (K grows with |(rho, z-d1)|)."""
        if m.reach == 0.0:
            return -1.0, 1.0
        r_out = self.a2 + self.a3 - m.reach
        r_in = abs(self.a2 - self.a3) + m.reach
        k_max = (r_out * r_out - self.sumsq) / self.two_a2a3 if r_out > 0 else -math.inf
        return (r_in * r_in - self.sumsq) / self.two_a2a3, min(k_max, 1.0)

    def sample_error(self, x, sample: int | None, margins: Margins) -> KinematicsError | None:
        """The error for one sample x = p (3 values) or [p, pd, pdd] (9 values), or None.

        The one place that words the errors; the vectorised checks only find the index.
        Priority: non-finite, inside the cylinder, out of reach, elbow, axis singularity.
        """
        x = [float(v) for v in x]
        p = x[:3]
        if not all(math.isfinite(v) for v in x):
            bad = [f"{name} = {_fmt(x[i:i + 3])}" for name, i in (("p", 0), ("pd", 3), ("pdd", 6))
                   if i < len(x) and not all(math.isfinite(v) for v in x[i:i + 3])]
            return NonFiniteError.at("has non-finite " + ", ".join(bad), sample=sample, position=p)
        px, py, pz = p
        r2 = px * px + py * py
        rho2 = r2 - self.o2
        if rho2 < 0.0:
            return UnreachableError.at(
                f"is inside the r_min={self.o:.4g} m cylinder (x²+y²={r2:.4g} < o²={self.o2:.4g})",
                sample=sample, position=p, condition=INSIDE_CYLINDER)
        h = pz - self.d1
        K = (rho2 + h * h - self.sumsq) / self.two_a2a3
        k_min, k_max = self._k_bounds(margins)
        r = math.sqrt(rho2 + h * h)
        if K > k_max + _K_TOL:
            return UnreachableError.at(
                f"is beyond reach: |(ρ, z−d1)| = {r:.4g} m > a2+a3−reach margin = "
                f"{self.a2 + self.a3 - margins.reach:.4g} m (cos q3 = {K:.4g})",
                sample=sample, position=p, condition=BEYOND_REACH)
        if K < k_min - _K_TOL:
            return UnreachableError.at(
                f"is inside the inner reach sphere: |(ρ, z−d1)| = {r:.4g} m < |a2−a3|+reach margin "
                f"= {abs(self.a2 - self.a3) + margins.reach:.4g} m (cos q3 = {K:.4g})",
                sample=sample, position=p, condition=INSIDE_REACH)
        Kc = min(max(K, -1.0), 1.0)
        s3 = math.sqrt(1.0 - Kc * Kc)
        if s3 < margins.min_sin_q3:
            return SingularityError.at(
                f"is near the elbow singularity (arm stretched or folded): |sin q3| = {s3:.4g} < "
                f"margin {margins.min_sin_q3:.4g}", sample=sample, position=p,
                condition=ELBOW_SINGULAR)
        rho = math.sqrt(rho2)
        if rho < margins.min_rho:
            return SingularityError.at(
                f"is near the joint-1 axis singularity: |ρ| = sqrt(x²+y²−o²) = {rho:.4g} m < "
                f"margin {margins.min_rho:.4g} m", sample=sample, position=p,
                condition=AXIS_SINGULAR)
        return None

    def _raise_first(self, X: np.ndarray, bad: np.ndarray, margins: Margins, single: bool,
                     offset: int = 0):
        k = int(np.argmax(bad))
        sample = None if single else offset + k
        err = self.sample_error(X[k], sample, margins)
        if err is None:  # cannot happen: both checks use the same formulas
            err = KinematicsError.at("failed the vectorised validity check", sample=sample,
                                     position=X[k, :3])
        raise err

    # ------------------------------------------------------------------ inverse
    def _ik(self, X: np.ndarray, C: np.ndarray, out: np.ndarray, offset: int, single: bool,
            sgn: tuple[float, float], ref, turns1: "_Turns", turns2: "_Turns", margins: Margins):
        """Validated closed-form IK of one block of positions X[:, :3] (samples offset...).

        C is X transposed and contiguous (column operations on (N, 9) rows are ~10x slower);
        q goes to out[:3]. Returns the intermediates the speed/acceleration maps reuse."""
        esgn, wsgn = sgn
        x, y, z = C[0], C[1], C[2]
        r2 = x * x + y * y
        rho2 = r2 - self.o2
        h = z - self.d1
        rr = rho2 + h * h
        K = (rr - self.sumsq) / self.two_a2a3
        Kc = np.clip(K, -1.0, 1.0)
        s3a = np.sqrt(1.0 - Kc * Kc)
        rhoa = np.sqrt(np.maximum(rho2, 0.0))
        # validation: one mask over all samples (NaN compares False, so check finiteness)
        k_min, k_max = self._k_bounds(margins)
        bad = rho2 < 0.0
        bad |= K > k_max + _K_TOL
        bad |= K < k_min - _K_TOL
        if margins.min_sin_q3 > 0.0:
            bad |= s3a < margins.min_sin_q3
        if margins.min_rho > 0.0:
            bad |= rhoa < margins.min_rho
        total = C.sum(axis=0)  # NaN/Inf propagate; an overflowing finite sum only costs the
        if not np.isfinite(total).all():  # exact per-element check
            bad |= ~np.isfinite(X).all(axis=1)
        if bad.any():
            self._raise_first(X, bad, margins, single, offset)

        rho = rhoa if wsgn > 0 else -rhoa
        s3 = s3a if esgn > 0 else -s3a
        A = self.a2 + self.a3 * Kc
        B = self.a3 * s3
        out[2] = np.arctan2(s3, Kc)
        q2 = np.arctan2(A * h - B * rho, A * rho + B * h)
        q1 = np.arctan2(y * rho + x * self.o, x * rho - y * self.o)
        out[0] = turns1.apply(q1, ref)
        out[1] = turns2.apply(q2)
        return x, y, r2, rho, h, rr, Kc, s3, A, B

    @staticmethod
    def _q1_ref(q1_ref, n: int, single: bool):
        if q1_ref is None:
            return None
        try:
            ref = np.asarray(q1_ref, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"q1_ref must be a number or an array of numbers, got {q1_ref!r}") from None
        if ref.ndim == 0 or (single and ref.shape == (1,)):
            ref = float(ref.reshape(()))
            if not math.isfinite(ref):
                raise InputError(f"q1_ref must be finite, got {ref!r}")
            return ref
        if ref.shape != (n,) or single:
            raise InputError(f"q1_ref must be a scalar or have shape ({n},) (one per sample), "
                             f"got shape {ref.shape}")
        if not np.isfinite(ref).all():
            raise InputError(f"q1_ref[{int(np.argmax(~np.isfinite(ref)))}] is not finite")
        return ref

    def _blocks(self, X: np.ndarray, width: int, single: bool, elbow, waist, q1_ref,
                margins: Margins, block_fn) -> np.ndarray:
        """Run block_fn over blocks of _BLOCK samples (temporaries stay in cache), carrying
        the q1/q2 turn counts from block to block; (N, width) result."""
        sgn = _branch(elbow, waist)
        n = X.shape[0]
        ref = self._q1_ref(q1_ref, n, single)
        out = np.empty((n, width))
        turns1, turns2 = _Turns(), _Turns()
        for s in range(0, n, _BLOCK):
            Xb = X[s:s + _BLOCK]
            ob = np.empty((width, Xb.shape[0]))
            refb = ref[s:s + _BLOCK] if isinstance(ref, np.ndarray) else ref
            block_fn(Xb, np.ascontiguousarray(Xb.T), ob, s, single, sgn, refb, turns1, turns2,
                     margins)
            out[s:s + _BLOCK] = ob.T
        return out

    def inverse(self, p, elbow: str = "down", waist: str = "front", q1_ref=None,
                margins: Margins | None = None) -> np.ndarray:
        """Joint angles q (3,) / (N, 3) that put the tip at p (3,) / (N, 3) (docs/method.md §2.4).

        Raises UnreachableError (inside the r_min = o cylinder, |K| > 1), NonFiniteError,
        and with ``margins`` also SingularityError; default margins: NO_MARGINS.
        """
        P, single = _array(p, "p", 3)
        q = self._blocks(P, 3, single, elbow, waist, q1_ref, _margins(margins, NO_MARGINS),
                         self._ik)
        return q[0] if single else q

    # ------------------------------------------------------------------ tip -> joint
    def _strict_margins(self, margins) -> Margins:
        m = _margins(margins, Margins())
        if m.min_sin_q3 <= 0.0 or m.min_rho <= 0.0:
            raise InputError("tip_to_joint needs J⁻¹: margins.min_sin_q3 and margins.min_rho "
                             f"must be > 0, got {m}")
        return m

    def tip_to_joint(self, X, elbow: str = "down", waist: str = "front", q1_ref=None,
                     margins: Margins | None = None) -> np.ndarray:
        """[p, pd, pdd] (9,) / (N, 9) -> [q, qd, qdd] with qd = J⁻¹ pd and
        qdd = J⁻¹ (pdd − J̇ qd) (docs/method.md §2.4). Validates every sample first (default Margins())."""
        X, single = _array(X, "X", 9)
        m = self._strict_margins(margins)
        out = self._blocks(X, 9, single, elbow, waist, q1_ref, m, self._tip_to_joint_block)
        return out[0] if single else out

    def _tip_to_joint_block(self, X, C, out, offset, single, sgn, ref, turns1, turns2, margins):
        x, y, r2, rho, h, rr, Kc, s3, A, B = self._ik(X, C, out, offset, single, sgn, ref,
                                                      turns1, turns2, margins)
        o, a2 = self.o, self.a2
        # cos/sin of q1 and q2 without trig: the atan2 arguments, normalised
        c1 = (x * rho - y * o) / r2
        s1 = (y * rho + x * o) / r2
        c2 = (A * rho + B * h) / rr
        s2 = (A * h - B * rho) / rr
        u = rho - a2 * c2            # a3 cos(q2 + q3)
        w3 = h - a2 * s2             # a3 sin(q2 + q3)
        D = self.a2a3 * s3           # det of the in-plane 2x2 block; det J = -rho D
        xd, yd, zd = C[3], C[4], C[5]
        # speeds: J = R(q1) J', J' = [[o, -h, -w3], [rho, 0, 0], [0, rho, u]]
        v0 = c1 * xd + s1 * yd
        v1 = c1 * yd - s1 * xd
        qd1 = v1 / rho
        rhod = v0 - o * qd1
        qd2 = (u * rhod + w3 * zd) / D
        qd3 = -(rho * rhod + h * zd) / D
        # accelerations: subtract the velocity-product terms (J̇ qd in the rotated frame)
        xdd, ydd, zdd = C[6], C[7], C[8]
        qd23 = qd2 + qd3
        e0 = c1 * xdd + s1 * ydd + qd1 * qd1 * rho + zd * qd2 + u * qd23 * qd3
        e1 = c1 * ydd - s1 * xdd - qd1 * qd1 * o - 2.0 * qd1 * rhod
        e2 = zdd - rhod * qd2 + w3 * qd23 * qd3
        qdd1 = e1 / rho
        wr = e0 - o * qdd1
        out[3] = qd1
        out[4] = qd2
        out[5] = qd3
        out[6] = qdd1
        out[7] = (u * wr + w3 * e2) / D
        out[8] = -(rho * wr + h * e2) / D

    def solver(self, elbow: str = "down", waist: str = "front", margins: Margins | None = None,
               q1_ref=None) -> "IKSolver":
        """A per-sample IKSolver for this geometry."""
        return IKSolver(elbow, waist, margins, q1_ref, kinematics=self)


_BLOCK = 8192  # samples per vectorised block: temporaries of 64 kB stay in cache


class _Turns:
    """Integer turn counts n that make raw + 2π n continuous: sample to sample steps below π,
    the first sample nearest ``ref`` (or every sample, for an array ``ref``). Integers keep it
    exact, and the same arithmetic as IKSolver gives the same numbers; the state carries the
    count from one block of a trajectory to the next."""

    __slots__ = ("raw", "n")

    def __init__(self):
        self.raw = None  # raw angle and turn count of the last sample so far
        self.n = 0.0

    def apply(self, raw: np.ndarray, ref=None) -> np.ndarray:
        m = raw.shape[0]
        if m == 0:
            return raw
        if isinstance(ref, np.ndarray):
            turns = np.rint((ref - raw) / TWO_PI)
        else:
            if self.raw is None:
                n0 = 0.0 if ref is None else float(round((ref - float(raw[0])) / TWO_PI))
            else:
                n0 = self.n - float(round((float(raw[0]) - self.raw) / TWO_PI))
            turns = np.empty(m)
            turns[0] = n0
            if m > 1:
                np.cumsum(-np.rint(np.diff(raw) / TWO_PI), out=turns[1:])
                turns[1:] += n0
        self.raw, self.n = float(raw[-1]), float(turns[-1])
        return raw + TWO_PI * turns


class IKSolver:
    """Per-sample tip -> joint map for the 1 kHz loop: the same numbers as
    ``tip_to_joint`` on the samples so far, in pure-Python scalars (no numpy per call).

    Keeps the previous q1 and q2 (as integer turns) so a continuous path stays continuous;
    ``q1_ref`` sets the 2π multiple of the first sample's q1. ``reset()`` starts again.
    """

    def __init__(self, elbow: str = "down", waist: str = "front", margins: Margins | None = None,
                 q1_ref=None, kinematics: Kinematics | None = None):
        kin = default_kinematics() if kinematics is None else kinematics
        self.kinematics = kin
        self.elbow, self.waist = elbow, waist
        self._esgn, self._wsgn = _branch(elbow, waist)
        self.margins = kin._strict_margins(margins)
        k_min, k_max = kin._k_bounds(self.margins)
        self._c = (kin.o, kin.o2, kin.d1, kin.a2, kin.a3, kin.sumsq, kin.two_a2a3, kin.a2a3,
                   k_min - _K_TOL, k_max + _K_TOL, self.margins.min_sin_q3, self.margins.min_rho)
        self.reset(q1_ref)

    def reset(self, q1_ref=None) -> None:
        """Forget the previous sample; the next q1 is nearest to q1_ref (or in (-π, π])."""
        if q1_ref is not None:
            try:
                q1_ref = float(q1_ref)
            except (TypeError, ValueError):
                raise InputError(f"q1_ref must be a number, got {q1_ref!r}") from None
            if not math.isfinite(q1_ref):
                raise InputError(f"q1_ref must be finite, got {q1_ref!r}")
        self.q1_ref = q1_ref
        self._prev = None  # (raw q1, turns q1, raw q2, turns q2) of the previous sample

    @property
    def q1(self) -> float | None:
        """q1 of the last solved sample (None before the first)."""
        if self._prev is None:
            return None
        return self._prev[0] + TWO_PI * self._prev[1]

    def solve(self, x9, k: int | None = None) -> np.ndarray:
        """[p, pd, pdd] (9,) -> [q, qd, qdd] (9,). Errors name sample ``k`` if given."""
        return np.array(self.solve_list(x9, k))

    def solve_list(self, x9, k: int | None = None) -> list:
        """As solve(), returning a list of 9 floats (skips the ndarray construction)."""
        if type(x9) is np.ndarray:
            if x9.shape != (9,):
                raise InputError(f"x9 must have shape (9,), got {x9.shape}")
            v = x9.tolist()
        else:
            try:
                v = [float(e) for e in x9]
            except (TypeError, ValueError):
                raise InputError(f"x9 must be 9 numbers, got {x9!r}") from None
            if len(v) != 9:
                raise InputError(f"x9 must have 9 values, got {len(v)}")
        x, y, z, xd, yd, zd, xdd, ydd, zdd = v
        o, o2, d1, a2, a3, sumsq, two_a2a3, a2a3, k_lo, k_hi, m_s3, m_rho = self._c
        r2 = x * x + y * y
        rho2 = r2 - o2
        h = z - d1
        rr = rho2 + h * h
        K = (rr - sumsq) / two_a2a3
        Kc = -1.0 if K < -1.0 else (1.0 if K > 1.0 else K)
        s3a = math.sqrt(1.0 - Kc * Kc)
        bad = not math.isfinite(x + y + z + xd + yd + zd + xdd + ydd + zdd) or rho2 < 0.0
        if not bad:
            rhoa = math.sqrt(rho2)
            bad = K > k_hi or K < k_lo or s3a < m_s3 or rhoa < m_rho
        if bad:  # the slow path words the error (same tests as the vectorised mask)
            err = self.kinematics.sample_error(v, k, self.margins)
            if err is not None:
                raise err
            rhoa = math.sqrt(rho2)  # only a finite sum that overflowed gets here
        rho = rhoa if self._wsgn > 0 else -rhoa
        s3 = s3a if self._esgn > 0 else -s3a
        A = a2 + a3 * Kc
        B = a3 * s3
        q3 = math.atan2(s3, Kc)
        raw2 = math.atan2(A * h - B * rho, A * rho + B * h)
        raw1 = math.atan2(y * rho + x * o, x * rho - y * o)
        prev = self._prev
        if prev is None:
            n1 = 0.0 if self.q1_ref is None else float(round((self.q1_ref - raw1) / TWO_PI))
            n2 = 0.0
        else:
            n1 = prev[1] - round((raw1 - prev[0]) / TWO_PI)
            n2 = prev[3] - round((raw2 - prev[2]) / TWO_PI)
        c1 = (x * rho - y * o) / r2
        s1 = (y * rho + x * o) / r2
        c2 = (A * rho + B * h) / rr
        s2 = (A * h - B * rho) / rr
        u = rho - a2 * c2
        w3 = h - a2 * s2
        D = a2a3 * s3
        v0 = c1 * xd + s1 * yd
        v1 = c1 * yd - s1 * xd
        qd1 = v1 / rho
        rhod = v0 - o * qd1
        qd2 = (u * rhod + w3 * zd) / D
        qd3 = -(rho * rhod + h * zd) / D
        qd23 = qd2 + qd3
        e0 = c1 * xdd + s1 * ydd + qd1 * qd1 * rho + zd * qd2 + u * qd23 * qd3
        e1 = c1 * ydd - s1 * xdd - qd1 * qd1 * o - 2.0 * qd1 * rhod
        e2 = zdd - rhod * qd2 + w3 * qd23 * qd3
        qdd1 = e1 / rho
        wr = e0 - o * qdd1
        self._prev = (raw1, n1, raw2, n2)
        return [raw1 + TWO_PI * n1, raw2 + TWO_PI * n2, q3, qd1, qd2, qd3, qdd1,
                (u * wr + w3 * e2) / D, -(rho * wr + h * e2) / D]


@lru_cache(maxsize=1)
def default_kinematics() -> Kinematics:
    """Kinematics of the packaged robot.yaml, loaded once."""
    return Kinematics(load_description())


def forward(q) -> np.ndarray:
    """Tip position(s) of q (3,) / (N, 3) for the packaged description (docs/method.md §2.3)."""
    return default_kinematics().forward(q)


def inverse(p, elbow: str = "down", waist: str = "front", q1_ref=None,
            margins: Margins | None = None) -> np.ndarray:
    """Closed-form IK (docs/method.md §2.4) for the packaged description; see Kinematics.inverse."""
    return default_kinematics().inverse(p, elbow, waist, q1_ref, margins)


def jacobian(q) -> np.ndarray:
    """J(q) (3, 3) / (N, 3, 3) for the packaged description."""
    return default_kinematics().jacobian(q)


def jacobian_dot(q, qd) -> np.ndarray:
    """dJ/dt (3, 3) / (N, 3, 3) for the packaged description."""
    return default_kinematics().jacobian_dot(q, qd)


def tip_to_joint(X, elbow: str = "down", waist: str = "front", q1_ref=None,
                 margins: Margins | None = None) -> np.ndarray:
    """[p, pd, pdd] -> [q, qd, qdd] (9,) / (N, 9) for the packaged description."""
    return default_kinematics().tip_to_joint(X, elbow, waist, q1_ref, margins)
