"""Writes the built-in scene library (scenes/library/*.yaml).

The YAML files are the source of truth that ships in the package; this script records how they were
laid out. Run: python scripts/make_builtin_scenes.py
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from scenes.generate import perimeter, wall_with_door
from scenes.spec import Box, Chair, Cylinder, Floor, Person, Pose2D, SceneSpec, Table, Wall, save_spec

OUT = Path(__file__).resolve().parent.parent / "scenes" / "library"
WOOD, GREY, BLUE, CARTON = (0.55, 0.38, 0.22), (0.5, 0.5, 0.52), (0.25, 0.35, 0.6), (0.7, 0.55, 0.35)


def env1_open() -> SceneSpec:
    obstacles = (
        Box(center=(2.5, 1.0), size=(0.8, 0.8, 1.0), color=CARTON),
        Box(center=(-2.0, 2.5), size=(1.2, 0.5, 0.9), yaw=0.5, color=WOOD),
        Box(center=(1.0, -2.8), size=(0.6, 1.4, 1.1), yaw=-0.3, color=GREY),
        Cylinder(center=(-2.5, -1.5), radius=0.35, height=1.2, color=BLUE),
        Cylinder(center=(3.2, -2.2), radius=0.25, height=1.0),
        Box(center=(-3.4, 0.2), size=(0.5, 0.5, 0.7), yaw=0.8, color=CARTON),
    )
    return SceneSpec(name="env1_open", description="Paper env 1: a 10 x 10 m walled world with few obstacles",
                     floor=Floor(size=(10.4, 10.4)), walls=perimeter(10, 10), obstacles=obstacles,
                     robot_start=Pose2D(0.0, 0.0, 0.0))


def env2_office() -> SceneSpec:
    """A 20 x 14 m floor: a 1.4 m corridor with offices on one side and a large open-plan area."""
    walls = list(perimeter(20, 14))
    # Corridor along x between y = 2.0 and y = 3.4; offices above it, open plan below.
    for i, x0 in enumerate(float(x) for x in range(-10, 10, 4)):
        walls += wall_with_door((x0, 3.4), (x0 + 4, 3.4), door_at=0.3 if i % 2 else 0.7)
        if x0 > -10:
            walls.append(Wall(start=(x0, 3.4), end=(x0, 7.0), thickness=0.12))
    # The open area's wall has two wide openings so the corridor joins it.
    walls += [Wall(start=(-10, 2.0), end=(-6, 2.0), thickness=0.12),
              Wall(start=(-4, 2.0), end=(3, 2.0), thickness=0.12),
              Wall(start=(5, 2.0), end=(10, 2.0), thickness=0.12)]
    obstacles = [
        Box(center=(-6.0, -2.0), size=(1.6, 0.8, 0.75), color=WOOD),
        Box(center=(-6.0, -4.5), size=(1.6, 0.8, 0.75), color=WOOD),
        Box(center=(-1.5, -3.0), size=(0.8, 3.0, 0.75), color=WOOD),
        Cylinder(center=(2.5, -1.0), radius=0.3, height=2.5, color=GREY),
        Cylinder(center=(6.5, -4.0), radius=0.3, height=2.5, color=GREY),
        Box(center=(7.0, -0.5), size=(2.0, 0.6, 1.8), color=GREY),
        Box(center=(-8.5, 5.5), size=(1.2, 0.7, 0.75), color=WOOD),
        Box(center=(-4.0, 6.0), size=(1.2, 0.7, 0.75), yaw=math.pi / 2, color=WOOD),
        Box(center=(0.5, 5.0), size=(0.5, 0.5, 1.2), color=CARTON),
        Box(center=(4.0, 6.2), size=(1.6, 0.6, 0.75), color=WOOD),
        Box(center=(8.5, 4.8), size=(0.5, 1.6, 1.8), color=GREY),
    ]
    return SceneSpec(name="env2_office",
                     description="Paper env 2: office with a narrow corridor, doors, rooms and a large open area",
                     floor=Floor(size=(20.4, 14.4)), walls=tuple(walls), obstacles=tuple(obstacles),
                     robot_start=Pose2D(-8.5, 2.7, 0.0))


def env3_cafe() -> SceneSpec:
    """A 12 x 10 m cafe: a counter, tables with chairs, and three walking persons."""
    obstacles: list = [Box(center=(0.0, 4.2), size=(5.0, 0.7, 1.1), color=WOOD)]
    for tx, ty in [(-4.0, 1.5), (-1.0, 1.0), (2.5, 1.5), (-3.5, -2.0), (0.5, -2.5), (4.0, -1.8)]:
        obstacles.append(Table(center=(tx, ty), size=(0.8, 0.8, 0.75), color=WOOD))
        for k in range(3):
            a = 2 * math.pi * k / 3 + 0.4
            obstacles.append(Chair(center=(tx + 0.75 * math.cos(a), ty + 0.75 * math.sin(a)), yaw=a + math.pi,
                                   color=BLUE))
    persons = (
        Person(start=(-5.0, -0.4), waypoints=((5.0, -0.4),), speed=1.0),  # along the aisle and back
        Person(start=(5.3, -4.0), waypoints=((5.3, 3.0),), speed=0.8, color=(0.3, 0.45, 0.35)),
        Person(start=(0.0, 3.2), motion="random_walk", speed=0.7, color=(0.55, 0.3, 0.3)),
    )
    return SceneSpec(name="env3_cafe",
                     description="Paper env 3: a cafe with tables, chairs, a counter and walking persons",
                     floor=Floor(size=(12.4, 10.4)), walls=perimeter(12, 10), obstacles=tuple(obstacles),
                     persons=persons, robot_start=Pose2D(-5.0, -4.0, 0.6))


def real_a() -> SceneSpec:
    return SceneSpec(
        name="real_a_two_boxes_wall", description="Real scenario (a): two boxes to avoid, then a wall",
        floor=Floor(size=(7.4, 4.4)), walls=perimeter(7, 4),
        obstacles=(Box(center=(-1.4, 0.35), size=(0.5, 0.4, 0.45), color=CARTON),
                   Box(center=(0.2, -0.45), size=(0.5, 0.4, 0.45), color=CARTON)),
        robot_start=Pose2D(-3.0, 0.0, 0.0))


def real_b() -> SceneSpec:
    rng_free = [((-1.2, 1.4), 0.2), ((0.0, -0.6), 0.6), ((1.4, 0.9), 1.1), ((1.8, -1.7), 0.0), ((-0.3, 2.3), 0.4)]
    obstacles: list = [Box(center=c, size=(0.5, 0.4, 0.45), yaw=y, color=CARTON) for c, y in rng_free]
    obstacles += [Cylinder(center=(-1.6, -1.5), radius=0.2, height=0.9), Cylinder(center=(0.8, 2.0), radius=0.15,
                                                                                   height=1.1)]
    return SceneSpec(name="real_b_more_obstacles", description="Real scenario (b): more obstacles, unseen layout",
                     floor=Floor(size=(6.4, 6.4)), walls=perimeter(6, 6), obstacles=tuple(obstacles),
                     robot_start=Pose2D(-2.4, 0.0, 0.0))


def real_c() -> SceneSpec:
    obstacles = (
        Box(center=(-1.6, 1.9), size=(1.6, 0.8, 0.75), color=WOOD),  # desk against the wall
        Box(center=(-1.6, 1.2), size=(0.45, 0.45, 0.9), yaw=0.2, color=BLUE),  # chair
        Box(center=(2.1, 1.5), size=(0.5, 1.8, 1.9), color=GREY),  # shelf
        Box(center=(1.6, -1.9), size=(1.8, 0.9, 0.45), color=BLUE),  # low sofa
        Box(center=(0.3, 0.4), size=(0.4, 0.3, 0.35), yaw=0.7, color=CARTON),
        Box(center=(-0.8, -0.6), size=(0.35, 0.5, 0.3), yaw=-0.4, color=CARTON),
        Cylinder(center=(0.9, -0.5), radius=0.18, height=0.5),  # bin
        Cylinder(center=(-2.1, -1.9), radius=0.25, height=1.0, color=(0.2, 0.5, 0.25)),  # plant
        Box(center=(0.0, 2.1), size=(0.9, 0.4, 0.5), color=WOOD),
    )
    return SceneSpec(name="real_c_cluttered_room", description="Real scenario (c): a cluttered 5 x 5 m room",
                     floor=Floor(size=(5.4, 5.4)), walls=perimeter(5, 5), obstacles=obstacles,
                     robot_start=Pose2D(-1.9, 0.3, 0.0))


def real_d() -> SceneSpec:
    return SceneSpec(
        name="real_d_dynamic_arena",
        description="Real scenario (d): 4 x 4 m arena, two boxes (moved between runs), one person walking across",
        floor=Floor(size=(4.4, 4.4)), walls=perimeter(4, 4, h=0.8),
        obstacles=(Box(center=(0.0, 0.8), size=(0.5, 0.4, 0.45), color=CARTON),
                   Box(center=(0.6, -0.9), size=(0.5, 0.4, 0.45), color=CARTON)),
        persons=(Person(start=(1.3, -1.6), waypoints=((1.3, 1.6),), speed=1.0),),
        robot_start=Pose2D(-1.5, 0.0, 0.0))


BUILDERS = (env1_open, env2_office, env3_cafe, real_a, real_b, real_c, real_d)


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    for build in BUILDERS:
        spec = build()
        save_spec(spec, OUT / f"{spec.name}.yaml")
        print(f"wrote {OUT / spec.name}.yaml")
    return 0


if __name__ == "__main__":
    sys.exit(main())
