"""The tracked robot's URDF: envelope, masses, joints, frames; loads with yourdfpy and SAPIEN."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import yourdfpy

from twin.robot import default_urdf, read_geometry

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def urdf() -> yourdfpy.URDF:
    return yourdfpy.URDF.load(str(default_urdf()))


def test_committed_urdf_and_meshes_match_their_generator():
    spec = importlib.util.spec_from_file_location("gen", ROOT / "scripts" / "make_robot_assets.py")
    gen = importlib.util.module_from_spec(spec)
    sys.modules["gen"] = gen  # dataclasses look their module up here
    try:
        spec.loader.exec_module(gen)
    finally:
        del sys.modules["gen"]
    for rel, content in gen.build().items():
        on_disk = (default_urdf().parent / rel).read_bytes()
        assert on_disk == (content if isinstance(content, bytes) else content.encode()), rel


def test_total_mass_is_35_kg(urdf):
    assert sum(link.inertial.mass for link in urdf.robot.links if link.inertial) == pytest.approx(35.0)


def test_every_inertia_is_physically_valid(urdf):
    for link in urdf.robot.links:
        if not link.inertial:
            continue
        eig = np.linalg.eigvalsh(link.inertial.inertia)
        assert (eig > 0).all(), link.name
        a, b, c = eig
        assert a + b >= c - 1e-12, f"{link.name}: triangle inequality"


def test_base_envelope_is_043_by_037_by_018_m(urdf):
    corners = []
    for name in ("base_link", "left_track", "right_track"):
        to_base = urdf.get_transform(name, "base_link")
        for c in urdf.link_map[name].collisions:
            half = np.asarray(c.geometry.box.size) / 2
            local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
            pts = (c.origin[:3, :3] @ local.T).T + c.origin[:3, 3]
            corners.append((to_base[:3, :3] @ pts.T).T + to_base[:3, 3])
    pts = np.concatenate(corners)
    np.testing.assert_allclose(pts.max(0) - pts.min(0), [0.43, 0.37, 0.18], atol=1e-9)
    assert pts.min(0)[2] == pytest.approx(0.0)


def test_each_track_has_a_drive_sprocket_and_road_wheels_on_continuous_joints(urdf):
    for side in ("left", "right"):
        wheels = {name: j for name, j in urdf.joint_map.items() if name.startswith(side) and j.type == "continuous"}
        assert f"{side}_sprocket_joint" in wheels
        assert sum("road_wheel" in n for n in wheels) >= 3
        for joint in wheels.values():
            assert joint.parent == f"{side}_track"
            np.testing.assert_allclose(joint.axis, [0, 1, 0])


def test_track_collision_matches_the_track_footprint(urdf):
    geo = read_geometry(str(default_urdf()))
    box = urdf.link_map["left_track"].collisions[0].geometry.box.size
    assert box[0] == pytest.approx(0.43)
    assert geo.width == pytest.approx(0.37)
    assert geo.gauge == pytest.approx(0.37 - box[1])


def test_pan_and_tilt_are_revolute_with_limits(urdf):
    pan, tilt = urdf.joint_map["pan_joint"], urdf.joint_map["tilt_joint"]
    assert pan.type == tilt.type == "revolute"
    np.testing.assert_allclose(pan.axis, [0, 0, 1])
    np.testing.assert_allclose(tilt.axis, [0, 1, 0])
    for j in (pan, tilt):
        assert j.limit.lower < 0 < j.limit.upper
        assert j.limit.effort > 0 and j.limit.velocity > 0


def test_camera_frames_follow_realsense_naming_and_rep103(urdf):
    assert {"camera_link", "camera_depth_frame", "camera_depth_optical_frame", "lidar_link"} <= set(urdf.link_map)
    t = urdf.get_transform("camera_depth_optical_frame", "camera_link")
    # Optical frame: z forward (= camera_link x), x right (= -y), y down (= -z).
    np.testing.assert_allclose(t[:3, 2], [1, 0, 0], atol=1e-9)
    np.testing.assert_allclose(t[:3, 0], [0, -1, 0], atol=1e-9)
    np.testing.assert_allclose(t[:3, 1], [0, 0, -1], atol=1e-9)


def test_tilting_down_points_the_optical_axis_below_the_horizon(urdf):
    urdf.update_cfg({"tilt_joint": 0.4})
    z_axis = urdf.get_transform("camera_depth_optical_frame", "base_link")[:3, 2]
    assert z_axis[2] == pytest.approx(-np.sin(0.4))
    urdf.update_cfg({"tilt_joint": 0.0})


def test_urdf_loads_in_sapien_with_every_link_and_joint(urdf):
    from twin.rendering import new_scene

    scene = new_scene(0.01)
    art = scene.create_urdf_loader().load(str(default_urdf()))
    assert {link.name for link in art.links} == set(urdf.link_map)
    assert {j.name for j in art.active_joints} == {n for n, j in urdf.joint_map.items() if j.type != "fixed"}
    assert sum(link.mass for link in art.links) == pytest.approx(35.0, rel=1e-4)
