"""Declare, read and validate a node's parameters from one spec table.

Each node lists its parameters as :class:`Param` (name, default, description, rule); the
default fixes the type. :func:`declare` declares them all with a ParameterDescriptor
(description + rule text, read-only: parameters are read once at start-up), reads the
values (parameter file / ``--ros-args -p`` overrides first) and validates them. A bad
value raises :class:`ParameterError` naming the parameter and the rule, e.g.
``parameter 'seed' must be >= 0, got -1``; :func:`rrr_common.node.run` turns that into a
one-line message and exit code 2.

Also caught: a wrong type (``parameter 'seed' must be an integer, got 'abc' (string)``;
an integer where a float is expected is accepted) and a parameter in the file that no
node declares (``unknown parameter 'comand_timeout'``: typos do not pass silently).
"""
from __future__ import annotations

import array
import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any, Callable

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.parameter import Parameter


class ParameterError(ValueError):
    """A node parameter is invalid; the message names the parameter and the rule."""

    def __init__(self, name: str, problem: str):
        self.name = name
        super().__init__(f"parameter '{name}' {problem}")


# A rule: (text shown in the descriptor and in errors, predicate on the value).
Rule = tuple[str, Callable[[Any], bool]]


def at_least(lo: float) -> Rule:
    return (f"must be >= {lo:g}", lambda v: v >= lo)


def greater_than(lo: float) -> Rule:
    return (f"must be > {lo:g}", lambda v: v > lo)


def in_range(lo: float, hi: float) -> Rule:
    return (f"must be in [{lo:g}, {hi:g}]", lambda v: lo <= v <= hi)


def one_of(*choices) -> Rule:
    return ("must be one of " + ", ".join(repr(c) for c in choices), lambda v: v in choices)


def length(n: int) -> Rule:
    return (f"must have {n} values", lambda v: len(v) == n)


@dataclass(frozen=True)
class Param:
    """One parameter: the default's Python type is the parameter type (bool, int, float,
    str, or a list of one of them; an empty list needs ``type``)."""

    name: str
    default: Any
    description: str
    rule: Rule | None = None
    type: Parameter.Type | None = None  # only needed for an empty list default


_TYPE_WORDS = {
    Parameter.Type.BOOL: "a boolean", Parameter.Type.INTEGER: "an integer",
    Parameter.Type.DOUBLE: "a number", Parameter.Type.STRING: "a string",
    Parameter.Type.BOOL_ARRAY: "a list of booleans",
    Parameter.Type.INTEGER_ARRAY: "a list of integers",
    Parameter.Type.DOUBLE_ARRAY: "a list of numbers",
    Parameter.Type.STRING_ARRAY: "a list of strings",
}
_TYPE_NAMES = {
    Parameter.Type.BOOL: "boolean", Parameter.Type.INTEGER: "integer",
    Parameter.Type.DOUBLE: "double", Parameter.Type.STRING: "string",
    Parameter.Type.BOOL_ARRAY: "boolean list", Parameter.Type.INTEGER_ARRAY: "integer list",
    Parameter.Type.DOUBLE_ARRAY: "double list", Parameter.Type.STRING_ARRAY: "string list",
    Parameter.Type.BYTE_ARRAY: "byte list", Parameter.Type.NOT_SET: "not set",
}
# parameters rclpy itself accepts on every node
_BUILTIN = ("use_sim_time", "start_type_description_service")


def _ptype(p: Param) -> Parameter.Type:
    return p.type or Parameter.Type.from_parameter_value(p.default)


def _coerce(p: Param, ptype: Parameter.Type, value: Any) -> Any:
    """The override value converted to the declared type, or ParameterError."""
    vtype = Parameter.Type.from_parameter_value(value)
    if vtype == ptype:
        return value
    if ptype == Parameter.Type.DOUBLE and vtype == Parameter.Type.INTEGER:
        return float(value)
    if ptype == Parameter.Type.DOUBLE_ARRAY and vtype == Parameter.Type.INTEGER_ARRAY:
        return [float(v) for v in value]
    raise ParameterError(p.name, f"must be {_TYPE_WORDS.get(ptype, ptype.name)}, got "
                         f"{value!r} ({_TYPE_NAMES.get(vtype, vtype.name)})")


def check_value(p: Param, value: Any) -> Any:
    """``value`` of parameter ``p`` (declared type already), checked: finite, p's rule;
    ParameterError otherwise. Lists come back as lists."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ParameterError(p.name, f"must be finite, got {value!r}")
    if isinstance(value, (list, tuple, array.array)):
        value = list(value)
        if any(isinstance(v, float) and not math.isfinite(v) for v in value):
            raise ParameterError(p.name, f"must be finite, got {value!r}")
    if p.rule is not None:
        ok = False
        try:
            ok = bool(p.rule[1](value))
        except (TypeError, ValueError):
            pass
        if not ok:
            raise ParameterError(p.name, f"{p.rule[0]}, got {value!r}")
    return value


def declare(node, specs: list[Param] | tuple[Param, ...], check_unknown: bool = True,
            writable=frozenset()) -> SimpleNamespace:
    """Declare ``specs`` on ``node``, validate, and return the values as attributes.
    Every parameter is read-only except those named in ``writable`` (the node then checks
    changes itself, e.g. with :func:`check_value` in an on-set-parameters callback)."""
    overrides = dict(getattr(node, "_parameter_overrides", {}))  # rclpy keeps no public getter
    values = {}
    for p in specs:
        ptype = _ptype(p)
        rule_text = f" ({p.rule[0]})" if p.rule else ""
        descriptor = ParameterDescriptor(
            name=p.name, type=ptype.value, read_only=p.name not in writable,
            description=p.description + rule_text)
        has = p.name in overrides
        override = overrides[p.name].value if has else None
        try:
            if isinstance(p.default, (list, tuple)) and not p.default:
                # rclpy cannot declare an empty list with a type; `[]` in a parameter file
                # arrives as "not set". Declare by type, treat not set as [].
                if override is not None:
                    _coerce(p, ptype, override)
                value = node.declare_parameter(p.name, ptype, descriptor).value
                value = [] if value is None else value
            else:
                default = _coerce(p, ptype, override) if has else p.default
                value = node.declare_parameter(p.name, default, descriptor,
                                               ignore_override=True).value
        except InvalidParameterTypeException as ex:  # normally caught by _coerce already
            raise ParameterError(p.name, f"has the wrong type: {ex}") from None
        values[p.name] = check_value(p, value)
    if check_unknown:
        known = set(values) | set(_BUILTIN)
        unknown = sorted(n for n in overrides
                         if n not in known and not n.startswith("qos_overrides."))
        if unknown:
            raise ParameterError(unknown[0], "is unknown to this node (known: "
                                 + ", ".join(sorted(values)) + ")")
    return SimpleNamespace(**values)
