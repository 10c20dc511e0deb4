"""Bring up the RRR node graph as processes (there is no `ros2 launch` in the wheels).

    rrr-bringup [--config FILE] [--mode lockstep|realtime] [--seed N]
                [--set node.param=value ...] [--namespace /ns] [--log-dir DIR] [--quiet]

Starts every node of the bringup config (default: rrr_bringup's config/bringup.yaml,
found by :mod:`rrr_common.paths` from any working directory) in order (plant first) as
``.venv/bin/<exe> --ros-args [-r __ns:=NS] --params-file <file> [-p name:=value ...]``,
with the project's DDS environment (scripts/env.sh: ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST, ROS_DOMAIN_ID, RMW_IMPLEMENTATION; set here when unset). Each node's output
(stdout and stderr, merged) is read by a thread, prefixed ``[name]`` and echoed, and
written to ``<log dir>/<name>.log``. Ctrl-C / SIGTERM stops every node cleanly: SIGINT
to each, wait ``stop_grace`` seconds, then SIGKILL. If a node dies, the others are
stopped and the command exits non-zero naming the node, its exit code and its last log
lines (a bad parameter: exit code 2 and the node's one-line message).

Python API (the trial runner, the demo, the tests and the benchmarks use it)::

    with Graph(mode="lockstep", seed=3, overrides=["trajectory_node.type=circle"]) as g:
        g.start()            # raises GraphError naming a node that dies at start-up
        ...                  # g.alive(), g.dead_nodes(), g.proc("controller_node")
    # stop() on exit: SIGINT, wait, SIGKILL
"""
from __future__ import annotations

import argparse
import collections
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from rrr_common.paths import config_path, resolve

from rrr_common.waits import TRIAL, file_param, order_problems

DEFAULT_ENV = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": "57",
               "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}
DDS_PROFILE = config_path("rrr_bringup", "fastdds.xml", must_exist=False)
"""Fast DDS profile for every process of the graph (larger shared-memory segments and
port queues, faster heartbeats: no lost samples in the recorder; see the file)."""
TAIL_LINES = 40
EXIT_NODE_DIED, EXIT_CONFIG = 1, 2


class GraphError(RuntimeError):
    """A node could not start or died; the message names it (with its last log lines)."""

    def __init__(self, message: str, node: str | None = None, returncode: int | None = None):
        self.node, self.returncode = node, returncode
        super().__init__(message)


def default_config_path() -> Path:
    """rrr_bringup's config/bringup.yaml (ROS share or the package: rrr_common.paths)."""
    return config_path("rrr_bringup", "bringup.yaml", must_exist=False)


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


def parse_value(text: str):
    """A --set value as YAML (1 -> int, 1.5 -> float, true, [1, 2], text); an empty value
    is the empty string (YAML would read it as null, which no ROS parameter can hold)."""
    if text.strip() == "":
        return text
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def parse_overrides(items) -> dict[str, dict]:
    """["node.param=value", ...] or {node: {param: value}} -> {node: {param: value}}.

    The node is the text before the first dot; the parameter may contain dots
    (``trajectory_node.circle.n_circles=1``)."""
    out: dict[str, dict] = {}
    if not items:
        return out
    if isinstance(items, dict):
        for node, params in items.items():
            out.setdefault(node, {}).update(params or {})
        return out
    for item in items:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise GraphError(f"--set {item!r}: expected node.param=value "
                             "(e.g. plant_node.seed=3)")
        key, value = item.split("=", 1)
        node, param = key.split(".", 1)
        v = parse_value(value)
        if v is None:
            raise GraphError(f"--set {item!r}: null is not a parameter value (write '' for "
                             "an empty string)", returncode=EXIT_CONFIG)
        out.setdefault(node, {})[param] = v
    return out


