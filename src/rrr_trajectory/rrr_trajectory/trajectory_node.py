"""trajectory_node: publishes a trial's references /p_r (and joint-space /q_r) ahead of the plant.

Thin node (docs/development.md): the plan is ``rrr_trajectory.make_plan`` and the rows are
``rrr_trajectory.stream.reference_stream``; this module does parameters, topics, pacing.

Parameters: the trajectory parameters are the keys of rrr_trajectory's packaged
config/trajectory.yaml (the source of truth for their defaults), flattened with dots
(``type``, ``circle.r``, ``writing.text``, ``startup.t_joint``, ``limits.pd_max``, ...),
plus ``startup.q_start`` ([] = computed) and the node's own ``lead``, ``pace``,
``invalid_plan``. All are read once at start-up; the plan is built and validated then
(IK of every 1 kHz sample, limits), and its rows are computed once (vectorised).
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
would start late); k0 at or before a sample already published (overlap). A /trial that
arrives before the first pacing message is answered when that message arrives (the
node needs the plant's sample to check k0). A new accepted trial supersedes the current
one (a warning if that one was not fully published). The same trial again (same id, k0,
n) is ignored.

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
accepted). A RELIABLE KEEP_LAST writer drops unacknowledged samples once its history is
full, so the writers' history is ``lead`` + 1000 deep, and readers (ik_node, the
controller) must keep at least ``lead`` + a margin too (``qos.with_depth``). In lock-step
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
import sys
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from std_msgs.msg import String

from rrr_common import topics as T
from rrr_common.msgs import MessageError, stamp_to_k
from rrr_common.node import publisher, report_exit, run, subscription
from rrr_common.params import Param, at_least, greater_than, in_range, length, one_of, declare
from rrr_common.qos import with_min_depth
from rrr_common.raw import RawArray, raw_stamp_k
from rrr_kinematics import KinematicsError
from rrr_trajectory.errors import TrajectoryError
from rrr_trajectory.plan import load_config, make_plan
from rrr_trajectory.stream import accepted_n, reference_stream

NAME = "trajectory_node"
WRITER_MARGIN = 1000  # writer history = lead + this: a reader may lag that far without loss

# /p_r with its trailing ik flag (docs/architecture.md); kept here should topics.py lose it
P_R = T.P_R if T.P_R.fields[-1:] == ("ik",) else dataclasses.replace(
    T.P_R, fields=T.P_R.fields + ("ik",))
TRIAL_STATUS = getattr(T, "TRIAL_STATUS", None) or T.Topic(
    "/trial/status", String, T.PLANT_STATUS.qos,
    description="JSON: trial accepted/refused by trajectory_node")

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
    Param("invalid_plan", "exit", "a plan that fails validation at start-up: exit = end "
          "the node (exit code 2), refuse = keep running and refuse every /trial with "
          "the reason on /trial/status", one_of("exit", "refuse")),
)

# descriptions and rules of the trajectory parameters (defaults: the packaged yaml)
_DOC = {
    "type": ("path after the start-up segment: circle (SPEC §2.2) or writing (§2.3)",
             one_of("circle", "writing")),
    "startup.t_joint": ("[s] joint-space move home -> q_start (quintic), SPEC §2.1",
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
}
_FLOAT_LISTS = {"startup.start_offset", "startup.q_start", "limits.qd_max", "limits.qdd_max"}
_INTS = {"circle.n_circles"}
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


def _parse_trial(data) -> tuple:
    """(trial_id, k0, n, feedback) of a /trial message, or ValueError with the reason."""
    if len(data) != T.TRIAL.size:
        raise ValueError(f"{T.TRIAL.name}: data has {len(data)} values, expected "
                         f"{T.TRIAL.size} = [{', '.join(T.TRIAL.fields)}]")
    vals = list(data)
    for i, v in enumerate(vals):
        if not math.isfinite(v):
            raise ValueError(f"{T.TRIAL.name}: data[{i}] ({T.TRIAL.fields[i]}) = {v!r} is "
                             "not finite")
    tid, k0, n, fb = vals
    tid = int(tid) if tid == int(tid) else tid
    for name, v in (("k0", k0), ("n", n)):
        if v < 0 or v != int(v):
            raise ValueError(f"{T.TRIAL.name}: {name} = {v!r} is not an integer >= 0")
    fb = int(fb) if fb == int(fb) else fb
    return tid, int(k0), int(n), fb


class TrajectoryNode(Node):
    def __init__(self, **node_kwargs):
        # node_kwargs: rclpy.node.Node options (cli_args, ... : rrr_common.container)
        super().__init__(NAME, **node_kwargs)
        self.log = self.get_logger()
        p = self.p = declare(self, NODE_PARAMS + tuple(trajectory_params()))
        self.cfg = {key: val for key, val in vars(p).items()
                    if key not in {q.name for q in NODE_PARAMS}
                    and not (key in _OPTIONAL and val == _OPTIONAL[key])}
        self.plan = None
        self.invalid: Exception | None = None   # why there is no valid plan
        self.base = None                        # ReferenceStream at k0 = 0
        self._build_plan()

        self.n = {"trials_accepted": 0, "trials_refused": 0, "p_r": 0, "q_r": 0, "paces": 0,
                  "bad_pace": 0}
        self.t_pub = 0.0        # [s] summed publish time
        self.t_pub_max = 0.0    # [s] longest pace callback that published
        self.t_pace = 0.0       # [s] summed pace callback time
        self.k_pace: int | None = None   # the plant's latest sample
        self.active = None               # ReferenceStream being published
        self.active_key = None           # (trial_id, k0, n requested)
        self.k_next = 0                  # next sample of the active trial to publish
        self.k_published = -1            # last sample published (any trial)
        self.held = None                 # a /trial that came before the first pace message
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
        self.sub_trial = subscription(self, T.TRIAL, self._on_trial)
        pace_topic = T.CLOCK if p.pace == "clock" else T.JOINT_STATES
        self.pace_topic = pace_topic
        self.sub_pace = self.create_subscription(pace_topic.type, pace_topic.ros_name,
                                                 self._on_pace, pace_topic.qos, raw=True)
        self.pace_name = self.sub_pace.topic_name
        self.hot_subscriptions = [self.sub_pace]  # rrr_common.node fast path
        from rclpy.clock import Clock, ClockType  # re-checks held samples without pacing
        self.hold_timer = self.create_timer(0.05, self._on_hold_timer,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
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

    def _invalid(self, exc: Exception) -> None:
        msg = f"the {self.p.type} trajectory is invalid: {exc}"
        if self.p.invalid_plan == "exit":
            raise ValueError(msg)
        self.invalid = exc
        self.log.error(msg + "; every /trial will be refused (invalid_plan: refuse)")

    # --- /trial ------------------------------------------------------------------------
    def _on_trial(self, msg) -> None:
        try:
            trial = _parse_trial(msg.data)
        except ValueError as exc:
            tid = msg.data[0] if len(msg.data) and math.isfinite(msg.data[0]) else None
            tid = int(tid) if tid is not None and tid == int(tid) else tid
            self._status(tid, "refused", reason=str(exc))
            return
        if self.k_pace is None:
            self.held = trial
            self.log.info(f"trial {trial[0]} (k0 {trial[1]}) received; answering once "
                          f"{self.pace_name} gives the plant's sample")
            return
        self._handle_trial(trial)

    def _handle_trial(self, trial) -> None:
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
                                f"invalid: {exc}", sample=sample, t=t, **common)
        try:
            n = accepted_n(self.plan, n_req)
        except TrajectoryError as exc:
            return self._status(tid, "refused", reason=str(exc), **common)
        if k0 <= self.k_pace:
            return self._status(tid, "refused", reason=(
                f"k0 = {k0} is not after the plant's current sample {self.k_pace} "
                f"({self.pace_name}): the trial would start late"), **common)
        if k0 <= self.k_published:
            return self._status(tid, "refused", reason=(
                f"k0 = {k0} overlaps samples already published (up to {self.k_published})"),
                **common)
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
                k0=None, n_requested=None, feedback=None) -> None:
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
            self.log.error(f"trial {trial_id} refused: {reason}")

    # --- pacing and publishing -----------------------------------------------------------
    def _on_pace(self, raw) -> None:
        t0 = time.perf_counter()
        try:
            try:
                k = raw_stamp_k(raw, self.pace_name)
            except LookupError:
                m = deserialize_message(raw, self.pace_topic.type)
                k = stamp_to_k(m.clock if self.p.pace == "clock" else m.header.stamp,
                               self.pace_name)
        except MessageError as exc:
            self.n["bad_pace"] += 1
            self.log.error(f"ignored: {exc}", throttle_duration_sec=1.0)
            return
        self.k_pace = k
        self.n["paces"] += 1
        if self.held is not None:
            trial, self.held = self.held, None
            self._handle_trial(trial)
        if self.active is not None:
            self._publish_upto(k + self.p.lead)
        self.t_pace += time.perf_counter() - t0

    def _on_hold_timer(self) -> None:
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
        return {"node": NAME, **n, "k_pace": self.k_pace, "k_published": self.k_published,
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
