"""Homing state machine: identical initial conditions for every trial (docs/method.md §5.3).

Incremental encoders read an arbitrary value at power-up. Homing finds the absolute
angle from the base sensors and the encoder Z-pulses, then drives the arm to the home
pose. All in encoder coordinates (what the encoders report), torque-level control
without a model, as in the source:

1. ``search_sensor``: link 1 moves in the negative direction at ``search_speed`` under PD
   until its sensor fires and stops there (its reference freezes at the detection angle).
   Sensors 2 and 3 only see their link while link 1 is at its sensor, so links 2 and 3
   start their negative search once link 1 has settled there (``sequential``; they may
   need up to a turn). ``hold_sensor``: PID holds the detection angles until ‖e‖ <
   ``tol_search`` at rest.
2. ``search_z``: negative again until each joint's next Z-pulse; the encoder angle
   latched at the pulse becomes the reference. ``hold_z``: PID until ‖e‖ < ``tol_z`` at
   rest.
3. ``move_home``: cosine joint profile over ``move_time`` from where the joints stand to
   z + δ (the home pose, by construction of δ); ``hold_home``: precision hold until
   ‖e‖ < ``tol`` for ``settle_samples``; then ``done``, which keeps holding (same law).

At ``done`` the encoder offset is known: q_abs = q_enc + offset with
offset = home − (z_latch + δ), ``home`` the absolute home pose (mod 2π: the joints turn
without limit). The encoder reading and the Z-pulse latch are quantised on the same count
grid, so zero counts of error leaves |q_motor − home| < 1 count on every joint; joint 1's
link angle also carries the column twist (the ~28 Hz mode rings for a few tenths of a
second after the last micro-step; the motor-side encoder cannot see it).

Why the final hold is not a plain PID (measured on rrr_sim's plant; bench/bench_homing.py)
----------------------------------------------------------------------------------------
The joints have Coulomb + Stribeck static friction with exact sticking (f_s ≈ 1.9 / 1.0 /
0.46 N·m, f_c ≈ 1.35 / 0.72 / 0.34 N·m) and, at the hanging home pose, almost no gravity
load. A stuck joint a few counts (1 count = 1e-5 rad) from its target sees kp·e ≈ 0.01 N·m
per count, so only the integral can move it, and a PID fails in two ways:

- with the source's gains the integral rate ki·e is ~1e-3 N·m/s at a few counts: minutes
  to cross the stiction band (and after an overshoot the whole 2 f_s band back);
- once the joint breaks away the torque is f_s while friction drops towards f_c: the
  surplus accelerates it until the PD reacts, three samples later at best (the two-sample
  delay). Stiffer gains shrink the jump to ~1–8 counts but it never lands reliably on
  one count: the arm hunts.

So the precision phases use stiff gains (``kp_hold``, ``kd_hold``, ``ki_hold``) and, in
``hold_home`` and ``done``, an integral that handles stick-slip explicitly, per joint:

- at rest: the count has not changed for ``stick_samples`` samples. At rest with e ≠ 0 the
  integral ramps toward the target at no less than ``i_rate_min`` — slow enough that the
  breakaway moves the joint less than about a count before the release below acts (past
  f_s a torque ramp r moves it ∝ r t³; 1–2 N·m/s gives 0.4–1.3 counts) — or at
  ``i_rate_fast`` while the breakaway torque in that direction is still unknown.
- breakaway release: the total torque at each breakaway is remembered per direction.
  Once the joint has covered ``release_ratio`` of its error (for 1–2 counts: at the first
  count; always on arriving at the target count) the integral drops to the brake level —
  the centre of the learned band (the load torque) once both breakaways are known, else
  ``brake_drop`` below the breakaway torque — so friction stops it at once instead of the
  surplus driving it on. A sliding joint's integral is frozen while it approaches.
- preload: when the joint comes to rest short of the target, the integral jumps to the
  remembered breakaway torque minus ``preload_margin``: the next micro-step comes after
  margin / i_rate_min instead of a ramp across the band; after an overshoot the same rule
  jumps across the band once that side's breakaway is known (mirroring).
- approach from one side: the cosine move ends with the joints lagging (friction opposes
  the motion) and the integral loaded on that side; micro-steps of up to about a count in
  the same direction seldom jump over the target count, and an overshoot is handled by
  the same rules from the other side.
- pulse mode (``pulse_amp`` > 0, for no_rod's joint 3 via ``for_load``): a joint so light
  that friction's Stribeck drop runs it away within the reaction time jumps ~100 counts
  per breakaway whatever the ramp; instead it is held at the brake level and every
  ``stick_samples`` gets one sample of torque at the breakaway torque plus an excess that
  tracks the threshold (lowered after a pulse that moved it, raised after one that did
  not): the pulse, not the reaction time, limits the step.
- settle with hysteresis: ‖e‖ < ``tol`` = half a count (the 1e-5 rad of docs/method.md §5.3 on 1e-5-rad counts
  means zero counts; half a count keeps a one-count error out under float rounding) for
  ``settle_samples`` consecutive samples.

Measured (bench/bench_homing.py, 20 seeds, start anywhere, random encoder offsets, all
plant effects on): all done, zero counts at done, true motor angles within 9.1e-6 rad of
home, link angles within 2.1e-5 rad (the twist; 1.3e-5 rad 0.5 s later); 0.41 s mean in
hold_home; 6.1 s mean, 8.7 s max in all; also with two samples of extra delay and 10 %
of the commands missed (tests/unit/test_homing.py). Without release and preload (a PID with a least integral rate) no seed
settled within hold_timeout. rod_payload homes with the same parameters, no_rod with
joint 3 from NO_ROD_JOINT3 (``for_load``). The plant's friction (plant.yaml) is left as it is: about 3 %
of the motor torques is plausible for direct-drive motors with bearings and slip rings,
and the controller copes with it.

The searches keep the source's K_p and K_i; its K_d (ζ ≈ 0.16 on joint 1) rang for about
a second at every stop at the faster search speeds the source recommends, so K_d is
raised (joint 1 to about critical damping; joints 2, 3 less: their coupled mode, with
0.03 kg·m² of inertia, must stay stable with one or two samples of extra delay, as a
real-time loop that misses its slot adds). Their holds need no precision (relaxed ``tol_search``,
``tol_z``, as the source recommends): only the latched Z-pulse angle and the final hold
matter. Gravity is not used to pick the directions of links 2 and 3: their hint (the
holding torque's sign) is ambiguous inside the friction band and near the top, link 3's
needs link 2 at its sensor first (serialising the two searches), and at 2 rad/s a whole
turn takes 3 s; see config/homing_node.yaml.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from rrr_common.protocol import LOAD_CASES, Schedule, Ts

PHASES = ("idle", "search_sensor", "hold_sensor", "search_z", "hold_z", "move_home",
          "hold_home", "done", "failed")
PHASE_INDEX = {name: i for i, name in enumerate(PHASES)}

_SEARCH_GAINS = ("search_sensor", "hold_sensor", "search_z", "hold_z")

HANDOVER_WAIT = 250
"""[samples] Lock-step hand-over: homing, holding home, answers samples up to this many
before a trial's k0 (from /trial) and then waits for the runner's schedule entry for the
trial (a k_from in (k, k0]) before it answers the next one: the plant waits with it. The
runner's time for /trial -> accepted -> /schedule is then no longer start_delay x hold_pace of
wall time (0.5 s at the defaults, which two CPU hogs could use up) but bounded by
homing_node's handover_timeout. Larger than the runner's guard (the samples before k0 at
which a schedule entry is too late to publish; rrr_bringup.trial.GUARD_MAX)."""


TRIAL_WAIT = 50
"""[samples] Lock-step hand-over, first half: once done, homing answers this many samples
and then, if a trial runner has said on /trial/status that it waits for this done
("awaiting_homing" with the sample ``after`` which the done must follow), waits for that
trial's /trial before it answers the next one. The runner's k0 = k_done + start_delay is
then met however long it takes to see the done (before: start_delay/2 x hold_pace of wall
time, 0.25 s, which a loaded machine used up, and the trial took a later, non-reproducible
k0). Bounded by homing_node's handover_timeout; the runner needs start_delay above
2 (TRIAL_WAIT + 1) and above TRIAL_WAIT + HANDOVER_WAIT (:func:`start_delay_problem`)."""


def trial_pending(k: int, k_done: int | None, awaited_after: int | None) -> bool:
    """True if homing, done since sample ``k_done`` and holding home at sample ``k``, must
    wait for a trial's /trial before answering it: a runner waits for a done after sample
    ``awaited_after`` (None: nobody waits), this done is such, and ``k`` is TRIAL_WAIT or
    more samples past it."""
    if awaited_after is None or k_done is None or k_done <= awaited_after:
        return False
    return k >= k_done + TRIAL_WAIT


def start_delay_problem(start_delay: int) -> str | None:
    """Why a trial runner's start_delay (k0 = k_done + start_delay) is too short for the
    lock-step hand-over (homing waits TRIAL_WAIT samples after done for the /trial, then
    HANDOVER_WAIT before k0 for the schedule entry; the runner calls a trial late when the
    plant is past k0 - start_delay/2), or None."""
    need = max(2 * (TRIAL_WAIT + 1), TRIAL_WAIT + HANDOVER_WAIT) + 1
    if start_delay < need:
        return (f"start_delay = {start_delay} samples is too short for the lock-step hand-over:"
                f" at least {need} (homing waits {TRIAL_WAIT} samples after done for the "
                f"/trial and {HANDOVER_WAIT} before k0 for the schedule entry)")
    return None


def handover_pending(k: int, trial_k0: int | None, schedule: Schedule) -> bool:
    """True if homing, holding home at sample ``k``, must wait before answering it: a
    trial starts at ``trial_k0`` within HANDOVER_WAIT samples, and ``schedule`` has no
    entry with k < k_from <= trial_k0 yet."""
    if trial_k0 is None or not trial_k0 - HANDOVER_WAIT <= k < trial_k0:
        return False
    return not schedule.has_entry_between(k, trial_k0)

# Joint 3 without its rod (load no_rod) is the bare rotor, 1.2e-3 kg·m² instead of 0.071:
# the rod gains are unstable with the 2-sample delay (kd/J ≈ 3000 rad/s), and friction's
# Stribeck drop (f_s − f_c ≈ 0.12 N·m) accelerates the rotor at ~100 rad/s² within the
# 3-sample reaction, so a breakaway jumps ~100 counts whatever the ramp: pulse mode.
# Gains for J = 1.2e-3: crossover ~150 rad/s, damping ~0.4 (bench/bench_homing.py).
NO_ROD_JOINT3 = {"kp": 25.0, "kd": 0.15, "kp_hold": 30.0, "kd_hold": 0.15, "ki_hold": 300.0,
                 "pulse_amp": 0.01}
LOADS = ("", *LOAD_CASES)  # "": the parameters as given
_STICK = ("hold_home", "done")  # stick-slip aware integral


class HomingError(ValueError):
    """A bad homing parameter; the message names it (``name``) and the joint."""

    def __init__(self, name: str, problem: str):
        self.name = name
        self.problem = problem
        super().__init__(f"{name} {problem}")


def _v3(*x: float, doc: str):
    """A per-joint field: its default and its description (homing_node's parameter's)."""
    return field(default_factory=lambda: np.array(x, dtype=float), metadata={"doc": doc})


def _f(default, doc: str):
    """A scalar field: its default and its description (homing_node's parameter's)."""
    return field(default=default, metadata={"doc": doc})


@dataclass
class HomingConfig:
    """Homing parameters: the one home of their defaults and descriptions (homing_node
    declares each field as a ROS parameter from them; config/homing_node.yaml, the user's file
    with the reasons for each value, must hold the same: a unit test). Gains in torque
    units."""

    # --- search phases ---
    kp: np.ndarray = _v3(130.0, 130.0, 50.0,
                         doc="search phases: proportional gain per joint [N·m/rad] (source: 130, "
                             "130, 50)")
    kd: np.ndarray = _v3(12.0, 8.0, 2.0,
                         doc="search phases: derivative gain per joint [N·m·s/rad] (source: 2, 2,"
                             " 0.7)")
    ki: np.ndarray = _v3(175.0, 275.0, 175.0,
                         doc="search phases: integral gain per joint [N·m/(rad·s)] (source: 175, "
                             "275, 175)")
    search_speed: np.ndarray = _v3(2.0, 2.0, 2.0,
                                   doc="speed of the negative searches per joint [rad/s]")
    search_accel: np.ndarray = _v3(10.0, 10.0, 10.0,
                                   doc="acceleration to the search speed per joint [rad/s²]")
    sequential: bool = _f(True, "links 2, 3 start searching once link 1 is at its sensor")
    gate_tol: float = _f(0.01,
                         "|e1| [rad] (and |qd1| < 10·gate_tol rad/s) at which link 1 counts as at"
                         " its sensor")
    i_rate_search: np.ndarray = _v3(5.0, 5.0, 2.0,
                                    doc="least integral rate in search_sensor (stopped joints) "
                                        "and hold_sensor [N·m/s]")
    tol_search: float = _f(0.01,
                           "‖e‖ [rad] that ends hold_sensor (< 0.022: stay above the homing "
                           "Z-pulse)")
    tol_z: float = _f(0.03, "‖e‖ [rad] that ends hold_z (move_home starts where the joints stand)")
    v_rest: float = _f(0.05, "‖qd‖ [rad/s] below which hold_sensor and hold_z count as at rest")
    settle_search: int = _f(20, "samples that hold_sensor, hold_z criteria must hold in a row")
    search_timeout: float = _f(20.0, "a search phase longer than this fails homing [s]")
    # --- geometry ---
    delta: np.ndarray = _v3(0.0437, 0.0281, 0.0619,
                            doc="δθ: home − homing Z-pulse angle per joint [rad] (robot "
                                "calibration)")
    home: np.ndarray = _v3(0.0, -math.pi / 2, 0.0,
                           doc="absolute home pose [rad] (docs/method.md §5.3: 0, −π/2, 0)")
    encoder_resolution: np.ndarray = _v3(1e-5, 1e-5, 1e-5,
                                         doc="encoder count per joint [rad] (as "
                                             "controller_node's)")
    # --- precision phases ---
    kp_hold: np.ndarray = _v3(1000.0, 1000.0, 400.0,
                              doc="precision phases (move_home, hold_home, done): proportional "
                                  "gain [N·m/rad]")
    kd_hold: np.ndarray = _v3(20.0, 8.0, 2.0, doc="precision phases: derivative gain [N·m·s/rad]")
    ki_hold: np.ndarray = _v3(10000.0, 10000.0, 4000.0,
                              doc="precision phases: integral gain [N·m/(rad·s)]")
    move_time: float = _f(0.5, "duration of the cosine move to home [s]")
    tol: float = _f(5e-6,
                    "‖e‖ [rad] that ends hold_home (half a count: zero counts, ‖e‖ < 1e-5 of docs/method.md §5.3)")
    settle_samples: int = _f(100, "samples that ‖e‖ < tol must hold in a row to reach done")
    hold_timeout: float = _f(10.0, "a hold phase longer than this fails homing [s]")
    i_rate_min: np.ndarray = _v3(2.0, 2.0, 1.0,
                                 doc="least integral rate at rest toward a known breakaway "
                                     "[N·m/s] (sub-count micro-steps)")
    i_rate_fast: np.ndarray = _v3(10.0, 10.0, 5.0,
                                  doc="integral rate at rest while the breakaway torque in that "
                                      "direction is unknown [N·m/s]")
    stick_samples: int = _f(10, "samples without a count change after which a joint is at rest")
    preload_margin: np.ndarray = _v3(0.08, 0.05, 0.03,
                                     doc="preload: the integral jumps to the breakaway torque "
                                         "minus this [N·m]")
    release_ratio: float = _f(0.5, "release the breakaway torque after this fraction of the error")
    brake_drop: np.ndarray = _v3(1.2, 0.8, 0.3,
                                 doc="release level below the breakaway torque until the stiction"
                                     " band is learned [N·m] (about the Coulomb friction)")
    pulse_amp: np.ndarray = _v3(0.0, 0.0, 0.0,
                                doc="pulse mode per joint (0 = off): at rest near the target, "
                                    "one-sample torque pulses this far [N·m] above the breakaway "
                                    "torque (adapted) instead of a ramp: for a joint so light "
                                    "that friction's Stribeck drop runs it away within the "
                                    "reaction time (no rod on link 3)")
    release: bool = _f(True, "breakaway release on (off: plain ramp, for comparison)")
    preload: bool = _f(True, "preload on (off: ramp from the hold torque, for comparison)")
    # --- limits ---
    tau_max: np.ndarray = _v3(60.0, 30.0, 15.0, doc="torque limit per joint [N·m]")
    i_limit: np.ndarray = _v3(20.0, 25.0, 10.0, doc="limit of the integral term per joint [N·m]")

    @classmethod
    def from_dict(cls, d: dict) -> "HomingConfig":
        known = {f.name for f in fields(cls)}
        bad = sorted(set(d) - known)
        if bad:
            raise HomingError(bad[0], f"is not a homing parameter (known: {sorted(known)})")
        c = cls(**d)
        c.validate()
        return c

    def for_load(self, load: str) -> "HomingConfig":
        """This config for a load case: ``no_rod`` takes joint 3's gains and pulse mode
        from NO_ROD_JOINT3; "", ``rod``, ``rod_payload`` leave it as it is."""
        if load not in LOADS:
            raise HomingError("load", f"must be one of {list(LOADS)}, got {load!r}")
        d = self.to_dict()
        if load == "no_rod":
            for name, v in NO_ROD_JOINT3.items():
                d[name] = list(d[name])
                d[name][2] = v
        return HomingConfig.from_dict(d)

    def to_dict(self) -> dict:
        """Plain values (lists for vectors), as in config/homing_node.yaml."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    def validate(self) -> None:
        """Normalise and check every field; HomingError names the field and joint."""
        for f in fields(self):
            name, v = f.name, getattr(self, f.name)
            kind = _KINDS[name]
            if kind in ("pos3", "nonneg3", "any3"):
                setattr(self, name, _vec3(name, v, kind))
            elif kind in ("pos", "ratio"):
                if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                        or not math.isfinite(v) or not v > 0 or (kind == "ratio" and v > 1):
                    rule = "in (0, 1]" if kind == "ratio" else "> 0"
                    raise HomingError(name, f"must be a finite number {rule}, got {v!r}")
                setattr(self, name, float(v))
            elif kind == "count":
                if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                        or not math.isfinite(v) or int(v) != v or v < 1:
                    raise HomingError(name, f"must be a whole number >= 1, got {v!r}")
                setattr(self, name, int(v))
            elif kind == "bool":
                if not isinstance(v, (bool, np.bool_)):
                    raise HomingError(name, f"must be true or false, got {v!r}")
                setattr(self, name, bool(v))
        count = self.encoder_resolution.min()
        if self.tol >= count:
            raise HomingError("tol", f"must be below one encoder count ({count:g} rad): the "
                              f"final hold ends at zero counts, got {self.tol!r}")


