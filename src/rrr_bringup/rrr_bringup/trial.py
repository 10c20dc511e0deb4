"""The trial runner node: home, run a trial, record it to a bag, hand back to homing.

:class:`TrialRunner` (an rclpy node in its own context, spun in a thread) follows
docs/architecture.md "A trial, sample by sample":

1. publish /trial/status awaiting_homing (with ``after``, the previous hand-back or -1) and
   wait for /homing/state = done at sample k_done > after (lock-step homing holds the arm
   from k_done + TRIAL_WAIT until this trial's /trial comes: rrr_control.homing);
2. k0 = k_done + start_delay; publish the trial's whole-trial feedforward, if it has one
   (/u_ilc of a learning or FRF trial, /tau_ff of an identification trial, keyed by k0),
   then /trial [trial_id, k0, n, feedback] (n = the plan's sample count, computed here
   from the trajectory node's parameters, or 0 if unknown);
3. wait for trajectory_node's /trial/status: refused -> error naming the sample and the
   reason, nothing run, exit 2; accepted -> wait until /controller/status says the
   controller holds the feedforward, then publish /schedule [k0, 2] (if k0 is already
   too close the trial is not started: "start_delay too short", the arm stays with homing);
4. record every 1 kHz topic (/joint_states, /tau, /p_r, /q_r, /e, /controller/state,
   /homing_sensors, /sim/joint_states_true, /sim/tip_true) for k0 … k0+n−1, plus the event
   topics (/trial, /schedule, /homing/state, /plant/status, /trial/status,
   /controller/status, /tau_ff, /u_ilc), into a rosbag2 folder (MCAP, written with
   rosbags: recorder.py), stamped with sample time k·Ts; progress about twice a second;
5. the hand-back /schedule [k0+n+margin, 1] goes out right after [k0, 2], before the
   trial runs (thousands of samples ahead: a runner lagging behind the plant cannot make
   it late); at the end /trial/status finished; summary.json, summary.md and plots
   (analysis.py) into the trial's folder.

Faults: a node of the graph dies (with --bringup / the Graph API: the process monitor),
or /e makes no progress for ``fault_timeout`` wall seconds -> the trial is aborted: the
bag recorded so far is closed (readable), the summary says aborted and why, /trial/status
aborted is published, and the arm is NOT handed back to homing: [k0+n+margin, 2] overrides
the hand-back (the controller holds, or the plant goes to zero torque after its
command_timeout: safe by default); a fault the controller reports is handed back. Exit codes: 0 all trials finished,
1 a trial aborted (or the graph failed), 2 a trial refused / bad arguments.

The parts: the recorded streams and their bookkeeping (:mod:`rrr_bringup.trial_streams`),
the plan length (:mod:`rrr_bringup.trial_plan`), the summaries
(:mod:`rrr_bringup.trial_summary`), signal handling (:mod:`rrr_bringup.signals`) and the
``rrr-trial`` command (:mod:`rrr_bringup.trial_cli`).
"""
from __future__ import annotations

import collections
import json
import math
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import Float64MultiArray, String

from rrr_bringup.analysis import write_summary
from rrr_bringup.bag_recover import RUNNING, RUNNING_REASON
from rrr_bringup.graph import Graph, ensure_env
from rrr_bringup.graph_config import EXIT_CONFIG, GraphError, check_waits
from rrr_bringup.recorder import (CHECKPOINT_PERIOD, BagWriter, k_of_float64_array,
                                  k_of_joint_state)
from rrr_bringup.signals import signal_name, signals_held
from rrr_bringup.trial_plan import PLAN_KEYS
from rrr_bringup.trial_streams import (EVENTS, MAX_JUMP, OPTIONAL, READER_DEPTH, REQUIRED,
                                       STREAM_NAMES, STREAMS, Recording, event_values,
                                       k_or_none, status_id, status_json, status_kind, take)
from rrr_bringup.trial_summary import summarise, summarise_all
from rrr_common import topics as T
from rrr_common.qos import SCHEDULE_DEPTH, with_depth
from rrr_common.node import spin
from rrr_common.protocol import (FEEDBACK_IDS, OWNER_CONTROLLER, OWNER_HOMING,
                                 PLANT_COUNTERS, is_pacer_ready)
from rrr_common.samples import SampleGate
from rrr_control.homing import PHASE_INDEX, PHASES, start_delay_problem


DONE, FAILED = PHASE_INDEX["done"], PHASE_INDEX["failed"]


RECORDED_EVERY = 20
"""[samples] The runner publishes /trial/recorded when its k has advanced this much ..."""
RECORDED_PERIOD = 0.05
"""[s] ... or this long after the last one (a stalled stream is reported too)."""

END_WAIT = 3.0
"""[s] After the last sample of /e, how long the runner waits for the other streams'
missing samples before it calls the trial incomplete. A sample the runner's port lost
(the runner starved of CPU: one CPU hog beside a real-time trial on 2 cores) comes again
once its reliable writer learns of the loss (heartbeat every 50 ms, config/fastdds.xml)
and is sent again by it, which on a loaded machine took more than the 1 s this once was
(the last 57-388 samples of /tau and /e missing, two trials in seven). A trial whose
streams are whole ends at once."""


PARAM_RETRY_S = 1.0
"""[s] A parameter-service request (list, get, set) not answered within this is sent
again (TrialRunner._ask: Fast DDS may drop the reply to a just-made client)."""

PARAM_TIMEOUT_S = 30.0
"""[s] How long TrialRunner.remote_params waits for a node's parameter services before it
says the node does not answer. The first call of a process that has just started bears the
discovery of both sides' endpoints: with two CPU hogs on 2 cores, ilc_node restarted next
to a running graph (test_ilc_node) got no answer from plant_node within the 10 s this
once was (CI run); a graph that is up answers in well under a second."""

PARAM_SLOW_S = 5.0
"""[s] remote_params logs an answer that took longer than this (how long)."""


GUARD_MAX = 200
"""[samples] The runner does not start a trial accepted less than
min(max(20, start_delay/10), GUARD_MAX) samples before its k0 (the schedule entry would be late). Below
rrr_control.homing.HANDOVER_WAIT, where lock-step homing waits for that entry."""


EXIT_OK, EXIT_ABORTED, EXIT_REFUSED = 0, 1, 2


