"""controller_node: computed-torque control of the trial references (docs/method.md §5.1, §5.2).

Thin node (docs/development.md): parameters, topics, QoS, timers. What happens in each
sample (ownership, calibration, waiting for references, holding, u_ilc, bad samples) is
decided by :class:`rrr_control.controller_core.ControllerCore` — its module docstring is
the reference for the behaviour; the torque is :class:`ComputedTorque` with PD or the
H∞ controllers of ``rrr_control.hinf``, or the identification trials' torque-level PD
with the /tau_ff feedforward (:class:`rrr_control.torque_pd.TorquePD`, no model) (per
trial: /trial ``feedback`` 0 PD, 1 H∞, 2 torque_pd). The model of the computed torque is
chosen by ``model_params`` (``computed_torque.resolve_model``: identified | nominal |
plant_truth | a file) for ``load``; the start-up line names the word, the file and the load.

Topics (rrr_common.topics; docs/interfaces.md, docs/architecture.md):
  in   /joint_states (encoder q of sample k), /q_r (references by k, buffered ahead,
       reader depth ``Q_R_DEPTH``), /schedule (owner 2 = controller), /trial,
       /trial/status (trajectory_node's ``accepted`` n for a /trial with n = 0),
       /homing/state (encoder offset at ``done``), /u_ilc (whole-trial feedforward),
       /tau_ff (whole-trial torque feedforward of a torque_pd trial)
  out  /tau [k, tau] (exactly one per owned sample, same k), /e [k, q_r - q],
       /controller/state [k, q_hat, qd_hat, v, u_ilc], and /controller/status
       (:data:`CONTROLLER_STATUS`, JSON counters and callback timing, every
       ``status_period`` wall seconds and at exit; final one also logged as
       ``finished at sample N: {...}``).

Every subscription is served by rrr_common.node's fast path (``hot_subscriptions``);
/joint_states and /q_r are read from their CDR bytes and /tau, /e, /controller/state
published as bytes (``rrr_common.raw.RawJointState``, ``RawArray``: the same messages,
without rclpy's per-message conversion, which was most of the callback's cost).
The per-sample callback does no logging: the core queues events, logged after the
answer is published (warnings and errors throttled per kind, 1 s). Malformed messages on any topic are
rejected (counted per topic and reason in ``rejected``, throttled error naming topic and
field) and never reach a torque. /joint_states goes through a sample gate first
(``rrr_common.samples.SampleGate``, window ``JS_MAX_JUMP``): a message that does not
belong to the plant's sample stream (NaN, wrong size, k off the grid, behind the stream,
or beyond its window, e.g. a foreign one stamped 1e6 samples ahead) is rejected and
counted before it can change anything, and gets no answer (no /tau: the plant's own
``command_timeout`` deals with a plant that really sends garbage). /q_r is checked as
well: k within [the current sample, the current sample + ``Q_R_WINDOW``); a second /q_r
for a sample whose reference is held is ignored (the first kept), counted
``q_r_duplicates``. A /homing/state ``done`` with a non-finite offset is rejected.
Wall-clock timers (steady clock, so ``use_sim_time`` changes nothing: the node is
sample-indexed) check the reference timeout and publish the status. ``tau_max`` above the
motor limits of the robot description is a parameter error (exit 2).

/controller/status (JSON; every ``status_period``, at once when a fault is raised, and at
exit) — the fields for faults and rejections (the others: counters of
``controller_core.COUNTERS``, ownership, trial, timing):

- ``"fault"``: null, or the latest fault of the current trial, kept in every later status
  until the controller drives another trial: ``{"kind": "ref_timeout", "k": <sample>,
  "trial_id": <int or null>, "text": "no q_r for sample ... within reference_timeout
  ..."}``; ``"faults"``: faults since start (controller_core docstring, "Faults").
- ``"rejected"``: per topic (its relative name) and reason, every key always present:
  ``{"joint_states": {"nan": n, "size": n, "index": n, "names": n, "past": n, "future": n},
  "q_r": {"nan": n, "size": n, "index": n, "past": n, "future": n}, "homing/state":
  {"malformed": n}, "schedule": {...}, "trial": {...}, "u_ilc": {...}, "tau_ff": {...},
  "trial/status":
  {...}}`` (reasons: ``rrr_common.samples.REASONS``); ``"rejected_total"``: their sum.
- ``"joint_states_gate"``: ``{"k": <latest accepted sample>, "accepted": n,
  "duplicates": n, "resyncs": n}``.
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from rrr_common import qos as Q
from rrr_common import topics as T
from rrr_common import waits
from rrr_common.diagnostics import DiagnosticsPublisher, steady_clock
from rrr_common.looptrace import LatencyHistogram
from rrr_common.msgs import MessageError, unpack_array, unpack_joint_state
from rrr_common.node import publisher, report_exit, run, subscription
from rrr_common.protocol import FEEDBACK_HINF, FEEDBACK_IDS, FEEDBACK_PD, LOAD_CASES, Ts
from rrr_common.raw import RawArray, RawJointState
from rrr_common.params import Param, ParameterError, at_least, declare, greater_than, one_of
from rrr_common.samples import REJECT, RESYNCED, SampleGate, reason_of

from rrr_control.computed_torque import (DEFAULT_FRICTION_SPEED, FRICTION_SPEEDS, MODEL_WORDS,
                                        ComputedTorque, resolve_model)
from rrr_control.controller_core import (ANSWER, DONE, REFERENCE_TIMEOUT, REPEAT,
                                         ControllerCore, ControllerError, make_trial,
                                         parse_feedforward)
from rrr_control.estimator import JointKalman
from rrr_control.feedback import PD, DiscreteSISO
from rrr_kinematics.dynamics import Dynamics
from rrr_control.torque_pd import ID_BANDWIDTH, ID_DAMPING, TorquePD, resolve_gains

NAME = "controller_node"

CONTROLLER_STATUS = T.CONTROLLER_STATUS  # (rrr_common.topics: its one home)

Q_R_DEPTH = 2000
"""Reader history of /q_r: references come up to ``lead`` (default 500) samples ahead,
in bursts at a trial's start; a shallower KEEP_LAST reader would drop some."""
SCHEDULE_DEPTH = Q.SCHEDULE_DEPTH  # (rrr_common.qos: its one home)
JS_MAX_JUMP = 100
"""/joint_states sample gate window [samples] (rrr_common.samples: the plant's stream
advances by one; a larger jump is followed after 3 consecutive samples)."""
Q_R_WINDOW = 1 << 14
"""A /q_r k at or beyond the current sample + this is rejected (``future``): references
come at most ``lead`` (500) samples ahead; half the reference ring (RefBuffer capacity
2^15), so a foreign far-future reference can neither take a slot a real one needs nor
pretend that later references have arrived."""
Q_R_REASONS = ("nan", "size", "index", "past", "future")
LOG_THROTTLE = 1.0   # [s] wall between log lines of one kind


