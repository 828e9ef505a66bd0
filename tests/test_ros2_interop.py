"""tracktwin on a live ROS 2 graph against a stock rclpy node (Jazzy, Fast DDS; tests/peers/rclpy_peer.py:
plain rclpy, its own message classes and QoS, nothing of tracktwin), each side in its own process.

Covered: sim-robot over DDS streaming to the node and obeying its /cmd_vel; sim-robot over rclpy to a
tracktwin DDS subscriber and the reverse; record of the node's depth (checked with an independent MCAP
decoder); follow --live and drive-policy with the node as the real robot; domains apart; the doctor's
faults; honest rates; a peer that restarts, a publisher that leaves mid-record, malformed CDR."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest
import torch
from live_helpers import Peer, domain, finish, twin, wait_until

rclpy = pytest.importorskip("rclpy", reason="rclpy comes with `pip install 'tracktwin[ros]'` (Python 3.11)")

SCENE = "real_a_two_boxes_wall"
DEPTH = "/camera/depth/image_rect_raw"


def summary_numbers(stdout: str) -> dict:
    """The figures of sim-robot's last line."""
    m = re.search(r"\(([\d.]+)x real time\); depth ([\d.]+) Hz of ([\d.]+) requested \((\d+) frames, (\d+) ticks "
                  r"dropped\), (\d+) odom, (\d+) commands", stdout)
    assert m, stdout
    keys = ("rtf", "depth_hz", "requested_hz", "frames", "dropped", "odom", "commands")
    return {k: float(v) for k, v in zip(keys, m.groups(), strict=True)}


def test_every_message_kind_goes_to_a_stock_rclpy_node_and_back_unchanged(tmp_path):
    from samples import STAMP, every_kind

    from real.config import RELIABLE, Topic
    from real.dds import DdsTransport
    from real.messages import DepthImage, serialize
    from real.relay import canonical

    kinds = {"Image": "image", "CameraInfo": "camera_info", "Odometry": "odometry", "Twist": "twist",
             "TwistStamped": "twist_stamped"}  # every kind the bridge uses but TFMessage (tf2_msgs: not on PyPI)
    sent = [m for m in every_kind() if m.ROS_TYPE.rsplit("/", 1)[1] in kinds]
    assert {type(m) for m in sent} >= {DepthImage} and sum(isinstance(m, DepthImage) for m in sent) == 2  # 16UC1, 32FC1
    d = domain()
    node = Peer("echo", d, tmp_path / "echo.json", "--seconds", 20)
    t = DdsTransport(d, "echo_test")
    names = {m.ROS_TYPE: kinds[m.ROS_TYPE.rsplit("/", 1)[1]] for m in sent}
    for ros_type, kind in names.items():
        t.subscribe(Topic(f"/echo_out/{kind}", RELIABLE), ros_type)
        t.advertise(Topic(f"/echo_in/{kind}", RELIABLE), ros_type)
    assert wait_until(lambda: all(t.matched(f"/echo_in/{k}") and t.matched(f"/echo_out/{k}") for k in names.values()),
                      30)
    time.sleep(0.5)
    for i, msg in enumerate(sent):
        t.publish(Topic(f"/echo_in/{names[msg.ROS_TYPE]}", RELIABLE), msg, STAMP + i)
        time.sleep(0.05)  # one at a time: the two depth images share a topic, in order
    got: list = []
    wait_until(lambda: got.extend(t.receive(0.1)) or len(got) >= len(sent), 20)
    t.close()
    node.proc.terminate()
    back = sorted(canonical(s.data, s.ros_type, s.topic) for s in got)
    assert back == sorted(serialize(m) for m in sent)