class TrialError(RuntimeError):
    """A trial could not run; ``code`` is the exit code (2 refused, 1 otherwise)."""

    def __init__(self, message: str, code: int = EXIT_ABORTED):
        self.code = code
        super().__init__(message)


def error_exit_code(ex: Exception) -> int:
    """The exit code of a command stopped by a TrialError (its ``code``) or a GraphError
    (its ``returncode``): EXIT_REFUSED for a refused trial or a bad configuration,
    EXIT_ABORTED otherwise."""
    rc = getattr(ex, "code", None) or getattr(ex, "returncode", None)
    return EXIT_REFUSED if rc == EXIT_REFUSED else EXIT_ABORTED


@dataclass
class TrialSpec:
    trajectory: str = "writing"
    feedback: str = "pd"
    n: int | None = None          # None: from the trajectory config (0 if unknown)
    name: str = ""                # folder name (default NN_<trajectory>_<feedback>)
    trial_id: int | None = None
    tau_ff: "np.ndarray | None" = None   # (n, 3) [N·m] whole-trial torque feedforward (/tau_ff)
    u_ilc: "np.ndarray | None" = None    # (n, 3) [rad/s²] whole-trial feedforward (/u_ilc)

    def feedforwards(self) -> list[tuple[str, "np.ndarray"]]:
        """(topic name, array) of each feedforward the trial publishes."""
        return [(name, ff) for name, ff in (("/tau_ff", self.tau_ff), ("/u_ilc", self.u_ilc))
                if ff is not None]


@dataclass
class TrialResult:
    spec: TrialSpec
    status: str                   # finished | incomplete | aborted | refused | interrupted
    reason: str = ""
    trial_id: int = 0
    k0: int = -1
    n: int = 0
    folder: Path | None = None
    bag: Path | None = None
    meta: dict = field(default_factory=dict)
    summary: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "finished"


