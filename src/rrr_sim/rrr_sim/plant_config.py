"""Configuration of the simulated plant (docs/method.md §7): plant.yaml, validated, merged over defaults.

``PlantConfig.from_dict(d)`` merges a (possibly partial) nested dict over the packaged
plant.yaml and checks every key; a bad or unknown key raises ``PlantConfigError`` naming its
path, e.g. ``flexibility.frequency_hz must be > 0``.
"""
from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rrr_common.paths import config_path
from rrr_common.protocol import LOAD_CASES, Ts
from rrr_kinematics.description import read_yaml

EFFECTS = ("gravity", "friction", "stribeck", "flexibility", "delay", "quantisation",
           "random_start", "saturation", "disturbance", "tip_sensor", "cogging")
#: the links of robot.yaml whose parts the ``truth`` section deviates (docs/method.md §7.1)
TRUTH_LINKS = ("link1", "link2", "link3")
#: keys of one part's deviation in ``truth.<link>.<part>``
TRUTH_PART_KEYS = ("mass_factor", "com_shift", "inertia_factor", "inertia_products")


class PlantConfigError(ValueError):
    """A plant configuration value is missing, unknown or out of range (message names the key)."""


def default_config_path() -> Path:
    """The plant.yaml shipped with rrr_sim (rrr_common.paths: ROS share or the package)."""
    return config_path("rrr_sim", "plant.yaml", must_exist=False)


# --- value checkers: (value, key path) -> normalised value, or raise PlantConfigError -------

def _err(path: str, msg: str) -> PlantConfigError:
    return PlantConfigError(f"{path} {msg}")