def test_sim_robot_over_dds_streams_to_a_stock_rclpy_node_and_obeys_its_cmd_vel(tmp_path):
    d = domain()
    # It listens until the twin goes quiet, however long the twin takes to start (seconds on a loaded 2-core box).
    node = Peer("listen", d, tmp_path / "seen.json", "--seconds", 60, "--until-quiet", 3, "--cmd-v", 0.3,
                "--cmd-seconds", 2.5)
    code, out, err = finish(twin("sim-robot", SCENE, "--domain-id", d, "--duration", 12, "--sensor", "clean"))
    assert code == 0, err
    seen, sim = node.result(), summary_numbers(out)
    depth = seen["depth"]
    assert depth, f"the stock node received no depth; sim-robot said: {out}{err}"
    assert {(x["width"], x["height"], x["encoding"], x["frame_id"]) for x in depth} == {
        (848, 480, "16UC1", "camera_depth_optical_frame")}
    # Stamps are sim times of 100 Hz physics steps, one depth period (1/30 s, to a step) apart, or a whole number
    # of periods where the twin says it dropped ticks (a loaded machine drops them; the count is what's pinned,
    # not the speed), and the node got them at the rate the twin says it published: what the twin reports is
    # what a ROS 2 node sees.
    gaps = np.diff([x["stamp_ns"] for x in depth]) / 1e9
    assert np.all(np.abs(gaps * 100 - np.round(gaps * 100)) < 0.01)
    periods = gaps * sim["requested_hz"]
    whole = np.round(periods)
    assert np.all(whole >= 1) and np.all(np.abs(periods - whole) < 0.35), gaps
    assert (whole - 1).sum() <= sim["dropped"], (gaps, out)
    arrived_hz = (len(depth) - 1) / ((depth[-1]["t"] - depth[0]["t"]) / 1e9)
    assert abs(arrived_hz - sim["depth_hz"]) < 0.2 * sim["depth_hz"], (arrived_hz, out)
    assert len(depth) >= sim["frames"] - 2 * sim["depth_hz"]  # all but what went before discovery matched
    info = seen["camera_info"][-1]
    assert (info["width"], info["height"]) == (848, 480) and abs(info["k"][0] - 430.0) < 1.0
    # Its /cmd_vel moved the robot, and /odom (starting at the origin) shows the move.
    assert seen["commands_sent"] >= 10 and sim["commands"] >= 10
    odom = seen["odom"]
    assert odom[0]["frame_id"] == "odom" and odom[0]["child_frame_id"] == "base_link"
    assert abs(odom[0]["x"]) < 0.01 and odom[-1]["x"] > 0.4, odom[-1]


def test_sim_robot_over_rclpy_reaches_a_tracktwin_dds_subscriber(tmp_path):
    from real.config import BridgeConfig
    from real.dds import DdsTransport
    from real.messages import CameraInfo, DepthImage, Odometry, deserialize
    from real.relay import bridge_streams

    d = domain()
    rx = DdsTransport(d, "test_rx")
    for topic, kind in bridge_streams(BridgeConfig())[:3]:
        rx.subscribe(topic, kind)
    sim = twin("sim-robot", SCENE, "--transport", "rclpy", "--domain-id", d, "--duration", 8, "--sensor", "clean",
               "--resolution", "424x240")
    got: list = []
    wait_until(lambda: got.extend(rx.receive(0.05)) or (len({s.topic for s in got}) == 3 and len(got) > 60), 60)
    code, out, err = finish(sim)
    rx.close()
    assert code == 0, err
    kinds = {type(deserialize(s.data, s.ros_type, s.topic)) for s in got}
    assert kinds == {DepthImage, CameraInfo, Odometry}, (kinds, out, err)
    img = next(deserialize(s.data, s.ros_type) for s in got if s.ros_type == DepthImage.ROS_TYPE)
    assert img.data.shape == (240, 424) and (img.metres() > 0).mean() > 0.5
    # tf2_msgs is not on the package registry: said once, and the twin carries on without /tf.
    assert err.count("tf2_msgs is not installed") == 1