class TrialRunner:
    """The runner node (its own rclpy context, spun in a thread) and the trial protocol.

    ``graph``: the Graph whose processes are watched for faults (None: attach mode,
    faults by /e progress only). ``echo``: print progress lines. ``ros_args`` (the
    command line's ``--ros-args ...``) and ``parameter_services``: for a process that is a
    ROS node of its own (rrr_ilc's ilc_node), its parameters on :attr:`node`.
    """

    def __init__(self, graph: Graph | None = None, namespace: str | None = None,
                 start_delay: int = 500, margin: int = 500, fault_timeout: float = 5.0,
                 homing_timeout: float = 180.0, accept_timeout: float = 30.0,
                 progress: bool = True, name: str = "trial_runner", streams=None,
                 plots: bool = True, ros_args: list[str] | None = None,
                 parameter_services: bool = False):
        ensure_env()
        self.graph = graph
        self.plots = plots   # PNGs of each analysed trial (summary.json/md always)
        if graph is not None:  # no /e progress for fault_timeout: the outermost wait
            check_waits(graph.cfg.nodes, graph.mode, graph.cfg.source,
                        {"fault_timeout": float(fault_timeout)})
            problem = start_delay_problem(int(start_delay)) if graph.mode == "lockstep" else None
            if problem:
                raise GraphError(f"trial runner: {problem}", returncode=EXIT_CONFIG)
        ns = graph.namespace if (graph is not None and namespace is None) else (namespace or "")
        self.namespace = ns
        self.start_delay, self.margin = int(start_delay), int(margin)
        self.fault_timeout, self.homing_timeout = float(fault_timeout), float(homing_timeout)
        self.accept_timeout = float(accept_timeout)
        self.progress = progress
        self.ctx = Context()
        # ros_args: a node that is a ROS node of its own (rrr_ilc's ilc_node) passes its
        # --ros-args (params file, remaps) and declares its parameters on self.node
        rclpy.init(context=self.ctx, args=ros_args)
        self.node = Node(name, namespace=ns or "/", context=self.ctx,
                         start_parameter_services=parameter_services)
        self.node.exit_code = None
        self.log = self.node.get_logger()
        self._rec: Recording | None = None
        self.k_seen: dict[str, int] = {}
        self.gates: dict[str, SampleGate] = {}
        self.unreadable: collections.Counter = collections.Counter()  # stream: no k
        self.results: list[TrialResult] = []   # every trial run_trial started, in order
        self.controller_statuses: list[tuple[int, dict]] = []
        self._lock = threading.Lock()
        self._seq = 0
        self.homing_states: list[tuple[int, tuple, bytes]] = []   # (seq, values, raw)
        self.trial_statuses: list[tuple[int, dict]] = []
        self.plant_statuses: list[dict] = []
        self.names: dict[str, str] = {}
        subs = []
        want = None if streams is None else {getattr(t, "name", t) for t in streams} | {
            T.JOINT_STATES.name, T.E.name}
        self.streams = [t for t in STREAMS if want is None or t.name in want]
        for t in self.streams:
            kf = k_of_joint_state if t.type.__name__ == "JointState" else k_of_float64_array
            qos = QoSProfile(history=t.qos.history, depth=READER_DEPTH,
                             reliability=t.qos.reliability, durability=t.qos.durability)
            self.k_seen[t.name] = -1
            self.gates[t.name] = SampleGate(t.name, max_jump=MAX_JUMP)
            sub = self.node.create_subscription(t.type, t.ros_name, self._stream_cb(t.name, kf),
                                                qos, raw=True)
            subs.append(sub)
            self.names[t.name] = sub.topic_name
        handlers = {T.TRIAL.name: self._on_trial, T.SCHEDULE.name: self._on_schedule,
                    T.HOMING_STATE.name: self._on_homing_state,
                    T.PLANT_STATUS.name: self._on_plant_status,
                    T.TRIAL_STATUS.name: self._on_trial_status,
                    T.CONTROLLER_STATUS.name: self._on_controller_status,
                    # the runner's own feedforward, recorded so the bag holds what was applied
                    T.TAU_FF.name: lambda data: self._record_event(T.TAU_FF.name, None, data),
                    T.U_ILC.name: lambda data: self._record_event(T.U_ILC.name, None, data)}
        for t in EVENTS:
            qos = QoSProfile(history=t.qos.history, depth=max(t.qos.depth, 16),
                             reliability=t.qos.reliability, durability=t.qos.durability)
            sub = self.node.create_subscription(t.type, t.ros_name, handlers[t.name], qos,
                                                raw=True)
            subs.append(sub)
            self.names[t.name] = sub.topic_name
        self.subs = subs
        self.node.hot_subscriptions = subs
        self.pub_trial = self.node.create_publisher(T.TRIAL.type, T.TRIAL.ros_name, T.TRIAL.qos)
        self.pub_schedule = self.node.create_publisher(
            T.SCHEDULE.type, T.SCHEDULE.ros_name, with_depth(T.SCHEDULE.qos, SCHEDULE_DEPTH))
        self.pub_ff = {t.name: self.node.create_publisher(t.type, t.ros_name, t.qos)
                       for t in (T.TAU_FF, T.U_ILC)}
        self.pub_status = self.node.create_publisher(T.TRIAL_STATUS.type,
                                                     T.TRIAL_STATUS.ros_name,
                                                     T.TRIAL_STATUS.qos)
        self.pub_recorded = self.node.create_publisher(T.RECORDED.type, T.RECORDED.ros_name,
                                                       T.RECORDED.qos)
        self._recorded_last = (None, -2, 0.0)   # (trial id, k, wall) of the last /trial/recorded
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._spin, name="trial-runner", daemon=True)
        self._thread.start()
        self.handback_k: int | None = None   # k_from of the last hand-back to homing
        # A graph this runner will see start: homing waits for the runner's schedule entry
        # [0, homing] (published once the plant is seen), so the runner is listening when
        # homing ends and k0 = k_done + start_delay is met on every run (reproducible
        # hand-over)
        self._start_homing = False
        if graph is not None and not graph.procs and "homing_node" in graph.names:
            graph.set_param("homing_node", "own_at_start", False)
            self._start_homing = True
        self.next_id = 1
        self.hooks: list = []   # fn(event, k): "start" at the trial's first /e, "end" after its last

    # --- ROS side (spin thread) -----------------------------------------------------------
    def _spin(self) -> None:
        try:
            spin(self.node)
        except BaseException as ex:  # reported by the main thread
            self.error = ex

    def _stream_cb(self, name: str, kf):
        k_seen = self.k_seen
        gate = self.gates[name]

        def cb(data):
            k = k_or_none(kf, data)
            if k is None:
                self.unreadable[name] += 1
                return
            if not take(gate, k):
                return  # far ahead of the stream: not its sample (counted in the gate)
            k_seen[name] = gate.k_last
            r = self._rec
            if r is not None and r.k0 <= k < r.k_end:
                r.q.append((name, k, data))
        return cb

    def _next_seq(self) -> int:
        with self._lock:
            self._seq += 1
            return self._seq

    def _record_event(self, name: str, k, data) -> None:
        r = self._rec
        if r is not None:
            if k is None or not isinstance(k, (int, float)) or not math.isfinite(k) \
                    or abs(k) > 1e15:  # unreadable: stamped with the current sample
                k = max(self.k_now, 0)
            r.q.append((name, int(max(k, 0)), data))

    def _on_trial(self, data) -> None:
        v = event_values(data)
        self._record_event(T.TRIAL.name, v[1] if len(v) > 1 else None, data)

    def _on_schedule(self, data) -> None:
        v = event_values(data)
        self._record_event(T.SCHEDULE.name, v[0] if v else None, data)

    def _on_homing_state(self, data) -> None:
        v = event_values(data)
        if len(v) >= 2 and all(math.isfinite(x) for x in v[:2]):  # k and phase readable
            self.homing_states.append((self._next_seq(), v, data))
        else:
            self.unreadable[T.HOMING_STATE.name] += 1
        self._record_event(T.HOMING_STATE.name, v[0] if v else None, data)

    def _on_controller_status(self, data) -> None:
        st = status_json(data)
        self.controller_statuses.append((self._next_seq(), st))
        if len(self.controller_statuses) > 2000:
            del self.controller_statuses[:1000]
        k = st.get("k")
        self._record_event(T.CONTROLLER_STATUS.name, k if isinstance(k, (int, float)) else None,
                           data)

    def controller_fault(self, trial_id: int, k0: int, k_last: int) -> dict | None:
        """The latest fault /controller/status reports for this trial (its id, or a sample
        in k0..k_last), or None."""
        for _, st in reversed(list(self.controller_statuses)):
            f = st.get("fault")
            if not isinstance(f, dict):
                continue
            fid, fk = f.get("trial_id"), f.get("k")
            if fid == trial_id or (isinstance(fk, (int, float)) and k0 <= fk <= k_last):
                return f
        return None

    def _on_plant_status(self, data) -> None:
        st = status_json(data)
        self.plant_statuses.append(st)
        if len(self.plant_statuses) > 2000:
            del self.plant_statuses[:1000]
        self._record_event(T.PLANT_STATUS.name, st.get("k"), data)

    def _on_trial_status(self, data) -> None:
        st = status_json(data)
        self.trial_statuses.append((self._next_seq(), st))
        k = st.get("k", st.get("sample"))
        self._record_event(T.TRIAL_STATUS.name, k if isinstance(k, (int, float)) else None, data)

    @property
    def k_now(self) -> int:
        """The plant's latest sample seen on /joint_states (-1 before any)."""
        return self.k_seen[T.JOINT_STATES.name]

    # --- helpers (main thread) ----------------------------------------------------------
    def _check(self, what: str) -> None:
        """Raise TrialError if the runner's spin thread or a graph node has died."""
        if self.error is not None:
            raise TrialError(f"{what}: the runner's ROS thread failed: {self.error!r}")
        if self.graph is not None:
            dead = self.graph.dead_nodes()
            if dead:
                raise TrialError(f"{what}: {dead[0].describe(8)}")

    def announce(self, trial_id: int | None = None) -> None:
        """Say on /trial/status that the next trial (``trial_id``, default the next id) awaits
        homing's next done, before :meth:`run_trial` is called. A session that computes
        between trials (an update from the last bag) calls this right after a trial: lock-step
        homing, once done, then holds the arm for that trial's /trial (bounded by
        homing_node.handover_timeout) however long the computation takes, so the trial's k0 =
        k_done + start_delay stays reproducible. run_trial announces again (the same status)."""
        after = self.handback_k if self.handback_k is not None else -1
        self._publish_status(trial_id=self.next_id if trial_id is None else int(trial_id),
                             status="awaiting_homing", after=after)

    def _publish_status(self, **kw) -> None:
        kw.setdefault("by", "trial_runner")
        kw.setdefault("k", self.k_now)
        msg = String()
        msg.data = json.dumps(kw)
        self.pub_status.publish(msg)

    def wait_for_graph(self, timeout: float = 30.0) -> None:
        """Wait until the plant's /joint_states and the homing node's /homing/state are
        matched (publishers seen)."""
        end = time.monotonic() + timeout
        want = {T.JOINT_STATES.name: self.subs[0]}
        while time.monotonic() < end:
            self._check("waiting for the graph")
            if all(s.get_publisher_count() > 0 for s in want.values()) and self.k_now >= 0 \
                    and (not self._start_homing or self._pacer_ready()):
                if self._start_homing:  # (latched: a homing node matched later gets it too)
                    self._start_homing = False
                    sch = Float64MultiArray()
                    sch.data = [0.0, float(OWNER_HOMING)]
                    self.pub_schedule.publish(sch)
                    self._say("[trial] homing starts (schedule [0, homing])")
                return
            time.sleep(0.05)
        if self.k_now >= 0 and not self._pacer_ready():
            raise TrialError(f"trajectory_node said no 'ready' on /trial/status within "
                             f"{timeout:g} s: it has no /clock (see its log)")
        raise TrialError(f"no publisher of {self.names[T.JOINT_STATES.name]} after {timeout:g} s "
                         "(is the graph running, in this ROS_DOMAIN_ID and namespace?)")

    def _pacer_ready(self) -> bool:
        """trajectory_node (if the graph has one) has its first /clock: it said "ready" on
        /trial/status. Homing starts only then: a trajectory_node whose /clock reader was
        discovered late would otherwise judge the trial's k0 by a sample it never saw (it
        refused trials as late about 1 in 20 starts). The plant republishes sample 0
        every 100 ms meanwhile."""
        if self.graph is None or "trajectory_node" not in self.graph.names:
            return True
        return any(is_pacer_ready(st) for _, st in list(self.trial_statuses))

    def wait_homed(self, after_k: int = -1, timeout: float | None = None) -> tuple[int, tuple, bytes]:
        """The first /homing/state 'done' with k > after_k: (k_done, values, raw)."""
        timeout = self.homing_timeout if timeout is None else timeout
        end = time.monotonic() + timeout
        t_print = 0.0
        seen = 0
        while True:
            self._check("homing")
            states = self.homing_states
            for i in range(seen, len(states)):
                _, v, raw = states[i]
                if len(v) >= 2 and int(v[1]) == DONE and v[0] > after_k:
                    return int(v[0]), v, raw
                if len(v) >= 2 and int(v[1]) == FAILED and v[0] > after_k:
                    raise TrialError(f"homing failed at sample {int(v[0])} (see the homing_node "
                                     "log)")
            seen = len(states)
            now = time.monotonic()
            if now > end:
                last = states[-1][1] if states else None
                phase = "no /homing/state at all" if last is None else \
                    f"last /homing/state phase {int(last[1])} at sample {int(last[0])}"
                raise TrialError(f"homing not done after {timeout:g} s ({phase}; plant at sample "
                                 f"{self.k_now})")
            if self.progress and now - t_print >= 2.0 and self.k_now >= 0:
                t_print = now
                name = _phase_name(int(states[-1][1][1])) if states else \
                    "waiting for /homing/state"
                self._say(f"[trial] homing: {name} (plant at sample {self.k_now})")
            time.sleep(0.01)

    def _say(self, text: str, end: str = "\n") -> None:
        if self.progress:
            sys.stdout.write(text + end)
            sys.stdout.flush()

    def _wait_accept(self, trial_id: int, k0: int, seq0: int) -> tuple[str, dict]:
        end = time.monotonic() + self.accept_timeout
        seen = 0
        while time.monotonic() < end:
            self._check("waiting for /trial/status")
            sts = self.trial_statuses
            for i in range(seen, len(sts)):
                seq, st = sts[i]
                if seq <= seq0 or st.get("by") == "trial_runner":
                    continue
                sid = status_id(st)
                if sid is not None and sid != trial_id:
                    continue
                if "k0" in st and isinstance(st["k0"], (int, float)) and int(st["k0"]) != k0:
                    continue
                kind = status_kind(st)
                if kind in ("accepted", "refused", "rejected", "invalid"):
                    return ("accepted" if kind == "accepted" else "refused"), st
            seen = len(sts)
            time.sleep(0.005)
        raise TrialError(f"no accepted/refused /trial/status for trial {trial_id} within "
                         f"{self.accept_timeout:g} s (is trajectory_node running?)")

    def _wait_feedforward(self, topic: str, trial_id: int, k0: int, n: int) -> None:
        """Wait (accept_timeout) until /controller/status says the controller holds the
        trial's feedforward on ``topic`` with this k0 and n (its ``feedforward`` field), so
        the trial never starts without it (lock-step homing holds the arm meanwhile)."""
        end = time.monotonic() + self.accept_timeout
        key = topic.strip("/")
        while time.monotonic() < end:
            self._check(f"waiting for the controller to hold {topic}")
            for _, st in reversed(list(self.controller_statuses)):
                ff = (st.get("feedforward") or {}).get(key)
                if isinstance(ff, dict) and ff.get("k0") == k0 and ff.get("n") == n:
                    return
            time.sleep(0.005)
        raise TrialError(f"trial {trial_id}: controller_node did not report {topic} for k0 = "
                         f"{k0}, n = {n} within {self.accept_timeout:g} s (/controller/status "
                         f"'feedforward'); not started")

    def _plant_counters(self, k_lo: int, k_hi: int | None) -> dict | None:
        """Differences of the plant's counters between the last status at or before k_lo
        and the first at or after k_hi (None if there are not two such statuses)."""
        sts = [s for s in list(self.plant_statuses) if isinstance(s.get("k"), int)]
        before = [s for s in sts if s["k"] <= k_lo]
        after = [s for s in sts if k_hi is not None and s["k"] >= k_hi]
        if not before or not after:
            return None
        a, b = before[-1], after[0]
        out = {k: int(b.get(k, 0)) - int(a.get(k, 0)) for k in PLANT_COUNTERS if k in b}
        if isinstance(b.get("late_causes"), dict):  # real time: what the late ticks waited for
            ca = a.get("late_causes") if isinstance(a.get("late_causes"), dict) else {}
            d = {c: int(v) - int(ca.get(c, 0)) for c, v in b["late_causes"].items()}
            out["late_causes"] = {c: v for c, v in sorted(d.items(), key=lambda kv: -kv[1])
                                  if v > 0}
        out["window"] = [a["k"], b["k"]]
        out["mode"] = b.get("mode")
        return out

    def _ask(self, request, end: float, what: str, check: bool = False):
        """The result of a parameter-service call, ``request()`` re-issued every
        ``PARAM_RETRY_S`` until one answers or ``end`` (monotonic) passes (None then).

        Only for idempotent requests (list, get, set to given values). Fast DDS drops a
        service reply when the server has not yet matched the new client's reply reader,
        though the client already sees the server (wait_for_services true): a client made
        right after a node (re)starts then waits in vain for that one reply (measured: 1 in
        2 restarts of ilc_node in test_ilc_node). A second request goes out once both
        sides have matched."""
        futures = []
        nxt = 0.0
        while True:
            now = time.monotonic()
            for f in futures:
                if f.done() and f.result() is not None:
                    return f.result()
            if now >= end:
                return None
            if now >= nxt:
                futures.append(request())
                nxt = now + PARAM_RETRY_S
            if check:
                self._check(what)
            time.sleep(0.005)

    def remote_params(self, node: str = "trajectory_node", timeout: float = PARAM_TIMEOUT_S,
                      prefixes: tuple = ()) -> dict:
        """The trajectory parameters (``PLAN_KEYS``, and ``prefixes``) of a running node
        (dotted name -> value) over its parameter services; {} if it does not answer
        within ``timeout``. An answer slower than ``PARAM_SLOW_S`` is logged (how long)."""
        from rclpy.parameter import parameter_value_to_python
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node)
        try:
            t0 = time.monotonic()
            end = t0 + timeout
            if not client.wait_for_services(timeout_sec=timeout):
                return {}
            listed = self._ask(client.list_parameters, end, f"listing {node}'s parameters")
            if listed is None:
                return {}
            names = [n for n in listed.result.names
                     if n.split(".", 1)[0] in PLAN_KEYS + prefixes]
            out = {}
            # one request per name: a single undeclared or unset one empties a batch reply
            for name in names:
                got = self._ask(lambda: client.get_parameters([name]), end,
                                f"reading {node}'s {name}")
                if got is None or not got.values:
                    continue
                v = parameter_value_to_python(got.values[0])
                if v is not None:
                    out[name] = list(v) if isinstance(v, (list, tuple)) else v
            took = time.monotonic() - t0
            if took > PARAM_SLOW_S:
                self.node.get_logger().warning(
                    f"{node}'s parameters took {took:.1f} s to read (a slow machine or a "
                    "node that has just started)")
            return out
        finally:
            client.destroy() if hasattr(client, "destroy") else None

    def set_remote_params(self, values: dict, node: str = "trajectory_node",
                          timeout: float = 20.0) -> None:
        """Set parameters of a running node (between trials: trajectory_node takes a new
        plan only after validating it); TrialError naming the node's reason if it refuses
        or does not answer within ``timeout``."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient

        client = AsyncParameterClient(self.node, node)
        try:
            t0 = time.monotonic()
            end = t0 + timeout
            if not client.wait_for_services(timeout_sec=timeout):
                raise TrialError(f"{node} has no parameter services within {timeout:g} s")
            params = [Parameter(k, value=v) for k, v in values.items()]
            # setting the same values again is idempotent (a lost reply is asked again)
            got = self._ask(lambda: client.set_parameters(params), end,
                            f"setting parameters of {node}", check=True)
            if got is None:
                raise TrialError(f"{node} did not answer the parameter change within {timeout:g} s")
            for (k, v), r in zip(values.items(), got.results):
                if not r.successful:
                    raise TrialError(f"{node} refused {k} = {v!r}: {r.reason}", EXIT_REFUSED)
        finally:
            client.destroy() if hasattr(client, "destroy") else None

    # --- one trial ------------------------------------------------------------------------
    def run_trial(self, spec: TrialSpec, out: str | Path, analyse: bool = True) -> TrialResult:
        """Home (wait), run, record and summarise one trial into ``out``/<name>/.

        ``analyse=False``: only close the bag; :meth:`summarise` later (the analysis takes
        seconds, during which the next homing's ``done`` would pass unseen: a trial
        following at once keeps k0 = k_done + start_delay only if the runner is waiting)."""
        trial_id = spec.trial_id if spec.trial_id is not None else self.next_id
        self.next_id = trial_id + 1
        name = spec.name or f"{trial_id:02d}_{spec.trajectory}_{spec.feedback}"
        folder = Path(out) / name
        res = TrialResult(spec, "aborted", trial_id=trial_id, folder=folder)
        self.results.append(res)
        fb = FEEDBACK_IDS[spec.feedback]
        n_req = int(spec.n or 0)
        for topic, ff in spec.feedforwards():
            ff = np.asarray(ff, dtype=float)
            if ff.ndim != 2 or ff.shape[1] != 3 or ff.shape[0] != n_req or \
                    not np.all(np.isfinite(ff)):
                raise TrialError(f"trial {trial_id}: {topic.strip('/')} must be {n_req or 'n'} "
                                 f"x 3 finite values (one row per trial sample), got shape "
                                 f"{ff.shape}", EXIT_REFUSED)

        bag_path = folder / "bag"
        if bag_path.exists():
            raise TrialError(f"{bag_path} exists already: choose another --out", EXIT_REFUSED)
        msg = Float64MultiArray()
        bag = None
        try:
            # the folder and its bag, ready before homing ends (/trial goes out at once),
            # are made whole before a Ctrl-C is let through: it ends in the except below
            with signals_held():
                folder.mkdir(parents=True, exist_ok=True)
                bag = BagWriter(bag_path)
                for t in (*self.streams, *EVENTS):
                    bag.add_topic(self.names[t.name], t.type, t.qos)
            self.wait_for_graph()
            after = self.handback_k if self.handback_k is not None else -1
            # lock-step homing, once done after `after`, holds the arm TRIAL_WAIT samples
            # later until this trial's /trial comes (rrr_control.homing.trial_pending)
            self._publish_status(trial_id=trial_id, status="awaiting_homing", after=after)
            k_done, hstate, hraw = self.wait_homed(after)
        except BaseException as ex:  # nothing of the trial recorded: an empty, closed bag
            try:  # homing stops waiting for this trial (best effort: we are failing anyway)
                self._publish_status(trial_id=trial_id, status="aborted",
                                     reason=f"before homing was done: {ex}")
            except Exception:  # noqa: BLE001 - the original error is what matters
                pass
            if bag is not None:   # None: the bag could not be made (the error says why)
                bag.close()
                res.bag = bag_path
            folder.mkdir(parents=True, exist_ok=True)  # for the summary
            res.status = "interrupted" if isinstance(ex, KeyboardInterrupt) else "aborted"
            res.reason = (f"{signal_name(ex)} at sample {self.k_now} before homing was done"
                          if isinstance(ex, KeyboardInterrupt) else str(ex))
            res.meta = {"name": name, "trial_id": trial_id, "trajectory": spec.trajectory,
                        "feedback": spec.feedback, "status": res.status, "reason": res.reason}
            summarise(res, plots=False)
            raise
        k0 = k_done + self.start_delay
        late_note = ""
        if self.k_now > k0 - self.start_delay // 2:
            # attached long after homing finished: start from the current sample instead
            k0 = self.k_now + 2 * self.start_delay
            late_note = (f"homing was done at sample {k_done}, the plant is at {self.k_now}: "
                         f"k0 = {k0} from the current sample (not reproducible)")
        rec = Recording(k0, n_req or None)
        for gate in self.gates.values():   # the trial's streams start at k0 (a jump)
            gate.expect(k0)
        self._rec = rec  # from here every message of the window goes to the bag
        seq0 = self._seq
        for topic, ff in spec.feedforwards():   # before /trial: the controller selects it
            self.pub_ff[topic].publish(feedforward_message(ff, k0))
        msg.data = [float(trial_id), float(k0), float(n_req), float(fb)]
        self.pub_trial.publish(msg)
        if late_note:
            self.log.warning(late_note)
        res.k0 = k0
        offset = [float(x) for x in hstate[2:5]] if len(hstate) >= 5 else None
        self._say(f"[trial] {name}: homed at sample {k_done}; trial {trial_id} from k0 = {k0}"
                  f" ({spec.trajectory}, {spec.feedback}, n = {n_req or 'plan'})")
        with signals_held():  # a whole record or none (_drain)
            bag.write(self.names[T.HOMING_STATE.name], k_done, hraw)
        t_wall0 = time.monotonic()
        meta = {"name": name, "trial_id": trial_id, "trajectory": spec.trajectory,
                "feedback": spec.feedback, "k0": k0, "k_done": k_done, "offset": offset,
                "start_delay": self.start_delay, "margin": self.margin,
                "namespace": self.namespace}
        if self.graph is not None:
            meta.update(mode=self.graph.mode, seed=self.graph.seed)
        if late_note:
            meta["note"] = late_note
        reason = ""
        status = "aborted"
        n = n_req
        handback = prev_handback = None
        # begun by _record_loop the moment the last sample is in: a Ctrl-C / SIGTERM from
        # then on waits until this trial's result is whole (ended by the `with` below)
        end_hold = signals_held()
        try:
            kind, st = self._wait_accept(trial_id, k0, seq0)
            if kind == "refused":
                status = "refused"
                sample = st.get("sample")
                why = st.get("reason") or st.get("message") or json.dumps(st)
                where = ""
                if isinstance(sample, (int, float)):
                    where = f" at trial sample {int(sample)}"
                    if isinstance(st.get("k"), (int, float)):
                        where += f" (k = {int(st['k'])}"
                        where += f", t = {st['t']:.3f} s)" if isinstance(st.get("t"), (int, float)) \
                            else ")"
                reason = f"trajectory_node refused trial {trial_id}{where}: {why}"
                raise TrialError(reason, EXIT_REFUSED)
            n_acc = st.get("n")
            if isinstance(n_acc, (int, float)) and n_acc > 0:
                if n_req and int(n_acc) != n_req:
                    raise TrialError(f"trajectory_node accepted n = {int(n_acc)}, the runner "
                                     f"asked for {n_req}")
                n = int(n_acc)
            if not n:
                raise TrialError(f"trial {trial_id} accepted without a sample count n: "
                                 f"{json.dumps(st)}")
            rec.set_length(n, [t.name for t in self.streams])
            res.n = n
            meta["n"] = n
            meta["duration_s"] = n * T.Ts
            if isinstance(st.get("duration"), (int, float)):
                meta["plan_duration_s"] = float(st["duration"])
            guard = min(max(20, self.start_delay // 10), GUARD_MAX)
            if self.k_now >= k0 - guard:
                raise TrialError(f"start_delay too short: trial {trial_id} accepted when the "
                                 f"plant was at sample {self.k_now}, {k0 - self.k_now} samples before "
                                 f"k0 = {k0}; not started (the arm stays with homing). Use a "
                                 "larger --start-delay.")
            for topic, _ in spec.feedforwards():  # lock-step homing holds the arm meanwhile
                self._wait_feedforward(topic, trial_id, k0, n)
            sch = Float64MultiArray()
            sch.data = [float(k0), float(OWNER_CONTROLLER)]
            self.pub_schedule.publish(sch)
            if self.k_now >= k0:
                raise TrialError(f"schedule entry [k0 {k0}, controller] published late, at "
                                 f"sample {self.k_now}")
            # the hand-back goes out with the start, thousands of samples ahead: a runner
            # that lags behind the plant (a busy process) can never publish it late
            prev_handback = self.handback_k
            handback = k0 + n + self.margin
            self._schedule(handback, OWNER_HOMING)
            self.handback_k = handback
            # the trial's summary says "running" until one of the ends below rewrites it: a
            # runner killed (SIGKILL, a crash) leaves it so, visibly not finished, beside a
            # bag that rrr-bag-recover makes readable (rrr_bringup.bag_recover)
            write_summary(folder, {**meta, "status": RUNNING, "reason": RUNNING_REASON,
                                   "bag": str(bag_path)})
            status, reason = self._record(rec, bag, name, k0, n, trial_id, end_hold)
            if status == "aborted" and not reason.startswith("controller_node fault"):
                self._cancel_handback(handback, prev_handback)
        except TrialError as ex:
            reason = reason or str(ex)
            res.reason = reason
            res.status = status
            if status != "refused":
                self._publish_status(trial_id=trial_id, status="aborted", k0=k0, n=n,
                                     reason=reason)
            self._close(rec, bag)
            res.meta = self._finish_meta(rec, meta, status, reason, t_wall0, k0, n)
            res.bag = bag_path
            summarise(res, plots=self.plots)  # no next trial after a fault: at once
            if status == "refused":
                raise TrialError(reason, EXIT_REFUSED) from None
            return res
        except BaseException as ex:  # Ctrl-C, SIGTERM, a bug: the bag is closed (readable)
            if handback is not None:
                try:
                    self._cancel_handback(handback, prev_handback)
                except Exception:  # the context may be gone with the signal
                    pass
            self._close(rec, bag)  # and the summary written all the same, then re-raised
            sig = isinstance(ex, KeyboardInterrupt)
            res.status = "interrupted" if sig else "aborted"
            res.reason = (f"{signal_name(ex)} at sample {self.k_now}" if sig
                          else f"{type(ex).__name__}: {ex}")
            res.bag = bag_path
            try:
                self._publish_status(trial_id=trial_id, status="aborted", k0=k0, n=n,
                                     reason=res.reason)
            except Exception:  # the context may be gone with the signal
                pass
            res.meta = self._finish_meta(rec, meta, res.status, res.reason, t_wall0, k0, n,
                                         wait=False)
            summarise(res, plots=False)  # quick: a supervisor's grace period is short
            raise
        # every sample is recorded: a Ctrl-C / SIGTERM now waits until the result is whole
        # (at most ~1 s: the plant's counters), then ends the run with this trial finished
        with end_hold:
            self._close(rec, bag)
            res.status, res.reason = status, reason
            self._publish_status(trial_id=trial_id, status=status, k0=k0, n=n, reason=reason)
            res.meta = self._finish_meta(rec, meta, status, reason, t_wall0, k0, n)
            res.bag = bag_path
            if not analyse:  # the "running" summary gives way to what is known so far
                write_summary(folder, res.meta)
        if analyse:
            summarise(res, plots=self.plots)
        return res

    def _drain(self, rec: Recording, bag: BagWriter) -> int:
        """Write what the recorder has queued. SIGINT / SIGTERM are held meanwhile and
        delivered right after: a KeyboardInterrupt inside a write left a half-written
        record in the MCAP chunk, which closing the bag then wrote out (rosbags could not
        read the bag: a Ctrl-C mid-trial in CI)."""
        q = rec.q
        names = self.names
        w = bag.write
        k_end = rec.k_end
        have = rec.have
        k0 = rec.k0
        m = 0
        with signals_held():
            while q:
                base, k, data = q.popleft()
                if base in STREAM_NAMES:
                    if k >= k_end:
                        continue  # queued before n was known
                    h = have.get(base)
                    if h is not None:
                        if h[k - k0]:
                            rec.duplicates[base] += 1
                        h[k - k0] = True
                w(names.get(base, base), k, data)
                m += 1
        return m

    def _close(self, rec: Recording, bag: BagWriter) -> None:
        """Write what is queued and close the bag, with SIGINT/SIGTERM held back meanwhile
        (delivered right after: a signal in the middle would leave a bag without its end)."""
        with signals_held():
            self._rec = None
            self._drain(rec, bag)
            bag.close()

    def _record(self, rec: Recording, bag: BagWriter, name: str, k0: int, n: int,
                trial_id: int = -1, end_hold: signals_held | None = None) -> tuple[str, str]:
        """Record until every stream has sample k0+n−1 (or a fault), telling the plant how
        far it got (/trial/recorded; active 0 at the end, whatever the end). Returns (status, reason): "finished" only if the
        bag holds every sample of the REQUIRED streams, else "incomplete" naming the first
        missing one; "aborted" at a fault (a dead node, no /e progress for fault_timeout,
        a fault the controller reports for this trial, e.g. a reference that never came).
        ``end_hold`` is entered once the trial's last /e sample is in (signals held from
        there on: the caller ends it, or an exception here does)."""
        end_hold = end_hold if end_hold is not None else signals_held()
        try:
            return self._record_loop(rec, bag, name, k0, n, trial_id, end_hold)
        except BaseException:
            end_hold.__exit__(*sys.exc_info())
            raise
        finally:
            self._recorded(trial_id, -1, active=False)

    def _recorded(self, trial_id: int, k: int, active: bool = True) -> None:
        """/trial/recorded [trial_id, k, active]: lock-step plant_node does not run more
        than its recorder_lag samples ahead of k, so a runner short of CPU slows the loop
        down instead of losing samples (a DDS reader that falls far behind loses messages
        that reliability does not repair: whole stretches of /joint_states and /tau in an
        identification session on a loaded machine)."""
        last_id, last_k, t_last = self._recorded_last
        now = time.monotonic()
        if active and last_id == trial_id and k - last_k < RECORDED_EVERY \
                and now - t_last < RECORDED_PERIOD:
            return
        m = Float64MultiArray()
        m.data = [float(trial_id), float(k), 1.0 if active else 0.0]
        try:
            self.pub_recorded.publish(m)
        except Exception:  # noqa: BLE001 - the context may be gone (a signal)
            return
        self._recorded_last = (trial_id, k, now)

    def _taken(self, k0: int) -> int:
        """The last sample taken (by the subscription callbacks) of every stream seen in
        this trial: /joint_states and /e always count (the plant and the controller publish
        every sample), the others once their first sample of the trial came."""
        ks = [self.k_seen[t.name] for t in self.streams
              if self.k_seen[t.name] >= k0 or t.name in (T.JOINT_STATES.name, T.E.name)]
        return min(ks) if ks else k0 - 1

    def _record_loop(self, rec: Recording, bag: BagWriter, name: str, k0: int, n: int,
                     trial_id: int, end_hold: signals_held) -> tuple[str, str]:
        k_last = k0 + n - 1
        e_name = T.E.name
        t_prog = time.monotonic()
        t_print = 0.0
        k_prog = self.k_seen[e_name]
        t_end_e = None
        k_print, t_rate = max(k_prog, k0), time.monotonic()
        t_checkpoint = t_rate
        while True:
            self._recorded(trial_id, max(self._taken(k0), k0 - 1))
            self._drain(rec, bag)
            now = time.monotonic()
            if now - t_checkpoint >= CHECKPOINT_PERIOD:  # a kill loses at most this much
                with signals_held():  # not cut in the middle of the chunk (as _drain)
                    bag.checkpoint()
                t_checkpoint = now
            try:
                self._check(f"trial {name} at sample {self.k_now}")
            except TrialError as ex:
                return "aborted", str(ex)
            fault = self.controller_fault(trial_id, k0, k_last)
            if fault is not None:
                self._drain(rec, bag)
                return "aborted", (f"controller_node fault at sample {fault.get('k')} "
                                   f"({fault.get('kind', 'fault')}): {fault.get('text', '')}")
            ke = self.k_seen[e_name]
            if ke > k_prog:
                k_prog, t_prog = ke, now
                if ke >= k0:
                    if rec.t_first is None:
                        rec.t_first, rec.k_first = now, ke
                        for h in self.hooks:
                            h("start", ke)
                    rec.t_last, rec.k_last = now, min(ke, k_last)
            elif now - t_prog > self.fault_timeout:
                where = f"last /e sample {ke}" if ke >= k0 else "no /e sample of the trial"
                return "aborted", (f"no /e progress for {self.fault_timeout:g} s ({where}, plant "
                                   f"at sample {self.k_now}, trial {k0}..{k_last})")
            if ke >= k_last:
                if t_end_e is None:
                    t_end_e = now
                present = [t.name for t in self.streams
                           if self.k_seen[t.name] >= k0 or t.name not in OPTIONAL]
                missing = rec.missing(present)
                if not missing or now - t_end_e > END_WAIT:
                    end_hold.__enter__()   # the trial's end: held until the result is whole
                    self._drain(rec, bag)
                    missing = rec.missing(present)
                    for h in self.hooks:
                        h("end", ke)
                    done = n - max((m["count"] for m in missing.values()), default=0)
                    if self.progress:
                        self._progress(name, done, n, now - t_rate, k_last - k_print, final=True)
                    req = {s: m for s, m in missing.items() if s in REQUIRED}
                    if req:
                        return "incomplete", "the bag lacks samples of the trial: " + "; ".join(
                            f"{s} {m['count']} of {n} (first k = {m['first_k']})"
                            for s, m in req.items())
                    return "finished", ""
            if self.progress and now - t_print >= 0.5:
                # /e's count; n/n only once every stream has every sample (the final line)
                done = max(0, min(ke - k0 + 1, n - 1))
                self._progress(name, done, n, now - t_rate, max(ke, k0) - k_print)
                t_print = now
            time.sleep(0.01)

    def _schedule(self, k_from: int, owner: int) -> None:
        sch = Float64MultiArray()
        sch.data = [float(k_from), float(owner)]
        self.pub_schedule.publish(sch)

    def _cancel_handback(self, handback: int, prev: int | None) -> None:
        """An aborted trial is not handed back to homing (module docstring; a controller
        fault is: homing holds the arm): [handback, controller], received after the
        hand-back entry of the same k_from, overrides it (rrr_common.protocol.Schedule), so
        the controller keeps holding its last reference, or the plant goes to zero torque
        after its command_timeout if the controller is gone."""
        if self.k_now < handback:
            self._schedule(handback, OWNER_CONTROLLER)
            self.handback_k = prev

    def _progress(self, name, done, n, dt, dk, final=False) -> None:
        rate = dk / dt if dt > 0 else 0.0
        line = (f"[trial] {name}: {done}/{n} samples ({100.0 * done / max(n, 1):5.1f} %), "
                f"{rate:6.0f} samples/s")
        if sys.stdout.isatty():
            self._say("\r" + line, end="\n" if final else "")
        else:
            self._say(line)

    def _finish_meta(self, rec: Recording, meta: dict, status: str, reason: str,
                     t_wall0: float, k0: int, n: int, wait: bool = True) -> dict:
        wall = time.monotonic() - t_wall0
        meta = {**meta, "status": status, "reason": reason, "wall_time_s": round(wall, 3)}
        if rec.have:
            meta["runner_recorded"] = {s: int(h.sum()) for s, h in rec.have.items()}
            meta["runner_missing"] = rec.missing(list(rec.have))
        ignored = {s: {r: c for r, c in g.rejected.items() if c}
                   for s, g in self.gates.items() if g.total()}
        for s, c in self.unreadable.items():
            ignored.setdefault(s, {})["unreadable"] = c
        if ignored:  # since the runner started: foreign or corrupt messages on the streams
            meta["runner_ignored"] = ignored
        if rec.duplicates:
            meta["runner_duplicates"] = dict(rec.duplicates)
        if rec.t_first is not None and rec.t_last is not None and rec.t_last > rec.t_first:
            meta["rate_hz"] = round((rec.k_last - rec.k_first) / (rec.t_last - rec.t_first), 1)
        else:
            meta["rate_hz"] = 0.0
        if n:
            deadline = time.monotonic() + 1.0
            pc = None
            while wait and time.monotonic() < deadline and status == "finished":
                pc = self._plant_counters(k0, k0 + n - 1)
                if pc is not None:
                    break
                time.sleep(0.02)
            meta["plant"] = pc if pc is not None else self._plant_counters(k0, k0 + n - 1)
        return meta

    def close(self) -> None:
        if self._thread.is_alive():
            self.node.exit_code = 0
            self._thread.join(timeout=5.0)
        try:
            self.node.destroy_node()
        except Exception:  # already gone with the context
            pass
        self.ctx.try_shutdown()

    def __enter__(self) -> "TrialRunner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def feedforward_message(u, k0: int) -> Float64MultiArray:
    """A whole-trial feedforward (N, 3) in the /u_ilc, /tau_ff layout (rrr_common.topics)."""
    from std_msgs.msg import MultiArrayDimension
    u = np.ascontiguousarray(u, dtype=np.float64)
    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=f"k0={int(k0)}", size=u.shape[0], stride=u.size),
                    MultiArrayDimension(label="joint", size=3, stride=3)]
    m.data = u.ravel().tolist()
    return m


def _phase_name(i: int) -> str:
    return PHASES[i] if 0 <= i < len(PHASES) else f"phase {i}"


def run_trials(runner: TrialRunner, specs: list[TrialSpec], out: str | Path,
               n: int | None = None, analyse: bool = True) -> list[TrialResult]:
    """Run ``specs`` one after the other (stops at the first abort); the analysis of all
    trials comes after the last (``analyse=False``: call :func:`summarise_all` yourself,
    e.g. after stopping the graph, so the analysis does not compete with it)."""
    results: list[TrialResult] = []
    try:
        for s in specs:
            if s.n is None and n:
                s.n = n
            r = runner.run_trial(s, out, analyse=False)
            results.append(r)
            if not r.ok:
                break
    finally:
        if analyse:
            summarise_all(results, out)
    return results
