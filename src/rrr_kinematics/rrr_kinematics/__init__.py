"""Robot description (DH table, URDF, inertials), closed-form kinematics and pinocchio dynamics of the RRR arm.

The package namespace re-exports the light, numpy-only API (description, kinematics,
errors). The pinocchio dynamics live in ``rrr_kinematics.dynamics``: import it explicitly.
"""
from .description import (DescriptionError, RobotDescription, default_description_path,
                          load_description, urdf)
from .errors import (InputError, KinematicsError, NonFiniteError, SingularityError,
                     UnreachableError)
from .kinematics import (ELBOWS, NO_MARGINS, WAISTS, IKSolver, Kinematics, Margins,
                         default_kinematics, forward, inverse, jacobian, jacobian_dot,
                         tip_to_joint)

__all__ = [
    "DescriptionError", "RobotDescription", "default_description_path", "load_description", "urdf",
    "KinematicsError", "InputError", "UnreachableError", "SingularityError", "NonFiniteError",
    "Margins", "NO_MARGINS", "ELBOWS", "WAISTS", "Kinematics", "IKSolver", "default_kinematics",
    "forward", "inverse", "jacobian", "jacobian_dot", "tip_to_joint",
]
