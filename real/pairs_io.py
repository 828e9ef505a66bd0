"""Storing (real, twin) depth pairs: a bag, or a folder of .npz files, and reading either back.

Bag topics: /real/depth and /twin/depth (32FC1 metres, NaN invalid), /real/camera_info, the camera
pose on /twin/camera_pose (a TFMessage map -> optical frame) and, when the twin has persons, their
pixels on /twin/person_mask. Folder: NNNNNN.npz per pair (real, twin,
camera_pose, K, size, stamp) written atomically, and pairs.csv listing them.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path
from typing import Literal

import numpy as np

from real.bag import BagReader, BagWriter
from real.config import SENSOR_DATA, Topic
from real.follow import Pair
from real.frames import quaternion_matrix, rotation_quaternion
from real.messages import CameraInfo, DepthImage, TFMessage, Transform
from scenes.atomic import atomic_path
from scenes.contract import Intrinsics

PairFormat = Literal["bag", "folder"]
REAL_DEPTH = Topic("/real/depth", SENSOR_DATA)
TWIN_DEPTH = Topic("/twin/depth", SENSOR_DATA)
REAL_INFO = Topic("/real/camera_info", SENSOR_DATA)
CAMERA_POSE = Topic("/twin/camera_pose")
PERSON_MASK = Topic("/twin/person_mask", SENSOR_DATA)
"""The twin's person pixels as a 16UC1 image of 0 / 1 (only when the twin's scene has persons)."""
MAP_FRAME = "map"
OPTICAL = "camera_depth_optical_frame"


class PairWriter:
    """Writes pairs as they come; close() (or the with-block) finishes the bag or the index."""

    def __init__(self, out: Path | str, fmt: PairFormat = "bag"):
        self.out, self.fmt, self.count = Path(out), fmt, 0
        if fmt == "bag":
            self._bag = BagWriter(self.out)
            for topic, kind in ((REAL_DEPTH, DepthImage), (TWIN_DEPTH, DepthImage), (REAL_INFO, CameraInfo),
                                (CAMERA_POSE, TFMessage)):
                self._bag.add_topic(topic, kind.ROS_TYPE)
        elif fmt == "folder":
            self.out.mkdir(parents=True, exist_ok=True)
            self._index = open(self.out / "pairs.csv", "w", newline="")  # noqa: SIM115 (closed in close())
            self._csv = csv.writer(self._index)
            self._csv.writerow(["index", "stamp_ns", "file"])
        else:
            raise ValueError(f"pair format must be bag or folder, got {fmt!r}")

    def write(self, pair: Pair) -> None:
        t = pair.stamp_ns
        if self.fmt == "bag":
            self._bag.write(REAL_DEPTH.name, DepthImage.from_metres(pair.real, t, OPTICAL, "32FC1"), t)
            self._bag.write(TWIN_DEPTH.name, DepthImage.from_metres(pair.twin, t, OPTICAL, "32FC1"), t)
            self._bag.write(REAL_INFO.name, CameraInfo.from_intrinsics(pair.intrinsics, t, OPTICAL), t)
            m = pair.camera_pose
            pose = Transform(t, MAP_FRAME, OPTICAL, m[:3, 3], rotation_quaternion(m[:3, :3]))
            self._bag.write(CAMERA_POSE.name, TFMessage([pose]), t)
            if pair.twin_person is not None:
                self._bag.write(PERSON_MASK.name, DepthImage(t, OPTICAL, pair.twin_person.astype(np.uint16)), t)
        else:
            name = f"{self.count:06d}.npz"
            k = pair.intrinsics
            extra = {} if pair.twin_person is None else {"twin_person": pair.twin_person}
            with atomic_path(self.out / name) as tmp:
                np.savez_compressed(tmp, real=pair.real, twin=pair.twin, camera_pose=pair.camera_pose,
                                    k=np.array([k.fx, k.fy, k.cx, k.cy]), size=np.array([k.width, k.height]),
                                    stamp_ns=np.array(t, np.int64), **extra)
            self._csv.writerow([self.count, t, name])
            self._index.flush()
        self.count += 1

    def close(self) -> None:
        if self.fmt == "bag":
            self._bag.close()
        else:
            self._index.close()

    def __enter__(self) -> PairWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_pairs(path: Path | str) -> Iterator[Pair]:
    """The pairs in a bag or folder written by PairWriter, in stamp order."""
    path = Path(path)
    if (path / "pairs.csv").exists():
        with open(path / "pairs.csv", newline="") as f:
            for row in csv.DictReader(f):
                z = np.load(path / row["file"])
                fx, fy, cx, cy = z["k"]
                w, h = z["size"]
                yield Pair(int(z["stamp_ns"]), z["real"], z["twin"], z["camera_pose"],
                           Intrinsics(int(w), int(h), float(fx), float(fy), float(cx), float(cy)),
                           z.get("twin_person"))
        return
    parts: dict[int, dict] = {}
    with BagReader(path) as bag:
        with_person = PERSON_MASK.name in bag.topics()
        complete = 5 if with_person else 4
        for rec, msg in bag.messages():
            slot = parts.setdefault(rec.time_ns, {})
            slot[rec.topic] = msg
            if len(slot) == complete:
                pose = slot[CAMERA_POSE.name].transforms[0]
                person = slot[PERSON_MASK.name].data > 0 if with_person else None
                yield Pair(rec.time_ns, slot[REAL_DEPTH.name].metres(), slot[TWIN_DEPTH.name].metres(),
                           quaternion_matrix(pose.translation, pose.rotation), slot[REAL_INFO.name].intrinsics(),
                           person)
                del parts[rec.time_ns]
