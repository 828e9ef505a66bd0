"""The twin's depth sensor: exact SAPIEN depth passed through a named sensor model every frame."""

from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np

from randomization.depth_models import DepthFrame, RealSenseModel, make_model
from randomization.params import apply

# OpenCV's worker threads would compete with lavapipe's render threads for the same cores, and the
# images here are too small to gain from them (bench/sensors.py: 0.65 -> 0.54 of an env step).
cv2.setNumThreads(1)


class TwinSensor:
    """A parametric model (clean, realsense, kinect) on top of one of the sim's camera views."""

    def __init__(self, name: str, overrides: Mapping[str, float], sim, view: str = "policy"):
        self.name, self.sim, self.view = name, sim, view
        self.model = make_model(name, overrides)
        self._base = self.model.params
        # Only the RealSense model looks at per-object reflectivity, which needs the segmentation image.
        self._needs_segmentation = isinstance(self.model, RealSenseModel)

    def _uses_reflectivity(self, reflectivity: Mapping[int, float]) -> bool:
        """Only a surface darker than the model's threshold changes the output; skip the extra read otherwise."""
        if not (self._needs_segmentation and reflectivity):
            return False
        return min(reflectivity.values()) < self.model.params.dark_reflectivity

    def set_params(self, values: Mapping[str, float]) -> None:
        """Drawn values replace the configured ones (the overrides stay underneath)."""
        self.model = type(self.model)(apply(self._base, values))

    def measure(self, reflectivity: Mapping[int, float], rng: np.random.Generator) -> np.ndarray:
        """The sensor's depth for the last render (m, 0 = invalid)."""
        k = self.sim.cameras[self.view].intrinsics
        seg = self.sim.segmentation(self.view) if self._uses_reflectivity(reflectivity) else None
        frame = DepthFrame(self.sim.depth(self.view), k, segmentation=seg,
                           reflectivity=reflectivity)
        return self.model.apply(frame, rng)


def make_sensor(name: str, overrides: Mapping[str, float], sim, view: str = "policy"):
    """The sensor named in the env config; 'stereo' renders an infrared pair and matches it."""
    if name == "stereo":
        from twin.stereo import StereoSensor

        return StereoSensor(overrides, sim, view)
    return TwinSensor(name, overrides, sim, view)
