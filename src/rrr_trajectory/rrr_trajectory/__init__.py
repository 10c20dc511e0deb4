"""Trajectories: start-up segment, circles, writing task (tip space), and the exciting
trajectory of identification (joint space, docs/method.md §4.4, ``exciting``).

Core API (ROS-free): ``make_plan(cfg) -> Plan`` builds a validated trial from a config dict
(the keys of config/trajectory.yaml); ``Circle``, ``Writing`` (tip paths), ``Line`` and
``JointMove`` (start-up segments) each have ``duration``, ``sample(t) -> (9,)`` and
``evaluate(t) -> (N, 9)``. Errors: ``TrajectoryError`` (a ``ValueError``); kinematics
errors of ``rrr_kinematics`` propagate with the sample and time in the message.
"""
from .circle import Circle
from .errors import TrajectoryError
from .plan import (ExcitingPlan, Limits, Plan, PlanCheck, StaticPlan, default_config_path, joint_reference,
                   load_config, make_path, make_plan, merge_config)
from .profiles import JointMove, Line, cycloidal, quintic
from .writing import Writing, text_strokes

__all__ = ["Circle", "ExcitingPlan", "JointMove", "Limits", "Line", "Plan", "PlanCheck", "StaticPlan", "TrajectoryError",
           "Writing", "cycloidal", "default_config_path", "joint_reference", "load_config", "make_path",
           "make_plan", "merge_config", "quintic", "text_strokes"]
