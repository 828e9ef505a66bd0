"""Procedural scene families: seeded, validated SceneSpecs.

Scene i of a run draws from ``np.random.default_rng([seed, i])``, so it does not depend on how many
scenes are asked for (and can be generated on any worker). Numbers are rounded to millimetres and the
YAML is canonical, so the same family, count and seed give byte-identical files. A draw that fails
validation is redrawn from the same generator, never written.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely
import shapely.geometry as sg

from scenes.geometry import ClearanceMap, obstacle_envelope, robot_footprint, wall_footprint
from scenes.spec import (
    MESH_SUFFIXES,
    Box,
    Chair,
    Cylinder,
    Floor,
    Mesh,
    Obstacle,
    Person,
    Pose2D,
    SceneSpec,
    Table,
    Wall,
)

GENERATOR_VERSION = "1.1"  # 1.1: start headings face free floor (min_start_free_ahead)
FAMILY_VERSIONS = {"cafe": "1.2"}  # 1.2: the persons make way for the robot (YIELDING_FAMILIES)
"""Families whose scenes changed after GENERATOR_VERSION, by their own version: the others' scenes, and every
figure measured on them, stay as they were."""
YIELDING_FAMILIES = frozenset({"cafe"})
"""Families whose persons make way for the robot unless GeneratorConfig.persons_yield says otherwise. People in
a cafe step aside for a robot, and this one cannot stop (its slowest command is 0.4 m/s): with persons that walk
into it, even the map-reading oracle reached 15 % on held-out cafes, 15 of its 17 collisions with persons.
The arena keeps its person's scripted crossing, as the real scenario (d) it mirrors was recorded."""
ROBOT_SIZE = (0.43, 0.37)  # footprint used for validity checks (the URDF's)
ROBOT_RADIUS = math.hypot(*ROBOT_SIZE) / 2


class GeneratorError(ValueError):
    """A generator request that cannot be met (unknown family, missing mesh, impossible constraints)."""


@dataclass(frozen=True)
class GeneratorConfig:
    """Options shared by every family."""

    meshes: tuple[str, ...] = ()
    """User mesh files (OBJ, PLY, STL, GLB) that families may place as obstacles."""
    mesh_size: tuple[float, float] = (0.3, 0.8)
    """Range of the largest horizontal extent a placed user mesh is scaled to (m)."""
    max_attempts: int = 200
    """Redraws allowed before giving up on one scene."""
    min_start_clearance: float = 0.3
    """The robot's start footprint keeps at least this distance to everything (m)."""
    min_start_free_ahead: float = 1.5
    """The start heading faces at least this much free floor, robot-wide (m). The robot never stops (its
    slowest command is 0.4 m/s) and turns at most 30 deg/s, so turning away takes about 1 m: a start closer
    to a wall ends in a collision whatever the policy does."""
    min_free_area: float = 6.0
    """Area the robot can reach from its start, its footprint inflated (m^2); families may lower it."""
    persons_yield: bool | None = None
    """Generated persons make way for the robot (Person.yields); None = as the family has it (YIELDING_FAMILIES).
    Off, they keep to their paths and walk into it: in held-out cafes that ended 15 of the map-reading oracle's
    17 collisions."""

    def check(self) -> None:
        for path in self.meshes:
            p = Path(path)
            if p.suffix.lower() not in MESH_SUFFIXES:
                raise GeneratorError(f"{path}: unsupported mesh type; use one of {sorted(MESH_SUFFIXES)}")
            if not p.is_file():
                raise GeneratorError(f"{path}: mesh file not found")
        lo, hi = self.mesh_size
        if not 0 < lo <= hi:
            raise GeneratorError(f"mesh_size: range min {lo} is above max {hi} (or not > 0)")


def r3(x: float) -> float:
    """Millimetre rounding keeps files short and bytes stable."""
    return round(float(x), 3)


def perimeter(sx: float, sy: float, t: float = 0.15, h: float = 1.2) -> list[Wall]:
    """Four walls whose inner faces bound an sx x sy area centred on the origin."""
    x, y = r3(sx / 2 + t / 2), r3(sy / 2 + t / 2)
    corners = [(-x, -y), (x, -y), (x, y), (-x, y)]
    return [Wall(start=corners[i], end=corners[(i + 1) % 4], thickness=t, height=h) for i in range(4)]


