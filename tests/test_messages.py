"""Typed ROS 2 messages: CDR round trips, REP 118 depth in both encodings, byte order, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from samples import STAMP, depth_m, every_kind

from real.frames import quaternion_yaw, yaw_quaternion
from real.messages import (
    TYPESTORE,
    CameraInfo,
    DepthImage,
    MessageError,
    Odometry,
    deserialize,
    serialize,
)
from scenes.contract import D435_DEPTH


@pytest.mark.parametrize("msg", every_kind(), ids=lambda m: f"{type(m).__name__}")
def test_every_message_kind_round_trips_through_cdr_byte_exactly(msg):
    data = serialize(msg)
    back = deserialize(data, msg.ROS_TYPE)
    assert type(back) is type(msg) and serialize(back) == data
    # The bytes are the Jazzy typestore's own encoding of the same ROS message.
    assert bytes(TYPESTORE.serialize_cdr(TYPESTORE.deserialize_cdr(data, msg.ROS_TYPE), msg.ROS_TYPE)) == data


def test_16uc1_is_millimetres_and_32fc1_is_metres_with_nan_for_invalid():
    d = depth_m()
    mm = DepthImage.from_metres(d, STAMP, "f", "16UC1")
    assert mm.data.dtype == np.uint16 and mm.data[3, 3] == round(float(d[3, 3]) * 1000)
    np.testing.assert_allclose(mm.metres(), d, atol=0.0005)
    m = DepthImage.from_metres(d, STAMP, "f", "32FC1")
    assert np.isnan(m.data[0, 0]) and m.nonfinite_count() == int((d == 0).sum())
    np.testing.assert_array_equal(m.metres(), d)  # NaN back to the twin's 0


def test_inf_depth_is_read_as_invalid():
    data = np.full((4, 4), 2.0, np.float32)
    data[0, 0], data[1, 1] = np.inf, -np.inf
    img = deserialize(serialize(DepthImage(STAMP, "f", data)), DepthImage.ROS_TYPE)
    assert img.nonfinite_count() == 2 and img.metres()[0, 0] == 0 and img.metres()[1, 1] == 0


def ros_image(encoding: str, data: bytes, w: int, h: int, step: int, bigendian: int = 0):
    t = TYPESTORE.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=5, nanosec=7), frame_id="f")
    return t["sensor_msgs/msg/Image"](header=header, height=h, width=w, encoding=encoding, is_bigendian=bigendian,
                                      step=step, data=np.frombuffer(data, np.uint8))


def test_big_endian_and_padded_rows_are_decoded_correctly():
    values = np.arange(12, dtype=np.uint16).reshape(3, 4) * 300
    padded = np.zeros((3, 10), np.uint8)  # step 10 = 8 data bytes + 2 padding
    padded[:, :8] = values.astype(">u2").view(np.uint8).reshape(3, 8)
    img = DepthImage.from_ros(ros_image("16UC1", padded.tobytes(), 4, 3, 10, bigendian=1))
    np.testing.assert_array_equal(img.data, values)
    floats = (values / 1000).astype(">f4")
    img = DepthImage.from_ros(ros_image("32FC1", floats.tobytes(), 4, 3, 16, bigendian=1))
    np.testing.assert_allclose(img.metres(), values / 1000, rtol=1e-6)


def test_unknown_encoding_names_topic_and_stamp():
    with pytest.raises(MessageError, match=r"/camera/depth at 5\.000000007: unknown depth encoding 'rgb8'"):
        DepthImage.from_ros(ros_image("rgb8", bytes(36), 4, 3, 12), topic="/camera/depth")


def test_data_shorter_than_the_declared_size_names_topic_and_stamp():
    message = r"/d at 5\.000000007: image of 4x3 16UC1 with step 8 needs 24 bytes, has 20"
    with pytest.raises(MessageError, match=message):
        DepthImage.from_ros(ros_image("16UC1", bytes(20), 4, 3, 8), topic="/d")


def test_truncated_cdr_bytes_are_a_clear_error():
    data = serialize(every_kind()[0])
    with pytest.raises(MessageError, match="/d: sensor_msgs/msg/Image bytes do not decode"):
        deserialize(data[: len(data) // 3], DepthImage.ROS_TYPE, "/d")


def test_camera_info_gives_the_twins_intrinsics_and_rejects_an_empty_k():
    info = deserialize(serialize(CameraInfo.from_intrinsics(D435_DEPTH, STAMP, "f")), CameraInfo.ROS_TYPE)
    assert info.intrinsics() == D435_DEPTH
    empty = CameraInfo(STAMP, "f", 848, 480, np.zeros((3, 3)))
    with pytest.raises(MessageError, match="no usable intrinsics"):
        deserialize(serialize(empty), CameraInfo.ROS_TYPE, "/camera/depth/camera_info")


def test_odometry_keeps_the_planar_pose_and_twist():
    odom = deserialize(serialize(Odometry.planar(STAMP, 1.0, 2.0, -2.5, v=0.4, w=0.3)), Odometry.ROS_TYPE)
    assert odom.position[:2].tolist() == [1.0, 2.0] and odom.yaw == pytest.approx(-2.5)
    assert odom.linear[0] == 0.4 and odom.angular[2] == 0.3 and odom.stamp_ns == STAMP
    assert quaternion_yaw(yaw_quaternion(3.0)) == pytest.approx(3.0)


def test_an_unsupported_type_is_a_clear_error():
    with pytest.raises(MessageError, match="unsupported message type 'std_msgs/msg/String'"):
        deserialize(b"\x00\x01\x00\x00", "std_msgs/msg/String", "/chatter")
