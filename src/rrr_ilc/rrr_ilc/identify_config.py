"""Settings of rrr-identify (rrr_ilc's config/identify.yaml), validated. ROS-free."""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path

from rrr_common.paths import config_path
from rrr_common.protocol import Ts
from rrr_kinematics.description import read_yaml


class IdentifyConfigError(ValueError):
    """A bad identify.yaml value; the message names the file and the key."""


_SCHEMA = {  # section.key: (field, kind, lower bound (exclusive for floats), nullable)
    "session.trials": ("trials", int, 1, False),
    "session.start_delay": ("start_delay", int, 0, False),
    "session.margin": ("margin", int, 0, False),
    "session.fault_timeout": ("fault_timeout", float, 0.0, False),
    "law.gain_rule": ("gain_rule", str, None, False),
    "law.gamma": ("gamma", float, 0.0, False),
    "law.beta": ("beta", float, 0.0, False),
    "law.a": ("a", float, 0.0, False),
    "evaluation.significance": ("significance", float, 0.0, False),
    "evaluation.tolerance": ("tolerance", float, 0.0, False),
    "evaluation.ls_stride": ("ls_stride", int, 1, False),
    "validation.trajectory": ("validation_trajectory", str, None, False),
}


@dataclass(frozen=True)
class IdentifyConfig:
    trials: int
    start_delay: int
    margin: int
    fault_timeout: float
    gain_rule: str
    gamma: float
    beta: float
    a: float
    significance: float
    tolerance: float
    ls_stride: int
    validation_trajectory: str
    Ts: float = Ts
    source: str = ""

    @classmethod
    def load(cls, path: str | Path | None = None) -> "IdentifyConfig":
        path = Path(path) if path else config_path("rrr_ilc", "identify.yaml")
        doc = read_yaml(path, "identify config", IdentifyConfigError) or {}
        if not isinstance(doc, dict):
            raise IdentifyConfigError(f"{path}: top level must be a mapping")
        known = {k.split(".")[0] for k in _SCHEMA}
        for sec, body in doc.items():
            if sec not in known:
                raise IdentifyConfigError(f"{path}: unknown section {sec!r} (known: {sorted(known)})")
            if not isinstance(body, dict):
                raise IdentifyConfigError(f"{path}: {sec} must be a mapping")
            for key in body:
                if f"{sec}.{key}" not in _SCHEMA:
                    raise IdentifyConfigError(f"{path}: unknown key {sec}.{key}")
        vals = {}
        for dotted, (name, kind, lo, nullable) in _SCHEMA.items():
            sec, key = dotted.split(".")
            if key not in (doc.get(sec) or {}):
                raise IdentifyConfigError(f"{path}: {dotted} is missing")
            vals[name] = _check(doc[sec][key], kind, lo, nullable, f"{path}: {dotted}")
        from rrr_ilc.identification import GAIN_RULES
        if vals["gain_rule"] not in GAIN_RULES:
            raise IdentifyConfigError(f"{path}: law.gain_rule must be one of {list(GAIN_RULES)}")
        if vals["validation_trajectory"] not in ("writing", "circle"):
            raise IdentifyConfigError(f"{path}: validation.trajectory must be writing or circle")
        return cls(**vals, source=str(path))

    def with_options(self, **kw) -> "IdentifyConfig":
        """Command-line overrides (None: keep the file's value), checked like the file."""
        out = {}
        for k, v in kw.items():
            if v is None:
                continue
            dotted = next(d for d, s in _SCHEMA.items() if s[0] == k)
            _, kind, lo, nullable = _SCHEMA[dotted]
            out[k] = _check(v, kind, lo, nullable, f"--{k}")
        return replace(self, **out)

    def session_fields(self) -> dict:
        """What identifies a session (a resumed session must have the same)."""
        keep = ("gain_rule", "gamma", "beta", "a")
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name in keep}


def _check(v, kind, lo, nullable, where):
    if v is None and nullable:
        return None
    if kind is str:
        if not isinstance(v, str) or not v:
            raise IdentifyConfigError(f"{where} must be a non-empty string, got {v!r}")
        return v
    if isinstance(v, bool) or not isinstance(v, (int, float)) or \
            (kind is int and not float(v).is_integer()):
        raise IdentifyConfigError(f"{where} must be {'an integer' if kind is int else 'a number'}"
                                  f", got {v!r}")
    v = kind(v)
    if kind is float and (not math.isfinite(v) or v <= lo):
        raise IdentifyConfigError(f"{where} must be a finite number > {lo:g}, got {v!r}")
    if kind is int and v < lo:
        raise IdentifyConfigError(f"{where} must be >= {lo}, got {v!r}")
    return v
