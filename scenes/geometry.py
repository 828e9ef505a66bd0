"""Footprints on the floor plane: the 2D shapes of walls and obstacles, and distances to them.

Used to check scenes, to measure the robot's clearance, and to draw top-down maps.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import shapely
import shapely.affinity
import shapely.geometry as sg

from scenes.spec import Box, Chair, Cylinder, Mesh, Obstacle, Pose2D, SceneSpec, Table, Wall


def rectangle(cx: float, cy: float, length: float, width: float, yaw: float) -> sg.Polygon:
    """A rectangle of `length` along its heading `yaw` and `width` across, centred at (cx, cy)."""
    c, s = math.cos(yaw), math.sin(yaw)
    hl, hw = length / 2, width / 2
    corners = [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)]
    return sg.Polygon([(cx + c * x - s * y, cy + s * x + c * y) for x, y in corners])


def wall_footprint(wall: Wall) -> sg.Polygon:
    (x0, y0), (x1, y1) = wall.start, wall.end
    yaw = math.atan2(y1 - y0, x1 - x0)
    return rectangle((x0 + x1) / 2, (y0 + y1) / 2, math.hypot(x1 - x0, y1 - y0), wall.thickness, yaw)


@lru_cache(maxsize=64)
def _mesh_hull_xy(path: str, scale: float) -> tuple[np.ndarray, float, float]:
    """The file's x-y convex hull (scaled), its lowest z and its height."""
    import trimesh  # slow to import; only mesh obstacles need it

    mesh = trimesh.load(path, force="mesh")
    v = np.asarray(mesh.vertices, dtype=np.float64) * scale
    hull = sg.MultiPoint(v[:, :2]).convex_hull
    return np.asarray(hull.exterior.coords if hull.geom_type == "Polygon" else hull.buffer(1e-3).exterior.coords), \
        float(v[:, 2].min()), float(np.ptp(v[:, 2]))


def mesh_extent(spec: SceneSpec, mesh: Mesh) -> tuple[float, float]:
    """Lowest z and height of a mesh obstacle, in metres after scaling."""
    _, zmin, height = _mesh_hull_xy(str(spec.resolve(mesh)), mesh.scale)
    return zmin, height


