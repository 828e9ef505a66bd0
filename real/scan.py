"""Scan to twin: a SceneSpec of a real room from a scanned mesh or from posed depth frames.

Posed depth frames (a TUM folder with groundtruth.txt, or `twin follow` pairs, whose real frames come
with camera poses) are fused with open3d's TSDF integration into a mesh. The mesh (fused, or a PLY / OBJ
/ GLB from any scanner, in world coordinates with z up and the floor at z = 0) loses its floor (the twin
has its own, and a scanned floor would count as an obstacle) and becomes one mesh obstacle of a new
SceneSpec, written beside it. The twin then renders the real room for twin-follows-real and gap reports.
Its footprint is the mesh's convex hull, so the twin can render a scanned room but not drive in it.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from scenes.contract import Intrinsics
from scenes.spec import Floor, Mesh, Pose2D, SceneSpec, save_spec

FLOOR_CUT_M = 0.02
"""Triangles entirely below this height are the floor and are dropped."""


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
                    floor_cut: float = FLOOR_CUT_M, description: str = "") -> SceneSpec:
    """Writes OUT (a SceneSpec YAML) and OUT's stem + '_mesh.ply' (the floorless mesh) beside it."""
    import trimesh

    mesh_path, out = Path(mesh_path), Path(out)
    try:
        mesh = trimesh.load(mesh_path, force="mesh")
    except Exception as e:  # trimesh raises many kinds on bad files
        raise ValueError(f"{mesh_path}: cannot read the mesh ({type(e).__name__}: {e})") from None
    vertices, triangles = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    if not len(triangles):
        raise ValueError(f"{mesh_path}: the mesh has no triangles")
    kept = drop_floor(vertices, triangles, floor_cut)
    if not len(kept):
        raise ValueError(f"{mesh_path}: nothing above the floor (z > {floor_cut} m): is z up, floor at 0?")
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
                     obstacles=(Mesh(path=mesh_out.name, center=(0.0, 0.0)),),
                     robot_start=start or free_start(np.asarray(room.vertices), (lo[0], lo[1], hi[0], hi[1])))
    save_spec(spec, out)
    return replace(spec, source_dir=str(out.parent))


def scene_from_frames(frames: list[tuple[np.ndarray, Intrinsics, np.ndarray]], out: Path | str, name: str = "",
                      voxel_m: float = 0.02) -> SceneSpec:
    """Fuses posed depth frames and makes the scene from the result."""
    import open3d as o3d

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fused = out.with_name(out.stem + "_fused.ply")
    o3d.io.write_triangle_mesh(str(fused), fuse_depth(frames, voxel_m))
    try:
        return scene_from_mesh(fused, out, name, description=f"fused from {len(frames)} posed depth frames")
    finally:
        fused.unlink()


def posed_frames(src: Path, reading=None) -> list[tuple[np.ndarray, Intrinsics, np.ndarray]]:
    """(depth, intrinsics, camera pose) of a TUM folder with groundtruth.txt (read with `reading`, a
    real.tum.DepthReading) or of twin-follow pairs."""
    from real.gap_report import GapInputError, recording_kind
    from real.pairs_io import read_pairs
    from real.tum import read_tum

    kind = recording_kind(src)
    if kind == "pairs":
        return [(p.real, p.intrinsics, p.camera_pose) for p in read_pairs(src)]
    if kind == "bag":
        raise GapInputError(f"{src}: no posed frames: a bag has no camera poses; run `twin follow` on it first")
    frames = [f for f in read_tum(src, reading) if f.pose is not None]
    if not frames:
        raise GapInputError(f"{src}: no posed frames (a TUM folder needs groundtruth.txt; a bag needs `twin follow` "
                            f"first)")
    return [(f.depth, f.intrinsics, f.pose) for f in frames]
