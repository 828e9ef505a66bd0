"""What the tests share: tiny hand-made scenes (so each test controls exactly what the robot can hit) and
one sample of every ROS message kind the bridge uses."""

from __future__ import annotations

import numpy as np

from real.frames import yaw_quaternion
from real.messages import CameraInfo, DepthImage, Odometry, TFMessage, Transform, Twist, TwistStamped
from scenes.contract import D435_DEPTH
from scenes.spec import Floor, Pose2D, SceneSpec, Wall

ORIGIN = Pose2D()


def open_floor(*obstacles, walls=(), start: Pose2D = ORIGIN, size=(12.0, 12.0)) -> SceneSpec:
    return SceneSpec(name="test_scene", floor=Floor(size=size), walls=tuple(walls), obstacles=tuple(obstacles),
                     robot_start=start)


def wall_ahead(distance: float, thickness: float = 0.1, height: float = 1.0) -> Wall:
    """A wall across +x whose near face is `distance` metres from the origin."""
    x = distance + thickness / 2
    return Wall(start=(x, -3.0), end=(x, 3.0), thickness=thickness, height=height)


STAMP = 1_700_000_123_456_789_012


def depth_m(h: int = 48, w: int = 64, seed: int = 0) -> np.ndarray:
    d = np.random.default_rng(seed).uniform(0.2, 9.5, (h, w)).astype(np.float32)
    d[::7, ::5] = 0.0  # invalid pixels
    return d


def every_kind() -> list:
    return [
        DepthImage.from_metres(depth_m(), STAMP, "camera_depth_optical_frame", "16UC1"),
        DepthImage.from_metres(depth_m(), STAMP, "camera_depth_optical_frame", "32FC1"),
        CameraInfo.from_intrinsics(D435_DEPTH, STAMP, "camera_depth_optical_frame"),
        Odometry.planar(STAMP, 1.5, -2.0, 0.7, v=0.4, w=-0.2),
        TFMessage([Transform(STAMP, "odom", "base_link", np.array([1.0, 2.0, 0.0]), yaw_quaternion(0.3)),
                   Transform(STAMP, "base_link", "camera_link", np.array([0.2, 0.0, 0.3]), yaw_quaternion(0.0))]),
        Twist.planar(1.2, -np.pi / 12),
        TwistStamped(STAMP, "base_link", Twist.planar(0.4, np.pi / 6)),
    ]
