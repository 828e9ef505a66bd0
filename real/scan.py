"""Scan to twin: a SceneSpec of a real room from a scanned mesh or from posed depth frames.

Posed depth frames (a TUM folder with groundtruth.txt, or `twin follow` pairs, whose real frames come
with camera poses) are fused with open3d's TSDF integration into a mesh. The mesh (fused, or a PLY / OBJ
/ GLB from any scanner) is turned so that the world's up (`--world-up`: z, y or -y, the KinectFusion /
7-Scenes convention) is the twin's z, and the floor is fitted: the lowest height holding a good share of
the upward-facing area, refined to the median of those faces, is moved to z = 0 (not the lowest
point, which sits below the floor by the scan's noise). The stated up is checked against the end of the
scan that holds the most flat area (where its floor is), with a warning when they disagree. The floor
is then cut off (the twin has its own, and a scanned floor would count as an obstacle) and the rest
becomes one mesh obstacle at its fitted heights
(`Mesh.z = 0`), written beside the SceneSpec. From posed frames the robot starts under the first frame's
camera, looking where it looked, so `twin follow` of the same recording starts where it did. The twin
then renders the real room for twin-follows-real and gap reports. Its footprint is the mesh's convex
hull, so the twin can render a scanned room but not drive in it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from pathlib import Path
from typing import Literal

import numpy as np

from scenes.atomic import write_json_atomic
from scenes.contract import Intrinsics
from scenes.spec import Floor, Mesh, Pose2D, SceneSpec, save_spec

log = logging.getLogger(__name__)

FLOOR_CUT_M = 0.02
"""Triangles entirely below this height above the fitted floor are the floor and are dropped."""

WorldUp = Literal["z", "y", "-y"]
UP_ROTATIONS: dict[str, np.ndarray] = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),  # +y becomes +z
    "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]),  # -y (y down) becomes +z
}
"""Rotations taking each supported world-up axis to the twin's z."""


def fuse_depth(frames: list[tuple[np.ndarray, Intrinsics, np.ndarray]], voxel_m: float = 0.02,
               max_depth: float = 6.0, max_resolution: int = 384):
    """An open3d TriangleMesh fused from (depth m, intrinsics, 4x4 world pose of the optical frame).

    A uniform TSDF volume over the frames' extent (open3d 0.20's ScalableTSDFVolume extracts nothing on
    this machine, even from open3d's own TUM example); its voxels grow when the room would need more
    than `max_resolution` per side."""
    import open3d as o3d

    points = []
    for depth, k, pose in frames:
        v, u = np.nonzero((depth > 0) & (depth < max_depth))
        z = depth[v, u].astype(float)
        pts = np.stack([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z], axis=1)[::17]
        points.append(pts @ pose[:3, :3].T + pose[:3, 3])
    if not points or not sum(len(p) for p in points):
        raise ValueError("no valid depth to fuse")
    allp = np.concatenate(points)
    lo, hi = allp.min(axis=0) - 0.2, allp.max(axis=0) + 0.2
    length = float((hi - lo).max())
    resolution = int(min(max_resolution, math.ceil(length / voxel_m)))
    voxel = length / resolution
    volume = o3d.pipelines.integration.UniformTSDFVolume(
        length, resolution, 4 * voxel, o3d.pipelines.integration.TSDFVolumeColorType.NoColor, lo.reshape(3, 1))
    for depth, k, pose in frames:
        h, w = depth.shape
        intr = o3d.camera.PinholeCameraIntrinsic(w, h, k.fx, k.fy, k.cx, k.cy)
        d = o3d.geometry.Image(np.ascontiguousarray(depth, np.float32))
        color = o3d.geometry.Image(np.zeros((h, w, 3), np.uint8))
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(color, d, depth_scale=1.0, depth_trunc=max_depth,
                                                                  convert_rgb_to_intensity=False)
        volume.integrate(rgbd, intr, np.linalg.inv(pose))  # open3d wants the world-to-camera extrinsic
    mesh = volume.extract_triangle_mesh()
    if len(mesh.triangles) == 0:
        raise ValueError("TSDF fusion produced an empty mesh: check the poses and the depth")
    return mesh


