"""The node graph as processes: :class:`Graph` starts the processes of a
:class:`~rrr_bringup.graph_config.GraphConfig` in order, with the project's DDS
environment, reads and logs their output (:class:`NodeProcess`), watches them and stops
them (SIGINT, grace, SIGKILL).

Python API (the trial runner, the demo, the tests and the benchmarks use it)::

    with Graph(mode="lockstep", seed=3, overrides=["trajectory_node.type=circle"]) as g:
        g.start()            # raises GraphError naming a node that dies at start-up
        ...                  # g.alive(), g.dead_nodes(), g.proc("controller_node")
    # stop() on exit: SIGINT, wait, SIGKILL
"""
from __future__ import annotations

import collections
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from rrr_bringup.graph_config import EXIT_CONFIG, GraphError, NodeSpec, load_config
from rrr_common.paths import config_path


DEFAULT_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": "57",
               "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}


DDS_PROFILE = config_path("rrr_bringup", "fastdds.xml", must_exist=False)
"""Fast DDS profile for every process of the graph: faster heartbeats (a lagging recorder's
lost samples are repaired in time) and discovery announcements, and UDPv4 on 127.0.0.1 as
its own transport. Under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (:data:`DEFAULT_ENV`)
rmw_fastrtps adds shared memory, which then carries the samples between processes
(docs/interfaces.md, "Transport"; the file says why and what that means)."""


TAIL_LINES = 40


def ensure_env(env: dict | None = None) -> dict:
    """``env`` (default os.environ, modified in place) with the project DDS defaults set
    where unset: localhost discovery, domain 57, Fast DDS, and the graph's Fast DDS
    profile (:data:`DDS_PROFILE`; not if a profile file is set already, or with
    RRR_DDS_PROFILE=0)."""
    env = os.environ if env is None else env
    for k, v in DEFAULT_ENV.items():
        if not env.get(k):
            env[k] = v
    if (env.get("RMW_IMPLEMENTATION") == "rmw_fastrtps_cpp" and DDS_PROFILE.exists()
            and env.get("RRR_DDS_PROFILE", "1") not in ("0", "false")
            and not env.get("FASTRTPS_DEFAULT_PROFILES_FILE")
            and not env.get("FASTDDS_DEFAULT_PROFILES_FILE")):
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(DDS_PROFILE)
    return env


# A real-time process's environment (a process with rt_priority, in real-time mode), where
# the environment does not say otherwise (docs/interfaces.md, "Real-time mode"):
REALTIME_ENV = {
    # its writers publish from Fast DDS's own (inherited SCHED_FIFO) thread: a synchronous
    # publish pushes the sample into every reading process's shared-memory port in the
    # loop's thread, under that port's lock, which a normal-priority process may hold
    # while preempted (measured: 36-72 /tau publishes a trial blocked 0.3-3 ms)
    "RMW_FASTRTPS_PUBLICATION_MODE": "ASYNCHRONOUS",
    # a BLAS worker thread spin-waiting at SCHED_FIFO would hold a core
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
}


def realtime_env(env: dict) -> dict:
    """``env`` with :data:`REALTIME_ENV` where it has no value of its own."""
    return {**env, **{k: v for k, v in REALTIME_ENV.items() if not env.get(k)}}


_libc = None


def _die_with_parent() -> None:  # runs in the child between fork and exec
    if _libc is not None:
        _libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG: no orphans if we are killed


