"""In-process handoff: a sample published by one node reaches the hot subscriptions of
the other nodes of the same process in the same loop, without a DDS round trip.

Why: where the graph is composed into one process (:mod:`rrr_common.container`), every
per-sample edge (plant -> controller -> plant, trajectory -> IK -> controller) still went
through DDS: the publish, Fast DDS's delivery into the reader (in real time through its
asynchronous publishing thread, ``rrr_bringup.graph.REALTIME_ENV``), a wake-up of the
loop's wait set and a take. In real time that hop made the answer to a sample miss its
tick now and then (the plant's "missed"); in lock-step it is a wait-set round per edge.
ros2_control hands data between its components in process for the same reason.

How (:class:`Handoff`, used by the fast spin loop of :mod:`rrr_common.node`):

- At the start of the loop every publisher of the process's nodes whose topic has a hot
  subscription with ``raw=True`` in the same process gets its ``publish`` wrapped: the
  message still goes to DDS (other processes, the bag, ``ros2 topic echo`` see it as
  before), and a serialised one (``bytes``, how every per-sample topic is published) is
  also queued for each of those subscriptions. A message object is not handed off (DDS
  delivers it as before).
- The loop delivers the queue after each callback it runs, in publication order (a
  callback that publishes in turn appends to the same queue: no recursion, no callback
  runs inside another), at most :data:`DELIVER_MAX` callbacks at a time; what is left
  goes in the next round of the loop, which then does not wait. Without that bound a
  lock-step loop that needs nothing from outside the process (the plant and homing
  between trials) would go on in the queue forever: no DDS take, no timer, no signal,
  no stop request.
- Back-pressure: the queue also waits while the next sample's publisher is more than
  :data:`LAG_MAX` samples ahead of the DDS copies to that subscription (:meth:`take`).
  In lock-step between trials nothing else paces the chain plant -> homing -> plant,
  and without this it ran 1.5 s ahead of its copies (more than :data:`AWAITED_MAX`: each
  late copy was then taken for a new sample, a "past" rejection; the fault suite's
  test_foreign_joint_states found it). Copies that never come are given up on after
  :data:`STALL_MAX`.
- The DDS copy of a handed-off sample reaches the same subscription later: the loop drops
  it without calling the callback. rclpy cannot tell a subscription to ignore its own
  participant's publications (rmw's ``ignore_local_publications`` is not exposed) and its
  message info carries no publisher GID, so a copy is recognised by its bytes: each
  subscription keeps the bytes handed to it whose DDS copy has not come yet
  (:data:`AWAITED_MAX`, oldest first). A message from another process with the very
  same bytes as one still awaited is taken for the copy and the copy itself is then
  delivered in its place: the callback sees the same bytes once either way, and a
  genuine duplicate of a sample (the fault suite's) comes after the copy and is
  rejected and counted by the node as before.
- Exactly once: a sample whose DDS copy is taken before the queue delivers it (another
  subscription's callback in the same round) is still delivered once, by the queue.

When: a node of the process asks for it with ``local_handoff = True`` -- the plant, in
both modes. Real time: the answer in the same wake-up as the tick. Lock-step: the writing
trial over the whole graph ran 1.03-1.67x faster (e.g. 1985, 2502 samples/s against
1633, 1498 in alternate runs; arrays bit-identical).
``RRR_LOCAL_HANDOFF=0`` turns it off, ``=1`` on (bench_graph measures both ways in one
run). Publishers created after the loop started are not wrapped (DDS only)."""
from __future__ import annotations

import os
from collections import deque

ENV = "RRR_LOCAL_HANDOFF"
# samples handed to one subscription whose DDS copy may still come (a copy that never
# comes, e.g. published before discovery matched the reader, ages out after this many)
AWAITED_MAX = 1024
# callbacks the loop runs from the queue before it looks at DDS, timers and signals again
# (about 20 lock-step samples of plant, controller and homing)
DELIVER_MAX = 64
# [samples] how far a publisher's handed-off samples may run ahead of their DDS copies to
# one subscription before the queue waits for DDS (lock-step: nothing else bounds it)
LAG_MAX = 256
# [s] how long the queue waits for copies that do not come before it gives them up
STALL_MAX = 0.5


def enabled(nodes, environ=os.environ) -> bool:
    """On if a node of the process asks for it (``local_handoff = True``: the plant),
    unless ``RRR_LOCAL_HANDOFF`` says 0 (or 1: on in any case)."""
    v = environ.get(ENV, "").strip().lower()
    if v in ("0", "false", "no", "off"):
        return False
    if v in ("1", "true", "yes", "on"):
        return True
    return any(getattr(n, "local_handoff", False) for n in nodes)