def _face_normals_areas(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    tri = vertices[triangles]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(cross, axis=1) / 2
    return cross / np.maximum(2 * area[:, None], 1e-12), area


def floor_side(vertices: np.ndarray, triangles: np.ndarray, slab_m: float = 0.05) -> str:
    """Which way the scan's floor says is up: of the six axis directions, the one with the most flat area
    facing along it within `slab_m` of the scan's end in the opposite direction (a floor is a large flat area
    at the bottom of the scan; a wall at the end of a horizontal axis is smaller than the floor a robot sees
    around itself)."""
    normals, area = _face_normals_areas(vertices, triangles)
    centres = vertices[triangles].mean(axis=1)
    best, best_area = "z", -1.0
    for i, axis in enumerate("xyz"):
        flat = np.abs(normals[:, i]) > 0.95
        for sign, bottom in (("", centres[:, i].min()), ("-", centres[:, i].max())):
            near = flat & (np.abs(centres[:, i] - bottom) <= slab_m)
            if area[near].sum() > best_area:
                best, best_area = sign + axis, float(area[near].sum())
    return best


def fit_floor(vertices: np.ndarray, triangles: np.ndarray, bin_m: float = 0.01) -> float | None:
    """Height of the floor (z up): the lowest 1 cm level holding at least a fifth of the largest upward-facing
    area found in the lowest 40 % of the scan's height (a table top may hold more than the visible floor),
    refined to the area-weighted median of the faces within 2 cm of it; None when the scan shows no such area."""
    normals, area = _face_normals_areas(vertices, triangles)
    z = vertices[triangles][:, :, 2].mean(axis=1)
    lo, hi = float(vertices[:, 2].min()), float(vertices[:, 2].max())
    up = (np.abs(normals[:, 2]) > 0.95) & (z <= lo + 0.4 * (hi - lo))
    if area[up].sum() <= 0:
        return None
    edges = np.arange(lo, lo + 0.4 * (hi - lo) + 2 * bin_m, bin_m)
    mass, _ = np.histogram(z[up], bins=edges, weights=area[up])
    # The lowest level with a good share of the flat area: a table top can hold more than the visible floor.
    level = edges[int(np.flatnonzero(mass >= 0.2 * mass.max())[0])] + bin_m / 2
    near = up & (np.abs(z - level) <= 0.02)
    order = np.argsort(z[near])
    cumulative = np.cumsum(area[near][order])
    return float(z[near][order][np.searchsorted(cumulative, cumulative[-1] / 2)])


def seat_on_floor(vertices: np.ndarray, triangles: np.ndarray, up: WorldUp = "z",
                  source: str = "scan") -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The vertices turned so `up` is z and shifted so the fitted floor is at z = 0, that 4x4 transform
    (scene from scan), and warnings."""
    warnings = []
    seen = floor_side(vertices, triangles)
    if seen != up:
        warnings.append(f"{source}: its floor looks like the bottom of the {seen} axis (the most flat area at an "
                        f"end of the scan), but the world up is taken as {up}: if {seen} is up, pass "
                        f"--world-up {seen}")
    turned = vertices @ UP_ROTATIONS[up].T
    floor = fit_floor(turned, triangles)
    if floor is None:
        warnings.append(f"{source}: no floor-like area found; its lowest point is taken as the floor")
        floor = float(turned[:, 2].min())
    transform = np.eye(4)
    transform[:3, :3] = UP_ROTATIONS[up]
    transform[2, 3] = -floor
    return turned - np.array([0.0, 0.0, floor]), transform, warnings


def drop_floor(vertices: np.ndarray, triangles: np.ndarray, cut: float = FLOOR_CUT_M) -> np.ndarray:
    """The triangles that are not floor (at least one vertex above `cut`)."""
    return triangles[(vertices[triangles][:, :, 2] > cut).any(axis=1)]


def free_start(vertices: np.ndarray, bounds: tuple[float, float, float, float], step: float = 0.1) -> Pose2D:
    """The grid point farthest from every obstacle vertex at the robot's height, inside the bounds."""
    from scipy.spatial import cKDTree

    body = vertices[(vertices[:, 2] > 0.05) & (vertices[:, 2] < 0.6)][:, :2]
    xs = np.arange(bounds[0] + 0.3, bounds[2] - 0.3, step)
    ys = np.arange(bounds[1] + 0.3, bounds[3] - 0.3, step)
    if not len(body) or not len(xs) or not len(ys):
        return Pose2D(0.0, 0.0, 0.0)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    dist, _ = cKDTree(body).query(grid)
    x, y = grid[int(np.argmax(dist))]
    return Pose2D(round(float(x), 3), round(float(y), 3), 0.0)


def scene_from_mesh(mesh_path: Path | str, out: Path | str, name: str = "", start: Pose2D | None = None,
                    floor_cut: float = FLOOR_CUT_M, description: str = "", up: WorldUp = "z") -> SceneSpec:
    """Writes OUT (a SceneSpec YAML) and OUT's stem + '_mesh.ply' (the floorless mesh, z up, floor at 0)
    beside it; warnings (world up against the scan, no floor found) are logged."""
    import trimesh

    mesh_path, out = Path(mesh_path), Path(out)
    try:
        mesh = trimesh.load(mesh_path, force="mesh")
    except Exception as e:  # trimesh raises many kinds on bad files
        raise ValueError(f"{mesh_path}: cannot read the mesh ({type(e).__name__}: {e})") from None
    vertices, triangles = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    if not len(triangles):
        raise ValueError(f"{mesh_path}: the mesh has no triangles")
    if up not in UP_ROTATIONS:
        raise ValueError(f"world up {up!r}: choose one of {', '.join(UP_ROTATIONS)}")
    vertices, transform, warnings = seat_on_floor(vertices, triangles, up, str(mesh_path))
    for w in warnings:
        log.warning("%s", w)
    kept = drop_floor(vertices, triangles, floor_cut)
    if not len(kept):
        raise ValueError(f"{mesh_path}: nothing above the fitted floor (z > {floor_cut} m): is the world up {up}?")
    out.parent.mkdir(parents=True, exist_ok=True)
    mesh_out = out.with_name(out.stem + "_mesh.ply")
    room = trimesh.Trimesh(vertices, kept, process=True)
    room.remove_unreferenced_vertices()
    room.export(mesh_out)
    lo, hi = room.bounds[0], room.bounds[1]
    span = max(hi[0] - lo[0], hi[1] - lo[1])
    size = 2 * math.ceil(max(abs(lo[0]), abs(hi[0]), abs(lo[1]), abs(hi[1])) + 0.5)
    spec = SceneSpec(name=name or out.stem,
                     description=description or f"scanned from {mesh_path.name} ({span:.1f} m across)",
                     floor=Floor(size=(float(size), float(size))),
                     obstacles=(Mesh(path=mesh_out.name, center=(0.0, 0.0), z=0.0),),
                     robot_start=start or free_start(np.asarray(room.vertices), (lo[0], lo[1], hi[0], hi[1])))
    save_spec(spec, out)
    write_json_atomic(scan_transform_path(out), {
        "scene_from_scan": transform.round(9).tolist(), "world_up": up, "floor_m": round(-float(transform[2, 3]), 4),
        "source": str(mesh_path), "note": "twin follow maps posed frames into the scene with this"})
    return replace(spec, source_dir=str(out.parent))


def scan_transform_path(scene_file: Path) -> Path:
    """Where from-scan writes the transform from the scan's world into the scene (beside the scene file)."""
    return scene_file.with_name(scene_file.stem + "_scan.json")


def scene_from_scan(scene_file: Path | str) -> np.ndarray | None:
    """The 4x4 scene-from-scan transform from-scan wrote for a scene file; None for other scenes."""
    import json

    path = scan_transform_path(Path(scene_file))
    return np.array(json.loads(path.read_text())["scene_from_scan"]) if path.exists() else None


def camera_start(camera_pose: np.ndarray, up: WorldUp = "z") -> Pose2D:
    """Where the robot stood for a camera pose: under the camera, facing its optical axis (z), in the
    frame whose z is `up` (the turn seat_on_floor gives the mesh; its floor shift moves nothing in x-y)."""
    turned = UP_ROTATIONS[up] @ camera_pose[:3, :]
    x, y = turned[0, 3], turned[1, 3]
    forward = turned[:3, 2]
    return Pose2D(round(float(x), 3), round(float(y), 3), round(math.atan2(forward[1], forward[0]), 4))


def scene_from_frames(frames: list[tuple[np.ndarray, Intrinsics, np.ndarray]], out: Path | str, name: str = "",
                      voxel_m: float = 0.02, up: WorldUp = "z") -> SceneSpec:
    """Fuses posed depth frames and makes the scene from the result; the robot starts where the first
    frame's camera stood."""
    import open3d as o3d

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fused = out.with_name(out.stem + "_fused.ply")
    o3d.io.write_triangle_mesh(str(fused), fuse_depth(frames, voxel_m))
    try:
        return scene_from_mesh(fused, out, name, start=camera_start(frames[0][2], up), up=up,
                               description=f"fused from {len(frames)} posed depth frames")
    finally:
        fused.unlink()


def posed_frames(src: Path, reading=None) -> list[tuple[np.ndarray, Intrinsics, np.ndarray]]:
    """(depth, intrinsics, camera pose) of a TUM folder with groundtruth.txt (read with `reading`, a
    real.tum.DepthReading) or of twin-follow pairs."""
    from real.recordings import RecordingError, read_recording

    recording = read_recording(src, reading)
    if recording.kind == "bag":
        raise RecordingError(f"{src}: no posed frames: a bag has no camera poses; run `twin follow` on it first")
    frames = [(d, k, pose) for d, k, pose in zip(recording.real, recording.frame_intrinsics, recording.poses,
                                                  strict=True) if pose is not None]
    if not frames:
        raise RecordingError(f"{src}: no posed frames (a TUM folder needs groundtruth.txt; a bag needs `twin follow` "
                             f"first)")
    return frames
