"""trajectory_node: publishes a trial's references /p_r (and joint-space /q_r) ahead of the plant.

Thin node (docs/development.md): the plan is ``rrr_trajectory.make_plan`` and the rows are
``rrr_trajectory.stream.reference_stream``; this module does parameters, topics, pacing.
``type: exciting`` (identification, docs/exciting_trajectory.md) is a plan whose every
sample is joint space (ik = 0): the node publishes all its /q_r, ik_node none.

Parameters: the trajectory parameters are the keys of rrr_trajectory's packaged
config/trajectory.yaml (the source of truth for their defaults), flattened with dots
(``type``, ``circle.r``, ``writing.text``, ``startup.t_joint``, ``limits.pd_max``, ...),
plus ``startup.q_start`` ([] = computed) and the node's own ``lead``, ``pace``,
``invalid_plan``. The plan is built and validated at start-up (IK of every 1 kHz sample,
limits), and its rows are computed once (vectorised). The trajectory parameters can be
changed between trials (``ros2 param set``, or a runner's parameter client: rrr-frf sets
``static.q`` per posture): the change is checked the same way, the new plan built and
validated, and only then taken; a bad value or invalid plan is refused with the reason
(nothing changes), and so is any change while a trial's samples are being published.
The node's own parameters are read-only.
A bad value, or (``invalid_plan: exit``, the default) a plan that leaves the workspace
or breaks a limit, ends the node with one line naming the parameter or the sample, time
and reason, exit code 2. With ``invalid_plan: refuse`` the node starts anyway and refuses
every /trial on /trial/status with that reason (a runner can then report it).

A trial: /trial ``[trial_id, k0, n, feedback]`` (latched). ``n`` must be the plan's sample
count ceil(duration/Ts) + 1, or 0 meaning exactly that (a trial is the whole plan).
The node answers on /trial/status (latched JSON):

    {"node": "trajectory_node", "trial_id", "state": "accepted" | "refused", "k0",
     "n" (accepted n, null if refused), "n_requested", "n_plan" (the plan's sample count,
     null if there is no valid plan), "n_joint" (leading samples with ik = 0),
     "duration" (the plan's duration [s]; the last sample is at (n − 1)·Ts >= duration),
     "type", "feedback", "reason" (null if accepted), "sample" (trial sample index i of
     the fault, t = i·Ts, null if none), "t", "k" (= k0 + sample)}

Refused: no valid plan; n wrong; k0 not after the plant's current sample (the trial
would start late); k0 at or before a sample already published (overlap); k0 more than
``k0_max_ahead`` samples ahead of the plant (from the far future). A new accepted trial
supersedes the current one (a warning if that one was not fully published). The same
trial again (same id, k0, n as one already answered or waiting) is ignored and counted
(``trial_duplicates``). A /trial that is not a trial (wrong size, a value not finite, k0
or n not an integer >= 0) is rejected and counted (``trials_rejected``) with an error in
the log, and not answered: it changes nothing.

The plant's current sample for the k0 check (issue #8): the check waits for a pacing
message that the plant published *after* the /trial reached this node (DDS source and
reception timestamps, compared on this host's clock; read from a second, never executed
depth-1 subscription of the pacing topic, the probe) and for the pacing stream to have
got there. A node whose process was not scheduled for a while (seen for 0.4-1.5 s on a
loaded 2-core machine) otherwise decided with the one stale /clock it had taken first,
hundreds of samples behind, and accepted trials the plant had already passed. Without a
newer pacing message within ``FRESH_TIMEOUT`` (a lock-step plant that waits) the latest
one is used; without any (a /trial before the first pacing message) the check waits for
it. A refusal for lateness says by how much and how old the /trial was (published how
long before the check, how long it took to arrive, whether this node had no pacing
message yet), so a late sender and a late node can be told apart.

Subscribers: a trial's first sample is held back until every node named in
``p_r_subscribers`` (default ik_node) subscribes /p_r and every node in
``q_r_subscribers`` (default ik_node, controller_node) subscribes /q_r, as seen in this
node's graph: processes started together can take seconds to discover each other, and a
late subscriber of these VOLATILE streams would miss the samples published before (a
warning names who is missing every 2 s; in lock-step the plant waits meanwhile).
The node logs "<topic>: N subscribers" on every change.

Publishing: for k = k0 … k0+n−1, /p_r ``[k, p, pd, pdd, ik]`` (ik = 0 exactly for
t < t_joint, the joint-space start-up samples) and, for those, /q_r ``[k, q, qd, qdd]``
first. At most ``lead`` samples ahead of the plant's latest sample: pacing is by /clock
(``pace: clock``, lock-step mode) or by the /joint_states header k (``pace:
joint_states``, real-time mode, where the plant publishes no /clock). Each pacing message
publishes what became allowed (normally one sample; ``lead`` at once when a trial is
accepted). A pacing message must belong to the plant's stream before it moves anything
(``rrr_trajectory.stream``: a stamp that is not a sample time, a k behind the stream or
far ahead of it unless consecutive samples confirm the jump; counted in ``pace_rejected``
{reason: n} and ``bad_pace``, with a throttled error; duplicates, e.g. the lock-step
plant republishing sample 0 before its first command, count in ``pace_duplicates``).
A RELIABLE KEEP_LAST writer drops unacknowledged samples once its history is full, so
the writers' history is at least ``lead`` + 1000 deep (``qos.with_min_depth``: the STREAM
profile's whole trial, 30000, unless ``lead`` is larger), and readers (ik_node, the
controller) keep at least ``lead`` + a margin too. In lock-step
a reader cannot fall further behind than ``lead``: the plant waits for the controller,
which waits for its /q_r. The whole trial's messages are serialized once when it is accepted
(``rrr_common.raw.RawArray``): a publish then costs about 2 µs. The pacing subscription is
raw (the stamp is read from the CDR bytes, no message is built) and on rrr_common's fast
path.
"""
from __future__ import annotations

