"""The main() of every RRR node: init, build, spin, clean exit — and publisher/subscription
helpers that take a :class:`rrr_common.topics.Topic`.

``run(node_factory, args)``:

- ``rclpy.init(args=args)``; ``node_factory()`` builds the node (it declares and
  validates its parameters there).
- A ``ValueError`` while building (``ParameterError``, a bad config file, ...) prints one
  line ``<node>: <message>`` to stderr and returns exit code 2 — no traceback.
- Spins until the context shuts down (SIGINT / SIGTERM: rclpy's signal handlers shut the
  context down), or the node sets ``node.exit_code`` (e.g. the plant after
  ``max_samples``). SIGINT / SIGTERM: exit 0, no traceback.
- Fast path: if the node lists ``hot_subscriptions`` (the per-sample critical path, e.g.
  the plant's /tau), :func:`spin` serves them from one reused wait set and calls their
  callbacks directly, with the node's timers (both in a callback group the executor
  never runs); everything else (parameter services, other subscriptions, QoS events)
  goes through a SingleThreadedExecutor drained every 10 ms (every ready callback, up to
  100; a node may ask for a longer ``drain_period``): put every 1 kHz subscription in
  ``hot_subscriptions``, the others see up to 10 ms latency.
- Several nodes in one process (:func:`run_nodes`, ``rrr-container``): one loop serves
  all their hot subscriptions and timers; the first node to set ``exit_code`` ends it. A SingleThreadedExecutor
  alone costs about 100 µs per callback (it rebuilds its wait set from every entity each
  time); with the fast path a plant ↔ controller ping-pong runs at about 3000-4600 round
  trips/s instead of about 1500 on this machine. ``RRR_PLAIN_EXECUTOR=1`` disables it.
- Background work: every timer not in a node's ``hot_timers`` (status, diagnostics,
  watchdogs) and the executor drain (only when :class:`ExecutorProbe` finds something
  ready for it) run one job at a time, each only while every node's
  ``background_gate()`` (if it has one) is true, or once it has waited
  :data:`MAX_DEFER`; while a gate is closed they are left out of the wait set and polled
  at each wake-up. A real-time plant opens its gate once the current sample is answered
  and its next tick is at least 0.25 ms away, so a status or a drain (0.3-1 ms) no
  longer delays the answer or the next tick; without gates (lock-step) nothing changes.
- In-process handoff (:mod:`rrr_common.handoff`, where a node asks for it with
  ``local_handoff``: the plant, in both modes): a sample one node publishes as bytes reaches
  the other nodes' raw hot subscriptions right after the publishing callback, in the same
  wake-up; its DDS copy to them is dropped.
- The fast path records when each callback it runs starts and ends
  (:class:`rrr_common.looptrace.LoopTrace`, the last 64); a node with a ``loop_trace``
  attribute gets the process's trace, so a real-time plant can say which callback a late
  tick waited for.
- An exception inside a callback is a bug: logged with its traceback, exit code 1.
- Always destroys the node and calls ``rclpy.try_shutdown()``.

A node may define ``on_exit()`` (called once before destruction, e.g. to flush a file or
wait for the last samples to be acknowledged).
"""
from __future__ import annotations

import gc
import os
import sys
import math
import time
import traceback
from typing import Callable

import rclpy
from rclpy.executors import (ConditionReachedException, ExternalShutdownException,
                             ShutdownException, SingleThreadedExecutor, TimeoutException)
from rclpy.callback_groups import CallbackGroup
from rclpy.signals import SignalHandlerGuardCondition

from rrr_common import handoff as _handoff
from rrr_common import looptrace
from rrr_common.looptrace import LoopTrace
from rrr_common.topics import Topic

EXIT_OK, EXIT_ERROR, EXIT_CONFIG = 0, 1, 2
# [s] the longest the fast path defers background work (timers not in hot_timers, the
# executor drain) while a node's background_gate() is closed (module doc)
MAX_DEFER = 0.02


