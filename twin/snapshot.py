"""Colour pictures of the twin from an outside camera (the `default` shader), e.g. to see the robot itself."""

from __future__ import annotations

import numpy as np

from twin.rendering import COLOR_SHADER, DEPTH_SHADER


def look_at_pose(eye: np.ndarray, target: np.ndarray):
    """A SAPIEN camera pose (x forward, y left, z up) at `eye` looking at `target`."""
    import sapien

    forward = (target - eye) / np.linalg.norm(target - eye)
    left = np.cross([0.0, 0.0, 1.0], forward)
    left /= np.linalg.norm(left)
    up = np.cross(forward, left)
    m = np.eye(4)
    m[:3, :3] = np.stack([forward, left, up], axis=1)
    m[:3, 3] = eye
    return sapien.Pose(m)


def render_rgb(scene, eye, target, width: int = 640, height: int = 480, fovy_deg: float = 50.0) -> np.ndarray:
    """RGB uint8 image of `scene` seen from `eye` towards `target`; the camera is removed afterwards."""
    import sapien

    sapien.render.set_camera_shader_dir(COLOR_SHADER)
    try:
        entity = sapien.Entity()
        cam = sapien.render.RenderCameraComponent(width, height)
        cam.set_fovy(np.radians(fovy_deg), compute_x=True)
        cam.near, cam.far = 0.02, 50.0
        entity.add_component(cam)
        entity.set_pose(look_at_pose(np.asarray(eye, float), np.asarray(target, float)))
        scene.add_entity(entity)
        scene.update_render()
        cam.take_picture()
        rgba = cam.get_picture("Color")
        scene.remove_entity(entity)
    finally:
        sapien.render.set_camera_shader_dir(DEPTH_SHADER)
    return (np.clip(rgba[..., :3], 0, 1) * 255).astype(np.uint8)


def robot_portrait(sim, width: int = 640, height: int = 480) -> np.ndarray:
    """The robot seen from the front-left, a little above, at its current pose."""
    pose = sim.robot.pose()
    c, s = np.cos(pose.yaw), np.sin(pose.yaw)
    eye = np.array([pose.x + 0.9 * c - 0.6 * s, pose.y + 0.9 * s + 0.6 * c, 0.55])
    return render_rgb(sim.world.scene, eye, np.array([pose.x, pose.y, 0.12]), width, height, fovy_deg=40)
