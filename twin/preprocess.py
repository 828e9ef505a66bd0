"""Depth preprocessing shared by the twin and the real robot: one function, so both see the same input.

Invalid pixels (0 or NaN) stay 0; valid depth is clipped to max_depth; a frame of another size is
resized to the policy's 128x160 with nearest-neighbour, so holes never blend with their neighbours.
"""

from __future__ import annotations

import cv2
import numpy as np

from twin.camera import POLICY_SIZE


def preprocess_depth(depth: np.ndarray, max_depth: float = 10.0,
                     size: tuple[int, int] = POLICY_SIZE) -> np.ndarray:
    """(H, W) depth in metres -> (size) float32 metres in [0, max_depth], 0 = invalid."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"depth must be a 2-D image, got shape {d.shape}")
    d = np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0)
    d[d < 0] = 0.0
    if d.shape != tuple(size):
        d = cv2.resize(d, (size[1], size[0]), interpolation=cv2.INTER_NEAREST)
    np.minimum(d, max_depth, out=d)
    return d
