"""The one reader layer for depth recordings: `twin gap`, `calibrate`, `scenes from-scan`, `follow` and
`eval --recording` all read what a user brings through here.

A recording is one of:
- `twin follow` pairs (a folder with pairs.csv, or a bag with /twin/depth): real and twin frames at one pose;
- a real bag (rosbag2 folder, ROS 1 .bag including RealSense's): depth, camera_info, odometry;
- a folder of depth images (TUM, plain numbered PNG / .npy, 7-Scenes, meta.json layouts), read by real.tum
  with a DepthReading (scale, sentinels, intrinsics, distortion), with a pose per frame where it has them.

Each Recording carries a note saying what the reading assumed and where each assumption came from.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from scenes.contract import Intrinsics

RecordingKind = Literal["pairs", "bag", "tum"]


class RecordingError(ValueError):
    """A recording that cannot be read or used as asked; names it and what is wrong."""


@dataclass
class Recording:
    """Every depth frame of a recording, in order, in metres (0 = invalid)."""

    path: Path
    """Where it was read from."""
    kind: RecordingKind
    """'pairs', 'bag' (a real bag) or 'tum' (a folder of depth images)."""
    stamps_s: list[float]
    """Each frame's time (s)."""
    real: list[np.ndarray]
    """The real depth frames."""
    twin: list[np.ndarray] | None
    """The twin's frames at the same poses (pairs only)."""
    poses: list[np.ndarray | None]
    """Each frame's camera-to-world pose (4x4, optical frame) where the recording has one."""
    frame_intrinsics: list[Intrinsics | None]
    """Each frame's camera (a folder may mix cameras; None in a bag before its camera_info)."""
    note: str
    """What the reading assumed, and from where."""
    pairs: list | None = None
    """The real.follow.Pair objects (pairs only)."""

    @property
    def intrinsics(self) -> Intrinsics | None:
        """The first frame's camera that is known: the one unpaired statistics are computed with."""
        return next((k for k in self.frame_intrinsics if k is not None), None)

    @property
    def paired(self) -> bool:
        """True for `twin follow` output."""
        return self.kind == "pairs"

    def require_frames(self) -> Recording:
        """This recording, or a RecordingError when it holds no depth frame."""
        if not self.real:
            raise RecordingError(f"{self.path}: an empty recording (no {'pairs' if self.paired else 'depth frames'})")
        return self

    def require_intrinsics(self) -> Intrinsics:
        """The intrinsics, or a RecordingError naming the missing camera_info."""
        if self.intrinsics is None:
            from real.config import BridgeConfig

            raise RecordingError(f"{self.path}: no {BridgeConfig().camera_info.name} in the bag: the intrinsics "
                                 "are missing")
        return self.intrinsics


def recording_kind(path: Path | str) -> RecordingKind:
    """'pairs' (a `twin follow` output, folder or bag), 'bag' (a real recording) or 'tum' (a depth folder)."""
    from real.bag import BagReader
    from real.bag_salvage import data_files
    from real.pairs_io import TWIN_DEPTH
    from real.ros1_bag import is_ros1_bag

    path = Path(path)
    if not path.exists():
        raise RecordingError(f"{path}: no such recording")
    if (path / "pairs.csv").exists():
        return "pairs"
    if (path / "metadata.yaml").exists() or data_files(path) or (path.is_file() and is_ros1_bag(path)):
        with BagReader(path) as bag:
            return "pairs" if TWIN_DEPTH.name in bag.topics() else "bag"
    return "tum"


def read_recording(path: Path | str, reading=None, depth_topic: str | None = None) -> Recording:
    """Reads every frame of a recording; `reading` (a real.tum.DepthReading) is how a depth folder is read,
    `depth_topic` where a bag's depth is (default the bridge's). Each file is read once."""
    path = Path(path)
    kind = recording_kind(path)
    if kind == "pairs":
        from real.pairs_io import read_pairs

        pairs = list(read_pairs(path))
        return Recording(path, kind, [p.stamp_ns / 1e9 for p in pairs], [p.real for p in pairs],
                         [p.twin for p in pairs], [p.camera_pose for p in pairs], [p.intrinsics for p in pairs],
                         "twin follow pairs (metres as written)", pairs)
    if kind == "tum":
        from real.tum import describe_reading, read_tum

        frames = read_tum(path, reading)
        return Recording(path, kind, [f.stamp_s for f in frames], [f.depth for f in frames], None,
                         [f.pose for f in frames], [f.intrinsics for f in frames], describe_reading(frames[0]))
    return _read_bag(path, depth_topic)


def _read_bag(path: Path, depth_topic: str | None) -> Recording:
    from real.bag import BagReader
    from real.config import BridgeConfig
    from real.messages import CameraInfo, DepthImage

    topic, info = depth_topic or BridgeConfig().depth.name, BridgeConfig().camera_info.name
    stamps, frames, intrinsics = [], [], None
    with BagReader(path) as bag:
        if topic not in bag.topics():
            raise RecordingError(f"{path}: neither (real, twin) pairs nor depth on {topic} (topics: "
                                 f"{', '.join(sorted(bag.topics()))}); name the depth topic with --depth-topic")
        for _, msg in bag.messages([topic, info]):
            if isinstance(msg, CameraInfo):
                intrinsics = intrinsics or msg.intrinsics()
            elif isinstance(msg, DepthImage):
                stamps.append(msg.stamp_ns / 1e9)
                frames.append(msg.metres())
    note = "ROS bag depth (16UC1 mm or 32FC1 m by its encoding); intrinsics " + (
        "from camera_info" if intrinsics else "none (no camera_info)")
    return Recording(path, "bag", stamps, frames, None, [None] * len(frames), [intrinsics] * len(frames), note)
