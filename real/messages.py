"""Typed ROS 2 messages for the streams that matter, their CDR bytes, and the twin's numpy forms.

CDR encoding and decoding go through rosbags' Jazzy typestore, so bag bytes, DDS payloads and rclpy
raw bytes are one currency. Depth follows REP 118: 16UC1 in millimetres (0 invalid) or 32FC1 in metres
(NaN invalid; REP 117's -inf / +inf for too close / too far); the twin's form is float32 metres with 0
for invalid. Big-endian data and padded rows are read correctly.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from rosbags.typesys import Stores, get_typestore

from real.frames import quaternion_yaw, yaw_quaternion
from scenes.contract import Intrinsics, depth_to_mm

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
_T = TYPESTORE.types
log = logging.getLogger(__name__)


class MessageError(ValueError):
    """A message that cannot be used as it stands; says which topic and stamp."""

    def __init__(self, topic: str, stamp_ns: int | None, problem: str):
        self.topic, self.stamp_ns, self.problem = topic, stamp_ns, problem
        where = f"{topic or '<topic>'} at {format_stamp(stamp_ns)}" if stamp_ns is not None else topic
        super().__init__(f"{where}: {problem}")


def format_stamp(stamp_ns: int | None) -> str:
    """'sec.nanosec' as ROS tools print stamps."""
    if stamp_ns is None:
        return "?"
    return f"{stamp_ns // 1_000_000_000}.{stamp_ns % 1_000_000_000:09d}"


def _header(stamp_ns: int, frame_id: str) -> Any:
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return _T["std_msgs/msg/Header"](stamp=_T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                     frame_id=frame_id)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _vec(v: Any) -> np.ndarray:
    return np.array([v.x, v.y, v.z], float)


def _vector3(v: np.ndarray) -> Any:
    return _T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(q: Any) -> np.ndarray:
    return np.array([q.x, q.y, q.z, q.w], float)


def _quaternion(q: np.ndarray) -> Any:
    return _T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


# --- depth ---------------------------------------------------------------------------------------
_DEPTH_ENCODINGS = {"16UC1": np.dtype(np.uint16), "mono16": np.dtype(np.uint16), "32FC1": np.dtype(np.float32)}


@dataclass
class DepthImage:
    """sensor_msgs/Image holding depth: uint16 millimetres (16UC1) or float32 metres (32FC1)."""

    ROS_TYPE: ClassVar[str] = "sensor_msgs/msg/Image"
    stamp_ns: int
    """Header stamp (ns)."""
    frame_id: str
    """Header frame (the optical frame)."""
    data: np.ndarray
    """(H, W) uint16 mm or float32 m, native byte order."""

    @property
    def encoding(self) -> str:
        return "16UC1" if self.data.dtype == np.uint16 else "32FC1"

    def metres(self) -> np.ndarray:
        """float32 metres, 0 where invalid (0 mm, NaN, +-inf)."""
        if self.data.dtype == np.uint16:
            return self.data.astype(np.float32) * np.float32(0.001)
        return np.where(np.isfinite(self.data), self.data, 0.0).astype(np.float32)

    def nonfinite_count(self) -> int:
        """NaN and inf pixels (32FC1 only): REP 118 allows them, the twin maps them to invalid."""
        return 0 if self.data.dtype == np.uint16 else int((~np.isfinite(self.data)).sum())

    @classmethod
    def from_metres(cls, depth_m: np.ndarray, stamp_ns: int, frame_id: str, encoding: str = "16UC1") -> DepthImage:
        """The twin's float metres (0 invalid) as 16UC1 mm (rounded, clipped) or 32FC1 m (0 -> NaN)."""
        depth_m = np.asarray(depth_m, np.float32)
        if encoding == "16UC1":
            data = depth_to_mm(depth_m)
        elif encoding == "32FC1":
            data = np.where(depth_m > 0, depth_m, np.float32(np.nan)).astype(np.float32)
        else:
            raise ValueError(f"depth encoding must be 16UC1 or 32FC1, got {encoding!r}")
        return cls(stamp_ns, frame_id, data)

    def to_ros(self) -> Any:
        h, w = self.data.shape
        data = np.ascontiguousarray(self.data)
        return _T[self.ROS_TYPE](header=_header(self.stamp_ns, self.frame_id), height=h, width=w,
                                 encoding=self.encoding, is_bigendian=0, step=w * data.itemsize,
                                 data=data.view(np.uint8).reshape(-1))

    @classmethod
    def from_ros(cls, msg: Any, topic: str = "") -> DepthImage:
        stamp = _stamp_ns(msg.header)
        dtype = _DEPTH_ENCODINGS.get(msg.encoding)
        if dtype is None:
            raise MessageError(topic, stamp, f"unknown depth encoding {msg.encoding!r}; expected one of "
                                             f"{', '.join(_DEPTH_ENCODINGS)}")
        h, w, step = int(msg.height), int(msg.width), int(msg.step)
        row = w * dtype.itemsize
        if step < row or len(msg.data) < step * h or h == 0 or w == 0:
            raise MessageError(topic, stamp, f"image of {w}x{h} {msg.encoding} with step {step} needs "
                                             f"{max(step, row) * h} bytes, has {len(msg.data)}")
        raw = np.asarray(msg.data, np.uint8)[: step * h].reshape(h, step)[:, :row]
        order = ">" if msg.is_bigendian else "<"
        data = np.ascontiguousarray(raw).view(dtype.newbyteorder(order)).reshape(h, w)
        return cls(stamp, msg.header.frame_id, data.astype(dtype.newbyteorder("="), copy=False))


