"""Live DDS between real processes: exact depth delivery, the twin as a robot obeying /cmd_vel sent from
another process, its watchdog, and record / replay through the wire."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from live_helpers import domain, wait_until
from samples import STAMP, depth_m

from real.bag import BagReader, BagTransport, BagWriter
from real.config import SENSOR_DATA, BridgeConfig, Topic
from real.dds import DdsTransport, dds_topic_name, dds_type_name
from real.messages import DepthImage, Odometry, Twist, deserialize, serialize
from real.relay import bridge_streams, canonical, record
from real.sim_robot import SimRobot, SimRobotConfig
from scenes.catalog import resolve_scene

DEPTH = Topic("/camera/depth/image_rect_raw", SENSOR_DATA)


def test_ros2_wire_names():
    assert dds_topic_name("/camera/depth/image_rect_raw") == "rt/camera/depth/image_rect_raw"
    assert dds_type_name("sensor_msgs/msg/Image") == "sensor_msgs::msg::dds_::Image_"


def test_discovery_sees_the_ros_type_name_on_the_wire_not_a_python_class_name():
    from real.discovery import discover

    d = domain()
    t = DdsTransport(d, "wire_names")
    t.advertise(DEPTH, DepthImage.ROS_TYPE)
    t.subscribe(Topic("/cmd_vel"), Twist.ROS_TYPE)
    graph = discover(d, 1.5)
    t.close()
    announced = {(e.topic, e.kind): e.type_name for e in graph.endpoints if e.topic in (DEPTH.name, "/cmd_vel")}
    assert announced == {(DEPTH.name, "publisher"): "sensor_msgs::msg::dds_::Image_",
                         ("/cmd_vel", "subscriber"): "geometry_msgs::msg::dds_::Twist_"}


PUBLISHER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from real.config import SENSOR_DATA, Topic
    from real.dds import DdsTransport
    from real.messages import DepthImage, serialize
    from samples import STAMP, depth_m
    topic = Topic("/camera/depth/image_rect_raw", SENSOR_DATA)
    peer = DdsTransport(int(sys.argv[1]))
    peer.advertise(topic, DepthImage.ROS_TYPE)
    end = time.time() + 15
    while peer.matched(topic.name) == 0 and time.time() < end:
        time.sleep(0.02)
    time.sleep(0.2)
    for i in range(int(sys.argv[2])):
        enc = "16UC1" if i % 2 == 0 else "32FC1"
        img = DepthImage.from_metres(depth_m(480, 640, seed=i), STAMP + i, "cam", enc)
        peer.publish_raw(topic.name, serialize(img), STAMP + i)
        time.sleep(0.01)
    time.sleep(1.0)
""")


def run_publisher(domain_id: int, frames: int) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.path.dirname(__file__), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, "-c", PUBLISHER, str(domain_id), str(frames)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_depth_published_by_another_process_arrives_exactly(tmp_path):
    d = domain()
    peer = DdsTransport(d)
    peer.subscribe(DEPTH, DepthImage.ROS_TYPE)
    proc = run_publisher(d, 10)
    got = []
    wait_until(lambda: got.extend(peer.receive(0.2)) or len(got) >= 10, timeout_s=30)
    proc.wait(timeout=60)
    assert proc.returncode == 0, proc.stderr.read()
    assert len(got) == 10  # reliable enough on loopback even best-effort; every frame arrived
    for i, sample in enumerate(got):
        encoding = "16UC1" if i % 2 == 0 else "32FC1"
        expected = DepthImage.from_metres(depth_m(480, 640, seed=i), STAMP + i, "cam", encoding)
        assert canonical(sample.data, sample.ros_type, sample.topic) == serialize(expected)
        assert sample.time_ns == STAMP + i
        img = deserialize(sample.data, sample.ros_type)
        np.testing.assert_array_equal(img.data, expected.data)


