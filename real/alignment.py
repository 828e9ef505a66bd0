"""Initial-pose alignment for twin-follows-real: ICP of a real depth frame against the twin (open3d).

Odometry starts wherever the robot was switched on; the scene's robot_start is only a guess. The real
frame's points, placed with the guessed camera pose, are registered point-to-plane against the twin's
points rendered at that pose; the correction (kept planar: x, y, yaw) moves the odom frame in the scene.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from real.frames import planar_part
from scenes.contract import Intrinsics

log = logging.getLogger(__name__)


def backproject(depth: np.ndarray, k: Intrinsics, stride: int = 4) -> np.ndarray:
    """(N, 3) optical-frame points of the valid pixels, every `stride`-th row and column."""
    d = depth[::stride, ::stride]
    v, u = np.nonzero(d > 0)
    z = d[v, u].astype(float)
    u, v = u * stride, v * stride
    return np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z], axis=1)


def _transform(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ m[:3, :3].T + m[:3, 3]


def align_odom_origin(follower, frames: list[tuple[np.ndarray, tuple[float, float, float], Intrinsics]],
                      rounds: int = 3, max_distance: float = 0.3, stride: int = 2) -> np.ndarray:
    """The follower's world <- odom transform corrected so that the real frames match the twin.

    `frames` are (real depth, base pose in odom, intrinsics) from the start of the stream; several frames
    seen while the robot moves constrain x, y and yaw where one view of a flat wall would not."""
    import open3d as o3d

    world_from_odom = follower.world_from_odom.copy()
    start = world_from_odom.copy()
    log.info("aligning the odometry origin by ICP on %d frames (%d rounds)...", len(frames), rounds)
    for r in range(rounds):
        real_pts, twin_pts = [], []
        for depth, base_pose, k in frames:
            pose = follower.world_from_odom_pose(world_from_odom, base_pose)
            real_pts.append(_transform(pose, backproject(depth, k, stride)))
            twin_pts.append(_transform(pose, backproject(follower.renderer.render(pose, k), k, stride)))
        source, target = np.concatenate(real_pts), np.concatenate(twin_pts)
        if len(source) < 100 or len(target) < 100:
            break  # too little valid depth to say anything
        src, tgt = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
        src.points, tgt.points = o3d.utility.Vector3dVector(source), o3d.utility.Vector3dVector(target)
        tgt.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.1, max_nn=30))
        result = o3d.pipelines.registration.registration_icp(
            src, tgt, max_distance / (r + 1), np.eye(4),
            o3d.pipelines.registration.TransformationEstimationPointToPlane(),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=60))
        world_from_odom = planar_part(result.transformation) @ world_from_odom
        log.info("ICP round %d/%d: fitness %.2f, inlier RMSE %.3f m", r + 1, rounds, result.fitness,
                 result.inlier_rmse)
    moved = start[:2, 3] - world_from_odom[:2, 3]
    yaw, yaw_before = (math.degrees(math.atan2(m[1, 0], m[0, 0])) for m in (world_from_odom, start))
    log.info("ICP moved the odometry origin by %.3f m and %.1f deg: now x %.3f, y %.3f, yaw %.1f deg "
             "(pass it as --initial-pose to skip the alignment)", float(np.hypot(*moved)), yaw - yaw_before,
             world_from_odom[0, 3], world_from_odom[1, 3], yaw)
    return world_from_odom
