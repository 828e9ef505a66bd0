"""Shared fixtures (the helpers they use live in samples.py, which tests import)."""

from __future__ import annotations

import pytest
from samples import open_floor

from scenes.spec import Box, SceneSpec


@pytest.fixture
def box_scene() -> SceneSpec:
    return open_floor(Box(center=(3.0, 0.0), size=(0.5, 0.5, 1.0)))