class Handoff:
    """The queue, the wrapped publishers and what each subscription still awaits from
    DDS (module doc). ``nodes``: the process's nodes; ``hot``: their hot subscriptions."""

    def __init__(self, nodes, hot):
        self.queue: deque = deque()  # (subscription, bytes, its awaited), publication order
        self.held_since: float | None = None  # the queue waits for DDS copies (take)
        self.forgotten = 0                  # awaited copies given up on (STALL_MAX)
        # id(subscription) -> one deque per local publisher of its topic: the bytes handed
        # to it whose DDS copy has not come yet (DDS keeps each writer's order)
        self.awaited: dict[int, list[deque]] = {}
        self.dropped: dict[int, int] = {}   # id(subscription) -> DDS copies dropped
        self.lost: dict[int, int] = {}      # id(subscription) -> copies that never came
        by_topic: dict[str, list] = {}
        for s in hot:
            if getattr(s, "raw", False):
                by_topic.setdefault(s.topic_name, []).append(s)
        self.edges: list[tuple[str, str, str]] = []  # (publishing node, topic, reading node)
        owner = {id(s): n for n in nodes for s in (getattr(n, "hot_subscriptions", ()) or ())}
        self._restore = []
        for n in nodes:
            for pub in list(n.publishers):
                subs = by_topic.get(pub.topic_name)
                if subs:
                    self._wrap(pub, subs)
                    self.edges += [(n.get_name(), pub.topic_name, owner[id(s)].get_name())
                                   for s in subs]

    def __bool__(self) -> bool:
        return bool(self._restore)

    def describe(self) -> str:
        """One line: which node hands which topic to which (for the log)."""
        by: dict[tuple[str, str], list[str]] = {}
        for pub, topic, sub in self.edges:
            by.setdefault((pub, topic), []).append(sub)
        return "; ".join(f"{pub} {topic} -> {', '.join(subs)}"
                         for (pub, topic), subs in by.items())

    def _wrap(self, pub, subs) -> None:
        original = pub.publish
        queue = self.queue
        targets = []
        for s in subs:
            awaited = deque(maxlen=AWAITED_MAX)
            self.awaited.setdefault(id(s), []).append(awaited)
            self.dropped.setdefault(id(s), 0)
            self.lost.setdefault(id(s), 0)
            targets.append((s, awaited))

        def publish(msg):
            original(msg)
            if type(msg) is bytes:
                for s, awaited in targets:
                    awaited.append(msg)
                    queue.append((s, msg, awaited))

        pub.publish = publish
        self._restore.append(pub)

    def take(self, now: float):
        """The next (subscription, bytes) to deliver, or None: the queue is empty, or its
        next sample's publisher is more than :data:`LAG_MAX` samples ahead of that
        subscription's DDS copies (``held_since`` says since when; the loop then waits for
        DDS instead). Held longer than :data:`STALL_MAX`, the oldest awaited copies are
        given up on (counted in ``lost`` and ``forgotten``) and the queue goes on."""
        q = self.queue
        if not q:
            self.held_since = None
            return None
        s, data, awaited = q[0]
        if len(awaited) > LAG_MAX:
            if self.held_since is None:
                self.held_since = now
                return None
            if now - self.held_since < STALL_MAX:
                return None
            n = len(awaited) - LAG_MAX // 2
            for _ in range(n):
                awaited.popleft()
            self.lost[id(s)] += n
            self.forgotten += n
        self.held_since = None
        q.popleft()
        return s, data

    def is_copy(self, sub, data) -> bool:
        """True (and forgotten) if ``data``, just taken from DDS by ``sub``, is the copy
        of a sample handed to it in process: the loop drops it. A copy found behind the
        oldest awaited of its publisher means those older ones were never delivered
        (e.g. a reader's KEEP_LAST history overwrote them while the loop handed samples
        on): they are forgotten, so the search stays short."""
        per_pub = self.awaited.get(id(sub))
        if not per_pub:
            return False
        for awaited in per_pub:
            if awaited and awaited[0] == data:
                awaited.popleft()
                self.dropped[id(sub)] += 1
                return True
        for awaited in per_pub:
            if not awaited:
                continue
            try:
                i = awaited.index(data)
            except ValueError:
                continue
            for _ in range(i + 1):
                awaited.popleft()
            self.dropped[id(sub)] += 1
            self.lost[id(sub)] += i
            return True
        return False

    def restore(self) -> None:
        """Unwrap the publishers (the loop ended)."""
        for pub in self._restore:
            try:
                del pub.publish
            except AttributeError:
                pass
        self._restore = []
        self.queue.clear()
