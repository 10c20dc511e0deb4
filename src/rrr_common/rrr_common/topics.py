"""Topic names, message types and field layouts of the RRR node graph: the one place.

Every node takes its topics from here, never from a string literal, so a rename is one
edit. docs/interfaces.md describes each topic (publisher, subscribers, rate, QoS) and the
lock-step protocol; keep the two in step.

Sample-indexed everything (docs/architecture.md): every 1 kHz message carries its sample
index ``k`` (t_k = k·Ts): a JointState in ``header.stamp`` (exactly k·1 ms, see
:func:`rrr_common.msgs.k_to_stamp`), a Float64MultiArray in ``data[0]``.
"""
from __future__ import annotations

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from rrr_common import qos as _qos
# the shared constants (their home is the ROS-free rrr_common.protocol), re-exported here
from rrr_common.protocol import (FEEDBACK_IDS, FEEDBACK_NAMES, JOINT_NAMES,  # noqa: F401
                                 LOAD_CASES, OWNER_CONTROLLER, OWNER_HOMING, OWNER_NAMES,
                                 OWNER_NONE, Ts)


@dataclass(frozen=True)
class Topic:
    """One topic: its name, message type, QoS profile and (for arrays) the field labels.

    ``fields`` are the labels of ``Float64MultiArray.data`` in order (``k`` first); they
    are also written, comma-joined, into ``layout.dim[0].label`` of every message so a
    recorded bag documents itself. Empty for non-array types.
    """

    name: str
    type: type
    qos: object
    fields: tuple[str, ...] = ()
    description: str = ""
    global_name: bool = False  # True: never namespaced (/clock)

    @property
    def ros_name(self) -> str:
        """The name nodes create the topic with: relative ("joint_states"), so it resolves
        to ``name`` in the root namespace and moves with ``--ros-args -r __ns:=/x``
        (tests run each graph in its own namespace); /clock stays global."""
        return self.name if self.global_name else self.name.lstrip("/")

    @property
    def size(self) -> int:
        return len(self.fields)

    @property
    def label(self) -> str:
        return ",".join(self.fields)


def _j(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}{i}" for i in (1, 2, 3))


# --- published by the plant (rrr_sim/plant_node) ---------------------------------------
CLOCK = Topic("/clock", Clock, _qos.CLOCK, global_name=True,
              description="simulated time t_k = k·Ts (lock-step mode only)")
JOINT_STATES = Topic("/joint_states", JointState, _qos.STREAM,
                     description="measured joints of sample k: position = encoder angle q, "
                                 "velocity = encoder backward difference, effort = applied tau")
HOMING_SENSORS = Topic("/homing_sensors", Float64MultiArray, _qos.STREAM,
                       fields=("k", *_j("sensor"), *_j("z_pulse"), *_j("z_latch")),
                       description="homing sensors and Z-pulses (0/1), latched Z-pulse "
                                   "encoder angle (NaN before the first pulse)")
JOINT_STATES_TRUE = Topic("/sim/joint_states_true", JointState, _qos.STREAM,
                          description="simulator ground truth: true q, qd, applied tau")
TIP_TRUE = Topic("/sim/tip_true", Float64MultiArray, _qos.STREAM, fields=("k", "x", "y", "z"),
                 description="simulator ground truth: tip position incl. link deflection")
PLANT_STATUS = Topic("/plant/status", String, _qos.STATUS,
                     description="JSON diagnostic counters of the plant, about 10 Hz wall")

# --- consumed by the plant ---------------------------------------------------------------
TAU = Topic("/tau", Float64MultiArray, _qos.COMMAND, fields=("k", *_j("tau")),
            description="joint torque command for sample k [N·m]")

# --- references, errors, the trial protocol (docs/interfaces.md, "Reference, error and
# trial-protocol topics"): published by trajectory_node, ik_node, controller_node,
# homing_node and the trial runner (/tau_ff: rrr-identify's runner; /u_ilc: the runner of
# a learning or FRF session, ilc_node, rrr-learn, rrr-frf) ---
P_R = Topic("/p_r", Float64MultiArray, _qos.STREAM,
            fields=("k", "x", "y", "z", "xd", "yd", "zd", "xdd", "ydd", "zdd", "ik"),
            description="tip reference p_r, pd_r, pdd_r of sample k (trajectory_node); ik = 1: "
                        "ik_node turns it into /q_r, 0: joint-space start-up sample (tip held, "
                        "trajectory_node publishes /q_r itself)")