DESCRIPTIONS = {f.name: f.metadata["doc"] for f in fields(HomingConfig)}
"""What each HomingConfig field means (homing_node's parameter descriptions)."""


_KINDS = {
    "kp": "pos3", "kd": "nonneg3", "ki": "pos3", "search_speed": "pos3",
    "search_accel": "pos3", "sequential": "bool", "gate_tol": "pos",
    "i_rate_search": "nonneg3", "tol_search": "pos", "tol_z": "pos", "v_rest": "pos",
    "settle_search": "count", "search_timeout": "pos", "delta": "any3", "home": "any3",
    "encoder_resolution": "pos3", "kp_hold": "pos3", "kd_hold": "nonneg3", "ki_hold": "pos3",
    "move_time": "pos", "tol": "pos", "settle_samples": "count", "hold_timeout": "pos",
    "i_rate_min": "pos3", "i_rate_fast": "pos3", "stick_samples": "count",
    "preload_margin": "nonneg3", "release_ratio": "ratio", "brake_drop": "nonneg3",
    "release": "bool", "preload": "bool", "tau_max": "pos3", "i_limit": "nonneg3",
    "pulse_amp": "nonneg3",
}


def _vec3(name: str, v, kind: str) -> np.ndarray:
    if isinstance(v, (bool, np.bool_, str)):
        raise HomingError(name, f"must be a number or a list of 3 numbers, got {v!r}")
    try:
        a = np.broadcast_to(np.asarray(v, dtype=float), (3,)).copy()
    except (TypeError, ValueError):
        raise HomingError(name, f"must be a number or a list of 3 numbers, got {v!r}") from None
    for j in range(3):
        if not np.isfinite(a[j]):
            raise HomingError(name, f"of joint {j + 1} must be finite, got {a[j]}")
        if kind == "pos3" and not a[j] > 0:
            raise HomingError(name, f"of joint {j + 1} must be > 0, got {a[j]}")
        if kind == "nonneg3" and a[j] < 0:
            raise HomingError(name, f"of joint {j + 1} must be >= 0, got {a[j]}")
    return a