def publisher(node, topic: Topic):
    """A publisher of ``topic`` with its type and QoS (name relative to the node's
    namespace, see :attr:`Topic.ros_name`)."""
    return node.create_publisher(topic.type, topic.ros_name, topic.qos)


def subscription(node, topic: Topic, callback, qos=None):
    """A subscription to ``topic`` with its type and QoS (or ``qos``, e.g. a deeper one)."""
    return node.create_subscription(topic.type, topic.ros_name, callback, qos or topic.qos)


def wait_acked(publishers, timeout: float = 1.0) -> None:
    """Give each of ``publishers`` (None: skipped) up to ``timeout`` s until every
    subscriber has acknowledged its samples (best effort: e.g. at exit)."""
    from rclpy.duration import Duration
    for pub in publishers:
        if pub is not None:
            try:
                pub.wait_for_all_acked(Duration(seconds=timeout))
            except Exception:  # noqa: BLE001 - best effort only
                pass


def report_exit(node, name: str, line: str, publishers=()) -> None:
    """A node's final status line from ``on_exit``: logged (then ``publishers`` get
    :func:`wait_acked`) while the context is up; printed to stderr as ``[name] line``
    after a signal shut it down (no rosout then)."""
    if node.context.ok():
        node.get_logger().info(line)
        wait_acked(publishers)
    else:
        print(f"[{name}] {line}", file=sys.stderr, flush=True)


def _stop_requested(nodes) -> bool:
    return any(getattr(n, "exit_code", None) is not None for n in nodes)


def _spin_plain(nodes, executor) -> None:
    ctx = executor.context
    while ctx.ok() and not _stop_requested(nodes):
        executor.spin_once(timeout_sec=0.1)


class LogThrottle:
    """At most one log line per key every ``period`` wall seconds; counts the ones held
    back, so the next line can say how many."""

    def __init__(self, period: float = 1.0):
        self.period = period
        self._last: dict = {}   # key -> (wall time of the last line, held back since)

    def check(self, key) -> int | None:
        """None: hold this line back (counted); else a line may go out now, and the
        number held back since the previous one is returned."""
        now = time.monotonic()
        last, held = self._last.get(key, (-math.inf, 0))
        if now - last < self.period:
            self._last[key] = (last, held + 1)
            return None
        self._last[key] = (now, 0)
        return held


class NotExecutedGroup(CallbackGroup):
    """A callback group the executor never executes: its entities are served by their
    node itself. The fast path puts the hot subscriptions here (the executor would take
    their messages itself at about 100 µs each, and rebuild a wait set of every entity of
    every node for it); trajectory_node its probe subscription (read with timestamps)."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


def _all_timers(nodes) -> list:
    return [t for n in nodes for t in n.timers]


def _relative(node, topic: str) -> str:
    """A topic's name without the node's namespace (``/ns/tau`` -> ``tau``)."""
    ns = node.get_namespace().rstrip("/") + "/"
    return topic[len(ns):] if topic.startswith(ns) else topic


def _sub_names(nodes, hot) -> list[str]:
    """The trace's name of each hot subscription: ``<node> <topic, relative>``."""
    owner = {id(s): n for n in nodes for s in (getattr(n, "hot_subscriptions", ()) or ())}
    return [f"{owner[id(s)].get_name()} {_relative(owner[id(s)], s.topic_name)}" for s in hot]


def _sub_ids(nodes, hot, trace: LoopTrace, suffix: str = "") -> list[int]:
    """The trace's name id of each hot subscription (``suffix``: e.g. " in process")."""
    return [trace.name_id(name + suffix) for name in _sub_names(nodes, hot)]


def _timer_ids(nodes, timers, trace: LoopTrace) -> list[int]:
    """The trace's name id of each timer: ``<node> timer <callback>``."""
    owner = {id(t): n for n in nodes for t in n.timers}
    return [trace.name_id(f"{owner[id(t)].get_name()} timer "
                          f"{getattr(t.callback, '__name__', 'callback')}") for t in timers]