Q_R = Topic("/q_r", Float64MultiArray, _qos.STREAM,
            fields=("k", *_j("q"), *_j("qd"), *_j("qdd")),
            description="joint reference q_r, qd_r, qdd_r of sample k (ik_node; trajectory_node "
                        "for joint-space start-up samples)")
E = Topic("/e", Float64MultiArray, _qos.STREAM, fields=("k", *_j("e")),
          description="joint error e = q_r - q of sample k (controller_node)")
U_ILC = Topic("/u_ilc", Float64MultiArray, _qos.TRIAL,
              description="ILC feedforward of a whole trial, (N, 3) row-major; layout dim[0] "
                          "'k' (size N, label 'k0=<first sample>'), dim[1] 'joint' (size 3); "
                          "read by controller_node, published by the trial runner of a "
                          "learning session (ilc_node, rrr-learn, rrr-frf; docs/learning.md)")
TAU_FF = Topic("/tau_ff", Float64MultiArray, _qos.TRIAL,
               description="torque feedforward of a whole identification trial [N·m], (N, 3) "
                           "row-major, the /u_ilc layout: dim[0] 'k' (size N, label "
                           "'k0=<first sample>'), dim[1] 'joint' (size 3); applied by "
                           "controller_node in a torque_pd trial (feedback 2), published by "
                           "rrr-identify's trial runner (rrr_bringup)")
SCHEDULE = Topic("/schedule", Float64MultiArray, _qos.TRIAL, fields=("k_from", "owner"),
                 description="torque-source hand-over: from sample k_from, owner (id) "
                             "publishes /tau (docs/architecture.md)")

TRIAL = Topic("/trial", Float64MultiArray, _qos.TRIAL,
              fields=("trial_id", "k0", "n", "feedback"),
              description="a trial: id, first sample k0, n samples, feedback (0 PD, 1 H-inf, "
                          "2 torque_pd); "
                          "published by the trial runner (docs/architecture.md)")
TRIAL_STATUS = Topic("/trial/status", String, _qos.STATUS,
                     description="JSON: trial accepted/refused by trajectory_node (with the "
                                 "sample and reason), aborted/finished by the runner")
RECORDED = Topic("/trial/recorded", Float64MultiArray, _qos.STATUS,
                 fields=("trial_id", "k", "active"),
                 description="the trial runner's recording: active 1 while it records trial "
                             "trial_id, k = the last sample it has taken of every stream of "
                             "the trial; active 0 when it stops. Lock-step plant_node holds "
                             "sample k' until k' - k <= recorder_lag (docs/interfaces.md)")
HOMING_STATE = Topic("/homing/state", Float64MultiArray, _qos.STATUS,
                     fields=("k", "phase", *_j("offset")),
                     description="homing phase (index in rrr_control.homing.PHASES) since "
                                 "sample k; encoder offset found at done (NaN before)")
CONTROLLER_STATE = Topic("/controller/state", Float64MultiArray, _qos.STREAM,
                         fields=("k", *_j("q_hat"), *_j("qd_hat"), *_j("v"), *_j("u_ilc")),
                         description="controller internals of sample k: Kalman estimates, "
                                     "outer-loop acceleration v, applied u_ilc")

CONTROLLER_STATUS = Topic("/controller/status", String, _qos.STATUS,
                          description="JSON: controller_node counters (samples, rejected per "
                                      "topic, saturated, waits, ...), ownership, trial, "
                                      "callback timing, the latest fault of a trial; every "
                                      "status_period, at a fault and at exit")

# --- published by every node (rrr_common.diagnostics) ----------------------------------
DIAGNOSTICS = Topic("/diagnostics", DiagnosticArray, _qos.DIAGNOSTICS, global_name=True,
                    description="each node's status dict as one DiagnosticStatus (name = the "
                                "node's full name, level by rrr_common.diagnostics."
                                "status_level, one KeyValue per field), at the node's status "
                                "rate; header stamp = the node's ROS time (sim time in lock-step)")

ALL = (CLOCK, JOINT_STATES, HOMING_SENSORS, JOINT_STATES_TRUE, TIP_TRUE, PLANT_STATUS, TAU,
       P_R, Q_R, E, U_ILC, TAU_FF, SCHEDULE, TRIAL, TRIAL_STATUS, RECORDED, HOMING_STATE,
       CONTROLLER_STATE,
       CONTROLLER_STATUS, DIAGNOSTICS)
BY_NAME = {t.name: t for t in ALL}
