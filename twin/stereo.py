"""Physics-grounded active stereo: SAPIEN renders the left and right infrared images, lit by a projected
dot pattern (a textured light) and ambient infrared, and OpenCV's SGBM matches them like a D435's ASIC.

During the infrared pass every surface is grey at its infrared reflectivity and the visible lights are
off; both are restored afterwards, so colour renders are unaffected. Slower than the parametric model:
the high-fidelity mode for validation.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from randomization.depth_models import params_with_overrides
from randomization.params import apply
from randomization.stereo_matching import StereoParams, dot_pattern, match, to_ir8
from scenes.contract import Intrinsics
from twin.camera import OPTICAL_TO_SAPIEN_CAMERA
from twin.rendering import COLOR_SHADER
from twin.robot import OPTICAL_FRAME


class StereoSensor:
    """Renders an infrared pair on the robot's optical frame and matches it into depth."""

    name = "stereo"
    params_type = StereoParams
    default_ranges: Mapping = {}

    def __init__(self, overrides: Mapping[str, float], sim, view: str = "policy"):
        import sapien

        self.sim = sim
        self._base = params_with_overrides(self.name, StereoParams, overrides)
        self.model = self  # the env reads params_type / default_ranges from `model`
        self.params = self._base
        native = sim.config.camera.native
        p = self.params
        self.intrinsics: Intrinsics = native.scaled(p.width, p.height)
        mount = sim.robot.links[OPTICAL_FRAME].entity
        q = list(OPTICAL_TO_SAPIEN_CAMERA)

        previous = sapien.render.get_camera_shader_dir()
        sapien.render.set_camera_shader_dir(COLOR_SHADER)
        self.cameras = []
        for x in (0.0, p.baseline_m):  # left imager = the depth frame; right imager along +x (to the right)
            cam = sapien.render.RenderCameraComponent(p.width, p.height)
            k = self.intrinsics
            cam.set_perspective_parameters(0.05, 20.0, k.fx, k.fy, k.cx, k.cy, 0.0)
            cam.set_local_pose(sapien.Pose([x, 0.0, 0.0], q))
            mount.add_component(cam)
            self.cameras.append(cam)
        sapien.render.set_camera_shader_dir(previous)

        pattern = dot_pattern(p)
        texture = sapien.render.RenderTexture2D(np.repeat(pattern[..., None], 4, axis=2), "R32G32B32A32Sfloat")
        self.projector = sapien.render.RenderTexturedLightComponent()
        self.projector.set_texture(texture)
        self.projector.set_inner_fov(1.75)
        self.projector.set_outer_fov(1.8)
        self.projector.set_shadow_near(0.05)
        self.projector.set_shadow_far(20.0)
        self.projector.enable_shadow()
        self.projector.set_local_pose(sapien.Pose([p.projector_offset_m, 0.0, 0.0], q))
        self.projector.set_color([0.0, 0.0, 0.0])  # dark outside the infrared pass
        mount.add_component(self.projector)

    def set_params(self, values: Mapping[str, float]) -> None:
        self.params = apply(self._base, values)

    def render_ir(self, reflectivity: Mapping[int, float], default_reflectivity: float = 0.6) -> list[np.ndarray]:
        """The linear left and right infrared images (float32 in [0, 1]) of the current state."""
        world, p = self.sim.world, self.params
        scene = world.scene
        self.sim.finish_render()  # the infrared pass changes lights and materials under the sim's cameras
        saved_lights = {k: light.get_color() for k, light in world.lights.items()}
        saved_ambient = scene.ambient_light
        saved_colors = [material.get_base_color() for _, material, _ in world.objects]
        try:
            for light in world.lights.values():
                light.set_color([0.0, 0.0, 0.0])
            scene.set_ambient_light([p.ir_ambient] * 3)
            for entity_id, material, _ in world.objects:
                r = reflectivity.get(entity_id, default_reflectivity)
                material.set_base_color([r, r, r, 1.0])
            self.projector.set_color([p.projector_power if p.projector_on else 0.0] * 3)
            scene.update_render()
            images = []
            for cam in self.cameras:
                cam.take_picture()
                images.append(np.ascontiguousarray(cam.get_picture("Color")[..., 0]))
        finally:
            for k, light in world.lights.items():
                light.set_color(saved_lights[k])
            scene.set_ambient_light(saved_ambient)
            for (_, material, _), color in zip(world.objects, saved_colors, strict=True):
                material.set_base_color(color)
            self.projector.set_color([0.0, 0.0, 0.0])
        return images

    def measure(self, reflectivity: Mapping[int, float], rng: np.random.Generator) -> np.ndarray:
        """Stereo depth (m, 0 = invalid) at the infrared resolution, in the depth camera's frame."""
        left, right = (to_ir8(img, self.params, rng) for img in self.render_ir(reflectivity))
        return match(left, right, self.intrinsics.fx, self.params)