def drain_period(nodes, default: float = 0.01) -> float:
    """How often the fast path lets the executor run everything else: ``default``, or
    the longest ``drain_period`` a node asks for (a real-time plant does: one drain costs
    0.3-1 ms in a composed process, which would make its next 1 kHz tick late)."""
    asked = [float(n.drain_period) for n in nodes if getattr(n, "drain_period", None)]
    return max(asked) if asked else default


def _gates(nodes) -> list:
    """The nodes' ``background_gate`` methods (module doc: deferring background work)."""
    return [g for g in (getattr(n, "background_gate", None) for n in nodes) if callable(g)]


def _hot_timer_ids(nodes) -> set[int]:
    return {id(t) for n in nodes for t in (getattr(n, "hot_timers", ()) or ())}


def _spin_fast(nodes, executor, hot, poll: float = 0.01) -> None:
    """Serve ``hot`` subscriptions and the nodes' timers from one reused wait set (the
    same rclpy WaitSet calls rclpy.wait_for_message uses); every ``poll`` s (or the
    nodes' :func:`drain_period`) run what is ready in ``executor`` (the rest).

    Background work (every timer not in a node's ``hot_timers``, and the executor drain)
    runs only while every node's ``background_gate()`` is true, or once it has waited
    :data:`MAX_DEFER` (module doc)."""
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    ctx = nodes[0].context
    # The guard condition rclpy's signal handler triggers. It must outlive this loop:
    # destroying it while the handler thread triggers it (SIGINT raises KeyboardInterrupt
    # here right away) crashed the process (SIGSEGV, 2 in 60 SIGINTs). So use the
    # executor's own, which lives as long as the executor.
    sigint = getattr(executor, "_sigint_gc", None)
    if sigint is None:
        sigint = executor._rrr_sigint_gc = SignalHandlerGuardCondition(context=ctx)
    gates = _gates(nodes)
    # which callback held the loop when (rrr_common.looptrace): nodes that ask for it
    # (loop_trace = None as an attribute) get the process's trace
    trace = LoopTrace()
    for n in nodes:
        if hasattr(n, "loop_trace"):
            n.loop_trace = trace
    sub_ids = _sub_ids(nodes, hot, trace)
    drain_id = trace.name_id(looptrace.EXECUTOR)
    record, clock = trace.record, time.monotonic
    # from here on only this loop serves them (after the last rclpy internal the plain
    # fallback of spin() could trip over: it must still see them)
    fast_group = NotExecutedGroup()
    for e in hot:  # (the executor would also take a ready one itself)
        e.callback_group = fast_group

    def timer_set():
        timers = _all_timers(nodes)
        for t in timers:
            t.callback_group = fast_group
        hot_ids = _hot_timer_ids(nodes)
        entries = [(t, t.handle.pointer, who)
                   for t, who in zip(timers, _timer_ids(nodes, timers, trace))]
        return (timers, [e for e in entries if id(e[0]) in hot_ids],
                [e for e in entries if id(e[0]) not in hot_ids])

    timers, hot_timers, bg_timers = timer_set()
    probe = ExecutorProbe(executor, nodes, hot)
    # samples between the process's own nodes: handed over in the loop (rrr_common.handoff)
    handoff = _handoff.Handoff(nodes, hot) if _handoff.enabled(nodes) else None
    queue, is_copy = (handoff.queue, handoff.is_copy) if handoff else ((), None)
    take = handoff.take if handoff else None
    if handoff:
        nodes[0].get_logger().info(f"in-process handoff: {handoff.describe()}")
    for n in nodes:  # nodes that ask for it (handoff = None as an attribute) get it
        if hasattr(n, "handoff"):
            n.handoff = handoff
    local_ids = dict(zip(map(id, hot), _sub_ids(nodes, hot, trace, " in process")))

    def deliver():  # the handed-off samples, in publication order (rrr_common.handoff)
        for _ in range(_handoff.DELIVER_MAX):  # then back to the loop (module doc there)
            item = take(clock())
            if item is None:  # empty, or waiting for DDS copies (back-pressure)
                return
            s, data = item
            t0 = clock()
            s.callback(data)
            record(local_ids[id(s)], t0, clock())

    try:
        ws = _rclpy.WaitSet(len(hot), 1, len(timers), 0, 0, 0, ctx.handle)
        sub_ptrs = [s.handle.pointer for s in hot]
        poll_ns = int(poll * 1e9)
        period = drain_period(nodes, poll)
        last_poll = last_drain = time.monotonic()
        deferred = None   # since when ready background work has waited for the gates
        while ctx.ok() and not _stop_requested(nodes):
            now = clock()
            gate = all(g() for g in gates) or (deferred is not None
                                               and now - deferred >= MAX_DEFER)
            ws.clear_entities()
            for s in hot:
                ws.add_subscription(s.handle)
            for t, _, _ in hot_timers:
                ws.add_timer(t.handle)
            if gate:  # closed: they are polled after each wake-up (the 1 kHz tick wakes it)
                for t, _, _ in bg_timers:
                    ws.add_timer(t.handle)
            ws.add_guard_condition(sigint.handle)
            wait_ns = poll_ns
            if queue:  # handed-off samples left for the next round: no waiting, unless
                # they wait for their DDS copies (then at most 1 ms, for STALL_MAX)
                wait_ns = 0 if handoff.held_since is None else min(poll_ns, 1_000_000)
            elif deferred is not None and not gate:
                wait_ns = max(0, min(poll_ns, int((deferred + MAX_DEFER - now) * 1e9)))
            ws.wait(wait_ns)
            if queue:
                deliver()
            subs_ready = ws.get_ready_entities("subscription")
            if subs_ready:
                for s, ptr, who in zip(hot, sub_ptrs, sub_ids):
                    if ptr in subs_ready:
                        t0 = clock()
                        taken = s.handle.take_message(s.msg_type, s.raw)
                        if is_copy:  # the DDS copies of handed-off samples: all at once
                            while taken is not None and is_copy(s, taken[0]):
                                taken = s.handle.take_message(s.msg_type, s.raw)
                        if taken is not None:
                            s.callback(taken[0])
                        record(who, t0, clock())
                        if queue:
                            deliver()
            timers_ready = ws.get_ready_entities("timer")
            if timers_ready:
                for t, ptr, who in hot_timers:
                    if ptr in timers_ready and t.handle.is_timer_ready():
                        t0 = clock()
                        t.handle.call_timer()
                        t.callback()
                        record(who, t0, clock())
                        if queue:
                            deliver()
            now = clock()
            if gate:  # in the wait set
                ready = [e for e in bg_timers if e[1] in timers_ready
                         and e[0].handle.is_timer_ready()] if timers_ready else []
            else:     # not in it: polled
                ready = [e for e in bg_timers if e[0].handle.is_timer_ready()]
            drain = now - last_drain >= period
            # background work, one job at a time: the gates are asked again before each (a
            # real-time plant's slack shrinks with every job run); work that has waited
            # MAX_DEFER runs all of it (whatever the gates say: none of it starves)
            forced = deferred is not None and now - deferred >= MAX_DEFER
            while ready or drain:
                if not (forced or all(g() for g in gates)):
                    if deferred is None:
                        deferred = now
                    break
                t0 = clock()
                if ready:
                    t, _, who = ready.pop(0)
                    t.handle.call_timer()
                    t.callback()
                    record(who, t0, clock())
                    if queue:
                        deliver()
                else:  # services, events, other subscriptions: if any is ready
                    drain = False
                    last_drain = t0
                    if ctx.ok() and not _stop_requested(nodes):
                        if probe.ready():
                            _drain(executor)
                        record(drain_id, t0, clock())
                        if queue:
                            deliver()
            if not (ready or drain):
                deferred = None
            if now - last_poll >= poll:  # new timers
                last_poll = now
                if len(_all_timers(nodes)) != len(timers):  # a timer created or destroyed
                    timers, hot_timers, bg_timers = timer_set()
                    ws = _rclpy.WaitSet(len(hot), 1, len(timers), 0, 0, 0, ctx.handle)
    finally:
        if handoff:
            handoff.restore()