def test_twin_record_over_rclpy_records_the_dds_twin(tmp_path):
    from real.bag import BagReader

    d = domain()
    bag = tmp_path / "bag"
    # The recording ends when the twin leaves: a fixed window missed a twin that was slow to start under load.
    rec = twin("record", bag, "--transport", "rclpy", "--domain-id", d, "--duration", 60)
    code, _, err = finish(twin("sim-robot", SCENE, "--domain-id", d, "--duration", 6, "--sensor", "clean",
                               "--resolution", "424x240"))
    assert code == 0, err
    code, rec_out, rec_err = finish(rec)
    assert code == 0, rec_err
    with BagReader(bag) as b:
        topics = b.topics()
        depth = [msg for _, msg in b.messages([DEPTH])]
    assert topics[DEPTH].count > 30 and topics["/odom"].count > 50, (topics, rec_out, rec_err)
    assert depth[0].data.shape == (240, 424) and (depth[0].metres() > 0).mean() > 0.5


def _frames(tmp_path, n: int = 6, shape=(240, 424), seed: int = 0) -> tuple:
    """Distinct real-looking 16UC1 frames and a K for the camera peer."""
    rng = np.random.default_rng(seed)
    mm = rng.integers(300, 8000, (n, *shape)).astype(np.uint16)
    mm[:, ::9, ::7] = 0  # holes
    k = np.array([[215.0, 0, shape[1] / 2], [0, 215.0, shape[0] / 2], [0, 0, 1]])
    path = tmp_path / "frames.npz"
    np.savez(path, depth_mm=mm, k=k)
    return path, mm


def test_twin_record_of_a_stock_rclpy_camera_keeps_pixels_and_stamps_and_ends_when_it_leaves(tmp_path):
    from mcap_ros2.reader import read_ros2_messages

    d = domain()
    path, mm = _frames(tmp_path)
    bag = tmp_path / "bag"
    rec = twin("record", bag, "--domain-id", d, "--idle-timeout", 30)  # no duration: it must end by itself
    camera = Peer("camera", d, tmp_path / "sent.json", "--frames", path, "--hz", 15, "--seconds", 3)
    sent = camera.result()
    code, out, err = finish(rec, 60)
    assert code == 0, err
    assert "every publisher left" in out and "closed" in out, out  # the record ended cleanly and says so
    by_stamp = {s["stamp_ns"]: s["index"] for s in sent["sent"]}
    stamps = []
    for m in read_ros2_messages(str(next(bag.glob("*.mcap")))):  # an independent decoder, not tracktwin's
        if m.channel.topic != DEPTH:
            continue
        stamp = m.ros_msg.header.stamp.sec * 1_000_000_000 + m.ros_msg.header.stamp.nanosec
        pixels = np.frombuffer(bytes(m.ros_msg.data), np.uint16).reshape(m.ros_msg.height, m.ros_msg.width)
        np.testing.assert_array_equal(pixels, mm[by_stamp[stamp]])
        stamps.append(stamp)
    # Frames sent while discovery was still matching the two sides may miss; after the first, none does.
    sent_stamps = [s["stamp_ns"] for s in sent["sent"]]
    assert len(stamps) > len(sent_stamps) / 2 and stamps == sent_stamps[sent_stamps.index(stamps[0]):], out
    assert re.search(rf"{DEPTH} {len(stamps)}\b", out), out


