"""The twin's depth at any camera pose and intrinsics: what twin-follows-real renders at each real frame.

The scene is built once; the robot is parked far away (the real robot's camera does not see its own
body) and a free camera is moved to each requested optical-frame pose. Persons stand at their starts;
person_mask() says which pixels show them.
"""

from __future__ import annotations

import numpy as np

from scenes.contract import Intrinsics
from scenes.spec import Pose2D, SceneSpec
from twin.camera import DepthCamera, DepthCameraConfig
from twin.world import build_world

PARKED = Pose2D(1000.0, 1000.0, 0.0)
"""Where the robot waits, out of every view."""


class PoseRenderer:
    """Renders exact (clean) depth at world poses of the optical frame (z forward, x right, y down)."""

    def __init__(self, spec: SceneSpec, camera: DepthCameraConfig | None = None):
        import sapien

        self._sapien = sapien
        self.camera_config = camera or DepthCameraConfig()
        self.world = build_world(spec)
        self.world.robot.set_pose(PARKED)
        self.mount = sapien.Entity()
        self.world.scene.add_entity(self.mount)
        self._cameras: dict[Intrinsics, DepthCamera] = {}
        self._person_ids = np.array(sorted({e.per_scene_id for p in self.world.persons for e in p.entities}))
        # The first picture builds the renderer's pipelines (seconds on lavapipe); take it now, not when the
        # first live frame is waiting.
        warm = self.camera_config.native.scaled(16, 16)
        self.render(np.eye(4), warm)
        del self._cameras[warm]

    @property
    def has_persons(self) -> bool:
        """Whether the scene has persons (then person_mask() means something)."""
        return self._person_ids.size > 0

    def _camera(self, intrinsics: Intrinsics) -> DepthCamera:
        cam = self._cameras.get(intrinsics)
        if cam is None:
            cam = DepthCamera(self.mount, intrinsics, self.camera_config)
            self._cameras[intrinsics] = cam
        return cam

    def render(self, optical_pose: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
        """Depth (m, 0 = invalid) seen from a 4x4 optical-frame pose."""
        cam = self._camera(intrinsics)
        self.mount.set_pose(self._sapien.Pose(np.asarray(optical_pose, np.float32)))
        self.world.scene.update_render()
        cam.render()
        return cam.depth()

    def person_mask(self, intrinsics: Intrinsics) -> np.ndarray:
        """Pixels of the last render() at these intrinsics that show one of the scene's persons."""
        return np.isin(self._camera(intrinsics).segmentation(), self._person_ids)

    def close(self) -> None:
        """Releases the cameras and the scene."""
        self._cameras.clear()
        self.world.close()
