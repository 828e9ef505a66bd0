"""Folders of depth images: the TUM RGB-D layout and plain folders of 16-bit PNGs, with optional poses.

Two layouts are read: the benchmark's own (depth.txt listing "timestamp path", files in depth/) and a
flat folder of PNG files (those named *depth* when there are any, else every PNG; such as
../shared/realdepth-sample). What a reader could guess wrong is settled in this order, and each frame
says which source settled it (`TumFrame.assumed`):
- scale (metres per unit): DepthReading.scale (--depth-scale), else meta.json's `scale_m_per_unit`, else
  TUM's 1/5000 for the benchmark layout, else inferred from the data: of TUM's 1/5000 and millimetres,
  the one whose median depth is room-scale (0.3-8 m); when both are, it is an error naming the flag,
  never a guess (a millimetre folder read as TUM is 5x too short).
- invalid values: 0 and 65535 ("no return" in Kinect v1 sets such as 7-Scenes), plus meta.json's
  `invalid` and DepthReading.invalid.
- intrinsics: DepthReading.intrinsics (--intrinsics), else meta.json (a top-level `depth.intrinsics`
  or a `files` pattern's), else it is an error. Distortion coefficients in meta.json's intrinsics
  (OpenCV order) undistort the depth image to the pinhole the twin renders.
A median valid depth outside 0.3-8 m after all that is refused with the fix named.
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


ROOM_SCALE_M = (0.3, 8.0)
"""Median valid depth a room-scale sensor's frame has; outside it, the scale was read wrong."""
ALWAYS_INVALID = (0, 65535)
"""Raw values that are never a depth: 0, and 65535 ("no return" in Kinect v1 sets)."""


@dataclass(frozen=True)
class DepthReading:
    """What the user says about a depth folder instead of letting the reader guess."""

    scale: float | None = None
    """Metres per unit of the 16-bit images (0.001 for millimetres, 0.0002 for TUM); None: meta.json, the
    TUM layout, or inferred from the data."""
    invalid: tuple[float, ...] = ()
    """Further raw values that mean no return (0 and 65535 always do)."""
    intrinsics: tuple[float, float, float, float] | None = None
    """Pinhole (fx, fy, cx, cy) in pixels of the images as stored; None: from meta.json."""
    distortion: tuple[float, ...] | None = None
    """OpenCV distortion coefficients (k1, k2, p1, p2[, k3[, k4, k5, k6]]) of the images as stored; None:
    meta.json's, if any (the images are undistorted to the pinhole before use)."""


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
    assumed: dict | None = None
    """What the reading assumed and where it came from: scale, invalid values, intrinsics."""


DEPTH_SUFFIXES = (".png", ".npy", ".tif", ".tiff", ".exr")
"""Depth image files a folder may hold: 16-bit PNG (or TIFF) in units of a scale, float metres in .npy,
32-bit float TIFF or OpenEXR."""
EXR_DEPTH_CHANNELS = ("Z", "Y", "depth", "D", "R", "RGB", "RGBA")
"""OpenEXR channels that may hold depth, in the order they are tried."""


def _read_exr(path: Path) -> np.ndarray:
    import OpenEXR

    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            name = next((c for c in EXR_DEPTH_CHANNELS if c in channels), None)
            if name is None and len(channels) == 1:
                name = next(iter(channels))
            if name is None:
                raise TumError(f"{path}: no depth channel in this OpenEXR (channels {', '.join(channels)}; "
                               f"expected one of {', '.join(EXR_DEPTH_CHANNELS)})")
            pixels = np.asarray(channels[name].pixels)
            return pixels[..., 0] if name in ("RGB", "RGBA") else pixels  # depth written as grey: R
    except (OSError, RuntimeError) as e:
        raise TumError(f"{path}: not a readable OpenEXR ({e})") from None


def _read_raw(path: Path) -> np.ndarray:
    """The image as stored: uint16 units (PNG, TIFF) or float32 metres (.npy, float TIFF, OpenEXR)."""
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            raw = np.load(path)
        except (OSError, ValueError) as e:
            raise TumError(f"{path}: not a readable .npy ({e})") from None
    elif suffix == ".exr":
        raw = _read_exr(path)
    else:
        raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if raw is None:
            raise TumError(f"{path}: not a readable image")
    if raw.ndim == 2 and raw.dtype.kind == "f":
        return raw.astype(np.float32)
    if raw.ndim == 2 and raw.dtype == np.uint16 and suffix in (".png", ".tif", ".tiff"):
        return raw
    raise TumError(f"{path}: depth must be one channel of 16-bit units (PNG, TIFF) or float metres (.npy, TIFF, "
                   f"OpenEXR), got {raw.dtype} with shape {raw.shape}")


