"""Node status on /diagnostics (diagnostic_msgs/DiagnosticArray), and the node clocks.

Every node keeps a status dict (the JSON of /plant/status and /controller/status, the
final status line of the others); :class:`DiagnosticsPublisher` publishes the same dict
on /diagnostics each time the node publishes its status (plant, controller), or every
:data:`PERIOD` wall seconds (homing, ik and trajectory nodes, which have no periodic
status topic), so rqt_runtime_monitor, a diagnostic aggregator or a recorder see every
node in the standard form. One DiagnosticStatus per message:

- ``name``: the node's fully qualified name (``/plant_node``, ``/ns/controller_node``:
  /diagnostics is global, like /clock, so nodes of several namespaces share it);
  ``hardware_id``: what the node stands for (the plant: ``rrr_sim``, the simulated
  robot; the others ``""``: software only).
- ``level`` by :func:`status_level`, the one rule: ERROR if the status has an active
  fault (``fault`` not null: the controller's fault of the current trial) or
  ``phase == "failed"`` (homing); else WARN if a counter of :data:`WARN_COUNTERS` is
  above 0 (a nested dict of counts: their sum), the message naming them; else OK.
  Counters count since the node started, so a node that once rejected a message stays
  WARN (as its status says).
- ``values``: :func:`flatten` of the dict: one KeyValue per leaf, nested keys joined by
  ``.`` (``rejected.joint_states.nan``), values as JSON (``3``, ``0.25``, ``true``,
  ``null``, ``"text"`` without the quotes for strings; lists as JSON arrays).

The header stamp is the node's ROS time (``node.get_clock().now()``): sim time from
/clock in lock-step, where bringup sets ``use_sim_time`` for every node, wall time in
real time. Everything that waits for something (timeouts, status periods, the plant's
watchdog) runs on :func:`steady_clock` timers instead, so a stalled /clock cannot stop
the very timeout that detects the stall (docs/architecture.md, "Clocks").

ROS-free at import (the mapping is unit-tested without rclpy); the publisher imports
diagnostic_msgs and rclpy when it is built.
"""
from __future__ import annotations

import json

OK, WARN, ERROR = 0, 1, 2
"""DiagnosticStatus levels (diagnostic_msgs: OK = 0, WARN = 1, ERROR = 2, as bytes)."""

PERIOD = 1.0
"""[s] wall between /diagnostics messages of a node without a periodic status topic."""

WARN_COUNTERS = (
    "rejected", "rejected_total", "timeouts", "late", "missed",             # plant (and others)
    "recorder_timeouts",                                                    # plant
    "faults", "ref_timeouts", "ref_missing", "refused", "abandoned",        # controller
    "late_schedule", "handover_timeouts",                                   # controller, homing
    "unseeded", "jumps", "bad_q_r",                                         # ik
    "trials_refused", "trials_rejected", "bad_pace",                        # trajectory
)
"""Counters whose value above 0 makes a status WARN (:func:`status_level`)."""


def _count(v) -> float:
    """A counter's value: a number, or the sum of a nested dict of numbers (0 otherwise)."""
    if isinstance(v, bool):
        return 0
    if isinstance(v, (int, float)):
        return v
    if isinstance(v, dict):
        return sum(_count(x) for x in v.values())
    return 0


def status_level(status: dict) -> tuple[int, str]:
    """(level, message) of a node's status dict (module doc: the rule)."""
    fault = status.get("fault")
    if fault is not None:
        text = fault.get("text") if isinstance(fault, dict) else None
        return ERROR, f"fault: {text or fault}"
    if status.get("phase") == "failed":
        return ERROR, "homing failed"
    warn = [f"{key} {_count(status[key]):g}" for key in WARN_COUNTERS
            if key in status and _count(status[key]) > 0]
    if warn:
        return WARN, ", ".join(warn)
    return OK, "ok"


def _text(v) -> str:
    """A leaf as JSON (a string as it is); numbers without json.dumps where the text is
    the same (int: str, finite float: repr, as json itself does): about 10x faster, and
    a status is flattened in a real-time loop's thread."""
    t = type(v)
    if t is str:
        return v
    if t is int:
        return str(v)
    if t is float and v - v == 0.0:
        return repr(v)
    return json.dumps(v)


def flatten(status: dict, prefix: str = "") -> list[tuple[str, str]]:
    """[(key, value), ...] of every leaf of ``status`` in order, nested keys joined by
    ``.``; an empty dict is one leaf ``{}``."""
    out: list[tuple[str, str]] = []
    for key, v in status.items():
        name = f"{prefix}{key}"
        if isinstance(v, dict) and v:
            out.extend(flatten(v, name + "."))
        else:
            out.append((name, _text(v)))
    return out


def diagnostic_fields(name: str, hardware_id: str, status: dict) -> dict:
    """The fields of a DiagnosticStatus for ``status`` (ROS-free: the message is built
    from this by :class:`DiagnosticsPublisher`)."""
    level, message = status_level(status)
    return {"level": level, "name": name, "message": message, "hardware_id": hardware_id,
            "values": flatten(status)}


def steady_clock():
    """An rclpy steady clock for timers that must run whatever /clock does (timeouts,
    status periods): ``node.create_timer(period, cb, clock=steady_clock())``."""
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


class DiagnosticsPublisher:
    """Publishes a node's status dict on /diagnostics (module doc); ``every`` > 0: also
    a steady-clock timer that publishes ``status()`` every ``every`` wall seconds."""

    def __init__(self, node, hardware_id: str = "", status=None, every: float = 0.0):
        from rrr_common import topics as T
        from rrr_common.node import publisher

        self.node = node
        self.name = node.get_fully_qualified_name()
        self.hardware_id = hardware_id
        self.pub = publisher(node, T.DIAGNOSTICS)
        self.timer = None
        if every > 0.0 and status is not None:
            self.timer = node.create_timer(every, lambda: self.publish(status()),
                                           clock=steady_clock())

    def message(self, status: dict):
        """The DiagnosticArray of ``status``, stamped with the node's ROS time."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        f = diagnostic_fields(self.name, self.hardware_id, status)
        st = DiagnosticStatus(level=bytes([f["level"]]), name=f["name"], message=f["message"],
                              hardware_id=f["hardware_id"],
                              values=[KeyValue(key=k, value=v) for k, v in f["values"]])
        msg = DiagnosticArray(status=[st])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        return msg

    def serialized(self, status: dict) -> bytes:
        """The CDR bytes of :meth:`message` (rrr_common.cdr.diagnostic_array: the same
        message, built in about a tenth of the time; nodes publish it from a 1 kHz
        loop's thread)."""
        from rrr_common.cdr import diagnostic_array

        f = diagnostic_fields(self.name, self.hardware_id, status)
        sec, nanosec = self.node.get_clock().now().seconds_nanoseconds()
        return diagnostic_array(sec, nanosec, "", [(f["level"], f["name"], f["message"],
                                                    f["hardware_id"], f["values"])])

    def publish(self, status: dict) -> None:
        if self.node.context.ok():
            self.pub.publish(self.serialized(status))
