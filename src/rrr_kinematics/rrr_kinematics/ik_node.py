"""ik_node: turns every /p_r sample with ik = 1 into /q_r (closed-form IK, docs/method.md §2.4).

Thin node (docs/development.md); the core is ``rrr_kinematics.ik_stream`` (``SeededIK``
over ``IKSolver``, about 3 µs per sample; ``check_p_r`` and ``SampleWindow`` decide which
messages belong to the stream).

Continuity: the ik = 1 samples of a trial follow its joint-space start-up samples, whose
/q_r trajectory_node publishes itself. A *segment* is a run of ik = 1 samples with
consecutive k (gaps of up to ``MAX_GAP`` samples, e.g. a rejected sample, keep the
segment). The first sample k of a segment is seeded with the /q_r of sample k − 1 (the
node subscribes /q_r and keeps the last ``RING`` samples by k): the IK branch comes from
that seed (``ik.elbow``/``ik.waist`` "auto", the default), q1 is the 2π multiple nearest
the seed's, and q2, q3 get the seed's whole turns. So the joint reference continues the
joint segment exactly as ``rrr_trajectory.Plan.joint_reference`` does. If that /q_r has
not arrived, the segment's samples wait for it (no /q_r is published meanwhile) up to
``seed_timeout`` wall seconds; then the IK starts unseeded (q1, q2 in (-π, π]) with a
warning. A first sample farther than ``max_jump`` from its seed is warned about (branch
or config mismatch between the nodes).

Output hold: a /q_r published into a reader that discovery has not matched yet is lost
for that reader (VOLATILE). So the first /q_r samples are held until every node named in
``q_r_subscribers`` (default controller_node: the consumer) subscribes /q_r in this
namespace, as seen in this node's graph, *and* the writer has matched every /q_r
subscription the graph shows; then everything held is published in order, and nothing
is held again. Matching "every subscription the graph shows" alone was not enough (issue
#8): a node that starts late may see only its own /q_r subscription when trajectory_node
(which waited for this node) already sends /p_r, and the first samples went to nobody.
The hold for a named consumer has no time bound (it cannot receive a sample before it
is matched, so holding costs it nothing; discovery took up to 2.2 s on a loaded machine),
only a size bound: queue_depth held samples, then they go out with a warning. Other
subscriptions that the graph shows unmatched are waited for at most ``match_timeout``;
then the held samples go out with a warning (those readers may miss them).

Timing (lock-step, docs/architecture.md): the controller waits ``reference_timeout``
(2.0 s) for q_r[k]. While its consumers are connected a sample waits here at most
``seed_timeout`` + ``match_timeout`` (0.5 + 0.5 s by default, plus the 50 ms timer), so
both, and their sum, must stay below the controller's reference_timeout: the wait
closest to the cause ends first and is named in the log. (A consumer that is not
connected gets nothing from anybody; ik_node's log names it every 2 s.)

Every /p_r with ik = 1 gives exactly one /q_r, or one counted, logged rejection. Checked
in this order, before anything else happens with the message (no segment, seed or IK
state changes for a rejected one): the message decodes; it is well-formed
(``check_p_r``: 11 values, k a sample index, every value finite, ik 0 or 1); it belongs
to the stream (``SampleWindow``, window ``MAX_GAP``: not a duplicate of the latest
sample, not behind it, not far ahead of it unless ``CONFIRM`` consecutive samples confirm
a jump, e.g. the next trial; the first samples of a trial wait for that confirmation,
without loss); then the IK may still reject a tip position that is unreachable or
singular (``margins``). A rejection is a throttled error (per reason, at most one a
second) naming the topic, the sample k and the reason, a counter (``rejected`` and
``rejected_by`` {reason: n} in the status), and NO /q_r for it — the controller waits
for / holds its reference and reports. A /q_r (seed) that is malformed is ignored and
counted (``bad_q_r``). The node keeps running.

Cost: both subscriptions are raw and on rrr_common's fast path; /p_r data is unpacked
from the CDR bytes with one struct call (no Python message is built), /q_r likewise
(k and q kept in a ring by k), and /q_r is published as serialized bytes
(``rrr_common.raw.RawArray``). Parse + checks + IK + pack is about 10 µs; the DDS publish
dominates. The counters logged at exit (``finished: {...}``) have the per-sample callback
and IK times and the process CPU time per sample, and what was still held at exit.
"""
from __future__ import annotations

import json
import math
import struct
import sys
import time