def test_follow_live_publishes_twin_depth_and_error_at_each_real_stamp_with_a_rolling_gap(tmp_path):
    from real.follow import Follower
    from scenes.catalog import resolve_scene
    from scenes.contract import D435_DEPTH
    from twin.pose_render import PoseRenderer

    scene = resolve_scene(SCENE)
    k = D435_DEPTH.scaled(424, 240)
    follower = Follower(scene)
    pose = follower.camera_pose((0.0, 0.0, 0.0))  # the robot stands at the start: odom at the origin
    follower.close()
    renderer = PoseRenderer(scene)
    truth = renderer.render(pose, k)
    renderer.close()
    # The "real" robot sees exactly the twin for 3 s, then everything 0.25 m farther for 3 s.
    frames = np.stack([truth, np.where(truth > 0, truth + 0.25, 0)]).astype(np.float32)
    path = tmp_path / "frames.npz"
    np.savez(path, depth_m=frames, k=np.array([[k.fx, 0, k.cx], [0, k.fy, k.cy], [0, 0, 1]]))
    d = domain()
    fol = twin("follow", "--live", "--scene", SCENE, "--out", tmp_path / "pairs", "--format", "folder",
               "--domain-id", d, "--duration", 8)
    robot = Peer("camera", d, tmp_path / "robot.json", "--frames", path, "--hz", 6, "--repeat", 18, "--seconds", 6,
                 "--linger", 2)
    seen = robot.result()
    code, out, err = finish(fol)
    assert code == 0, err
    index = {s["stamp_ns"]: s["index"] for s in seen["sent"]}
    assert len(seen["twin_depth"]) >= 10 and len(seen["twin_error"]) >= 10, (out, err)
    assert {t["stamp_ns"] for t in seen["twin_depth"]} <= set(index)  # the twin's depth at the real stamps
    for e in seen["twin_error"]:
        expected = 0.25 * index[e["stamp_ns"]]
        assert e["finite"] > 0.5 * truth.size and abs(e["mean_abs"] - expected) < 0.01, (e, expected)
    lines = [line for line in err.splitlines() + out.splitlines() if line.startswith("gap t=")]
    assert len(lines) >= 3, out + err
    values = [float(re.search(r"AbsRel ([\d.]+)", line).group(1)) for line in lines]
    assert min(values) < 0.005 and max(values) > 0.03  # the exact frames, then the 0.25 m farther ones


def test_drive_policy_drives_a_stock_rclpy_robot_behind_a_planner_shield_and_stops_when_its_depth_stops(
        tmp_path):
    from policy.agent import Agent, preset

    ckpt = tmp_path / "checkpoint.pt"
    torch.save({"agent": Agent(preset("lnd3qn"), 7, seed=0, device=torch.device("cpu")).state_dict()}, ckpt)
    frames = np.full((3, 240, 424), 3000, np.uint16)  # a wall 3 m ahead
    np.savez(tmp_path / "wall.npz", depth_mm=frames, k=np.array([[215.0, 0, 212], [0, 215.0, 120], [0, 0, 1]]))
    d = domain()
    log = tmp_path / "decisions.jsonl"
    policy = twin("drive-policy", ckpt, "--domain-id", d, "--duration", 10, "--log", log, "--planner-shield", 4)
    robot = Peer("camera", d, tmp_path / "robot.json", "--frames", tmp_path / "wall.npz", "--hz", 15, "--seconds", 4,
                 "--linger", 3)
    seen = robot.result()
    code, out, err = finish(policy)
    assert code == 0, err
    # the peer's CameraInfo reached the planner (every decision vetted); it sends no tf, so the URDF's mount
    assert ("camera mount the URDF's, head at rest (no base_link -> camera_depth_optical_frame chain on /tf and "
            "/tf_static)") in out
    commands = seen["commands"]
    last_depth = max(s["stamp_ns"] for s in seen["sent"])
    during = [c for c in commands if c["t"] < last_depth]
    after = [c for c in commands if c["t"] > last_depth + 1_000_000_000]  # past the 0.5 s watchdog
    assert len(during) >= 10 and any(c["v"] > 0 for c in during), commands
    assert after and all(c["v"] == 0.0 and c["w"] == 0.0 for c in after), after
    decisions = [json.loads(x) for x in log.read_text().splitlines()]
    reasons = [d["reason"] for d in decisions]
    assert "policy" in reasons and "stale depth" in reasons[reasons.index("policy"):]
    assert all(isinstance(d["vetoed"], bool) for d in decisions if d["reason"] == "policy")


def test_two_ros_domain_ids_do_not_see_each_other_and_the_doctor_names_the_right_one(tmp_path):
    path, _ = _frames(tmp_path, n=2)
    here, there = domain(), domain()
    camera = Peer("camera", there, tmp_path / "sent.json", "--frames", path, "--hz", 10, "--seconds", 9,
                  "--no-wait")
    rec = twin("record", tmp_path / "bag", "--domain-id", here, "--duration", 4)
    doctor = finish(twin("ros", "doctor", "--domain-id", here, "--scan", there, "--wait", 4))
    code, out, err = finish(rec)
    camera.result()
    assert code == 0, err
    assert "with 0 messages" in out, out
    code, out, _ = doctor
    assert code == 1 and re.search(rf"domain {there} has 1 participant\(s\) and publishes .*{DEPTH}", out), out
    assert f"--domain-id {there}" in out