def wall_with_door(a: tuple[float, float], b: tuple[float, float], door_at: float, door: float = 0.9,
                   t: float = 0.12) -> list[Wall]:
    """A wall from a to b with a door gap of width `door` centred at fraction `door_at` along it."""
    (ax, ay), (bx, by) = a, b
    length = math.hypot(bx - ax, by - ay)
    ux, uy = (bx - ax) / length, (by - ay) / length
    d0, d1 = door_at * length - door / 2, door_at * length + door / 2
    return [Wall(start=(r3(ax), r3(ay)), end=(r3(ax + ux * d0), r3(ay + uy * d0)), thickness=t),
            Wall(start=(r3(ax + ux * d1), r3(ay + uy * d1)), end=(r3(bx), r3(by)), thickness=t)]


class Draw:
    """One scene's random choices, with helpers that place things without overlaps."""

    def __init__(self, rng: np.random.Generator, spec_walls: list[Wall], size: tuple[float, float],
                 config: GeneratorConfig):
        self.rng, self.walls, self.size, self.config = rng, spec_walls, size, config
        self.obstacles: list[Obstacle] = []
        self.persons: list[Person] = []
        self.corridor: tuple[float, float, float, float] | None = None
        """Where the start must go (office); None = anywhere free."""
        self.require_persons = 0
        """A draw with fewer persons is redrawn (the arena needs its walker)."""
        self._taken: list[sg.base.BaseGeometry] = [wall_footprint(w) for w in spec_walls]

    def uniform(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def point(self, margin: float = 0.3, region: tuple[float, float, float, float] | None = None):
        x0, y0, x1, y1 = region or (-self.size[0] / 2, -self.size[1] / 2, self.size[0] / 2, self.size[1] / 2)
        return (r3(self.uniform(x0 + margin, x1 - margin)), r3(self.uniform(y0 + margin, y1 - margin)))

    def color(self, base: tuple[float, float, float], jitter: float = 0.12) -> tuple[float, float, float]:
        return tuple(r3(min(max(c + self.uniform(-jitter, jitter), 0.0), 1.0)) for c in base)

    def place(self, make: Callable[[], Obstacle], gap: float = 0.05, tries: int = 30) -> Obstacle | None:
        """Adds make()'s obstacle where its envelope keeps `gap` from walls and other obstacles."""
        for _ in range(tries):
            obstacle = make()
            shape = obstacle_envelope(ANY_SCENE, obstacle)  # mesh paths are absolute here
            if all(shape.distance(t) >= gap for t in self._taken):
                self.obstacles.append(obstacle)
                self._taken.append(shape)
                return obstacle
        return None

    def box(self, size_lo: float = 0.3, size_hi: float = 1.0, **region) -> Obstacle | None:
        return self.place(lambda: Box(center=self.point(**region), size=(
            r3(self.uniform(size_lo, size_hi)), r3(self.uniform(size_lo, size_hi)), r3(self.uniform(0.4, 1.2))),
            yaw=r3(self.uniform(-math.pi, math.pi)), color=self.color((0.6, 0.45, 0.3))))

    def cylinder(self, **region) -> Obstacle | None:
        return self.place(lambda: Cylinder(center=self.point(**region), radius=r3(self.uniform(0.12, 0.4)),
                                           height=r3(self.uniform(0.5, 1.5)), color=self.color((0.4, 0.5, 0.6))))

    def chair(self, **region) -> Obstacle | None:
        return self.place(lambda: Chair(center=self.point(**region), yaw=r3(self.uniform(-math.pi, math.pi)),
                                        color=self.color((0.25, 0.35, 0.6))))

    def mesh(self, **region) -> Obstacle | None:
        if not self.config.meshes:
            return None
        path = self.config.meshes[int(self.rng.integers(len(self.config.meshes)))]
        extent = _mesh_extent_xy(path)
        scale = r3(self.uniform(*self.config.mesh_size) / max(extent, 1e-6))
        return self.place(lambda: Mesh(path=str(Path(path).resolve()), center=self.point(**region), scale=scale,
                                       yaw=r3(self.uniform(-math.pi, math.pi)), color=self.color((0.5, 0.5, 0.5))))

    def table_with_chairs(self, center: tuple[float, float], chairs: int) -> bool:
        yaw = r3(self.uniform(-math.pi, math.pi))
        length, width = r3(self.uniform(0.7, 1.4)), r3(self.uniform(0.6, 0.9))
        table = self.place(lambda: Table(center=center, size=(length, width, r3(self.uniform(0.7, 0.78))), yaw=yaw,
                                         color=self.color((0.55, 0.38, 0.22))), tries=1)
        if table is None:
            return False
        for k in range(chairs):
            side = (k % 2) * 2 - 1
            along = (k // 2) * 0.5 - 0.25 * (chairs > 2)
            lx, ly = along, side * (width / 2 + 0.32)
            c, s = math.cos(yaw), math.sin(yaw)
            pos = (r3(center[0] + c * lx - s * ly), r3(center[1] + s * lx + c * ly))
            self.place(lambda pos=pos, side=side: Chair(center=pos, yaw=r3(yaw - side * math.pi / 2),
                                                        color=self.color((0.25, 0.35, 0.6))), tries=1)
        return True

    def start_pose(self) -> Pose2D | None:
        """A start whose footprint clears everything by min_start_clearance."""
        for _ in range(60):
            x, y = self.point(margin=0.5)
            pose = Pose2D(x, y, r3(self.uniform(-math.pi, math.pi)))
            footprint = robot_footprint(pose, *ROBOT_SIZE)
            if all(footprint.distance(t) >= self.config.min_start_clearance for t in self._taken):
                return pose
        return None

    def walker(self, speed: tuple[float, float] = (0.5, 1.5), waypoints: int = 3, random_walk: float = 0.3,
               avoid: sg.base.BaseGeometry | None = None) -> None:
        """A person with a collision-free waypoint loop (or a random walk), away from `avoid`."""
        blocked = shapely.union_all(self._taken).buffer(0.3)
        if avoid is not None:
            blocked = blocked.union(avoid)
        for _ in range(40):
            start = self.point(margin=0.5)
            if blocked.contains(sg.Point(start)):
                continue
            walk = self.rng.random() < random_walk
            points = [] if walk else [self.point(margin=0.5) for _ in range(waypoints)]
            path = sg.LineString([start, *points, start]) if points else sg.Point(start)
            if not walk and path.intersects(blocked):
                continue
            self.persons.append(Person(start=start, motion="random_walk" if walk else "waypoints",
                                       waypoints=tuple(points), speed=r3(self.uniform(*speed)),
                                       height=r3(self.uniform(1.55, 1.9)), color=self.color((0.5, 0.4, 0.4), 0.3)))
            return


ANY_SCENE = SceneSpec(name="_")  # envelopes need a spec only to resolve relative mesh paths


def _mesh_extent_xy(path: str) -> float:
    """Largest horizontal extent of a mesh file at scale 1."""
    env = obstacle_envelope(ANY_SCENE, Mesh(path=str(Path(path).resolve()), center=(0.0, 0.0)))
    x0, y0, x1, y1 = env.bounds
    return max(x1 - x0, y1 - y0)


# --- families -----------------------------------------------------------------------------------------

def _room(d: Draw, n_lo: int, n_hi: int, kinds: tuple[str, ...]) -> None:
    for _ in range(int(d.rng.integers(n_lo, n_hi + 1))):
        kind = kinds[int(d.rng.integers(len(kinds)))]
        getattr(d, kind)()


def open_few(rng: np.random.Generator, config: GeneratorConfig) -> Draw:
    """A walled open room, 8-12 m a side, with 3-6 obstacles (the paper's env 1)."""
    sx, sy = r3(rng.uniform(8, 12)), r3(rng.uniform(8, 12))
    d = Draw(rng, perimeter(sx, sy), (sx, sy), config)
    _room(d, 3, 6, ("box", "box", "cylinder", "mesh") if config.meshes else ("box", "box", "cylinder"))
    return d


def open_many(rng: np.random.Generator, config: GeneratorConfig) -> Draw:
    """A walled open room, 10-14 m a side, with 12-22 obstacles."""
    sx, sy = r3(rng.uniform(10, 14)), r3(rng.uniform(10, 14))
    d = Draw(rng, perimeter(sx, sy), (sx, sy), config)
    _room(d, 12, 22, ("box", "box", "cylinder", "chair", "mesh") if config.meshes else
          ("box", "box", "cylinder", "chair"))
    return d


def office(rng: np.random.Generator, config: GeneratorConfig) -> Draw:
    """An office floor: a 1.2-1.8 m corridor along x, rooms with doors on both sides, furniture inside."""
    sx, sy = r3(rng.uniform(14, 22)), r3(rng.uniform(10, 14))
    corridor = r3(rng.uniform(1.2, 1.8))
    y0, y1 = r3(rng.uniform(-1.0, 1.0) - corridor / 2), 0.0
    y1 = r3(y0 + corridor)
    walls = perimeter(sx, sy)
    rooms: list[tuple[float, float, float, float]] = []
    for side, (ya, yb) in (("north", (y1, sy / 2)), ("south", (-sy / 2, y0))):
        edge = y1 if side == "north" else y0
        x = -sx / 2
        while x < sx / 2 - 1e-6:
            width = min(r3(rng.uniform(3.0, 5.0)), sx / 2 - x)
            if sx / 2 - (x + width) < 2.0:
                width = sx / 2 - x
            walls += wall_with_door((r3(x), edge), (r3(x + width), edge), door_at=float(rng.uniform(0.25, 0.75)),
                                    door=r3(rng.uniform(0.8, 1.1)))
            if x + width < sx / 2 - 1e-6:
                walls.append(Wall(start=(r3(x + width), edge), end=(r3(x + width), r3(yb if side == "north" else ya)),
                                  thickness=0.12))
            rooms.append((x, ya, x + width, yb))
            x += width
    d = Draw(rng, walls, (sx, sy), config)
    for x0, ya, x1, yb in rooms:
        for _ in range(int(rng.integers(1, 4))):
            kind = ("box", "chair", "cylinder")[int(rng.integers(3))]
            getattr(d, kind)(region=(x0, ya, x1, yb))
    d.corridor = (-sx / 2, y0, sx / 2, y1)  # the start goes in the corridor
    return d


def cafe(rng: np.random.Generator, config: GeneratorConfig) -> Draw:
    """A cafe: a counter, tables with chairs around them, and 2-4 walking persons (the paper's env 3)."""
    sx, sy = r3(rng.uniform(10, 14)), r3(rng.uniform(8, 12))
    d = Draw(rng, perimeter(sx, sy), (sx, sy), config)
    d.place(lambda: Box(center=(r3(rng.uniform(-1, 1)), r3(sy / 2 - 0.5)), size=(r3(rng.uniform(3, 5)), 0.7, 1.1),
                        color=d.color((0.55, 0.38, 0.22))))
    for _ in range(int(rng.integers(5, 10))):
        d.table_with_chairs(d.point(margin=1.0), chairs=int(rng.integers(2, 5)))
    for _ in range(int(rng.integers(2, 5))):
        d.walker()
    return d


def cluttered(rng: np.random.Generator, config: GeneratorConfig) -> Draw:
    """A 5-7 m room packed with small boxes, bins, chairs and user meshes."""
    sx, sy = r3(rng.uniform(5, 7)), r3(rng.uniform(5, 7))
    d = Draw(rng, perimeter(sx, sy), (sx, sy), config)
    kinds = ("box", "cylinder", "chair", "mesh") if config.meshes else ("box", "cylinder", "chair")
    for _ in range(int(rng.integers(10, 18))):
        kind = kinds[int(rng.integers(len(kinds)))]
        if kind == "box":
            d.box(0.2, 0.6)
        else:
            getattr(d, kind)()
    return d


def arena(rng: np.random.Generator, config: GeneratorConfig) -> Draw:
    """The paper's dynamic scenario (d): 4 x 4 m, two boxes placed at random, one person walking across."""
    d = Draw(rng, perimeter(4.0, 4.0, h=0.8), (4.0, 4.0), config)
    for _ in range(2):
        d.place(lambda: Box(center=d.point(margin=0.8), size=(0.5, 0.4, 0.45), yaw=r3(d.uniform(-math.pi, math.pi)),
                            color=d.color((0.7, 0.55, 0.35))), gap=0.6)
    # The person crosses from one side wall to the opposite one and back.
    y = r3(d.uniform(-1.2, 1.2))
    blocked = shapely.union_all(d._taken[4:]).buffer(0.35) if len(d._taken) > 4 else sg.GeometryCollection()
    path = sg.LineString([(-1.6, y), (1.6, y)])
    if not path.intersects(blocked):
        d.persons.append(Person(start=(-1.6, y), waypoints=((1.6, y),), speed=r3(d.uniform(0.5, 1.5)),
                                height=r3(d.uniform(1.6, 1.9))))
    d.require_persons = 1
    return d


FAMILIES: dict[str, Callable[[np.random.Generator, GeneratorConfig], Draw]] = {
    "open_few": open_few, "open_many": open_many, "office": office, "cafe": cafe, "cluttered": cluttered,
    "arena": arena,
}
MIN_FREE_AREA = {"cluttered": 3.0, "arena": 2.0}


# --- validity -----------------------------------------------------------------------------------------

def reachable_area(spec: SceneSpec, resolution: float = 0.1) -> float:
    """Floor area (m^2) the robot's centre can reach from its start, obstacles inflated by its radius."""
    sx, sy = spec.floor.size
    nx, ny = int(sx / resolution), int(sy / resolution)
    xs = (np.arange(nx) + 0.5) * resolution - sx / 2
    ys = (np.arange(ny) + 0.5) * resolution - sy / 2
    gx, gy = np.meshgrid(xs, ys)
    blocked_shape = shapely.union_all([wall_footprint(w) for w in spec.walls] +
                                      [obstacle_envelope(spec, o) for o in spec.obstacles]).buffer(ROBOT_RADIUS * 0.8)
    blocked = shapely.contains_xy(blocked_shape, gx, gy) if not blocked_shape.is_empty else np.zeros(gx.shape, bool)
    import cv2

    free = (~blocked).astype(np.uint8)
    sx_i = int(np.clip((spec.robot_start.x + sx / 2) / resolution, 0, nx - 1))
    sy_i = int(np.clip((spec.robot_start.y + sy / 2) / resolution, 0, ny - 1))
    if not free[sy_i, sx_i]:
        return 0.0
    _, labels = cv2.connectedComponents(free, connectivity=4)
    return float((labels == labels[sy_i, sx_i]).sum() * resolution * resolution)


def validate(spec: SceneSpec, config: GeneratorConfig, min_free_area: float) -> str:
    """'' if the scene is valid, else why not."""
    walls = shapely.union_all([wall_footprint(w) for w in spec.walls])
    for i, o in enumerate(spec.obstacles):
        if obstacle_envelope(spec, o).intersects(walls):
            return f"obstacles[{i}] overlaps a wall"
    problem = _start_problem(ClearanceMap(spec), spec.robot_start, config)
    if problem:
        return problem
    start = robot_footprint(spec.robot_start, *ROBOT_SIZE)
    for i, p in enumerate(spec.persons):
        if start.distance(sg.Point(p.start)) < 1.0:
            return f"persons[{i}] starts within 1 m of the robot"
    area = reachable_area(spec)
    if area < min_free_area:
        return f"only {area:.1f} m^2 free to drive (need {min_free_area})"
    return ""


# --- entry points -------------------------------------------------------------------------------------

def generator_version(family: str) -> str:
    """The version of the generator that `family`'s scenes come from (FAMILY_VERSIONS, else GENERATOR_VERSION):
    held-out figures compare only between equal versions."""
    return FAMILY_VERSIONS.get(family, GENERATOR_VERSION)


UNRECORDED_VERSION = "1.0"
"""The generator version of results that recorded none: they predate the field."""


def on_current_scenes(family: str, recorded: str | None) -> bool:
    """Whether a result measured on `family`'s scenes of generator version `recorded` (None: not recorded)
    compares with one measured on today's."""
    return (recorded or UNRECORDED_VERSION) == generator_version(family)


def generate_one(family: str, seed: int, index: int, config: GeneratorConfig | None = None) -> SceneSpec:
    """Scene `index` of family `family` for `seed`; redraws until valid."""
    if family not in FAMILIES:
        raise GeneratorError(f"unknown family {family!r}; choose one of {sorted(FAMILIES)}")
    config = config or GeneratorConfig()
    config.check()
    rng = np.random.default_rng([seed, index])
    min_area = MIN_FREE_AREA.get(family, config.min_free_area)
    yields = family in YIELDING_FAMILIES if config.persons_yield is None else config.persons_yield
    reason = ""
    for _ in range(config.max_attempts):
        d = FAMILIES[family](rng, config)
        if len(d.persons) < d.require_persons:
            reason = "no collision-free path for the person"
            continue
        start = d.start_pose() if d.corridor is None else _corridor_start(d)
        if start is None:
            reason = "no collision-free start pose"
            continue
        spec = _facing_free_floor(SceneSpec(
            name=f"{family}_s{seed}_{index:04d}",
            description=f"Generated {family} scene {index} (seed {seed})",
            floor=Floor(size=(r3(d.size[0] + 0.4), r3(d.size[1] + 0.4))),
            walls=tuple(d.walls), obstacles=tuple(d.obstacles), robot_start=start,
            persons=tuple(dataclasses.replace(p, yields=yields) for p in d.persons),
            generator=f"tracktwin.scenes.generate/{generator_version(family)} family={family} index={index}",
            seed=seed),
            config)
        reason = validate(spec, config, min_area)
        if not reason:
            return spec
    raise GeneratorError(f"{family} scene {index} (seed {seed}): no valid scene in {config.max_attempts} draws; "
                         f"last problem: {reason}")


START_TURNS = (0, 1, -1, 2, -2, 3, -3, 4)
"""Eighth turns tried, nearest first, when the drawn start heading faces an obstacle."""


def _start_problem(clearance: ClearanceMap, pose: Pose2D, config: GeneratorConfig) -> str:
    """'' if the robot may start at `pose` (min_start_clearance, min_start_free_ahead), else why not."""
    if clearance.distance(robot_footprint(pose, *ROBOT_SIZE)) < config.min_start_clearance:
        return "the robot's start is too close to an obstacle"
    ahead = clearance.free_ahead(pose, *ROBOT_SIZE, reach=config.min_start_free_ahead)
    if ahead < config.min_start_free_ahead:
        return f"the robot's start faces an obstacle {ahead:.2f} m ahead (need {config.min_start_free_ahead})"
    return ""


def _facing_free_floor(spec: SceneSpec, config: GeneratorConfig) -> SceneSpec:
    """The spec with its start turned (in 45 degree steps, nearest first) to the first heading validate
    accepts (_start_problem); unchanged when the drawn heading passes or when none does (validate then
    rejects it). Turning draws no random numbers, so the scene keeps everything else it was drawn with."""
    clearance, start = ClearanceMap(spec), spec.robot_start
    for turn in START_TURNS:
        pose = Pose2D(start.x, start.y, r3(math.remainder(start.yaw + turn * math.pi / 4, 2 * math.pi)))
        if not _start_problem(clearance, pose, config):
            return spec if turn == 0 else dataclasses.replace(spec, robot_start=pose)
    return spec


def _corridor_start(d: Draw) -> Pose2D | None:
    x0, y0, x1, y1 = d.corridor
    for _ in range(40):
        yaw = 0.0 if d.rng.random() < 0.5 else r3(math.pi)
        pose = Pose2D(r3(d.uniform(x0 + 1.0, x1 - 1.0)), r3((y0 + y1) / 2), yaw)
        footprint = robot_footprint(pose, *ROBOT_SIZE)
        if all(footprint.distance(t) >= min(d.config.min_start_clearance, (y1 - y0 - ROBOT_SIZE[1]) / 2 - 0.01)
               for t in d._taken):
            return pose
    return None
