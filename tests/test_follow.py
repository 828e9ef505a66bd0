"""Twin follows real, on a synthetic "real" bag the twin recorded itself: pairs align and clean depth
matches; dropped odometry, clock offsets and a wrong initial pose (ICP) are handled."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from real.bag import BagReader, BagTransport, BagWriter
from real.config import BridgeConfig
from real.follow import FollowConfig, Follower
from real.messages import deserialize
from real.pairs_io import read_pairs
from real.sim_robot import SimRobot, SimRobotConfig
from scenes.catalog import resolve_scene
from scenes.spec import Pose2D

SCENE = "real_a_two_boxes_wall"
CFG = BridgeConfig()


@pytest.fixture(scope="module")
def real_bag(tmp_path_factory):
    """2 s of the twin driving an arc, recorded as the real robot would publish it (clean 32FC1 depth)."""
    path = tmp_path_factory.mktemp("follow") / "real"
    with BagTransport(write=path) as bag:
        robot = SimRobot(resolve_scene(SCENE), bag, SimRobotConfig(
            realtime=False, sensor="clean", encoding="32FC1", width=160, height=96, depth_hz=25, odom_hz=51))
        for _ in range(200):
            robot.obey(0.4, 0.3)
            robot.step()
        robot.close()
    return path


def pairs_of(bag_path, config: FollowConfig | None = None, transform=None):
    follower = Follower(resolve_scene(SCENE), config)
    with BagReader(bag_path) as bag:
        records = bag.records()
        pairs = list(follower.follow(map(transform, records) if transform else records))
    follower.close()
    return pairs, follower.stats


def depth_error(pair) -> float:
    both = (pair.real > 0) & (pair.twin > 0)
    return float(np.abs(pair.real[both] - pair.twin[both]).max())


def test_pairs_align_and_clean_depth_matches_the_recording(real_bag):
    pairs, stats = pairs_of(real_bag)  # odometry started at the scene's robot_start: the known offset
    assert stats.depth_frames == 51 and len(pairs) == 51 and stats.dropped_no_odometry == 0
    for pair in pairs:
        assert pair.real.shape == (96, 160) and pair.twin.shape == (96, 160)
        assert depth_error(pair) < 5e-4  # sub-millimetre: float32 poses
        assert ((pair.real > 0) != (pair.twin > 0)).mean() < 0.002
    steps = np.diff([p.camera_pose[:2, 3] for p in pairs], axis=0)
    assert np.all(np.linalg.norm(steps, axis=1) > 0.01)  # the camera moved between frames: real poses, not one


def test_frames_without_odometry_around_them_are_dropped_and_counted(real_bag, tmp_path):
    gap = tmp_path / "gap"
    with BagReader(real_bag) as src, BagWriter(gap) as dst:
        t0 = src.topics() and min(r.time_ns for r in BagReader(real_bag).records())
        for r in src.records():
            lost = r.topic in (CFG.odom.name, CFG.tf.name) and 0.8e9 < r.time_ns - t0 < 1.4e9
            if not lost:
                dst.write_raw(r.topic, r.ros_type, r.data, r.time_ns)
    pairs, stats = pairs_of(gap)
    assert stats.dropped_no_odometry > 5 and len(pairs) == 51 - stats.dropped_no_odometry
    assert all(depth_error(p) < 1e-3 for p in pairs)


def test_a_clock_offset_is_corrected(real_bag):
    from real.messages import DepthImage, deserialize, serialize
    from real.transport import Sample

    def late_camera(s: Sample) -> Sample:  # the camera's clock runs 60 ms ahead of the base's
        if s.topic != CFG.depth.name:
            return s
        img = deserialize(s.data, s.ros_type)
        img.stamp_ns += 60_000_000
        return Sample(s.topic, s.ros_type, serialize(img), s.time_ns)

    wrong, _ = pairs_of(real_bag, transform=late_camera)
    fixed, _ = pairs_of(real_bag, FollowConfig(clock_offset_s=-0.06), transform=late_camera)
    assert np.median([depth_error(p) for p in wrong]) > 0.01
    assert all(depth_error(p) < 1e-3 for p in fixed) and len(fixed) == 51
    assert isinstance(fixed[0].stamp_ns, int) and DepthImage


def test_icp_alignment_recovers_a_wrong_initial_pose_and_says_what_it_found(real_bag, caplog):
    start = resolve_scene(SCENE).robot_start
    truth, _ = pairs_of(real_bag)
    off = Pose2D(start.x + 0.08, start.y - 0.06, start.yaw + math.radians(2.0))
    guessed, _ = pairs_of(real_bag, FollowConfig(initial_pose=off))
    with caplog.at_level("INFO", logger="real.alignment"):
        aligned, _ = pairs_of(real_bag, FollowConfig(initial_pose=off, align_icp=True))
    assert "ICP round 3/3: fitness" in caplog.text and "ICP moved the odometry origin by 0.1" in caplog.text
    moved = np.linalg.norm(guessed[0].camera_pose[:2, 3] - truth[0].camera_pose[:2, 3])
    left = np.linalg.norm(aligned[0].camera_pose[:2, 3] - truth[0].camera_pose[:2, 3])
    assert moved > 0.08 and left < 0.02
    assert np.median([depth_error(p) for p in aligned]) < np.median([depth_error(p) for p in guessed])


@pytest.mark.parametrize("fmt", ["bag", "folder"])
def test_twin_follow_cli_writes_pairs_that_read_back(real_bag, tmp_path, fmt):
    out = tmp_path / "pairs"
    run = subprocess.run([sys.executable, "-m", "twin.cli", "follow", str(real_bag), "--scene", SCENE, "--out",
                          str(out), "--format", fmt], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "51 pairs from 51 depth frames" in run.stdout
    pairs = list(read_pairs(out))
    assert len(pairs) == 51 and all(depth_error(p) < 1e-3 for p in pairs)
    assert pairs[0].intrinsics.width == 160


def test_twin_follow_pairs_posed_frames_without_odometry(real_bag, tmp_path):
    """A TUM-layout folder (depth.txt, groundtruth.txt camera-to-world lines, mm PNGs) of the recording's
    frames at their camera poses: the twin renders the same depth there. A pose read in the wrong convention
    (quaternion order, camera-to-world inverted) would put the camera metres away and the error would be large."""
    import json

    import cv2

    from real.frames import rotation_quaternion

    truth = list(read_pairs_of(real_bag))[::5]
    folder = tmp_path / "posed"
    (folder / "depth").mkdir(parents=True)
    listing, groundtruth = [], []
    for p in truth:
        stamp = p.stamp_ns / 1e9
        cv2.imwrite(str(folder / "depth" / f"{stamp:.6f}.png"), np.round(p.real * 1000).astype(np.uint16))
        listing.append(f"{stamp:.6f} depth/{stamp:.6f}.png")
        t, q = p.camera_pose[:3, 3], rotation_quaternion(p.camera_pose[:3, :3])
        groundtruth.append(f"{stamp:.6f} " + " ".join(f"{v:.9f}" for v in (*t, *q)))
    (folder / "depth.txt").write_text("\n".join(listing) + "\n")
    (folder / "groundtruth.txt").write_text("\n".join(groundtruth) + "\n")
    k = truth[0].intrinsics
    (folder / "meta.json").write_text(json.dumps({"depth": {"scale_m_per_unit": 0.001, "intrinsics": {
        "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}}}))
    out = tmp_path / "pairs"
    run = subprocess.run([sys.executable, "-m", "twin.cli", "follow", str(folder), "--scene", SCENE, "--out",
                          str(out), "--format", "folder"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert f"{len(truth)} pairs from {len(truth)} depth frames" in run.stdout and "(meta.json)" in run.stdout
    pairs = list(read_pairs(out))
    assert len(pairs) == len(truth) and all(depth_error(p) < 2e-3 for p in pairs)  # mm quantisation


def read_pairs_of(bag_path):
    follower = Follower(resolve_scene(SCENE))
    with BagReader(bag_path) as bag:
        yield from follower.follow(bag.records())
    follower.close()


def test_twin_follow_without_depth_is_a_clear_error(tmp_path):
    from real.messages import Odometry

    with BagWriter(tmp_path / "bag") as bag:
        bag.write(CFG.odom.name, Odometry.planar(10, 0, 0, 0))
    run = subprocess.run([sys.executable, "-m", "twin.cli", "follow", str(tmp_path / "bag"), "--scene", SCENE,
                          "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and "no /camera/depth/image_rect_raw topic" in run.stderr


def test_twin_follow_of_a_bag_without_odometry_is_an_error_not_zero_pairs(tmp_path):
    from real.messages import DepthImage

    with BagWriter(tmp_path / "bag") as bag:
        bag.write(CFG.depth.name, DepthImage.from_metres(np.full((12, 16), 2.0, np.float32), 10, "camera"))
    run = subprocess.run([sys.executable, "-m", "twin.cli", "follow", str(tmp_path / "bag"), "--scene", SCENE,
                          "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and "no /odom to place the camera" in run.stderr and "Traceback" not in run.stderr


def test_the_camera_extrinsics_come_from_the_tf_chain_with_its_pan_and_tilt():
    from real.frames import quaternion_matrix, rotation_quaternion, yaw_quaternion
    from real.messages import TFMessage, Transform, serialize
    from real.transport import Sample

    follower = Follower(resolve_scene(SCENE))
    tilt = np.array([0.0, np.sin(0.15), 0.0, np.cos(0.15)])  # 0.3 rad about y
    chain = [("base_link", "pan_link", [0.1, 0.0, 0.2], yaw_quaternion(0.4)),
             ("pan_link", "tilt_link", [0.0, 0.0, 0.05], tilt),
             ("tilt_link", "camera_depth_optical_frame", [0.03, 0.0, 0.0], np.array([-0.5, 0.5, -0.5, 0.5]))]
    for parent, child, t, q in chain:
        msg = TFMessage([Transform(STAMP_TF, parent, child, np.array(t), q)])
        list(follower.feed(Sample("/tf", msg.ROS_TYPE, serialize(msg), STAMP_TF)))
    expected = np.eye(4)
    for _, _, t, q in chain:
        expected = expected @ quaternion_matrix(np.array(t), q)
    np.testing.assert_allclose(follower.optical_in_base, expected, atol=1e-12)
    assert rotation_quaternion(expected[:3, :3]).shape == (4,)
    follower.close()


STAMP_TF = 5_000_000_000


def test_a_camera_chain_split_over_tf_and_tf_static_in_a_bag_rosbags_wrote_gives_the_extrinsics(tmp_path):
    """robot_state_publisher's way: the pan joint on /tf, the fixed links once on /tf_static (transient local)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from real.follow import followed_streams
    from real.frames import quaternion_matrix, yaw_quaternion

    ts = get_typestore(Stores.ROS2_JAZZY)
    t = ts.types
    pan = ("base_link", "pan_link", [0.1, 0.0, 0.2], yaw_quaternion(-0.5))
    fixed = [("pan_link", "camera_link", [0.05, 0.0, 0.1], np.array([0.0, 0.0, 0.0, 1.0])),
             ("camera_link", "camera_depth_optical_frame", [0.0, 0.015, 0.0], np.array([-0.5, 0.5, -0.5, 0.5]))]

    def tf_message(links):
        stamp = t["builtin_interfaces/msg/Time"](sec=STAMP_TF // 10**9, nanosec=STAMP_TF % 10**9)
        return ts.serialize_cdr(t["tf2_msgs/msg/TFMessage"](transforms=[t["geometry_msgs/msg/TransformStamped"](
            header=t["std_msgs/msg/Header"](stamp=stamp, frame_id=parent), child_frame_id=child,
            transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
                rotation=t["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))
            for parent, child, xyz, q in links]), "tf2_msgs/msg/TFMessage")

    latched = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                  QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    with Writer(tmp_path / "bag", version=8) as w:
        static = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts, offered_qos_profiles=[latched])
        moving = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        w.write(static, STAMP_TF, tf_message(fixed))
        w.write(moving, STAMP_TF + 1, tf_message([pan]))
    follower = Follower(resolve_scene(SCENE))
    with BagReader(tmp_path / "bag") as bag:
        for record in bag.records([topic.name for topic, _ in followed_streams(CFG)]):
            list(follower.feed(record))
    expected = np.eye(4)
    for _, _, xyz, q in [pan, *fixed]:
        expected = expected @ quaternion_matrix(np.array(xyz), q)
    np.testing.assert_allclose(follower.optical_in_base, expected, atol=1e-9)
    assert not np.allclose(follower.optical_in_base, follower.renderer.world.robot.optical_in_base(), atol=1e-3)
    follower.close()


def test_sim_robot_latches_its_fixed_camera_links_on_tf_static_as_rosbags_reads_them(real_bag):
    """robot_state_publisher's split, read by rosbags' own rosbag2 reader: the pan and tilt joints on /tf,
    the fixed links once on /tf_static, offered transient local so that a late joiner still gets them."""
    from rosbags.interfaces import QosDurability
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from real.frames import quaternion_matrix
    from twin.robot import urdf_optical_in_base

    ts = get_typestore(Stores.ROS2_JAZZY)
    with Reader(real_bag) as reader:
        by_topic = {c.topic: c for c in reader.connections}
        static, moving = by_topic["/tf_static"], by_topic["/tf"]
        assert static.msgcount == 1
        assert [q.durability for q in static.ext.offered_qos_profiles] == [QosDurability.TRANSIENT_LOCAL]
        links = {}
        for connection, _, raw in reader.messages(connections=[static, moving]):
            for t in ts.deserialize_cdr(raw, connection.msgtype).transforms:
                xyz, q = t.transform.translation, t.transform.rotation
                links[t.child_frame_id] = (connection.topic, t.header.frame_id,
                                           quaternion_matrix(np.array([xyz.x, xyz.y, xyz.z]), [q.x, q.y, q.z, q.w]))
    assert {child: (topic, parent) for child, (topic, parent, _) in links.items()} == {
        "base_link": ("/tf", "odom"), "pan_link": ("/tf", "base_link"), "tilt_link": ("/tf", "pan_link"),
        "camera_link": ("/tf_static", "tilt_link"), "camera_depth_frame": ("/tf_static", "camera_link"),
        "camera_depth_optical_frame": ("/tf_static", "camera_depth_frame")}
    mount = np.linalg.multi_dot([links[f][2] for f in ("pan_link", "tilt_link", "camera_link", "camera_depth_frame",
                                                       "camera_depth_optical_frame")])
    np.testing.assert_allclose(mount, urdf_optical_in_base(), atol=1e-6)


def test_a_rotation_from_a_float32_matrix_keeps_float32_precision():
    from real.frames import quaternion_matrix, rotation_quaternion, yaw_quaternion

    for yaw in (0.0, 1e-5, 0.3, np.pi - 1e-5):
        m = quaternion_matrix(np.zeros(3), yaw_quaternion(yaw))[:3, :3]
        q = rotation_quaternion(m.astype(np.float32))
        np.testing.assert_allclose(q, yaw_quaternion(yaw), atol=1e-6)  # not sqrt(1e-7) = 3e-4
    optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]], np.float32)
    np.testing.assert_allclose(rotation_quaternion(optical), [-0.5, 0.5, -0.5, 0.5], atol=1e-7)


