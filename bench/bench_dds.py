"""Which transport carries the graph's samples between two processes, and what a message costs.

Two processes (this file run as ``pub`` and ``sub``), one RELIABLE Float64MultiArray topic
of the size of /q_r, ``N`` messages in bursts of 50 every 5 ms (the graph's 1 kHz streams
arrive like this in lock-step). Two DDS set-ups, measured in the same run:

- **project**: the environment every command of the project sets (scripts/env.sh,
  ``rrr_bringup.graph.ensure_env``): ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the
  graph's Fast DDS profile. With LOCALHOST, rmw_fastrtps (Jazzy, 8.4) turns Fast DDS's
  built-in transports off and adds its own shared-memory and UDPv4 transports to the
  profile's, so processes on this machine exchange data over shared memory
  (docs/interfaces.md, "Transport");
- **UDP only**: ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` with the same profile, whose only
  transport is UDPv4 on 127.0.0.1: every sample is a UDP datagram over loopback.

Rows: UDP datagrams received on this machine per message (``/proc/net/snmp``
``Udp InDatagrams``, counted over the whole machine: other UDP traffic adds to it), the
publisher's CPU time per publish (its thread's), and the subscriber process's CPU per
message received (every thread: DDS's receive threads included; the subscriber takes raw
messages on ``rrr_common.node``'s fast path, as the graph's nodes do). Compare the two set-ups
within one run, not with another machine.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
N = 5000
BURST = 50
BURST_PAUSE = 0.005  # s
VALUES = 10          # /q_r: [k, q1..3, qd1..3, qdd1..3]
TOPIC = "bench_dds"
TIMEOUT = 60.0       # s, for either process


def _udp_in() -> int:
    lines = [ln.split() for ln in Path("/proc/net/snmp").read_text().splitlines()
             if ln.startswith("Udp:")]
    return int(dict(zip(lines[0][1:], lines[1][1:]))["InDatagrams"])


def _qos():
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=N, reliability=ReliabilityPolicy.RELIABLE)


def _sub() -> None:
    """Receive N messages (or time out) on rrr_common's fast path, as the graph's nodes
    and the trial runner's recorder do (raw, no executor); print {"got": n, "cpu_s":
    the process's CPU from the first message on}."""
    import threading

    import rclpy
    from std_msgs.msg import Float64MultiArray

    from rrr_common.node import spin
    rclpy.init()
    node = rclpy.create_node("bench_dds_sub")
    node.exit_code = None
    got, c0 = [], []

    def on_msg(raw: bytes) -> None:
        if not got:
            c0.append(time.process_time())
        got.append(raw)
        if len(got) >= N:
            node.exit_code = 0

    node.hot_subscriptions = [node.create_subscription(Float64MultiArray, TOPIC, on_msg,
                                                       _qos(), raw=True)]
    timer = threading.Timer(TIMEOUT, lambda: setattr(node, "exit_code", 1))
    timer.daemon = True
    timer.start()
    print("ready", flush=True)
    spin(node)
    cpu = time.process_time() - c0[0] if c0 else 0.0
    print(json.dumps({"got": len(got), "cpu_s": cpu}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def _pub() -> None:
    """Wait for the subscriber, publish N messages; print the publish CPU and datagrams."""
    import rclpy
    from std_msgs.msg import Float64MultiArray
    rclpy.init()
    node = rclpy.create_node("bench_dds_pub")
    pub = node.create_publisher(Float64MultiArray, TOPIC, _qos())
    t_end = time.monotonic() + TIMEOUT
    while pub.get_subscription_count() == 0 and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.0)  # discovery's own traffic settles
    msg = Float64MultiArray(data=[0.0] * VALUES)
    udp0, cpu = _udp_in(), 0.0
    for i in range(N):
        msg.data[0] = float(i)
        c0 = time.thread_time()
        pub.publish(msg)
        cpu += time.thread_time() - c0
        if i % BURST == BURST - 1:
            time.sleep(BURST_PAUSE)
    pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10.0))
    time.sleep(0.5)
    print(json.dumps({"publish_cpu_s": cpu, "udp": _udp_in() - udp0}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def _measure(env: dict) -> dict:
    me = [sys.executable, str(Path(__file__).resolve())]
    sub = subprocess.Popen(me + ["sub"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                           text=True, env=env)
    try:
        sub.stdout.readline()  # "ready"
        pub = subprocess.run(me + ["pub"], capture_output=True, text=True, env=env,
                             timeout=TIMEOUT + 30)
        out_sub, _ = sub.communicate(timeout=TIMEOUT + 30)
    finally:
        if sub.poll() is None:
            sub.kill()
            sub.wait()
    p = json.loads(pub.stdout.strip().splitlines()[-1])
    s = json.loads(out_sub.strip().splitlines()[-1])
    return {**p, **s}


def rows():
    from bench import Row
    from rrr_bringup.graph import ensure_env
    base = ensure_env(dict(os.environ))
    base["ROS_DOMAIN_ID"] = str(int(base.get("ROS_DOMAIN_ID", "59")))
    out = []
    for name, rng in (("project (LOCALHOST)", "LOCALHOST"), ("UDP only (SUBNET)", "SUBNET")):
        env = dict(base, ROS_AUTOMATIC_DISCOVERY_RANGE=rng)
        r = _measure(env)
        note = f"{r['got']}/{N} received"
        out += [
            Row(f"{name}: UDP datagrams per message", r["udp"] / N, "", "",
                note + ("; about 0: shared memory" if rng == "LOCALHOST" else
                        "; about 1: one datagram per sample")),
            Row(f"{name}: publish CPU", r["publish_cpu_s"] / N * 1e6, "µs/msg", "",
                "the publishing thread, 1 reader in another process"),
            Row(f"{name}: subscriber CPU", r["cpu_s"] / max(r["got"], 1) * 1e6, "µs/msg", "",
                "the reading process, every thread (DDS receive, the fast path's take)"),
        ]
    return out


if __name__ == "__main__":
    {"pub": _pub, "sub": _sub}[sys.argv[1]]()
