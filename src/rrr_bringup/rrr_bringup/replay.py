"""``rrr-replay BAG``: republish a trial bag onto its topics, with /clock, for Foxglove,
PlotJuggler or an analysis node running with ``use_sim_time`` — no ROS install needed
(``ros2 bag play`` needs one).

    rrr-replay BAG [--rate R | --fast] [--topics T ...] [--exclude T ...]
               [--start S] [--end S] [--loop] [--namespace NS] [--no-clock]
               [--wait] [--wait-timeout 30] [--ack-timeout 10] [--quiet]

The plan (order, selection, window, pacing, fast-mode flow control) is the ROS-free
:mod:`rrr_bringup.replay_plan`; this module is the ROS plumbing: one publisher per
recorded topic with the QoS its publisher offered in the recording (from the bag's
metadata; else ``rrr_common.topics``), the recorded CDR bytes published as they are
(``Publisher.publish(bytes)``: nothing is deserialised, the replay is bit-exact), and a
/clock publisher (rosgraph_msgs/Clock, ``rrr_common.qos.CLOCK``).

- ``--rate R``: R times real time of the bag (default 1.0); never drops a message.
- ``--fast``: as fast as possible, without losing a message in transport: waits until
  every replayed topic and /clock has a subscriber (``--wait-timeout``), RELIABLE
  writers, and each writer waits for every matched reader's acknowledgement before its
  history could overwrite an unacknowledged message, and at the end. Exit 0 then means
  every reader matched at the start acknowledged every message. What it cannot promise:
  a reader keeps what its application has not taken yet only up to its own history
  depth (KEEP_LAST): a consumer that falls further behind loses the oldest (subscribe
  with a depth >= the messages per topic, as rrr's recorders do with 10000, or use
  ``--rate``); a BEST_EFFORT reader (rclpy's own /clock subscription) gets what DDS
  delivers; a reader that joins later misses what went before.
- Exit codes: 0 done; 1 no subscriber in time, or a reader did not acknowledge within
  ``--ack-timeout`` (fast mode); 2 a bad bag or option (named: the path, the topic, the
  window, with what the bag has); 128 + the signal after SIGINT / SIGTERM (the replay
  stops between two messages, closes its node and prints where it stopped).

docs/trials.md "Replaying a trial" has examples.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import time

from rrr_bringup.replay_plan import (AckWindow, Pacer, QosSpec, ReplayError, build_plan,
                                     open_bag, progress_line, replay_qos, select_topics)

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
PROGRESS_PERIOD_TTY, PROGRESS_PERIOD_LOG = 0.5, 2.0  # [s wall]
ACK_SLICE = 0.1  # [s] a wait for acknowledgements is sliced so a signal is served at once
NODE_NAME = "rrr_replay"


class ReplayFailed(RuntimeError):
    """The replay ran but could not keep its promise (no subscriber, no acknowledgement)."""


class Stopped(Exception):
    """SIGINT / SIGTERM arrived (the replay stops between two messages)."""


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="rrr-replay",
        description="Republish a trial bag onto its recorded topics with /clock from the "
                    "recorded sample times (for use_sim_time consumers).")
    ap.add_argument("bag", help="trial bag folder (metadata.yaml + .mcap) or a trial folder "
                                "with bag/")
    speed = ap.add_mutually_exclusive_group()
    speed.add_argument("--rate", type=float, default=None,
                       help="multiple of real time (default 1.0)")
    speed.add_argument("--fast", action="store_true",
                       help="as fast as possible, waiting for subscribers and their "
                            "acknowledgements (nothing lost in transport)")
    ap.add_argument("--topics", nargs="+", metavar="TOPIC",
                    help="replay only these (base names like /e, or recorded names)")
    ap.add_argument("--exclude", nargs="+", metavar="TOPIC", help="do not replay these")
    ap.add_argument("--start", type=float, metavar="S",
                    help="first bag time [s] (sim time t = k·Ts: 3.5 = sample 3500)")
    ap.add_argument("--end", type=float, metavar="S", help="last bag time [s] (inclusive)")
    ap.add_argument("--loop", action="store_true",
                    help="start again at the end (/clock jumps back) until stopped")
    ap.add_argument("--namespace", metavar="NS", default=None,
                    help="replay under NS instead of the recorded namespace ('/' = root)")
    ap.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    ap.add_argument("--wait", action="store_true",
                    help="with --rate: wait for a subscriber on every topic first (--fast "
                         "always does)")
    ap.add_argument("--wait-timeout", type=float, default=30.0, metavar="S",
                    help="how long to wait for the subscribers [s] (default 30)")
    ap.add_argument("--ack-timeout", type=float, default=10.0, metavar="S",
                    help="--fast: how long a reader may take to acknowledge [s] (default 10)")
    ap.add_argument("--quiet", action="store_true", help="no progress line")
    return ap.parse_args(argv)


def output_names(bag, names, namespace: str | None) -> list[str]:
    """The topic each recorded one is published on: its recorded name, or NS + its base
    name with ``--namespace NS``."""
    if namespace is None:
        return list(names)
    ns = namespace.rstrip("/")
    if ns and not ns.startswith("/"):
        raise ReplayError(f"--namespace {namespace!r}: expected an absolute namespace "
                          "('/name', or '/' for the root)")
    return [ns + bag.topics[n].base for n in names]


def message_class(msgtype: str, topic: str):
    """The rclpy message class of ``pkg/msg/Name``; ReplayError naming the topic."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as ex:
        raise ReplayError(f"{topic}: message type {msgtype} is not available here ({ex}); "
                          f"leave the topic out with --exclude {topic}") from None


