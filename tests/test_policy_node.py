"""The policy node: shared preprocessing, 5 Hz decisions logged with Q-values, the stale / invalid depth
watchdog, and `twin drive-policy --sim` driving the twin in another process over DDS."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from live_helpers import domain
from samples import STAMP, depth_m

from policy.agent import Agent, preset
from policy.checkpoint import TrainedPolicy
from policy.planner_shield import ShieldConfig
from real.config import BridgeConfig
from real.dds import DdsTransport
from real.frames import rotation_quaternion
from real.messages import CameraInfo, DepthImage, Odometry, TFMessage, Transform, Twist, deserialize, serialize
from real.policy_node import PolicyNode, PolicyNodeConfig
from real.transport import Sample
from scenes.contract import D435_DEPTH, Intrinsics, ObservationContract, preprocess_depth
from twin.robot import urdf_optical_in_base


def policy() -> TrainedPolicy:
    return TrainedPolicy(agent(), ObservationContract(), Path("untrained.pt"))


def agent() -> Agent:
    return Agent(preset("lnd3qn"), 7, seed=0, device=torch.device("cpu"))


@pytest.fixture()
def node(tmp_path):
    d = domain()
    transport = DdsTransport(d)
    n = PolicyNode(policy(), transport, PolicyNodeConfig(depth_timeout_s=0.3, bridge=BridgeConfig(domain_id=d)),
                   decision_log=tmp_path / "decisions.jsonl")
    yield n
    n.close()
    transport.close()


def frame(seed: int = 0, encoding: str = "16UC1") -> Sample:
    data = serialize(DepthImage.from_metres(depth_m(480, 848, seed=seed), STAMP + seed, "cam", encoding))
    return Sample("/camera/depth/image_rect_raw", DepthImage.ROS_TYPE, data, STAMP + seed)


def test_depth_goes_through_the_training_preprocessing(node):
    node.on_depth(frame(1, "32FC1"))
    expected = preprocess_depth(DepthImage.from_metres(depth_m(480, 848, seed=1), 0, "cam", "32FC1").metres())
    np.testing.assert_array_equal(node.latest, expected)
    assert node.latest.shape == (128, 160)


def test_no_depth_stale_depth_and_invalid_depth_all_stop_the_robot(node, tmp_path):
    assert node.tick().reason == "no depth" and node.decisions[-1].v == 0.0
    node.on_depth(frame(2))
    moving = node.tick()
    assert moving.reason == "policy" and moving.v in (0.4, 1.2) and len(moving.q_values) == 7
    assert moving.action == int(np.argmax(moving.q_values))
    time.sleep(0.4)  # past the 0.3 s timeout
    stale = node.tick()
    assert stale.reason == "stale depth" and (stale.v, stale.w) == (0.0, 0.0)
    zeros = serialize(DepthImage.from_metres(np.zeros((480, 848), np.float32), STAMP, "cam"))
    node.on_depth(Sample("/d", DepthImage.ROS_TYPE, zeros, STAMP))
    assert node.tick().reason == "invalid depth"
    lines = [json.loads(x) for x in (tmp_path / "decisions.jsonl").read_text().splitlines()]
    assert [x["reason"] for x in lines] == ["no depth", "policy", "stale depth", "invalid depth"]
    assert lines[1]["q_values"] == moving.q_values and lines[1]["stamp_ns"] > 0


def test_every_decision_is_published_on_cmd_vel(node):
    listener = DdsTransport(node.config.bridge.domain_id)
    listener.subscribe(node.config.bridge.cmd_vel, Twist.ROS_TYPE)
    end = time.time() + 15
    while node.transport.matched(node.config.bridge.cmd_vel.name) == 0 and time.time() < end:
        time.sleep(0.05)
    node.on_depth(frame(3))
    sent = [node.tick() for _ in range(3)]
    got = []
    while len(got) < 3 and time.time() < end:
        got += listener.receive(0.2)
    commands = [deserialize(s.data, s.ros_type) for s in got]
    assert [(c.v, c.w) for c in commands] == [(d.v, d.w) for d in sent]


def test_the_stack_restarts_after_a_stop_as_the_env_fills_it_at_reset(node):
    node.on_depth(frame(4))
    node.tick()
    first = node.latest
    assert len(node.policy.stack) == 4 and all((f == first).all() for f in node.policy.stack)
    node.on_depth(frame(5))
    node.tick()
    assert (node.policy.stack[-1] == node.latest).all() and (node.policy.stack[0] == first).all()


def test_drive_policy_sim_drives_the_twin_in_another_process_with_a_planner_shield_on_its_camera_info(tmp_path):
    ckpt = tmp_path / "checkpoint.pt"
    torch.save({"agent": agent().state_dict()}, ckpt)
    log = tmp_path / "decisions.jsonl"
    run = subprocess.run([sys.executable, "-m", "twin.cli", "drive-policy", str(ckpt), "--sim",
                          "real_a_two_boxes_wall", "--duration", "4", "--log", str(log), "--planner-shield", "4"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    decisions = [json.loads(x) for x in log.read_text().splitlines()]
    # 5 Hz for 4 s, then a stop; a loaded machine skips a late tick rather than sending a burst of them
    assert len(decisions) >= 15 and decisions[-1]["reason"] == "shutdown"
    # An untrained policy may well drive into the wall: then the depth is too close to be valid and the
    # watchdog stops it, which is also what this checks.
    assert {d["reason"] for d in decisions} <= {"policy", "invalid depth", "stale depth", "no camera_info",
                                                "shutdown"}
    policy_decisions = [d for d in decisions if d["reason"] == "policy"]
    assert len(policy_decisions) >= 5
    # the twin's CameraInfo reached the shield over DDS: every decision by the policy was vetted
    assert all(isinstance(d["vetoed"], bool) for d in policy_decisions)
    assert re.search(r"planner shield: \d+ vetoed; camera mount from /tf", run.stdout), run.stdout  # the twin's tf
    by_odometry, shielded = map(int, re.search(r"memory moved by /odom in (\d+) of (\d+)", run.stdout).groups())
    assert shielded == len(policy_decisions) and by_odometry >= shielded / 2, run.stdout  # the twin's /odom
    received = int(re.search(r"(\d+) commands", run.stdout).group(1))
    assert received >= 15, run.stdout


def wall(distance_m: float) -> Sample:
    """A flat wall square to the camera's view, `distance_m` ahead of its lens, filling the frame."""
    data = serialize(DepthImage.from_metres(np.full((480, 848), distance_m, np.float32), STAMP, "cam"))
    return Sample("/camera/depth/image_rect_raw", DepthImage.ROS_TYPE, data, STAMP)