class ExecutorProbe:
    """Is anything ready for the executor (what the fast path leaves to it: parameter
    services, clients, QoS events, the other subscriptions, guard conditions, tasks)?

    A drain with nothing to do is two waits of rclpy's executor, each rebuilding its wait
    set from every entity of every node: about 0.6 ms in the real-time loop process (three
    nodes, 48 QoS event handlers), where the probe's one wait(0) on a wait set it keeps
    costs about 0.35 ms (most of it is rmw_wait over the event handlers, which no Python
    can avoid); so the fast path drains only when there is work. A guard condition
    the probe's wait finds triggered is triggered again (a wait takes the trigger) so the
    executor sees it. Anything unexpected (rclpy internals, a handle being destroyed):
    ready, and the executor's own wait decides."""

    def __init__(self, executor, nodes, fast_entities):
        self.executor, self.nodes = executor, list(nodes)
        self.fast = {id(e) for e in fast_entities}   # served by the fast path itself
        self._ws, self._key = None, None

    def ready(self) -> bool:
        try:
            return self._ready()
        except Exception:  # noqa: BLE001 - see the class doc: let the executor look
            return True

    def _ready(self) -> bool:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        from rclpy.waitable import NumberOfEntities

        ex = self.executor
        if getattr(ex, "_tasks", None):
            return True
        nodes, fast = self.nodes, self.fast
        subs = [e for n in nodes for e in n.subscriptions if id(e) not in fast]
        clients = [e for n in nodes for e in n.clients]
        services = [e for n in nodes for e in n.services]
        guards = [e for n in nodes for e in n.guards] + [ex._guard]
        waitables = [e for n in nodes for e in n.waitables]
        count = NumberOfEntities(len(subs), len(guards), 0, len(clients), len(services))
        for w in waitables:
            count += w.get_num_entities()
        key = (count.num_subscriptions, count.num_guard_conditions, count.num_timers,
               count.num_clients, count.num_services, count.num_events)
        if key != self._key:
            self._ws = _rclpy.WaitSet(*key, nodes[0].context.handle)
            self._key = key
        ws = self._ws
        ws.clear_entities()
        for e in subs:
            ws.add_subscription(e.handle)
        for e in clients:
            ws.add_client(e.handle)
        for e in services:
            ws.add_service(e.handle)
        for e in guards:
            ws.add_guard_condition(e.handle)
        for w in waitables:
            w.add_to_wait_set(ws)
        ws.wait(0)
        fired = ws.get_ready_entities("guard_condition")
        for g in guards:
            if g.handle.pointer in fired:
                g.trigger()
        return bool(fired or ws.get_ready_entities("subscription")
                    or ws.get_ready_entities("client") or ws.get_ready_entities("service")
                    or any([w.is_ready(ws) for w in waitables]))