def _default_stop_signals() -> None:  # in the child between fork and exec
    """SIGINT and SIGTERM at their defaults in a graph process: Graph.stop ends it with
    SIGINT, and a runner started with SIGINT ignored (a background job of a script without
    job control, nohup) would pass the ignored disposition on through exec. rclpy nodes
    install a handler of their own at rclpy.init and stop anyway (measured: 0.17 s); a graph
    process that is not an rclpy node relies on this."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


_FIFO_OK: dict[int, bool] = {}


def _can_fifo(priority: int) -> bool:
    """Whether a child of this process may run with SCHED_FIFO at ``priority`` (tried once
    in a short-lived child)."""
    if not hasattr(os, "sched_setscheduler"):
        return False
    if priority not in _FIFO_OK:
        code = ("import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
                f"os.sched_param({int(priority)}))")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=30)
        _FIFO_OK[priority] = r.returncode == 0
    return _FIFO_OK[priority]


class NodeProcess:
    """A running node: its Popen, a reader thread and the last lines of its output."""

    def __init__(self, spec: NodeSpec, args: list[str], env: dict, log_path: Path | None,
                 echo, cwd: Path):
        global _libc
        if _libc is None and sys.platform.startswith("linux"):
            try:
                _libc = ctypes.CDLL("libc.so.6", use_errno=True)
            except OSError:
                pass
        self.spec, self.name, self.args = spec, spec.name, args
        self.tail: collections.deque[str] = collections.deque(maxlen=TAIL_LINES)
        self.echo = echo
        self.quiet = False  # set by Graph.stop(): shutdown chatter goes to the log only
        self.log_path = log_path
        self._log = open(log_path, "w", buffering=1) if log_path else None
        self.t_start = time.monotonic()
        self.t_exit: float | None = None
        rt = spec.rt_priority
        self.rt_note = ""
        if rt and not _can_fifo(rt):
            self.rt_note = (f"rt_priority {rt}: SCHED_FIFO not permitted here (needs root or "
                            "CAP_SYS_NICE / an rtprio limit); running with normal priority")
            rt = 0

        if spec.rt_priority:
            env = realtime_env(env)

        def preexec():
            _default_stop_signals()
            if _libc is not None:
                _die_with_parent()
            if rt:  # before exec: every thread the node creates (DDS too) inherits it
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt))
        self.proc = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            env=env, cwd=cwd, start_new_session=True,  # our Ctrl-C handling stops it
            preexec_fn=preexec)
        self.pid = self.proc.pid
        if spec.nice:
            try:
                os.setpriority(os.PRIO_PROCESS, self.pid, os.getpriority(os.PRIO_PROCESS, 0)
                               + spec.nice)
            except OSError:
                pass
        self._reader = threading.Thread(target=self._read, name=f"log-{self.name}",
                                        daemon=True)
        self._reader.start()

    def _read(self) -> None:
        prefix = f"[{self.name}] "
        for raw in iter(self.proc.stdout.readline, b""):
            line = raw.decode(errors="replace").rstrip("\n")
            self.tail.append(line)
            if self._log is not None:
                self._log.write(line + "\n")
            if self.echo is not None and not self.quiet and self.echo(line):
                sys.stdout.write(prefix + line + "\n")
                sys.stdout.flush()
        self.proc.stdout.close()

    @property
    def returncode(self) -> int | None:
        rc = self.proc.poll()
        if rc is not None and self.t_exit is None:
            self.t_exit = time.monotonic()
        return rc

    def signal(self, sig: int) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    def join_reader(self, timeout: float = 2.0) -> None:
        self._reader.join(timeout)
        if self._log is not None and not self._reader.is_alive():
            self._log.close()
            self._log = None

    def last_lines(self, n: int = 10) -> list[str]:
        return list(self.tail)[-n:]


def echo_policy(level: str):
    """A line filter: "all" echoes every line, "warn" warnings, errors and anything that
    is not an INFO/DEBUG log line (tracebacks, one-line failures), "none" nothing."""
    if level == "all":
        return lambda line: True
    if level == "none":
        return None
    return lambda line: not (line.startswith("[INFO]") or line.startswith("[DEBUG]"))


@dataclass
class DeadNode:
    name: str           # the process (a node's own name, or its group's)
    returncode: int
    lines: list[str]
    label: str = ""     # "group (node, node, ...)" for a composed process

    def describe(self, n: int = 10) -> str:
        what = {-signal.SIGKILL: "was killed (SIGKILL)", -signal.SIGTERM: "was terminated",
                -signal.SIGSEGV: "crashed (SIGSEGV)"}.get(self.returncode,
                                                          f"exited with code {self.returncode}")
        body = "\n".join("    " + ln for ln in self.lines[-n:]) or "    (no output)"
        return f"{self.label or self.name} {what}; last log lines:\n{body}"


class Graph:
    """The node graph as processes (module doc). A context manager: stop() on exit."""

    def __init__(self, config=None, *, mode: str | None = None, seed: int | None = None,
                 overrides=None, namespace: str | None = None, log_dir: str | Path | None = None,
                 echo: str = "all", env: dict | None = None, only: list[str] | None = None,
                 compose: bool | None = None):
        try:
            self.cfg = load_config(config, mode, seed, overrides, namespace, only, compose)
        except GraphError as ex:  # a bad configuration, like a bad parameter: exit code 2
            if ex.returncode is None:
                ex.returncode = EXIT_CONFIG
            raise
        self.specs = self.cfg.process_specs()
        self.process_of = {n.name: p.name for p in self.specs for n in p.nodes}
        self.env = ensure_env(dict(os.environ) if env is None else dict(env))
        ensure_env()  # this process's own rclpy (the trial runner) on the same domain
        self.env["PYTHONUNBUFFERED"] = "1"
        self.env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
        self.log_dir = Path(log_dir) if log_dir else None
        self.echo = echo_policy(echo)
        self.bin_dir = Path(sys.executable).parent
        self.procs: dict[str, NodeProcess] = {}
        self._stopping = False
        self._dead_before_stop: dict[str, DeadNode] = {}
        self.echo_on_stop = echo == "all"  # the CLI without --quiet shows the shutdown too

    # --- properties ----------------------------------------------------------------------
    @property
    def mode(self) -> str:
        return self.cfg.mode

    @property
    def seed(self) -> int:
        return self.cfg.seed

    @property
    def namespace(self) -> str:
        return self.cfg.namespace

    @property
    def names(self) -> list[str]:
        return [n.name for n in self.cfg.nodes]

    @property
    def processes(self) -> dict[str, list[str]]:
        """Process name -> the nodes it runs (a node alone: its own name)."""
        return {p.name: [n.name for n in p.nodes] for p in self.specs}

    def set_param(self, node: str, name: str, value) -> None:
        """Set a parameter of ``node`` for its start (before :meth:`start`)."""
        if self.procs:
            raise GraphError(f"set_param({node}.{name}) after the graph started")
        spec = next((n for n in self.cfg.nodes if n.name == node), None)
        if spec is None:
            raise GraphError(f"set_param: no node {node!r} in the graph")
        spec.params[name] = value

    def describe_processes(self) -> str:
        return ", ".join(p.describe() for p in self.specs)

    def proc(self, name: str) -> NodeProcess:
        """The process running node (or process) ``name``."""
        return self.procs[self.process_of.get(name, name)]

    def command(self, name: str) -> list[str]:
        """The command line of the process running node (or process) ``name``."""
        pname = self.process_of.get(name, name)
        spec = next(p for p in self.specs if p.name == pname)
        return spec.command(self.bin_dir, self.namespace)

    # --- start ---------------------------------------------------------------------------
    def start(self, wait: bool = True, timeout: float | None = None) -> "Graph":
        """Start every node in order; ``wait``: until all are on the ROS graph and none
        died (GraphError naming the node, with its last log lines, otherwise). A node with
        ``wait: true`` in the config starts only once the nodes before it are up (so the
        homing node, which starts the lock-step clock, finds everyone listening)."""
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        timeout = timeout if timeout is not None else self.cfg.startup_timeout
        for spec in self.specs:
            if spec.name in self.procs:
                continue
            if spec.wait and self.procs:
                try:
                    self.wait_ready(timeout, settle=0.0, names=[
                        n for pn in self.procs for n in self.processes[pn]])
                except BaseException:
                    self.stop()
                    raise
            args = spec.command(self.bin_dir, self.namespace)
            if not Path(args[0]).exists():
                self.stop()
                raise GraphError(f"{spec.describe()}: console script {spec.exe} not found in "
                                 f"{self.bin_dir} (run ./scripts/bootstrap)", node=spec.name)
            log = self.log_dir / f"{spec.name}.log" if self.log_dir else None
            proc = self.procs[spec.name] = NodeProcess(spec, args, self.env, log, self.echo,
                                                       Path.cwd())
            if proc.rt_note:
                sys.stderr.write(f"[bringup] {spec.describe()}: {proc.rt_note}\n")
        if wait:
            try:
                self.wait_ready(timeout)
            except BaseException:
                self.stop()
                raise
        return self

    def _raise_if_dead(self, during: str) -> None:
        dead = self.dead_nodes()
        if dead:
            d = dead[0]
            for p in self.procs.values():
                p.join_reader(0.5) if p.returncode is not None else None
            d = DeadNode(d.name, d.returncode, self.procs[d.name].last_lines(TAIL_LINES),
                         d.label)
            raise GraphError(f"{during}: {d.describe()}", node=self._culprit(d),
                             returncode=d.returncode)

    def _culprit(self, d: DeadNode) -> str:
        """The node a dead process names: itself, or the member of a composed process whose
        name starts one of its last lines (``<node>: <message>`` from rrr-container)."""
        members = self.processes.get(d.name, [d.name])
        for line in reversed(d.lines):
            for m in members:
                if line.startswith(m + ":"):
                    return m
        return d.name

    def wait_ready(self, timeout: float = 60.0, names: list[str] | None = None,
                   settle: float | None = None) -> None:
        """Wait until every node (or ``names``) is on the ROS graph (its name in its
        namespace), then ``startup_settle`` (or ``settle``) seconds more; GraphError if
        one dies or the time runs out."""
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node

        ctx = Context()
        rclpy.init(context=ctx)
        node = Node("_rrr_bringup_probe", context=ctx, start_parameter_services=False,
                    enable_rosout=False)
        want = {(n, self.namespace or "/") for n in (names or self.names)}
        try:
            end = time.monotonic() + timeout
            while True:
                self._raise_if_dead("start-up")
                have = set(node.get_node_names_and_namespaces())
                missing = sorted(n for n, ns in want if (n, ns) not in have)
                if not missing:
                    break
                if time.monotonic() > end:
                    tails = "\n".join(
                        f"  {m}: " + (" | ".join(self.proc(m).last_lines(3)) or "(no output)")
                        for m in missing)
                    raise GraphError(f"start-up: node(s) {', '.join(missing)} not on the ROS "
                                     f"graph after {timeout:g} s:\n{tails}", node=missing[0])
                time.sleep(0.1)
            settle_end = time.monotonic() + (self.cfg.startup_settle if settle is None
                                             else settle)
            while time.monotonic() < settle_end:
                self._raise_if_dead("start-up")
                time.sleep(0.05)
        finally:
            node.destroy_node()
            ctx.try_shutdown()

    # --- monitor -------------------------------------------------------------------------
    def alive(self) -> bool:
        """True if every started node is still running."""
        return bool(self.procs) and all(p.returncode is None for p in self.procs.values())

    def dead_nodes(self) -> list[DeadNode]:
        """Nodes that exited on their own (not by stop()), first to die first."""
        if not self._stopping:
            for name, p in self.procs.items():
                rc = p.returncode
                if rc is not None and name not in self._dead_before_stop:
                    self._dead_before_stop[name] = DeadNode(name, rc, p.last_lines(TAIL_LINES),
                                                            p.spec.describe())
        for name, d in self._dead_before_stop.items():  # refresh their tails
            d.lines = self.procs[name].last_lines(TAIL_LINES)
        return sorted(self._dead_before_stop.values(),
                      key=lambda d: self.procs[d.name].t_exit or 0.0)

    def describe_dead(self) -> str:
        return "\n".join(d.describe() for d in self.dead_nodes())

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the process of node ``name`` (fault injection in tests; a
        composed process takes all its nodes with it)."""
        self.proc(name).signal(sig)

    # --- stop ----------------------------------------------------------------------------
    def stop(self, grace: float | None = None) -> dict[str, int | None]:
        """SIGINT to every node, wait up to ``grace`` s (config stop_grace), SIGKILL the
        rest; returns the exit codes."""
        self.dead_nodes()  # remember who died on their own
        self._stopping = True
        grace = self.cfg.stop_grace if grace is None else grace
        for p in self.procs.values():
            p.quiet = self.echo_on_stop is False
            p.signal(signal.SIGINT)
        end = time.monotonic() + grace
        for p in self.procs.values():
            try:
                p.proc.wait(timeout=max(0.0, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for p in self.procs.values():
            if p.proc.poll() is None:
                sys.stderr.write(f"[bringup] {p.name} did not stop within {grace:g} s; "
                                 "SIGKILL\n")
                p.signal(signal.SIGKILL)
                try:
                    p.proc.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    pass
        for p in self.procs.values():
            p.join_reader()
        return {n: p.proc.returncode for n, p in self.procs.items()}

    def __enter__(self) -> "Graph":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