import dataclasses
import json
import math
import struct
import sys
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from rrr_common import topics as T
from rrr_common.protocol import READY
from rrr_common.node import (LogThrottle, NotExecutedGroup, publisher, report_exit, run,
                             subscription)
from rrr_common.params import (Param, ParameterError, at_least, check_value, declare,
                               greater_than, in_range, length, one_of)
from rrr_common.qos import with_min_depth
from rrr_common.raw import RawArray
from rrr_kinematics import KinematicsError
from rrr_common.samples import DUPLICATE, SampleError
from rrr_trajectory.errors import TrajectoryError
from rrr_trajectory.plan import load_config, make_plan
from rrr_trajectory.stream import (accepted_n, k0_refusal, pace_sample, pace_window,
                                   parse_trial, reference_stream)

NAME = "trajectory_node"
WRITER_MARGIN = 1000  # writer history >= lead + this: a reader may lag that far without loss
FRESH_TIMEOUT = 0.5   # [s] the k0 check waits this long for a pacing message newer than the
                      # /trial, then uses the latest (a lock-step plant may be waiting)

P_R, TRIAL_STATUS = T.P_R, T.TRIAL_STATUS  # (rrr_common.topics: their one home)

NODE_PARAMS = (
    Param("lead", 200, "publish /p_r and /q_r at most this many samples ahead of the "
          "plant's latest sample (pace)", at_least(1)),
    Param("pace", "clock", "what gives the plant's sample: clock = /clock (lock-step), "
          "joint_states = the /joint_states header k (real time: no /clock)",
          one_of("clock", "joint_states")),
    Param("p_r_subscribers", ["ik_node"], "nodes (in this namespace) that must subscribe "
          "/p_r before a trial's samples are published: a node that has not discovered "
          "this one yet would miss them ([] = none)", type=Parameter.Type.STRING_ARRAY),
    Param("q_r_subscribers", ["ik_node", "controller_node"], "nodes that must subscribe "
          "/q_r before a trial's samples are published ([] = none)",
          type=Parameter.Type.STRING_ARRAY),
    Param("k0_max_ahead", 100000, "[samples] refuse a trial whose k0 is more than this "
          "ahead of the plant's current sample (a k0 from the far future would otherwise "
          "supersede the running trial and wait)", at_least(1)),
    Param("invalid_plan", "exit", "a plan that fails validation at start-up: exit = end "
          "the node (exit code 2), refuse = keep running and refuse every /trial with "
          "the reason on /trial/status", one_of("exit", "refuse")),
)

