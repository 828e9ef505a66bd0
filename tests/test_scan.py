"""Scan to twin: render the twin, fuse its depth into a mesh, build a scene from it, re-render: the
depth error is small; meshes and folders go through `twin scenes from-scan`."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from real.follow import Pair
from real.frames import planar_matrix
from real.pairs_io import PairWriter
from real.scan import scene_from_frames
from scenes.catalog import resolve_scene
from scenes.contract import D435_DEPTH
from scenes.spec import load_spec
from twin.pose_render import PoseRenderer

SCENE = "real_a_two_boxes_wall"
K = D435_DEPTH.scaled(212, 120)
OPTICAL_IN_BASE = np.array([[0, 0, 1, 0.12], [-1, 0, 0, 0], [0, -1, 0, 0.245], [0, 0, 0, 1]], float)


@pytest.fixture(scope="module")
def turn_in_place():
    """16 views turning on the spot at the scene's start, as a robot scanning its room would take."""
    spec = resolve_scene(SCENE)
    renderer = PoseRenderer(spec)
    s = spec.robot_start
    poses = [planar_matrix(s.x, s.y, 2 * math.pi * i / 16) @ OPTICAL_IN_BASE for i in range(16)]
    frames = [(renderer.render(p, K), K, p) for p in poses]
    renderer.close()
    return frames


def above_floor(depth: np.ndarray, pose: np.ndarray) -> np.ndarray:
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    pts = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], 1) @ pose[:3, :3].T + pose[:3, 3]
    mask = np.zeros(depth.shape, bool)
    mask[v[pts[:, 2] > 0.05], u[pts[:, 2] > 0.05]] = True
    return mask


def test_fused_twin_re_renders_with_small_depth_error(turn_in_place, tmp_path):
    spec = scene_from_frames(turn_in_place, tmp_path / "room.yaml")
    again = PoseRenderer(load_spec(tmp_path / "room.yaml"))
    errors, coverage = [], []
    for depth, k, pose in turn_in_place:
        walls = above_floor(depth, pose)  # the floor is the twin's own in both: leave it out
        new = again.render(pose, k)
        both = walls & (new > 0)
        errors.append(np.abs(depth[both] - new[both]))
        coverage.append(both.sum() / walls.sum())
    again.close()
    err = np.concatenate(errors)
    assert np.median(err) < 0.01 and np.percentile(err, 90) < 0.04  # voxels of 2 cm
    assert min(coverage) > 0.95
    assert spec.obstacles[0].shape == "mesh" and (tmp_path / "room_mesh.ply").exists()


