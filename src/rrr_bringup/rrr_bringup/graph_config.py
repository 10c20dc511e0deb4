"""The graph's configuration (config/bringup.yaml): nodes, their params files and
overrides, processes (composed groups), per-mode and per-seed parameters, loaded and
checked before anything starts (a bad value raises :class:`GraphError` naming the file
and key; the lock-step waits must nest, :func:`check_waits`; plant and controller model
the same load, :func:`check_loads`), and a node's parameter value as the node will see it
(:func:`node_param`)."""
from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from rrr_common.paths import config_path, resolve
from rrr_common.protocol import PLANT_MODES
from rrr_common.waits import TRIAL, file_param, order_problems


EXIT_NODE_DIED, EXIT_CONFIG = 1, 2


class GraphError(RuntimeError):
    """A node could not start or died; the message names it (with its last log lines)."""

    def __init__(self, message: str, node: str | None = None, returncode: int | None = None):
        self.node, self.returncode = node, returncode
        super().__init__(message)


def default_config_path() -> Path:
    """rrr_bringup's config/bringup.yaml (ROS share or the package: rrr_common.paths)."""
    return config_path("rrr_bringup", "bringup.yaml", must_exist=False)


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
        """Start only once the processes before are on the ROS graph: if a node here says
        ``wait`` and starts something by itself (homing_node with ``own_at_start``, the
        default, starts the lock-step clock). A trial runner sets own_at_start false and
        starts homing by its schedule once it sees the graph, so then every process starts
        at once (about 2-4 s sooner per bring-up)."""
        return any(n.wait and n.params.get("own_at_start", True) is not False
                   for n in self.nodes)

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
    if mode not in PLANT_MODES:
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
    check_loads(nodes, src)
    follow_load(nodes)
    for m in PLANT_MODES:   # both modes' layouts checked, whichever runs
        _load_processes(_mode_processes(doc.get("processes"), m, src), list(by_name),
                        list(by_name), src)
    processes = _load_processes(_mode_processes(doc.get("processes"), mode, src),
                                list(by_name), [n.name for n in nodes],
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


def load_overrides(load: str | None = None, model: str | None = None) -> list[str]:
    """--set items of ``--load`` (plant_node.load and controller_node.load: the two must
    agree) and ``--model`` (controller_node.model_params: identified | nominal |
    plant_truth | a file); [] for None."""
    out = []
    if load is not None:
        out += [f"plant_node.load={load}", f"controller_node.load={load}"]
    if model is not None:
        out += [f"controller_node.model_params={model}"]
    return out


def effective_loads(nodes: list[NodeSpec]) -> dict[str, str]:
    """The load case plant_node and controller_node (those in the graph) will run with:
    their ``load`` parameter, or where it is '' the default of each: the plant config's
    ``robot.load`` (then its robot.yaml's), the controller's robot.yaml's ``load``."""
    from rrr_kinematics.description import load_description

    by_name = {n.name: n for n in nodes}
    out = {}
    for name in ("plant_node", "controller_node"):
        spec = by_name.get(name)
        if spec is None:
            continue
        v = node_param(spec, "load")
        if v:
            out[name] = str(v)
        elif name == "plant_node":
            from rrr_sim.plant_config import PlantConfig
            cfg = PlantConfig.load(node_param(spec, "plant_config") or None)
            out[name] = load_description(cfg.robot.description, cfg.robot.load).load
        else:
            out[name] = load_description().load
    return out


#: nodes whose ``load`` parameter '' means "the parameters as given" rather than a load of
#: their own: in a graph they follow the load plant_node runs (:func:`follow_load`)
LOAD_FOLLOWERS = ("homing_node",)


def check_loads(nodes: list[NodeSpec], src: str) -> None:
    """GraphError (exit code 2) if plant_node and controller_node model different loads:
    the controller's model (and its identified file) would be another arm's; also if a
    :data:`LOAD_FOLLOWERS` node is set to a load other than the plant's (homing_node's
    no_rod gains on another arm, or the rod's on the bare rotor, fail homing)."""
    try:
        loads = effective_loads(nodes)
    except ValueError as ex:  # a bad plant config: the plant names it at its start
        raise GraphError(f"{src}: cannot tell plant_node's load: {ex}",
                         returncode=EXIT_CONFIG) from None
    if len(set(loads.values())) > 1:
        raise GraphError(f"{src}: plant_node runs load {loads['plant_node']!r} but "
                         f"controller_node load {loads['controller_node']!r}: set both "
                         "(rrr-bringup / rrr-trial --load LOAD, or plant_node.load and "
                         "controller_node.load)", returncode=EXIT_CONFIG)
    plant = loads.get("plant_node")
    for spec in nodes:
        v = node_param(spec, "load") if spec.name in LOAD_FOLLOWERS else None
        if plant and v and v != plant:
            raise GraphError(f"{src}: plant_node runs load {plant!r} but {spec.name}.load is "
                             f"{v!r}: leave it '' (it follows the plant's) or set the same",
                             returncode=EXIT_CONFIG)


def follow_load(nodes: list[NodeSpec]) -> None:
    """Set ``load`` of each :data:`LOAD_FOLLOWERS` node left at '' to the load plant_node
    runs (--load, plant_node.load or the plant config's), so that ``rrr-bringup --load
    no_rod`` homes the bare rotor with its own joint-3 gains (rrr_control.homing.for_load)."""
    plant = effective_loads(nodes).get("plant_node")
    for spec in nodes:
        if plant and spec.name in LOAD_FOLLOWERS and not node_param(spec, "load"):
            spec.params["load"] = plant


def _rt_priority(nd: dict, src: str, i: int) -> int:
    v = nd.get("rt_priority", 0)
    if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= 99:
        raise GraphError(f"{src}: nodes[{i}] ({nd['name']}): rt_priority must be an integer in "
                         f"[0, 99], got {v!r}")
    return v


def _mode_processes(doc, mode: str, src: str):
    """The ``processes`` groups of ``mode``: ``processes: {lockstep: {group: [...]},
    realtime: {group: [...]}}`` (a layout per mode; a mode left out composes nothing),
    or one ``{group: [node, ...]}`` for both modes."""
    if not isinstance(doc, dict) or not doc:
        return doc
    per_mode = [k for k in doc if k in PLANT_MODES]
    if not per_mode:
        return doc
    if len(per_mode) != len(doc):
        raise GraphError(f"{src}: processes: either a layout per mode ({', '.join(PLANT_MODES)}) or "
                         f"groups for both modes, not both (keys: {', '.join(map(str, doc))})")
    for m in per_mode:   # both modes' layouts are checked, whichever runs
        if doc[m] is not None and not isinstance(doc[m], dict):
            raise GraphError(f"{src}: processes.{m} must be a mapping group: [node, ...]")
    return doc.get(mode) or {}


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
