"""Topic names, frame ids and QoS of the ROS 2 streams, in one typed config.

Defaults match realsense2_camera and a typical differential base (DESIGN.md, the ROS 2 contract):
sensor streams best-effort (SENSOR_DATA), commands and TF reliable.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Literal


@dataclass(frozen=True)
class QosProfile:
    """The QoS settings that matter for matching publishers and subscribers."""

    reliability: Literal["reliable", "best_effort"] = "reliable"
    """Reliable delivery or best effort (sensor data)."""
    durability: Literal["volatile", "transient_local"] = "volatile"
    """transient_local keeps the last samples for late joiners (/tf_static)."""
    depth: int = 10
    """History depth (keep-last)."""


SENSOR_DATA = QosProfile("best_effort", "volatile", 5)
"""rclpy's qos_profile_sensor_data."""
RELIABLE = QosProfile("reliable", "volatile", 10)
"""The ROS 2 default profile."""
TF_QOS = QosProfile("reliable", "volatile", 100)
"""tf2_ros's dynamic broadcaster."""
TF_STATIC_QOS = QosProfile("reliable", "transient_local", 100)
"""tf2_ros's static listener: a late joiner still gets the fixed transforms, sent once and kept by the sender."""


@dataclass(frozen=True)
class Topic:
    """One stream: its name and QoS."""

    name: str
    """ROS 2 topic name (with the leading slash)."""
    qos: QosProfile = RELIABLE
    """QoS it is offered or requested with."""


@dataclass(frozen=True)
class Frames:
    """Frame ids, REP 103 / 105."""

    odom: str = "odom"
    """The odometry frame."""
    base: str = "base_link"
    """The robot body."""
    camera: str = "camera_link"
    """The camera body."""
    depth_optical: str = "camera_depth_optical_frame"
    """The depth image frame: z forward, x right, y down."""


@dataclass(frozen=True)
class BridgeConfig:
    """Everything the bridge needs to know about the ROS 2 graph."""

    depth: Topic = field(default_factory=lambda: Topic("/camera/depth/image_rect_raw", SENSOR_DATA))
    """Depth images (sensor_msgs/Image, 16UC1 mm or 32FC1 m)."""
    camera_info: Topic = field(default_factory=lambda: Topic("/camera/depth/camera_info", SENSOR_DATA))
    """The depth camera's CameraInfo."""
    odom: Topic = field(default_factory=lambda: Topic("/odom", SENSOR_DATA))
    """nav_msgs/Odometry of the base."""
    tf: Topic = field(default_factory=lambda: Topic("/tf", TF_QOS))
    """tf2_msgs/TFMessage: the moving joints (odom -> base, a pan-tilt head)."""
    tf_static: Topic = field(default_factory=lambda: Topic("/tf_static", TF_STATIC_QOS))
    """tf2_msgs/TFMessage: the fixed joints, as robot_state_publisher sends them (camera_link -> optical)."""
    cmd_vel: Topic = field(default_factory=lambda: Topic("/cmd_vel", RELIABLE))
    """Velocity commands."""
    cmd_vel_stamped: bool = False
    """Send TwistStamped instead of Twist on cmd_vel (some Jazzy bases want it)."""
    frames: Frames = field(default_factory=Frames)
    """Frame ids."""
    domain_id: int = field(default_factory=lambda: int(os.environ.get("ROS_DOMAIN_ID", "0") or 0))
    """DDS domain (ROS_DOMAIN_ID, 0 when unset)."""

    def with_reliable_sensors(self) -> BridgeConfig:
        """Depth, camera_info and odom offered reliable (as realsense2_camera's SYSTEM_DEFAULT does): then both
        reliable and best-effort subscribers match; best effort (the default) matches only the latter."""
        from dataclasses import replace

        reliable = QosProfile("reliable", "volatile", SENSOR_DATA.depth)
        return replace(self, depth=Topic(self.depth.name, reliable), camera_info=Topic(self.camera_info.name, reliable),
                       odom=Topic(self.odom.name, reliable))

    def topics(self) -> dict[str, Topic]:
        """Every stream by its role."""
        return {"depth": self.depth, "camera_info": self.camera_info, "odom": self.odom, "tf": self.tf,
                "tf_static": self.tf_static, "cmd_vel": self.cmd_vel}