def test_the_doctor_flags_a_type_name_mismatch_a_qos_mismatch_and_a_topic_without_publisher(tmp_path):
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.idl import make_idl_struct
    from cyclonedds.idl.types import uint8
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic as DdsTopic

    wrong_name = make_idl_struct("WrongName", "sensor_msgs_msg_ImageRaw", {"x": uint8})  # tracktwin's old bug

    d = domain()
    participant = DomainParticipant(d)
    writer = DataWriter(participant, DdsTopic(participant, "rt/camera/depth/image_rect_raw", wrong_name))
    listener = Peer("listen", d, tmp_path / "seen.json", "--seconds", 20, "--qos", "default")  # reliable
    sim = twin("sim-robot", SCENE, "--domain-id", d, "--duration", 12, "--sensor", "clean", "--resolution",
               "212x120")
    time.sleep(5)
    code, out, _ = finish(twin("ros", "doctor", "--domain-id", d, "--scan", "none", "--wait", 4))
    sim_code, _, sim_err = finish(sim)
    listener.result()
    del writer
    assert code == 1, out
    assert "type-name mismatch" in out and "sensor_msgs_msg_ImageRaw" in out, out
    assert re.search(r"reliable subscriber /stock_peer_listen cannot match best-effort publisher "
                     r"/tracktwin_sim_robot", out), out
    assert re.search(r"/twin/depth: subscribed to \(/stock_peer_listen\) but nobody publishes it", out), out
    assert "/stock_peer_listen" in out and "/tracktwin_sim_robot" in out  # nodes named from ros_discovery_info
    # The twin itself warned about the peer it cannot match instead of staying silent.
    assert sim_code == 0 and re.search(r"/camera/depth/image_rect_raw: (reliable subscriber .* cannot match "
                                       r"best-effort publisher /tracktwin_sim_robot|a peer's QoS is "
                                       r"incompatible with our publisher \(RELIABILITY\))", sim_err), sim_err


def test_a_reliable_subscriber_that_joins_late_is_still_warned_about_when_the_twin_closes(tmp_path, caplog):
    from real.config import BridgeConfig
    from real.dds import CHECK_AFTER_S, DdsTransport
    from real.messages import DepthImage

    d = domain()
    transport = DdsTransport(d, "late_check")
    transport.advertise(BridgeConfig(domain_id=d).depth, DepthImage.ROS_TYPE)  # best effort
    end = time.monotonic() + CHECK_AFTER_S + 1  # past the check that a new endpoint of ours brings
    while time.monotonic() < end:
        transport.receive(0.05)
    listener = Peer("listen", d, tmp_path / "seen.json", "--seconds", 3, "--qos", "default")  # reliable
    assert wait_until(lambda: any(e.kind == "subscriber" for e in transport.discovery().graph().ros_topics()
                                  .get(DEPTH, [])), 20), "the stock subscriber was never discovered"
    transport.close()  # at once: no later check will come
    listener.result()
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert any(re.search(rf"{DEPTH}: reliable subscriber .* cannot match best-effort publisher /late_check", w)
               for w in warnings), warnings


def test_reliable_sensors_reach_a_node_with_default_qos(tmp_path):
    d = domain()
    node = Peer("listen", d, tmp_path / "seen.json", "--seconds", 40, "--until-quiet", 3, "--qos", "default")
    code, out, err = finish(twin("sim-robot", SCENE, "--domain-id", d, "--duration", 6, "--sensor", "clean",
                                 "--resolution", "424x240", "--reliable-sensors"))
    seen = node.result()
    assert code == 0, err
    assert len(seen["depth"]) > 30 and len(seen["odom"]) > 100, out