def _drain(executor, max_callbacks: int = 100) -> None:
    """Run every callback that is ready now (at most ``max_callbacks``), without waiting.

    With timeout 0 rclpy's executor yields the work of one wait and then raises
    TimeoutException even if more is ready, so wait again until a wait finds nothing."""
    done = 0
    while done < max_callbacks:
        found = False
        while done < max_callbacks:
            try:
                handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=0)
            except TimeoutException:
                break
            except (ShutdownException, ConditionReachedException):
                return
            handler()
            if handler.exception() is not None:
                raise handler.exception()
            found = True
            done += 1
        if not found:
            return


def spin(node, executor=None) -> None:
    """Spin ``node`` (or a list of nodes sharing one context: rrr_common.container) until
    shutdown or one of them sets ``exit_code`` (fast path if they have
    ``hot_subscriptions``, see the module doc)."""
    nodes = list(node) if isinstance(node, (list, tuple)) else [node]
    if executor is None:
        executor = SingleThreadedExecutor(context=nodes[0].context)
        for n in nodes:
            executor.add_node(n)
    hot = [s for n in nodes for s in (getattr(n, "hot_subscriptions", ()) or ())]
    if hot and os.environ.get("RRR_PLAIN_EXECUTOR", "") not in ("1", "true"):
        try:
            _spin_fast(nodes, executor, hot)
            return
        except (ImportError, AttributeError) as ex:  # rclpy internals changed: plain path
            nodes[0].get_logger().warning(f"fast path unavailable ({ex}); using the executor")
    _spin_plain(nodes, executor)