from rclpy.node import Node
from rclpy.parameter import Parameter

from rrr_common import topics as T
from rrr_common import waits
from rrr_common.node import LogThrottle, report_exit, run
from rrr_common.params import Param, at_least, greater_than, one_of, declare
from rrr_common.qos import with_min_depth
from rrr_common.raw import RawArray, array_data
from rrr_kinematics.errors import KinematicsError
from rrr_common.samples import SampleError, SampleWindow
from rrr_kinematics.ik_stream import SeededIK, check_p_r, check_q_r
from rrr_kinematics.kinematics import Margins

NAME = "ik_node"
RING = 4096      # /q_r samples kept by k for seeding
MAX_GAP = 50     # ik = 1 samples this close (in k) to the previous one continue the segment
CONFIRM = 3      # consecutive samples that confirm a jump of the /p_r stream (SampleWindow)

P_R_FIELDS = T.P_R.fields if T.P_R.fields[-1:] == ("ik",) else T.P_R.fields + ("ik",)
P_R_SIZE = len(P_R_FIELDS)   # 11: [k, x, y, z, xd, yd, zd, xdd, ydd, zdd, ik]

_M = Margins()
PARAMS = (
    Param("ik.elbow", "auto", "IK elbow branch: auto = the branch of the seed /q_r (the "
          "joint reference before the segment), down (sin q3 > 0) | up",
          one_of("auto", "down", "up")),
    Param("ik.waist", "auto", "IK waist branch: auto = the branch of the seed /q_r, "
          "front (rho > 0) | back", one_of("auto", "front", "back")),
    Param("margins.min_sin_q3", _M.min_sin_q3, "reject samples with |sin q3| below this "
          "(elbow singularity; keep it <= trajectory_node's, which validated the plan)",
          ("must be in (0, 1)", lambda v: 0.0 < v < 1.0)),
    Param("margins.min_rho", _M.min_rho, "[m] reject samples with |rho| below this "
          "(joint-1 axis singularity)", greater_than(0.0)),
    Param("margins.reach", _M.reach, "[m] reject samples closer than this to the reach "
          "spheres", at_least(0.0)),
    Param("seed_timeout", 0.5, "[s] wall: how long the first samples of a segment wait "
          "for the /q_r of the sample before it; then the IK starts unseeded (warning). "
          "Lock-step: must stay below controller_node.reference_timeout (2.0 s), and so "
          "must seed_timeout + match_timeout (the longest a sample can wait here while "
          "its consumers are connected)", greater_than(0.0)),
    Param("match_timeout", 0.5, "[s] wall: once every node of q_r_subscribers is there, "
          "how long the first /q_r samples are still held for other /q_r subscriptions "
          "that the graph shows but the writer has not matched yet; then they are "
          "published anyway (warning; those readers may miss them). Lock-step: must stay "
          "below controller_node.reference_timeout (2.0 s), and so must seed_timeout + "
          "match_timeout", at_least(0.0)),
    Param("q_r_subscribers", ["controller_node"], "nodes (in this namespace) that consume "
          "/q_r: the first /q_r samples are held until all of them subscribe (as this "
          "node's graph shows it; at most queue_depth samples), since a sample published "
          "before a reader is matched is lost for it ([] = none named)",
          type=Parameter.Type.STRING_ARRAY),
    Param("max_jump", 0.05, "[rad] warn if the first IK sample of a segment is farther "
          "than this from its seed /q_r", greater_than(0.0)),
    Param("queue_depth", 2000, "history depth of the /p_r and /q_r subscriptions and of "
          "the /q_r publisher (>= trajectory_node's lead + margin)", at_least(1)),
)