def test_sim_robot_in_another_process_obeys_cmd_vel_and_its_watchdog_stops_it(tmp_path):
    d = domain()
    config = BridgeConfig(domain_id=d)
    robot = subprocess.Popen([sys.executable, "-m", "twin.cli", "sim-robot", "real_a_two_boxes_wall", "--domain-id",
                              str(d), "--duration", "12", "--resolution", "160x96", "--sensor", "clean",
                              "--depth-hz", "10", "--odom-hz", "20"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    peer = DdsTransport(d)
    peer.subscribe(config.odom, Odometry.ROS_TYPE)
    peer.advertise(config.cmd_vel, Twist.ROS_TYPE)
    poses: list[tuple[float, float]] = []

    def pump():
        for s in peer.receive(0.05):
            poses.append((time.time(), float(deserialize(s.data, s.ros_type).position[0])))

    try:
        assert wait_until(lambda: pump() or len(poses) > 5, timeout_s=60), "no odometry from the sim robot"
        assert abs(poses[-1][1]) < 1e-6  # no command yet: standing still
        t_end = time.time() + 2.0
        while time.time() < t_end:
            peer.publish_raw(config.cmd_vel.name, serialize(Twist.planar(0.4, 0.0)), time.time_ns())
            pump()
            time.sleep(0.1)
        moved = poses[-1][1]
        time.sleep(1.5)  # no more commands: after the 0.5 s timeout the robot stops
        pump()
        settled = [x for t, x in poses if t > time.time() - 0.8]
    finally:
        robot.wait(timeout=120)
    out = robot.stdout.read()
    assert robot.returncode == 0, robot.stderr.read()
    assert moved > 0.3  # ~0.4 m/s for 2 s, forwards in the odom frame
    assert settled and max(settled) - min(settled) < 1e-6
    assert int(re.search(r"(\d+) watchdog stops", out).group(1)) >= 1, out


def test_watchdog_stops_the_twin_when_commands_go_stale():
    d = domain()
    robot_side, operator = DdsTransport(d), DdsTransport(d)
    config = BridgeConfig(domain_id=d)
    robot = SimRobot(resolve_scene("real_a_two_boxes_wall"), robot_side,
                     SimRobotConfig(realtime=False, width=64, height=48, sensor="clean", bridge=config))
    operator.advertise(config.cmd_vel, Twist.ROS_TYPE)
    try:
        assert wait_until(lambda: operator.matched(config.cmd_vel.name) > 0)
        operator.publish_raw(config.cmd_vel.name, serialize(Twist.planar(0.4, 0.0)), time.time_ns())
        assert wait_until(lambda: robot.step() or robot.stats.commands == 1, timeout_s=10, step_s=0.0)
        start = robot.odom_pose().x
        for _ in range(40):  # 0.4 s: still within the 0.5 s timeout
            robot.step()
        assert robot.odom_pose().x - start == pytest.approx(0.4 * 0.4, abs=0.02)
        for _ in range(30):
            robot.step()
        stopped_at = robot.odom_pose().x
        for _ in range(50):
            robot.step()
        assert robot.odom_pose().x == stopped_at and robot.stats.watchdog_stops == 1
    finally:
        robot.close()


def test_a_bag_replayed_over_dds_and_recorded_again_holds_the_same_messages(tmp_path):
    d = domain()
    config = BridgeConfig(domain_id=d)
    src = tmp_path / "src"
    with BagWriter(src) as bag:
        for i in range(8):
            t = STAMP + i * 50_000_000
            bag.write(config.depth.name, DepthImage.from_metres(depth_m(seed=i), t, "cam"))
            bag.write(config.odom.name, Odometry.planar(t, 0.1 * i, 0.0, 0.0))
    recorder = DdsTransport(d)
    streams = [s for s in bridge_streams(config) if s[0].name in (config.depth.name, config.odom.name)]
    for topic, ros_type in streams:
        recorder.subscribe(topic, ros_type)
    player = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import time
        from pathlib import Path
        from real.config import BridgeConfig
        from real.dds import DdsTransport
        from real.relay import replay
        t = DdsTransport({d})
        from real.messages import DepthImage, Odometry
        cfg = BridgeConfig()
        t.advertise(cfg.depth, DepthImage.ROS_TYPE); t.advertise(cfg.odom, Odometry.ROS_TYPE)
        end = time.time() + 15
        while (t.matched(cfg.depth.name) == 0 or t.matched(cfg.odom.name) == 0) and time.time() < end:
            time.sleep(0.02)
        time.sleep(0.3)
        replay(Path({str(src)!r}), t, cfg, rate=2.0, progress=False)
        time.sleep(1.0)
    """)], stderr=subprocess.PIPE, text=True)
    stats = record(recorder, tmp_path / "copy", streams, duration_s=30, max_messages=16, progress=False)
    player.wait(timeout=60)
    assert player.returncode == 0, player.stderr.read()
    assert stats.messages == 16
    original = sorted((s.topic, s.data) for s in BagReader(src).records())
    copied = sorted((s.topic, s.data) for s in BagReader(tmp_path / "copy").records())
    assert copied == original


def test_a_write_only_bag_is_a_transport_too(tmp_path):
    with BagTransport(write=tmp_path / "bag") as t:
        t.publish(DEPTH, DepthImage.from_metres(depth_m(), STAMP, "cam"), STAMP)
        assert t.receive(0.0) is None
    assert [s.time_ns for s in BagReader(tmp_path / "bag").records()] == [STAMP]


def test_twin_record_and_twin_replay_move_a_bag_over_the_wire(tmp_path):
    d = domain()
    src = tmp_path / "src"
    with BagWriter(src) as bag:
        for i in range(5):
            bag.write(BridgeConfig().odom.name, Odometry.planar(STAMP + i * 10**8, 0.1 * i, 0.0, 0.0))
    player = subprocess.Popen([sys.executable, "-m", "twin.cli", "replay", str(src), "--loop", "--rate", "5",
                               "--domain-id", str(d)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        rec = subprocess.run([sys.executable, "-m", "twin.cli", "record", str(tmp_path / "copy"), "--domain-id",
                              str(d), "--max-messages", "12", "--duration", "120"], capture_output=True, text=True,
                             timeout=300)
    finally:
        player.terminate()
        player.wait(timeout=60)
    assert rec.returncode == 0, rec.stderr
    assert "closed" in rec.stdout and "with 12 messages" in rec.stdout
    originals = {s.data for s in BagReader(src).records()}
    copied = [s for s in BagReader(tmp_path / "copy").records()]
    assert len(copied) == 12 and all(s.data in originals for s in copied)  # byte-exact, looped


def test_record_ends_when_a_matched_publisher_falls_silent_and_says_what_it_has(tmp_path):
    import threading

    d = domain()
    odom = BridgeConfig().odom
    tx = DdsTransport(d, "silent_publisher")
    tx.advertise(odom, Odometry.ROS_TYPE)
    rx = DdsTransport(d, "recorder")

    def publish_then_fall_silent():
        wait_until(lambda: tx.matched(odom.name) > 0 and rx.matched(odom.name) > 0, 15)
        time.sleep(0.3)
        for i in range(5):
            tx.publish(odom, Odometry.planar(STAMP + i, 0.1 * i, 0.0, 0.0), STAMP + i)
            time.sleep(0.05)

    feeder = threading.Thread(target=publish_then_fall_silent)
    feeder.start()
    stats = record(rx, tmp_path / "bag", bridge_streams(BridgeConfig()), idle_timeout_s=1.0, progress=False)
    feeder.join()
    tx.close()
    rx.close()
    # The publisher is still matched (it never left) but sent nothing for 1 s: the bag is closed with its 5.
    assert stats.ended.startswith("nothing arrived for 1 s") and stats.per_topic == {odom.name: 5}
    assert BagReader(tmp_path / "bag").topics()[odom.name].count == 5


def test_receive_sleeps_until_a_sample_comes_instead_of_spinning_on_a_matched_reader():
    import threading

    d = domain()
    odom = BridgeConfig().odom
    tx = DdsTransport(d, "quiet_publisher")
    tx.advertise(odom, Odometry.ROS_TYPE)
    rx = DdsTransport(d, "waiting_reader")
    rx.subscribe(odom, Odometry.ROS_TYPE)
    assert wait_until(lambda: tx.matched(odom.name) > 0 and rx.matched(odom.name) > 0, 15)
    # A matched reader whose status stays raised once woke the wait at once: ~90,000 calls a second, a core
    # spun and a publishing thread in the same process starved of the GIL.
    calls, end = 0, time.monotonic() + 0.5
    while time.monotonic() < end:
        assert rx.receive(0.1) == []
        calls += 1
    publisher = threading.Timer(0.3, lambda: tx.publish(odom, Odometry.planar(STAMP, 1.0, 0.0, 0.0), STAMP))
    publisher.start()
    started = time.monotonic()
    got = rx.receive(10.0)
    waited = time.monotonic() - started
    publisher.join()
    tx.close()
    rx.close()
    assert calls <= 10, calls
    assert [s.time_ns for s in got] == [STAMP] and 0.2 < waited < 5.0, waited


def test_a_domain_whose_port_another_program_holds_is_a_one_line_error_and_a_scan_leaves_it_out(tmp_path):
    import socket

    from real.discovery import domain_ports

    d, main = domain(), domain()
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # no SO_REUSEADDR: cyclonedds cannot share it
    holder.bind(("0.0.0.0", domain_ports(d)[0]))
    try:
        rec = subprocess.run([sys.executable, "-m", "twin.cli", "record", str(tmp_path / "bag"), "--domain-id",
                              str(d), "--duration", "1"], capture_output=True, text=True, timeout=120)
        doctor = subprocess.run([sys.executable, "-m", "twin.cli", "ros", "doctor", "--domain-id", str(main),
                                 "--scan", str(d), "--wait", "1"], capture_output=True, text=True, timeout=120)
    finally:
        holder.close()
    assert rec.returncode == 2 and "Traceback" not in rec.stderr, rec.stderr
    assert f"twin: DDS domain {d}: cyclonedds could not create a participant" in rec.stderr, rec.stderr
    assert f"UDP port {domain_ports(d)[0]} or" in rec.stderr and not (tmp_path / "bag").exists(), rec.stderr
    assert doctor.returncode == 0 and f"domain {main}: 0 participant(s)" in doctor.stdout, doctor.stdout
    assert f"not scanned: DDS domain {d}" in doctor.stderr, doctor.stderr