def _prog_name(args) -> str:
    argv = args if args is not None else sys.argv
    return os.path.basename(argv[0]) if argv else "node"


def _profiler():
    """``RRR_PROFILE=<dir>``: profile the spin loop with cProfile (docs/development.md)."""
    if not os.environ.get("RRR_PROFILE"):
        return None
    import cProfile
    return cProfile.Profile()


def _dump_profile(prof, prog: str) -> None:
    from pathlib import Path
    d = Path(os.environ["RRR_PROFILE"])
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{prog}-{os.getpid()}.prof"
    prof.dump_stats(str(path))
    print(f"{prog}: profile written to {path}", file=sys.stderr)


def run(node_factory: Callable[[], object], args: list[str] | None = None,
        name: str | None = None) -> int:
    """Run one node to completion; returns the process exit code (see module doc)."""
    name = name or _prog_name(args)
    return run_nodes([(name, node_factory)], args, prog=name)


def run_nodes(factories: list[tuple[str, Callable[[], object]]],
              args: list[str] | None = None, prog: str | None = None) -> int:
    """Run several nodes in one process and one loop (rrr_common.container), or one
    (:func:`run`); returns the process exit code. The nodes are built in order (a
    ValueError names the node, exit 2), spun together until shutdown or until one of
    them sets ``exit_code``, then each gets ``on_exit()`` and is destroyed (in reverse
    order)."""
    prog = prog or _prog_name(args)
    try:
        rclpy.init(args=args)
    except Exception as ex:  # e.g. malformed --ros-args, unreadable params file
        print(f"{prog}: cannot start ROS: {ex}", file=sys.stderr)
        return EXIT_CONFIG
    nodes: list[tuple[str, object]] = []
    code = EXIT_OK
    try:
        # before the nodes: a signal that interrupts the executor's constructor leaves a
        # half-built executor whose __del__ prints a traceback (rclpy); a node logs
        # "ready" at the end of its constructor, which is when supervisors send signals
        executor = SingleThreadedExecutor()
        for name, factory in factories:
            try:
                nodes.append((name, factory()))
            except ValueError as ex:
                print(f"{name}: {ex}", file=sys.stderr)
                return EXIT_CONFIG
        for _, node in nodes:
            executor.add_node(node)
        objs = [n for _, n in nodes]
        # everything built so far lives as long as the process: keep it out of the
        # collector's scans (shorter GC pauses on the per-sample path)
        gc.collect()
        gc.freeze()
        prof = _profiler()
        try:
            if prof is None:
                spin(objs, executor)
            else:
                try:
                    prof.runcall(spin, objs, executor)
                finally:
                    _dump_profile(prof, prog)
            code = next((n.exit_code for n in objs
                         if getattr(n, "exit_code", None) is not None), None) or EXIT_OK
        except (KeyboardInterrupt, ExternalShutdownException):
            code = EXIT_OK
        except Exception:
            if not objs[0].context.ok():  # SIGINT/SIGTERM raced with a wait: a clean stop
                code = EXIT_OK
            else:  # a bug in a callback: say where, exit 1
                print(f"{prog}: unexpected error:\n{traceback.format_exc()}", file=sys.stderr)
                code = EXIT_ERROR
        return code
    except KeyboardInterrupt:  # Ctrl-C while building the nodes
        return EXIT_OK
    finally:
        for name, node in reversed(nodes):
            try:
                on_exit = getattr(node, "on_exit", None)
                if on_exit is not None:
                    on_exit()
                node.destroy_node()
            except KeyboardInterrupt:
                pass
            except Exception:
                print(f"{name}: error while shutting down:\n{traceback.format_exc()}",
                      file=sys.stderr)
        rclpy.try_shutdown()
