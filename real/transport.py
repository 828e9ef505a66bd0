"""The one small interface every ROS 2 transport implements: rosbag2 files, live DDS, rclpy.

A transport moves CDR bytes by ROS topic name; typed messages are encoded and decoded around it
(real.messages), so the same node code runs on a bag, on the wire, or inside a ROS 2 installation.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from real.config import Topic
from real.messages import Message, serialize


@dataclass(frozen=True)
class Sample:
    """One message on a topic, as CDR bytes."""

    topic: str
    """ROS topic name."""
    ros_type: str
    """e.g. sensor_msgs/msg/Image."""
    data: bytes
    """CDR bytes with the encapsulation header (live DDS may pad them to a multiple of 4)."""
    time_ns: int
    """Log time in a bag; the writer's source timestamp live."""


@dataclass(frozen=True)
class TopicInfo:
    """A topic as the graph reports it (live transports): what a user checks when nothing arrives."""

    name: str
    """ROS topic name."""
    types: tuple[str, ...]
    """ROS types announced on it (more than one is a fault: those endpoints never match)."""
    publishers: int
    """Publishers seen (ours included)."""
    subscribers: int
    """Subscribers seen (ours included)."""


class Transport(ABC):
    """Publish and receive CDR by topic. `receive` returns None once a finite stream (a bag) has ended."""

    @abstractmethod
    def advertise(self, topic: Topic, ros_type: str) -> None:
        """Declares a topic this side publishes (its QoS comes with it)."""

    @abstractmethod
    def subscribe(self, topic: Topic, ros_type: str) -> None:
        """Declares a topic this side wants to receive."""

    @abstractmethod
    def publish_raw(self, topic: str, data: bytes, time_ns: int) -> None:
        """Sends CDR bytes on an advertised topic, stamped `time_ns`."""

    @abstractmethod
    def receive(self, timeout_s: float) -> list[Sample] | None:
        """What arrived on the subscribed topics (waiting up to timeout_s), oldest first; None at the end."""

    @abstractmethod
    def close(self) -> None:
        """Releases the transport; a bag being written is closed properly."""

    def matched(self, topic: str) -> int | None:
        """Peers matched to our endpoint on `topic` (subscribers of a publisher, publishers of a
        subscription); None where the transport has no such notion (a bag)."""
        return None

    def graph(self) -> list[TopicInfo]:
        """The topics discovered on the graph, ours included; empty where there is no graph (a bag)."""
        return []

    def publish(self, topic: Topic, msg: Message, time_ns: int) -> None:
        """Encodes and sends a typed message, advertising the topic on first use."""
        self.advertise(topic, msg.ROS_TYPE)
        self.publish_raw(topic.name, serialize(msg), time_ns)

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
