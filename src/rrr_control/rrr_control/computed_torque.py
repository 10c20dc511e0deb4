"""Computed-torque control (feedback linearisation, docs/method.md §5.1).

    τ = D̄(q)(q̈_r + w + u_ilc) + C̄(q, q̇) q̇ + ḡ(q) + τ̄_f(q̇) = R(q, q̇, v) p̄,   v = q̈_r + w + u_ilc

The model is linear in the base parameters (docs/method.md §4.2), so the inverse model is the
base regressor evaluated at the outer-loop acceleration v, times the model parameters
p̄: the identified ones of the controller's load by default (:func:`resolve_model`: the
words ``identified``, ``nominal``, ``plant_truth`` or a YAML file). q and q̇ come from the
Kalman estimator (encoders give quantised angles only).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from rrr_common.paths import config_path
from rrr_common.protocol import LOAD_CASES
from rrr_kinematics.description import read_yaml

from .estimator import JointKalman


class ModelError(ValueError):
    """Bad model-parameter file or values; the message names the file and the key."""


MODEL_WORDS = ("identified", "nominal", "plant_truth")
"""The words of controller_node.model_params besides a path (:func:`resolve_model`)."""
MODEL_SOURCES = MODEL_WORDS
"""A model file's optional ``source``: one of these or the path it came from."""


def identified_model_path(load: str) -> Path:
    """The packaged identified model of ``load``: rrr_control/config/model_identified_<load>.yaml
    (written by ``rrr-identify --load <load> --write-packaged``)."""
    if load not in LOAD_CASES:
        raise ModelError(f"load {load!r} is not one of {list(LOAD_CASES)}")
    return config_path("rrr_control", f"model_identified_{load}.yaml", must_exist=False)


def resolve_model(regressor, spec: str, load: str) -> tuple[np.ndarray, str]:
    """The base parameters p̄ (m,) named by controller_node.model_params ``spec`` for the
    controller's load case ``load``, and a one-line description (word, file, load):

    - ``identified``: the packaged :func:`identified_model_path` of ``load``;
    - ``nominal``: robot.yaml's physical values (``regressor.base_params(load=load)``);
    - ``plant_truth``: ``rrr_sim.truth.true_base_params`` of the packaged plant config
      (the simulated plant's true inertials and friction: for evaluation only, a real
      robot has no such file);
    - anything else: a model file (:func:`load_model_params`, its ``load`` must be ``load``).
    """
    if load not in LOAD_CASES:
        raise ModelError(f"load {load!r} is not one of {list(LOAD_CASES)}")
    if spec == "nominal":
        return regressor.base_params(load=load), f"nominal (robot.yaml's values), load {load}"
    if spec == "plant_truth":
        from rrr_sim.truth import true_base_params  # evaluation only (lazy: rrr_sim's truth)
        p = np.asarray(true_base_params(regressor, None, load), dtype=float)
        if p.shape != (regressor.m,) or not np.all(np.isfinite(p)):
            raise ModelError(f"plant_truth: rrr_sim.truth.true_base_params gave {p.shape} "
                             f"values (need {regressor.m} finite ones)")
        return p, f"plant_truth (the packaged plant config's true parameters), load {load}"
    if not spec:
        raise ModelError(f"is empty: give one of {list(MODEL_WORDS)} or a model file")
    path = identified_model_path(load) if spec == "identified" else Path(spec)
    p = load_model_params(regressor, path, load)
    src = read_model_info(path).get("source", "")
    word = "identified" if spec == "identified" else "file"
    return p, f"{word} {path} (source {src or '?'}), load {load}"


def read_model_info(path: str | Path) -> dict:
    """The optional ``load``, ``source``, ``note`` of a model file ({} for a bad file)."""
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError):
        return {}
    if not isinstance(doc, dict):
        return {}
    return {k: doc[k] for k in ("load", "source", "note") if doc.get(k) is not None}