# descriptions and rules of the trajectory parameters (defaults: the packaged yaml)
_DOC = {
    "type": ("path after the start-up segment: circle (docs/method.md §3.2) or writing (§3.3); "
             "or exciting (identification, docs/exciting_trajectory.md: joint space only), "
             "or static (a held posture, FRF measurements, docs/frf.md)",
             one_of("circle", "writing", "exciting", "static")),
    "startup.t_joint": ("[s] joint-space move home -> q_start (quintic), docs/method.md §3.1",
                        greater_than(0.0)),
    "startup.t_line": ("[s] straight line forward(q_start) -> path start (cycloidal)",
                       greater_than(0.0)),
    "startup.start_offset": ("[m] without q_start: q_start = IK(path start + offset)",
                             length(3)),
    "startup.q_start": ("[rad] explicit start configuration on the ik branch ([] = "
                        "computed from start_offset)",
                        ("must have 0 or 3 values", lambda v: len(v) in (0, 3))),
    "ik.elbow": ("IK branch of the whole trial: down (sin q3 > 0) | up", one_of("down", "up")),
    "ik.waist": ("IK branch of the whole trial: front (rho > 0) | back",
                 one_of("front", "back")),
    "margins.min_sin_q3": ("every sample keeps |sin q3| >= this (elbow singularity)",
                           in_range(0.0, 0.999)),
    "margins.min_rho": ("[m] every sample keeps |rho| >= this (joint-1 axis singularity)",
                        at_least(0.0)),
    "margins.reach": ("[m] every sample stays this far inside the reach spheres",
                      at_least(0.0)),
    "limits.pd_max": ("[m/s] tip speed limit of every sample", greater_than(0.0)),
    "limits.pdd_max": ("[m/s^2] tip acceleration limit of every sample", greater_than(0.0)),
    "limits.qd_max": ("[rad/s] joint speed limits", length(3)),
    "limits.qdd_max": ("[rad/s^2] joint acceleration limits", length(3)),
    "circle.r": ("[m] radius (x = r cos phi, z = A + r sin phi)", greater_than(0.0)),
    "circle.tf": ("[s] duration of one circle", greater_than(0.0)),
    "circle.k": ("acceleration (and deceleration) fraction of tf, in (0, 0.5]",
                 ("must be in (0, 0.5]", lambda v: 0.0 < v <= 0.5)),
    "circle.A": ("[m] height z of the centre", None),
    "circle.y_c": ("[m] the circle's plane y = y_c", None),
    "circle.n_circles": ("number of circles", at_least(1)),
    "circle.direction": ("ccw | cw | alternate", one_of("ccw", "cw", "alternate")),
    "writing.text": ("the text to write (Hershey stroke font)", None),
    "writing.font": ("Hershey single-stroke font, e.g. futural, rowmans", None),
    "writing.width": ("[m] ink width of the text", greater_than(0.0)),
    "writing.x_c": ("[m] centre of the text in x", None),
    "writing.y_c": ("[m] the writing plane y = y_c", None),
    "writing.z_c": ("[m] middle of the band between base line and cap line", None),
    "writing.v_max": ("[m/s] tip speed limit of the time law", greater_than(0.0)),
    "writing.a_max": ("[m/s^2] tip acceleration limit of the time law", greater_than(0.0)),
    "writing.corner_angle": ("[rad] the tip stops at vertices turning more than this",
                             in_range(0.0, math.pi)),
    "writing.t_min": ("[s] shortest piece between two stops", at_least(0.0)),
    "exciting.file": ("exciting trajectory YAML (\"\" = the packaged "
                      "rrr_trajectory/config/exciting.yaml)", None),
    "exciting.periods": ("periods of the exciting series (10 s each)", at_least(1)),
    "exciting.t_move": ("[s] joint-space move home -> the series' start posture",
                        greater_than(0.0)),
    "exciting.t_rest": ("[s] rest at the start posture before and after the periods",
                        greater_than(0.0)),
    "static.q": ("[rad] the held posture (each joint reached by the shortest way from home)",
                 length(3)),
    "static.t_move": ("[s] joint-space move home -> static.q (quintic)", greater_than(0.0)),
    "static.t_hold": ("[s] time held at static.q", greater_than(0.0)),
}
_FLOAT_LISTS = {"startup.start_offset", "startup.q_start", "limits.qd_max", "limits.qdd_max",
                "static.q"}
_INTS = {"circle.n_circles", "exciting.periods"}
_OPTIONAL = {"startup.q_start": []}  # keys the packaged defaults may leave out


