"""The plan length trajectory_node will accept (the runner's /trial n), computed from the
node's parameter files and overrides of a graph."""
from __future__ import annotations

from pathlib import Path

import yaml

from rrr_bringup.graph import Graph


PLAN_KEYS = ("type", "startup", "ik", "margins", "limits", "circle", "writing", "exciting", "static")


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def trajectory_params(graph: Graph | None, node: str = "trajectory_node") -> dict:
    """The trajectory node's parameters (dotted) from its params files and overrides."""
    if graph is None:
        return {}
    spec = next((s for s in graph.cfg.nodes if s.name == node), None)
    if spec is None:
        return {}
    params: dict = {}
    for f in spec.params_files:
        doc = yaml.safe_load(Path(f).read_text()) or {}
        for key, body in doc.items():
            if isinstance(body, dict) and "ros__parameters" in body and \
                    (key.endswith(node) or key in ("/**", "**")):
                params.update(_flatten(body["ros__parameters"] or {}))
    params.update(spec.params)
    return params


def plan_n(params: dict) -> int:
    """Sample count of the plan of these trajectory parameters (0 if it cannot be built)."""
    from rrr_trajectory.plan import make_plan
    from rrr_trajectory.stream import plan_samples
    cfg = {k: v for k, v in params.items() if k.split(".", 1)[0] in PLAN_KEYS
           and not (k == "startup.q_start" and not v)}
    try:
        return plan_samples(make_plan(cfg, validate=False))
    except (ValueError, TypeError, KeyError):
        return 0
