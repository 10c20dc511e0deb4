"""Homing state machine: identical initial conditions for every trial (SPEC §4.3).

Incremental encoders read an arbitrary value at power-up. Homing finds the absolute
angle from the base sensors and the encoder Z-pulses, then drives the arm to the home
pose. All in encoder coordinates (what the encoders report), torque-level control
without a model, as in the source:

1. ``search_sensor``: every joint whose sensor has not fired moves in the negative
   direction at a constant speed under PD; a joint stops (its reference freezes at the
   angle where its sensor fired) on detection. Sensors 2 and 3 can only see their link
   while link 1 is at its sensor, so they may need up to a turn after link 1 arrives.
   ``hold_sensor``: PID holds the detection angles until ‖e‖ < tol.
2. ``search_z``: negative again until each joint's next Z-pulse; the encoder angle
   latched at the pulse becomes the reference. ``hold_z``: PID until ‖e‖ < tol.
3. ``move_home``: cosine joint profile over ``move_time`` to z + δθ (the home pose, by
   construction of δθ); ``hold_home``: PID until ‖e‖ < tol; then ``done``.

At ``done`` the encoder offset is known: q_abs = q_enc + offset with
offset = home − (z_latch + δθ), where ``home`` is the absolute home pose.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

PHASES = ("idle", "search_sensor", "hold_sensor", "search_z", "hold_z", "move_home",
          "hold_home", "done", "failed")


class HomingError(ValueError):
    """A bad homing parameter; the message names it and the joint."""


def _vec3(name: str, v, positive: bool = False, nonneg: bool = False) -> np.ndarray:
    try:
        a = np.broadcast_to(np.asarray(v, dtype=float), (3,)).copy()
    except (TypeError, ValueError):
        raise HomingError(f"{name} must be a number or a list of 3 numbers, got {v!r}") from None
    for j in range(3):
        if not np.isfinite(a[j]):
            raise HomingError(f"{name} of joint {j + 1} must be finite, got {a[j]}")
        if positive and not a[j] > 0:
            raise HomingError(f"{name} of joint {j + 1} must be > 0, got {a[j]}")
        if nonneg and a[j] < 0:
            raise HomingError(f"{name} of joint {j + 1} must be >= 0, got {a[j]}")
    return a


@dataclass
class HomingConfig:
    """Gains in torque units (N·m/rad, N·m·s/rad, N·m/(rad·s)), speeds rad/s, angles rad."""

    kp: np.ndarray = field(default_factory=lambda: np.array([130.0, 130.0, 50.0]))
    kd: np.ndarray = field(default_factory=lambda: np.array([2.0, 2.0, 0.7]))
    ki: np.ndarray = field(default_factory=lambda: np.array([175.0, 275.0, 175.0]))
    search_speed: np.ndarray = field(default_factory=lambda: np.array([0.3, 0.5, 0.5]))
    delta: np.ndarray = field(default_factory=lambda: np.zeros(3))  # δθ: home − Z-pulse angle
    home: np.ndarray = field(default_factory=lambda: np.array([0.0, -math.pi / 2, 0.0]))
    tol: float = 1e-5          # ‖e‖ [rad] that ends the final hold (at home)
    tol_search: float = 1e-3   # ‖e‖ [rad] that ends the holds at the sensor and the Z-pulse
    # (relaxed, as the source recommends: their precision does not matter, only the latched
    # Z-pulse angle and the final hold do)
    sequential: bool = True    # links 2, 3 start searching once link 1 is at its sensor
    # (their sensors cannot see them before; saves up to a turn of links 2 and 3)
    settle_samples: int = 20   # ‖e‖ < tol must hold this many consecutive samples
    move_time: float = 1.0     # cosine profile to home [s]
    hold_timeout: float = 10.0  # a hold phase longer than this fails homing [s]
    search_timeout: float = 60.0  # a search phase longer than this fails homing [s]
    tau_max: np.ndarray = field(default_factory=lambda: np.array([60.0, 30.0, 15.0]))
    # Least rate [N·m/s] at which the integral moves while e != 0 in the holds: Ki·e alone
    # is far too slow to cross a static-friction band when e is a few encoder counts.
    i_rate_min: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0]))
    i_limit: np.ndarray = field(default_factory=lambda: np.array([20.0, 25.0, 10.0]))  # |Ki ∫e| cap [N·m]

    @classmethod
    def from_dict(cls, d: dict) -> "HomingConfig":
        known = set(cls.__dataclass_fields__)
        bad = set(d) - known
        if bad:
            raise HomingError(f"unknown homing parameter(s) {sorted(bad)}; known: {sorted(known)}")
        c = cls(**{k: v for k, v in d.items()})
        c.validate()
        return c

    def validate(self) -> None:
        for name in ("kp", "ki", "search_speed", "tau_max"):
            setattr(self, name, _vec3(name, getattr(self, name), positive=True))
        for name in ("kd", "i_limit", "i_rate_min"):
            setattr(self, name, _vec3(name, getattr(self, name), nonneg=True))
        for name in ("delta", "home"):
            setattr(self, name, _vec3(name, getattr(self, name)))
        for name in ("tol", "tol_search", "move_time", "hold_timeout", "search_timeout"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise HomingError(f"{name} must be a finite number > 0, got {v!r}")
        if int(self.settle_samples) != self.settle_samples or self.settle_samples < 1:
            raise HomingError(f"settle_samples must be a whole number >= 1, got {self.settle_samples!r}")


class Homing:
    """Per-sample homing controller. ``step(k, q, qd, sensor, z_pulse, z_latch) -> tau``.

    q: encoder angles (3,), qd: estimated speeds (3,), sensor/z_pulse: (3,) bools,
    z_latch: (3,) encoder angle at the latest Z-pulse. ``phase`` names the current
    phase; ``offset`` is set at ``done``; ``reason`` says why at ``failed``.
    """

    def __init__(self, config: HomingConfig | None = None, Ts: float = 1e-3):
        self.cfg = config or HomingConfig()
        self.cfg.validate()
        self.Ts = float(Ts)
        self.reset()

    def reset(self) -> None:
        self.phase = "idle"
        self.offset = None
        self.reason = ""
        self.q_r = np.zeros(3)
        self.qd_r = np.zeros(3)
        self._integ = np.zeros(3)
        self._moving = np.zeros(3, dtype=bool)
        self._phase_k = 0
        self._settled = 0
        self._z_seen = np.zeros(3, dtype=bool)
        self._z_target = np.zeros(3)
        self._move_from = np.zeros(3)
        self._k = 0

    def start(self) -> None:
        """(Re)start homing from wherever the arm is; takes effect at the next step."""
        self.reset()
        self.phase = "start"

    @property
    def active(self) -> bool:
        """True while homing drives the arm (it keeps holding home at ``done``)."""
        return self.phase not in ("idle", "failed")

    def _enter(self, phase: str, k: int) -> None:
        self.phase = phase
        self._phase_k = k
        self._settled = 0

    def _elapsed(self, k: int) -> float:
        return (k - self._phase_k) * self.Ts

    def step(self, k: int, q, qd, sensor, z_pulse, z_latch) -> np.ndarray:
        c = self.cfg
        q = np.asarray(q, dtype=float)
        if self.phase in ("idle", "failed"):
            return np.zeros(3)
        if self.phase == "start":
            self.q_r = q.copy()
            self.qd_r = np.zeros(3)
            self._integ[:] = 0.0
            self._moving[:] = True
            self._enter("search_sensor", k)
        ph = self.phase
        if ph == "search_sensor":
            hit = self._moving & np.asarray(sensor, dtype=bool)
            self.q_r[hit] = q[hit]  # stop where the sensor fired
            self._moving &= ~hit
            if not self._moving.any():
                self._integ[:] = 0.0
                self._enter("hold_sensor", k)
            elif self._elapsed(k) > c.search_timeout:
                return self._fail(k, "no sensor detection for joint(s) "
                                  + ", ".join(str(j + 1) for j in np.flatnonzero(self._moving))
                                  + f" within {c.search_timeout} s")
        elif ph == "search_z":
            hit = self._moving & np.asarray(z_pulse, dtype=bool)
            zl = np.asarray(z_latch, dtype=float)
            self.q_r[hit] = zl[hit]  # the exact (latched) pulse angle
            self._z_target[hit] = zl[hit]
            self._moving &= ~hit
            if not self._moving.any():
                self._integ[:] = 0.0
                self._enter("hold_z", k)
            elif self._elapsed(k) > c.search_timeout:
                return self._fail(k, "no Z-pulse for joint(s) "
                                  + ", ".join(str(j + 1) for j in np.flatnonzero(self._moving))
                                  + f" within {c.search_timeout} s")
        elif ph == "move_home":
            s = min(self._elapsed(k) / c.move_time, 1.0)
            goal = self._z_target + c.delta
            span = goal - self._move_from
            # cosine (cycloidal) profile: zero speed and acceleration at both ends
            self.q_r = self._move_from + span * (s - math.sin(2 * math.pi * s) / (2 * math.pi))
            self.qd_r = span * (1 - math.cos(2 * math.pi * s)) / c.move_time
            if s >= 1.0:
                self.qd_r = np.zeros(3)
                self._integ[:] = 0.0
                self._enter("hold_home", k)
        # moving joints follow a negative ramp
        if ph in ("search_sensor", "search_z"):
            going = self._moving.copy()
            if ph == "search_sensor" and c.sequential and self._moving[0]:
                going[1:] = False  # links 2, 3 wait for link 1 at its sensor
            self.qd_r = np.where(going, -c.search_speed, 0.0)
            self.q_r = self.q_r + self.qd_r * self.Ts
        e = self.q_r - q
        ed = self.qd_r - np.asarray(qd, dtype=float)
        pid = ph in ("hold_sensor", "hold_z", "hold_home", "move_home", "done")  # done: keep holding
        if pid:
            rate = c.ki * e
            rate = np.where(np.abs(rate) < c.i_rate_min, c.i_rate_min * np.sign(e), rate)
            self._integ = np.clip(self._integ + rate * self.Ts, -c.i_limit, c.i_limit)
        tau = c.kp * e + c.kd * ed + (self._integ if pid else 0.0)
        if ph in ("hold_sensor", "hold_z", "hold_home"):
            tol = c.tol if ph == "hold_home" else c.tol_search
            self._settled = self._settled + 1 if np.linalg.norm(e) < tol else 0
            if self._settled >= c.settle_samples:
                if ph == "hold_sensor":
                    self._moving[:] = True
                    self._enter("search_z", k)
                elif ph == "hold_z":
                    self._move_from = self.q_r.copy()
                    self._enter("move_home", k)
                else:
                    self.offset = c.home - (self._z_target + c.delta)
                    self._enter("done", k)
            elif self._elapsed(k) > c.hold_timeout:
                return self._fail(k, f"{ph}: ‖e‖ = {np.linalg.norm(e):.3g} rad did not settle below "
                                  f"{tol} rad within {c.hold_timeout} s")
        return np.clip(tau, -c.tau_max, c.tau_max)

    def _fail(self, k: int, reason: str) -> np.ndarray:
        self.reason = reason
        self._enter("failed", k)
        return np.zeros(3)
