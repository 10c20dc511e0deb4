"""Exceptions of the kinematics core (docs/method.md §2.4): every bad input names what and where.

All are ``ValueError`` subclasses. ``KinematicsError`` carries

- ``sample``: index of the first offending sample of a trajectory (``None`` for a single
  point or when the whole call is malformed),
- ``position``: the tip position (x, y, z) of that sample as a tuple (``None`` if unknown),
- ``condition``: a short, stable identifier of what is wrong (see the ``CONDITION``
  attribute of each subclass and the constants below).
"""
from __future__ import annotations

# condition identifiers (stable: callers and tests may compare them)
NON_FINITE = "non_finite"                # NaN or Inf in p, pd or pdd
INSIDE_CYLINDER = "inside_cylinder"      # x² + y² < o²: no real rho
BEYOND_REACH = "beyond_reach"            # |(rho, z - d1)| > a2 + a3 - reach margin (K too big)
INSIDE_REACH = "inside_reach"            # |(rho, z - d1)| < |a2 - a3| + reach margin (K too small)
ELBOW_SINGULAR = "elbow_singular"        # |sin q3| below its margin (stretched / folded)
AXIS_SINGULAR = "axis_singular"          # |rho| below its margin (tip near the joint-1 axis line)
BAD_INPUT = "bad_input"                  # wrong shape, unknown branch name, bad margins


def _fmt_position(position) -> str:
    return "(" + ", ".join(f"{float(v):.6g}" for v in position) + ")"


class KinematicsError(ValueError):
    """A tip position (or a call) the kinematics cannot handle."""

    CONDITION = ""

    def __init__(self, message: str, *, sample: int | None = None, position=None,
                 condition: str | None = None):
        self.sample = None if sample is None else int(sample)
        self.position = None if position is None else tuple(float(v) for v in position)
        self.condition = condition or self.CONDITION
        self.detail = message
        where = f"sample {self.sample}: " if self.sample is not None else ""
        super().__init__(where + message)

    @classmethod
    def at(cls, what: str, *, sample: int | None, position, condition: str | None = None):
        """Build the error for a tip position: ``"sample k: tip position (x, y, z) <what>"``."""
        return cls(f"tip position {_fmt_position(position)} {what}", sample=sample,
                   position=position, condition=condition)


class InputError(KinematicsError):
    """The call is malformed: wrong array shape, unknown branch name, bad margins."""

    CONDITION = BAD_INPUT


class UnreachableError(KinematicsError):
    """No inverse kinematics exists: inside the r_min = o cylinder or beyond the reach sphere."""

    CONDITION = BEYOND_REACH


class SingularityError(KinematicsError):
    """Reachable, but the Jacobian is (nearly) singular: |sin q3| or |rho| below the margins."""

    CONDITION = ELBOW_SINGULAR


class NonFiniteError(KinematicsError):
    """NaN or Inf in the input."""

    CONDITION = NON_FINITE
