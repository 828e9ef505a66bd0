"""Pictures for people: a colourised depth image beside a top-down map with the robot on it."""

from __future__ import annotations

import math

import cv2
import numpy as np
import shapely.geometry as sg

from scenes.contract import D435_MAX_DEPTH_M
from scenes.geometry import robot_footprint
from scenes.spec import Pose2D, SceneSpec
from scenes.topdown import MapView, draw_map, draw_path, draw_polygon

PANEL_H = 320


def colorize_depth(depth: np.ndarray, max_depth: float = D435_MAX_DEPTH_M, height: int = PANEL_H) -> np.ndarray:
    """RGB uint8 image of metric depth: near = warm, far = cool, invalid = black."""
    d = np.clip(depth / max_depth, 0, 1)
    img = cv2.applyColorMap((255 * (1 - d)).astype(np.uint8), cv2.COLORMAP_TURBO)
    img[depth <= 0] = 0
    img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    width = round(depth.shape[1] * height / depth.shape[0])
    return cv2.resize(img, (width, height), interpolation=cv2.INTER_NEAREST)


class TopDownPainter:
    """Draws the robot, its camera's field of view and its path on the scene's map."""

    def __init__(self, spec: SceneSpec, robot_size: tuple[float, float], hfov_rad: float, size_px: int = PANEL_H):
        self.base, self.view = draw_map(spec, MapView.fit(spec, size_px))
        self.robot_size, self.hfov = robot_size, hfov_rad

    def draw(self, pose: Pose2D, path: np.ndarray, collided: bool = False, pan: float = 0.0) -> np.ndarray:
        img = self.base.copy()
        draw_path(img, self.view, path, (30, 90, 220))
        heading = pose.yaw + pan
        fov = [(pose.x, pose.y)] + [(pose.x + 1.5 * math.cos(heading + a), pose.y + 1.5 * math.sin(heading + a))
                                    for a in np.linspace(-self.hfov / 2, self.hfov / 2, 9)]
        overlay = img.copy()
        draw_polygon(overlay, self.view, sg.Polygon(fov), (255, 220, 80))
        img = cv2.addWeighted(overlay, 0.35, img, 0.65, 0)
        color = (220, 30, 30) if collided else (30, 160, 60)
        draw_polygon(img, self.view, robot_footprint(pose, *self.robot_size), color)
        return img


def side_by_side(depth_rgb: np.ndarray, map_rgb: np.ndarray, caption: str = "") -> np.ndarray:
    """Depth and map panels in one RGB frame, with an optional caption bar."""
    h = max(depth_rgb.shape[0], map_rgb.shape[0])

    def pad(im: np.ndarray) -> np.ndarray:
        return np.pad(im, ((0, h - im.shape[0]), (0, 0), (0, 0)), constant_values=255)

    frame = np.concatenate([pad(depth_rgb), np.full((h, 6, 3), 255, np.uint8), pad(map_rgb)], axis=1)
    if caption:
        bar = np.full((24, frame.shape[1], 3), 255, np.uint8)
        cv2.putText(bar, caption, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
        frame = np.concatenate([frame, bar], axis=0)
    # Even sizes keep video encoders happy.
    return frame[: frame.shape[0] // 2 * 2, : frame.shape[1] // 2 * 2]