def _vec3(text: str, pred):
    return (f"must be 3 numbers {text}",
            lambda v: len(v) == 3 and all(isinstance(x, float) and pred(x) for x in v))


PARAMS = (
    Param("feedback", "pd", "feedback law when no /trial says otherwise (a trial's feedback "
          "field overrides it per trial: 0 PD, 1 H-inf, 2 torque_pd)", one_of(*FEEDBACK_IDS)),
    Param("pd_kp", [1000.0] * 3, "PD outer-loop proportional gains per joint: acceleration "
          "per angle error [1/s²] (not homing's torque gains kp [N·m/rad]) (docs/method.md §5.1)",
          _vec3(">= 0", lambda x: x >= 0)),
    Param("pd_kd", [2.0 * math.sqrt(1000.0)] * 3, "PD outer-loop derivative gains per joint: "
          "acceleration per speed error [1/s]",
          _vec3(">= 0", lambda x: x >= 0)),
    Param("hinf_config", "", "H-inf controllers YAML for "
          "rrr_control.hinf.config.load_controllers ('' = the packaged "
          "rrr_control/config/hinf.yaml)"),
    Param("id_kp", [], "torque_pd (identification trials, feedback 2) proportional gains per "
          "joint: torque per angle error [N·m/rad] (not the outer-loop pd_kp [1/s²]); [] = "
          "designed from the load's nominal inertia for id_bandwidth, id_damping "
          "(rrr_control.torque_pd.design_gains, docs/method.md §5.5)",
          ("must be [] or 3 numbers >= 0",
           lambda v: len(v) == 0 or (len(v) == 3 and all(x >= 0 for x in v))),
          type=Parameter.Type.DOUBLE_ARRAY),
    Param("id_kd", [], "torque_pd derivative gains per joint: torque per speed error "
          "[N·m·s/rad]; [] = designed (as id_kp)",
          ("must be [] or 3 numbers >= 0",
           lambda v: len(v) == 0 or (len(v) == 3 and all(x >= 0 for x in v))),
          type=Parameter.Type.DOUBLE_ARRAY),
    Param("id_bandwidth", ID_BANDWIDTH, "torque_pd design bandwidth per joint [Hz] (used "
          "where id_kp / id_kd are [])", greater_than(0.0)),
    Param("id_damping", ID_DAMPING, "torque_pd design damping ratio (used where id_kp / "
          "id_kd are [])", greater_than(0.0)),
    Param("model_params", "identified", "model of the computed torque: identified (the "
          "packaged rrr_control/config/model_identified_<load>.yaml), nominal (robot.yaml's "
          "physical values), plant_truth (the simulated plant's true parameters: evaluation "
          "only), or a base-parameter YAML file (computed_torque.load_model_params; its "
          "`load` must be the controller's)",
          ("must be identified, nominal, plant_truth or a file path",
           lambda v: v in MODEL_WORDS or (v != "" and v.strip() == v))),
    Param("pd_friction_speed", DEFAULT_FRICTION_SPEED["pd"], "with PD feedback the "
          "computed torque's Coulomb term f_c sign(.) takes the sign of: reference (the "
          "reference speed: a friction feedforward) or estimate (the Kalman speed "
          "estimate); docs/method.md §5.1",
          one_of(*FRICTION_SPEEDS)),
    Param("hinf_friction_speed", DEFAULT_FRICTION_SPEED["hinf"], "the same with H-inf feedback",
          one_of(*FRICTION_SPEEDS)),
    Param("load", "", "load case of the arm (model and its file; '' = robot.yaml's); must be "
          "the plant's (rrr-bringup checks)", one_of("", *LOAD_CASES)),
    Param("accel_std", [10.0] * 3, "Kalman filter: std of the unknown joint acceleration "
          "[rad/s²] per joint", _vec3("> 0", lambda x: x > 0)),
    Param("encoder_resolution", [1e-5] * 3, "encoder count per joint [rad] (Kalman "
          "measurement noise resolution²/12)", _vec3("> 0", lambda x: x > 0)),
    Param("delay_samples", 2, "command-to-measurement delay of the loop [samples] (Kalman "
          "known input)", at_least(0)),
    Param("tau_max", [], "torque limits per joint [N·m] ([] = robot.yaml's tau_max)",
          ("must be [] or 3 numbers > 0",
           lambda v: len(v) == 0 or (len(v) == 3 and all(x > 0 for x in v))),
          type=Parameter.Type.DOUBLE_ARRAY),
    Param("reference_timeout", REFERENCE_TIMEOUT, "wall seconds a sample waits for its "
          "q_r[k] before the ref_timeout fault (then the last reference position is held at "
          "rest for the rest of the ownership). Must be above every upstream wait (ik_node's "
          "seed_timeout + match_timeout) and below the plant's command_timeout",
          greater_than(0.0)),
    Param("status_period", 1.0, "wall seconds between /controller/status messages",
          greater_than(0.0)),
)