def load_model_params(regressor, path: str | Path | None = None, load: str | None = None) -> np.ndarray:
    """Base parameters p̄ (m,) for the computed torque.

    ``path`` None or "": the physical parameters of robot.yaml (load case ``load``).
    Otherwise a YAML file ``base_parameters: {name: value, ...}`` keyed by the
    regressor's base-combination names (as written by the identification), all m present;
    optional ``load`` (the load case it models: refused if ``load`` is given and differs),
    ``source`` (identified | nominal | plant_truth | a path) and ``note``.
    """
    if not path:
        return regressor.base_params(load=load)
    path = Path(path)
    doc = read_yaml(path, "model parameters", ModelError)
    if not isinstance(doc, dict) or not isinstance(doc.get("base_parameters"), dict):
        raise ModelError(f"{path}: needs a mapping 'base_parameters: {{name: value}}'")
    file_load = doc.get("load")
    if file_load is not None:
        if file_load not in LOAD_CASES:
            raise ModelError(f"{path}: load = {file_load!r} is not one of {list(LOAD_CASES)}")
        if load is not None and file_load != load:
            raise ModelError(f"{path}: the file models load {file_load!r}, the controller's "
                             f"load is {load!r} (set controller_node.load or choose the file "
                             f"of that load)")
    for key in ("source", "note"):
        if doc.get(key) is not None and not isinstance(doc[key], str):
            raise ModelError(f"{path}: {key} must be text, got {doc[key]!r}")
    given = doc["base_parameters"]
    missing = [n for n in regressor.names if n not in given]
    extra = [n for n in given if n not in regressor.names]
    if missing or extra:
        raise ModelError(f"{path}: base_parameters must name exactly the {regressor.m} base "
                         f"combinations; missing {missing}, unknown {extra}")
    p = np.empty(regressor.m)
    for i, n in enumerate(regressor.names):
        try:
            p[i] = float(given[n])
        except (TypeError, ValueError):
            raise ModelError(f"{path}: base_parameters['{n}'] is not a number: {given[n]!r}") from None
        if not np.isfinite(p[i]):
            raise ModelError(f"{path}: base_parameters['{n}'] is not finite")
    problem = mass_matrix_problem(regressor, p)
    if problem:
        raise ModelError(f"{path}: {problem}")
    return p


MASS_MATRIX_GRID = 16
"""(q2, q3) grid points per joint over [-π, π) on which :func:`mass_matrix_problem` checks
D̄(q) (q1 does not change it)."""


def mass_matrix_problem(regressor, p, n_grid: int = MASS_MATRIX_GRID) -> str | None:
    """None if the model's mass matrix D̄(q) = [R(q, 0, e_j) − R(q, 0, 0)] p is symmetric
    positive definite at every (q2, q3) of an n_grid² grid, else what is wrong and where.
    An identified p can fit the trials' torques and still have a negative inertia (a weakly
    excited combination absorbing unmodelled torque): the computed torque would then
    multiply its feedback by a matrix with a negative eigenvalue and drive that direction
    unstable, so such a model is refused before any torque is computed."""
    p = np.asarray(p, dtype=float)
    a = np.linspace(-np.pi, np.pi, n_grid, endpoint=False)
    zero, eye = np.zeros(3), np.eye(3)
    worst = (np.inf, None)
    for q2 in a:
        for q3 in a:
            q = np.array([0.0, q2, q3])
            t0 = regressor.R(q, zero, zero) @ p
            D = np.column_stack([regressor.R(q, zero, eye[j]) @ p - t0 for j in range(3)])
            lam = float(np.linalg.eigvalsh(0.5 * (D + D.T)).min())
            if lam < worst[0]:
                worst = (lam, q)
    lam, q = worst
    if lam > 0:
        return None
    return (f"the mass matrix D(q) of these parameters is not positive definite: smallest "
            f"eigenvalue {lam:.4g} kg·m² at q = [{q[0]:.3f}, {q[1]:.3f}, {q[2]:.3f}] rad "
            f"(a physically impossible model; the computed torque would be unstable)")


def save_model_params(path: str | Path, regressor, p, note: str = "", load: str | None = None,
                      source: str | None = None) -> None:
    """Write p̄ in the format ``load_model_params`` reads (``load``, ``source``: optional)."""
    if load is not None and load not in LOAD_CASES:
        raise ModelError(f"load {load!r} is not one of {list(LOAD_CASES)}")
    p = np.asarray(p, dtype=float)
    if p.shape != (regressor.m,) or not np.all(np.isfinite(p)):
        raise ModelError(f"{path}: need {regressor.m} finite base parameters, got {p.shape}")
    doc = {"note": note}
    if load is not None:
        doc["load"] = load
    if source is not None:
        doc["source"] = str(source)
    doc["base_parameters"] = {n: float(v) for n, v in zip(regressor.names, p)}
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False, allow_unicode=True))