def _ros_value(v) -> str:
    """A parameter value for ``-p name:=value`` (YAML, as rcl parses it)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return yaml.safe_dump(v, default_style="'").strip() if v == "" or \
            parse_value(v) != v else v
    return yaml.safe_dump(v, default_flow_style=True).strip().removesuffix("...").strip()


@dataclass
class NodeSpec:
    """One node of the graph: console script, parameter files, overrides."""

    name: str
    exe: str
    params_files: list[Path] = field(default_factory=list)
    params: dict = field(default_factory=dict)
    wait: bool = False  # start only once every node started before it is on the ROS graph
    nice: int = 0       # niceness added to the process (> 0: yields the CPU to the others)
    rt_priority: int = 0  # real-time mode: SCHED_FIFO priority of the process (0: none)

    def command(self, bin_dir: Path, namespace: str = "") -> list[str]:
        return [_exe_path(bin_dir, self.exe)] + self.ros_args(namespace)

    def describe(self) -> str:
        return self.name

    def ros_args(self, namespace: str = "") -> list[str]:
        args = ["--ros-args"]
        if namespace:
            args += ["-r", f"__ns:={namespace}"]
        if self.name != self.exe:
            args += ["-r", f"__node:={self.name}"]
        for f in self.params_files:
            args += ["--params-file", str(f)]
        for k, v in self.params.items():
            args += ["-p", f"{k}:={_ros_value(v)}"]
        return args


def _exe_path(bin_dir: Path, exe: str) -> str:
    p = bin_dir / exe
    return str(p) if p.exists() else (shutil.which(exe) or str(p))


@dataclass
class ProcessSpec:
    """One process of the graph: a node alone, or a group composed by rrr-container."""

    name: str
    nodes: list[NodeSpec]

    @property
    def composed(self) -> bool:
        return len(self.nodes) > 1 or self.name != self.nodes[0].name

    @property
    def wait(self) -> bool:
        return any(n.wait for n in self.nodes)

    @property
    def nice(self) -> int:
        return max(n.nice for n in self.nodes)

    @property
    def rt_priority(self) -> int:
        return max(n.rt_priority for n in self.nodes)

    @property
    def exe(self) -> str:
        return "rrr-container" if self.composed else self.nodes[0].exe

    def command(self, bin_dir: Path, namespace: str = "") -> list[str]:
        if not self.composed:
            return self.nodes[0].command(bin_dir, namespace)
        args = [_exe_path(bin_dir, "rrr-container")]
        for n in self.nodes:
            args += ["--node", n.exe] + n.ros_args(namespace)
        return args

    def describe(self) -> str:
        names = [n.name for n in self.nodes]
        return self.name if names == [self.name] else f"{self.name} ({', '.join(names)})"


@dataclass
class GraphConfig:
    nodes: list[NodeSpec]
    mode: str = "lockstep"
    seed: int = 0
    namespace: str = ""
    startup_timeout: float = 60.0
    startup_settle: float = 0.5
    stop_grace: float = 5.0
    source: str = ""
    processes: dict[str, list[str]] = field(default_factory=dict)

    def process_specs(self) -> list[ProcessSpec]:
        """The processes in start order: a group starts where its last member is listed
        (so the nodes before it are up first), a node of no group where it is listed."""
        group_of = {n: g for g, members in self.processes.items() for n in members}
        by_name = {n.name: n for n in self.nodes}
        out: list[ProcessSpec] = []
        for spec in self.nodes:
            g = group_of.get(spec.name)
            if g is None:
                out.append(ProcessSpec(spec.name, [spec]))
                continue
            members = [m for m in self.processes[g] if m in by_name]
            if spec.name == max(members, key=lambda m: self.nodes.index(by_name[m])):
                out.append(ProcessSpec(g, [by_name[m] for m in members]))
        return out


def load_config(config=None, mode: str | None = None, seed: int | None = None,
                overrides=None, namespace: str | None = None,
                only: list[str] | None = None, compose: bool | None = None) -> GraphConfig:
    """The graph of ``config`` (a path, relative to the working directory, or
    ``package://<pkg>/...``, or a dict; default rrr_bringup's config/bringup.yaml) with the
    mode, seed, namespace and parameter overrides applied; ``compose`` False: every node
    in its own process (ignore ``processes``), True/None: as configured. A node's
    ``params_file`` is ``package://<pkg>/config/<file>`` or a path relative to the bringup
    config's directory (the working directory for a dict)."""
    base = Path.cwd()
    src = ""
    if config is None or isinstance(config, (str, Path)):
        path = resolve(config) if config is not None else default_config_path()
        base = path.parent
        if not path.exists():
            raise GraphError(f"bringup config {path} not found")
        src = str(path)
        try:
            doc = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as ex:
            raise GraphError(f"{path}: not valid YAML: {ex}") from None
    else:
        doc = dict(config)
        src = "<dict>"
    known = {"mode", "seed", "namespace", "nodes", "mode_params", "seed_params",
             "startup_timeout", "startup_settle", "stop_grace", "trial", "mode_overrides",
             "processes"}
    bad = sorted(set(doc) - known)
    if bad:
        raise GraphError(f"{src}: unknown key(s) {bad}; known: {sorted(known)}")
    mode = mode or doc.get("mode", "lockstep")
    if mode not in ("lockstep", "realtime"):
        raise GraphError(f"mode must be lockstep or realtime, got {mode!r}")
    seed = int(doc.get("seed", 0) if seed is None else seed)
    if seed < 0:
        raise GraphError(f"seed must be >= 0, got {seed}")
    ovr = parse_overrides(overrides)
    nodes: list[NodeSpec] = []
    for i, nd in enumerate(doc.get("nodes") or []):
        if isinstance(nd, str):
            nd = {"name": nd}
        if "name" not in nd:
            raise GraphError(f"{src}: nodes[{i}] has no name")
        files = nd.get("params_file", nd.get("params_files", []))
        files = [files] if isinstance(files, str) else list(files or [])
        paths = []
        for f in files:
            p = resolve(f, base)
            if not p.exists():
                raise GraphError(f"{src}: params file {p} of {nd['name']} not found")
            paths.append(p)
        bad = sorted(set(nd) - {"name", "exe", "params_file", "params_files", "params", "wait",
                                "nice", "rt_priority"})
        if bad:
            raise GraphError(f"{src}: nodes[{i}] ({nd['name']}): unknown key(s) {bad}")
        nice = nd.get("nice", 0)
        if not isinstance(nice, int) or isinstance(nice, bool) or not 0 <= nice <= 19:
            raise GraphError(f"{src}: nodes[{i}] ({nd['name']}): nice must be an integer in "
                             f"[0, 19], got {nice!r}")
        nodes.append(NodeSpec(name=nd["name"], exe=nd.get("exe", nd["name"]),
                              params_files=paths, params=dict(nd.get("params") or {}),
                              wait=bool(nd.get("wait", False)), nice=nice,
                              rt_priority=_rt_priority(nd, src, i) if mode == "realtime" else 0))
    if not nodes:
        raise GraphError(f"{src}: no nodes")
    by_name = {n.name: n for n in nodes}
    for target in doc.get("mode_params", ["plant_node.mode"]):
        node, param = target.split(".", 1)
        if node in by_name:
            by_name[node].params[param] = mode
    for target in doc.get("seed_params", ["plant_node.seed"]):
        node, param = target.split(".", 1)
        if node in by_name:
            by_name[node].params[param] = seed
    for n in nodes:  # lock-step: every node on ROS time from /clock (rrr_common.diagnostics)
        n.params.setdefault("use_sim_time", mode == "lockstep")
    mode_ovr = (doc.get("mode_overrides") or {}).get(mode) or []
    for node, params in parse_overrides(mode_ovr).items():
        if node in by_name:
            by_name[node].params.update(params)
    for node, params in ovr.items():
        if node not in by_name:
            raise GraphError(f"--set {node}.…: no node {node!r} in the graph (nodes: "
                             + ", ".join(by_name) + ")")
        by_name[node].params.update(params)
    if only is not None:
        missing = [n for n in only if n not in by_name]
        if missing:
            raise GraphError(f"no node(s) {missing} in the graph (nodes: {', '.join(by_name)})")
        nodes = [n for n in nodes if n.name in only]
    check_waits(nodes, mode, src)  # (the trial runner checks its fault_timeout itself)
    processes = _load_processes(doc.get("processes"), list(by_name), [n.name for n in nodes],
                                src) if compose is not False else {}
    ns = doc.get("namespace", "") if namespace is None else namespace
    if ns and not ns.startswith("/"):
        ns = "/" + ns
    return GraphConfig(nodes=nodes, mode=mode, seed=seed, namespace=ns or "",
                       startup_timeout=float(doc.get("startup_timeout", 60.0)),
                       startup_settle=float(doc.get("startup_settle", 0.5)),
                       stop_grace=float(doc.get("stop_grace", 5.0)), source=src,
                       processes=processes)


def node_param(spec: NodeSpec, name: str):
    """The value ``name`` (dotted) will have in node ``spec`` as far as the graph config
    says: a ``params`` override, else the last params file that sets it (keys ``/**``,
    ``/**/<node>``, ``<node>``, ``/<ns>/<node>``); None if neither does (the node's default)."""
    if name in spec.params:
        return spec.params[name]
    return file_param(spec.params_files, spec.name, name)


def declared_default(spec: NodeSpec, name: str):
    """The default node ``spec`` declares for parameter ``name`` (its module's PARAMS:
    the module behind its console script), None if unknown."""
    import importlib
    from importlib.metadata import entry_points

    eps = [ep for ep in entry_points(group="console_scripts") if ep.name == spec.exe]
    try:
        module = importlib.import_module(eps[0].value.split(":")[0]) if eps else None
    except Exception:  # noqa: BLE001 - a node that cannot load fails at start, by name
        return None
    return next((p.default for p in getattr(module, "PARAMS", ()) if p.name == name), None)


def check_waits(nodes: list[NodeSpec], mode: str, src: str, trial: dict | None = None) -> None:
    """GraphError (exit code 2) if the nested waits of a chain of
    :data:`rrr_common.waits.CHAINS` are not strictly increasing, in either mode (the
    real-time plant holds the last command for its command_timeout, then zero): values
    from the config (:func:`node_param`), else the node's declared default; ``trial``:
    the trial runner's (``fault_timeout``). Nodes not in the graph are left out."""
    by_name = {n.name: n for n in nodes}

    def value(node: str, param: str):
        if node == TRIAL:
            return (trial or {}).get(param)
        spec = by_name.get(node)
        if spec is None:
            return None
        v = node_param(spec, param)
        return declared_default(spec, param) if v is None else v

    problems = order_problems(value)
    if problems:
        raise GraphError(f"{src}: {problems[0]} ({mode})", returncode=EXIT_CONFIG)


def _rt_priority(nd: dict, src: str, i: int) -> int:
    v = nd.get("rt_priority", 0)
    if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= 99:
        raise GraphError(f"{src}: nodes[{i}] ({nd['name']}): rt_priority must be an integer in "
                         f"[0, 99], got {v!r}")
    return v


def _load_processes(doc, all_names: list[str], node_names: list[str],
                    src: str) -> dict[str, list[str]]:
    """``processes: {group: [node, ...]}`` checked: known nodes, each in one group, group
    names not clashing with node names. Members not in the graph (``only``) are left out;
    a group left with one member runs it alone."""
    if not doc:
        return {}
    if not isinstance(doc, dict):
        raise GraphError(f"{src}: processes must be a mapping group: [node, ...]")
    seen: dict[str, str] = {}
    out: dict[str, list[str]] = {}
    for g, members in doc.items():
        if not isinstance(members, list) or not all(isinstance(m, str) for m in members):
            raise GraphError(f"{src}: processes.{g} must be a list of node names")
        if g in all_names:
            raise GraphError(f"{src}: processes.{g}: a group cannot be named like a node")
        for m in members:
            if m not in all_names:
                raise GraphError(f"{src}: processes.{g}: no node {m!r} in the graph (nodes: "
                                 + ", ".join(all_names) + ")")
            if m in seen:
                raise GraphError(f"{src}: processes: {m} is in both {seen[m]} and {g}")
            seen[m] = g
        kept = [m for m in members if m in node_names]
        if len(kept) > 1:
            out[str(g)] = kept
    return out


# --- processes -------------------------------------------------------------------------------
_libc = None


def _die_with_parent() -> None:  # runs in the child between fork and exec
    if _libc is not None:
        _libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG: no orphans if we are killed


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

        def preexec():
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


# --- command line ----------------------------------------------------------------------------
def add_graph_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--config", default=None,
                    help="bringup config (default: rrr_bringup's config/bringup.yaml)")
    ap.add_argument("--mode", choices=("lockstep", "realtime"), help="plant mode (default: config)")
    ap.add_argument("--seed", type=int, help="seed of the plant (default: config)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="parameter override, repeatable (e.g. plant_node.command_timeout=0.2)")
    ap.add_argument("--namespace", default=None, help="ROS namespace of the whole graph")
    ap.add_argument("--log-dir", default=None, help="write <process>.log files here")
    ap.add_argument("--separate", dest="compose", action="store_false", default=None,
                    help="every node in its own process (ignore the config's processes: groups)")


class _Stop(Exception):
    pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="rrr-bringup", description=__doc__.splitlines()[0])
    add_graph_arguments(ap)
    ap.add_argument("--quiet", action="store_true", help="echo only warnings and errors")
    args = ap.parse_args(argv)
    stop = threading.Event()

    def on_signal(signum, _frame):
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        g = Graph(args.config, mode=args.mode, seed=args.seed, overrides=args.overrides,
                  namespace=args.namespace, log_dir=args.log_dir,
                  echo="warn" if args.quiet else "all", compose=args.compose)
    except GraphError as ex:
        print(f"rrr-bringup: {ex}", file=sys.stderr)
        return EXIT_CONFIG
    print(f"[bringup] {g.mode}, seed {g.seed}, ROS_DOMAIN_ID {g.env['ROS_DOMAIN_ID']}, "
          f"processes: {g.describe_processes()}", flush=True)
    code = 0
    try:
        try:
            g.start(wait=False)
        except GraphError as ex:  # a node died before the last ones could start
            print(f"rrr-bringup: {ex}", file=sys.stderr)
            return EXIT_CONFIG if ex.returncode == EXIT_CONFIG else EXIT_NODE_DIED
        ready_thread_err: list[BaseException] = []

        def ready():
            try:
                g.wait_ready(g.cfg.startup_timeout)
                print("[bringup] all nodes up", flush=True)
            except BaseException as ex:  # reported by the loop below
                ready_thread_err.append(ex)

        threading.Thread(target=ready, daemon=True).start()
        while not stop.is_set():
            dead = g.dead_nodes()
            if dead:
                time.sleep(0.2)  # let the reader threads catch the last lines
                d = g.dead_nodes()[0]
                print(f"rrr-bringup: {d.describe()}", file=sys.stderr)
                code = EXIT_CONFIG if d.returncode == EXIT_CONFIG else EXIT_NODE_DIED
                break
            if ready_thread_err and isinstance(ready_thread_err[0], GraphError) \
                    and not g.dead_nodes():
                print(f"rrr-bringup: {ready_thread_err[0]}", file=sys.stderr)
                code = EXIT_NODE_DIED
                break
            stop.wait(0.2)
    finally:
        codes = g.stop()
        bad = {n: c for n, c in codes.items() if c not in (0, None, -signal.SIGINT)}
        if code == 0 and bad:
            print(f"[bringup] stopped; exit codes {bad}", file=sys.stderr)
        else:
            print("[bringup] stopped", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