def recorded_qos(topic) -> QosSpec:
    """The QoS the recorded publisher offered; else the topic's profile in
    ``rrr_common.topics``; else ``rrr_common.qos.STREAM``."""
    if topic.qos is not None:
        return topic.qos
    from rrr_common import qos as Q
    from rrr_common import topics as T

    t = T.BY_NAME.get(topic.base)
    p = t.qos if t is not None else Q.STREAM
    return QosSpec.from_names(p.history, p.depth, p.reliability, p.durability)


def rclpy_qos(spec: QosSpec):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if spec.keep_all else HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local
                    else DurabilityPolicy.VOLATILE))


class _Signals:
    """SIGINT / SIGTERM set ``event`` (and remember which); restored by :meth:`restore`."""

    def __init__(self):
        self.event = threading.Event()
        self.signum: int | None = None
        self.saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
        for s in self.saved:
            signal.signal(s, self._on)

    def _on(self, signum, _frame) -> None:
        if self.signum is None:
            self.signum = signum
        self.event.set()

    def check(self) -> None:
        if self.event.is_set():
            raise Stopped

    def restore(self) -> None:
        for s, h in self.saved.items():
            signal.signal(s, h)


class Replayer:
    """The replay node: publishers of one plan, and the loop that publishes it."""

    def __init__(self, node, bag, plan, out_names, fast: bool, rate: float, clock: bool,
                 stop: _Signals, ack_timeout: float = 10.0, progress: bool = True):
        from rosgraph_msgs.msg import Clock

        from rrr_common import qos as Q

        self.node, self.plan, self.fast, self.stop = node, plan, fast, stop
        self.rate = rate
        self.ack_timeout = float(ack_timeout)
        self.progress = progress
        self.out_names = out_names
        self.pubs, depths = [], []
        for name, out in zip(plan.names, out_names):
            t = bag.topics[name]
            spec = replay_qos(recorded_qos(t), fast)
            self.pubs.append(node.create_publisher(message_class(t.msgtype, name), out,
                                                   rclpy_qos(spec)))
            depths.append(spec.depth)
        self.clock_pub = None
        if clock:
            spec = replay_qos(QosSpec.from_names(Q.CLOCK.history, Q.CLOCK.depth,
                                                 Q.CLOCK.reliability, Q.CLOCK.durability), fast)
            self.clock_pub = node.create_publisher(Clock, "/clock", rclpy_qos(spec))
            self.clock_msg = Clock()
            depths.append(spec.depth)
        self.window = AckWindow(depths)
        self.published = 0
        self.ticks = 0
        self.t_last: int | None = None
        self.tty = sys.stderr.isatty()

    # --- waits --------------------------------------------------------------------------
    def _all(self):
        pubs = list(zip(self.out_names, self.pubs))
        if self.clock_pub is not None:
            pubs.append(("/clock", self.clock_pub))
        return pubs

    def wait_for_subscribers(self, timeout: float) -> None:
        """Until every publisher has a matched subscription; ReplayFailed naming the
        topics without one after ``timeout`` s."""
        end = time.monotonic() + float(timeout)
        while True:
            pending = [n for n, p in self._all() if p.get_subscription_count() == 0]
            if not pending:
                return
            if time.monotonic() >= end:
                raise ReplayFailed(
                    f"no subscriber on {', '.join(pending)} within {timeout:g} s "
                    "(--wait-timeout); replay only the topics your consumer reads (--topics), "
                    "and --no-clock if it does not read /clock")
            if self.stop.event.wait(0.02):
                raise Stopped

    def _wait_acked(self, name: str, pub) -> None:
        from rclpy.duration import Duration

        end = time.monotonic() + self.ack_timeout
        while not pub.wait_for_all_acked(Duration(seconds=ACK_SLICE)):
            self.stop.check()
            if time.monotonic() >= end:
                raise ReplayFailed(
                    f"{name}: its {pub.get_subscription_count()} reader(s) did not acknowledge "
                    f"the messages within {self.ack_timeout:g} s (--ack-timeout): a reader "
                    "stalled or left; messages may be lost")

    def wait_all_acked(self) -> None:
        for name, pub in self._all():
            self._wait_acked(name, pub)

    # --- the loop -------------------------------------------------------------------------
    def play(self) -> None:
        """Publish the plan once (Stopped at a signal, ReplayFailed in fast mode)."""
        plan, pubs, fast, window = self.plan, self.pubs, self.fast, self.window
        t_ns, topic, data, clock = plan.t_ns.tolist(), plan.topic.tolist(), plan.data, \
            plan.clock.tolist()
        names = self.out_names
        ci = len(pubs)
        w0 = time.monotonic()
        pacer = None if fast else Pacer(self.rate, plan.t0, w0)
        t_print = w0
        period = PROGRESS_PERIOD_TTY if self.tty else PROGRESS_PERIOD_LOG
        ev = self.stop.event
        for i in range(len(plan)):
            if ev.is_set():
                raise Stopped
            t = t_ns[i]
            if pacer is not None:
                while True:
                    dt = pacer.due(t) - time.monotonic()
                    if dt <= 0:
                        break
                    if ev.wait(min(dt, 0.1)):
                        raise Stopped
            if clock[i] and self.clock_pub is not None:
                if fast and window.needs_wait(ci):
                    self._wait_acked("/clock", self.clock_pub)
                    window.acked(ci)
                self.clock_msg.clock.sec, self.clock_msg.clock.nanosec = divmod(t, 1_000_000_000)
                self.clock_pub.publish(self.clock_msg)
                window.sent(ci)
                self.ticks += 1
            j = topic[i]
            if fast and window.needs_wait(j):
                self._wait_acked(names[j], pubs[j])
                window.acked(j)
            pubs[j].publish(data[i])
            window.sent(j)
            self.published += 1
            self.t_last = t
            if self.progress:
                now = time.monotonic()
                if now - t_print >= period:
                    t_print = now
                    self._say(self._line(i + 1, w0, now))
        if self.progress:
            self._say(self._line(len(plan), w0, time.monotonic()), final=True)

    def _line(self, done: int, w0: float, now: float) -> str:
        plan = self.plan
        t = self.t_last if self.t_last is not None else plan.t0
        speed = (t - plan.t0) / 1e9 / (now - w0) if now > w0 else None
        return progress_line(t, done, len(plan), plan.t0, plan.t1, speed)

    def _say(self, line: str, final: bool = False) -> None:
        if self.tty:
            sys.stderr.write("\r" + line + ("\n" if final else ""))
        else:
            sys.stderr.write(line + "\n")
        sys.stderr.flush()