class IKNode(Node):
    def __init__(self, **node_kwargs):
        # node_kwargs: rclpy.node.Node options (cli_args, ... : rrr_common.container)
        super().__init__(NAME, **node_kwargs)
        self.log = self.get_logger()
        p = self.p = declare(self, PARAMS)
        waits.check_own(NAME, vars(p), node_kwargs)  # vs the other nodes in its params files
        try:
            margins = Margins(getattr(p, "margins.min_sin_q3"), getattr(p, "margins.min_rho"),
                              getattr(p, "margins.reach"))
            self.ik = SeededIK(getattr(p, "ik.elbow"), getattr(p, "ik.waist"), margins)
        except KinematicsError as exc:
            raise ValueError(f"bad IK parameters: {exc}") from None

        self.n = {"received": 0, "published": 0, "joint_space": 0, "rejected": 0,
                  "segments": 0, "seeded": 0, "unseeded": 0, "jumps": 0, "waited": 0,
                  "held": 0, "bad_q_r": 0}
        self.rejected_by: dict = {}   # reason -> count (the sum is n["rejected"])
        # which /p_r belong to the stream: in order, no duplicates, no far jumps unless
        # CONFIRM consecutive samples confirm one (the first samples of a trial)
        self.gate = SampleWindow(MAX_GAP, CONFIRM, anchor_first=False, field="data[0] (k)")
        self.t_cb = 0.0          # [s] summed /p_r callback time of ik = 1 samples
        self.n_timed = 0         # callbacks in t_cb (samples solved on arrival)
        self.t_cb_max = 0.0
        self.t_solve = 0.0       # [s] summed IK time
        self.ring: list = [None] * RING   # (k, raw /q_r bytes)
        self.prev_k = None       # k of the previous ik = 1 sample (solved or rejected)
        self.pending: list = []  # (k, data) of a segment waiting for its seed
        self.pending_since = 0.0
        # /q_r held until q_r_subscribers are on the graph and the writer has matched every
        # subscription the graph shows (a sample published before the match is lost for
        # that reader: VOLATILE); checked until true once, then published at once
        self.outbox: list[bytes] = []
        self.matched = False
        self.t_hold = 0.0        # wall time of the first held sample
        self.t_hold_warn = 0.0
        self.t_named = None      # since when only unmatched, unnamed subscriptions are missing
        self._solved = False     # the current /p_r callback solved a sample
        self._throttle = LogThrottle()   # one error line per reason and second

        depth = p.queue_depth
        self.pack = RawArray(T.Q_R)
        self.pub = self.create_publisher(T.Q_R.type, T.Q_R.ros_name,
                                         with_min_depth(T.Q_R.qos, depth))
        self.sub_p = self.create_subscription(T.P_R.type, T.P_R.ros_name, self._on_p_r,
                                              with_min_depth(T.P_R.qos, depth), raw=True)
        self.sub_q = self.create_subscription(T.Q_R.type, T.Q_R.ros_name, self._on_q_r,
                                              with_min_depth(T.Q_R.qos, depth), raw=True)
        self.p_name, self.q_name = self.sub_p.topic_name, self.sub_q.topic_name
        self.cpu = [0.0, 0, 0.0, 0]   # process CPU time and received count: first, latest
        self.hot_subscriptions = [self.sub_p, self.sub_q]  # rrr_common.node fast path
        from rrr_common import diagnostics  # wall-clock timers: seed and match waits
        self.timer = self.create_timer(0.05, self._on_timer, clock=diagnostics.steady_clock())
        self.diag = diagnostics.DiagnosticsPublisher(self, status=self.status,
                                                     every=diagnostics.PERIOD)
        subs = ", ".join(p.q_r_subscribers) or "none named"
        self.log.info(f"ready: {self.p_name} -> {self.q_name}, branch "
                      f"{getattr(p, 'ik.elbow')}/{getattr(p, 'ik.waist')}, {margins}; "
                      f"holds its first {self.q_name} until these subscribe: {subs}")

    # --- errors ------------------------------------------------------------------------
    def _reject(self, key: str, k, reason: str) -> None:
        self.n["rejected"] += 1
        self.rejected_by[key] = self.rejected_by.get(key, 0) + 1
        suppressed = self._throttle.check(key)
        if suppressed is None:
            return
        where = f"sample {k}" if k is not None else "a sample"
        more = f"; {suppressed} more like it in the last second" if suppressed else ""
        self.log.error(f"{self.p_name}: {where} rejected: {reason}; no {self.q_name} "
                       f"published for it ({self.n['rejected']} rejected so far{more})")

    # --- /q_r: seeds ---------------------------------------------------------------------
    def _on_q_r(self, raw) -> None:
        # k of the sample is the first double of data; read it without decoding the rest
        try:
            data = array_data(raw, T.Q_R.type)
            k = check_q_r(data, T.Q_R.size)
        except (ValueError, struct.error):  # SampleError too: not a usable seed
            self.n["bad_q_r"] += 1
            return
        self.ring[k % RING] = (k, data)
        if self.pending and k == self.pending[0][0] - 1:
            self._flush(self._seed_from(data))

    def _seed_from(self, data):
        q = data[1:4]
        return q if all(math.isfinite(v) for v in q) else None

    def _seed_for(self, k: int):
        e = self.ring[(k - 1) % RING]
        if e is not None and e[0] == k - 1:
            return self._seed_from(e[1])
        return None

    # --- /p_r ----------------------------------------------------------------------------
    def _on_p_r(self, raw) -> None:
        t0 = time.perf_counter()
        self.n["received"] += 1
        if not self.n["received"] & 63:   # CPU time of the process, every 64 samples
            c = self.cpu
            if not c[1]:
                c[0], c[1] = time.process_time(), self.n["received"]
            else:
                c[2], c[3] = time.process_time(), self.n["received"]
        try:
            data = array_data(raw, T.P_R.type)
        except (ValueError, struct.error) as exc:
            return self._reject("decode", None, f"cannot decode the message: {exc}")
        try:
            k, _ = check_p_r(data, P_R_FIELDS)
        except SampleError as exc:
            return self._reject(exc.reason, exc.k, str(exc))
        self._solved = False
        accepted = self.gate.offer(k, data)
        if self.gate.rejected:
            self._gate_rejections()
        for k, data in accepted:
            self._accept(k, data)
        if self._solved and len(accepted) == 1:  # timed: one sample solved on arrival
            dt = time.perf_counter() - t0
            self.n_timed += 1
            self.t_cb += dt
            if dt > self.t_cb_max:
                self.t_cb_max = dt

    def _gate_rejections(self) -> None:
        for k, _, reason, text in self.gate.take_rejected():
            self._reject(reason, k, text)

    def _accept(self, k: int, data) -> None:
        """A /p_r sample of the stream (well-formed, in order): solve, or wait for a seed."""
        if data[10] == 0.0:                 # joint-space sample: trajectory_node's /q_r
            self.n["joint_space"] += 1
            self.prev_k = None
            if self.pending:
                self._start_unseeded("the segment ended before its seed arrived")
            return
        if self.pending:
            if 0 < k - self.pending[-1][0] <= MAX_GAP:
                self.pending.append((k, data))
                return
            self._start_unseeded("another segment began before the seed arrived")
        prev = self.prev_k
        if prev is None or not 0 < k - prev <= MAX_GAP or not self.ik.active:
            seed = self._seed_for(k)
            if seed is None:                # wait for the /q_r of k − 1
                self.pending = [(k, data)]
                self.pending_since = time.monotonic()
                self.n["waited"] += 1
                return
            self._start(seed)
        self._solve(k, data)

    def _start(self, seed) -> None:
        self.ik.start(seed)
        self.n["segments"] += 1
        self.n["seeded" if seed is not None else "unseeded"] += 1

    def _solve(self, k: int, data) -> None:
        self.prev_k = k
        self._solved = True
        t0 = time.perf_counter()
        try:
            v = self.ik.solve(data[1:10], k)
        except KinematicsError as exc:
            return self._reject(exc.condition or "ik", k, exc.detail)
        self.t_solve += time.perf_counter() - t0
        ik = self.ik
        if ik.first and ik.jump is not None and ik.jump > self.p.max_jump:
            self.n["jumps"] += 1
            self.log.warning(f"{self.p_name}: sample {k}: the IK ({ik.branch[0]}/"
                             f"{ik.branch[1]}) is {ik.jump:.3g} rad from the seed "
                             f"{self.q_name} (max_jump {self.p.max_jump:g}); branch or "
                             "configuration mismatch?", throttle_duration_sec=1.0)
        self._out(self.pack.pack(k, *v))
        self.n["published"] += 1

    def _missing_subscribers(self) -> tuple[list[str], int]:
        """Who the /q_r output still waits for: the nodes of q_r_subscribers not subscribed
        in this namespace (as this node's graph shows it), and how many subscriptions on
        the graph its writer has not matched yet (graph entry and match come separately)."""
        info = self.get_subscriptions_info_by_topic(self.pub.topic_name)
        ns = self.get_namespace()
        have = {i.node_name for i in info if i.node_namespace == ns}
        named = [n for n in self.p.q_r_subscribers if n not in have]
        return named, max(len(info) - self.pub.get_subscription_count(), 0)

    def _subscribers_matched(self) -> bool:
        """Whether the held /q_r may go out (module doc, "Output hold"):

        - a node of q_r_subscribers is not there: hold. It cannot receive anything before
          its reader is matched (publishing would lose the samples for it), so holding
          costs it nothing; bounded by queue_depth held samples, not by time (a late
          start or a slow discovery took up to 2.2 s on a loaded 2-core machine);
        - they are all there, but some subscription on the graph is not matched yet:
          hold at most match_timeout (e.g. a recorder that discovery has half done);
        - else, or then: publish what is held, in order."""
        named, unmatched = self._missing_subscribers()
        now = time.monotonic()
        first = not self.outbox
        if first:
            self.t_hold = self.t_hold_warn = now
        if not named and not unmatched:
            if not first:
                self.log.info(f"{self.q_name}: every subscriber there and matched")
            return True
        if named:
            self.t_named = None
            if len(self.outbox) + 1 >= self.p.queue_depth:
                self.log.warning(f"{self.q_name}: {len(self.outbox)} samples held "
                                 f"(queue_depth) and {', '.join(named)} still not "
                                 "subscribed; publishing them anyway (they miss them)")
                return True
            if first:
                self.log.info(f"{self.q_name}: holding the first samples until these "
                              f"subscribe: {', '.join(named)}")
            elif now - self.t_hold_warn > 2.0:
                self.t_hold_warn = now
                self.log.warning(f"{self.q_name}: {len(self.outbox)} samples held "
                                 f"{now - self.t_hold:.1f} s; still waiting for these to "
                                 f"subscribe: {', '.join(named)}")
            return False
        if self.t_named is None:
            self.t_named = now
            self.log.info(f"{self.q_name}: holding the first samples until {unmatched} "
                          f"subscription(s) on the graph are matched (at most "
                          f"match_timeout {self.p.match_timeout:g} s)")
        if now - self.t_named >= self.p.match_timeout:
            self.log.warning(f"{self.q_name}: {unmatched} subscription(s) not matched after "
                             f"match_timeout {self.p.match_timeout:g} s; publishing the "
                             f"{len(self.outbox)} samples held anyway (they may miss them)")
            return True
        return False

    def _out(self, raw: bytes) -> None:
        if not self.matched:
            if not self._subscribers_matched():
                self.outbox.append(raw)
                self.n["held"] += 1
                return
            self._release()
        self.pub.publish(raw)

    def _release(self) -> None:
        self.matched = True
        box, self.outbox = self.outbox, []
        if box:
            held = (time.monotonic() - self.t_hold) * 1e3
            self.log.info(f"{self.q_name}: publishing the {len(box)} samples held "
                          f"({held:.0f} ms)")
        for raw in box:
            self.pub.publish(raw)

    def _flush(self, seed) -> None:
        pending, self.pending = self.pending, []
        self._start(seed)
        for k, data in pending:
            self._solve(k, data)

    def _start_unseeded(self, why: str) -> None:
        k = self.pending[0][0]
        self.log.warning(f"{self.p_name}: no {self.q_name} for sample {k - 1} ({why}): the "
                         f"IK from sample {k} starts without a seed (q1, q2 in (-pi, pi]); "
                         "the joint reference may jump by whole turns")
        self._flush(None)

    def _on_timer(self) -> None:
        if not self.matched and self.outbox and self._subscribers_matched():
            self._release()
        if self.pending and time.monotonic() - self.pending_since > self.p.seed_timeout:
            self._start_unseeded(f"not received within seed_timeout "
                                 f"{self.p.seed_timeout:g} s")

    # --- status and end ----------------------------------------------------------------
    def status(self) -> dict:
        n = dict(self.n)
        solved = max(n["published"], 1)
        c = self.cpu
        cpu_us = (c[2] - c[0]) / (c[3] - c[1]) * 1e6 if c[3] > c[1] else 0.0
        return {"node": NAME, **n, "rejected_by": dict(self.rejected_by),
                "resyncs": self.gate.resyncs,
                "unpublished": {"held": len(self.outbox), "waiting_for_seed":
                                len(self.pending), "unconfirmed": len(self.gate.run)},
                "callback_us": round(self.t_cb / max(self.n_timed, 1) * 1e6, 2),
                "callback_max_us": round(self.t_cb_max * 1e6, 1),
                "ik_us": round(self.t_solve / solved * 1e6, 2),
                "cpu_us_per_sample": round(cpu_us, 1)}

    def on_exit(self) -> None:
        report_exit(self, NAME, f"finished: {json.dumps(self.status())}", (self.pub,))


NODE_CLASS = IKNode  # what rrr-container builds (rrr_common.container)


def main(args=None) -> int:
    return run(IKNode, args, name=NAME)


if __name__ == "__main__":
    sys.exit(main())
