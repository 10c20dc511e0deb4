"""pd_test_node: a minimal PD torque source that closes the loop with the plant (tests, bench).

Per /joint_states sample k it publishes /tau [k, tau] at once (same k), with
tau = kp (q_target - q) - kd qd, no gravity compensation; qd is the JointState velocity
(the plant's encoder backward difference). A real rclpy node in its own process, so the
lock-step loop runs over DDS exactly like plant ↔ controller. Fault injection for the
tests: ``nan_at`` (tau2 = NaN at that sample), ``wrong_size_at`` (data [k, tau1, tau2]),
``silent_at`` (no command for that sample). ``record``: a .npz file written at exit with
every received sample (k, q, qd, tau applied) and the command sent (tau_cmd), plus the
callback time (``cb_us``) per sample.

Test-only, so not a console script: ``python -m rrr_common.testing.pd_node --ros-args ...``.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node

from rrr_common import topics as T
from rrr_common.msgs import CommandPacker, MessageError, unpack_joint_state
from rrr_common.node import publisher, run, subscription
from rrr_common.params import Param, at_least, declare, length

NAME = "pd_test_node"

PARAMS = (
    Param("kp", [200.0, 150.0, 40.0], "proportional gains per joint [N·m/rad]", length(3)),
    Param("kd", [8.0, 5.0, 1.0], "derivative gains per joint [N·m·s/rad]", length(3)),
    Param("q_target", [0.3, -1.2, 0.4], "fixed joint target [rad] (encoder angles)",
          length(3)),
    Param("nan_at", -1, "send tau2 = NaN at this sample (-1 = never)", at_least(-1)),
    Param("wrong_size_at", -1, "send [k, tau1, tau2] (3 values) at this sample (-1 = never)",
          at_least(-1)),
    Param("silent_at", -1, "send no command for this sample (-1 = never)", at_least(-1)),
    Param("record", "", "write every received sample to this .npz at exit ('' = no)"),
    Param("max_record", 200000, "samples the record can hold", at_least(1)),
)


class PDNode(Node):
    def __init__(self):
        super().__init__(NAME)
        p = self.p = declare(self, PARAMS)
        self.kp = np.array(p.kp)
        self.kd = np.array(p.kd)
        self.q_target = np.array(p.q_target)
        self.cmd = CommandPacker()
        self.pub = publisher(self, T.TAU)
        self.sub = subscription(self, T.JOINT_STATES, self._on_js)
        self.hot_subscriptions = [self.sub]  # rrr_common.node fast path
        self.tau = np.zeros(3)
        self.rec = None
        if p.record:
            n = p.max_record
            self.rec = {"k": np.full(n, -1, dtype=np.int64), "q": np.zeros((n, 3)),
                        "qd": np.zeros((n, 3)), "tau": np.zeros((n, 3)),
                        "tau_cmd": np.zeros((n, 3)), "cb_us": np.zeros(n)}
            self.i = 0
        self.log = self.get_logger()
        self.log.info(f"PD to {p.q_target}, kp {p.kp}, kd {p.kd}")

    def _on_js(self, msg) -> None:
        t0 = time.perf_counter()
        try:
            k, q, qd, tau_applied = unpack_joint_state(msg, T.JOINT_STATES.name)
        except MessageError as ex:
            self.log.error(f"ignored: {ex}", throttle_duration_sec=1.0)
            return
        if qd is None:
            qd = np.zeros(3)
        tau = self.kp * (self.q_target - q) - self.kd * qd
        p = self.p
        if k == p.silent_at:
            pass
        elif k == p.wrong_size_at:
            short = type(self.cmd.msg)()
            short.data = [float(k), float(tau[0]), float(tau[1])]
            self.pub.publish(short)
        else:
            if k == p.nan_at:
                tau[1] = float("nan")
            self.pub.publish(self.cmd.pack(k, tau))
        if self.rec is not None and self.i < len(self.rec["k"]):
            r, i = self.rec, self.i
            r["k"][i] = k
            r["q"][i] = q
            r["qd"][i] = qd
            r["tau"][i] = tau_applied if tau_applied is not None else np.nan
            r["tau_cmd"][i] = tau
            r["cb_us"][i] = (time.perf_counter() - t0) * 1e6
            self.i += 1

    def on_exit(self) -> None:
        if self.rec is None:
            return
        path = self.p.record
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        tmp = path + ".tmp.npz"
        np.savez(tmp, **{key: v[: self.i] for key, v in self.rec.items()})
        os.replace(tmp, path)
        msg = f"recorded {self.i} samples to {path}"
        if rclpy.ok():
            self.log.info(msg)
        else:  # after SIGINT/SIGTERM the context (and rosout) is gone
            print(f"[{NAME}] {msg}", file=sys.stderr)


def main(args=None) -> int:
    return run(PDNode, args, name=NAME)


if __name__ == "__main__":
    sys.exit(main())
