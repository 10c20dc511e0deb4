"""Record topics in the calling process (tests, benchmarks): raw CDR bytes, decoded later.

    with Recorder([T.JOINT_STATES, T.PLANT_STATUS], namespace="/t1") as rec:
        rec.wait_for_publishers(timeout=10)
        ...                                   # run the graph
    msgs = rec.messages(T.JOINT_STATES)       # deserialised, in arrival order

Runs its own rclpy Context and node in a background thread, with the fast path of
:func:`rrr_common.node.spin` on raw subscriptions (no Python message is built while
recording: about 5-10 µs per message), and a deep reader history (``depth``) so a burst
at lock-step speed is not dropped on the reader side.
"""
from __future__ import annotations

import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message

from rrr_common.node import spin
from rrr_common.topics import Topic


class Recorder:
    def __init__(self, topics: list[Topic], namespace: str = "", depth: int = 10000,
                 domain_id: int | None = None, name: str = "recorder"):
        self.topics = list(topics)
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id)
        self.node = Node(name, namespace=namespace or "/", context=self.ctx,
                         start_parameter_services=False, enable_rosout=False)
        self.node.exit_code = None
        self._raw: dict[str, list[bytes]] = {t.name: [] for t in self.topics}
        self._subs = {}
        for t in self.topics:
            qos = QoSProfile(history=t.qos.history, depth=max(depth, t.qos.depth),
                             reliability=t.qos.reliability, durability=t.qos.durability)
            buf = self._raw[t.name]
            self._subs[t.name] = self.node.create_subscription(
                t.type, t.ros_name, buf.append, qos, raw=True)
        self.node.hot_subscriptions = list(self._subs.values())
        self._thread = threading.Thread(target=self._run, name="recorder", daemon=True)
        self.error: BaseException | None = None
        self._thread.start()

    def _run(self) -> None:
        try:
            spin(self.node)
        except BaseException as ex:  # reported by stop()
            self.error = ex

    def publisher_count(self, topic: Topic) -> int:
        return self._subs[topic.name].get_publisher_count()

    def wait_for_publishers(self, topics: list[Topic] | None = None, timeout: float = 10.0
                            ) -> bool:
        """True once every topic (default: all) has at least one matched publisher."""
        topics = topics or self.topics
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if all(self.publisher_count(t) > 0 for t in topics):
                return True
            time.sleep(0.02)
        return False

    def count(self, topic: Topic) -> int:
        return len(self._raw[topic.name])

    def raw(self, topic: Topic) -> list[bytes]:
        return list(self._raw[topic.name])

    def messages(self, topic: Topic) -> list:
        return [deserialize_message(b, topic.type) for b in self.raw(topic)]

    def stop(self) -> None:
        if self._thread.is_alive():
            self.node.exit_code = 0
            self._thread.join(timeout=5.0)
        if self.ctx.ok():
            self.node.destroy_node()
            self.ctx.try_shutdown()
        if self.error is not None:
            raise RuntimeError(f"recorder thread failed: {self.error!r}") from self.error

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
