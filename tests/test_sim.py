"""TwinSim: track drive in physics, control/physics rates, collisions without tunnelling, clearance, rebuilds."""

from __future__ import annotations

import gc
import math
import resource

import numpy as np
import pytest
import trimesh
from samples import open_floor, wall_ahead

from scenes.spec import Box, Cylinder, Mesh, Pose2D
from twin.robot import default_urdf, read_geometry
from twin.sim import SimConfig, TwinSim
from twin.track_drive import TrackDriveConfig, integrate_planar

FRONT = 0.215  # base_link to the track's front edge (m)


def drive_until_hit(sim: TwinSim, v: float, w: float = 0.0, steps: int = 50):
    for _ in range(steps):
        outcome = sim.step(v, w)
        if outcome.collided:
            return outcome
    return outcome


def test_straight_drive_covers_commanded_speed_times_time():
    sim = TwinSim(open_floor())
    for _ in range(5):  # 1 s at 5 Hz
        sim.step(0.4, 0.0)
    pose = sim.robot.pose()
    assert pose.x == pytest.approx(0.4, abs=1e-3) and abs(pose.y) < 1e-4 and abs(pose.yaw) < 1e-4
    sim.close()


def test_arc_follows_the_unicycle_model():
    sim = TwinSim(open_floor())
    for _ in range(10):
        sim.step(0.4, math.pi / 6)
    x, y, yaw = integrate_planar(0, 0, 0, 0.4, math.pi / 6, 2.0)
    pose = sim.robot.pose()
    assert (pose.x, pose.y, pose.yaw) == pytest.approx((x, y, yaw), abs=5e-3)
    sim.close()


def test_drive_gauge_comes_from_the_urdf():
    sim = TwinSim(open_floor())
    assert sim.robot.drive.gauge == pytest.approx(read_geometry(str(default_urdf())).gauge)
    sim.close()


def test_expected_track_slip_is_compensated_so_the_robot_still_drives_straight():
    drive = TrackDriveConfig(slip_left=0.2, slip_right=0.05, icr_factor=1.3)
    sim = TwinSim(open_floor(), SimConfig(drive=drive))
    for _ in range(5):
        sim.step(0.4, 0.0)
    left, right = sim.robot.belt
    assert left > right  # the slipping left belt runs faster...
    pose = sim.robot.pose()
    assert pose.x == pytest.approx(0.4, abs=2e-3) and abs(pose.yaw) < 1e-3  # ...so the body goes straight
    sim.close()


def test_control_rate_sets_how_long_a_step_holds_the_command():
    sim = TwinSim(open_floor(), SimConfig(control_hz=10.0))
    assert sim.config.substeps == 10
    sim.step(1.2, 0.0)
    assert sim.robot.pose().x == pytest.approx(0.12, abs=1e-3)
    sim.close()


def test_physics_below_100_hz_is_rejected():
    with pytest.raises(ValueError, match="physics_hz"):
        SimConfig(physics_hz=50.0)


@pytest.mark.parametrize("thickness", [0.001, 0.01])
def test_thin_wall_stops_the_robot_at_1_2_mps_without_tunnelling(thickness):
    sim = TwinSim(open_floor(walls=[wall_ahead(2.0, thickness=thickness)]))
    outcome = drive_until_hit(sim, 1.2)
    assert outcome.collided and outcome.collided_with == "walls[0]"
    assert outcome.pose.x + FRONT == pytest.approx(2.0, abs=0.02)  # stopped at the wall, not behind it
    sim.close()


def test_collision_names_the_obstacle_and_the_substep():
    spec = open_floor(Box(center=(1.5, 0.0), size=(0.3, 0.3, 0.5)), Cylinder(center=(-1.5, 0), radius=0.2,
                                                                              height=1.0))
    sim = TwinSim(spec)
    outcome = drive_until_hit(sim, 0.4)
    assert outcome.collided_with == "obstacles[0]"
    assert 0 <= outcome.substep < sim.config.substeps
    sim.reset(Pose2D(0, 0, math.pi))
    assert drive_until_hit(sim, 0.4).collided_with == "obstacles[1]"
    sim.close()


def test_a_collision_is_detected_when_turning_into_an_obstacle_beside_the_robot():
    # 6.5 cm beside the left track; the footprint corners sweep out to 0.284 m when turning in place.
    sim = TwinSim(open_floor(Box(center=(0.0, 0.35), size=(0.6, 0.2, 0.5))))
    outcome = drive_until_hit(sim, 0.0, math.pi / 2)
    assert outcome.collided and outcome.collided_with == "obstacles[0]"
    sim.close()


def test_no_collision_in_open_space():
    sim = TwinSim(open_floor())
    assert not any(sim.step(1.2, math.pi / 6).collided for _ in range(30))
    sim.close()


def test_clearance_is_the_gap_between_footprint_and_nearest_obstacle():
    sim = TwinSim(open_floor(walls=[wall_ahead(2.0)]))
    assert sim.clearance_distance() == pytest.approx(2.0 - FRONT)
    sim.close()


def test_user_mesh_obstacle_is_solid_and_visible(tmp_path):
    trimesh.creation.icosphere(radius=0.3).export(tmp_path / "ball.obj")
    (tmp_path / "room.yaml").write_text(
        "name: mesh_room\nobstacles:\n- {shape: mesh, path: ball.obj, center: [1.5, 0.0]}\n")
    from scenes.catalog import resolve_scene

    spec = resolve_scene(tmp_path / "room.yaml")
    assert isinstance(spec.obstacles[0], Mesh)
    sim = TwinSim(spec)
    sim.render()
    k = sim.cameras["policy"].intrinsics
    # The sphere rests on the floor (centre 0.3 m up); the camera at 0.245 m looks at it.
    assert sim.depth()[int(k.cy), int(k.cx)] == pytest.approx(1.5 - 0.3 - 0.12, abs=0.03)
    assert sim.clearance_distance() == pytest.approx(1.5 - 0.3 - FRONT, abs=0.01)
    assert drive_until_hit(sim, 0.4).collided_with == "obstacles[0]"
    sim.close()


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def test_reset_1000_times_keeps_memory_flat():
    sim = TwinSim(open_floor(Box(center=(2, 0), size=(0.5, 0.5, 0.5))))
    for i in range(1100):
        if i == 100:
            gc.collect()
            base = rss_mb()
        sim.reset()
        sim.step(0.4, 0.1)
        sim.render()
    gc.collect()
    assert rss_mb() - base < 20
    sim.close()


@pytest.mark.slow
def test_rebuild_1000_times_does_not_leak_memory_or_vulkan_resources():
    spec = open_floor(Box(center=(2, 0), size=(0.5, 0.5, 0.5)), walls=[wall_ahead(4.0)])
    sim = TwinSim(spec)
    growth = []
    for i in range(1000):
        sim.load(spec)
        sim.render()
        assert sim.depth().max() > 0
        if i in (99, 999):
            gc.collect()
            growth.append(rss_mb())
    sim.close()
    # The first hundred builds warm caches; the next 900 must not add more than a few MB.
    assert growth[1] - growth[0] < 30, f"RSS grew {growth[1] - growth[0]:.1f} MB over 900 rebuilds"
    assert np.isfinite(growth).all()


def test_a_start_pose_inside_an_obstacle_is_refused_naming_robot_start():
    from scenes.spec import SceneSpecError

    with pytest.raises(SceneSpecError) as e:
        TwinSim(open_floor(Box(center=(0.1, 0.0), size=(0.5, 0.5, 0.5))))
    assert e.value.path == "robot_start"