def test_twin_follow_live_pairs_a_sim_robot_in_another_process(tmp_path):
    from live_helpers import domain

    d = domain()
    robot = subprocess.Popen([sys.executable, "-m", "twin.cli", "sim-robot", SCENE, "--domain-id", str(d),
                              "--duration", "40", "--resolution", "160x96", "--sensor", "clean", "--encoding", "32FC1",
                              "--depth-hz", "5"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = subprocess.run([sys.executable, "-m", "twin.cli", "follow", "--live", "--domain-id", str(d), "--scene", SCENE,
                          "--duration", "30", "--max-pairs", "10", "--format", "folder",
                          "--out", str(tmp_path / "pairs")], capture_output=True, text=True, timeout=300)
    robot.terminate()
    robot.wait(timeout=120)
    assert run.returncode == 0, run.stderr
    pairs = list(read_pairs(tmp_path / "pairs"))
    assert len(pairs) == 10
    assert all(depth_error(p) < 5e-4 for p in pairs)  # the live twin and its follower agree


def test_twin_follow_needs_a_bag_or_live(tmp_path):
    run = subprocess.run([sys.executable, "-m", "twin.cli", "follow", "--scene", SCENE, "--out", str(tmp_path / "o")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "needs a BAG or --live" in run.stderr


def test_a_stereo_sim_robot_records_matched_depth_without_rendering_a_depth_camera(tmp_path):
    with BagTransport(write=tmp_path / "stereo") as bag:
        robot = SimRobot(resolve_scene(SCENE), bag, SimRobotConfig(
            realtime=False, sensor="stereo", width=212, height=120, depth_hz=10, odom_hz=50))
        assert robot.sim.cameras == {}  # the infrared pair is all it renders
        for _ in range(20):
            robot.obey(0.2, 0.0)
            robot.step()
        frames = robot.stats.depth_frames
        robot.close()
    assert frames >= 2
    with BagReader(tmp_path / "stereo") as reader:
        depths = [deserialize(r.data, r.ros_type) for r in reader.records([CFG.depth.name])]
    assert len(depths) == frames
    assert all((d.metres() > 0).mean() > 0.3 for d in depths)  # the walls ahead match