def test_twin_scenes_from_scan_takes_pairs_and_meshes(turn_in_place, tmp_path):
    with PairWriter(tmp_path / "pairs", "folder") as w:
        for i, (depth, k, pose) in enumerate(turn_in_place):
            w.write(Pair(i, depth, depth, pose, k))
    run = subprocess.run([sys.executable, "-m", "twin.cli", "scenes", "from-scan", str(tmp_path / "pairs"),
                          "--out", str(tmp_path / "a" / "room.yaml")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    mesh = tmp_path / "a" / "room_mesh.ply"
    run = subprocess.run([sys.executable, "-m", "twin.cli", "scenes", "from-scan", str(mesh), "--out",
                          str(tmp_path / "b" / "again.yaml")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert load_spec(tmp_path / "b" / "again.yaml").obstacles[0].path == "again_mesh.ply"


def test_a_folder_without_poses_is_a_clear_error(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "x_depth.png"), np.full((8, 8), 5000, np.uint16))
    (tmp_path / "meta.json").write_text('{"depth": {"scale_m_per_unit": 0.0002}, "files": {"x_depth.png": '
                                        '{"intrinsics": {"fx": 5, "fy": 5, "cx": 4, "cy": 4}}}}')
    run = subprocess.run([sys.executable, "-m", "twin.cli", "scenes", "from-scan", str(tmp_path), "--out",
                          str(tmp_path / "o.yaml")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and "no posed frames" in run.stderr and "Traceback" not in run.stderr


def test_a_y_down_world_is_turned_and_seated_on_its_fitted_floor_and_its_poses_map_into_the_scene(
        turn_in_place, tmp_path, caplog):
    """The same views in a KinectFusion / 7-Scenes style world (y down, origin 1.3 m above the floor). Read as z
    up, the room would lie on its side (the warning says so); with --world-up -y the twin re-renders the views,
    mapped by the scan transform, within the voxel size, and the robot starts where the first view was taken."""
    from real.scan import UP_ROTATIONS, scene_from_scan

    y_down = np.eye(4)
    y_down[:3, :3] = UP_ROTATIONS["-y"].T  # z-up world -> y-down world
    y_down[:3, 3] = (0.4, 1.3, -0.2)
    frames = [(d, k, y_down @ p) for d, k, p in turn_in_place]
    spec = scene_from_frames(frames, tmp_path / "room.yaml", up="-y")
    transform = scene_from_scan(tmp_path / "room.yaml")
    again = PoseRenderer(load_spec(tmp_path / "room.yaml"))
    errors = []
    for (depth, k, pose), (_, _, original) in zip(frames, turn_in_place, strict=True):
        walls = above_floor(depth, original)
        new = again.render(transform @ pose, k)
        both = walls & (new > 0)
        assert both.sum() > 0.9 * walls.sum()
        errors.append(np.abs(depth[both] - new[both]))
    again.close()
    err = np.concatenate(errors)
    assert np.median(err) < 0.01 and np.percentile(err, 90) < 0.04
    # The scene frame is the z-up world up to a shift: the start is the first view's, under its camera.
    first = transform @ frames[0][2]
    assert (spec.robot_start.x, spec.robot_start.y) == pytest.approx((first[0, 3], first[1, 3]), abs=1e-3)
    assert abs(spec.robot_start.yaw) < 0.01
    assert "floor looks like" not in caplog.text  # the stated up agrees with the floor the depth shows
    with caplog.at_level("WARNING"):
        scene_from_frames(frames, tmp_path / "sideways.yaml", up="z")
    assert "bottom of the -y axis" in caplog.text and "--world-up -y" in caplog.text


def test_the_fitted_floor_is_the_floor_not_the_lowest_point(tmp_path):
    """A floor plane at z = 0 with 1.5 cm of scan noise and a box on it: seated by its lowest point the box
    would sink by the noise; the fitted floor keeps it within 3 mm."""
    import trimesh

    from real.scan import fit_floor

    rng = np.random.default_rng(0)
    xs, ys = np.meshgrid(np.linspace(-2, 2, 81), np.linspace(-2, 2, 81))
    zs = np.clip(rng.normal(0, 0.005, xs.shape), -0.015, 0.015)
    zs[0, 0] = -0.015  # the lowest point, a noise spike
    floor = trimesh.Trimesh(np.stack([xs.ravel(), ys.ravel(), zs.ravel()], 1),
                            trimesh.creation.box().faces[:0], process=False)
    grid = np.arange(81 * 81).reshape(81, 81)
    faces = np.concatenate([np.stack([grid[:-1, :-1].ravel(), grid[1:, :-1].ravel(), grid[:-1, 1:].ravel()], 1),
                            np.stack([grid[1:, :-1].ravel(), grid[1:, 1:].ravel(), grid[:-1, 1:].ravel()], 1)])
    box = trimesh.creation.box((0.5, 0.5, 0.8))
    box.apply_translation((0.5, 0.5, 0.4))
    vertices = np.concatenate([floor.vertices, box.vertices])
    triangles = np.concatenate([faces, box.faces + len(floor.vertices)])
    assert abs(fit_floor(vertices, triangles)) < 0.003 and vertices[:, 2].min() <= -0.015