# --- camera info ---------------------------------------------------------------------------------
@dataclass
class CameraInfo:
    """sensor_msgs/CameraInfo (plumb_bob, rectified images: d is zeros)."""

    ROS_TYPE: ClassVar[str] = "sensor_msgs/msg/CameraInfo"
    stamp_ns: int
    """Header stamp (ns)."""
    frame_id: str
    """Header frame."""
    width: int
    """Image width (px)."""
    height: int
    """Image height (px)."""
    k: np.ndarray
    """3x3 camera matrix."""
    d: np.ndarray = field(default_factory=lambda: np.zeros(5))
    """Distortion coefficients."""
    distortion_model: str = "plumb_bob"
    """Distortion model name."""
    r: np.ndarray = field(default_factory=lambda: np.eye(3))
    """3x3 rectification rotation."""
    p: np.ndarray | None = None
    """3x4 projection matrix (K | 0 when None)."""

    def intrinsics(self) -> Intrinsics:
        """The twin's pinhole intrinsics."""
        k = self.k
        return Intrinsics(self.width, self.height, float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))

    @classmethod
    def from_intrinsics(cls, intr: Intrinsics, stamp_ns: int, frame_id: str) -> CameraInfo:
        k = np.array([[intr.fx, 0, intr.cx], [0, intr.fy, intr.cy], [0, 0, 1]], float)
        return cls(stamp_ns, frame_id, intr.width, intr.height, k)

    def to_ros(self) -> Any:
        p = self.p if self.p is not None else np.hstack([self.k, np.zeros((3, 1))])
        roi = _T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        return _T[self.ROS_TYPE](header=_header(self.stamp_ns, self.frame_id), height=self.height, width=self.width,
                                 distortion_model=self.distortion_model, d=np.asarray(self.d, float),
                                 k=np.asarray(self.k, float).reshape(9), r=np.asarray(self.r, float).reshape(9),
                                 p=np.asarray(p, float).reshape(12), binning_x=0, binning_y=0, roi=roi)

    @classmethod
    def from_ros(cls, msg: Any, topic: str = "") -> CameraInfo:
        k = np.asarray(msg.k, float).reshape(3, 3)
        stamp = _stamp_ns(msg.header)
        if not (k[0, 0] > 0 and k[1, 1] > 0 and msg.width > 0 and msg.height > 0):
            raise MessageError(topic, stamp, f"camera_info has no usable intrinsics (K={k.reshape(9).tolist()}, "
                                             f"{msg.width}x{msg.height})")
        return cls(stamp, msg.header.frame_id, int(msg.width), int(msg.height), k, np.asarray(msg.d, float),
                   msg.distortion_model, np.asarray(msg.r, float).reshape(3, 3), np.asarray(msg.p, float).reshape(3, 4))