def camera_info(intrinsics) -> Sample:
    data = serialize(CameraInfo.from_intrinsics(intrinsics, STAMP, "cam"))
    return Sample("/camera/depth/camera_info", CameraInfo.ROS_TYPE, data, STAMP)


@pytest.fixture()
def shielded_node(tmp_path):
    d = domain()
    transport = DdsTransport(d)
    config = PolicyNodeConfig(bridge=BridgeConfig(domain_id=d), planner_shield=ShieldConfig(4))
    n = PolicyNode(policy(), transport, config, decision_log=tmp_path / "decisions.jsonl")
    table = n.contract.actions.actions
    fast = max((i for i, a in enumerate(table) if a.component == "v"), key=lambda i: table[i].value)
    ranking = -np.arange(len(table), dtype=float)[None]
    ranking[0, fast] = 1.0  # full speed ahead first, whatever the depth shows
    n.policy.agent.ranked_values = lambda obs, commands=None: (ranking, ranking)
    yield n, fast
    n.close()
    transport.close()


def test_a_planner_shield_holds_the_robot_until_camera_info_then_vetoes_a_dash_at_a_near_wall(shielded_node):
    node, fast = shielded_node
    node.on_depth(wall(1.0))
    assert node.tick().reason == "no camera_info"  # no intrinsics: the planner cannot place the wall
    node.on_camera_info(camera_info(D435_DEPTH))
    node.on_depth(wall(1.0))  # fresh: building the planner took longer than the stale-depth timeout
    dash = node.tick()
    assert dash.reason == "policy" and dash.vetoed and dash.action != fast
    assert dash.q_values[fast] == max(dash.q_values)  # the log keeps the network's own values
    node.policy.reset()  # a new start: the planner forgets the near wall
    node.on_depth(wall(8.0))
    open_road = node.tick()
    assert open_road.reason == "policy" and open_road.action == fast and open_road.vetoed is False


def test_the_shields_planner_sees_through_the_cameras_own_intrinsics(shielded_node):
    node, _ = shielded_node
    for fx in (430.0, 215.0):  # a narrower lens, then a wider one: the wall spans wider
        node.on_camera_info(camera_info(Intrinsics(848, 480, fx, fx, 424.0, 240.0)))
        node.policy.reset()
        node.on_depth(wall(1.0))
        node.tick()
        planner = node.policy.shield[1]
        points = planner.obstacle_points
        lens = urdf_optical_in_base()[0, 3]
        half_width = 1.0 * 424.0 / fx  # at 1 m depth, the frame's edge columns
        assert np.allclose(points[:, 0], 1.0 + lens, atol=0.05)
        assert abs(np.abs(points[:, 1]).max() - half_width) < 0.1



