"""Builds a SAPIEN scene from a SceneSpec: floor, walls, boxes, cylinders, meshes, lights and the robot."""

from __future__ import annotations

import math
from dataclasses import dataclass

from scenes.geometry import ClearanceMap, leg_positions, mesh_extent
from scenes.spec import Box, Chair, Cylinder, Mesh, SceneSpec, Table, Wall
from twin.persons import WalkingPerson
from twin.rendering import new_scene
from twin.robot import TrackedRobot, planar_quat
from twin.track_drive import TrackDriveConfig

# SAPIEN cylinders lie along x; this turns them upright.
UPRIGHT = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)


@dataclass
class BuiltWorld:
    """What the builder made: the scene, the robot, and a name for every obstacle entity id."""

    spec: SceneSpec
    scene: object
    robot: TrackedRobot
    names: dict[int, str]
    """SAPIEN entity id -> 'walls[3]', 'obstacles[0]', 'persons[1]' (the SceneSpec path), for contacts and masks."""
    clearance: ClearanceMap
    """Distances to the static walls and obstacles."""
    persons: list[WalkingPerson]
    """The walking persons, in SceneSpec order."""
    objects: list[tuple[int, object, tuple[float, float, float]]]
    """(entity id, render material, spec colour) of each wall then obstacle, in SceneSpec order."""
    lights: dict[str, object]
    """The directional, point and spot light components, by kind."""

    def close(self) -> None:
        """Releases the scene's PhysX and render resources now rather than at garbage collection."""
        for entity in list(self.scene.entities):
            self.scene.remove_entity(entity)
        self.scene = None


def _material(rgb):
    import sapien

    return sapien.render.RenderMaterial(base_color=[*rgb, 1.0], roughness=0.8)


def _add_wall(scene, wall: Wall, name: str, material):
    import sapien

    (x0, y0), (x1, y1) = wall.start, wall.end
    half = [math.hypot(x1 - x0, y1 - y0) / 2, wall.thickness / 2, wall.height / 2]
    b = scene.create_actor_builder()
    b.add_box_collision(half_size=half)
    b.add_box_visual(half_size=half, material=material)
    actor = b.build_static(name=name)
    actor.set_pose(sapien.Pose([(x0 + x1) / 2, (y0 + y1) / 2, wall.height / 2],
                               planar_quat(math.atan2(y1 - y0, x1 - x0))))
    return actor


def _add_obstacle(scene, spec: SceneSpec, obstacle, name: str, material):
    import sapien

    b = scene.create_actor_builder()
    if isinstance(obstacle, Box):
        half = [s / 2 for s in obstacle.size]
        b.add_box_collision(half_size=half)
        b.add_box_visual(half_size=half, material=material)
        z, yaw = obstacle.size[2] / 2, obstacle.yaw
    elif isinstance(obstacle, Cylinder):
        upright = sapien.Pose([0, 0, 0], list(UPRIGHT))
        b.add_cylinder_collision(pose=upright, radius=obstacle.radius, half_length=obstacle.height / 2)
        b.add_cylinder_visual(pose=upright, radius=obstacle.radius, half_length=obstacle.height / 2,
                              material=material)
        z, yaw = obstacle.height / 2, 0.0
    elif isinstance(obstacle, (Table, Chair)):
        _add_furniture(b, obstacle, material)
        z, yaw = 0.0, 0.0  # parts are placed in world x-y already
        actor = b.build_static(name=name)
        actor.set_pose(sapien.Pose([0.0, 0.0, z], planar_quat(yaw)))
        return actor
    elif isinstance(obstacle, Mesh):
        path, scale = str(spec.resolve(obstacle)), [obstacle.scale] * 3
        b.add_nonconvex_collision_from_file(path, scale=scale)
        b.add_visual_from_file(path, scale=scale, material=material)
        z = obstacle.z if obstacle.z is not None else -mesh_extent(spec, obstacle)[0]
        yaw = obstacle.yaw
    else:
        raise TypeError(f"unknown obstacle {obstacle!r}")
    actor = b.build_static(name=name)
    actor.set_pose(sapien.Pose([obstacle.center[0], obstacle.center[1], z], planar_quat(yaw)))
    return actor


