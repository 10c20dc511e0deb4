"""homing_node: the homing state machine (rrr_control.homing, docs/method.md §5.3) on the ROS graph.

Thin node (docs/development.md): parameters, topics, QoS; the behaviour is the core's.

Topics (rrr_common.topics; docs/interfaces.md, docs/architecture.md):
  in   /joint_states (encoder q of sample k, from header.stamp), /homing_sensors
       [k, sensor1..3, z_pulse1..3, z_latch1..3] (same k), /schedule [k_from, owner]
  out  /tau [k, tau] for every sample the homing node owns, /homing/state
       [k, phase, offset1..3] on each phase change (latched; phase = index in
       rrr_control.homing.PHASES, offset NaN before done)

Per sample k (once both /joint_states and /homing_sensors of k are in): the Kalman filter
(rrr_control.estimator.JointKalman, no input: homing does not linearise the arm) updates
qd from the encoder on every sample, owned or not; the owner of k is the latest schedule
entry with k_from <= k (owner 1 = homing; an implicit [0, 1] if ``own_at_start``).
Gaining ownership (re)starts homing from wherever the arm is; owning, the node answers
/tau [k, tau] at once (lock-step: the plant waits for it). Losing ownership before
``done`` stops homing (phase idle, published); at ``done`` the node keeps holding home for
as long as it owns /tau, and losing ownership then changes nothing else: /homing/state
stays ``done`` with the offset (the encoders keep counting, the calibration stays valid),
so a controller taking over at k0 reads a valid offset whatever the message order.

Every /joint_states and /homing_sensors message goes through a sample gate first
(``rrr_common.samples.SampleGate``, one per topic, window ``MAX_JUMP``), before anything
changes: a malformed one (NaN/inf, wrong size, names, k off the grid) or one that does
not belong to the plant's sample stream (behind it, or beyond its window: e.g. a foreign
message stamped 1e6 samples ahead) is rejected and counted per topic and reason, with an
error naming topic, field and k (throttled per topic and reason, 1 s). A rejected
sample gets no answer (no /tau: publishing the previous torque for it would be a silent
substitute; a plant that really sends garbage times out, visibly, and steps on), the
state machine does not step and the sample index does not move. A Z-pulse whose flag
was in a rejected message is still found from the change of the latched angle (see
Homing.step). A schedule entry that arrives after its k_from is a fault (error logged;
it applies from the next sample). ``tau_max`` above the motor limits of the robot
description is a parameter error (exit 2).
A sample index seen again (the plant republishes sample 0 until it gets a command) is
answered again with the same torque. The two inputs of a sample are paired by k (their
arrival order across topics is not guaranteed); deep reader histories let the node lag
behind a fast lock-step loop while it does not own /tau; a sample missed anyway restarts
the Kalman filter (counted as ``gaps``). Counters and the mean callback time are logged at
exit as ``finished at sample N: {json}``; its rejection fields: ``"rejected":
{"joint_states": {"nan": n, "size": n, "index": n, "names": n, "past": n, "future": n},
"homing_sensors": {...the same reasons...}, "schedule": {"malformed": n}}``,
``"rejected_total"``: their sum, ``"gates": {"joint_states": {"k", "accepted",
"duplicates", "resyncs"}, "homing_sensors": {...}}``.
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from rrr_common import qos as Q
from rrr_common import topics as T
from rrr_common import waits
from rrr_common import diagnostics
from rrr_common.msgs import (ArrayPacker, CommandPacker, MessageError, stamp_to_k,
                             unpack_array, unpack_joint_state)
from rrr_common.node import publisher, report_exit, run, subscription
from rrr_common.raw import RawArray, RawJointState
from rrr_common.params import Param, ParameterError, at_least, declare, length, one_of
from rrr_common.protocol import OWNER_HOMING, OWNER_NONE, ProtocolError, Schedule, Ts
from rrr_common.samples import REJECT, RESYNCED, SampleGate

from rrr_control.estimator import EstimatorError, JointKalman
from rrr_control.homing import (DESCRIPTIONS, LOADS, PHASE_INDEX, PHASES,
                                Homing, HomingConfig, HomingError, handover_pending,
                                trial_pending)

NAME = "homing_node"
SCHEDULE_DEPTH = Q.SCHEDULE_DEPTH  # (rrr_common.qos: its one home)
PAIR_BUFFER = 64      # samples an input waits for its partner on the other topic
READER_DEPTH = 2000   # reader history of /joint_states, /homing_sensors
THROTTLE = 1.0        # [s] between errors of one kind
MAX_JUMP = 100        # sample gate window [samples] (rrr_common.samples)
_Z_LATCH = ("z_latch1", "z_latch2", "z_latch3")


def _params() -> tuple[Param, ...]:
    """Node parameters: own_at_start, the Kalman filter, and every HomingConfig field."""
    out = [
        Param("own_at_start", True, "own /tau from sample 0 (the implicit schedule entry "
              "[0, 1]): a fresh graph homes by itself"),
        Param("hold_pace", 0.001, "lock-step: once done and holding home, answer at most one "
              "sample per hold_pace wall seconds (0: as fast as the loop runs; real time: 0). "
              "An idle graph then holds at real-time pace instead of spinning the CPU, and a "
              "trial runner that schedules k0 = k_done + start_delay has start_delay x hold_pace "
              "seconds to do so, whatever the loop speed: the hand-over stays reproducible [s]", at_least(0.0)),
        Param("handover_timeout", 2.0, "lock-step: how long, holding home, to wait for a "
              "trial runner before answering anyway with a warning: TRIAL_WAIT samples after "
              "done for the /trial of the trial it awaits (/trial/status awaiting_homing), "
              "HANDOVER_WAIT samples before a trial's k0 for its schedule entry (keep below "
              "the plant's command_timeout: bringup checks) [s]", at_least(0.0)),
        Param("accel_std", [10.0, 10.0, 10.0], "Kalman filter of qd: std of the unknown joint "
              "acceleration [rad/s²] per joint", length(3)),
        Param("load", "", "load case: no_rod takes joint 3's kp, kd, kp_hold, kd_hold, ki_hold, "
              "pulse_amp from rrr_control.homing.NO_ROD_JOINT3 (the bare rotor); '', rod, "
              "rod_payload use the parameters as given", one_of(*LOADS)),
    ]
    for name, v in HomingConfig().to_dict().items():
        if isinstance(v, list):
            out.append(Param(name, [float(x) for x in v], DESCRIPTIONS[name], length(3)))
        else:
            out.append(Param(name, v, DESCRIPTIONS[name]))
    return tuple(out)


PARAMS = _params()


class HomingNode(Node):
    def __init__(self, **node_kwargs):
        # node_kwargs: rclpy.node.Node options (cli_args, ... : rrr_common.container)
        super().__init__(NAME, **node_kwargs)
        p = self.p = declare(self, PARAMS)
        waits.check_own(NAME, vars(p), node_kwargs)  # vs the other nodes in its params files
        values = {name: getattr(p, name) for name in HomingConfig().to_dict()}
        try:
            cfg = HomingConfig.from_dict(values).for_load(p.load)
        except HomingError as ex:
            raise ParameterError(ex.name, ex.problem) from None
        from rrr_kinematics.description import load_description, tau_max_problem
        problem = tau_max_problem([float(v) for v in cfg.tau_max], load_description())
        if problem:  # the limit must protect the motors: never silently above them
            raise ParameterError("tau_max", problem)
        try:
            self.kf = JointKalman(Ts, cfg.encoder_resolution, p.accel_std, delay=2,
                                  use_input=False)
        except EstimatorError as ex:
            raise ParameterError("accel_std", str(ex)) from None
        self.homing = Homing(cfg, Ts=Ts)
        self.cfg = cfg
        self.log = self.get_logger()

        # the implicit first entry [0, homing] (own_at_start) or [0, none]
        self.schedule = Schedule([(0, OWNER_HOMING if p.own_at_start else OWNER_NONE)])
        self.owning = False
        self.k_last = -1                       # last sample processed
        self.k_answered = -1                   # last sample /tau was published for
        self.tau = np.zeros(3)                 # last torque published (repeat / fallback)
        self.phase_published: str | None = None
        # per-sample inputs waiting for their partner (same k): k -> value (None: rejected)
        self._js: dict[int, np.ndarray | None] = {}
        self._hs: dict[int, np.ndarray | None] = {}
        self._names = list(T.JOINT_NAMES)
        self.last_q: np.ndarray | None = None    # inputs of sample k_last (None: rejected)
        self.last_v: np.ndarray | None = None
        self.sensor = np.zeros(3, dtype=bool)
        self.z_pulse = np.zeros(3, dtype=bool)
        self.z_latch = np.full(3, math.nan)
        self.n = {"samples": 0, "owned": 0, "repeated": 0, "late_schedule": 0,
                  "restarts": 0, "gaps": 0, "handover_waits": 0, "handover_timeouts": 0,
                  "trial_waits": 0, "trial_wait_timeouts": 0}
        self._t_err: dict[str, float] = {}
        self.cb_time = 0.0                     # [s] total time in the per-sample path

        self.cmd = CommandPacker()
        self.state = ArrayPacker(T.HOMING_STATE)
        # deep writer history: a RELIABLE KEEP_LAST writer overwrites samples a lagging
        # recorder has not acknowledged yet (the plant itself waits for each one)
        self.pub_tau = self.create_publisher(T.TAU.type, T.TAU.ros_name,
                                             T.TAU.qos)
        self.pub_state = publisher(self, T.HOMING_STATE)
        # deep reader history: not owning, the node is off the critical path and may lag
        # behind a fast lock-step loop for a while without losing samples
        deep = Q.with_depth(T.JOINT_STATES.qos, READER_DEPTH)
        # raw CDR: the bytes are read in place (rrr_common.raw), a message is built only
        # for another layout or a bad value (full validation names the field)
        self.js_raw, self.hs_raw = RawJointState(), RawArray(T.HOMING_SENSORS)
        self._t_hold_next = 0.0   # hold_pace: wall time of the next held answer
        # lock-step hand-over (rrr_control.homing.handover_pending): the latest /trial's k0,
        # the sample held back waiting for the runner's schedule entry, since when
        self.trial_k0: int | None = None
        self.deferred_k = -1
        self.t_deferred = 0.0
        self.gave_up_k0: int | None = None   # handover_timeout passed for this trial
        # ... and the first half (rrr_control.homing.trial_pending): the runner's
        # announcement (trial_id, after) from /trial/status, the sample of the latest done
        self.awaited: tuple[int, int] | None = None
        self.gave_up_awaited: tuple[int, int] | None = None
        self.k_done: int | None = None
        self.trial_rejected = 0
        self.trial_status_rejected = 0
        subs = [self.create_subscription(T.JOINT_STATES.type, T.JOINT_STATES.ros_name,
                                         self._on_joint_states, deep, raw=True),
                self.create_subscription(T.HOMING_SENSORS.type, T.HOMING_SENSORS.ros_name,
                                         self._on_homing_sensors, deep, raw=True),
                subscription(self, T.SCHEDULE, self._on_schedule,
                             Q.with_depth(T.SCHEDULE.qos, SCHEDULE_DEPTH)),
                subscription(self, T.TRIAL, self._on_trial),
                subscription(self, T.TRIAL_STATUS, self._on_trial_status)]
        self.n_js, self.n_hs, self.n_sched, self.n_trial, self.n_trial_status = (
            s.topic_name for s in subs)
        if p.hold_pace > 0.0:  # lock-step: release a held-back sample after handover_timeout
            self.create_timer(0.05, self._on_handover_timer, clock=diagnostics.steady_clock())
        self.js_gate = SampleGate(self.n_js, MAX_JUMP)
        self.hs_gate = SampleGate(self.n_hs, MAX_JUMP, k_field="data[0]")
        self.sched_rejected = 0
        self.hot_subscriptions = subs  # rrr_common.node fast path
        self.diag = diagnostics.DiagnosticsPublisher(self, status=self.status,
                                                     every=diagnostics.PERIOD)
        self.log.info(f"ready: own_at_start {p.own_at_start}, load {p.load or 'as given'}; "
                      f"search gains kp {cfg.kp.tolist()}"
                      f" kd {cfg.kd.tolist()}, hold gains kp {cfg.kp_hold.tolist()} kd "
                      f"{cfg.kd_hold.tolist()}; waiting for {self.n_js}")

    # --- helpers -------------------------------------------------------------------------
    def _error(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._t_err.get(key, -1e9) >= THROTTLE:
            self._t_err[key] = now
            self.log.error(text)

    def owner(self, k: int) -> int:
        return self.schedule.owner(k)

    # --- subscriptions -------------------------------------------------------------------
    def _on_joint_states(self, raw: bytes) -> None:
        t0 = time.perf_counter()
        r = self.js_raw.read_all(raw)
        if r is not None and r[1] % 1_000_000 == 0 and r[0] >= 0:
            s = sum(r[2:])  # a NaN or inf anywhere makes s - s NaN
            if s - s == 0.0:
                k = r[0] * 1000 + r[1] // 1_000_000
                if self._admit(self.js_gate, k):
                    self._arrive(self._js, self._hs, k, np.array(r[2:5]), True)
                self.cb_time += time.perf_counter() - t0
                return
        self._on_joint_states_msg(deserialize_message(raw, T.JOINT_STATES.type), t0)

    def _on_joint_states_msg(self, msg, t0: float) -> None:
        try:
            pos, vel, eff = msg.position, msg.velocity, msg.effort
            if (len(pos) == 3 and len(vel) in (0, 3) and len(eff) in (0, 3)
                    and msg.name == self._names):
                # fast check (the common case): a NaN or inf anywhere makes s - s NaN
                s = pos[0] + pos[1] + pos[2] + sum(vel) + sum(eff)
                if s - s == 0.0:
                    k = stamp_to_k(msg.header.stamp, self.n_js)
                    if self._admit(self.js_gate, k):
                        self._arrive(self._js, self._hs, k, np.array(pos, dtype=float), True)
                    self.cb_time += time.perf_counter() - t0
                    return
            unpack_joint_state(msg, self.n_js)  # names the bad field (raises)
            raise MessageError(self.n_js, "message", "is malformed")  # pragma: no cover
        except MessageError as ex:
            self._reject(self.js_gate, ex)
        self.cb_time += time.perf_counter() - t0

    def _on_homing_sensors(self, raw: bytes) -> None:
        t0 = time.perf_counter()
        d = self.hs_raw.read(raw)
        if d is not None:
            s = sum(d[:7])  # k, sensors, pulses finite; z_latch NaN (no pulse yet) or finite
            k = d[0]
            if s - s == 0.0 and 0 <= k < 9.0e15 and k == int(k) and not any(
                    math.isinf(x) for x in d[7:]):
                if self._admit(self.hs_gate, int(k)):
                    self._arrive(self._hs, self._js, int(k), np.array(d[1:]), False)
                self.cb_time += time.perf_counter() - t0
                return
        msg = deserialize_message(raw, T.HOMING_SENSORS.type)
        try:
            k, v = unpack_array(msg, T.HOMING_SENSORS, nan_ok=_Z_LATCH, name=self.n_hs)
            for i in range(6, 9):  # z_latch: NaN before the first pulse, never infinite
                if math.isinf(v[i]):
                    raise MessageError(self.n_hs, f"data[{i + 1}] ({_Z_LATCH[i - 6]})",
                                       "is infinite", k=k)
            if self._admit(self.hs_gate, k):
                self._arrive(self._hs, self._js, k, v, False)
        except MessageError as ex:
            self._reject(self.hs_gate, ex)
        self.cb_time += time.perf_counter() - t0

    def _admit(self, gate: SampleGate, k: int) -> bool:
        """Is sample k one of the stream's (before anything changes)? Logs a rejection."""
        v = gate.admit(k)
        if v == REJECT:
            self._error(gate.topic + gate.reason, f"rejected {gate.text()}: not answered, "
                        "no state change")
            return False
        if v == RESYNCED:
            self.log.warning(gate.resync_text())
        return True

    def _arrive(self, mine: dict, other: dict, k: int, value, is_js: bool) -> None:
        """One input of sample k (None: rejected); process k once both are in. Inputs are
        paired by k (their arrival order across the two topics is not guaranteed)."""
        if k < self.k_last:
            return  # long decided
        if k in other:
            o = other.pop(k)
            mine.pop(k, None)
            q, v = (value, o) if is_js else (o, value)
            self._sample(k, q, v)
            return
        mine[k] = value
        if len(mine) > PAIR_BUFFER:  # the partner of the oldest never came: forget it
            for kk in sorted(mine)[:len(mine) - PAIR_BUFFER]:
                del mine[kk]

    def _on_schedule(self, msg) -> None:
        try:
            k_from, v = unpack_array(msg, T.SCHEDULE, name=self.n_sched)
            try:
                self.schedule.add(k_from, v[0])
            except ProtocolError as ex:
                raise MessageError(self.n_sched, "data[1] (owner)",
                                   str(ex).removeprefix("owner "), k=k_from) from None
        except MessageError as ex:
            self.sched_rejected += 1
            self._error(self.n_sched, f"rejected {ex}; schedule unchanged")
            return
        owner = int(v[0])
        self.log.info(f"schedule: from sample {k_from} owner {owner}")
        k = self.k_last
        # late (Schedule.late): homing answers a sample it now owns at once (below)
        if Schedule.late(k_from, owner, k, self.k_answered == k, OWNER_HOMING, revisits=True):
            self.n["late_schedule"] += 1
            self._error("late_schedule", f"{self.n_sched}: entry [k_from {k_from}, owner "
                        f"{owner}] arrived at sample {k}, after its k_from (a fault); it "
                        "applies from the next sample")
        elif k_from == k and k >= 0 and owner == OWNER_HOMING:
            self._sample(k, self.last_q, self.last_v)  # the plant waits for it: answer now
        if self.deferred_k >= 0 and not self._waiting(self.deferred_k):
            self._answer_deferred()  # the runner's entry for the trial came
        self.schedule.prune(max(self.k_last, 0))  # entries no future sample can select

    def _on_trial(self, msg) -> None:
        """/trial [trial_id, k0, n, feedback]: trial_id and k0 matter here (the hand-over)."""
        try:
            trial_id, v = unpack_array(msg, T.TRIAL, name=self.n_trial)
            k0 = v[0]
            if k0 < 0 or k0 != int(k0):
                raise MessageError(self.n_trial, "data[1] (k0)", f"= {k0!r} is not a sample "
                                   "index")
        except MessageError as ex:
            self.trial_rejected += 1
            self._error(self.n_trial, f"rejected {ex}; ignored")
            return
        self.trial_k0 = int(k0)
        if self.awaited is not None and self.awaited[0] == trial_id:
            self.awaited = None  # the trial homing held the arm for has come
        if self.deferred_k >= 0 and not self._waiting(self.deferred_k):
            self._answer_deferred()

    def _on_trial_status(self, msg) -> None:
        """/trial/status JSON: the runner's ``awaiting_homing`` {trial_id, after} (the first
        half of the hand-over) and its end of that trial; other statuses are not ours."""
        try:
            st = json.loads(msg.data)
            if not isinstance(st, dict) or st.get("by") != "trial_runner":
                return
            status, trial_id = st.get("status"), st.get("trial_id")
            if status == "awaiting_homing":
                after = st.get("after")
                if not all(isinstance(x, int) and not isinstance(x, bool)
                           for x in (trial_id, after)):
                    raise ValueError(f"awaiting_homing needs integer trial_id and after, got "
                                     f"{trial_id!r}, {after!r}")
                self.awaited = (trial_id, after)
                self.log.info(f"trial runner awaits homing done after sample {after} for "
                              f"trial {trial_id}")
            elif self.awaited is not None and trial_id == self.awaited[0]:
                self.awaited = None   # aborted, finished...: nothing more to wait for
        except ValueError as ex:   # (json.JSONDecodeError is one)
            self.trial_status_rejected += 1
            self._error(self.n_trial_status, f"rejected {ex}; ignored")
            return
        if self.deferred_k >= 0 and not self._waiting(self.deferred_k):
            self._answer_deferred()

    def _waiting(self, k: int) -> str | None:
        """Which half of the lock-step hand-over holds back sample k (holding home, done):
        "trial" (the awaited trial's /trial), "schedule" (the schedule entry of the trial at
        trial_k0), or None (answer)."""
        if (self.awaited is not None and self.awaited != self.gave_up_awaited
                and trial_pending(k, self.k_done, self.awaited[1])):
            return "trial"
        if self.trial_k0 != self.gave_up_k0 and handover_pending(k, self.trial_k0,
                                                                  self.schedule):
            return "schedule"
        return None

    def _answer_deferred(self) -> None:
        """Publish the held-back sample's /tau (computed when it came)."""
        k = self.deferred_k
        self.deferred_k = -1
        if k != self.k_last or self.k_answered == k:
            return  # the plant moved on meanwhile (its command_timeout)
        self.n["owned"] += 1
        self.k_answered = k
        self.pub_tau.publish(self.cmd.pack(k, self.tau))

    def _on_handover_timer(self) -> None:
        if self.deferred_k < 0 or time.monotonic() - self.t_deferred < self.p.handover_timeout:
            return
        if self._waiting(self.deferred_k) == "trial":
            self.n["trial_wait_timeouts"] += 1
            self.gave_up_awaited = self.awaited
            self.log.warning(f"no /trial for trial {self.awaited[0]} (its runner awaits this "
                             f"done) within handover_timeout {self.p.handover_timeout:g} s of "
                             f"sample {self.deferred_k}: holding home on (the runner will "
                             "take a later k0, not reproducible)")
        else:
            self.n["handover_timeouts"] += 1
            self.gave_up_k0 = self.trial_k0
            self.log.warning(f"no schedule entry for the trial at k0 = {self.trial_k0} within "
                             f"handover_timeout {self.p.handover_timeout:g} s of sample "
                             f"{self.deferred_k}: holding home on (the runner will find the "
                             "start_delay too short)")
        if self._waiting(self.deferred_k) is None:
            self._answer_deferred()
        else:
            self.t_deferred = time.monotonic()  # the other half may wait too, as long

    def _reject(self, gate: SampleGate, ex: MessageError) -> None:
        """A malformed /joint_states or /homing_sensors: counted, logged, nothing else."""
        gate.reject_error(ex)
        self._error(gate.topic + gate.reason, f"rejected {gate.text()}: not answered, no "
                    "state change")

    def rejected(self) -> dict:
        return {T.JOINT_STATES.ros_name: self.js_gate.counts(),
                T.HOMING_SENSORS.ros_name: self.hs_gate.counts(),
                T.SCHEDULE.ros_name: {"malformed": self.sched_rejected},
                T.TRIAL.ros_name: {"malformed": self.trial_rejected},
                T.TRIAL_STATUS.ros_name: {"malformed": self.trial_status_rejected}}

    # --- the per-sample path -------------------------------------------------------------
    def _sample(self, k: int, q, v) -> None:
        """Both inputs of sample k are in (q: encoder angles, v: /homing_sensors values;
        None: rejected): estimate, own?, step, answer, report."""
        h = self.homing
        if k < self.k_last:
            return  # an old sample (out of order): long decided
        new = k > self.k_last
        if new:
            if 0 <= self.k_last < k - 1:  # samples missed (not owning: off the critical
                self.n["gaps"] += 1        # path): the estimate is stale, restart it
                self.kf.reset()
            self.k_last = k
            self.last_q, self.last_v = q, v
            self.n["samples"] += 1
            if q is not None:
                self.kf.update(q)
        owns = self.owner(k) == OWNER_HOMING
        if not new:  # seen before: the plant republishes sample 0 until it is answered
            if owns and self.k_answered == k:
                self.n["repeated"] += 1
                self.pub_tau.publish(self.cmd.pack(k, self.tau))
            if not owns or self.k_answered == k:
                return
        if owns and not self.owning:  # (the Kalman filter has been tracking all along)
            self.owning = True
            self.n["restarts"] += 1
            h.start()
            self.log.info(f"owning /tau from sample {k}: homing (re)starts")
        elif not owns and self.owning:
            self.owning = False
            self.log.info(f"ownership ended at sample {k} (owner {self.owner(k)}); homing "
                          + ("stays done: the offset stays valid" if h.phase == "done"
                             else f"stops in {h.phase}"))
            if h.phase != "done":
                h.reset()
        if owns:
            q, v = self.last_q, self.last_v
            if q is not None and v is not None:
                np.greater(v[0:3], 0.5, out=self.sensor)
                np.greater(v[3:6], 0.5, out=self.z_pulse)
                self.z_latch[:] = v[6:9]
                self.tau = h.step(k, q, self.kf.qd, self.sensor, self.z_pulse, self.z_latch)
            if self.p.hold_pace > 0.0 and h.phase == "done":
                why = self._waiting(k)
                if why is not None:
                    # the plant waits for this answer until the runner's /trial or entry
                    # comes (_on_trial, _on_schedule) or handover_timeout passes
                    self.deferred_k, self.t_deferred = k, time.monotonic()
                    self.n["trial_waits" if why == "trial" else "handover_waits"] += 1
                    self._report(k)
                    return
                self._pace()
            self.n["owned"] += 1
            self.k_answered = k
            self.pub_tau.publish(self.cmd.pack(k, self.tau))
        else:
            self.tau[:] = 0.0
        self._report(k)

    def _pace(self) -> None:
        """hold_pace: wait until the held answer is due (lock-step idles at real time)."""
        now = time.monotonic()
        due = self._t_hold_next
        if now < due:
            time.sleep(due - now)
            now = due
        # slower than the pace: no sleeping; more than 50 ms behind: no burst to catch up
        self._t_hold_next = (due if now - due < 0.05 else now) + self.p.hold_pace

    def _report(self, k: int) -> None:
        h = self.homing
        phase = PHASES[h.phase_index]
        if phase == self.phase_published:
            return
        self.phase_published = phase
        off = h.offset if (phase == "done" and h.offset is not None) else (math.nan,) * 3
        self.pub_state.publish(self.state.pack(k, float(PHASE_INDEX[phase]), off))
        self.k_done = k if phase == "done" else None
        if phase == "failed":
            self.log.error(f"homing failed at sample {k}: {h.reason}")
        elif phase == "done":
            self.log.info(f"phase done at sample {k}: offset {np.array2string(off, precision=6)}"
                          f" rad (q = encoder + offset); holding home")
        else:
            self.log.info(f"phase {phase} at sample {k}")

    def status(self) -> dict:
        """Counters, rejections and gates (/diagnostics every second; logged at exit)."""
        n = max(self.n["samples"], 1)
        rej = self.rejected()
        return {"node": NAME, "k": self.k_last, "phase": self.phase_published,
                "owning": self.owning, **self.n, "rejected": rej,
                "rejected_total": sum(sum(c.values()) for c in rej.values()),
                "gates": {T.JOINT_STATES.ros_name: self.js_gate.summary(),
                          T.HOMING_SENSORS.ros_name: self.hs_gate.summary()},
                "mean_callback_us": round(self.cb_time / n * 1e6, 1)}

    def on_exit(self) -> None:
        report_exit(self, NAME, f"finished at sample {self.k_last}: {json.dumps(self.status())}")


NODE_CLASS = HomingNode  # what rrr-container builds (rrr_common.container)


def main(args=None) -> int:
    return run(HomingNode, args, name=NAME)


if __name__ == "__main__":
    sys.exit(main())
