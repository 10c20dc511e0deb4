"""The simulated RRR robot that stands in for the laboratory arm (docs/method.md §7). ROS-free.

    plant = Plant(PlantConfig.load(), seed=0)
    m0 = plant.measure()            # Measurement at sample k = 0 (power-up)
    m1 = plant.step(tau)            # tau commanded for sample k; integrates [k Ts, (k+1) Ts)

Physics (each switchable under ``effects`` in plant.yaml; all off = pinocchio ABA of the rigid
true model under piecewise-constant torque):

- rigid-body dynamics by pinocchio's ABA on ``urdf(desc, load)``, ``desc`` the plant's true
  description (truth.py: robot.yaml's geometry, its parts' inertials with the fixed
  deviations of plant.yaml's ``truth`` section; gravity, couplings);
- a torsion spring in the base column (plant_model.py): a ~28 Hz joint-1 mode that moves
  with q2, q3;
- friction per joint: viscous b qd in the smooth dynamics; Coulomb/Stribeck as a
  velocity-level impulse after each integration step (time-stepping), solved exactly over
  the three coupled joints with the Delassus matrix h M^-1 (active set, projected
  Gauss-Seidel as fallback): a joint sticks (qd = 0 exactly) while the other torques stay
  within f_s, and slides with f_c + (f_s - f_c) exp(-(qd/v_s)^2) otherwise. No
  regularisation, so no creep and no stiffness for the integrator (RK4, 1 step per sample);
- a transport delay: the torque commanded at sample k acts during [(k+d) Ts, (k+d+1) Ts);
- encoders: counts of ``resolution`` from a random edge phase, reading ``offset`` at
  power-up; Z-pulses with exact latching; homing sensors with the link-1 gate (docs/method.md §5.3);
- torque saturation at tau_max (counted); seeded band-limited torque noise; optional true
  tip position with a quasi-static rod bending;
- cogging / torque ripple of the motors: harmonics of each motor angle added to the applied
  motor torque in every integration stage (after saturation and delay, not in
  Measurement.tau); ``Plant.cogging_torque(theta)`` gives the law.

Randomness comes only from ``numpy.random.default_rng(seed)``: two child streams, one for the
power-up state, one for the disturbances, so the same seed gives bit-identical trajectories.
"""
from __future__ import annotations

import math
import struct
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from rrr_kinematics.description import urdf

from .plant_config import PlantConfig, PlantConfigError
from .plant_model import PlantModel, build_plant_model
from .truth import true_description

__all__ = ["Plant", "PlantConfig", "PlantConfigError", "Measurement", "linearize", "frf"]

_TWO_PI = 2.0 * math.pi
_NOISE_BLOCK = 1024  # normals drawn per block (fixed: part of the seeded sequence)
# shared read-only arrays for the common "nothing happened" readings
_FALSE3 = np.zeros(3, dtype=bool)
_FALSE3.flags.writeable = False
_NAN3 = np.full(3, np.nan)
_NAN3.flags.writeable = False
_NO_Z = (False, False, False)


@dataclass(slots=True)
class Measurement:
    """What the plant reports at sample k (t = k Ts). Arrays are fresh per sample, except
    that homing_sensor, z_pulse and z_latch may be shared read-only arrays (unchanged
    readings): copy before modifying."""

    k: int
    t: float
    q: np.ndarray              # (3,) encoder angle [rad]: quantised(q_true - q_true(0)) + offset
    counts: np.ndarray         # (3,) int64 encoder counts since power-up
    homing_sensor: np.ndarray  # (3,) bool: sensor i sees link i (2, 3 only within link-1 gate)
    z_pulse: np.ndarray        # (3,) bool: a Z-pulse passed during the last sample
    z_latch: np.ndarray        # (3,) encoder angle latched at the latest Z-pulse (NaN before)
    tau: np.ndarray            # (3,) motor torque applied during the last sample [N·m]
    q_true: np.ndarray         # (3,) true motor angles (what the encoders measure) [rad]
    qd_true: np.ndarray        # (3,) true motor speeds [rad/s]
    q_link_true: np.ndarray    # (3,) true link angles (joint 1 incl. the column twist) [rad]
    tip_true: np.ndarray | None  # (3,) true tip position incl. rod bending [m], or None


