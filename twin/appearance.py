"""Puts drawn lighting and material values into a built SAPIEN world (randomization/ draws them)."""

from __future__ import annotations

import numpy as np

from randomization.domain import LightingParams, MaterialParams
from twin.snapshot import look_at_pose
from twin.world import BuiltWorld


def apply_lighting(world: BuiltWorld, p: LightingParams) -> None:
    import sapien

    scene, lights = world.scene, world.lights
    hx, hy = world.spec.floor.size[0] / 2, world.spec.floor.size[1] / 2
    scene.set_ambient_light(p.rgb(p.ambient))
    lights["directional"].set_color(p.rgb(p.directional_intensity))
    origin = np.array([0.0, 0.0, 3.0])
    lights["directional"].set_entity_pose(look_at_pose(origin, origin + np.asarray(p.directional_vector())))
    lights["point"].set_color(p.rgb(p.point_intensity))
    lights["point"].set_entity_pose(sapien.Pose([p.point_x * hx, p.point_y * hy, p.point_height]))
    spot_at = np.array([p.spot_x * hx, p.spot_y * hy, p.spot_height])
    lights["spot"].set_color(p.rgb(p.spot_intensity))
    lights["spot"].set_entity_pose(look_at_pose(spot_at, spot_at + np.array([1e-3, 0.0, -1.0])))
    lights["spot"].set_inner_fov(p.spot_angle * 1.6)
    lights["spot"].set_outer_fov(p.spot_angle * 2.0)


def apply_materials(world: BuiltWorld, materials: list[MaterialParams]) -> dict[int, float]:
    """Sets colour, roughness and metallic per object; returns entity id -> IR reflectivity."""
    reflectivity = {}
    for (entity_id, material, base), m in zip(world.objects, materials, strict=True):
        shifted = np.clip(np.add(base, (m.color_shift_r, m.color_shift_g, m.color_shift_b)), 0.0, 1.0)
        material.set_base_color([*shifted.tolist(), 1.0])
        material.set_roughness(float(m.roughness))
        material.set_metallic(float(m.metallic))
        reflectivity[entity_id] = float(m.ir_reflectivity)
    return reflectivity