def _add_furniture(b, obstacle: Table | Chair, material) -> None:
    """Legs as upright cylinders, a top (or seat) box, and a chair's backrest, in world x-y."""
    import sapien

    if isinstance(obstacle, Table):
        length, width, height = obstacle.size
        top_z, top_t = height - obstacle.top_thickness / 2, obstacle.top_thickness
    else:
        (length, width), height = obstacle.seat, obstacle.seat_height
        top_z, top_t = height - 0.02, 0.04
    leg_len = top_z - top_t / 2
    upright = sapien.Pose([0, 0, 0], list(UPRIGHT))
    for x, y in leg_positions(obstacle):
        pose = sapien.Pose([x, y, leg_len / 2]) * upright
        b.add_cylinder_collision(pose=pose, radius=obstacle.leg_radius, half_length=leg_len / 2)
        b.add_cylinder_visual(pose=pose, radius=obstacle.leg_radius, half_length=leg_len / 2, material=material)
    parts = [((0.0, 0.0), (length / 2, width / 2, top_t / 2), top_z)]
    if isinstance(obstacle, Chair):
        back_h = obstacle.back_height - obstacle.seat_height
        parts.append(((-length / 2 + 0.015, 0.0), (0.015, width / 2, back_h / 2), obstacle.seat_height + back_h / 2))
    c, s = math.cos(obstacle.yaw), math.sin(obstacle.yaw)
    for (lx, ly), half, z in parts:
        cx, cy = obstacle.center
        pose = sapien.Pose([cx + c * lx - s * ly, cy + s * lx + c * ly, z], planar_quat(obstacle.yaw))
        b.add_box_collision(pose=pose, half_size=list(half))
        b.add_box_visual(pose=pose, half_size=list(half), material=material)


def build_world(spec: SceneSpec, physics_hz: float = 100.0, drive: TrackDriveConfig | None = None) -> BuiltWorld:
    """A ready scene with the robot at spec.robot_start."""
    import sapien

    scene = new_scene(1.0 / physics_hz)
    # Default lights; twin.appearance sets their randomised values.
    lights = {"directional": scene.add_directional_light([0.3, 0.5, -1.0], [0.9, 0.9, 0.85]),
              "point": scene.add_point_light([0.0, 0.0, 2.5], [2.0, 2.0, 2.0]),
              "spot": scene.add_spot_light([0.0, 0.0, 2.8], [0.0, 0.0, -1.0], 0.5, 0.6, [0.0, 0.0, 0.0])}
    scene.set_ambient_light([0.35, 0.35, 0.35])

    # The floor is visual only: the track model handles ground contact (see TrackedRobot).
    b = scene.create_actor_builder()
    sx, sy = spec.floor.size
    b.add_box_visual(half_size=[sx / 2, sy / 2, 0.005], material=_material(spec.floor.color))
    floor = b.build_static(name="floor")
    floor.set_pose(sapien.Pose([0, 0, -0.005]))

    names = {floor.per_scene_id: "floor"}
    objects = []
    for i, wall in enumerate(spec.walls):
        material = _material(wall.color)
        actor = _add_wall(scene, wall, f"walls[{i}]", material)
        names[actor.per_scene_id] = f"walls[{i}]"
        objects.append((actor.per_scene_id, material, wall.color))
    for i, obstacle in enumerate(spec.obstacles):
        material = _material(obstacle.color)
        actor = _add_obstacle(scene, spec, obstacle, f"obstacles[{i}]", material)
        names[actor.per_scene_id] = f"obstacles[{i}]"
        objects.append((actor.per_scene_id, material, obstacle.color))
    clearance = ClearanceMap(spec)
    persons = [WalkingPerson(scene, person, i, clearance) for i, person in enumerate(spec.persons)]
    for person in persons:
        for entity in person.entities:
            names[entity.per_scene_id] = f"persons[{person.index}]"
    robot = TrackedRobot(scene, drive)
    robot.set_pose(spec.robot_start)
    for entity_id in robot.entity_ids:
        names[entity_id] = "robot"
    return BuiltWorld(spec=spec, scene=scene, robot=robot, names=names, clearance=clearance, persons=persons,
                      objects=objects, lights=lights)