class Plant:
    """The simulated robot; see the module docstring. Deterministic for a seed."""

    def __init__(self, cfg: PlantConfig | None = None, seed: int | None = 0):
        cfg = cfg if cfg is not None else PlantConfig.load()
        if not isinstance(cfg, PlantConfig):
            raise TypeError("cfg must be a PlantConfig (PlantConfig.from_dict / load)")
        self.cfg = cfg
        fx = cfg.effect
        desc = true_description(cfg)  # robot.yaml's geometry, the true inertials (truth.py)
        #: the plant's (true) description: evaluation only, a controller uses robot.yaml's
        self.desc = desc
        self.load_case = desc.load
        self.Ts = float(cfg.Ts)
        pm = build_plant_model(desc, desc.load, cfg)
        self.pm: PlantModel = pm
        self._model = pm.model
        if not fx("gravity"):
            self._model.gravity = pin.Motion.Zero()
        self._data = self._model.createData()
        nv = pm.nv
        self._nv = nv
        self._enc = pm.enc
        self._tw = pm.twist
        # linear forces Q_lin = -L x on the stacked state x = [q, v]
        lin = np.zeros((nv, 2 * nv))
        self._friction = fx("friction")
        b = cfg.friction.b if self._friction else np.zeros(3)
        for i, e in enumerate(self._enc):
            lin[e, nv + e] = b[i]
        if self._tw is not None:
            lin[self._tw, self._tw] = pm.stiffness
            lin[self._tw, nv + self._tw] = pm.damping
        self._lin = lin
        fc = cfg.friction.f_c
        fs = cfg.friction.f_s if fx("stribeck") else fc
        self._fc = fc.tolist()
        self._dfs = (fs - fc).tolist()
        self._fs = fs.tolist()
        self._inv_vs2 = (1.0 / cfg.friction.v_s**2).tolist()
        self._stribeck = fx("stribeck")
        # integration
        self._method = cfg.integration.method
        self._n_sub = int(cfg.integration.substeps)
        self._h = self.Ts / self._n_sub
        # torque path
        self._delay = int(cfg.delay_samples) if fx("delay") else 0
        self._saturate = fx("saturation")
        tau_max = cfg.saturation.tau_max if cfg.saturation.tau_max is not None else desc.tau_max
        self.tau_max = np.array(tau_max, dtype=float)
        self._tmax = self.tau_max.tolist()
        # disturbance: AR(1) = first-order low-pass of white noise, stationary std sigma
        self._dist = fx("disturbance") and bool(np.any(cfg.disturbance.torque_std > 0))
        a = math.exp(-_TWO_PI * cfg.disturbance.bandwidth_hz * self.Ts)
        self._ar_a = a
        self._ar_sigma = cfg.disturbance.torque_std.tolist()
        self._ar_gain = [s * math.sqrt(1.0 - a * a) for s in self._ar_sigma]
        self._enc_noise = (fx("disturbance") and bool(np.any(cfg.encoder.noise > 0)))
        self._noise_std = cfg.encoder.noise.tolist()
        # encoders, Z-pulses, homing sensors
        self._quant = fx("quantisation")
        self._res = cfg.encoder.resolution.tolist()
        self._inv_res = [1.0 / r for r in self._res]
        self._offset = cfg.encoder.offset.tolist()
        self._pitch = _TWO_PI / cfg.encoder.z_per_rev
        self._zphase = cfg.encoder.z_phase.tolist()
        self._hs_c = cfg.homing_sensor.centre.tolist()
        self._hs_half = (cfg.homing_sensor.width / 2).tolist()
        self._gate_half = cfg.homing_sensor.link1_gate / 2
        # tip sensor: kinematics on the rigid model of the true link angles
        self._tip = fx("tip_sensor")
        if self._tip:
            self._kin = pin.buildModelFromXML(urdf(desc, desc.load))
            self._kin_data = self._kin.createData()
            self._tip_id = self._kin.getFrameId("tip")
            self._compliance = cfg.tip_sensor.compliance
            # docs/method.md §2.3 closed form (fast) if it reproduces pinocchio's tip for this geometry
            self._dh = (float(desc.a[1]), float(desc.a[2]), float(desc.d[0]), desc.o)
            self._tip_closed = False
            probe = [0.3, -0.7, 1.1]
            ref = np.array(self._tip_pinocchio(probe))
            self._tip_closed = bool(np.allclose(_tip_closed_form(self._dh, probe), ref,
                                                rtol=0.0, atol=1e-12))
        # cogging: per joint the harmonics (order n, amplitude A [N·m], phase) of the motor
        # angle; A from the nominal motor torque (robot.yaml's tau_max), see plant.yaml
        cog = cfg.cogging
        tau_nom = np.array(desc.tau_max, dtype=float)
        harmonics = []
        for i in range(3):
            w = np.array(cog.weights[i], dtype=float)
            amp = cog.amplitude_fraction[i] * tau_nom[i] * (w / w.sum() if w.sum() > 0 else w)
            harmonics.append(tuple((float(n), a_ih, float(ph)) for n, a_ih, ph
                                   in zip(cog.orders[i], amp.tolist(), cog.phase[i]) if a_ih != 0.0))
        #: per joint the configured ripple harmonics ((n, A [N·m], phase [rad]), ...)
        self.cogging_harmonics = tuple(harmonics)
        self._cogging = fx("cogging") and any(harmonics)
        self._cog_j = [(self._enc[i], h) for i, h in enumerate(harmonics) if h] if self._cogging else []
        # the same sums unrolled for joints with three harmonics: (e, n0, A0, ph0, ..., ph2)
        self._cog3 = [(e,) + h[0] + h[1] + h[2] for e, h in self._cog_j if len(h) == 3]
        self._cog_n = [(e, h) for e, h in self._cog_j if len(h) != 3]
        # integration buffers. The stacked state X = [q, v, 1] (persistent views q, v, x);
        # the generalised force of a stage is one product Q = G X with G = [-L, Qc], Qc the
        # motor (+ disturbance) torques of the sample in the last column.
        n2 = 2 * nv
        self._X = np.zeros(n2 + 1)
        self._X[-1] = 1.0
        self._x, self._q, self._v = self._X[:n2], self._X[:nv], self._X[nv:n2]
        self._Xs = self._X.copy()
        self._qs, self._vs = self._Xs[:nv], self._Xs[nv:n2]
        self._G = np.zeros((nv, n2 + 1))
        self._G[:, :n2] = -lin
        self._K = np.zeros((4, n2 + 1))  # stage derivatives [qd, qdd, 0]
        self._rk4_w = np.array([1.0, 2.0, 2.0, 1.0]) * (self._h / 6.0)
        self._heun_w = np.array([0.5, 0.5, 0.0, 0.0]) * self._h
        self._tmp = np.zeros(n2 + 1)
        self._Q = np.zeros(nv)
        # Python-float access to the buffers (exact: the doubles' bits are copied): the stage
        # arithmetic runs on Python floats in the same IEEE operations and order as the
        # elementwise numpy ops it replaces; the products G X and w K stay numpy (BLAS) calls
        self._n2 = n2
        self._Xb = memoryview(self._X).cast("B")
        self._Xsb = memoryview(self._Xs).cast("B")
        self._Kb = memoryview(self._K.reshape(-1)).cast("B")
        self._pack = struct.Struct(f"{n2}d").pack_into  # X[:n2], Xs[:n2] <- floats
        self._pack_K = struct.Struct("8x".join([f"{n2}d"] * 4)).pack_into  # K[:, :n2] <- floats
        self._pack_K2 = struct.Struct(f"{n2}d8x{n2}d").pack_into  # K[:2, :n2] (heun)
        self._Qm = memoryview(self._Q)
        self._Gm = memoryview(self._G.reshape(-1))
        self._G_tau = [e * (n2 + 1) + n2 for e in self._enc]  # flat index of G[e_i, -1]
        self._enc_v = [nv + e for e in self._enc]  # index of the encoder speeds in x
        self._axpy = _AXPY.get(n2, _axpy)
        self._rng = None
        self.reset(seed=seed)

    # ------------------------------------------------------------------------------ state
    @property
    def k(self) -> int:
        return self._k

    @property
    def t(self) -> float:
        return self._k * self.Ts

    def reset(self, seed: int | None = None, q0=None) -> Measurement:
        """Back to k = 0 at rest. ``seed`` re-seeds (as a new Plant(cfg, seed)); None continues
        the current random stream (a new random start, new disturbances). ``q0`` (3,) true
        link angles, overriding initial.q / the random start. Returns the k = 0 Measurement."""
        cfg = self.cfg
        if seed is not None or self._rng is None:
            self._rng = np.random.default_rng(seed)
        rng_init, rng_dist = self._rng.spawn(2)
        self._rng_dist = rng_dist
        if q0 is not None:
            q0 = np.asarray(q0, dtype=float)
            if q0.shape != (3,) or not np.all(np.isfinite(q0)):
                raise ValueError(f"reset: q0 must be 3 finite link angles, got {q0!r}")
            q_link = q0.copy()
        elif cfg.initial.q is not None:
            q_link = np.array(cfg.initial.q, dtype=float)
        elif cfg.effect("random_start"):
            q_link = rng_init.uniform(cfg.initial.q_min, cfg.initial.q_max)
        else:
            q_link = np.array(self.desc.home, dtype=float)
        edge = rng_init.uniform(0.0, 1.0, 3) if cfg.effect("random_start") else np.full(3, 0.5)
        self._edge = edge.tolist()
        # rest state: the twist in static equilibrium (gravity on the twist coordinate)
        phi = 0.0
        pm = self.pm
        self._x[:] = 0.0
        self._K[:] = 0.0
        if pm.twist is not None:
            for _ in range(5):
                x = pm.full_q(q_link, phi)
                x[pm.enc[0]] = q_link[0] - phi
                g = pin.computeGeneralizedGravity(self._model, self._data, x)
                phi = -float(g[pm.twist]) / pm.stiffness
            x = pm.full_q(q_link, phi)
            x[pm.enc[0]] = q_link[0] - phi
            self._q[:] = x
        else:
            self._q[:] = q_link
        self._theta0 = [float(self._q[e]) for e in self._enc]  # encoder angles at power-up
        self._k = 0
        self.saturation_count = 0
        self._fifo = deque([(0.0, 0.0, 0.0)] * self._delay)
        self._applied = (0.0, 0.0, 0.0)
        self._lam = [0.0, 0.0, 0.0]
        self._stuck = [True, True, True]
        self.friction_fallbacks = 0
        # disturbance state: stationary start
        self._noise_rows = []
        self._noise_pos = 0
        self._d = [0.0, 0.0, 0.0]
        if self._dist:
            w = self._normal3()
            self._d = [s * wi for s, wi in zip(self._ar_sigma, w)]
        th = self._theta()
        self._zidx = [math.floor((th[i] - self._zphase[i]) / self._pitch) for i in range(3)]
        self._latch = [math.nan, math.nan, math.nan]
        self._latch_arr = _NAN3
        self._m = self._measure(th, (False, False, False), self._X.tolist())
        return self._m

    def measure(self) -> Measurement:
        """The Measurement of the current sample k (no state change)."""
        return self._m

    @property
    def tau_disturbance(self) -> np.ndarray:
        """Disturbance torque (3,) acting during the last sample [N·m] (zeros when off)."""
        return np.array(self._d) if self._dist else np.zeros(3)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) of the full plant model (copies; with flexibility nv = 4, see plant_model)."""
        return self._q.copy(), self._v.copy()

    # ------------------------------------------------------------------------------- step
    def step(self, tau) -> Measurement:
        """Apply tau (3,) [N·m] commanded for sample k, integrate to (k+1) Ts, measure."""
        t0, t1, t2 = self._check_tau(tau)
        if self._saturate:
            m0, m1, m2 = self._tmax
            c0 = -m0 if t0 < -m0 else (m0 if t0 > m0 else t0)
            c1 = -m1 if t1 < -m1 else (m1 if t1 > m1 else t1)
            c2 = -m2 if t2 < -m2 else (m2 if t2 > m2 else t2)
            if c0 != t0 or c1 != t1 or c2 != t2:
                self.saturation_count += 1
            t0, t1, t2 = c0, c1, c2
        if self._delay:
            fifo = self._fifo
            fifo.append((t0, t1, t2))
            t0, t1, t2 = fifo.popleft()
        self._applied = (t0, t1, t2)
        Gm = self._Gm
        i0, i1, i2 = self._G_tau  # G[e_i, -1]: the motor (+ disturbance) torques
        if self._dist:
            d = self._d
            a = self._ar_a
            g = self._ar_gain
            w = self._normal3()
            d0 = a * d[0] + g[0] * w[0]
            d1 = a * d[1] + g[1] * w[1]
            d2 = a * d[2] + g[2] * w[2]
            self._d = [d0, d1, d2]
            Gm[i0] = t0 + d0
            Gm[i1] = t1 + d1
            Gm[i2] = t2 + d2
        else:
            Gm[i0] = t0
            Gm[i1] = t1
            Gm[i2] = t2
        h = self._h
        smooth = self._rk4 if self._method == "rk4" else self._heun
        x = self._x.tolist()  # the state [q, v] as floats (X is kept equal to it)
        for _ in range(self._n_sub):
            if self._friction:
                x = self._friction_impulse(h, x, smooth(h, x))
            else:
                x = smooth(h, x)
        self._k += 1
        e0, e1, e2 = self._enc
        th = (x[e0], x[e1], x[e2])
        zp = self._z_pulses(th)
        self._m = self._measure(th, zp, x)
        return self._m

    def _check_tau(self, tau):
        try:
            a = np.asarray(tau, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"step k={self._k}: tau must be 3 numbers, got {tau!r}") from None
        if a.shape != (3,):
            raise ValueError(f"step k={self._k}: tau must have shape (3,), got {a.shape}")
        t0, t1, t2 = a.tolist()
        if not (math.isfinite(t0) and math.isfinite(t1) and math.isfinite(t2)):
            bad = [i + 1 for i, v in enumerate((t0, t1, t2)) if not math.isfinite(v)]
            raise ValueError(f"step k={self._k}: tau of joint(s) {bad} not finite: {a.tolist()}")
        return t0, t1, t2

    # ------------------------------------------------------------------------ integrators
    # The stacked state X = [q, v, 1] (numpy, what pinocchio and the products read) and x,
    # the same [q, v] as Python floats. A stage: Xs = X + c K[i-1] elementwise (floats,
    # written into Xs), Q = G Xs (numpy: BLAS), Q[e] += cogging(Xs[e]), K[i] = [vs,
    # aba(qs, vs, Q), 0]; the step: X = X + w K (w K by numpy: BLAS).
    def _rk4(self, h, x):
        """Classical RK4 of the smooth dynamics over h (torques constant over the step) from
        x = X[:n2] (floats); updates X, returns the new x."""
        nv = self._nv
        X, Xs, Xsb, Q = self._X, self._Xs, self._Xsb, self._Q
        q, v, qs, vs = self._q, self._v, self._qs, self._vs
        model, data, aba, pack, axpy = self._model, self._data, pin.aba, self._pack, self._axpy
        Gdot = self._G.dot
        cog = self._cog if self._cogging else None
        hh = 0.5 * h
        Gdot(X, Q)  # stage 1 at X itself
        if cog:
            cog(x)
        k1 = x[nv:] + aba(model, data, q, v, Q).tolist()  # K[0] = [v, qdd]
        xs = axpy(x, k1, hh)
        pack(Xsb, 0, *xs)
        Gdot(Xs, Q)
        if cog:
            cog(xs)
        k2 = xs[nv:] + aba(model, data, qs, vs, Q).tolist()
        xs = axpy(x, k2, hh)
        pack(Xsb, 0, *xs)
        Gdot(Xs, Q)
        if cog:
            cog(xs)
        k3 = xs[nv:] + aba(model, data, qs, vs, Q).tolist()
        xs = axpy(x, k3, h)
        pack(Xsb, 0, *xs)
        Gdot(Xs, Q)
        if cog:
            cog(xs)
        self._pack_K(self._Kb, 0, *k1, *k2, *k3, *xs[nv:], *aba(model, data, qs, vs, Q).tolist())
        tmp = self._tmp
        self._rk4_w.dot(self._K, tmp)
        x = axpy(x, tmp.tolist(), 1.0)  # X + w K (the multiplication by 1.0 is exact)
        pack(self._Xb, 0, *x)
        return x

    def _heun(self, h, x):
        """Heun (explicit trapezoid, RK2) of the smooth dynamics over h; as _rk4."""
        nv = self._nv
        X, Xs, Q = self._X, self._Xs, self._Q
        model, data, aba, pack = self._model, self._data, pin.aba, self._pack
        Gdot = self._G.dot
        cog = self._cog if self._cogging else None
        Gdot(X, Q)
        if cog:
            cog(x)
        k1 = x[nv:] + aba(model, data, self._q, self._v, Q).tolist()
        xs = self._axpy(x, k1, h)
        pack(self._Xsb, 0, *xs)
        Gdot(Xs, Q)
        if cog:
            cog(xs)
        self._pack_K2(self._Kb, 0, *k1, *xs[nv:], *aba(model, data, self._qs, self._vs, Q).tolist())
        tmp = self._tmp
        self._heun_w.dot(self._K, tmp)
        x = self._axpy(x, tmp.tolist(), 1.0)
        pack(self._Xb, 0, *x)
        return x

    def _cog(self, x):
        """Q[e_i] += the ripple at the stage's motor angles x[e_i] (in place)."""
        sin, Q = math.sin, self._Qm
        for e, n0, a0, p0, n1, a1, p1, n2, a2, p2 in self._cog3:
            th = x[e]
            Q[e] = Q[e] + (0.0 + a0 * sin(n0 * th + p0) + a1 * sin(n1 * th + p1)
                           + a2 * sin(n2 * th + p2))
        for e, harmonics in self._cog_n:
            th = x[e]
            s = 0.0
            for n, a, ph in harmonics:
                s += a * sin(n * th + ph)
            Q[e] = Q[e] + s

    def cogging_torque(self, theta_motor) -> np.ndarray:
        """The ripple law (3,) [N·m] at motor (encoder) angles ``theta_motor`` (3,) [rad]:
        tau_cog_i = sum_h A_ih sin(n_ih theta_i + phase_ih); zeros when effects.cogging is off."""
        th = np.asarray(theta_motor, dtype=float)
        if th.shape != (3,) or not np.all(np.isfinite(th)):
            raise ValueError(f"cogging_torque: theta_motor must be 3 finite angles, got {theta_motor!r}")
        out = np.zeros(3)
        if self._cogging:
            for i, harmonics in enumerate(self.cogging_harmonics):
                out[i] = sum(a * math.sin(n * th[i] + ph) for n, a, ph in harmonics)
        return out

    def _friction_impulse(self, h, x0, x):
        """Coulomb/Stribeck friction over the step h as an impulse at its end.

        Solves v+ = v_free - h Minv[:, e] lam with, per joint, either v+_i = 0 and
        |lam_i| <= f_s (stick) or lam_i = mu_i sign(v+_i) (slip), mu_i the Stribeck curve at
        the speed at the start of the step (f_s when the joint starts from rest or reverses).
        Active-set iteration over {stick, slip+, slip-} warm-started from the previous step
        (exact small solves); projected Gauss-Seidel if it does not settle. The position gets
        half the velocity change times h (constant force over the step). x0, x: [q, v]
        (floats) at the start and the end of the step (X = x); updates X, returns the new x."""
        nv = self._nv
        e0, e1, e2 = self._enc
        mi = pin.computeMinverse(self._model, self._data, self._q).tolist()
        ms = self._fs
        u = (x0[nv + e0], x0[nv + e1], x0[nv + e2])
        if self._stribeck:
            fc, dfs, iv = self._fc, self._dfs, self._inv_vs2
            mk = (fc[0] + dfs[0] * math.exp(-u[0] * u[0] * iv[0]),
                  fc[1] + dfs[1] * math.exp(-u[1] * u[1] * iv[1]),
                  fc[2] + dfs[2] * math.exp(-u[2] * u[2] * iv[2]))
        else:
            mk = ms
        r0, r1, r2 = mi[e0], mi[e1], mi[e2]
        w00, w01, w02 = h * r0[e0], h * r0[e1], h * r0[e2]  # W = h Minv[e, e], symmetric
        w11, w12, w22 = h * r1[e1], h * r1[e2], h * r2[e2]
        f0, f1, f2 = x[nv + e0], x[nv + e1], x[nv + e2]
        st = self._stuck
        lam = None
        if st[0] and st[1] and st[2]:  # fast path: all stay stuck
            a11, a12, a13 = w11 * w22 - w12 * w12, w02 * w12 - w01 * w22, w01 * w12 - w02 * w11
            a22, a23, a33 = w00 * w22 - w02 * w02, w01 * w02 - w00 * w12, w00 * w11 - w01 * w01
            det = w00 * a11 + w01 * a12 + w02 * a13
            l0 = (a11 * f0 + a12 * f1 + a13 * f2) / det
            l1 = (a12 * f0 + a22 * f1 + a23 * f2) / det
            l2 = (a13 * f0 + a23 * f1 + a33 * f2) / det
            if abs(l0) <= ms[0] and abs(l1) <= ms[1] and abs(l2) <= ms[2]:
                lam, stuck = (l0, l1, l2), st
        elif not (st[0] or st[1] or st[2]) and f0 != 0.0 and f1 != 0.0 and f2 != 0.0:
            # fast path: all keep sliding in their free direction
            s0 = 1.0 if f0 > 0.0 else -1.0
            s1 = 1.0 if f1 > 0.0 else -1.0
            s2 = 1.0 if f2 > 0.0 else -1.0
            l0 = s0 * (mk[0] if s0 * u[0] > 0.0 else ms[0])
            l1 = s1 * (mk[1] if s1 * u[1] > 0.0 else ms[1])
            l2 = s2 * (mk[2] if s2 * u[2] > 0.0 else ms[2])
            if (s0 * (f0 - w00 * l0 - w01 * l1 - w02 * l2) > 0.0
                    and s1 * (f1 - w01 * l0 - w11 * l1 - w12 * l2) > 0.0
                    and s2 * (f2 - w02 * l0 - w12 * l1 - w22 * l2) > 0.0):
                lam, stuck = (l0, l1, l2), st
        if lam is None:
            W = ((w00, w01, w02), (w01, w11, w12), (w02, w12, w22))
            f = (f0, f1, f2)
            if st[0] + st[1] + st[2] in (1, 2):  # fast path: the mixed classification holds
                lam = _friction_keep(W, f, ms, mk, u, st)
                stuck = st
            if lam is None:
                lam, stuck = _friction_active_set(W, f, ms, mk, u, st)
            if lam is None:
                lam, stuck, _ = _friction_pgs(W, f, ms, mk, u, self._lam)
                self.friction_fallbacks += 1
        self._lam = lam
        self._stuck = stuck
        g0, g1, g2 = h * lam[0], h * lam[1], h * lam[2]
        x = list(x)
        hh = 0.5 * h
        for r, row in enumerate(mi):  # the nv rows of Minv
            dv = -(row[e0] * g0 + row[e1] * g1 + row[e2] * g2)
            x[nv + r] += dv
            x[r] += hh * dv
        # sticking joints: exactly at rest; a joint that was at rest stays exactly in place
        if stuck[0]:
            x[nv + e0] = 0.0
            if u[0] == 0.0:
                x[e0] = x0[e0]
        if stuck[1]:
            x[nv + e1] = 0.0
            if u[1] == 0.0:
                x[e1] = x0[e1]
        if stuck[2]:
            x[nv + e2] = 0.0
            if u[2] == 0.0:
                x[e2] = x0[e2]
        self._pack(self._Xb, 0, *x)
        return x

    # ---------------------------------------------------------------------------- sensors
    def _normal3(self):
        """Next three standard normals of the disturbance stream (drawn in fixed blocks)."""
        if self._noise_pos >= len(self._noise_rows):
            self._noise_rows = self._rng_dist.standard_normal((_NOISE_BLOCK, 3)).tolist()
            self._noise_pos = 0
        w = self._noise_rows[self._noise_pos]
        self._noise_pos += 1
        return w

    def _theta(self):
        """True encoder (motor) angles."""
        ql = self._q.tolist()
        e0, e1, e2 = self._enc
        return ql[e0], ql[e1], ql[e2]

    def _z_pulses(self, th):
        zidx, zph, pitch, floor = self._zidx, self._zphase, self._pitch, math.floor
        n = (floor((th[0] - zph[0]) / pitch), floor((th[1] - zph[1]) / pitch),
             floor((th[2] - zph[2]) / pitch))
        if n[0] == zidx[0] and n[1] == zidx[1] and n[2] == zidx[2]:
            return _NO_Z
        out = [False, False, False]
        for i in range(3):
            if n[i] != zidx[i]:
                out[i] = True
                # the last pulse passed: n if moving up, n + 1 if moving down
                pulse = n[i] if n[i] > zidx[i] else n[i] + 1
                ang = zph[i] + pulse * pitch - self._theta0[i]
                if self._quant:
                    cnt = math.floor(ang * self._inv_res[i] + self._edge[i])
                    self._latch[i] = self._offset[i] + cnt * self._res[i]
                else:
                    self._latch[i] = self._offset[i] + ang
                zidx[i] = n[i]
        return out

    def _measure(self, th, zp, x) -> Measurement:
        """The Measurement at the current k: th the encoder angles, zp the Z-pulses, x = X[:n2]."""
        th0, res, inv, edge, off = self._theta0, self._res, self._inv_res, self._edge, self._offset
        if self._enc_noise:
            w = self._normal3()
            ns = self._noise_std
            r0 = th[0] - th0[0] + ns[0] * w[0]
            r1 = th[1] - th0[1] + ns[1] * w[1]
            r2 = th[2] - th0[2] + ns[2] * w[2]
        else:
            r0, r1, r2 = th[0] - th0[0], th[1] - th0[1], th[2] - th0[2]
        floor = math.floor
        c0 = floor(r0 * inv[0] + edge[0])
        c1 = floor(r1 * inv[1] + edge[1])
        c2 = floor(r2 * inv[2] + edge[2])
        if self._quant:
            q = (off[0] + c0 * res[0], off[1] + c1 * res[1], off[2] + c2 * res[2])
        else:
            q = (off[0] + r0, off[1] + r1, off[2] + r2)
        v0, v1, v2 = self._enc_v
        l0 = th[0] if self._tw is None else th[0] + x[self._tw]
        link = (l0, th[1], th[2])
        # homing sensors on the true link angles (mod 2 pi); 2 and 3 only within the link-1 gate
        hc, hw, pi = self._hs_c, self._hs_half, math.pi
        d0 = abs((l0 - hc[0] + pi) % _TWO_PI - pi)
        if d0 <= self._gate_half:
            hs = (d0 <= hw[0], abs((th[1] - hc[1] + pi) % _TWO_PI - pi) <= hw[1],
                  abs((th[2] - hc[2] + pi) % _TWO_PI - pi) <= hw[2])
            hs = np.array(hs) if (hs[0] or hs[1] or hs[2]) else _FALSE3
        else:
            hs = _FALSE3
        if zp[0] or zp[1] or zp[2]:
            zp = np.array(zp)
            latch = np.array(self._latch)
            latch.flags.writeable = False
            self._latch_arr = latch
        else:
            zp = _FALSE3
        tip = self._tip_position(link) if self._tip else None
        arr = np.array
        return Measurement(
            self._k, self._k * self.Ts,
            arr(q), arr((c0, c1, c2), np.int64), hs, zp,
            self._latch_arr, arr(self._applied),
            arr(th), arr((x[v0], x[v1], x[v2])), arr(link), tip)

    def _tip_position(self, link) -> np.ndarray:
        """FK of the true link angles + quasi-static rod bending -compliance tau_3 t_hat, with
        t_hat the direction a positive joint-3 rotation moves the tip."""
        if self._tip_closed:
            px, py, pz, tx, ty, tz = _tip_closed_form(self._dh, link)
        else:
            px, py, pz, tx, ty, tz = self._tip_pinocchio(link)
        s = self._compliance * self._applied[2]
        return np.array((px - s * tx, py - s * ty, pz - s * tz))

    def _tip_pinocchio(self, link):
        """Tip position and unit tangent of joint 3's motion from pinocchio (any geometry)."""
        kin, kd = self._kin, self._kin_data
        pin.forwardKinematics(kin, kd, np.array(link))
        px, py, pz = pin.updateFramePlacement(kin, kd, self._tip_id).translation.tolist()
        j3 = kd.oMi[3]
        _, _, zx, _, _, zy, _, _, zz = j3.rotation.ravel().tolist()  # third column: axis 3
        ox, oy, oz = j3.translation.tolist()
        rx, ry, rz = px - ox, py - oy, pz - oz
        tx, ty, tz = zy * rz - zz * ry, zz * rx - zx * rz, zx * ry - zy * rx  # z3 x r
        n = math.sqrt(tx * tx + ty * ty + tz * tz)
        if n > 0.0:
            tx, ty, tz = tx / n, ty / n, tz / n
        return px, py, pz, tx, ty, tz

    # ---------------------------------------------------------------------- linearisation
    def equilibrium(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Static equilibrium at motor/link angles q (3,): (full configuration, holding motor
        torques = gravity compensation). The twist settles at its gravity deflection."""
        pm = self.pm
        q = np.asarray(q, dtype=float)
        x = pm.full_q(q)
        if pm.twist is not None:
            for _ in range(5):
                g = pin.computeGeneralizedGravity(self._model, self._data, x)
                x[pm.twist] = -float(g[pm.twist]) / pm.stiffness
        g = pin.computeGeneralizedGravity(self._model, self._data, x)
        return x, g[list(pm.enc)].copy()

    def linearize(self, q, locked=()) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Continuous-time linearisation (A, B, C, D) about the static posture q (3,) held by
        gravity compensation. State [q_full, v_full] (2 nv, plant_model order), input: motor
        torques (3,) on top of the holding torques, output: encoder angles (3,). Smooth forces
        only: viscous friction is in; Coulomb/Stribeck (not differentiable at rest) and the
        delay are not. ``locked``: joints (0-based) held rigidly (e.g. stuck by friction or
        stiffly controlled); their coordinates leave the state, their output rows are zero.
        A and B come from pinocchio's analytic ABA derivatives."""
        pm = self.pm
        nv = pm.nv
        x, u0 = self.equilibrium(q)
        S = np.zeros((nv, 3))
        S[list(pm.enc), [0, 1, 2]] = 1.0
        lin = self._lin
        Kq, Bv = lin[:, :nv], lin[:, nv:]
        v = np.zeros(nv)
        Q = S @ u0 - Kq @ x
        da_dq, da_dv, minv = pin.computeABADerivatives(self._model, self._data, x, v, Q)
        minv = np.triu(minv) + np.triu(minv, 1).T
        A21 = da_dq - minv @ Kq
        A22 = da_dv - minv @ Bv
        free = [r for r in range(nv) if r not in {pm.enc[j] for j in locked}]
        if len(free) < nv:
            # M dq'' + D dq' + K dq = S du; keep the free coordinates, the others held at 0
            M = pin.crba(self._model, self._data, x)
            M = np.triu(M) + np.triu(M, 1).T
            Kt, Dt = -M @ A21, -M @ A22
            ix = np.ix_(free, free)
            Mr_inv = np.linalg.inv(M[ix])
            A21, A22 = -Mr_inv @ Kt[ix], -Mr_inv @ Dt[ix]
            Bu = Mr_inv @ S[free]
            S = S[free]
        else:
            Bu = minv @ S
        n = len(free)
        A = np.zeros((2 * n, 2 * n))
        A[:n, n:] = np.eye(n)
        A[n:, :n] = A21
        A[n:, n:] = A22
        B = np.zeros((2 * n, 3))
        B[n:] = Bu
        C = np.zeros((3, 2 * n))
        C[:, :n] = S.T
        D = np.zeros((3, 3))
        return A, B, C, D

    def frf(self, q, f_hz, delay: bool = False, locked=()) -> np.ndarray:
        """FRF of the linearisation at q: G[f, i_out, j_in] from motor torque j to encoder
        angle i [rad/(N·m)] at frequencies f_hz. ``delay``: times exp(-j w d Ts)."""
        A, B, C, D = self.linearize(q, locked)
        return frf_from_ss(A, B, C, D, f_hz, self._delay * self.Ts if delay else 0.0)


def _axpy(x, k, c):
    """[x_j + k_j c] for j < len(x): numpy's X + (K c) elementwise, in Python floats."""
    return [xj + kj * c for xj, kj in zip(x, k)]


def _axpy8(x, k, c):
    x0, x1, x2, x3, x4, x5, x6, x7 = x
    return [x0 + k[0] * c, x1 + k[1] * c, x2 + k[2] * c, x3 + k[3] * c,
            x4 + k[4] * c, x5 + k[5] * c, x6 + k[6] * c, x7 + k[7] * c]


def _axpy6(x, k, c):
    x0, x1, x2, x3, x4, x5 = x
    return [x0 + k[0] * c, x1 + k[1] * c, x2 + k[2] * c, x3 + k[3] * c,
            x4 + k[4] * c, x5 + k[5] * c]


_AXPY = {8: _axpy8, 6: _axpy6}  # unrolled for nv = 4 (column twist) and 3 (rigid)


def _tip_closed_form(dh, link):
    """Tip position (docs/method.md §2.3) and the unit direction d p / d theta_3 / a3."""
    a2, a3, d1, o = dh
    c1, s1 = math.cos(link[0]), math.sin(link[0])
    t23 = link[1] + link[2]
    c23, s23 = math.cos(t23), math.sin(t23)
    rho = a3 * c23 + a2 * math.cos(link[1])
    return (c1 * rho + o * s1, s1 * rho - o * c1, a3 * s23 + a2 * math.sin(link[1]) + d1,
            -c1 * s23, -s1 * s23, c23)


def _solve_sub(W, rhs, idx):
    """Solve W[idx, idx] y = rhs (len(idx) = 1..3) by explicit formulas."""
    n = len(idx)
    if n == 1:
        i = idx[0]
        return (rhs[0] / W[i][i],)
    if n == 2:
        i, j = idx
        a, b, d = W[i][i], W[i][j], W[j][j]
        det = a * d - b * b
        return ((d * rhs[0] - b * rhs[1]) / det, (a * rhs[1] - b * rhs[0]) / det)
    (a, b, c), (_, d, e), (_, _, f) = W
    A11, A12, A13 = d * f - e * e, c * e - b * f, b * e - c * d
    A22, A23, A33 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * A11 + b * A12 + c * A13
    r0, r1, r2 = rhs
    return ((A11 * r0 + A12 * r1 + A13 * r2) / det,
            (A12 * r0 + A22 * r1 + A23 * r2) / det,
            (A13 * r0 + A23 * r1 + A33 * r2) / det)


def _friction_keep(W, f, ms, mk, u, st):
    """_friction_active_set's first iteration when it keeps the classification st (one or two
    joints sticking, every sliding one with f != 0): the same operations in the same order, so
    the same lam (a list) bit for bit; None when the classification does not hold."""
    lam = [0.0, 0.0, 0.0]
    sig = [0.0, 0.0, 0.0]
    for i in range(3):
        if not st[i]:
            fi = f[i]
            if fi == 0.0:
                return None  # the active set would make it stick
            s = 1.0 if fi > 0.0 else -1.0
            sig[i] = s
            lam[i] = s * (mk[i] if s * u[i] > 0.0 else ms[i])
    l0, l1, l2 = lam
    if st[0] + st[1] + st[2] == 1:
        i = 0 if st[0] else (1 if st[1] else 2)
        Wi = W[i]
        y = (f[i] - Wi[0] * l0 - Wi[1] * l1 - Wi[2] * l2) / Wi[i]
        if abs(y) > ms[i]:
            return None
        lam[i] = y
    else:
        i, j = (1, 2) if not st[0] else ((0, 2) if not st[1] else (0, 1))
        Wi, Wj = W[i], W[j]
        ri = f[i] - Wi[0] * l0 - Wi[1] * l1 - Wi[2] * l2
        rj = f[j] - Wj[0] * l0 - Wj[1] * l1 - Wj[2] * l2
        a, b, d = Wi[i], Wi[j], Wj[j]
        det = a * d - b * b
        yi, yj = (d * ri - b * rj) / det, (a * rj - b * ri) / det
        if abs(yi) > ms[i] or abs(yj) > ms[j]:
            return None
        lam[i], lam[j] = yi, yj
    l0, l1, l2 = lam
    for i in range(3):
        if not st[i]:
            Wi = W[i]
            if (f[i] - Wi[0] * l0 - Wi[1] * l1 - Wi[2] * l2) * sig[i] < 0.0:
                return None
    return lam

def _friction_active_set(W, f, ms, mk, u, stuck_prev, max_iter=8):
    """Exact friction impulses for three joints (see Plant._friction_impulse): iterate the
    stick/slip classification until consistent. Returns (lam, stuck) or (None, None)."""
    # start: previously sticking joints stick, the others slide in their free direction
    st = list(stuck_prev)
    sig = [0.0, 0.0, 0.0]
    for i in range(3):
        if f[i] == 0.0:
            st[i] = True
        elif not st[i]:
            sig[i] = 1.0 if f[i] > 0.0 else -1.0
    W0, W1, W2 = W
    for _ in range(max_iter):
        lam = [0.0, 0.0, 0.0]
        S = []
        for i in range(3):
            if st[i]:
                S.append(i)
            else:
                lam[i] = sig[i] * (mk[i] if sig[i] * u[i] > 0.0 else ms[i])
        if S:
            l0, l1, l2 = lam
            rhs = [f[i] - W[i][0] * l0 - W[i][1] * l1 - W[i][2] * l2 for i in S]
            for i, yi in zip(S, _solve_sub(W, rhs, S)):
                lam[i] = yi
        l0, l1, l2 = lam
        changed = False
        for i in range(3):
            if st[i]:
                if abs(lam[i]) > ms[i]:
                    st[i] = False
                    sig[i] = 1.0 if lam[i] > 0.0 else -1.0
                    changed = True
            else:
                Wi = W[i]
                if (f[i] - Wi[0] * l0 - Wi[1] * l1 - Wi[2] * l2) * sig[i] < 0.0:
                    st[i] = True
                    changed = True
        if not changed:
            return lam, st
    return None, None


def _friction_pgs(W, f, ms, mk, u, lam0, max_iter=200, tol=1e-14):
    """Projected Gauss-Seidel fallback for the same problem. Returns (lam, stuck, iterations)."""
    lam = list(lam0)
    st = [False, False, False]
    it = 0
    for it in range(1, max_iter + 1):
        dl = 0.0
        for i in range(3):
            c = f[i] - sum(W[i][j] * lam[j] for j in range(3) if j != i)
            wii = W[i][i]
            if abs(c) <= wii * ms[i]:
                n = c / wii
                st[i] = True
            else:
                mu = mk[i] if c * u[i] > 0.0 else ms[i]
                n = mu if c > 0.0 else -mu
                st[i] = False
            dl = max(dl, abs(n - lam[i]))
            lam[i] = n
        if dl <= tol:
            break
    return lam, st, it


def frf_from_ss(A, B, C, D, f_hz, delay_s: float = 0.0) -> np.ndarray:
    """G(j w) = C (j w I - A)^-1 B + D at f_hz, times exp(-j w delay_s); shape (nf, ny, nu)."""
    w = 2 * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
    n = A.shape[0]
    sI_A = 1j * w[:, None, None] * np.eye(n) - A
    X = np.linalg.solve(sI_A, np.broadcast_to(B, (len(w),) + B.shape))
    G = C @ X + D
    if delay_s:
        G = G * np.exp(-1j * w * delay_s)[:, None, None]
    return G


def linearize(q, cfg: PlantConfig | None = None, locked=()):
    """(A, B, C, D) of the plant (cfg, default the packaged config) about posture q; see
    Plant.linearize."""
    return Plant(cfg, seed=0).linearize(q, locked)


def frf(q, f_hz, cfg: PlantConfig | None = None, delay: bool = False, locked=()) -> np.ndarray:
    """Plant FRF G[f, i_out, j_in] (motor torque j -> encoder angle i) at posture q."""
    return Plant(cfg, seed=0).frf(q, f_hz, delay, locked)
