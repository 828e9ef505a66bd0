"""The RealSense-style depth camera: D435 depth intrinsics, mounted on the URDF's optical frame.

Depth is metric (m, float32) along the optical z axis, 0 where invalid: no surface, or outside
[min_depth, max_depth]. It comes from the 'minimal' shader's G-buffer depth, linearised exactly,
which is SAPIEN's fastest path to exact depth. Segmentation gives each pixel's SAPIEN entity id.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.contract import D435_DEPTH, D435_MAX_DEPTH_M, D435_MIN_DEPTH_M, POLICY_SIZE, Intrinsics
from twin.rendering import DEPTH_SHADER

# Local pose of a SAPIEN camera (x forward, y left, z up) inside an optical frame (z forward, x right,
# y down): the rotation whose columns are the camera axes in optical coordinates, as (w, x, y, z).
OPTICAL_TO_SAPIEN_CAMERA = (0.5, 0.5, -0.5, 0.5)


@dataclass(frozen=True)
class DepthCameraConfig:
    """Depth sensor settings."""

    native: Intrinsics = D435_DEPTH
    """Native depth intrinsics (RealSense D435 depth stream at 848x480, about 89 x 58 degrees)."""
    min_depth: float = D435_MIN_DEPTH_M
    """Closer surfaces read as invalid (0), as on a D435 (m)."""
    max_depth: float = D435_MAX_DEPTH_M
    """Farther surfaces read as invalid (0) (m)."""
    near: float = 0.05
    """Render near plane (m); below min_depth so the clipping never shows."""
    far: float = 20.0
    """Render far plane (m); above max_depth."""
    shader: str = DEPTH_SHADER
    """SAPIEN camera shader; 'minimal' is the fastest with exact depth (bench/env_step.py compares)."""
    policy_size: tuple[int, int] = POLICY_SIZE
    """(H, W) of the policy view (the paper's 128x160)."""

    def policy_intrinsics(self) -> Intrinsics:
        """The policy view: the native view resized, so the field of view is the same."""
        return self.native.scaled(self.policy_size[1], self.policy_size[0])


class DepthCamera:
    """A SAPIEN camera on the robot's optical frame, rendering depth at one resolution."""

    def __init__(self, mount_entity, intrinsics: Intrinsics, config: DepthCameraConfig):
        import sapien

        self.intrinsics, self.config = intrinsics, config
        sapien.render.set_camera_shader_dir(config.shader)
        cam = sapien.render.RenderCameraComponent(intrinsics.width, intrinsics.height)
        cam.set_perspective_parameters(config.near, config.far, intrinsics.fx, intrinsics.fy,
                                       intrinsics.cx, intrinsics.cy, 0.0)
        cam.set_local_pose(sapien.Pose([0, 0, 0], list(OPTICAL_TO_SAPIEN_CAMERA)))
        mount_entity.add_component(cam)
        self.component = cam
        self.unread = False
        """A picture was taken and not read yet (lavapipe may still be drawing it)."""

    def render(self) -> None:
        """Takes the picture; call scene.update_render() first, once for all cameras."""
        self.component.take_picture()
        self.unread = True

    def finish(self) -> None:
        """Waits until a picture taken and not yet read is drawn. lavapipe draws on its own threads, so
        the scene must not change (lights, materials, another update_render) under a picture still being
        drawn: that crashed lavapipe now and then."""
        if self.unread:
            self.component.get_picture("GbufferDepth")
            self.unread = False

    def depth(self) -> np.ndarray:
        """Metric depth (H, W) float32 in metres, 0 = invalid, from the last render()."""
        zbuf = self.component.get_picture("GbufferDepth")
        self.unread = False
        n, f = self.config.near, self.config.far
        depth = (n * f) / (f - zbuf * (f - n))
        invalid = (zbuf >= 1.0) | (depth < self.config.min_depth) | (depth > self.config.max_depth)
        depth[invalid] = 0.0
        return depth.astype(np.float32, copy=False)

    def segmentation(self) -> np.ndarray:
        """Per-pixel SAPIEN entity id (H, W) int32 from the last render(); 0 = nothing."""
        self.unread = False
        return self.component.get_picture("PositionSegmentation")[..., 3].copy()

    def pose_matrix(self) -> np.ndarray:
        """4x4 world pose of the optical frame (z forward, x right, y down)."""
        return self.component.entity.pose.to_transformation_matrix()
