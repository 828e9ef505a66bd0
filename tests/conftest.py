"""Shared helpers: tiny hand-made scenes so each test controls exactly what the robot can hit."""

from __future__ import annotations

import pytest

from scenes.spec import Box, Floor, Pose2D, SceneSpec, Wall

ORIGIN = Pose2D()


def open_floor(*obstacles, walls=(), start: Pose2D = ORIGIN, size=(12.0, 12.0)) -> SceneSpec:
    return SceneSpec(name="test_scene", floor=Floor(size=size), walls=tuple(walls), obstacles=tuple(obstacles),
                     robot_start=start)


def wall_ahead(distance: float, thickness: float = 0.1, height: float = 1.0) -> Wall:
    """A wall across +x whose near face is `distance` metres from the origin."""
    x = distance + thickness / 2
    return Wall(start=(x, -3.0), end=(x, 3.0), thickness=thickness, height=height)


@pytest.fixture
def box_scene() -> SceneSpec:
    return open_floor(Box(center=(3.0, 0.0), size=(0.5, 0.5, 1.0)))