def test_sim_robot_that_cannot_keep_its_rate_says_so_and_keeps_its_stamps_on_the_wall_clock(tmp_path):
    d = domain()
    node = Peer("listen", d, tmp_path / "seen.json", "--seconds", 50, "--until-quiet", 3)
    code, out, err = finish(twin("sim-robot", SCENE, "--domain-id", d, "--duration", 8, "--sensor", "realsense",
                                 "--depth-hz", 200))
    seen = node.result()
    assert code == 0, err
    sim = summary_numbers(out)
    assert sim["depth_hz"] < 150 and sim["dropped"] > 0, out
    assert "not the 200 Hz requested" in err, err
    assert sim["rtf"] > 0.7, out  # sim time keeps to the wall clock instead of stretching out
    depth = seen["depth"]
    stamp_span = (depth[-1]["stamp_ns"] - depth[0]["stamp_ns"]) / 1e9
    wall_span = (depth[-1]["t"] - depth[0]["t"]) / 1e9
    assert abs(stamp_span - wall_span) < 0.1 * wall_span + 0.3, (stamp_span, wall_span)


def test_a_stock_node_that_restarts_gets_the_stream_again(tmp_path):
    d = domain()
    sim = twin("sim-robot", SCENE, "--domain-id", d, "--duration", 18, "--sensor", "clean", "--resolution",
               "424x240")
    # The twin starts meanwhile; however long that takes on a busy machine, the node hears 3 s of it, then leaves.
    first = Peer("listen", d, tmp_path / "first.json", "--seconds", 60, "--depth-seconds", 3).result()
    second = Peer("listen", d, tmp_path / "second.json", "--seconds", 5).result()
    code, _, err = finish(sim)
    assert code == 0, err
    assert len(first["depth"]) > 20 and len(second["depth"]) > 20, (len(first["depth"]), len(second["depth"]))
    assert second["depth"][0]["stamp_ns"] > first["depth"][-1]["stamp_ns"]


def test_malformed_cdr_from_a_peer_is_counted_by_topic_and_valid_commands_still_work(tmp_path):
    d = domain()
    sim = twin("sim-robot", SCENE, "--domain-id", d, "--duration", 12, "--sensor", "clean", "--resolution",
               "212x120")
    bag = tmp_path / "bag"
    rec = twin("record", bag, "--domain-id", d, "--duration", 11)
    Peer("garbage", d, tmp_path / "g.json", "--topic", "/cmd_vel", "--count", 10, "--subscribers", 2,
         "--wait-match", 60).result()
    code, out, err = finish(sim)
    rec_code, rec_out, rec_err = finish(rec)
    assert code == 0 and rec_code == 0, err + rec_err
    assert "malformed: /cmd_vel 10" in out and summary_numbers(out)["commands"] == 10, out
    assert "malformed (dropped by DDS): /cmd_vel 10" in rec_out, rec_out  # cyclonedds checks CDR first
    assert "/cmd_vel: malformed CDR from a peer" in err, err


def test_drive_policy_waiting_on_a_silent_topic_names_it_and_what_it_hears(tmp_path):
    from policy.agent import Agent, preset

    ckpt = tmp_path / "checkpoint.pt"
    torch.save({"agent": Agent(preset("lnd3qn"), 7, seed=0, device=torch.device("cpu")).state_dict()}, ckpt)
    path, _ = _frames(tmp_path, n=2)
    d = domain()
    # Two silence reports (at 5 and 10 s): on a loaded machine discovery can miss the first. The camera
    # outlives drive-policy however slowly that starts, and is stopped once it is done.
    camera = Peer("camera", d, tmp_path / "sent.json", "--frames", path, "--hz", 5, "--seconds", 120,
                  "--depth-topic", "/camera/depth/image_raw", "--no-wait")
    code, _, err = finish(twin("drive-policy", ckpt, "--domain-id", d, "--duration", 12, "--log",
                               tmp_path / "log.jsonl"))
    camera.stop()
    assert code == 0, err
    assert f"{DEPTH}: no depth for" in err, err
    assert "no publisher of /camera/depth/image_rect_raw" in err and "/camera/depth/image_raw" in err, err