def _flatten(d: dict, prefix: str = ""):
    for key, val in d.items():
        if isinstance(val, dict):
            yield from _flatten(val, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", val


def _typed(key: str, v):
    """A packaged default with the parameter type it must have (floats stay floats even
    if the yaml wrote 1 instead of 1.0)."""
    if key in _FLOAT_LISTS:
        return [float(x) for x in v]
    if isinstance(v, bool) or isinstance(v, str):
        return v
    if isinstance(v, int) and key not in _INTS:
        return float(v)
    return v


def trajectory_params() -> list[Param]:
    """One Param per trajectory key, default from the packaged trajectory.yaml."""
    defaults = dict(_flatten(load_config()))
    for key, val in _OPTIONAL.items():
        defaults.setdefault(key, val)
    out = []
    for key, default in defaults.items():
        desc, rule = _DOC.get(key, ("trajectory parameter (rrr_trajectory config/"
                                    "trajectory.yaml)", None))
        default = _typed(key, default)
        ptype = Parameter.Type.DOUBLE_ARRAY if key in _FLOAT_LISTS and not default else None
        out.append(Param(key, default, desc + " [default: rrr_trajectory's trajectory.yaml]",
                         rule, type=ptype))
    return out


@dataclasses.dataclass
class _Pending:
    """A /trial waiting for its k0 check (the plant's sample after it arrived)."""
    trial: tuple
    recv_ns: int            # DDS reception time of the /trial (this host's clock)
    src_ns: int             # its source (publication) time
    t_arrived: float        # time.monotonic() when the node took it
    had_pace: bool          # whether the node had any pacing message then
    k_fresh: int | None = None        # k of the first pacing message published after recv_ns
    t_first_pace: float | None = None  # monotonic time of the first pacing message (had_pace False)


class TrajectoryNode(Node):
    def __init__(self, **node_kwargs):
        # node_kwargs: rclpy.node.Node options (cli_args, ... : rrr_common.container)
        super().__init__(NAME, **node_kwargs)
        self.log = self.get_logger()
        tparams = trajectory_params()
        self._tparams = {q.name: q for q in tparams}
        # the trajectory parameters can be changed between trials (ros2 param set, or a
        # runner such as rrr-frf: one posture per trial); the node's own are read-only
        p = self.p = declare(self, NODE_PARAMS + tuple(tparams), writable=set(self._tparams))
        self.cfg = {key: val for key, val in vars(p).items()
                    if key not in {q.name for q in NODE_PARAMS}
                    and not (key in _OPTIONAL and val == _OPTIONAL[key])}
        self.plan = None
        self.invalid: Exception | None = None   # why there is no valid plan
        self.base = None                        # ReferenceStream at k0 = 0
        self._build_plan()
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.n = {"trials_accepted": 0, "trials_refused": 0, "trials_rejected": 0,
                  "trial_duplicates": 0, "p_r": 0, "q_r": 0, "paces": 0, "bad_pace": 0,
                  "pace_duplicates": 0}
        self.pace_rejected: dict = {}   # reason -> count (their sum is n["bad_pace"])
        self.trial_rejected: dict = {}  # reason -> count (sum: n["trials_rejected"])
        self.refused_by: dict = {}      # condition -> count of refused trials
        self._throttle = LogThrottle()
        self.t_pub = 0.0        # [s] summed publish time
        self.t_pub_max = 0.0    # [s] longest pace callback that published
        self.t_pace = 0.0       # [s] summed pace callback time
        self.k_pace: int | None = None   # the plant's latest sample
        self.active = None               # ReferenceStream being published
        self.active_key = None           # (trial_id, k0, n requested)
        self.k_next = 0                  # next sample of the active trial to publish
        self.k_published = -1            # last sample published (any trial)
        self.pending: list[_Pending] = []    # /trial messages waiting for their k0 check
        self.answered: dict = {}         # (trial_id, k0, n) -> state, for duplicates
        self.subs_ready = False          # the active trial's subscribers are all there
        self.t_subs_check = 0.0          # wall time of the last check
        self.t_subs_warn = 0.0
        self.cpu_trial0 = 0.0            # process CPU time (all threads) at acceptance
        self.cpu_trials = 0.0            # [s] process CPU time during fully published trials
        self.cpu_samples = 0             # their samples

        depth = p.lead + WRITER_MARGIN
        self.pub_p = self.create_publisher(P_R.type, P_R.ros_name,
                                           with_min_depth(P_R.qos, depth),
                                           event_callbacks=self._matched_cb("pub_p"))
        self.pub_q = self.create_publisher(T.Q_R.type, T.Q_R.ros_name,
                                           with_min_depth(T.Q_R.qos, depth),
                                           event_callbacks=self._matched_cb("pub_q"))
        self.pub_status = publisher(self, TRIAL_STATUS)
        self.pack_p = RawArray(P_R)     # serialized messages: ~2 µs per publish
        self.pack_q = RawArray(T.Q_R)
        self.p_msgs: list[bytes] = []         # the active trial's messages, by k - k0
        self.q_msgs: list[bytes] = []
        self.status_msg = String()
        self.sub_trial = subscription(self, T.TRIAL, self._on_trial)  # (msg, info) callback
        pace_topic = T.CLOCK if p.pace == "clock" else T.JOINT_STATES
        self.pace_topic = pace_topic
        self.sub_pace = self.create_subscription(pace_topic.type, pace_topic.ros_name,
                                                 self._on_pace, pace_topic.qos, raw=True)
        self.pace_name = self.sub_pace.topic_name
        self.pace_gate = pace_window(self.pace_name)
        # the same stream again, depth 1, never executed: the newest pacing message and
        # its DDS timestamps, taken only while a /trial waits for its k0 check
        self.sub_probe = self.create_subscription(
            pace_topic.type, pace_topic.ros_name, lambda msg: None,
            QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE),
            raw=True, callback_group=NotExecutedGroup())
        self.hot_subscriptions = [self.sub_pace]  # rrr_common.node fast path
        from rrr_common import diagnostics  # wall clock: re-checks held samples, trials w/o pacing
        self.hold_timer = self.create_timer(0.05, self._on_hold_timer,
                                            clock=diagnostics.steady_clock())
        self.diag = diagnostics.DiagnosticsPublisher(self, status=self.status,
                                                     every=diagnostics.PERIOD)
        if self.base is not None:
            self.log.info(
                f"{p.type} plan ready: {self.base.n} samples ({self.base.n_joint} joint-space), "
                f"duration {self.plan.duration:.3f} s; lead {p.lead}, pacing by "
                f"{self.pace_name}; waiting for {self.sub_trial.topic_name}")

    def _matched_cb(self, attr: str):
        """Log every change in the subscribers of a reference publisher (a runner or a
        test can wait for "/p_r: 2 subscribers" before the first trial: processes started
        together may take seconds to discover each other, and VOLATILE references
        published before that are lost for the late subscriber)."""
        from rclpy.event_handler import PublisherEventCallbacks

        def matched(info) -> None:
            self.log.info(f"{getattr(self, attr).topic_name}: {info.current_count} "
                          "subscribers")
        return PublisherEventCallbacks(matched=matched)

    # --- plan --------------------------------------------------------------------------
    def _build_plan(self) -> None:
        p = self.p
        try:
            plan = make_plan(self.cfg, validate=False)
        except KinematicsError as exc:      # e.g. the start configuration is unreachable
            return self._invalid(exc)
        except TrajectoryError as exc:      # a bad parameter value (the message names it)
            raise ValueError(f"bad trajectory parameter: {exc}") from None
        except Exception as exc:            # e.g. an unknown font
            raise ValueError(f"cannot build the {p.type} trajectory: "
                             f"{type(exc).__name__}: {exc}") from None
        try:
            plan.validate()
        except (KinematicsError, TrajectoryError) as exc:
            return self._invalid(exc)
        self.plan = plan
        self.base = reference_stream(plan, 0)

    def _on_set_parameters(self, params):
        """A change of trajectory parameters between trials: checked like at start-up
        (type, rule, the whole plan validated), then the plan is replaced; refused (with
        the reason, nothing changed) while a trial's samples are being published or a
        /trial waits for its check."""
        from rcl_interfaces.msg import SetParametersResult

        def refuse(reason: str):
            self.log.error(f"parameter change refused: {reason}")
            return SetParametersResult(successful=False, reason=reason)

        if self.active is not None and self.k_next <= self.active.k_end:
            return refuse(f"trial {self.active_key[0]} is being published (samples "
                          f"{self.k_next}..{self.active.k_end} to go): change trajectory "
                          "parameters between trials")
        if self.pending:
            return refuse("a /trial is waiting for its check: change trajectory parameters "
                          "between trials")
        cfg = dict(self.cfg)
        try:
            for prm in params:
                spec = self._tparams.get(prm.name)
                if spec is None:
                    return refuse(f"parameter '{prm.name}' is read-only")
                value = check_value(spec, prm.value)
                if prm.name in _OPTIONAL and value == _OPTIONAL[prm.name]:
                    cfg.pop(prm.name, None)
                else:
                    cfg[prm.name] = value
        except ParameterError as exc:
            return refuse(str(exc))
        try:
            plan = make_plan(cfg, validate=True)
        except (KinematicsError, TrajectoryError) as exc:
            return refuse(f"the trajectory would be invalid: {exc}")
        except Exception as exc:     # e.g. an unknown font
            return refuse(f"cannot build the trajectory: {type(exc).__name__}: {exc}")
        self.cfg, self.plan, self.invalid = cfg, plan, None
        self.base = reference_stream(plan, 0)
        for prm in params:
            setattr(self.p, prm.name, cfg.get(prm.name, _OPTIONAL.get(prm.name)))
        self.log.info("trajectory parameters changed ("
                      + ", ".join(f"{prm.name} = {prm.value!r}" for prm in params)
                      + f"): {self.p.type} plan ready, {self.base.n} samples "
                      f"({self.base.n_joint} joint-space), duration {plan.duration:.3f} s")
        return SetParametersResult(successful=True)

    def _invalid(self, exc: Exception) -> None:
        msg = f"the {self.p.type} trajectory is invalid: {exc}"
        if self.p.invalid_plan == "exit":
            raise ValueError(msg)
        self.invalid = exc
        self.log.error(msg + "; every /trial will be refused (invalid_plan: refuse)")

    # --- /trial ------------------------------------------------------------------------
    def _log_throttled(self, key: str, text: str) -> None:
        """An error at most once a second per key (with the count of suppressed ones)."""
        suppressed = self._throttle.check(key)
        if suppressed is None:
            return
        more = f" ({suppressed} more like it in the last second)" if suppressed else ""
        self.log.error(text + more)

    def _on_trial(self, msg, info) -> None:
        now_ns = time.time_ns()
        try:
            trial = tuple(parse_trial(msg.data, self.sub_trial.topic_name))
        except SampleError as exc:
            self.n["trials_rejected"] += 1
            self.trial_rejected[exc.reason] = self.trial_rejected.get(exc.reason, 0) + 1
            return self._log_throttled("trial", f"ignored: {exc}; not a trial, not answered "
                                       f"({self.n['trials_rejected']} rejected so far)")
        key = trial[:3]
        if key in self.answered or any(q.trial[:3] == key for q in self.pending):
            self.n["trial_duplicates"] += 1
            self.log.info(f"trial {trial[0]} (k0 {trial[1]}, n {trial[2]}) again: already "
                          f"{self.answered.get(key, 'waiting for its check')}; ignored")
            return
        recv = int(info.get("received_timestamp") or now_ns)
        src = int(info.get("source_timestamp") or recv)
        self.pending.append(_Pending(trial, recv, src, time.monotonic(),
                                     self.k_pace is not None))
        if self.k_pace is None:
            self.log.info(f"trial {trial[0]} (k0 {trial[1]}) received; answering once "
                          f"{self.pace_name} gives the plant's sample")
        self._try_decide()

    def _probe(self, p: _Pending) -> None:
        """The newest pacing message on the probe: the first one the plant published
        after the /trial arrived gives ``p.k_fresh``."""
        sub = self.sub_probe
        while True:
            try:
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
            except Exception:  # noqa: BLE001 - destroyed at shutdown
                return
            if taken is None:
                return
            raw, info = taken
            if p.k_fresh is None and int(info.get("source_timestamp") or 0) >= p.recv_ns:
                try:
                    p.k_fresh = pace_sample(*self._stamp(raw), self.pace_name)
                except (SampleError, ValueError, struct.error):
                    pass

    def _try_decide(self) -> None:
        """Answer the waiting /trial messages, in order, as soon as each can be checked."""
        while self.pending:
            p = self.pending[0]
            fresh = True
            if self._needs_sample(p.trial):
                if self.k_pace is None:
                    return  # no pacing message yet: nothing to check k0 against
                if p.t_first_pace is None and not p.had_pace:
                    p.t_first_pace = time.monotonic()
                self._probe(p)
                fresh = p.k_fresh is not None and self.k_pace >= p.k_fresh
                if not fresh and time.monotonic() - p.t_arrived < FRESH_TIMEOUT:
                    return
            self.pending.pop(0)
            self._handle_trial(p.trial, p, fresh)

    def _needs_sample(self, trial) -> bool:
        """Whether answering ``trial`` needs the plant's sample (not if it is refused for
        the plan or its n, which do not depend on it)."""
        if self.invalid is not None:
            return False
        try:
            accepted_n(self.plan, trial[2])
        except TrajectoryError:
            return False
        return True

    def _late_context(self, p: _Pending, fresh: bool) -> str:
        """How old the /trial was at this check, for a refusal's reason."""
        now_ns = time.time_ns()
        parts = [f"the /trial was published {(now_ns - p.src_ns) / 1e9:.3f} s before this "
                 "check"]
        transit = (p.recv_ns - p.src_ns) / 1e9
        if transit > 0.05:
            parts.append(f"it reached this node {transit:.3f} s after it was published")
        if not p.had_pace:
            waited = (p.t_first_pace or time.monotonic()) - p.t_arrived
            parts.append(f"this node had no {self.pace_name} yet when it arrived (the first "
                         f"came {waited:.3f} s later)")
        if not fresh:
            parts.append(f"no {self.pace_name} newer than the /trial came within "
                         f"{FRESH_TIMEOUT:g} s: checked against the latest")
        return "; ".join(parts)

    def _handle_trial(self, trial, p: _Pending | None = None, fresh: bool = True) -> None:
        tid, k0, n_req, fb = trial
        if self.active_key == (tid, k0, n_req):
            return  # the same trial again (e.g. a latched re-delivery)
        common = {"k0": k0, "n_requested": n_req, "feedback": fb}
        if self.invalid is not None:
            exc = self.invalid
            sample = getattr(exc, "sample", None)
            t = getattr(exc, "t", None)
            if t is None and sample is not None:
                t = sample * T.Ts
            return self._status(tid, "refused", reason=f"the {self.p.type} trajectory is "
                                f"invalid: {exc}", sample=sample, t=t, condition="plan",
                                **common)
        try:
            n = accepted_n(self.plan, n_req)
        except TrajectoryError as exc:
            return self._status(tid, "refused", reason=str(exc), condition="n", **common)
        why = k0_refusal(k0, self.k_pace, self.k_published, self.p.k0_max_ahead,
                         self.pace_name)
        if why is not None:
            cond, reason = why
            if cond == "late":
                reason += f" (by {self.k_pace - k0 + 1} samples"
                reason += f"; {self._late_context(p, fresh)})" if p is not None else ")"
            return self._status(tid, "refused", reason=reason, condition=cond, **common)
        if self.active is not None and self.k_next <= self.active.k_end:
            self.log.warning(f"trial {self.active_key[0]} superseded by trial {tid}: its "
                             f"samples {self.k_next}..{self.active.k_end} are not published")
        self.active = self.base.with_k0(k0)
        self.p_msgs = self.pack_p.rows(self.active.p_rows)
        self.q_msgs = self.pack_q.rows(self.active.q_rows)
        self.active_key = (tid, k0, n_req)
        self.k_next = k0
        self.subs_ready = False
        self.t_subs_check = self.t_subs_warn = 0.0
        self.cpu_trial0 = time.process_time()
        self._status(tid, "accepted", n=n, **common)
        self._publish_upto(self.k_pace + self.p.lead)

    def _status(self, trial_id, state: str, *, n=None, reason=None, sample=None, t=None,
                k0=None, n_requested=None, feedback=None, condition=None) -> None:
        if k0 is not None and n_requested is not None:
            self.answered[(trial_id, k0, n_requested)] = state
        base = self.base
        s = {"node": NAME, "trial_id": trial_id, "state": state, "k0": k0, "n": n,
             "n_requested": n_requested,
             "n_plan": None if base is None else base.n,
             "n_joint": None if base is None else base.n_joint,
             "duration": None if self.plan is None else self.plan.duration,
             "type": self.p.type, "feedback": feedback, "reason": reason,
             "sample": sample, "t": t,
             "k": None if sample is None or k0 is None else k0 + sample}
        self.status_msg.data = json.dumps(s)
        self.pub_status.publish(self.status_msg)
        if state == "accepted":
            self.n["trials_accepted"] += 1
            self.log.info(f"trial {trial_id} accepted: samples {k0}..{k0 + n - 1} "
                          f"({n} samples, {base.n_joint} joint-space); subscribers: "
                          f"{self.pub_p.get_subscription_count()} on {self.pub_p.topic_name}, "
                          f"{self.pub_q.get_subscription_count()} on {self.pub_q.topic_name}")
        else:
            self.n["trials_refused"] += 1
            if condition:
                self.refused_by[condition] = self.refused_by.get(condition, 0) + 1
            self.log.error(f"trial {trial_id} refused: {reason}")

    # --- pacing and publishing -----------------------------------------------------------
    def _stamp(self, raw) -> tuple[int, int]:
        """(sec, nanosec) of a serialized /clock or /joint_states: both begin with a
        builtin_interfaces/Time right after the 4-byte CDR encapsulation header."""
        if len(raw) >= 12 and raw[0] == 0 and raw[1] in (0, 1):
            return struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
        m = deserialize_message(raw, self.pace_topic.type)  # not plain CDR
        st = m.clock if self.p.pace == "clock" else m.header.stamp
        return st.sec, st.nanosec

    def _pace_reject(self, reason: str, text: str) -> None:
        if reason == DUPLICATE:
            self.n["pace_duplicates"] += 1
            return
        self.n["bad_pace"] += 1
        self.pace_rejected[reason] = self.pace_rejected.get(reason, 0) + 1
        self._log_throttled("pace:" + reason, f"ignored: {text} ({self.n['bad_pace']} "
                            f"{self.pace_name} messages rejected so far)")

    def _on_pace(self, raw) -> None:
        t0 = time.perf_counter()
        try:
            k = pace_sample(*self._stamp(raw), self.pace_name)
        except SampleError as exc:
            return self._pace_reject(exc.reason, str(exc))
        except Exception as exc:  # noqa: BLE001 - undecodable bytes
            return self._pace_reject("decode", f"{self.pace_name}: cannot decode: {exc}")
        gate = self.pace_gate
        accepted = gate.offer(k)
        if gate.rejected:
            for _, _, reason, text in gate.take_rejected():
                self._pace_reject(reason, text)
        if not accepted:
            return
        k = accepted[-1][0]
        if self.k_pace is None:  # the first: tell a runner that starts homing (latched)
            self.status_msg.data = json.dumps({"node": NAME, "trial_id": None,
                                               "state": READY, "k": k})
            self.pub_status.publish(self.status_msg)
        self.k_pace = k
        self.n["paces"] += 1
        if self.pending:
            self._try_decide()
        if self.active is not None:
            self._publish_upto(k + self.p.lead)
        self.t_pace += time.perf_counter() - t0

    def _on_hold_timer(self) -> None:
        if self.pending:
            self._try_decide()
        if self.active is not None and not self.subs_ready and self.k_pace is not None:
            self._publish_upto(self.k_pace + self.p.lead)

    def _missing_subscribers(self) -> list[str]:
        """The nodes of p_r_subscribers / q_r_subscribers this node has not yet seen
        subscribe, or whose subscription its writer has not matched yet. Discovery fills
        the graph cache and matches the writer separately: a sample published between
        the two is lost for that reader (VOLATILE), e.g. ik_node's seed."""
        ns = self.get_namespace()
        missing = []
        for pub, names in ((self.pub_p, self.p.p_r_subscribers),
                           (self.pub_q, self.p.q_r_subscribers)):
            if names:
                info = self.get_subscriptions_info_by_topic(pub.topic_name)
                have = {i.node_name for i in info if i.node_namespace == ns}
                gone = [n for n in names if n not in have]
                if not gone and pub.get_subscription_count() < len(info):
                    gone = [f"{len(info) - pub.get_subscription_count()} subscription(s) "
                            "not matched yet"]
                missing += [f"{n} on {pub.topic_name}" for n in gone]
        return missing

    def _publish_upto(self, k_limit: int) -> None:
        s = self.active
        hi = min(k_limit, s.k_end)
        if self.k_next > hi:
            return
        if not self.subs_ready:  # hold the trial's samples until its subscribers are there
            now = time.monotonic()
            if now - self.t_subs_check < 0.02:
                return
            self.t_subs_check = now
            missing = self._missing_subscribers()
            if missing:
                if now - self.t_subs_warn > 2.0:
                    self.t_subs_warn = now
                    self.log.warning(f"trial {self.active_key[0]}: holding its samples "
                                     f"until these subscribe: {', '.join(missing)}")
                return
            self.subs_ready = True
        t0 = time.perf_counter()
        p_msgs, q_msgs, n_joint, k0 = self.p_msgs, self.q_msgs, s.n_joint, s.k0
        pub_p, pub_q = self.pub_p.publish, self.pub_q.publish
        k = self.k_next
        while k <= hi:
            i = k - k0
            if i < n_joint:  # joint-space sample: its /q_r first (ik_node seeds from it)
                pub_q(q_msgs[i])
                self.n["q_r"] += 1
            pub_p(p_msgs[i])
            k += 1
        self.n["p_r"] += k - self.k_next
        self.k_next = k
        self.k_published = k - 1
        dt = time.perf_counter() - t0
        self.t_pub += dt
        self.t_pub_max = max(self.t_pub_max, dt)
        if k > s.k_end:
            self.cpu_trials += time.process_time() - self.cpu_trial0
            self.cpu_samples += s.n
            self.log.info(f"trial {self.active_key[0]}: all {s.n} samples published "
                          f"(up to {s.k_end})")

    # --- status and end ----------------------------------------------------------------
    def status(self) -> dict:
        n = dict(self.n)
        samples = max(n["p_r"], 1)
        return {"node": NAME, **n, "pace_rejected": dict(self.pace_rejected),
                "pace_resyncs": self.pace_gate.resyncs,
                "pace_unconfirmed": len(self.pace_gate.run),
                "trial_rejected": dict(self.trial_rejected),
                "refused_by": dict(self.refused_by),
                "k_pace": self.k_pace, "k_published": self.k_published,
                "publish_us_per_sample": round(self.t_pub / samples * 1e6, 2),
                "publish_max_ms": round(self.t_pub_max * 1e3, 3),
                "pace_us": round(self.t_pace / max(n["paces"], 1) * 1e6, 2),
                "cpu_us_per_sample": round(self.cpu_trials / max(self.cpu_samples, 1) * 1e6, 1)}

    def on_exit(self) -> None:
        report_exit(self, NAME, f"finished: {json.dumps(self.status())}",
                    (self.pub_p, self.pub_q, self.pub_status))


NODE_CLASS = TrajectoryNode  # what rrr-container builds (rrr_common.container)


def main(args=None) -> int:
    return run(TrajectoryNode, args, name=NAME)


if __name__ == "__main__":
    sys.exit(main())