def _meta(folder: Path) -> dict:
    path = folder / "meta.json"
    if not path.exists():
        return {}
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise TumError(f"{path}: not valid JSON ({e})") from None
    return meta if isinstance(meta, dict) else {}


def _meta_entry(meta: dict, name: str) -> dict:
    """meta.json's settings for one file: its `files` pattern's entry over the top-level `depth` block."""
    out = dict(meta.get("depth") or {}) if isinstance(meta.get("depth"), dict) else {}
    for pattern, entry in (meta.get("files") or {}).items():
        regex = _brace_regex(pattern)
        if re.fullmatch(regex, name) and isinstance(entry, dict):
            out |= entry
    return out


def _brace_regex(pattern: str) -> str:
    """A file pattern with shell braces ({1,2} alternatives, {1..5} ranges) as a regular expression."""
    def group(m: re.Match) -> str:
        body = m.group(1)
        span = re.fullmatch(r"(\d+)\.\.(\d+)", body)
        choices = [str(i) for i in range(int(span[1]), int(span[2]) + 1)] if span else body.split(",")
        return "(" + "|".join(re.escape(c) for c in choices) + ")"

    parts = re.split(r"(\{[^}]*\})", pattern)
    return "".join(group(re.fullmatch(r"\{([^}]*)\}", p)) if p.startswith("{") and p.endswith("}")
                   else re.escape(p) for p in parts)


def _intrinsics(entry: dict, size: tuple[int, int], where: Path) -> Intrinsics | None:
    k = entry.get("intrinsics")
    if not isinstance(k, dict):
        return None
    try:
        return Intrinsics(size[0], size[1], float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]))
    except (KeyError, TypeError, ValueError) as e:
        raise TumError(f"{where}: intrinsics need fx, fy, cx, cy numbers ({e})") from None


DISTORTION_COUNTS = (4, 5, 8, 12, 14)
"""How many distortion coefficients OpenCV takes (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1-s4 [tx ty]]]])."""
DISTORTION_KEYS = ("distortion_opencv", "distortion_k1k2p1p2k3", "distortion")
"""meta.json names for OpenCV distortion coefficients (k1 k2 p1 p2 [k3 [k4 k5 k6]])."""


def _distortion(entry: dict, where: Path) -> np.ndarray | None:
    k = entry.get("intrinsics")
    if not isinstance(k, dict):
        return None
    for key in DISTORTION_KEYS:
        if key in k:
            try:
                coeffs = np.array([float(x) for x in k[key]], np.float64)
            except (TypeError, ValueError):
                raise TumError(f"{where}: intrinsics.{key}: expected a list of numbers") from None
            if coeffs.size not in DISTORTION_COUNTS:
                raise TumError(f"{where}: intrinsics.{key}: OpenCV takes 4, 5, 8, 12 or 14 coefficients, "
                               f"got {coeffs.size}")
            return coeffs
    return None


