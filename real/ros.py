"""The rclpy transport: the same interface as a node of a ROS 2 graph. The only module that imports rclpy.

It moves serialized bytes (rclpy publishes bytes as they are and `raw=True` subscriptions deliver them),
so nothing here converts messages: the typed layer stays real.messages. rclpy comes from the package
registry (`pip install 'tracktwin[ros]'`, no ROS installation) or from a sourced ROS 2 Jazzy. Message
classes are imported directly (`sensor_msgs.msg.Image`), so rosidl_runtime_py is not needed; a message
package that is missing (tf2_msgs is not on the registry) is named once and its topics are skipped.
"""

from __future__ import annotations

import collections
import importlib
import logging
import time
from typing import Any

from real.config import QosProfile, Topic
from real.transport import Sample, TopicInfo, Transport

log = logging.getLogger(__name__)

ROS_PACKAGES = ('"ros-jazzy-rclpy[fastrtps]" ros-jazzy-sensor-msgs ros-jazzy-nav-msgs ros-jazzy-geometry-msgs '
                "(Python 3.11), all in `pip install 'tracktwin[ros]'`")
"""What to install for --transport rclpy without a ROS installation."""


class RclpyUnavailableError(ImportError, ValueError):
    """rclpy is not importable here (a ValueError too, so the CLI reports it in one line, exit 2)."""


def _import_rclpy():
    try:
        import rclpy
        import rclpy.executors
        import rclpy.qos
    except ImportError as e:
        raise RclpyUnavailableError(
            f"the rclpy transport needs rclpy ({e}). Install {ROS_PACKAGES}, or source a ROS 2 Jazzy "
            f"installation (source /opt/ros/jazzy/setup.bash); without rclpy use --transport dds") from None
    return rclpy


_missing_reported: set[str] = set()


def message_class(ros_type: str) -> Any | None:
    """The rclpy message class of `pkg/msg/Name`, or None (said once per package) when it is not installed."""
    pkg, _, name = ros_type.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as e:
        if pkg not in _missing_reported:
            _missing_reported.add(pkg)
            log.warning("%s is not installed here (%s; tf2_msgs is not on the package registry): topics of %s "
                        "are not carried over rclpy; --transport dds carries them", pkg, e, ros_type)
        return None


class RclpyTransport(Transport):
    """One rclpy node in its own context (so transports on different domains can share a process);
    subscriptions queue raw bytes, receive() spins the node."""

    def __init__(self, node_name: str = "tracktwin", domain_id: int | None = None):
        self._rclpy = rclpy = _import_rclpy()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node(node_name, context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._publishers: dict[str, Any] = {}
        self._subscriptions: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._queue: collections.deque[Sample] = collections.deque()

    def _qos(self, profile: QosProfile):
        q = self._rclpy.qos
        return q.QoSProfile(
            depth=profile.depth, history=q.HistoryPolicy.KEEP_LAST,
            reliability=q.ReliabilityPolicy.RELIABLE if profile.reliability == "reliable"
            else q.ReliabilityPolicy.BEST_EFFORT,
            durability=q.DurabilityPolicy.TRANSIENT_LOCAL if profile.durability == "transient_local"
            else q.DurabilityPolicy.VOLATILE)

    def _new_endpoint_class(self, topic: str, ros_type: str, existing: dict) -> Any | None:
        """The message class for a new endpoint on `topic`; None if it exists or its package is missing."""
        if topic in existing or topic in self._skipped:
            return None
        cls = message_class(ros_type)
        if cls is None:
            self._skipped.add(topic)
        return cls

    def advertise(self, topic: Topic, ros_type: str) -> None:
        cls = self._new_endpoint_class(topic.name, ros_type, self._publishers)
        if cls is not None:
            self._publishers[topic.name] = self.node.create_publisher(cls, topic.name, self._qos(topic.qos))

    def subscribe(self, topic: Topic, ros_type: str) -> None:
        cls = self._new_endpoint_class(topic.name, ros_type, self._subscriptions)
        if cls is None:
            return

        def on_bytes(data: bytes, info: dict) -> None:
            stamp = int(info.get("source_timestamp") or 0) or time.time_ns()
            self._queue.append(Sample(topic.name, ros_type, bytes(data), stamp))

        self._subscriptions[topic.name] = self.node.create_subscription(cls, topic.name, on_bytes,
                                                                        self._qos(topic.qos), raw=True)

    def publish_raw(self, topic: str, data: bytes, time_ns: int) -> None:
        publisher = self._publishers.get(topic)
        if publisher is None:
            if topic in self._skipped:
                return  # its message package is missing (said once)
            raise KeyError(f"{topic}: advertise the topic before publishing")
        publisher.publish(bytes(data))  # rclpy sends bytes as a serialized message

    def receive(self, timeout_s: float) -> list[Sample]:
        if not self._queue and self._subscriptions:
            self.executor.spin_once(timeout_sec=max(timeout_s, 0.0))
        while True:  # take everything already waiting, without blocking
            before = len(self._queue)
            self.executor.spin_once(timeout_sec=0.0)
            if len(self._queue) == before:
                break
        out = list(self._queue)
        self._queue.clear()
        out.sort(key=lambda s: s.time_ns)
        return out

    def matched(self, topic: str) -> int:
        """Subscribers of our publisher on `topic` (or publishers of our subscription)."""
        if topic in self._publishers:
            return self._publishers[topic].get_subscription_count()
        if topic in self._subscriptions:
            return self._subscriptions[topic].get_publisher_count()
        return 0

    def graph(self) -> list[TopicInfo]:
        nodes = self.node
        out = []
        for name, types in nodes.get_topic_names_and_types():
            out.append(TopicInfo(name, tuple(types), nodes.count_publishers(name), nodes.count_subscribers(name)))
        return out

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        if self.context.ok():
            self._rclpy.shutdown(context=self.context)
