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


def silence_report(topic: str, ros_type: str, graph: list[TopicInfo], domain_id: int | None) -> str:
    """Why `topic` may be silent, from what the graph shows: its publishers and types, else what is there."""
    where = f" on domain {domain_id}" if domain_id is not None else ""
    mine = next((t for t in graph if t.name == topic), None)
    if mine is not None and mine.publishers:
        others = [t for t in mine.types if t != ros_type]
        if others:
            return (f"{topic} has {mine.publishers} publisher(s){where} but of type {', '.join(others)}, not "
                    f"{ros_type}: they never match")
        return (f"{topic} has {mine.publishers} publisher(s){where} and none of their data arrives: a QoS mismatch "
                f"(a best-effort publisher and a reliable subscriber) or images too large for the receive buffers; "
                f"`twin ros doctor` shows which")
    heard = [f"{t.name} [{', '.join(t.types)}] ({t.publishers} pub)" for t in graph
             if t.publishers and t.name not in ("/rosout", "/parameter_events")]
    if not heard:
        return f"nothing is published{where}: is the robot's driver running, on this ROS_DOMAIN_ID?"
    return f"no publisher of {topic}{where}; heard: " + "; ".join(heard[:12]) + (" ..." if len(heard) > 12 else "")


def add_counts(into: dict[str, int], more: dict[str, int]) -> dict[str, int]:
    """Adds per-topic counts into `into` (returned)."""
    for topic, n in more.items():
        into[topic] = into.get(topic, 0) + n
    return into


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

    def rejected(self) -> dict[str, int]:
        """Samples on our subscriptions the middleware itself dropped as malformed, by topic (cyclonedds
        checks CDR against the type before we see it); empty where nothing is checked below us."""
        return {}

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
