"""The plant's pinocchio model: the true arm (truth.py) plus the torsional base flexibility (docs/method.md §7).

``desc`` is the plant's true description (rrr_sim.truth.true_description: robot.yaml's
geometry, true inertials); the split of link 1 below is of its true inertia.

mode ``column`` (default): base_link -joint1-> rotor (motor rotor and lower column,
``motor_side_inertia`` about axis 1) -twist-> link1 (the rest of link 1) -joint2-> ... The
motor torque, the joint-1 friction and the encoder act on joint1 (the motor coordinate); a
torsion spring/damper acts on the twist coordinate. The free torsion mode's inertia on the
link side includes links 2 and 3, so the mode moves with q2, q3.

mode ``base``: base_link -twist-> base (stator, ``base_inertia``) -joint1-> link1 -> ...,
the spring to the ground. Motor torque is internal to the arm, so with the motors free the
mode is the base alone (posture independent); kept as the textbook alternative.

Without flexibility the model is exactly ``pin.buildModelFromXML(urdf(desc, load))``; with it,
its rigid limit is that model.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from rrr_kinematics.description import RobotDescription, urdf

from .plant_config import PlantConfigError


@dataclass
class PlantModel:
    model: pin.Model
    nv: int
    enc: tuple[int, int, int]       # velocity/config index of joints 1..3 (motor coordinates)
    twist: int | None               # index of the flexible coordinate (None: rigid)
    stiffness: float = 0.0          # [N·m/rad]
    damping: float = 0.0            # [N·m·s/rad]

    def full_q(self, q_enc, twist: float = 0.0) -> np.ndarray:
        """Configuration vector from the three motor angles and the twist angle."""
        x = np.zeros(self.nv)
        x[list(self.enc)] = q_enc
        if self.twist is not None:
            x[self.twist] = twist
        return x

    def link_angles(self, x) -> np.ndarray:
        """True link angles: joint 1 = motor (relative) angle + twist; joints 2, 3 as is."""
        out = np.asarray(x, dtype=float)[list(self.enc)].copy()
        if self.twist is not None:
            out[0] += x[self.twist]
        return out


def _rigid(desc: RobotDescription, load: str) -> pin.Model:
    return pin.buildModelFromXML(urdf(desc, load))


def _flexible(desc: RobotDescription, load: str, mode: str, inertia: float) -> pin.Model:
    m3 = _rigid(desc, load)
    m = pin.Model()
    m.name = m3.name + "_flex_" + mode
    m.gravity = m3.gravity
    one = pin.SE3.Identity()
    rz = pin.JointModelRZ
    if mode == "column":
        j1 = m.addJoint(0, rz(), m3.jointPlacements[1], "joint1")
        m.appendBodyToJoint(j1, pin.Inertia(0.0, np.zeros(3), np.diag([0.0, 0.0, inertia])), one)
        jt = m.addJoint(j1, rz(), one, "twist1")
        i1 = m3.inertias[1]
        rest = i1.inertia.copy()
        rest[2, 2] -= inertia
        ev = np.linalg.eigvalsh(rest)  # principal moments: >= 0 and triangle inequalities
        if ev.min() < -1e-12 or 2 * ev.max() > ev.sum() + 1e-12:
            raise PlantConfigError(
                f"flexibility.motor_side_inertia = {inertia:g} exceeds what link 1's inertia "
                f"about its axis ({i1.inertia[2, 2]:g} kg·m² at the com) can give up")
        m.appendBodyToJoint(jt, pin.Inertia(i1.mass, i1.lever, rest), one)
        parent = jt
    else:  # base
        jt = m.addJoint(0, rz(), one, "base_twist")
        m.appendBodyToJoint(jt, pin.Inertia(0.0, np.zeros(3), np.diag([0.0, 0.0, inertia])), one)
        j1 = m.addJoint(jt, m3.joints[1], m3.jointPlacements[1], "joint1")
        m.appendBodyToJoint(j1, m3.inertias[1], one)
        parent = j1
    for i in (2, 3):
        j = m.addJoint(parent, m3.joints[i], m3.jointPlacements[i], m3.names[i])
        m.appendBodyToJoint(j, m3.inertias[i], one)
        parent = j
    return m


def build_plant_model(desc: RobotDescription, load: str, cfg) -> PlantModel:
    """The plant model for a load case; the spring from the reference posture and load."""
    if not cfg.effect("flexibility"):
        return PlantModel(_rigid(desc, load), 3, (0, 1, 2), None)
    fl = cfg.flexibility
    inertia = fl.motor_side_inertia if fl.mode == "column" else fl.base_inertia
    enc, twist = ((0, 2, 3), 1) if fl.mode == "column" else ((1, 2, 3), 0)
    # spring: the free (motor torques zero) undamped mode is at frequency_hz in the reference
    # posture and load. K = k e e^T is rank one, so omega^2 = k * Minv[twist, twist].
    ref = _flexible(desc, fl.reference_load, fl.mode, inertia)
    pm_ref = PlantModel(ref, 4, enc, twist)
    minv = pin.computeMinverse(ref, ref.createData(), pm_ref.full_q(fl.reference_q))
    minv_tt = float(minv[twist, twist])
    omega = 2 * math.pi * fl.frequency_hz
    k = omega**2 / minv_tt
    c = 2 * fl.damping_ratio * omega / minv_tt  # 2 zeta omega m_modal, m_modal = 1/Minv_tt
    model = _flexible(desc, load, fl.mode, inertia)
    return PlantModel(model, 4, enc, twist, k, c)
