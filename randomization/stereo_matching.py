"""Active-stereo matching (pure OpenCV): left/right infrared images to depth in the left imager's frame.

The twin renders the images (twin/stereo.py); this module only does what the camera's ASIC does:
semi-global matching, invalidation, disparity to depth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from scenes.contract import D435_MAX_DEPTH_M

D435_BASELINE_M = 0.050
"""Distance between a D435's infrared imagers."""


@dataclass(frozen=True)
class StereoParams:
    """The active-stereo sensor and its matcher (defaults: a D435 at 424x240)."""

    width: int = 424
    """Infrared image width (px); 848 is the high-fidelity setting."""
    height: int = 240
    """Infrared image height (px)."""
    baseline_m: float = D435_BASELINE_M
    """Left-to-right imager distance (m)."""
    projector_offset_m: float = 0.025
    """Projector position along x from the left imager (m)."""
    projector_on: bool = True
    """Off, only ambient infrared light textures the scene."""
    projector_power: float = 6.0
    """Projector radiant intensity (render units); falls off with distance squared."""
    dot_count: int = 20000
    """Number of dots in the projected pattern."""
    pattern_seed: int = 435
    """The pattern is fixed for a camera, like a real projector's."""
    ir_ambient: float = 0.04
    """Ambient infrared level (0..1)."""
    ir_noise_sigma: float = 2.0
    """Imager read noise (grey levels of 255)."""
    min_depth: float = 0.2
    """Nearer returns are invalid (m)."""
    max_depth: float = D435_MAX_DEPTH_M
    """Farther returns are invalid (m)."""
    block_size: int = 7
    """SGBM matching window (odd)."""
    uniqueness_ratio: int = 10
    """SGBM uniqueness margin (%): ambiguous matches are invalid."""
    speckle_window: int = 80
    """SGBM speckle filter window (px); 0 disables."""
    lr_max_diff: int = 1
    """Left-right consistency tolerance (px); occluded pixels fail it."""


def dot_pattern(params: StereoParams, size: int = 1024) -> np.ndarray:
    """(size, size) float32 in [0, 1]: the projector's pseudo-random dots, slightly blurred."""
    rng = np.random.default_rng(params.pattern_seed)
    img = np.zeros((size, size), np.float32)
    img[rng.integers(0, size, params.dot_count), rng.integers(0, size, params.dot_count)] = 1.0
    img = cv2.GaussianBlur(img, (5, 5), 0.8)
    return img / img.max()


def to_ir8(image: np.ndarray, params: StereoParams, rng: np.random.Generator) -> np.ndarray:
    """Linear infrared intensity to an 8-bit imager frame with read noise."""
    noisy = image * 255.0 + rng.standard_normal(image.shape, dtype=np.float32) * params.ir_noise_sigma
    return np.clip(noisy, 0, 255).astype(np.uint8)


def match(left: np.ndarray, right: np.ndarray, fx: float, params: StereoParams) -> np.ndarray:
    """Depth (m, float32, 0 = invalid) in the left imager's frame from 8-bit left/right images."""
    max_disp = fx * params.baseline_m / params.min_depth
    num = math.ceil(max_disp / 16.0) * 16
    bs = params.block_size
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=bs, P1=8 * bs * bs,
                                 P2=32 * bs * bs, disp12MaxDiff=params.lr_max_diff,
                                 uniquenessRatio=params.uniqueness_ratio, speckleWindowSize=params.speckle_window,
                                 speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM)
    disp = sgbm.compute(left, right).astype(np.float32) / 16.0
    depth = np.where(disp > 0, fx * params.baseline_m / np.maximum(disp, 1e-6), 0.0).astype(np.float32)
    depth[(depth < params.min_depth) | (depth > params.max_depth)] = 0.0
    return depth
