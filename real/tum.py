"""TUM RGB-D style recordings: 16-bit depth PNGs (value / 5000 = metres, 0 invalid), an optional
groundtruth.txt of poses (timestamp tx ty tz qx qy qz qw), and intrinsics.

Two layouts are read: the benchmark's own (depth.txt listing "timestamp path", files in depth/) and a
flat folder of *depth*.png files (such as ../shared/realdepth-sample). Intrinsics come from the caller,
else from a meta.json beside the frames (as the shared sample has), else it is an error.
"""

from __future__ import annotations

import bisect
import json
import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from scenes.contract import Intrinsics

TUM_DEPTH_SCALE = 5000.0
"""Depth PNG units per metre in the TUM RGB-D benchmark."""


def bundled_sample() -> Path:
    """Three real Kinect frames shipped with tracktwin (TUM RGB-D benchmark, CC BY 4.0; see its README)."""
    from importlib import resources

    return Path(str(resources.files("assets.realdepth_sample")))


class TumError(ValueError):
    """A TUM folder that cannot be read; names the file and what is wrong."""


@dataclass
class TumFrame:
    """One depth frame."""

    stamp_s: float
    """Timestamp (s); the file's index when the folder has none."""
    path: Path
    """The PNG."""
    depth: np.ndarray
    """Metres, float32, 0 invalid."""
    intrinsics: Intrinsics
    """Pinhole intrinsics."""
    pose: np.ndarray | None = None
    """4x4 camera pose from groundtruth.txt (nearest stamp), if any."""


def _read_depth(path: Path, scale: float) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise TumError(f"{path}: not a readable image")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise TumError(f"{path}: depth must be a single-channel 16-bit PNG, got {img.dtype} with shape {img.shape}")
    return img.astype(np.float32) / np.float32(scale)


def _intrinsics_from_meta(folder: Path, name: str, size: tuple[int, int]) -> Intrinsics | None:
    meta = folder / "meta.json"
    if not meta.exists():
        return None
    try:
        files = json.loads(meta.read_text()).get("files", {})
    except json.JSONDecodeError as e:
        raise TumError(f"{meta}: not valid JSON ({e})") from None
    for pattern, entry in files.items():
        regex = re.escape(pattern).replace(r"\{1,2\}", r"[12]").replace(r"\{", "(").replace(r"\}", ")")
        regex = re.sub(r"\(([^)]*)\)", lambda m: "(" + m.group(1).replace(",", "|") + ")", regex)
        if re.fullmatch(regex, name) and "intrinsics" in entry:
            k = entry["intrinsics"]
            return Intrinsics(size[0], size[1], float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]))
    return None


def _groundtruth(folder: Path) -> tuple[list[float], list[np.ndarray]]:
    path = folder / "groundtruth.txt"
    if not path.exists():
        return [], []
    from real.frames import quaternion_matrix

    stamps, poses = [], []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 8:
            raise TumError(f"{path}:{n}: expected 'timestamp tx ty tz qx qy qz qw', got {line!r}")
        values = [float(x) for x in parts]
        stamps.append(values[0])
        poses.append(quaternion_matrix(np.array(values[1:4]), np.array(values[4:8])))
    return stamps, poses


def read_tum(folder: Path | str, intrinsics: Intrinsics | None = None, scale: float = TUM_DEPTH_SCALE,
             max_pose_gap_s: float = 0.05) -> list[TumFrame]:
    """Every depth frame of a TUM-style folder, in time order."""
    folder = Path(folder)
    if not folder.is_dir():
        raise TumError(f"{folder}: not a folder")
    listing = folder / "depth.txt"
    if listing.exists():
        entries = []
        for n, line in enumerate(listing.read_text().splitlines(), 1):
            if line.strip() and not line.startswith("#"):
                try:
                    stamp, rel = line.split()[:2]
                    entries.append((float(stamp), folder / rel))
                except ValueError:
                    raise TumError(f"{listing}:{n}: expected 'timestamp path', got {line!r}") from None
    else:
        files = sorted(folder.glob("*depth*.png"))
        entries = [(float(i), p) for i, p in enumerate(files)]
    if not entries:
        raise TumError(f"{folder}: no depth frames (neither depth.txt nor *depth*.png)")
    gt_stamps, gt_poses = _groundtruth(folder)
    frames = []
    for stamp, path in sorted(entries):
        depth = _read_depth(path, scale)
        size = (depth.shape[1], depth.shape[0])
        k = intrinsics or _intrinsics_from_meta(folder, path.name, size)
        if k is not None and (k.width, k.height) != size:
            k = k.scaled(*size)
        if k is None:
            raise TumError(f"{path}: no intrinsics: pass --intrinsics fx,fy,cx,cy or put them in "
                           f"{folder / 'meta.json'}")
        pose = None
        if gt_stamps:
            i = bisect.bisect_left(gt_stamps, stamp)
            near = [j for j in (i - 1, i) if 0 <= j < len(gt_stamps)]
            j = min(near, key=lambda j: abs(gt_stamps[j] - stamp))
            pose = gt_poses[j] if abs(gt_stamps[j] - stamp) <= max_pose_gap_s else None
        frames.append(TumFrame(stamp, path, depth, k, pose))
    return frames