FRICTION_SPEEDS = ("estimate", "reference")
"""Whose speed's sign the computed torque's Coulomb term f̄_c sign(·) takes
(controller_node.pd_friction_speed, hinf_friction_speed): ``estimate`` the Kalman estimate q̂̇
(docs/method.md §5.1's τ̄_f(q̂̇)), ``reference`` the reference q̇_r where it moves (a friction
feedforward: it does not flip with the estimate's noise while a joint crawls or reverses)
and the estimate where the reference rests (a held posture, e.g. the FRF trials)."""


DEFAULT_FRICTION_SPEED = {"pd": "reference", "hinf": "estimate"}
"""controller_node's pd_friction_speed and hinf_friction_speed defaults, by feedback name
(docs/method.md §5.1: measured better for each law)."""

class ComputedTorque:
    """Per-sample computed-torque controller.

    ``step(y, ref, u_ilc)``: y encoder angles (3,) (already calibrated to absolute
    angles), ref = [q_r, qd_r, qdd_r] (9,), u_ilc (3,) or None → τ (3,) saturated at
    tau_max. After a step, ``e`` (q_r − y), ``q_hat``, ``qd_hat``, ``v`` and
    ``saturated`` describe the sample.
    """

    def __init__(self, regressor, p, feedback, estimator: JointKalman, tau_max,
                 friction_speed: str = "estimate"):
        if friction_speed not in FRICTION_SPEEDS:
            raise ModelError(f"friction_speed {friction_speed!r} is not one of "
                             f"{list(FRICTION_SPEEDS)}")
        self.reg = regressor
        self.friction_speed = friction_speed
        self.p = np.asarray(p, dtype=float)
        if self.p.shape != (regressor.m,):
            raise ModelError(f"model parameters must have {regressor.m} values, got {self.p.shape}")
        self.feedback = feedback
        self.est = estimator
        self.tau_max = np.broadcast_to(np.asarray(tau_max, dtype=float), (3,)).copy()
        if not np.all(self.tau_max > 0):
            raise ModelError(f"tau_max must be > 0 per joint, got {self.tau_max}")
        self._tmax = self.tau_max.tolist()
        # the model's Coulomb levels f̄_c (for friction_speed = reference)
        self._f_c = np.array([self.p[regressor.names.index(f"fc{j}")] for j in (1, 2, 3)])
        self.e = np.zeros(3)
        self.v = np.zeros(3)
        self.q_hat = np.zeros(3)
        self.qd_hat = np.zeros(3)
        self.saturated = False

    def reset(self, q0=None, qd0=None) -> None:
        self.est.reset(q0, qd0)
        self.feedback.reset()

    def step(self, y, ref, u_ilc=None) -> np.ndarray:
        # per-sample critical path (controller_node): the saturation is done on Python
        # floats (np.clip + np.any cost ~6 µs for 3 values, this ~1 µs)
        q, qd = self.est.update(y)
        q_r, qd_r, qdd_r = ref[0:3], ref[3:6], ref[6:9]
        e_hat = q_r - q
        w = self.feedback.step(e_hat, qd_r - qd)
        v = qdd_r + w
        if u_ilc is not None:
            v += u_ilc
        self.est.push(v)
        tau = self.reg.R(q, qd, v) @ self.p
        if self.friction_speed == "reference":
            # the model's Coulomb torque from the reference speed's sign where the reference
            # moves; where it rests (q̇_r = 0), the estimate's as with ``estimate``
            s = np.sign(qd_r)
            moving = s != 0
            if moving.any():
                tau = tau + self._f_c * np.where(moving, s - np.sign(qd), 0.0)
        t0, t1, t2 = tau.tolist()
        m0, m1, m2 = self._tmax
        if -m0 <= t0 <= m0 and -m1 <= t1 <= m1 and -m2 <= t2 <= m2:
            self.saturated = False
            clipped = tau
        else:
            self.saturated = True
            clipped = np.clip(tau, -self.tau_max, self.tau_max)
        self.e = q_r - np.asarray(y, dtype=float)
        self.v = v
        self.q_hat, self.qd_hat = q, qd
        return clipped