def camera_chain(optical_in_base: np.ndarray) -> list[Sample]:
    """The camera on a two-link chain as robot_state_publisher sends a pan-tilt head: the moving joint
    (base_link -> head, here its turn) on /tf, the fixed link (head -> optical, the lens's offset) on /tf_static."""
    turn = Transform(STAMP, "base_link", "head", np.zeros(3), rotation_quaternion(optical_in_base[:3, :3]))
    lens = Transform(STAMP, "head", "camera_depth_optical_frame", optical_in_base[:3, :3].T @ optical_in_base[:3, 3],
                     np.array([0.0, 0.0, 0.0, 1.0]))
    return [Sample(topic, TFMessage.ROS_TYPE, serialize(TFMessage([t])), STAMP)
            for topic, t in (("/tf_static", lens), ("/tf", turn))]


def test_the_shields_planner_sees_from_the_camera_pose_chained_from_tf_and_tf_static_so_a_turned_head_frees_the_road(
        shielded_node):
    node, fast = shielded_node
    node.on_camera_info(camera_info(D435_DEPTH))
    node.on_depth(wall(1.0))
    assert node.tick().vetoed  # the URDF's mount, head at rest: the wall is ahead
    static, moving = camera_chain(urdf_optical_in_base(pan=np.pi / 2))  # the head turned to the left
    node.dispatch([static])
    assert node.mount is None  # half a chain
    node.dispatch([moving])
    node.policy.reset()
    node.on_depth(wall(1.0))
    aside = node.tick()
    assert aside.action == fast and aside.vetoed is False  # the same wall is beside the road now
    points = node.policy.shield[1].obstacle_points
    assert np.allclose(points[:, 1], 1.0 + urdf_optical_in_base(pan=np.pi / 2)[1, 3], atol=0.05)
    node.on_camera_info(camera_info(Intrinsics(848, 480, 430.0, 430.0, 424.0, 240.0)))  # new intrinsics, new planner
    node.policy.reset()
    node.on_depth(wall(1.0))
    assert node.tick().vetoed is False  # ... which keeps the mount tf gave


def odometry(stamp_ns: int, yaw: float) -> Sample:
    data = serialize(Odometry.planar(stamp_ns, 0.0, 0.0, yaw, 0.0, 0.0, "odom", "base_link"))
    return Sample("/odom", Odometry.ROS_TYPE, data, stamp_ns)


def test_the_shields_memory_moves_by_odometry_so_a_track_that_slips_into_a_turn_keeps_the_wall_where_it_is(
        shielded_node):
    node, _ = shielded_node
    node.on_camera_info(camera_info(D435_DEPTH))
    node.dispatch([odometry(STAMP, 0.0)])
    node.on_depth(wall(1.0))
    node.tick()
    # The command said straight on, but the robot turned a quarter to the left on the spot (its tracks slipped).
    node.dispatch([odometry(STAMP + 200_000_000, np.pi / 2)])
    node.on_depth(wall(8.0))
    node.tick()
    assert node.odom_moves == 1
    points = node.policy.shield[1].obstacle_points
    ahead = 1.0 + urdf_optical_in_base()[0, 3]
    old = np.abs(points[:, 1] + ahead) < 0.06  # the near wall, now on the right
    assert old.sum() > 10
    assert np.all(old | (points[:, 0] > 7.5)), points[~old & (points[:, 0] <= 7.5)]  # else the far wall only


def test_a_shield_boxed_in_for_most_of_its_first_decisions_warns_once_that_the_policy_drives_unvetted(
        shielded_node, caplog):
    from real.policy_node import BLIND_AFTER_DECISIONS

    node, _ = shielded_node
    node.on_camera_info(camera_info(D435_DEPTH))
    for _ in range(BLIND_AFTER_DECISIONS + 5):
        node.on_depth(wall(0.05))  # a wall at the lens: every manoeuvre is blocked from its first step
        assert node.tick().reason == "policy"
    warnings = [r.getMessage() for r in caplog.records if "planner shield found no escape" in r.getMessage()]
    assert len(warnings) == 1 and warnings[0].startswith(f"after {BLIND_AFTER_DECISIONS} shielded decisions")
    assert "in 100 % of its" in warnings[0] and "--shield-preset stereo" in warnings[0]
