"""The rclpy transport: the same interface inside a ROS 2 installation. The only module that imports rclpy.

It moves serialized bytes (rclpy publishes bytes as they are and `raw=True` subscriptions deliver them),
so nothing here converts messages: the typed layer stays real.messages. Not run against a live ROS 2
graph on the development machines (rclpy cannot be installed there); the README gives the check.
"""

from __future__ import annotations

import collections
import time

from real.config import QosProfile, Topic
from real.transport import Sample, Transport


class RclpyUnavailableError(ImportError):
    """rclpy is not importable here."""


def _import_rclpy():
    try:
        import rclpy
        import rclpy.qos
        from rosidl_runtime_py.utilities import get_message
    except ImportError as e:
        raise RclpyUnavailableError(
            f"the rclpy transport needs a sourced ROS 2 installation (source /opt/ros/jazzy/setup.bash): {e}; "
            f"without ROS use --transport dds") from None
    return rclpy, get_message


class RclpyTransport(Transport):
    """One rclpy node; subscriptions queue raw bytes, receive() spins the node."""

    def __init__(self, node_name: str = "tracktwin", domain_id: int | None = None):
        self._rclpy, self._get_message = _import_rclpy()
        if not self._rclpy.ok():
            self._rclpy.init(domain_id=domain_id)
        self.node = self._rclpy.create_node(node_name)
        self._publishers: dict[str, object] = {}
        self._subscriptions: dict[str, object] = {}
        self._queue: collections.deque[Sample] = collections.deque()

    def _qos(self, profile: QosProfile):
        q = self._rclpy.qos
        return q.QoSProfile(
            depth=profile.depth, history=q.HistoryPolicy.KEEP_LAST,
            reliability=q.ReliabilityPolicy.RELIABLE if profile.reliability == "reliable"
            else q.ReliabilityPolicy.BEST_EFFORT,
            durability=q.DurabilityPolicy.TRANSIENT_LOCAL if profile.durability == "transient_local"
            else q.DurabilityPolicy.VOLATILE)

    def advertise(self, topic: Topic, ros_type: str) -> None:
        if topic.name not in self._publishers:
            self._publishers[topic.name] = self.node.create_publisher(self._get_message(ros_type), topic.name,
                                                                      self._qos(topic.qos))

    def subscribe(self, topic: Topic, ros_type: str) -> None:
        if topic.name in self._subscriptions:
            return

        def on_bytes(data: bytes, name: str = topic.name, kind: str = ros_type) -> None:
            self._queue.append(Sample(name, kind, bytes(data), time.time_ns()))

        self._subscriptions[topic.name] = self.node.create_subscription(
            self._get_message(ros_type), topic.name, on_bytes, self._qos(topic.qos), raw=True)

    def publish_raw(self, topic: str, data: bytes, time_ns: int) -> None:
        publisher = self._publishers.get(topic)
        if publisher is None:
            raise KeyError(f"{topic}: advertise the topic before publishing")
        publisher.publish(data)  # rclpy sends bytes as a serialized message

    def receive(self, timeout_s: float) -> list[Sample]:
        if not self._queue and self._subscriptions:
            self._rclpy.spin_once(self.node, timeout_sec=max(timeout_s, 0.0))
        out = list(self._queue)
        self._queue.clear()
        return out

    def close(self) -> None:
        self.node.destroy_node()
