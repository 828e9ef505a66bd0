"""Top-down map images of a scene (pure numpy/OpenCV), for `twin scenes show`, renders and videos."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import shapely.geometry as sg

from scenes.geometry import obstacle_envelope, obstacle_footprint, wall_footprint
from scenes.spec import SceneSpec


@dataclass(frozen=True)
class MapView:
    """Maps world x-y (m) to pixel coordinates of a top-down image: x to the right, y up."""

    x0: float
    """World x at the image's left edge."""
    y1: float
    """World y at the image's top edge."""
    px_per_m: float
    """Scale."""
    width: int
    """Image width (px)."""
    height: int
    """Image height (px)."""

    @classmethod
    def fit(cls, spec: SceneSpec, size_px: int = 480, margin_m: float = 0.3) -> MapView:
        """A view that shows the whole floor (plus a margin) in `size_px` pixels along its longer side."""
        sx, sy = spec.floor.size
        scale = (size_px - 1) / (max(sx, sy) + 2 * margin_m)
        return cls(-sx / 2 - margin_m, sy / 2 + margin_m, scale,
                   round((sx + 2 * margin_m) * scale) + 1, round((sy + 2 * margin_m) * scale) + 1)

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """World (x, y) in metres to pixel (column, row)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.stack([(xy[:, 0] - self.x0) * self.px_per_m, (self.y1 - xy[:, 1]) * self.px_per_m], 1)


PERSON_RADIUS = 0.22  # drawn size of a person on maps (m)
PERSON_BGR = (60, 60, 200)


def bgr(rgb: tuple[float, float, float]) -> tuple[int, int, int]:
    r, g, b = (round(255 * min(max(c, 0.0), 1.0)) for c in rgb)
    return b, g, r


def draw_map(spec: SceneSpec, view: MapView | None = None) -> tuple[np.ndarray, MapView]:
    """An RGB uint8 top-down map: floor, walls (dark), obstacles (their colours), robot start (arrow)."""
    view = view or MapView.fit(spec)
    img = np.full((view.height, view.width, 3), 255, np.uint8)
    sx, sy = spec.floor.size
    floor = sg.box(-sx / 2, -sy / 2, sx / 2, sy / 2)
    draw_polygon(img, view, floor, tuple(int(0.5 * c + 127) for c in bgr(spec.floor.color)))
    for obstacle in spec.obstacles:
        envelope, solid = obstacle_envelope(spec, obstacle), obstacle_footprint(spec, obstacle)
        color = bgr(obstacle.color)
        if envelope.equals(solid):
            draw_polygon(img, view, solid, color)
        else:  # furniture: a light top over the legs the robot can actually hit
            draw_polygon(img, view, envelope, tuple(int(0.45 * c + 140) for c in color))
            for leg in getattr(solid, "geoms", [solid]):
                draw_polygon(img, view, leg, color)
    for person in spec.persons:
        draw_polygon(img, view, sg.Point(person.start).buffer(PERSON_RADIUS), PERSON_BGR)
        if person.motion == "waypoints":
            draw_path(img, view, np.asarray([person.start, *person.waypoints]), PERSON_BGR)
    for wall in spec.walls:
        draw_polygon(img, view, wall_footprint(wall), (60, 60, 60))
    draw_pose_arrow(img, view, spec.robot_start.x, spec.robot_start.y, spec.robot_start.yaw, (40, 160, 40))
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB), view


def draw_pose_arrow(img: np.ndarray, view: MapView, x: float, y: float, yaw: float,
                    color: tuple[int, int, int], length_m: float = 0.5) -> None:
    a, b = view.to_px([[x, y], [x + length_m * np.cos(yaw), y + length_m * np.sin(yaw)]])
    cv2.arrowedLine(img, tuple(int(v) for v in a), tuple(int(v) for v in b), color, 2, cv2.LINE_AA, tipLength=0.3)


def draw_polygon(img: np.ndarray, view: MapView, poly: sg.Polygon, color: tuple[int, int, int],
                 thickness: int = -1) -> None:
    """Fills (thickness -1) or outlines a world polygon on a map image in place."""
    pts = np.round(view.to_px(np.asarray(poly.exterior.coords)) * 16).astype(np.int32)
    if thickness < 0:
        cv2.fillPoly(img, [pts], color, lineType=cv2.LINE_AA, shift=4)
    else:
        cv2.polylines(img, [pts], True, color, thickness, cv2.LINE_AA, shift=4)


def draw_path(img: np.ndarray, view: MapView, xy: np.ndarray, color: tuple[int, int, int]) -> None:
    """Draws a path (N x 2 world points) onto a map image, antialiased."""
    if len(xy) < 2:
        return
    pts = np.round(view.to_px(xy) * 16).astype(np.int32)
    cv2.polylines(img, [pts], False, color, 1, cv2.LINE_AA, shift=4)


def contact_sheet(specs: list[SceneSpec], tile_px: int = 256, columns: int = 6) -> np.ndarray:
    """RGB grid of the scenes' top-down maps, each labelled with its name."""
    columns = max(1, min(columns, len(specs)))
    rows = -(-len(specs) // columns)
    sheet = np.full((rows * (tile_px + 20), columns * tile_px, 3), 255, np.uint8)
    for i, spec in enumerate(specs):
        img, _ = draw_map(spec, MapView.fit(spec, tile_px - 8))
        r, c = divmod(i, columns)
        y, x = r * (tile_px + 20), c * tile_px
        h, w = img.shape[:2]
        sheet[y + 4: y + 4 + h, x + 4: x + 4 + w] = img
        cv2.putText(sheet, spec.name, (x + 4, y + tile_px + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (20, 20, 20), 1,
                    cv2.LINE_AA)
    return sheet