class Homing:
    """Per-sample homing controller. ``step(k, q, qd, sensor, z_pulse, z_latch) -> tau``.

    q: encoder angles (3,), qd: estimated speeds (3,), sensor/z_pulse: (3,) bools,
    z_latch: (3,) encoder angle at the latest Z-pulse. ``phase`` names the current
    phase (``phase_index`` its index in PHASES); ``offset`` is set at ``done``;
    ``reason`` says why at ``failed``. ``start()`` (re)starts from wherever the arm is.
    """

    def __init__(self, config: HomingConfig | None = None, Ts: float = Ts):
        self.cfg = config if config is not None else HomingConfig()
        self.cfg.validate()
        self.Ts = float(Ts)
        self.reset()

    def reset(self) -> None:
        """Back to ``idle`` (no torque), everything learned forgotten."""
        self.phase = "idle"
        self.offset = None
        self.reason = ""
        self.k_phase = 0           # sample at which the current phase began
        self.q_r = np.zeros(3)
        self.qd_r = np.zeros(3)
        self.integ = np.zeros(3)   # integral term [N·m]
        self._moving = np.zeros(3, dtype=bool)
        self._settled = 0
        self._z_target = np.zeros(3)
        self._z_prev = np.full(3, math.nan)  # latched angles of the previous step
        self._move_from = np.zeros(3)
        self._link1_ready = False
        # stick-slip state per joint (Python floats: cheaper than numpy for 3 values)
        self._q_prev = [math.nan] * 3
        self._e_prev = [0.0, 0.0, 0.0]
        self._still = [0, 0, 0]      # samples since the count last changed
        self._last_dir = [0, 0, 0]   # direction of the last count change (+1 / -1)
        self._brk = [[math.nan, math.nan] for _ in range(3)]  # breakaway torque [−, +]
        self._release_at = [-1.0, -1.0, -1.0]  # |e| at which to release (-1: not armed)
        self.n_breakaways = [0, 0, 0]
        self._res = [float(r) for r in self.cfg.encoder_resolution]
        self._extra = np.zeros(3)            # one-sample pulse torque (pulse mode)
        self._pulsing = False
        self._pulse_k = [-1, -1, -1]         # sample of the last pulse
        self._pulse_moved = [False] * 3      # the joint moved since that pulse
        self._pulse_a = [float(a) for a in self.cfg.pulse_amp]  # adapted pulse excess

    def start(self) -> None:
        """(Re)start homing from wherever the arm is; takes effect at the next step."""
        self.reset()
        self.phase = "start"

    @property
    def active(self) -> bool:
        """True while homing drives the arm (it keeps holding home at ``done``)."""
        return self.phase not in ("idle", "failed")

    @property
    def phase_index(self) -> int:
        """Index of the phase in PHASES ("start" reports as search_sensor)."""
        return PHASE_INDEX.get(self.phase, PHASE_INDEX["search_sensor"])

    def _enter(self, phase: str, k: int) -> None:
        self.phase = phase
        self.k_phase = k
        self._settled = 0

    def _elapsed(self, k: int) -> float:
        return (k - self.k_phase) * self.Ts

    # ------------------------------------------------------------------------------ step
    def step(self, k: int, q, qd, sensor, z_pulse, z_latch) -> np.ndarray:
        """Torque (3,) [N·m] for sample k from this sample's measurements."""
        c = self.cfg
        if self.phase in ("idle", "failed"):
            return np.zeros(3)
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        if self.phase == "start":
            self.q_r = q.copy()
            self.qd_r = np.zeros(3)
            self.integ[:] = 0.0
            self._moving[:] = True
            self._link1_ready = not c.sequential
            self._enter("search_sensor", k)
        ph = self.phase
        if ph == "search_sensor":
            hit = self._moving & np.asarray(sensor, dtype=bool)
            if hit.any():
                self.q_r[hit] = q[hit]  # stop where the sensor fired
                self._moving &= ~hit
                if not self._moving.any():
                    self._enter("hold_sensor", k)
            if ph == self.phase and self._elapsed(k) > c.search_timeout:
                waiting = c.sequential and self._moving[0]
                return self._fail(k, "no sensor detection for joint(s) "
                                  + ("1 (links 2, 3 wait for link 1 at its sensor)" if waiting
                                     else _joints(self._moving))
                                  + f" within search_timeout = {c.search_timeout:g} s")
        elif ph == "search_z":
            # a pulse: its flag, or a new latched angle (a flag lost with a rejected sample)
            zl = np.asarray(z_latch, dtype=float)
            hit = self._moving & (np.asarray(z_pulse, dtype=bool)
                                  | ((zl != self._z_prev) & (zl == zl)))
            if hit.any():
                self.q_r[hit] = zl[hit]  # the exact (latched) pulse angle
                self._z_target[hit] = zl[hit]
                self._moving &= ~hit
                if not self._moving.any():
                    self._enter("hold_z", k)
            if ph == self.phase and self._elapsed(k) > c.search_timeout:
                return self._fail(k, "no Z-pulse for joint(s) " + _joints(self._moving)
                                  + f" within search_timeout = {c.search_timeout:g} s")
        elif ph == "move_home":
            s = min(self._elapsed(k) / c.move_time, 1.0)
            goal = self._z_target + c.delta
            span = goal - self._move_from
            # cosine (cycloidal) profile: zero speed and acceleration at both ends
            self.q_r = self._move_from + span * (s - math.sin(2 * math.pi * s) / (2 * math.pi))
            self.qd_r = span * ((1 - math.cos(2 * math.pi * s)) / c.move_time)
            if s >= 1.0:
                self.q_r = goal
                self.qd_r = np.zeros(3)
                self._enter("hold_home", k)
        if ph in ("search_sensor", "search_z"):  # moving joints follow a negative ramp
            going = self._moving.copy()
            if ph == "search_sensor" and c.sequential and not self._link1_ready:
                # links 2, 3 start once link 1 is at its sensor (their sensors are gated by
                # link 1): detected, near its detection angle and close to rest
                self._link1_ready = (not self._moving[0]
                                     and abs(self.q_r[0] - q[0]) < c.gate_tol
                                     and abs(qd[0]) < 10 * c.gate_tol)
                if not self._link1_ready:
                    going[1:] = False
            # speed ramped up at search_accel; stopped joints hold their detection angle
            self.qd_r = np.where(going, np.maximum(self.qd_r - c.search_accel * self.Ts,
                                                   -c.search_speed), 0.0)
            self.q_r = self.q_r + self.qd_r * self.Ts
        self._z_prev[:] = z_latch
        e = self.q_r - q
        if ph in _SEARCH_GAINS:
            kp, kd = c.kp, c.kd
            if ph != "search_z":  # search_z: PD only (every joint moves or just stopped)
                rate = c.ki * e
                if ph != "hold_z":  # least rate: cross the stiction band of the soft gains
                    rate = np.where(np.abs(rate) < c.i_rate_search,
                                    c.i_rate_search * np.sign(e), rate)
                if ph == "search_sensor":  # integral for the joints stopped at their sensor
                    rate[self._moving] = 0.0
                self._limit(self.integ + rate * self.Ts, c.i_limit, self.integ)
            self._track_rest(q, e)
        else:
            kp, kd = c.kp_hold, c.kd_hold
            if ph in _STICK:
                self._stick_slip(k, q, e)
            else:  # move_home
                self._limit(self.integ + c.ki_hold * e * self.Ts, c.i_limit, self.integ)
                self._track_rest(q, e)
        tau = kp * e + kd * (self.qd_r - qd) + self.integ
        if ph in _STICK and self._pulsing:
            tau += self._extra
        if ph in ("hold_sensor", "hold_z", "hold_home"):
            en = math.sqrt(float(e @ e))
            if ph == "hold_home":
                tol, n = c.tol, c.settle_samples
                ok = en < tol
            else:  # the search holds: close enough and at rest
                tol, n = (c.tol_search if ph == "hold_sensor" else c.tol_z), c.settle_search
                ok = en < tol and math.sqrt(float(qd @ qd)) < c.v_rest
            self._settled = self._settled + 1 if ok else 0
            if self._settled >= n:
                if ph == "hold_sensor":
                    self._moving[:] = True
                    self._enter("search_z", k)
                elif ph == "hold_z":
                    # start the move where the joints stand: no torque step at the switch
                    # to the stiff gains
                    self._move_from = q.copy()
                    self._enter("move_home", k)
                else:
                    self.offset = c.home - (self._z_target + c.delta)
                    self._enter("done", k)
            elif self._elapsed(k) > c.hold_timeout:
                return self._fail(k, f"{ph}: ‖e‖ = {en:.3g} rad did not settle below {tol:g} "
                                  f"rad within hold_timeout = {c.hold_timeout:g} s")
        return self._limit(tau, c.tau_max, tau)

    @staticmethod
    def _limit(x: np.ndarray, lim: np.ndarray, out: np.ndarray) -> np.ndarray:
        """x clipped to [-lim, lim] into out (np.clip's wrapper costs more than this)."""
        np.minimum(x, lim, out=out)
        return np.maximum(out, -lim, out=out)

    def _fail(self, k: int, reason: str) -> np.ndarray:
        self.reason = reason
        self._enter("failed", k)
        return np.zeros(3)

    # ------------------------------------------------------------------ stick-slip logic
    def _track_rest(self, q, e) -> None:
        """Keep the at-rest counters current outside the stick-slip phases."""
        for j in range(3):
            qj = float(q[j])
            qp = self._q_prev[j]
            if qj == qp:
                self._still[j] += 1
            else:
                if qp == qp:
                    self._last_dir[j] = 1 if qj > qp else -1
                self._still[j] = 0
            self._q_prev[j] = qj
            self._e_prev[j] = float(e[j])

    def _stick_slip(self, k: int, q, e) -> None:
        """Integral of hold_home and done: ramp while at rest, release after breakaway and
        on arrival, preload when at rest again; or pulses (see the module docstring)."""
        c = self.cfg
        Ts = self.Ts
        integ = self.integ
        extra = self._extra
        self._pulsing = False
        for j in range(3):
            extra[j] = 0.0
            amp0 = float(c.pulse_amp[j])
            qj = float(q[j])
            ej = float(e[j])
            ij = float(integ[j])
            half = 0.5 * self._res[j]
            brk = self._brk[j]
            ep = self._e_prev[j]
            qp = self._q_prev[j]
            if qj != qp:  # the count changed
                d = 1 if qj > qp else 0  # direction of the motion (index into brk)
                toward = abs(ep) >= half and (ep > 0.0) == (d == 1)
                pulsed = amp0 > 0.0 and self._pulse_k[j] >= 0
                if pulsed:
                    self._pulse_moved[j] = True
                elif self._still[j] >= c.stick_samples:  # breakaway from rest
                    brk[d] = float(c.kp_hold[j]) * ep + ij  # total torque that broke it loose
                    self.n_breakaways[j] += 1
                    # release once it has covered release_ratio of its error (an error of
                    # one or two counts: at the first count)
                    n = math.floor((1.0 - c.release_ratio) * abs(ep) / self._res[j] + 0.5)
                    self._release_at[j] = n * self._res[j] if toward else -1.0
                if c.release and toward and (abs(ej) < half
                                             or abs(ej) <= self._release_at[j] + half):
                    ij = self._brake_level(j, d, ij)  # friction stops it
                    self._release_at[j] = -1.0
                self._still[j] = 0
                self._last_dir[j] = 1 if d else -1
            else:
                self._still[j] += 1
                if (self._still[j] == c.stick_samples and c.preload and abs(ej) >= half
                        and not amp0 > 0.0):
                    # just came to rest short of the target: jump to just below the
                    # remembered breakaway torque of this direction
                    d = 1 if ej > 0.0 else 0
                    b = brk[d]
                    if b == b:
                        m = float(c.preload_margin[j])
                        kpe = float(c.kp_hold[j]) * ej
                        ij = max(ij, b - m - kpe) if d else min(ij, b + m - kpe)
            self._q_prev[j] = qj
            self._e_prev[j] = ej
            if abs(ej) >= half:
                d = 1 if ej > 0.0 else 0
                if amp0 > 0.0 and self._still[j] >= c.stick_samples and brk[d] == brk[d]:
                    # pulse mode: hold at the brake level; every stick_samples one sample at
                    # the breakaway torque + an excess that tracks the threshold (less
                    # after a pulse that moved the joint, more after one that did not)
                    pk = self._pulse_k[j]
                    if pk < 0 or k - pk >= c.stick_samples:
                        if pk >= 0:
                            a = self._pulse_a[j] + (-0.5 if self._pulse_moved[j] else 0.5) * amp0
                            self._pulse_a[j] = min(max(a, -4.0 * amp0), 8.0 * amp0)
                        ij = self._brake_level(j, d, ij)
                        kpe = float(c.kp_hold[j]) * ej
                        a = self._pulse_a[j]
                        extra[j] = (brk[d] + a if d else brk[d] - a) - kpe - ij
                        self._pulse_k[j] = k
                        self._pulse_moved[j] = False
                        self._pulsing = True
                    integ[j] = ij
                    continue
                rate = float(c.ki_hold[j]) * ej
                if self._still[j] >= c.stick_samples:  # at rest: ramp toward breakaway
                    known = brk[1 if ej > 0.0 else 0] == brk[1 if ej > 0.0 else 0]
                    least = float(c.i_rate_min[j] if known else c.i_rate_fast[j])
                    if abs(rate) < least:
                        rate = least if ej > 0.0 else -least
                elif self._last_dir[j] == (1 if ej > 0.0 else -1):
                    rate = 0.0  # sliding toward the target: no wind-up, the PD brakes
                lim = float(c.i_limit[j])
                ij = min(max(ij + rate * Ts, -lim), lim)
            integ[j] = ij

    def _brake_level(self, j: int, d: int, ij: float) -> float:
        """Integral that stops joint j sliding in direction d (1: +): the centre of the
        learned stiction band (the load torque) once both breakaway torques are known,
        else ``brake_drop`` below this direction's breakaway torque (or the integral)."""
        lo, hi = self._brk[j]
        if lo == lo and hi == hi and lo < hi:
            return 0.5 * (lo + hi)
        b = hi if d else lo
        if b != b:  # it crept here without a breakaway from rest
            b = ij
        drop = float(self.cfg.brake_drop[j])
        return b - drop if d else b + drop


def _joints(mask) -> str:
    return ", ".join(str(j + 1) for j in np.flatnonzero(mask))
