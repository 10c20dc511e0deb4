"""The simulated plant's true inertial parameters (docs/method.md §7.1). ROS-free.

robot.yaml holds the *nominal* model: the values a CAD model and datasheets give, which is
what the controller knows. The plant is a robot built from it with the usual errors: each
part of each link deviates by the fixed amounts of plant.yaml's ``truth`` section,

    mass     = mass_nominal * mass_factor
    com      = com_nominal + com_shift                                [m, link frame]
    inertia  = diag(inertia_factor) applied to ixx, iyy, izz, plus inertia_products added
               to ixy, ixz, iyz                                       [kg·m², about the com]

so the plant's rigid body (plant_model.py) is built from :func:`true_description`, and an
identification can be scored against :func:`true_base_params`. Only evaluation reads these
functions: controllers and learning laws see encoders and commanded torques, never the truth.

A deviation of mass_factor 1, com_shift 0, inertia_factor 1, inertia_products 0 gives
robot.yaml's part exactly (bit-equal: x * 1.0 and x + 0.0 are exact).
"""
from __future__ import annotations

import numpy as np
from rrr_kinematics.description import Part, RobotDescription, load_description
from rrr_kinematics.dynamics import physical_params

from .plant_config import TRUTH_LINKS, PlantConfig, PlantConfigError

__all__ = ["true_description", "true_physical_params", "true_base_params", "true_part",
           "NO_DEVIATION", "nominal_truth"]

#: the deviation of a part that is exactly as robot.yaml says
NO_DEVIATION = {"mass_factor": 1.0, "com_shift": [0.0, 0.0, 0.0],
                "inertia_factor": [1.0, 1.0, 1.0], "inertia_products": [0.0, 0.0, 0.0]}


def _config(cfg: PlantConfig | None) -> PlantConfig:
    cfg = cfg if cfg is not None else PlantConfig.load()
    if not isinstance(cfg, PlantConfig):
        raise TypeError("cfg must be a PlantConfig (PlantConfig.from_dict / load) or None")
    return cfg


def true_part(part: Part, dev, where: str) -> Part:
    """``part`` (robot.yaml) with one deviation of the truth section applied; raises
    PlantConfigError naming ``where`` if the result is not a physical rigid body."""
    mass = part.mass * dev["mass_factor"]
    com = part.com + dev["com_shift"]
    inertia = part.inertia.copy()
    f = dev["inertia_factor"]
    p = dev["inertia_products"]
    inertia[0, 0] *= f[0]
    inertia[1, 1] *= f[1]
    inertia[2, 2] *= f[2]
    for (r, c), v in zip(((0, 1), (0, 2), (1, 2)), p):
        inertia[r, c] += v
        inertia[c, r] += v
    ev = np.linalg.eigvalsh(inertia)  # principal moments: > 0 and triangle inequalities
    if ev.min() <= 0.0 or 2.0 * ev.max() > ev.sum() * (1.0 + 1e-12):
        raise PlantConfigError(
            f"{where}: the true inertia of part {part.name!r} is not physical (principal "
            f"moments {np.array2string(ev, precision=4)} kg·m² must be > 0 and each <= the "
            f"sum of the other two); reduce inertia_factor / inertia_products")
    return Part(part.name, mass, com, inertia, part.loads)


def true_description(cfg: PlantConfig | None = None) -> RobotDescription:
    """robot.yaml's geometry with the plant's true inertials (and its true Coulomb f_c and
    viscous b from the friction section): the description the plant is built from.

    ``cfg``: the plant config (None: the packaged plant.yaml); its robot.description and
    robot.load choose robot.yaml and the load case. Every part of robot.yaml must have an
    entry in truth.<link>, and every entry must name a part."""
    cfg = _config(cfg)
    try:
        desc = load_description(cfg.robot.description, cfg.robot.load)
    except ValueError as exc:
        raise PlantConfigError(f"robot.description: {exc}") from None
    truth = cfg.to_dict()["truth"]
    links = []
    for link, parts in zip(TRUTH_LINKS, desc.links):
        devs = truth[link]
        names = [p.name for p in parts]
        extra = sorted(set(devs) - set(names))
        if extra:
            raise PlantConfigError(f"truth.{link}.{extra[0]} is not a part of {link} in "
                                   f"{desc.source} (parts: {names})")
        out = []
        for p in parts:
            if p.name not in devs:
                raise PlantConfigError(f"truth.{link}.{p.name} is missing (every part of "
                                       f"{desc.source} needs its true deviation)")
            d = {k: np.asarray(v, dtype=float) if isinstance(v, list) else float(v)
                 for k, v in devs[p.name].items()}
            out.append(true_part(p, d, f"truth.{link}.{p.name}"))
        links.append(tuple(out))
    return RobotDescription(**{**desc.__dict__, "links": tuple(links),
                               "f_c": np.array(cfg.friction.f_c, dtype=float),
                               "b": np.array(cfg.friction.b, dtype=float)})


def true_physical_params(cfg: PlantConfig | None = None, load: str | None = None) -> np.ndarray:
    """The plant's 36 physical parameters pi (rrr_kinematics.dynamics.PARAM_NAMES) for a load
    case (None: the plant's, robot.load or robot.yaml's): true inertials + the friction
    section's Coulomb f_c and viscous b (the Stribeck excess f_s - f_c is not in this model)."""
    desc = true_description(cfg)
    return physical_params(desc, load or desc.load)


def true_base_params(regressor, cfg: PlantConfig | None = None, load: str | None = None) -> np.ndarray:
    """The plant's true base parameters p = K_b pi_true (m,) in ``regressor``'s base
    (rrr_kinematics.regressor.BaseRegressor); ``load`` as in true_physical_params."""
    return regressor.K_b @ true_physical_params(cfg, load)


def nominal_truth(cfg: PlantConfig | None = None) -> dict:
    """A plant-config override ``{"truth": ...}`` giving every part of robot.yaml (of
    ``cfg``'s robot.description) no deviation: ``cfg.with_overrides(nominal_truth(cfg))`` is a
    plant whose rigid body is robot.yaml's model exactly (to check a design against the model
    it was made from, or to compare with the old plant)."""
    cfg = _config(cfg)
    try:
        desc = load_description(cfg.robot.description, cfg.robot.load)
    except ValueError as exc:
        raise PlantConfigError(f"robot.description: {exc}") from None
    return {"truth": {link: {p.name: {k: (list(v) if isinstance(v, list) else v)
                                      for k, v in NO_DEVIATION.items()} for p in parts}
                      for link, parts in zip(TRUTH_LINKS, desc.links)}}