# --- odometry and TF -----------------------------------------------------------------------------
@dataclass
class Odometry:
    """nav_msgs/Odometry: the base's pose in the odometry frame and its twist (covariances zero)."""

    ROS_TYPE: ClassVar[str] = "nav_msgs/msg/Odometry"
    stamp_ns: int
    """Header stamp (ns)."""
    frame_id: str
    """The odometry frame."""
    child_frame_id: str
    """The base frame."""
    position: np.ndarray
    """(x, y, z) m."""
    orientation: np.ndarray
    """(x, y, z, w) quaternion."""
    linear: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Linear velocity in the child frame (m/s)."""
    angular: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Angular velocity in the child frame (rad/s)."""

    @property
    def yaw(self) -> float:
        return quaternion_yaw(self.orientation)

    @classmethod
    def planar(cls, stamp_ns: int, x: float, y: float, yaw: float, v: float = 0.0, w: float = 0.0,
               frame_id: str = "odom", child_frame_id: str = "base_link") -> Odometry:
        return cls(stamp_ns, frame_id, child_frame_id, np.array([x, y, 0.0]), yaw_quaternion(yaw),
                   np.array([v, 0.0, 0.0]), np.array([0.0, 0.0, w]))

    def to_ros(self) -> Any:
        pose = _T["geometry_msgs/msg/Pose"](position=_T["geometry_msgs/msg/Point"](
            x=float(self.position[0]), y=float(self.position[1]), z=float(self.position[2])),
            orientation=_quaternion(self.orientation))
        twist = _T["geometry_msgs/msg/Twist"](linear=_vector3(self.linear), angular=_vector3(self.angular))
        return _T[self.ROS_TYPE](
            header=_header(self.stamp_ns, self.frame_id), child_frame_id=self.child_frame_id,
            pose=_T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=_T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))

    @classmethod
    def from_ros(cls, msg: Any, topic: str = "") -> Odometry:
        p = msg.pose.pose
        return cls(_stamp_ns(msg.header), msg.header.frame_id, msg.child_frame_id, _vec(p.position),
                   _quat(p.orientation), _vec(msg.twist.twist.linear), _vec(msg.twist.twist.angular))


@dataclass
class Transform:
    """geometry_msgs/TransformStamped: the child frame's pose in the parent frame."""

    stamp_ns: int
    """Header stamp (ns)."""
    parent: str
    """Header frame."""
    child: str
    """child_frame_id."""
    translation: np.ndarray
    """(x, y, z) m."""
    rotation: np.ndarray
    """(x, y, z, w) quaternion."""

    def to_ros(self) -> Any:
        return _T["geometry_msgs/msg/TransformStamped"](
            header=_header(self.stamp_ns, self.parent), child_frame_id=self.child,
            transform=_T["geometry_msgs/msg/Transform"](translation=_vector3(self.translation),
                                                        rotation=_quaternion(self.rotation)))

    @classmethod
    def from_ros(cls, msg: Any) -> Transform:
        t = msg.transform
        return cls(_stamp_ns(msg.header), msg.header.frame_id, msg.child_frame_id, _vec(t.translation),
                   _quat(t.rotation))


@dataclass
class TFMessage:
    """tf2_msgs/TFMessage: a batch of transforms."""

    ROS_TYPE: ClassVar[str] = "tf2_msgs/msg/TFMessage"
    transforms: list[Transform]
    """The transforms."""

    @property
    def stamp_ns(self) -> int:
        return max((t.stamp_ns for t in self.transforms), default=0)

    def to_ros(self) -> Any:
        return _T[self.ROS_TYPE](transforms=[t.to_ros() for t in self.transforms])

    @classmethod
    def from_ros(cls, msg: Any, topic: str = "") -> TFMessage:
        return cls([Transform.from_ros(t) for t in msg.transforms])