def _load_hinf(path: str):
    from rrr_control.hinf.config import load_controllers
    try:
        ctrls = load_controllers(path or None)
        return DiscreteSISO(ctrls)
    except (ValueError, OSError, KeyError, TypeError) as ex:
        raise ParameterError("hinf_config", f"= {path!r}: {ex}") from None


class ControllerNode(Node):
    def __init__(self, **node_kwargs):
        # node_kwargs: rclpy.node.Node options (cli_args, ... : rrr_common.container)
        super().__init__(NAME, **node_kwargs)
        p = self.p = declare(self, PARAMS)
        waits.check_own(NAME, vars(p), node_kwargs)  # vs the other nodes in its params files
        self.log = self.get_logger()
        from rrr_kinematics.description import load_description, tau_max_problem
        from rrr_kinematics.regressor import BaseRegressor
        desc = load_description(load=p.load or None)
        reg = BaseRegressor(desc)
        try:
            params, self.model_desc = resolve_model(reg, p.model_params, desc.load)
        except ValueError as ex:
            raise ParameterError("model_params", f"= {p.model_params!r}: {ex}") from None
        tau_max = np.array(p.tau_max) if p.tau_max else desc.tau_max
        problem = tau_max_problem(p.tau_max, desc)
        if problem:
            raise ParameterError("tau_max", problem)
        est = JointKalman(Ts, p.encoder_resolution, p.accel_std, delay=p.delay_samples)
        feedbacks = {FEEDBACK_PD: PD(p.pd_kp, p.pd_kd), FEEDBACK_HINF: _load_hinf(p.hinf_config)}
        self.id_kp, self.id_kd = resolve_gains(p.id_kp, p.id_kd, Dynamics(desc), p.id_bandwidth,
                                               p.id_damping)
        self.torque_pd = TorquePD(self.id_kp, self.id_kd, est, tau_max)  # shares the estimator
        law = FEEDBACK_IDS[p.feedback]
        self.ct = ComputedTorque(reg, params, feedbacks[law if law in feedbacks else FEEDBACK_PD],
                                 est, tau_max)
        self.core = ControllerCore(self.ct, feedbacks, law, p.reference_timeout,
                                   torque_pd=self.torque_pd,
                                   friction_speeds={FEEDBACK_PD: p.pd_friction_speed,
                                                    FEEDBACK_HINF: p.hinf_friction_speed})
        self._last_log: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}
        self.exit_code = None

        # prebuilt messages
        self.tau_raw = RawArray(T.TAU)
        self.e_raw = RawArray(T.E)
        self.state_raw = RawArray(T.CONTROLLER_STATE)
        self.q_r_raw = RawArray(T.Q_R)
        self.js_raw = RawJointState()
        self.tau_bytes = self.tau_raw.pack(0, 0.0, 0.0, 0.0)  # the last command sent
        self.status_msg = String()
        self._y = np.zeros(3)  # encoder angles of the sample (reused)
        # timing of the answering callbacks (wall: entry -> /tau sent, entry -> all sent)
        # callback durations since start, for the status (1 µs bins: percentiles of a ring
        # by np.percentile took about 1 ms per status, in the real-time loop's thread)
        self.t_tau = LatencyHistogram()      # wall: entry -> /tau published
        self.t_all = LatencyHistogram()      # wall: the whole callback
        self.t_cpu = LatencyHistogram()      # CPU time of the same (no preemption)
        self.t_compute = LatencyHistogram()  # wall: entry -> /tau packed (before publish)
        self.n_timed = 0

        # deep writer histories: a RELIABLE KEEP_LAST writer drops samples a lagging reader
        # (the trial runner's recorder) has not acknowledged once the history is full
        mk = self.create_publisher
        # writer histories of the topics' profiles (qos.HISTORY: a whole trial), so that a
        # recorder that lags loses nothing (a shallower override lost /tau samples, #10)
        self.pub_tau = mk(T.TAU.type, T.TAU.ros_name, T.TAU.qos)
        self.pub_e = mk(T.E.type, T.E.ros_name, T.E.qos)
        self.pub_state = mk(T.CONTROLLER_STATE.type, T.CONTROLLER_STATE.ros_name,
                            T.CONTROLLER_STATE.qos)
        self.pub_status = publisher(self, CONTROLLER_STATUS)
        self.diag = DiagnosticsPublisher(self)  # /diagnostics with each status
        subs = [
            subscription(self, T.HOMING_STATE, self._on_homing),
            subscription(self, T.SCHEDULE, self._on_schedule,
                         Q.with_depth(T.SCHEDULE.qos, SCHEDULE_DEPTH)),
            subscription(self, T.TRIAL, self._on_trial),
            subscription(self, T.U_ILC, self._on_u_ilc),
            subscription(self, T.TAU_FF, self._on_tau_ff),
            subscription(self, T.TRIAL_STATUS, self._on_trial_status),
            self.create_subscription(T.Q_R.type, T.Q_R.ros_name, self._on_q_r,
                                     Q.with_depth(T.Q_R.qos, Q_R_DEPTH), raw=True),
            self.create_subscription(T.JOINT_STATES.type, T.JOINT_STATES.ros_name,
                                     self._on_js, T.JOINT_STATES.qos, raw=True),
        ]
        self.hot_subscriptions = subs  # rrr_common.node fast path, in this order
        (self.n_homing, self.n_schedule, self.n_trial, self.n_u_ilc, self.n_tau_ff,
         self.n_trial_status, self.n_q_r, self.n_js) = (s.topic_name for s in subs)
        # rejections per topic (relative name) and reason (module docstring)
        self.js_gate = SampleGate(self.n_js, JS_MAX_JUMP)
        self.q_r_rejected = dict.fromkeys(Q_R_REASONS, 0)
        self.q_r_duplicates = 0  # /q_r for a sample whose unused reference is held: ignored
        self.rejected = {T.JOINT_STATES.ros_name: self.js_gate.rejected,
                         T.Q_R.ros_name: self.q_r_rejected}
        for t in (T.HOMING_STATE, T.SCHEDULE, T.TRIAL, T.U_ILC, T.TAU_FF, T.TRIAL_STATUS):
            self.rejected[t.ros_name] = {"malformed": 0}
        self._key = {self.n_homing: T.HOMING_STATE.ros_name,
                     self.n_schedule: T.SCHEDULE.ros_name, self.n_trial: T.TRIAL.ros_name,
                     self.n_u_ilc: T.U_ILC.ros_name, self.n_tau_ff: T.TAU_FF.ros_name,
                     self.n_trial_status: T.TRIAL_STATUS.ros_name}
        steady = steady_clock()
        self.create_timer(min(0.02, p.reference_timeout / 5), self._on_check, clock=steady)
        self.create_timer(p.status_period, lambda: self._publish_status("period"), clock=steady)
        self.t_start = time.monotonic()
        self.log.info(f"model: {self.model_desc}")
        self.log.info(f"ready: feedback {p.feedback} (PD pd_kp {p.pd_kp}, pd_kd {p.pd_kd}; H-inf orders "
                      f"{feedbacks[1].orders}; torque_pd id_kp {np.round(self.id_kp, 3).tolist()}, "
                      f"id_kd {np.round(self.id_kd, 4).tolist()}), "
                      f"load {desc.load}, tau_max "
                      f"{np.array2string(np.asarray(tau_max))}, delay {p.delay_samples}, "
                      f"reference_timeout {p.reference_timeout:g} s; waiting for "
                      f"{self.n_schedule} to name the controller")

    # --- logging (never on the fast path before the answer is out) -----------------------
    def _say(self, level: str, key: str, text: str) -> None:
        """Log; warnings and errors throttled per ``key`` (info lines are rare events)."""
        now = time.monotonic()
        last = self._last_log.get(key)
        if level != "info" and last is not None and now - last < LOG_THROTTLE:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._last_log[key] = now
        n = self._suppressed.pop(key, 0)
        if n:
            text += f" (+{n} similar suppressed)"
        if level == "error":  # one call site per severity (rclpy requires it)
            self.log.error(text)
        elif level == "warn":
            self.log.warning(text)
        else:
            self.log.info(text)

    def _drain(self) -> None:
        ev = self.core.events
        self.core.events = []
        for level, key, text in ev:
            self._say(level, key, text)

    def _reject(self, name: str, ex: Exception, what: str = "") -> None:
        """A malformed message on a slow topic (``name``: its resolved name)."""
        self.rejected[self._key[name]]["malformed"] += 1
        text = str(ex) if isinstance(ex, MessageError) else f"{name}: {ex}"
        self._say("error", "reject:" + name, f"rejected {text}{what}")

    def _js_rejected(self) -> None:
        g = self.js_gate
        self._say("error", "reject:js:" + g.reason, f"rejected {g.text()}: not answered "
                  "(no /tau for it)")

    def _q_r_rejected(self, reason: str, text: str, k=None) -> None:
        """``k``: the reference of sample k is lost (a sample waiting for it names the
        cause); None for a foreign or useless message."""
        self.q_r_rejected[reason] += 1
        if k is not None:
            self.core.reference_rejected(k, text)
        self._say("error", "reject:q_r:" + reason, f"rejected {text}")

    # --- per-sample path ----------------------------------------------------------------
    def _answer(self, t0: float, c0: float) -> None:
        core = self.core
        k = core.k_last
        tau = self.tau_bytes = self.tau_raw.pack(k, *core.tau.tolist())
        tp = time.perf_counter()
        self.pub_tau.publish(tau)
        t1 = time.perf_counter()
        self.pub_e.publish(self.e_raw.pack(k, *core.e.tolist()))
        self.pub_state.publish(self.state_raw.pack(
            k, *core.q_hat.tolist(), *core.qd_hat.tolist(), *core.v.tolist(), *core.u.tolist()))
        t2 = time.perf_counter()
        self.t_tau.add(t1 - t0)
        self.t_compute.add(tp - t0)
        self.t_all.add(t2 - t0)
        self.t_cpu.add(time.thread_time() - c0)
        self.n_timed += 1

    def _on_js(self, raw: bytes) -> None:
        t0 = time.perf_counter()
        c0 = time.thread_time()
        core = self.core
        r = self.js_raw.read_all(raw)
        y = self._y
        if r is not None and r[1] % 1_000_000 == 0 and r[0] >= 0 and (
                r[2] + r[3] + r[4] + r[5] + r[6] + r[7] + r[8] + r[9] + r[10]) * 0.0 == 0.0:
            # the plant's layout, on the grid, every value finite (a NaN or inf anywhere
            # makes the sum times zero NaN)
            k = r[0] * 1000 + r[1] // 1_000_000
            y[0], y[1], y[2] = r[2], r[3], r[4]
        else:  # another layout or a bad value: full validation (names the problem)
            try:
                msg = deserialize_message(raw, T.JOINT_STATES.type)
                k, q, _, _ = unpack_joint_state(msg, self.n_js)
            except MessageError as ex:
                self.js_gate.reject_error(ex)
                self._js_rejected()
                return
            y[:] = q
        v = self.js_gate.admit(k)  # before anything changes: is it a sample of the stream?
        if v == REJECT:
            self._js_rejected()
            return
        r = core.measurement(k, y, time.monotonic())
        if r == ANSWER:
            self._answer(t0, c0)
        elif r == REPEAT:
            self.pub_tau.publish(self.tau_bytes)  # the same command again (duplicate k)
        if v == RESYNCED:
            self._say("warn", "resync:js", self.js_gate.resync_text())
        if core.events:
            self._drain()

    def _on_q_r(self, raw: bytes) -> None:
        t0 = time.perf_counter()
        c0 = time.thread_time()
        core = self.core
        d = self.q_r_raw.read(raw)
        r = 0
        if d is not None and all(v - v == 0.0 for v in d) and 0 <= d[0] < 9.0e15 \
                and d[0] == int(d[0]):
            k, row = int(d[0]), d[1:]
        else:  # another layout or a bad value: full validation (names the problem)
            try:
                msg = deserialize_message(raw, T.Q_R.type)
                k, row = unpack_array(msg, T.Q_R, name=self.n_q_r)
            except MessageError as ex:
                self._q_r_rejected(reason_of(ex.field, str(ex)), str(ex), ex.k)
                k = None
        if k is not None:
            base = max(core.k_last, 0)
            if k < core.refs.k_floor:
                self._q_r_rejected("past", f"{self.n_q_r}: data[0] (k) = {k} is behind the "
                                   f"current sample {core.k_last} (not used)")
            elif k >= base + Q_R_WINDOW:
                self._q_r_rejected("future", f"{self.n_q_r}: data[0] (k) = {k} is {k - base} "
                                   f"samples ahead of the current sample {core.k_last} (window "
                                   f"{Q_R_WINDOW})")
            elif core.refs.get(k) is not None:  # an unused reference of k is held: keep it
                self.q_r_duplicates += 1
                self._say("warn", "q_r:duplicate", f"ignored {self.n_q_r}: data[0] (k) = {k}: "
                          "a reference for this sample came again (the first one is kept)")
            else:
                try:
                    r = core.put_reference(k, row)
                except ControllerError as ex:  # (the window keeps the ring from filling)
                    self._q_r_rejected("future", f"{self.n_q_r}: {ex}", k)
        if r == ANSWER:
            self._answer(t0, c0)
            self._after_answer()
        if core.events:
            self._drain()

    def _on_check(self) -> None:
        if self.core.check_timeout(time.monotonic()) == ANSWER:
            self._answer(time.perf_counter(), time.thread_time())
            self._after_answer()
        if self.core.events:
            self._drain()

    def _after_answer(self) -> None:
        """A fault raised with this answer: /controller/status at once (after /tau)."""
        if self.core.fault_new:
            self.core.fault_new = False
            self._publish_status("fault")

    # --- slow inputs --------------------------------------------------------------------
    def _on_homing(self, msg) -> None:
        try:
            k, v = unpack_array(msg, T.HOMING_STATE, nan_ok=("offset1", "offset2", "offset3"),
                                name=self.n_homing)
            for i, x in enumerate(v[1:4]):  # NaN before done (no offset yet); never infinite
                if math.isinf(x) or (x != x and v[0] == DONE):
                    raise MessageError(self.n_homing, f"data[{i + 2}] (offset{i + 1})",
                                       "is infinite" if math.isinf(x) else
                                       "is NaN in a done state", k=k)
            self.core.set_homing(k, v[0], v[1:4])
        except (MessageError, ControllerError) as ex:
            self._reject(self.n_homing, ex)
        if self.core.events:
            self._drain()

    def _on_schedule(self, msg) -> None:
        try:
            k_from, v = unpack_array(msg, T.SCHEDULE, name=self.n_schedule)
            self.core.add_schedule(k_from, v[0])
            self._say("info", "schedule_in", f"schedule: from sample {k_from} owner {int(v[0])}")
        except (MessageError, ControllerError) as ex:
            self._reject(self.n_schedule, ex)
        if self.core.events:
            self._drain()

    def _on_trial(self, msg) -> None:
        try:
            tid, v = unpack_array(msg, T.TRIAL, name=self.n_trial)
            self.core.set_trial(make_trial(tid, *v.tolist()))
        except (MessageError, ControllerError) as ex:
            self._reject(self.n_trial, ex)
        if self.core.events:
            self._drain()

    def _on_trial_status(self, msg) -> None:
        """trajectory_node's ``accepted`` answer gives the length of a /trial with n = 0."""
        try:
            st = json.loads(msg.data)
        except ValueError as ex:
            self._reject(self.n_trial_status, f"not JSON: {ex}")
            return
        if not isinstance(st, dict) or st.get("state") != "accepted":
            return  # refused / aborted / finished: nothing for the controller
        tid, k0, n = st.get("trial_id"), st.get("k0"), st.get("n")
        if all(isinstance(v, int) and not isinstance(v, bool) for v in (tid, k0, n)) and n > 0:
            self.core.set_trial_length(tid, k0, n)
        else:
            self._reject(self.n_trial_status, "an 'accepted' status needs integer trial_id, "
                         f"k0 and n > 0, got {tid!r}, {k0!r}, {n!r}")
        if self.core.events:
            self._drain()

    def _on_u_ilc(self, msg) -> None:
        try:
            dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
            self.core.set_u_ilc(parse_feedforward(msg.data, dims, "u_ilc"))
        except ControllerError as ex:
            self._reject(self.n_u_ilc, ex, "; u_ilc unchanged")
        else:  # at once: a trial runner waits for this before it hands the arm over
            self._publish_status("feedforward")
        if self.core.events:
            self._drain()

    def _on_tau_ff(self, msg) -> None:
        try:
            dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
            self.core.set_tau_ff(parse_feedforward(msg.data, dims, "tau_ff"))
        except ControllerError as ex:
            self._reject(self.n_tau_ff, ex, "; tau_ff unchanged")
        else:  # at once: a trial runner waits for this before it hands the arm over
            self._publish_status("feedforward")
        if self.core.events:
            self._drain()

    # --- status -------------------------------------------------------------------------
    def status(self, cause: str = "period") -> dict:
        """The /controller/status JSON; ``cause``: why it is published (period | fault |
        feedforward (a valid /u_ilc or /tau_ff was taken) | exit)."""
        core = self.core
        timing = {key: h.summary() for key, h in (
            ("compute", self.t_compute), ("tau", self.t_tau), ("callback", self.t_all),
            ("callback_cpu", self.t_cpu)) if h.n}
        tr = core.seg_trial if core.owning else core.trial
        return {
            "node": NAME, "cause": cause, "k": int(core.k_last), "owning": core.owning,
            "trial": None if tr is None else {"id": tr.trial_id, "k0": tr.k0, "n": tr.n,
                                              "feedback": tr.feedback},
            "feedback": int(core.seg_feedback), "held": core.held,
            "offset_valid": core.offset_valid, "pending": int(core.pending_k),
            "q_r_max": int(core.refs.k_max),
            "feedforward": {name: None if f is None else {"k0": int(f.k0), "n": int(f.n)}
                            for name, f in (("u_ilc", core.u_ilc), ("tau_ff", core.tau_ff))},
            **core.n, "fault": None if core.fault is None else dict(core.fault),
            "rejected": {t: dict(c) for t, c in self.rejected.items()},
            "rejected_total": sum(sum(c.values()) for c in self.rejected.values()),
            "joint_states_gate": self.js_gate.summary(),
            "q_r_duplicates": self.q_r_duplicates,
            "timing_us": timing, "timed_samples": int(self.n_timed),
        }

    def _publish_status(self, cause: str = "period") -> dict:
        s = self.status(cause)
        self.status_msg.data = json.dumps(s)
        self.pub_status.publish(self.status_msg)
        self.diag.publish(s)
        return s

    def on_exit(self) -> None:
        s = self.status("exit")
        if self.context.ok():
            try:
                self.status_msg.data = json.dumps(s)
                self.pub_status.publish(self.status_msg)
                self.diag.publish(s)
            except Exception:  # noqa: BLE001 - a signal shut the context down meanwhile
                pass
        report_exit(self, NAME, f"finished at sample {s['k']}: {json.dumps(s)}")


NODE_CLASS = ControllerNode  # what rrr-container builds (rrr_common.container)


def main(args=None) -> int:
    return run(ControllerNode, args, name=NAME)


if __name__ == "__main__":
    sys.exit(main())