def _local_to_world(cx: float, cy: float, yaw: float, pts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    c, s = math.cos(yaw), math.sin(yaw)
    return [(cx + c * x - s * y, cy + s * x + c * y) for x, y in pts]


def leg_positions(obstacle: Table | Chair) -> list[tuple[float, float]]:
    """World x-y of the four legs of a table (5 cm in from the corners) or a chair (3 cm in)."""
    if isinstance(obstacle, Table):
        hx, hy, inset = obstacle.size[0] / 2, obstacle.size[1] / 2, 0.05 + obstacle.leg_radius
    else:
        hx, hy, inset = obstacle.seat[0] / 2, obstacle.seat[1] / 2, 0.03 + obstacle.leg_radius
    corners = [(sx * (hx - inset), sy * (hy - inset)) for sx in (-1, 1) for sy in (-1, 1)]
    return _local_to_world(*obstacle.center, obstacle.yaw, corners)


def obstacle_footprint(spec: SceneSpec, obstacle: Obstacle) -> sg.Polygon | sg.MultiPolygon:
    """What the robot can hit at its own height: the whole shape, or only the legs of furniture."""
    if isinstance(obstacle, (Table, Chair)):
        return shapely.union_all([sg.Point(p).buffer(obstacle.leg_radius, quad_segs=8)
                                  for p in leg_positions(obstacle)])
    return obstacle_envelope(spec, obstacle)


def obstacle_envelope(spec: SceneSpec, obstacle: Obstacle) -> sg.Polygon:
    """The whole floor area an obstacle covers (for placement, overlap checks and maps)."""
    if isinstance(obstacle, Box):
        return rectangle(*obstacle.center, obstacle.size[0], obstacle.size[1], obstacle.yaw)
    if isinstance(obstacle, Table):
        return rectangle(*obstacle.center, obstacle.size[0], obstacle.size[1], obstacle.yaw)
    if isinstance(obstacle, Chair):
        return rectangle(*obstacle.center, obstacle.seat[0], obstacle.seat[1], obstacle.yaw)
    if isinstance(obstacle, Cylinder):
        return sg.Point(obstacle.center).buffer(obstacle.radius, quad_segs=16)
    if isinstance(obstacle, Mesh):
        hull, _, _ = _mesh_hull_xy(str(spec.resolve(obstacle)), obstacle.scale)
        poly = shapely.affinity.rotate(sg.Polygon(hull), obstacle.yaw, origin=(0, 0), use_radians=True)
        return shapely.affinity.translate(poly, *obstacle.center)
    raise TypeError(f"unknown obstacle {obstacle!r}")


def footprints(spec: SceneSpec) -> list[sg.Polygon]:
    """Every wall's and obstacle's footprint, walls first."""
    return [wall_footprint(w) for w in spec.walls] + [obstacle_footprint(spec, o) for o in spec.obstacles]


def robot_footprint(pose: Pose2D, length: float, width: float) -> sg.Polygon:
    """The robot's rectangular footprint at a pose, as a shapely polygon."""
    return rectangle(pose.x, pose.y, length, width, pose.yaw)


class ClearanceMap:
    """Distance from a robot footprint to the nearest wall or obstacle, in one C call per query;
    and, for many cheap point queries (walking persons), a distance grid looked up in O(1)."""

    GRID_M = 0.04
    """Cell size of the point-distance grid (m)."""

    def __init__(self, spec: SceneSpec):
        shapes = footprints(spec)
        self._all = shapely.union_all(shapes) if shapes else sg.GeometryCollection()
        shapely.prepare(self._all)
        self._spec = spec
        self._grid: np.ndarray | None = None

    def point_distance(self, x: float, y: float) -> float:
        """Approximate distance (m, +-GRID_M) from a point to the nearest wall or obstacle; 0 inside one."""
        return float(self.points_distance(np.array([[x, y]]))[0])

    def points_distance(self, xy: np.ndarray) -> np.ndarray:
        """point_distance of every (..., 2) point at once; 0 outside the floor's 1 m border."""
        if self._grid is None:
            self._grid = self._distance_grid()
        sx, sy = self._spec.floor.size
        i = np.floor((xy[..., 1] + sy / 2 + 1.0) / self.GRID_M).astype(int)
        j = np.floor((xy[..., 0] + sx / 2 + 1.0) / self.GRID_M).astype(int)
        inside = (i >= 0) & (i < self._grid.shape[0]) & (j >= 0) & (j < self._grid.shape[1])
        found = self._grid[np.clip(i, 0, self._grid.shape[0] - 1), np.clip(j, 0, self._grid.shape[1] - 1)]
        return np.where(inside, found, 0.0)

    def _distance_grid(self) -> np.ndarray:
        import cv2

        sx, sy = self._spec.floor.size
        ny, nx = int((sy + 2.0) / self.GRID_M) + 1, int((sx + 2.0) / self.GRID_M) + 1
        ys = (np.arange(ny) + 0.5) * self.GRID_M - sy / 2 - 1.0
        xs = (np.arange(nx) + 0.5) * self.GRID_M - sx / 2 - 1.0
        gx, gy = np.meshgrid(xs, ys)
        inside = shapely.contains_xy(self._all, gx, gy) if not self._all.is_empty else np.zeros(gx.shape, bool)
        free = (~inside).astype(np.uint8)
        return cv2.distanceTransform(free, cv2.DIST_L2, 5).astype(np.float32) * self.GRID_M

    def distance(self, footprint: sg.Polygon) -> float:
        """0 when touching or overlapping; inf in an empty scene."""
        if self._all.is_empty:
            return math.inf
        return float(self._all.distance(footprint))

    def free_ahead(self, pose: Pose2D, length: float, width: float, reach: float) -> float:
        """How far (m, at most `reach`) a robot of this footprint can drive straight ahead from `pose` before
        its footprint touches a wall or an obstacle."""
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        mid = length / 2 + reach / 2
        lane = rectangle(pose.x + c * mid, pose.y + s * mid, reach, width, pose.yaw)
        hit = self._all.intersection(lane) if not self._all.is_empty else sg.GeometryCollection()
        if hit.is_empty:
            return reach
        # Into the robot's frame: x along the heading, from the front.
        local = shapely.affinity.rotate(shapely.affinity.translate(hit, -pose.x, -pose.y), -pose.yaw,
                                        origin=(0, 0), use_radians=True)
        return max(0.0, float(local.bounds[0]) - length / 2)
