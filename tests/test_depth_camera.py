"""The depth camera in SAPIEN (lavapipe): intrinsics, exact metric depth, invalid pixels, pose, segmentation."""

from __future__ import annotations

import numpy as np
import pytest
from samples import open_floor, wall_ahead

from scenes.contract import D435_DEPTH, preprocess_depth
from scenes.spec import Box, Pose2D
from twin.camera import DepthCameraConfig
from twin.sim import SimConfig, TwinSim

CAMERA_X = 0.12  # camera_link ahead of base_link (URDF)


@pytest.fixture(scope="module")
def wall_sim():
    sim = TwinSim(open_floor(walls=[wall_ahead(3.0)]), SimConfig(native_view=True))
    yield sim
    sim.close()


def test_d435_depth_intrinsics_are_848x480_about_87_by_58_degrees():
    h, v = D435_DEPTH.fov_deg
    assert (D435_DEPTH.width, D435_DEPTH.height) == (848, 480)
    assert 85 < h < 91 and 56 < v < 60


def test_policy_view_is_128x160_with_the_native_field_of_view():
    k = DepthCameraConfig().policy_intrinsics()
    assert (k.height, k.width) == (128, 160)
    np.testing.assert_allclose(k.fov_deg, D435_DEPTH.fov_deg)


def test_depth_of_a_wall_ahead_is_its_exact_distance_along_the_optical_axis(wall_sim):
    wall_sim.render()
    for view in ("policy", "native"):
        depth = wall_sim.depth(view)
        k = wall_sim.cameras[view].intrinsics
        row = int(k.cy) - 5  # above the horizon: the wall, not the floor
        centre = depth[row - 3: row + 3, int(k.cx) - 3: int(k.cx) + 3]
        # Depth is z along the optical axis, so every wall pixel reads the same.
        np.testing.assert_allclose(centre, 3.0 - CAMERA_X, atol=1e-3)


def test_native_view_resized_matches_the_policy_view(wall_sim):
    wall_sim.render()
    resized = preprocess_depth(wall_sim.depth("native"))
    policy = wall_sim.depth("policy")
    assert ((resized > 0) == (policy > 0)).mean() > 0.97
    both = (resized > 0) & (policy > 0)
    assert np.median(np.abs(resized[both] - policy[both])) < 0.02


def test_pixels_beyond_range_or_without_surface_are_zero():
    far = open_floor(walls=[wall_ahead(10.5)], size=(40.0, 40.0))
    sim = TwinSim(far)
    sim.render()
    depth = sim.depth()
    k = sim.cameras["policy"].intrinsics
    assert depth[: int(k.cy) - 2].max() == 0.0  # the wall is beyond max_depth; above it is sky
    assert depth[-1].min() > 0  # the floor close by is valid
    sim.close()


def test_surfaces_closer_than_min_depth_are_invalid():
    sim = TwinSim(open_floor(walls=[wall_ahead(0.3, thickness=0.05)]))
    sim.render()
    k = sim.cameras["policy"].intrinsics
    assert sim.depth()[int(k.cy), int(k.cx)] == 0.0  # 0.18 m from the camera, under the 0.2 m minimum
    sim.close()


def test_image_x_points_to_the_robot_right():
    sim = TwinSim(open_floor(Box(center=(2.0, -0.8), size=(0.4, 0.4, 1.0))))
    sim.render()
    depth = sim.depth()
    h, w = depth.shape
    near = (depth > 0) & (depth < 2.5)
    near[h // 2:] = False  # ignore the floor
    cols = np.nonzero(near)[1]
    assert cols.size > 0 and cols.mean() > w / 2
    sim.close()


def test_pan_and_tilt_move_the_camera_with_the_urdf_optical_frame(wall_sim):
    wall_sim.robot.set_head(0.0, 0.5)
    wall_sim.render()
    pose = wall_sim.cameras["policy"].pose_matrix()
    np.testing.assert_allclose(pose[:3, 2], [np.cos(0.5), 0, -np.sin(0.5)], atol=1e-5)
    k = wall_sim.cameras["policy"].intrinsics
    centre = wall_sim.depth()[int(k.cy), int(k.cx)]
    assert 0.3 < centre < 0.6  # looking down at the floor, camera 0.245 m up
    wall_sim.robot.set_head(0.6, 0.0)
    wall_sim.render()
    np.testing.assert_allclose(wall_sim.cameras["policy"].pose_matrix()[:3, 2], [np.cos(0.6), np.sin(0.6), 0],
                               atol=1e-5)
    wall_sim.reset()


def test_segmentation_labels_each_obstacle_with_its_entity():
    spec = open_floor(Box(center=(2.0, 0.5), size=(0.4, 0.4, 1.0)), Box(center=(2.0, -0.5), size=(0.4, 0.4, 1.0)))
    sim = TwinSim(spec)
    sim.render()
    seg = sim.segmentation()
    names = {sim.world.names.get(int(i)) for i in np.unique(seg)}
    assert {"obstacles[0]", "obstacles[1]", "floor"} <= names
    left_id = next(i for i, n in sim.world.names.items() if n == "obstacles[0]")
    cols = np.nonzero(seg == left_id)[1]
    assert cols.mean() < seg.shape[1] / 2  # y = +0.5 is the robot's left
    sim.close()


def test_turning_the_robot_turns_the_view():
    sim = TwinSim(open_floor(walls=[wall_ahead(3.0)], start=Pose2D(0, 0, np.pi)))
    sim.render()
    k = sim.cameras["policy"].intrinsics
    assert sim.depth()[int(k.cy) - 5, int(k.cx)] == 0.0  # facing away from the wall, 6 m of floor then sky
    sim.close()


def test_the_urdf_alone_places_the_camera_where_the_sapien_robot_carries_it(wall_sim):
    from twin.robot import urdf_optical_in_base

    for pan, tilt in ((0.0, 0.0), (0.3, 0.4)):
        wall_sim.robot.set_head(pan, tilt)
        np.testing.assert_allclose(urdf_optical_in_base(pan=pan, tilt=tilt), wall_sim.robot.optical_in_base(),
                                   atol=1e-5)
    wall_sim.reset()


def test_the_camera_chain_splits_as_robot_state_publisher_does_and_composes_to_the_mount(wall_sim):
    import itertools

    import yourdfpy

    from twin.robot import default_urdf

    urdf = yourdfpy.URDF.load(str(default_urdf()), build_scene_graph=True, load_meshes=False)
    wall_sim.robot.set_head(0.3, 0.4)
    chain = wall_sim.robot.camera_chain()
    assert chain[0].parent == "base_link" and chain[-1].child == "camera_depth_optical_frame"
    assert all(a.child == b.parent for a, b in itertools.pairwise(chain))
    by_child = {j.child: j for j in urdf.joint_map.values()}
    assert [link.moving for link in chain] == [by_child[link.child].type != "fixed" for link in chain]
    assert sum(link.moving for link in chain) == 2  # pan and tilt
    composed = np.linalg.multi_dot([link.transform for link in chain])
    np.testing.assert_allclose(composed, wall_sim.robot.optical_in_base(), atol=1e-6)
    wall_sim.reset()
