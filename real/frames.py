"""Rigid transforms between the frames of the bridge: quaternions (x, y, z, w, as ROS orders them),
4x4 matrices, and the planar poses of a ground robot."""

from __future__ import annotations

import math

import numpy as np


def yaw_quaternion(yaw: float) -> np.ndarray:
    """(x, y, z, w) of a rotation by `yaw` about z."""
    return np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


def quaternion_yaw(q: np.ndarray) -> float:
    """The heading of an (x, y, z, w) rotation (its rotation about z)."""
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def rotation_quaternion(m: np.ndarray) -> np.ndarray:
    """(x, y, z, w) of a 3x3 rotation matrix.

    Shepperd's way: the largest component comes from the diagonal and the others from off-diagonal sums and
    differences. Taking each from the diagonal turns a float32 matrix's 1e-7 rounding into a 1e-4 rotation."""
    m = np.asarray(m, float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    largest = int(np.argmax([m[0, 0], m[1, 1], m[2, 2], trace]))
    if largest == 3:
        w = math.sqrt(max(0.0, 1.0 + trace)) / 2
        q = [(m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w), (m[1, 0] - m[0, 1]) / (4 * w), w]
    else:
        i, j, k = largest, (largest + 1) % 3, (largest + 2) % 3
        big = math.sqrt(max(0.0, 1.0 + m[i, i] - m[j, j] - m[k, k])) / 2
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / (4 * big)]
        q[i], q[j], q[k] = big, (m[j, i] + m[i, j]) / (4 * big), (m[k, i] + m[i, k]) / (4 * big)
    q = np.array(q) / np.linalg.norm(q)
    return q if q[3] >= 0 else -q


def quaternion_matrix(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """4x4 transform from a translation and an (x, y, z, w) rotation."""
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = t
    return m


def planar_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """4x4 transform of a planar pose."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1]], float)


def planar_pose(m: np.ndarray) -> tuple[float, float, float]:
    """The (x, y, yaw) of a rigid transform (4x4)."""
    return float(m[0, 3]), float(m[1, 3]), math.atan2(m[1, 0], m[0, 0])


def planar_part(m: np.ndarray) -> np.ndarray:
    """The x, y, yaw part of a rigid transform, as a 4x4."""
    return planar_matrix(*planar_pose(m))


class TransformTree:
    """The newest transform of each child frame seen on tf, chained on demand (tf2's lookup at 'latest',
    without its history: enough for a camera chain whose joints move slowly against the decision rate)."""

    def __init__(self) -> None:
        self._parent: dict[str, tuple[str, np.ndarray]] = {}  # child -> (parent, child in parent)

    def add(self, parent: str, child: str, translation: np.ndarray, rotation: np.ndarray) -> None:
        """Records `child`'s pose in `parent` (an (x, y, z, w) rotation), replacing the one before."""
        self._parent[child] = (parent, quaternion_matrix(translation, rotation))

    def chain(self, root: str, frame: str) -> np.ndarray | None:
        """`frame` in `root` (4x4) composed from the newest transforms; None while a link is missing."""
        m = np.eye(4)
        for _ in range(32):  # a camera chain is a few links long; a longer walk means a loop
            if frame == root:
                return m
            link = self._parent.get(frame)
            if link is None:
                return None
            frame, m = link[0], link[1] @ m
        return None