# --- velocity commands ---------------------------------------------------------------------------
@dataclass
class Twist:
    """geometry_msgs/Twist on /cmd_vel: for the tracked base, linear.x = v and angular.z = w."""

    ROS_TYPE: ClassVar[str] = "geometry_msgs/msg/Twist"
    linear: np.ndarray
    """(x, y, z) m/s."""
    angular: np.ndarray
    """(x, y, z) rad/s."""

    @classmethod
    def planar(cls, v: float, w: float) -> Twist:
        return cls(np.array([v, 0.0, 0.0]), np.array([0.0, 0.0, w]))

    @property
    def v(self) -> float:
        return float(self.linear[0])

    @property
    def w(self) -> float:
        return float(self.angular[2])

    def to_ros(self) -> Any:
        return _T[self.ROS_TYPE](linear=_vector3(self.linear), angular=_vector3(self.angular))

    @classmethod
    def from_ros(cls, msg: Any, topic: str = "") -> Twist:
        return cls(_vec(msg.linear), _vec(msg.angular))


@dataclass
class TwistStamped:
    """geometry_msgs/TwistStamped: a Twist with a header (some Jazzy bases want it)."""

    ROS_TYPE: ClassVar[str] = "geometry_msgs/msg/TwistStamped"
    stamp_ns: int
    """Header stamp (ns)."""
    frame_id: str
    """Header frame (the base frame)."""
    twist: Twist
    """The command."""

    def to_ros(self) -> Any:
        return _T[self.ROS_TYPE](header=_header(self.stamp_ns, self.frame_id), twist=self.twist.to_ros())

    @classmethod
    def from_ros(cls, msg: Any, topic: str = "") -> TwistStamped:
        return cls(_stamp_ns(msg.header), msg.header.frame_id, Twist.from_ros(msg.twist))


Message = DepthImage | CameraInfo | Odometry | TFMessage | Twist | TwistStamped
MESSAGE_TYPES: dict[str, type] = {cls.ROS_TYPE: cls for cls in (DepthImage, CameraInfo, Odometry, TFMessage, Twist,
                                                                TwistStamped)}


def serialize(msg: Message) -> bytes:
    """CDR bytes (little-endian, with the 4-byte encapsulation header) of a typed message."""
    return bytes(TYPESTORE.serialize_cdr(msg.to_ros(), msg.ROS_TYPE))


def deserialize(data: bytes | memoryview, ros_type: str, topic: str = "") -> Message:
    """A typed message from CDR bytes; MessageError names the topic when the bytes do not decode."""
    cls = MESSAGE_TYPES.get(ros_type)
    if cls is None:
        raise MessageError(topic, None, f"unsupported message type {ros_type!r}; tracktwin reads "
                                        f"{', '.join(MESSAGE_TYPES)}")
    try:
        raw = TYPESTORE.deserialize_cdr(data, ros_type)
    except Exception as e:  # rosbags raises assorted errors (struct, index, value) on truncated bytes
        raise MessageError(topic, None, f"{ros_type} bytes do not decode ({type(e).__name__}: {e})") from None
    return cls.from_ros(raw, topic)


class Decoder:
    """Decodes received samples; one that does not decode (a peer's malformed CDR, an unknown encoding) is
    counted by topic and skipped, never raised: the first on each topic is logged, then every 100th."""

    def __init__(self, counts: dict[str, int] | None = None):
        self.counts = counts if counts is not None else {}
        """Malformed messages so far, by topic."""

    def decode(self, sample) -> Message | None:
        """`sample` has .data, .ros_type and .topic (a real.transport.Sample); None when it does not decode."""
        try:
            return deserialize(sample.data, sample.ros_type, sample.topic)
        except MessageError as e:
            n = self.counts[sample.topic] = self.counts.get(sample.topic, 0) + 1
            if n == 1 or n % 100 == 0:
                log.warning("%s: skipped (%d malformed on %s so far)", e, n, sample.topic)
            return None

    @property
    def total(self) -> int:
        return sum(self.counts.values())
