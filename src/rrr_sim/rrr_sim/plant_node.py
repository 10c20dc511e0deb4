"""plant_node: the simulated robot (rrr_sim.plant) on the ROS graph, lock-step or real time.

Thin node (docs/development.md): parameters, topics, timers; the physics is the core.
Topics, layouts and the lock-step protocol: docs/interfaces.md.

lock-step (``mode: lockstep``, default): for sample k the node publishes /clock t_k, then
/joint_states, /homing_sensors (and /sim/* if enabled); it steps the plant to k+1 as soon
as the /tau command with index k arrives, inside that subscription callback (no timer on
the critical path). A command for an older sample is ignored (``stale``), one for a future
sample rejected (``rejected``). No command for k within ``command_timeout`` wall seconds:
a throttled error naming topic and sample, zero torque, go on (``timeouts``). Until the
first command arrives the node republishes sample 0 every 100 ms, so start order does not
matter (``start_timeout`` > 0: start anyway after that many seconds).

real time (``mode: realtime``): a 1 kHz wall-clock timer steps the plant with a
zero-order hold of the last valid command; a tick more than ``late_threshold`` past its
slot counts as ``late`` (missed slots are caught up), a tick without a command for the
current sample as ``missed`` (of which ``missed_catch_up``: the slots a late tick steps
after its own, which no controller could answer in time); no valid command for
``command_timeout``: zero torque.

Both modes: a malformed command (wrong size, NaN/inf) is rejected with a throttled error
naming topic and field and counted; the last valid command (or zero) is applied. Torques
beyond the motor limits are saturated by the core (``saturated``). Counters are published
as JSON on /plant/status about every ``status_period`` wall seconds and at the end.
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

from rrr_common import topics as T
from rrr_common import waits
from rrr_common.diagnostics import PERIOD as DIAG_PERIOD
from rrr_common.diagnostics import DiagnosticsPublisher, steady_clock
from rrr_common.looptrace import LatencyHistogram, SchedStat
from rrr_common.msgs import MessageError, unpack_command
from rrr_common.node import publisher, run, wait_acked
from rrr_common.raw import RawArray, RawClock, RawJointState
from rrr_common.params import Param, ParameterError, at_least, declare, greater_than, one_of
from rrr_common.protocol import LOAD_CASES, PLANT_COUNTERS, PLANT_MODES
from rrr_sim.plant import Plant, PlantConfig, PlantConfigError
from rrr_sim.plant_config import EFFECTS

NAME = "plant_node"
START_REPUBLISH = 0.1  # [s] wall: sample 0 is republished this often until a command comes
# [s] real time: background work of the loop process (status, diagnostics, the executor
# drain, the other nodes' timers) runs once the current sample is answered and at least
# this long before the next tick's slot (background_gate; rrr_common.node)
BACKGROUND_SLACK = 0.25e-3


def _effects_rule():
    return ("must list effects of " + ", ".join(EFFECTS), lambda v: all(e in EFFECTS for e in v))


PARAMS = (
    Param("mode", "lockstep", "lockstep: step when the command for the current sample "
          "arrives (sim time on /clock); realtime: a 1 kHz wall-clock timer steps",
          one_of(*PLANT_MODES)),
    Param("seed", 0, "seed of the plant's random effects (start angles, disturbances)",
          at_least(0)),
    Param("plant_config", "", "plant core YAML merged over the packaged plant.yaml "
          "('' = packaged default only)"),
    Param("load", "", "load case override ('' = the plant config's)",
          one_of("", *LOAD_CASES)),
    Param("disable_effects", [], "plant effects to switch off on top of the plant config",
          _effects_rule(), type=Parameter.Type.STRING_ARRAY),
    Param("command_timeout", 0.5, "wall seconds without a /tau command for the current "
          "sample (lockstep) or without any valid command (realtime) before zero torque",
          greater_than(0.0)),
    Param("start_timeout", 0.0, "wall seconds to wait for the first command before "
          "starting anyway (0 = wait for a controller forever)", at_least(0.0)),
    Param("max_samples", 0, "stop (exit 0) after this many steps, i.e. once sample "
          "max_samples is published (0 = run until shut down)", at_least(0)),
    Param("publish_true_state", True, "publish the ground truth /sim/joint_states_true "
          "and /sim/tip_true (if the plant's tip sensor is on)"),
    Param("late_threshold", 0.5e-3, "realtime: a tick later than this past its slot is "
          "counted late [s]", greater_than(0.0)),
    Param("status_period", 0.1, "wall seconds between /plant/status messages",
          greater_than(0.0)),
    Param("recorder_lag", 200, "lockstep: while a trial runner records (/trial/recorded "
          "active), publish sample k only once the runner has taken every stream up to "
          "k - recorder_lag (0 = never wait for it) [samples]", at_least(0)),
    Param("recorder_timeout", 30.0, "lockstep: wall seconds to hold a sample for a lagging "
          "recorder before going on without it (an error; its trial ends incomplete); it "
          "bounds a recorder that vanished: a live one catches up or says it stopped",
          greater_than(0.0)),
)

COUNTERS = PLANT_COUNTERS


class PlantNode(Node):
    def __init__(self, **node_kwargs):
        # node_kwargs: rclpy.node.Node options (cli_args, ... : rrr_common.container)
        super().__init__(NAME, **node_kwargs)
        p = self.p = declare(self, PARAMS)
        waits.check_own(NAME, vars(p), node_kwargs)  # vs the other nodes in its params files
        try:
            cfg = PlantConfig.load(p.plant_config or None)
        except PlantConfigError as ex:
            raise ParameterError("plant_config", f"= {p.plant_config!r}: {ex}") from None
        over = {}
        if p.load:
            over["robot"] = {"load": p.load}
        if p.disable_effects:
            over["effects"] = {e: False for e in p.disable_effects}
        if over:
            cfg = cfg.with_overrides(over)
        self.plant = Plant(cfg, seed=p.seed)
        self.lockstep = p.mode == "lockstep"
        self.exit_code = None
        self.log = self.get_logger()

        self.n = {c: 0 for c in COUNTERS}
        self.timing = {"step": 0.0, "publish": 0.0, "wait": 0.0,  # sums [s], lock-step
                       "recorder_wait": 0.0}
        self.zero = np.zeros(3)
        self.last_tau = self.zero.copy()    # last valid command (ZOH, bad-input fallback)
        self.t_last_valid = None            # wall time of the last valid command
        self.cmd_k = -1                     # realtime: sample index of the held command
        self.started = False
        self.finished = False

        # every sample is published as raw CDR bytes (rrr_common.raw: the same bytes as the
        # rrr_common.msgs packers' messages, ~3 µs instead of ~40 µs per publish)
        self.clock_raw = RawClock()
        self.js = RawJointState()
        self.js_true = RawJointState()
        self.homing = RawArray(T.HOMING_SENSORS)
        self.tip = RawArray(T.TIP_TRUE)
        self.tau_raw = RawArray(T.TAU)
        self.hs_vals = np.zeros(9)
        self.status_msg = String()
        self.qd_enc = np.zeros(3)
        self.q_prev = None

        self.pub_clock = publisher(self, T.CLOCK) if self.lockstep else None
        self.pub_js = publisher(self, T.JOINT_STATES)
        self.pub_homing = publisher(self, T.HOMING_SENSORS)
        self.pub_true = publisher(self, T.JOINT_STATES_TRUE) if p.publish_true_state else None
        self.pub_tip = publisher(self, T.TIP_TRUE) if p.publish_true_state else None
        self.pub_status = publisher(self, T.PLANT_STATUS)
        self.diag = DiagnosticsPublisher(self, "rrr_sim")  # /diagnostics with each status
        # a deep reader queue (the topic's whole history): in real time under load, commands
        # pile up while the plant is stalled; each is taken, checked and counted
        # (stale/rejected) instead of dropped. With 100, a flood of foreign /tau (1000 at
        # 10 kHz) overwrote the owner's command: a 3 s timeout and a zero-torque step
        self.sub_tau = self.create_subscription(T.TAU.type, T.TAU.ros_name, self._on_tau,
                                                T.TAU.qos, raw=True)
        # the trial runner's recording progress (lock-step backpressure, recorder_lag)
        self.rec_k = None          # last sample the active recorder has taken (None: none)
        self.rec_trial = None      # its trial id
        self.rec_given_up = None   # trial id whose recorder timed out (not waited for again)
        self.held = None           # wall time a sample was held for the recorder
        self.sub_rec = self.create_subscription(T.RECORDED.type, T.RECORDED.ros_name,
                                                self._on_recorded, T.RECORDED.qos, raw=True)
        self.hot_subscriptions = [self.sub_tau, self.sub_rec]  # rrr_common.node fast path
        # let the executor (parameter services, QoS events) run only every 50 ms (lock-
        # step) / 0.5 s (real time) instead of 10 ms: each run costs 0.3-1 ms in the
        # composed loop (time off the loop; in real time it delays the next tick)
        self.drain_period = 0.05 if self.lockstep else 0.5
        self.tau_name = self.sub_tau.topic_name   # resolved (namespaced) name, for messages

        steady = steady_clock()  # wall: the watchdog must run while the plant (and /clock) waits
        period = min(0.05, p.command_timeout / 4, p.status_period)
        self.watchdog = self.create_timer(period, self._on_watchdog, clock=steady)
        self.ticker = None
        if not self.lockstep:
            self.ticker = self.create_timer(T.Ts, self._on_tick, clock=steady)
            self.ticker.cancel()  # started by the first command
        # rrr_common.node fast path: the tick is the loop's one per-sample timer; every
        # other timer of the process waits for background_gate()
        self.hot_timers = [self.ticker] if self.ticker is not None else []
        # samples between the nodes composed with the plant are handed over in the loop
        # (rrr_common.handoff): real time, no DDS hop between the tick and its answer;
        # lock-step, 1.03-1.67x the samples/s of the whole graph
        self.local_handoff = True
        self.t_begin = time.monotonic()
        self.t_status = self.t_begin
        self.t_diag = -math.inf               # wall time of the last /diagnostics
        self.k_status = 0
        self.t_sent = self.t_begin          # wall time the current sample was published
        # real time: lateness of each tick (past its slot) and the latency of each valid
        # command (from publishing its sample to its arrival), for the status percentiles
        self.rt_late = LatencyHistogram()
        self.rt_answer = LatencyHistogram()
        # real time: what each late tick waited for (rrr_common.looptrace: a callback of
        # this process's loop, the run queue, the wake-up), counted by cause. The spin loop
        # sets loop_trace; the run-queue wait is this (the loop's) thread's own account.
        self.loop_trace = None
        self.late_causes: dict[str, int] = {}
        self.sched = SchedStat() if not self.lockstep else None
        self.queued_prev = None
        self._t_sent_perf = None            # perf_counter of the same (lock-step timing)
        self.m = self.plant.measure()
        self._publish(self.m)
        self.log.info(f"{p.mode} plant ready at sample {self.m.k}, seed {p.seed}, "
                      f"config {cfg.source or 'packaged plant.yaml'}; waiting for {self.tau_name}")

    # --- per sample --------------------------------------------------------------------
    def _publish(self, m) -> None:
        k = m.k
        if self.pub_clock is not None:
            self.pub_clock.publish(self.clock_raw.pack(k))
        if self.q_prev is None:
            self.q_prev = np.array(m.q, dtype=float)
        else:
            np.subtract(m.q, self.q_prev, out=self.qd_enc)
            self.qd_enc *= 1.0 / T.Ts
            self.q_prev[:] = m.q
        self.pub_js.publish(self.js.pack(k, m.q, self.qd_enc, m.tau))
        v = self.hs_vals
        v[0:3], v[3:6], v[6:9] = m.homing_sensor, m.z_pulse, m.z_latch
        self.pub_homing.publish(self.homing.pack(k, *v.tolist()))
        if self.pub_true is not None:
            self.pub_true.publish(self.js_true.pack(k, m.q_true, m.qd_true, m.tau))
            if m.tip_true is not None:
                t = m.tip_true
                self.pub_tip.publish(self.tip.pack(k, t[0], t[1], t[2]))

    def _step(self, tau) -> None:
        t0 = time.perf_counter()
        m = self.m = self.plant.step(tau)
        t1 = time.perf_counter()
        if self.lockstep and self._recorder_behind(m.k):
            self.held = time.monotonic()   # published by _on_recorded / the watchdog
            self.n["recorder_waits"] += 1
            self.n["samples"] += 1
            self.timing["step"] += t1 - t0
            return
        self._publish(m)
        t2 = time.perf_counter()
        self.timing["step"] += t1 - t0
        self.timing["publish"] += t2 - t1
        self.n["samples"] += 1
        self.t_sent = time.monotonic()
        self._t_sent_perf = t2
        if self.p.max_samples and m.k >= self.p.max_samples:
            self._finish()

    def _on_tau(self, raw: bytes) -> None:
        t_in = time.perf_counter()
        if self.finished:
            return
        try:
            d = self.tau_raw.read(raw)
            if d is not None and 0 <= d[0] < 9.0e15 and d[0] == int(d[0]) \
                    and d[1] - d[1] == 0.0 and d[2] - d[2] == 0.0 and d[3] - d[3] == 0.0:
                k, tau = int(d[0]), np.array(d[1:])
            else:  # another layout or a bad value: full validation (names the problem)
                k, tau = unpack_command(deserialize_message(raw, T.TAU.type),
                                        name=self.tau_name)
        except MessageError as ex:
            self.n["rejected"] += 1
            this = ex.k is not None and ex.k == self.m.k and self.started
            self.log.error(f"rejected command: {ex}; applying the last valid command"
                           + ("" if this else " (waiting for a valid one)"),
                           throttle_duration_sec=1.0)
            if this and self.lockstep:
                self._start_if_needed()
                self._count_wait(t_in)
                self._step(self.last_tau)
            return
        kp = self.m.k
        if k < kp:
            self.n["stale"] += 1
            return
        if k > kp:
            self.n["rejected"] += 1
            self.log.error(f"{self.tau_name}: data[0] (k) = {k} is ahead of the plant's sample "
                           f"{kp}; rejected", throttle_duration_sec=1.0)
            return
        self.last_tau[:] = tau
        now = self.t_last_valid = time.monotonic()
        if not self.lockstep and self.started:
            self.rt_answer.add(now - self.t_sent)
        self._start_if_needed()
        if self.lockstep:
            self._count_wait(t_in)
            self._step(tau)
        else:
            self.cmd_k = k

    def _recorder_behind(self, k: int) -> bool:
        lag = self.p.recorder_lag
        return bool(lag) and self.rec_k is not None and k - self.rec_k > lag

    def _on_recorded(self, raw: bytes) -> None:
        try:
            d = list(deserialize_message(raw, T.RECORDED.type).data)   # 20-50 Hz: no raw path
            f = T.RECORDED.fields
            if len(d) != len(f):
                raise ValueError(f"data has {len(d)} values, expected {len(f)} = "
                                 f"[{', '.join(f)}]")
            for i, x in enumerate(d):
                if not math.isfinite(x):
                    raise ValueError(f"data[{i}] ({f[i]}) is "
                                     + ("NaN" if x != x else "infinite"))
            trial, k, active = (float(x) for x in d)
        except Exception as ex:  # noqa: BLE001 - a message that does not belong: counted
            self.n["rejected"] += 1
            self.log.error(f"{self.sub_rec.topic_name}: {ex}; malformed message ignored",
                           throttle_duration_sec=1.0)
            return
        if active and int(trial) != self.rec_given_up:
            self.rec_trial, self.rec_k = int(trial), int(k)
        elif not active and (self.rec_trial is None or int(trial) == self.rec_trial):
            self.rec_trial = self.rec_k = None
        self._release_if_caught_up()

    def _release_if_caught_up(self, force: bool = False) -> None:
        if self.held is None or (not force and self._recorder_behind(self.m.k)):
            return
        now = time.monotonic()
        self.timing["recorder_wait"] += now - self.held
        self.held = None
        t1 = time.perf_counter()
        self._publish(self.m)
        t2 = time.perf_counter()
        self.timing["publish"] += t2 - t1
        self.t_sent = time.monotonic()
        self._t_sent_perf = t2
        if self.p.max_samples and self.m.k >= self.p.max_samples:
            self._finish()

    def _count_wait(self, t_in: float) -> None:
        t_sent = self._t_sent_perf
        if t_sent is not None:
            self.timing["wait"] += t_in - t_sent

    # --- start, watchdog, real-time tick -----------------------------------------------
    def _start_if_needed(self, reason: str = "") -> None:
        if self.started:
            return
        self.started = True
        self.t_sent = time.monotonic()
        self.t_run = self.t_sent
        if reason:
            self.log.warning(reason)
        else:
            self.log.info(f"first command received; running from sample {self.m.k}")
        if self.ticker is not None:
            self.slot0 = time.monotonic()
            self.j = 0  # ticks since start: slot j is at slot0 + j·Ts
            self.ticker.reset()

    def background_gate(self) -> bool:
        """rrr_common.node: may the loop process run background work now? Real time,
        ticking: only once the current sample's command is in and the next tick's slot is
        at least BACKGROUND_SLACK away (a 0.3-1 ms status or executor drain at another
        moment delays the answer or the tick: late ticks, missed samples). Otherwise
        always."""
        if self.ticker is None or not self.started or self.finished:
            return True
        return (self.cmd_k == self.m.k and self.slot0 + (self.j + 1) * T.Ts
                - time.monotonic() >= BACKGROUND_SLACK)

    def _on_watchdog(self) -> None:
        now = time.monotonic()
        if self.finished:
            return
        if not self.started:
            if self.p.start_timeout and now - self.t_begin >= self.p.start_timeout:
                self._start_if_needed(f"no {self.tau_name} command within start_timeout "
                                      f"{self.p.start_timeout:g} s; starting without one")
                self.t_sent = now - 0.0
            elif now - self.t_sent >= START_REPUBLISH:
                self._publish(self.m)  # sample 0 again: start order does not matter
                self.t_sent = now
        elif self.held is not None:
            if now - self.held >= self.p.recorder_timeout:
                self.n["recorder_timeouts"] += 1
                self.log.error(f"the trial runner recording trial {self.rec_trial} has taken "
                               f"samples only up to {self.rec_k}; sample {self.m.k} held "
                               f"{self.p.recorder_timeout:g} s (recorder_timeout): going on "
                               "without it (its bag will lack samples: the trial is "
                               "incomplete)")
                self.rec_given_up, self.rec_trial, self.rec_k = self.rec_trial, None, None
                self._release_if_caught_up(force=True)
        elif self.lockstep and now - self.t_sent >= self.p.command_timeout:
            self.n["timeouts"] += 1
            self.log.error(f"no {self.tau_name} command for sample {self.m.k} within "
                           f"{self.p.command_timeout:g} s; applying zero torque",
                           throttle_duration_sec=1.0)
            self._t_sent_perf = None
            self._step(self.zero)
        if now - self.t_status >= self.p.status_period:
            self._publish_status(now)
        elif not self.lockstep and now - self.t_diag >= DIAG_PERIOD:
            self.diag.publish(self.status(now))  # real time: not in the same call
            self.t_diag = now

    def _on_tick(self) -> None:
        now = time.monotonic()
        if self.finished:
            return
        slot = self.slot0 + (self.j + 1) * T.Ts
        behind = now - slot
        if behind < 0:  # timer fired early: wait for the next one
            return
        self.rt_late.add(behind)
        queued = self.sched.wait_s() if self.sched is not None else None
        if behind > self.p.late_threshold:
            self.n["late"] += 1
            self._count_late_cause(slot, now, queued)
        self.queued_prev = queued
        if behind > 0.1:  # far behind (machine stalled): re-base instead of a long burst
            self.log.warning(f"realtime: {behind * 1e3:.0f} ms behind at sample {self.m.k}; "
                             "re-basing the wall clock", throttle_duration_sec=1.0)
            self.slot0 = now - (self.j + 1) * T.Ts
            behind = 0.0
        n = 1 + int(behind / T.Ts)  # catch up missed slots
        for i in range(n):
            self.j += 1
            if self.cmd_k == self.m.k:
                tau = self.last_tau
            else:
                self.n["missed"] += 1
                if i:  # a slot stepped in a catch-up: nothing could answer it in time
                    self.n["missed_catch_up"] += 1
                tau = self.last_tau
                if self.t_last_valid is None or now - self.t_last_valid >= self.p.command_timeout:
                    self.n["timeouts"] += 1
                    self.log.error(f"no valid {self.tau_name} command for "
                                   f"{self.p.command_timeout:g} s (sample {self.m.k}); "
                                   "applying zero torque", throttle_duration_sec=1.0)
                    tau = self.zero
            self._step(tau)
            if self.finished:
                return

    def _count_late_cause(self, slot: float, now: float, queued) -> None:
        """Blame a late tick (rrr_common.looptrace): the run-queue wait is the thread's
        since the previous tick (an upper bound of its wait since the slot)."""
        if self.loop_trace is None:
            cause = "unknown (plain executor)"
        else:
            q = (queued - self.queued_prev if queued is not None
                 and self.queued_prev is not None else None)
            cause = self.loop_trace.cause(slot, now, q)
        self.late_causes[cause] = self.late_causes.get(cause, 0) + 1

    # --- status and end ----------------------------------------------------------------
    def status(self, now: float | None = None) -> dict:
        now = time.monotonic() if now is None else now
        n = dict(self.n)
        n["saturated"] = int(getattr(self.plant, "saturation_count", 0))
        steps = max(n["samples"], 1)
        dt = now - self.t_status
        return {
            "node": NAME, "mode": self.p.mode, "k": int(self.m.k), "t": float(self.m.t),
            "started": self.started, "finished": self.finished, **n,
            "rate_hz": round((self.m.k - self.k_status) / dt, 1) if dt > 0 else 0.0,
            "mean_rate_hz": round(n["samples"] / (now - self.t_run), 1)
            if self.started and now > self.t_run else 0.0,
            "timing_us": {key: round(v / steps * 1e6, 1) for key, v in self.timing.items()}
            if self.lockstep else self._rt_timing(),
            **({} if self.lockstep else {
                "late_causes": dict(self.late_causes),
                "loop_us": self.loop_trace.busy_us() if self.loop_trace is not None else {}}),
        }

    def _rt_timing(self) -> dict:
        """Real time: percentiles [µs] of the tick lateness (``tick_late``) and of the
        command latency (``answer``: sample published -> its /tau in), since the start
        (rrr_common.looptrace.LatencyHistogram: 1 µs bins)."""
        out = {}
        for key, hist in (("tick_late", self.rt_late), ("answer", self.rt_answer)):
            if hist.n:
                out[key] = hist.summary()
        return out

    def _publish_status(self, now: float, final: bool = False) -> dict:
        s = self.status(now)
        self.status_msg.data = json.dumps(s)
        self.pub_status.publish(self.status_msg)
        # /diagnostics with each status in lock-step; in real time every
        # diagnostics.PERIOD (1 s), by a watchdog call that publishes no status (one
        # background job is one of them: _on_watchdog), and at the end: at 10 Hz, with
        # each status, it made late ticks (rrr_common.looptrace: 'timer _on_watchdog')
        if self.lockstep or final:
            self.diag.publish(s)
            self.t_diag = now
        self.t_status, self.k_status = now, self.m.k
        return s

    def _finish(self) -> None:
        self.finished = True
        if self.ticker is not None:
            self.ticker.cancel()
        s = self._publish_status(time.monotonic(), final=True)
        self.log.info(f"finished at sample {self.m.k}: {json.dumps(s)}")
        self.exit_code = 0

    def on_exit(self) -> None:
        """Give subscribers the last samples: wait (<= 1 s) until all are acknowledged."""
        if self.context.ok():
            wait_acked((self.pub_js, self.pub_homing, self.pub_true, self.pub_tip,
                        self.pub_status, self.pub_clock))


NODE_CLASS = PlantNode  # what rrr-container builds (rrr_common.container)


def main(args=None) -> int:
    return run(PlantNode, args, name=NAME)


if __name__ == "__main__":
    sys.exit(main())