def _float(lo=None, lo_open=False, hi=None):
    def check(v, path):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _err(path, f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise _err(path, f"must be finite, got {v!r}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise _err(path, f"must be {'>' if lo_open else '>='} {lo:g}, got {v!r}")
        if hi is not None and v > hi:
            raise _err(path, f"must be <= {hi:g}, got {v!r}")
        return v
    return check


def _int(lo):
    def check(v, path):
        if isinstance(v, bool) or not isinstance(v, int):
            raise _err(path, f"must be an integer, got {v!r}")
        if v < lo:
            raise _err(path, f"must be >= {lo}, got {v!r}")
        return int(v)
    return check


def _bool(v, path):
    if not isinstance(v, bool):
        raise _err(path, f"must be true or false, got {v!r}")
    return v


def _choice(*options, nullable=False):
    def check(v, path):
        if v is None and nullable:
            return None
        if v not in options:
            raise _err(path, f"must be one of {list(options)}, got {v!r}")
        return v
    return check


def _path_or_null(v, path):
    if v is None:
        return None
    if not isinstance(v, (str, Path)) or not str(v):
        raise _err(path, f"must be a file path or null, got {v!r}")
    return str(v)


def _vec3(lo=None, lo_open=False, nullable=False):
    elem = _float(lo, lo_open)

    def check(v, path):
        if v is None and nullable:
            return None
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if not isinstance(v, (list, tuple)) or len(v) != 3:
            raise _err(path, f"must be a list of 3 numbers, got {v!r}")
        return np.array([elem(x, f"{path}[{i}]") for i, x in enumerate(v)])
    return check


def _truth_part(v, path):
    """One part's deviation: mass_factor > 0, com_shift [m] (3), inertia_factor > 0 on the
    diagonal (3: ixx, iyy, izz), inertia_products [kg·m²] added (3: ixy, ixz, iyz). The
    physical validity of the result (positive definite, triangle inequality) is checked by
    rrr_sim.truth.true_description, which knows robot.yaml's part."""
    if not isinstance(v, dict):
        raise _err(path, f"must be a mapping of {list(TRUTH_PART_KEYS)}, got {v!r}")
    for key in v:
        if key not in TRUTH_PART_KEYS:
            raise PlantConfigError(f"{path}.{key} is not a known key (known: {list(TRUTH_PART_KEYS)})")
    for key in TRUTH_PART_KEYS:
        if key not in v:
            raise PlantConfigError(f"{path}.{key} is missing")
    return {"mass_factor": _float(0.0, lo_open=True)(v["mass_factor"], f"{path}.mass_factor"),
            "com_shift": _vec3()(v["com_shift"], f"{path}.com_shift"),
            "inertia_factor": _vec3(0.0, lo_open=True)(v["inertia_factor"], f"{path}.inertia_factor"),
            "inertia_products": _vec3()(v["inertia_products"], f"{path}.inertia_products")}


def _truth_link(v, path):
    """truth.<link>: a mapping part name -> deviation (the names of robot.yaml's parts)."""
    if not isinstance(v, dict):
        raise _err(path, f"must be a mapping part name -> deviation, got {v!r}")
    return {str(name): _truth_part(dev, f"{path}.{name}") for name, dev in v.items()}


def _per_joint(elem, what):
    """Three lists (one per joint) of ``elem`` values, each with at least one entry."""
    def check(v, path):
        if not isinstance(v, (list, tuple)) or len(v) != 3:
            raise _err(path, f"must be 3 lists (one per joint) of {what}, got {v!r}")
        out = []
        for i, row in enumerate(v):
            if not isinstance(row, (list, tuple)) or not row:
                raise _err(f"{path}[{i}]", f"must be a non-empty list of {what}, got {row!r}")
            out.append([elem(x, f"{path}[{i}][{h}]") for h, x in enumerate(row)])
        return out
    return check


SCHEMA: dict[str, Any] = {
    "Ts": _float(Ts, lo_open=False, hi=Ts),  # the graph's sample time (rrr_common.protocol)
    "robot": {"description": _path_or_null, "load": _choice(*LOAD_CASES, nullable=True)},
    "effects": {name: _bool for name in EFFECTS},
    "integration": {"method": _choice("rk4", "heun"), "substeps": _int(1)},
    "friction": {"f_c": _vec3(0.0), "f_s": _vec3(0.0), "v_s": _vec3(0.0, lo_open=True),
                 "b": _vec3(0.0)},
    "flexibility": {"mode": _choice("column", "base"),
                    "frequency_hz": _float(0.0, lo_open=True),
                    "damping_ratio": _float(0.0, hi=1.0),
                    "reference_q": _vec3(),
                    "reference_load": _choice(*LOAD_CASES),
                    "motor_side_inertia": _float(0.0, lo_open=True),
                    "base_inertia": _float(0.0, lo_open=True)},
    "delay_samples": _int(0),
    "encoder": {"resolution": _vec3(0.0, lo_open=True), "offset": _vec3(),
                "z_per_rev": _int(1), "z_phase": _vec3(), "noise": _vec3(0.0)},
    "homing_sensor": {"centre": _vec3(), "width": _vec3(0.0, lo_open=True),
                      "link1_gate": _float(0.0, lo_open=True)},
    "initial": {"q": _vec3(nullable=True), "q_min": _vec3(), "q_max": _vec3()},
    "saturation": {"tau_max": _vec3(0.0, lo_open=True, nullable=True)},
    "disturbance": {"torque_std": _vec3(0.0), "bandwidth_hz": _float(0.0, lo_open=True)},
    "tip_sensor": {"compliance": _float(0.0)},
    "truth": {link: _truth_link for link in TRUTH_LINKS},
    "cogging": {"amplitude_fraction": _vec3(0.0),
                "orders": _per_joint(_int(1), "harmonic orders per motor revolution"),
                "weights": _per_joint(_float(0.0), "relative amplitudes >= 0"),
                "phase": _per_joint(_float(), "phases [rad]")},
}
#: mappings whose keys are free names (robot.yaml's part names), merged key by key
_OPEN = {f"truth.{link}" for link in TRUTH_LINKS}


def _merge(base: dict, over: dict, path: str) -> dict:
    out = dict(base)
    for key, val in over.items():
        where = f"{path}.{key}" if path else str(key)
        if key not in base and path in _OPEN:
            out[key] = val  # a part not in the packaged truth: validated as a whole
            continue
        if key not in base:
            raise PlantConfigError(f"{where} is not a known key (known: {sorted(base)})")
        if isinstance(base[key], dict):
            if not isinstance(val, dict):
                raise PlantConfigError(f"{where} must be a mapping, got {val!r}")
            out[key] = _merge(base[key], val, where)
        else:
            out[key] = val
    return out


def _validate(tree: dict, schema: dict, path: str) -> dict:
    out = {}
    for key, rule in schema.items():
        where = f"{path}.{key}" if path else key
        if key not in tree:
            raise PlantConfigError(f"{where} is missing")
        if isinstance(rule, dict):
            if not isinstance(tree[key], dict):
                raise PlantConfigError(f"{where} must be a mapping, got {tree[key]!r}")
            out[key] = _validate(tree[key], rule, where)
        else:
            out[key] = rule(tree[key], where)
    extra = set(tree) - set(schema)
    if extra:
        raise PlantConfigError(f"{path + '.' if path else ''}{sorted(extra)[0]} is not a known key")
    return out


def _cross_checks(t: dict) -> None:
    fr = t["friction"]
    for i in range(3):
        if fr["f_s"][i] < fr["f_c"][i]:
            raise PlantConfigError(f"friction.f_s[{i}] must be >= friction.f_c[{i}] "
                                   f"({fr['f_s'][i]:g} < {fr['f_c'][i]:g})")
    ini = t["initial"]
    for i in range(3):
        if ini["q_min"][i] > ini["q_max"][i]:
            raise PlantConfigError(f"initial.q_min[{i}] must be <= initial.q_max[{i}]")
    pitch = 2 * math.pi / t["encoder"]["z_per_rev"]
    for i in range(3):
        if t["homing_sensor"]["width"][i] >= pitch:
            raise PlantConfigError(f"homing_sensor.width[{i}] must be < the Z-pulse pitch "
                                   f"2 pi / encoder.z_per_rev = {pitch:.6g}")
    cog = t["cogging"]
    for i in range(3):
        n = len(cog["orders"][i])
        for key in ("weights", "phase"):
            if len(cog[key][i]) != n:
                raise PlantConfigError(f"cogging.{key}[{i}] must have one entry per order "
                                       f"(cogging.orders[{i}] has {n}), got {len(cog[key][i])}")
        if cog["amplitude_fraction"][i] > 0 and sum(cog["weights"][i]) <= 0:
            raise PlantConfigError(f"cogging.weights[{i}] must not all be 0 while "
                                   f"cogging.amplitude_fraction[{i}] > 0")


class _Section:
    """Read-only attribute view of one config section (cfg.friction.f_c)."""

    __slots__ = ("_d",)

    def __init__(self, d: dict):
        object.__setattr__(self, "_d", d)

    def __getattr__(self, name):
        try:
            v = self._d[name]
        except KeyError:
            raise AttributeError(name) from None
        return _Section(v) if isinstance(v, dict) else v

    def __setattr__(self, name, value):
        raise AttributeError("PlantConfig is read-only; use with_overrides()")

    def __repr__(self):
        return f"_Section({self._d!r})"


class PlantConfig:
    """Validated plant configuration. Sections read as attributes: ``cfg.friction.f_c``.

    Vectors are numpy arrays (3,); use ``to_dict()`` for a plain, YAML-ready nested dict.
    """

    def __init__(self, tree: dict, source: str = ""):
        t = _validate(tree, SCHEMA, "")
        _cross_checks(t)
        self._tree = t
        self.source = source

    # --- construction ---------------------------------------------------------------------
    @staticmethod
    def defaults_dict() -> dict:
        """The packaged plant.yaml as a plain nested dict."""
        path = default_config_path()
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:  # a broken install, not a user error
            raise PlantConfigError(f"cannot read packaged {path}: {exc}") from None
        return doc

    @classmethod
    def from_dict(cls, d: dict | None = None, source: str = "") -> "PlantConfig":
        """Merge ``d`` (nested, as in plant.yaml; partial allowed) over the packaged defaults."""
        if d is None:
            d = {}
        if not isinstance(d, dict):
            raise PlantConfigError(f"plant config must be a mapping, got {type(d).__name__}")
        return cls(_merge(cls.defaults_dict(), d, ""), source)

    @classmethod
    def load(cls, path: str | Path | None = None) -> "PlantConfig":
        """Read a YAML file (None: the packaged plant.yaml), merged over the packaged defaults."""
        if path is None:
            return cls.from_dict({}, str(default_config_path()))
        path = Path(path)
        doc = read_yaml(path, "plant config", PlantConfigError)
        try:
            return cls.from_dict(doc or {}, str(path))
        except PlantConfigError as exc:
            raise PlantConfigError(f"{path}: {exc}") from None

    def with_overrides(self, d: dict) -> "PlantConfig":
        """A new config: ``d`` merged over this one."""
        return PlantConfig(_merge(self.to_dict(), d, ""), self.source)

    # --- access ---------------------------------------------------------------------------
    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            v = self._tree[name]
        except KeyError:
            raise AttributeError(name) from None
        return _Section(v) if isinstance(v, dict) else v

    def effect(self, name: str) -> bool:
        return bool(self._tree["effects"][name])

    def to_dict(self) -> dict:
        def plain(v):
            if isinstance(v, dict):
                return {k: plain(x) for k, x in v.items()}
            if isinstance(v, np.ndarray):
                return v.tolist()
            return copy.copy(v)
        return plain(self._tree)

    def homing_z_angles(self) -> np.ndarray:
        """True angle of the Z-pulse just below each homing sensor's upper edge (the one a
        negative homing move reaches first after detection): homing's delta = home - this."""
        pitch = 2 * math.pi / self._tree["encoder"]["z_per_rev"]
        hs = self._tree["homing_sensor"]
        upper = hs["centre"] + hs["width"] / 2
        z0 = self._tree["encoder"]["z_phase"]
        return z0 + np.floor((upper - z0) / pitch) * pitch

    def __repr__(self):
        return f"PlantConfig(source={self.source!r})"
