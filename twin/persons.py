"""Walking persons: kinematic, human-shaped (torso, head, two swinging legs), moved every physics substep.

A person follows its waypoints (looping if asked) or walks at random, and never steps into a wall or a
static obstacle: a blocked step makes it wait (waypoints) or pick a new heading (random walk). A person
whose spec `yields` treats the space around the robot the same way; one that does not walks into the robot,
and that is a collision like any other.
"""

from __future__ import annotations

import math

import numpy as np
import shapely.geometry as sg

from scenes.geometry import ClearanceMap
from scenes.spec import Person
from twin.robot import planar_quat

BODY_RADIUS = 0.22
"""Radius of the disc a person occupies on the floor (m); used for obstacle avoidance and clearance."""
STRIDE_PER_HEIGHT = 0.42
"""Step length as a fraction of body height."""
TURN_EVERY_S = 3.0
"""A random walker picks a new heading about this often."""
PERSONAL_SPACE_M = 0.5
"""A yielding person takes no step that brings it nearer than this to the robot's footprint (m)."""


class WalkingPerson:
    """One person in the scene; `entities` carry its parts (all labelled with the person's index)."""

    def __init__(self, scene, spec: Person, index: int, clearance: ClearanceMap):
        import sapien

        self.spec, self.index, self.clearance = spec, index, clearance
        h = spec.height
        self.leg_len, self.hip_z = 0.47 * h, 0.47 * h
        material = sapien.render.RenderMaterial(base_color=[*spec.color, 1.0], roughness=0.9)
        skin = sapien.render.RenderMaterial(base_color=[0.85, 0.68, 0.55, 1.0], roughness=0.7)

        def part(name: str, shapes) -> object:
            b = scene.create_actor_builder()
            for kind, pose, size, mat in shapes:
                if kind == "box":
                    b.add_box_collision(pose=pose, half_size=size)
                    b.add_box_visual(pose=pose, half_size=size, material=mat)
                else:
                    b.add_sphere_collision(pose=pose, radius=size)
                    b.add_sphere_visual(pose=pose, radius=size, material=mat)
            return b.build_kinematic(name=f"persons[{index}].{name}")

        torso_h, head_r = 0.33 * h, 0.065 * h
        self.body = part("body", [
            ("box", sapien.Pose([0, 0, self.hip_z + torso_h / 2]), [0.11, 0.2, torso_h / 2], material),
            ("sphere", sapien.Pose([0, 0, self.hip_z + torso_h + head_r + 0.03]), head_r, skin),
        ])
        leg = [("box", sapien.Pose([0, 0, -self.leg_len / 2]), [0.06, 0.07, self.leg_len / 2], material)]
        self.legs = (part("left_leg", leg), part("right_leg", leg))
        self.entities = [self.body, *self.legs]
        self._bodies = [e.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent) for e in self.entities]
        self.reset(spec.speed, np.random.default_rng(0))

    # --- state ----------------------------------------------------------------------------------
    def reset(self, speed: float, rng: np.random.Generator) -> None:
        """Back to the start, walking at `speed` (m/s); `rng` drives the random walk."""
        self.speed, self.rng = float(speed), rng
        self.x, self.y = self.spec.start
        self.target = 0
        self.heading = self._heading_to_target() if self.spec.motion == "waypoints" else rng.uniform(-math.pi, math.pi)
        self.phase, self.until_turn = 0.0, TURN_EVERY_S
        self.stopped = False
        self._robot: sg.base.BaseGeometry | None = None
        self._place(teleport=True)

    @property
    def position(self) -> tuple[float, float]:
        return self.x, self.y

    def footprint(self) -> sg.Polygon:
        return sg.Point(self.x, self.y).buffer(BODY_RADIUS, quad_segs=8)

    # --- motion ---------------------------------------------------------------------------------
    def advance(self, dt: float, robot: sg.base.BaseGeometry | None = None) -> None:
        """Walks for dt seconds and sets the kinematic targets of the body and legs; a yielding person keeps
        its personal space from `robot` (the robot's footprint now)."""
        self._robot = robot if self.spec.yields else None
        if not self.stopped:
            if self.spec.motion == "waypoints":
                self._walk_waypoints(dt)
            else:
                self._random_walk(dt)
        self._place(teleport=False)

    def _heading_to_target(self) -> float:
        tx, ty = self._target_point()
        return math.atan2(ty - self.y, tx - self.x)

    def _target_point(self) -> tuple[float, float]:
        points = [*self.spec.waypoints, self.spec.start] if self.spec.loop else list(self.spec.waypoints)
        return points[self.target % len(points)]

    def _free(self, x: float, y: float) -> bool:
        if self.clearance.point_distance(x, y) <= BODY_RADIUS + 0.03:
            return False
        if self._robot is None:
            return True
        # A step away from the robot is always allowed, so a person the robot came close to can leave.
        gap = self._robot.distance(sg.Point(x, y)) - BODY_RADIUS
        return gap >= PERSONAL_SPACE_M or gap > self._robot.distance(sg.Point(self.x, self.y)) - BODY_RADIUS

    def _walk_waypoints(self, dt: float) -> None:
        tx, ty = self._target_point()
        dist = math.hypot(tx - self.x, ty - self.y)
        step = self.speed * dt
        if dist <= step:
            self.x, self.y = tx, ty
            self.target += 1
            n_points = len(self.spec.waypoints) + (1 if self.spec.loop else 0)
            if not self.spec.loop and self.target >= n_points:
                self.stopped = True
                return
            self.heading = self._heading_to_target()
        else:
            nx, ny = self.x + step * (tx - self.x) / dist, self.y + step * (ty - self.y) / dist
            if self._free(nx, ny):  # a path through an obstacle waits rather than walks through it
                self.x, self.y, self.heading = nx, ny, math.atan2(ty - self.y, tx - self.x)
        self.phase += 2 * math.pi * step / (STRIDE_PER_HEIGHT * self.spec.height * 2)

    def _random_walk(self, dt: float) -> None:
        self.until_turn -= dt
        if self.until_turn <= 0:
            self.heading += self.rng.uniform(-1.2, 1.2)
            self.until_turn = TURN_EVERY_S * self.rng.uniform(0.5, 1.5)
        step = self.speed * dt
        for _ in range(8):
            nx, ny = self.x + step * math.cos(self.heading), self.y + step * math.sin(self.heading)
            if self._free(nx, ny):
                self.x, self.y = nx, ny
                break
            self.heading += self.rng.uniform(math.pi / 2, 3 * math.pi / 2)  # blocked: turn away
        self.phase += 2 * math.pi * step / (STRIDE_PER_HEIGHT * self.spec.height * 2)

    # --- pose -----------------------------------------------------------------------------------
    def _place(self, teleport: bool) -> None:
        import sapien

        q = planar_quat(self.heading)
        body = sapien.Pose([self.x, self.y, 0.0], q)
        swing = 0.45 * math.sin(self.phase) if not self.stopped else 0.0
        c, s = math.cos(self.heading), math.sin(self.heading)
        poses = [body]
        for side, sign in ((0.1, 1.0), (-0.1, -1.0)):
            hip = [self.x - s * side, self.y + c * side, self.hip_z]
            pitch = sapien.Pose([0, 0, 0], [math.cos(sign * swing / 2), 0, math.sin(sign * swing / 2), 0])
            poses.append(sapien.Pose(hip, q) * pitch)
        for entity, body, pose in zip(self.entities, self._bodies, poses, strict=True):
            if teleport:
                entity.set_pose(pose)
            else:
                body.set_kinematic_target(pose)