def undistort_depth(depth: np.ndarray, k: Intrinsics, coeffs: np.ndarray) -> np.ndarray:
    """The depth image as a pinhole camera with the same fx, fy, cx, cy would see it: each output pixel takes
    the nearest input pixel (holes never blend with their neighbours). Depth along the optical axis is kept,
    as a camera's z-image is."""
    matrix = np.array([[k.fx, 0, k.cx], [0, k.fy, k.cy], [0, 0, 1]], np.float64)
    map_x, map_y = cv2.initUndistortRectifyMap(matrix, coeffs, None, matrix, (k.width, k.height), cv2.CV_32FC1)
    return cv2.remap(depth, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _sentinels(entry: dict, where: Path) -> tuple[float, ...]:
    extra = entry.get("invalid")
    if extra is None:
        return ()
    try:
        return tuple(float(x) for x in (extra if isinstance(extra, list) else [extra]))
    except (TypeError, ValueError):
        raise TumError(f"{where}: invalid: expected a number or a list of numbers, got {extra!r}") from None


def _infer_scale(raw: np.ndarray, path: Path) -> tuple[float, str]:
    """TUM's 1/5000 or millimetres, whichever gives a room-scale median; an error when both or neither do."""
    valid = raw[(raw > 0) & (raw < 65535)]
    if valid.size == 0:
        raise TumError(f"{path}: no valid depth to infer the scale from; pass --depth-scale")
    median = float(np.median(valid))
    lo, hi = ROOM_SCALE_M
    fits = [(s, name) for s, name in ((1 / TUM_DEPTH_SCALE, "TUM 1/5000 m"), (0.001, "millimetres"))
            if lo <= median * s <= hi]
    if len(fits) == 1:
        return fits[0][0], f"inferred ({fits[0][1]}: the only reading with a room-scale median, " \
                           f"{median * fits[0][0]:.2f} m)"
    readings = f"TUM 1/5000 m gives a median of {median / TUM_DEPTH_SCALE:.2f} m, millimetres {median / 1000:.2f} m"
    raise TumError(f"{path}: cannot tell the depth scale ({readings}); pass --depth-scale 0.001 or 0.0002, or "
                   f"put scale_m_per_unit in {path.parent / 'meta.json'}")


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


def _listing(folder: Path) -> tuple[list[tuple[float, Path]], bool]:
    """(stamp, file) of every frame, and whether it is the TUM benchmark's own layout (depth.txt)."""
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
        return entries, True
    def natural(p: Path) -> list:  # 2 before 10
        return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]

    def depth_files(pattern: str) -> list[Path]:
        for suffix in DEPTH_SUFFIXES:  # one kind of file: a folder with depth PNGs and .npy previews reads PNGs
            files = [p for p in folder.glob(pattern + suffix) if p.suffix == suffix]
            if files:
                return sorted(files, key=natural)
        return []

    # Files named as depth, else a plain numbered folder of one kind of depth file.
    return [(float(i), p) for i, p in enumerate(depth_files("*depth*") or depth_files("*"))], False


def read_tum(folder: Path | str, reading: DepthReading | None = None, max_pose_gap_s: float = 0.05) -> list[TumFrame]:
    """Every depth frame of a folder, in time order, in metres with 0 for no return (see the module's
    docstring for how scale, invalid values and intrinsics are settled)."""
    folder, reading = Path(folder), reading or DepthReading()
    if not folder.is_dir():
        raise TumError(f"{folder}: not a folder")
    entries, tum_layout = _listing(folder)
    if not entries:
        raise TumError(f"{folder}: no depth frames (no depth.txt, and no {', '.join(DEPTH_SUFFIXES)} depth images)")
    meta = _meta(folder)
    gt_stamps, gt_poses = _groundtruth(folder)
    frames = []
    for stamp, path in sorted(entries):
        entry = _meta_entry(meta, path.name)
        raw = _read_raw(path)
        assumed: dict = {}
        if raw.dtype == np.float32:
            depth = np.nan_to_num(raw, nan=0.0, posinf=0.0, neginf=0.0)
            assumed["scale"] = (1.0, f"float metres ({path.suffix})")
        else:
            if reading.scale is not None:
                scale, source = reading.scale, "--depth-scale"
            elif "scale_m_per_unit" in entry:
                scale, source = float(entry["scale_m_per_unit"]), "meta.json"
            elif tum_layout:
                scale, source = 1 / TUM_DEPTH_SCALE, "TUM layout (depth.txt)"
            else:
                scale, source = _infer_scale(raw, path)
            sentinels = (*ALWAYS_INVALID, *_sentinels(entry, folder / "meta.json"), *reading.invalid)
            invalid = np.isin(raw, np.array(sentinels))
            depth = np.where(invalid, 0.0, raw.astype(np.float32) * np.float32(scale)).astype(np.float32)
            assumed["scale"] = (scale, source)
            assumed["invalid"] = (sorted(set(sentinels)), int(invalid.sum()))
        _check_room_scale(depth, path)
        size = (depth.shape[1], depth.shape[0])
        if reading.intrinsics is not None:
            k, k_source = Intrinsics(size[0], size[1], *map(float, reading.intrinsics)), "--intrinsics"
        else:
            k, k_source = _intrinsics(entry, size, folder / "meta.json"), "meta.json"
        if k is not None and (k.width, k.height) != size:
            k = k.scaled(*size)
        if k is None:
            raise TumError(f"{path}: no intrinsics: pass --intrinsics fx,fy,cx,cy or put them in "
                           f"{folder / 'meta.json'}")
        assumed["intrinsics"] = ((k.fx, k.fy, k.cx, k.cy), k_source)
        if reading.distortion is not None:
            coeffs, d_source = np.array(reading.distortion, np.float64), "--distortion"
        elif reading.intrinsics is None:
            coeffs, d_source = _distortion(entry, folder / "meta.json"), "meta.json"
        else:
            coeffs = None
        if coeffs is not None and np.any(coeffs != 0):
            depth = undistort_depth(depth, k, coeffs)
            assumed["distortion"] = f"undistorted with {coeffs.size} OpenCV coefficients ({d_source})"
        pose, pose_source = None, None
        if gt_stamps:
            i = bisect.bisect_left(gt_stamps, stamp)
            near = [j for j in (i - 1, i) if 0 <= j < len(gt_stamps)]
            j = min(near, key=lambda j: abs(gt_stamps[j] - stamp))
            if abs(gt_stamps[j] - stamp) <= max_pose_gap_s:
                pose, pose_source = gt_poses[j], "groundtruth.txt (nearest stamp)"
        elif (matrix := _matrix_pose_file(path)) is not None:
            pose, pose_source = _read_matrix_pose(matrix), f"{matrix.name} (4x4 camera-to-world)"
        if pose_source:
            assumed["pose"] = pose_source
        frames.append(TumFrame(stamp, path, depth, k, pose, assumed))
    _attach_pose_lists(folder, meta, frames)
    return frames


