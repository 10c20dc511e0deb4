"""hinf.yaml in and out: the design settings, the stored discrete controllers and their
results (read, validated with messages naming file, joint and key), and the designs
written back (rrr-hinf-design)."""
from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import yaml
from rrr_common.paths import config_path
from rrr_common.protocol import Ts
from rrr_control.hinf import HinfError, JOINTS
from rrr_control.hinf.model import Model, Weights, _is_num, _parse_dataclass, default_settings
from rrr_control.hinf.synthesis import HinfDesign


def default_config_path() -> Path:
    """The hinf.yaml shipped with rrr_control (rrr_common.paths: ROS share or the package)."""
    return config_path("rrr_control", "hinf.yaml", must_exist=False)


def _read_yaml(path) -> tuple[Path, dict]:
    path = Path(path) if path is not None else default_config_path()
    try:
        text = path.read_text()
    except OSError as exc:
        raise HinfError(f"{path}: cannot read H-infinity config ({exc.strerror or exc})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise HinfError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from exc
    if not isinstance(data, dict):
        raise HinfError(f"{path}: top level must be a mapping with Ts and joint1..joint3")
    if "Ts" in data and (not _is_num(data["Ts"]) or abs(float(data["Ts"]) - Ts) > 1e-12):
        raise HinfError(f"{path}: Ts must be {Ts}, got {data['Ts']!r}")
    return path, data


def _joint_entry(path, data, j) -> dict:
    key = f"joint{j}"
    entry = data.get(key)
    if not isinstance(entry, dict):
        raise HinfError(f"{path}: {key} is missing or not a mapping")
    return entry


def load_settings(path=None) -> dict[int, tuple[Model, Weights]]:
    """Per joint (Model, Weights) from hinf.yaml (defaults for a joint or key not given)."""
    if path is None and not default_config_path().exists():
        return default_settings()
    path, data = _read_yaml(path)
    out = {}
    defaults = default_settings()
    for j in JOINTS:
        entry = data.get(f"joint{j}")
        if entry is None:
            out[j] = defaults[j]
            continue
        if not isinstance(entry, dict):
            raise HinfError(f"{path}: joint{j} must be a mapping")
        m0, w0 = defaults[j]
        md = {**asdict(m0), **(entry.get("model") or {})}
        wdct = {**asdict(w0), **(entry.get("weights") or {})}
        try:
            out[j] = (_parse_dataclass(Model, md, f"joint{j}.model"),
                      _parse_dataclass(Weights, wdct, f"joint{j}.weights"))
        except HinfError as exc:
            raise HinfError(f"{path}: {exc}") from None
    return out


def _matrix(path, where, val, shape):
    arr = None
    try:
        arr = np.array(val, dtype=float)
    except (TypeError, ValueError):
        pass
    if arr is None or arr.dtype == object:
        raise HinfError(f"{path}: {where} must be numbers, got {val!r:.80}")
    if shape == ():
        if arr.size != 1:
            raise HinfError(f"{path}: {where} must be a scalar, got shape {arr.shape}")
        arr = arr.reshape(())
    elif arr.shape != shape:
        raise HinfError(f"{path}: {where} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise HinfError(f"{path}: {where} has non-finite entries")
    return arr


def load_controllers(path=None) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """The three stored discrete controllers as (A, B, C, D) tuples for DiscreteSISO.

    ``path`` defaults to the packaged config/hinf.yaml. Bad content raises HinfError
    naming the file, the joint and the key.
    """
    path, data = _read_yaml(path)
    out = []
    for j in JOINTS:
        entry = _joint_entry(path, data, j)
        ctl = entry.get("controller")
        if not isinstance(ctl, dict):
            raise HinfError(f"{path}: joint{j}.controller is missing or not a mapping")
        for key in ("A", "B", "C", "D"):
            if key not in ctl:
                raise HinfError(f"{path}: joint{j}.controller.{key} is missing")
        A = np.array([], dtype=float)
        try:
            A = np.array(ctl["A"], dtype=float)
        except (TypeError, ValueError):
            raise HinfError(f"{path}: joint{j}.controller.A must be a square matrix of numbers") from None
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
            raise HinfError(f"{path}: joint{j}.controller.A must be a non-empty square matrix, "
                            f"got shape {A.shape}")
        n = A.shape[0]
        A = _matrix(path, f"joint{j}.controller.A", ctl["A"], (n, n))
        B = _matrix(path, f"joint{j}.controller.B", ctl["B"], (n,))
        C = _matrix(path, f"joint{j}.controller.C", ctl["C"], (n,))
        D = float(_matrix(path, f"joint{j}.controller.D", ctl["D"], ()))
        if "order" in ctl and ctl["order"] != n:
            raise HinfError(f"{path}: joint{j}.controller.order is {ctl['order']!r} but A is {n}x{n}")
        if np.max(np.abs(np.linalg.eigvals(A))) >= 1.0:
            raise HinfError(f"{path}: joint{j}.controller.A has eigenvalues on or outside the unit "
                            "circle (the stored H-infinity controllers are stable)")
        out.append((A, B, C, D))
    return out


def _clean(v):
    """Plain python floats/lists for YAML."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return _clean(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        v = float(v)
        return v if math.isfinite(v) else (str(v))
    return v


_HEADER = """\
# H-infinity feedback controllers, one SISO per joint (docs/method.md §5.2), w = K e (e = q_r - q).
# Generated by `rrr-hinf-design` (rrr_bringup.hinf_design) - do not edit the controller
# blocks by hand: change model/weights and re-derive. Per joint:
#   model      design model (rrr_control.hinf.model.Model): delay, Pade order, pole shift, and
#              for joint 1 the torsion mode and the posture family of the robustness check
#   weights    mixed-sensitivity weights (rrr_control.hinf.model.Weights), frequencies in Hz
#   result     gamma and the DISCRETE loop L = ZOH(P) z^-2 K(z) at Ts = 1 ms: crossover,
#              bandwidth (|T| = -3 dB), margins; worst_case = over the posture family
#   controller discrete state space at Ts: x+ = A x + B e, w = C x + D e
# See docs/hinf.md.
"""


def design_to_dict(d: HinfDesign) -> dict:
    """One joint's YAML entry: model, weights, result, controller."""
    m = d.metrics
    result = dict(gamma=d.gamma, gamma_opt=d.gamma_opt, gamma_achieved=d.gamma_achieved,
                  order_full=d.order_full, order=d.order, fc_hz=m["fc_hz"], bw_hz=m["bw_hz"],
                  gm_db=m["gm_db"], gm_low_db=m["gm_low_db"], pm_deg=m["pm_deg"],
                  modulus_margin=m["modulus_margin"], s_peak_db=m["s_peak_db"],
                  delay_margin_ms=1e3 * m["delay_margin_s"], closed_loop_radius=m["rho"])
    if d.robust is not None:
        r = d.robust
        result["worst_case"] = dict(members=r["n"], closed_loop_radius=r["rho"], pm_deg=r["pm_deg"],
                                    gm_db=r["gm_db"], modulus_margin=r["modulus_margin"],
                                    s_peak_db=r["s_peak_db"], delay_margin_ms=1e3 * r["delay_margin_s"])
    ctl = dict(order=d.order, A=d.A, B=d.B, C=d.C, D=d.D)
    return _clean(dict(model=asdict(d.model), weights=asdict(d.weights), result=result,
                       controller=ctl))


def write_config(designs: list[HinfDesign], path) -> Path:
    """Write hinf.yaml (header comment + Ts + joint1..joint3)."""
    path = Path(path)
    data = {"Ts": Ts}
    for d in designs:
        data[f"joint{d.joint}"] = design_to_dict(d)
    body = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=10_000)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(_HEADER + body)
    return path


def load_results(path=None) -> dict[int, dict]:
    """Per joint the stored ``result`` block of hinf.yaml ({} where a joint has none)."""
    path, data = _read_yaml(path)
    out = {}
    for j in JOINTS:
        entry = data.get(f"joint{j}")
        res = entry.get("result") if isinstance(entry, dict) else None
        out[j] = res if isinstance(res, dict) else {}
    return out