def main(argv=None) -> int:
    from rrr_bringup.graph import ensure_env

    ensure_env()  # before rclpy loads: DDS on localhost, the project's domain and profile
    from rclpy.utilities import remove_ros_args

    full = sys.argv if argv is None else ["rrr-replay", *argv]
    args = parse_args(remove_ros_args(full)[1:])
    try:
        bag = open_bag(args.bag)
        names = select_topics(bag, args.topics, args.exclude)
        out_names = output_names(bag, names, args.namespace)
        rate = 1.0 if args.rate is None else args.rate
        Pacer(rate, 0, 0.0)  # checks the rate
        for what, v in (("--wait-timeout", args.wait_timeout), ("--ack-timeout", args.ack_timeout)):
            if not v > 0:
                raise ReplayError(f"{what} {v!r}: expected seconds > 0")
        plan = build_plan(bag, names, args.start, args.end)
    except ReplayError as ex:
        print(f"rrr-replay: {ex}", file=sys.stderr)
        return EXIT_USAGE

    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    stop = _Signals()
    rclpy.init(args=full, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    w_start = time.monotonic()
    rep = None
    code = EXIT_OK
    try:
        node = Node(NODE_NAME, start_parameter_services=False, enable_rosout=False)
        rep = Replayer(node, bag, plan, out_names, fast=args.fast, rate=rate,
                       clock=not args.no_clock, stop=stop, ack_timeout=args.ack_timeout,
                       progress=not args.quiet)
        n_topics = len(names)
        print(f"[replay] {bag.path}: {len(plan)} messages on {n_topics} topic"
              f"{'s' if n_topics != 1 else ''}, bag time {plan.t0 / 1e9:.3f} … "
              f"{plan.t1 / 1e9:.3f} s, "
              f"{'as fast as possible' if args.fast else f'{rate:g}x real time'}"
              f"{', looping' if args.loop else ''}", file=sys.stderr, flush=True)
        if args.fast or args.wait:
            rep.wait_for_subscribers(args.wait_timeout)
        w_start = time.monotonic()
        while True:
            rep.play()
            if args.fast:
                rep.wait_all_acked()
            if not args.loop:
                break
        if not args.fast:
            from rrr_common.node import wait_acked

            wait_acked([p for _, p in rep._all()], timeout=1.0)
        wall = time.monotonic() - w_start
        span = (plan.t1 - plan.t0) / 1e9
        print(f"[replay] done: {rep.published} messages, {rep.ticks} /clock ticks, "
              f"{span:.3f} s of bag time in {wall:.3f} s"
              f"{f' ({span / wall:.2f}x real time)' if wall > 0 else ''}",
              file=sys.stderr, flush=True)
    except ReplayError as ex:
        print(f"rrr-replay: {ex}", file=sys.stderr)
        code = EXIT_USAGE
    except ReplayFailed as ex:
        print(f"rrr-replay: {ex}", file=sys.stderr)
        code = EXIT_FAILED
    except Stopped:
        sig = stop.signum or signal.SIGINT
        where = ""
        if rep is not None and rep.t_last is not None:
            where = (f" at bag time {rep.t_last / 1e9:.3f} s (k {rep.t_last // 1_000_000}), "
                     f"{rep.published} of {len(plan)} messages published")
        elif rep is not None:
            where = " before the first message"
        if rep is not None and rep.tty and not args.quiet:
            sys.stderr.write("\n")
        print(f"[replay] stopped by {signal.Signals(sig).name}{where}", file=sys.stderr,
              flush=True)
        code = 128 + int(sig)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