def _matrix_pose_file(depth_file: Path) -> Path | None:
    """7-Scenes style: frame-000000.depth.png beside frame-000000.pose.txt."""
    stem = depth_file.name.split(".")[0]
    candidate = depth_file.with_name(f"{stem}.pose.txt")
    return candidate if candidate.exists() else None


def _read_matrix_pose(path: Path) -> np.ndarray:
    try:
        m = np.loadtxt(path, dtype=float)
    except ValueError as e:
        raise TumError(f"{path}: expected a 4x4 matrix of numbers ({e})") from None
    if m.shape != (4, 4) or not np.allclose(m[3], (0, 0, 0, 1), atol=1e-6):
        raise TumError(f"{path}: expected a 4x4 camera-to-world matrix with last row 0 0 0 1, got shape {m.shape}")
    return m


def _attach_pose_lists(folder: Path, meta: dict, frames: list[TumFrame]) -> None:
    """Poses from a list file named by meta.json's `poses` for a `files` pattern: one line 'tx ty tz qx qy qz
    qw' (camera-to-world) per matching frame, in file order (the slambook / NYU-family layout)."""
    from real.frames import quaternion_matrix

    for pattern, entry in (meta.get("files") or {}).items():
        if not isinstance(entry, dict) or not isinstance(entry.get("poses"), str):
            continue
        listing = folder / entry["poses"].split(":")[0].split()[0]
        if not listing.is_file():
            continue
        regex = _brace_regex(pattern)
        matching = [f for f in frames if re.fullmatch(regex, f.path.name) and f.pose is None]
        lines = [ln.split() for ln in listing.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        if len(lines) != len(matching) or any(len(ln) != 7 for ln in lines):
            raise TumError(f"{listing}: expected one 'tx ty tz qx qy qz qw' line per frame matching {pattern!r} "
                           f"({len(matching)}), got {len(lines)} lines")
        for f, line in zip(matching, lines, strict=True):
            v = np.array([float(x) for x in line])
            f.pose = quaternion_matrix(v[:3], v[3:])
            f.assumed = {**(f.assumed or {}), "pose": f"{listing.name} (line per frame, camera-to-world)"}


def _check_room_scale(depth: np.ndarray, path: Path) -> None:
    valid = depth[depth > 0]
    if valid.size == 0:
        return
    median, (lo, hi) = float(np.median(valid)), ROOM_SCALE_M
    if not lo <= median <= hi:
        raise TumError(f"{path}: median depth {median:.3g} m is not room-scale ({lo}-{hi} m): the depth scale is "
                       f"likely wrong; pass --depth-scale (metres per unit: 0.001 for millimetres, 0.0002 for TUM)")


def describe_reading(frame: TumFrame) -> str:
    """One line: what was assumed reading the frame, and from where."""
    a = frame.assumed or {}
    parts = []
    if "scale" in a:
        parts.append(f"scale {a['scale'][0]:g} m/unit ({a['scale'][1]})")
    if "invalid" in a:
        parts.append(f"invalid values {', '.join(f'{v:g}' for v in a['invalid'][0])} ({a['invalid'][1]} pixels)")
    if "intrinsics" in a:
        parts.append("intrinsics fx,fy,cx,cy " + ",".join(f"{v:.1f}" for v in a["intrinsics"][0]) +
                     f" ({a['intrinsics'][1]})")
    if "distortion" in a:
        parts.append(a["distortion"])
    parts.append(f"pose from {a['pose']}" if "pose" in a else "no pose")
    return "; ".join(parts)
