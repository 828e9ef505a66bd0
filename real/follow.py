"""Twin follows real: the twin renders its depth at the real camera's pose for every real depth frame.

The camera pose at a depth stamp is world <- odom (the initial-pose alignment) <- base (odometry, or
tf odom -> base, interpolated at the stamp) <- optical (the tf chain from base to the optical frame when
the stream has it, e.g. robot_state_publisher's base -> pan -> tilt -> camera -> optical with the pan and
tilt it carries on /tf and the fixed links on /tf_static; the URDF's at rest otherwise). The twin renders
with the real CameraInfo's intrinsics. Frames whose stamp odometry does not bracket within `max_odom_gap_s`
are dropped and counted, and a constant clock offset between camera and base can be corrected.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from real.config import BridgeConfig, Topic
from real.frames import TransformTree, planar_matrix, quaternion_yaw
from real.messages import (
    CameraInfo,
    Decoder,
    DepthImage,
    MessageError,
    Odometry,
    TFMessage,
    format_stamp,
)
from real.relay import bridge_streams
from real.transport import Sample
from scenes.contract import Intrinsics
from scenes.spec import Pose2D, SceneSpec
from twin.pose_render import PoseRenderer

log = logging.getLogger(__name__)

PENDING_LIMIT_NS = 2_000_000_000
"""A frame waits for odometry after its stamp at most this long (in stream time) before it is dropped."""


@dataclass(frozen=True)
class FollowConfig:
    """How the twin follows a real stream."""

    initial_pose: Pose2D | None = None
    """Scene pose of the odom frame's origin (where odometry started); None = the scene's robot_start."""
    align_icp: bool = False
    """Refine the initial pose by ICP of the first real frames against the twin (for odometry that did not
    start where the scene says)."""
    align_frames: int = 10
    """How many frames from the start the alignment uses (every fifth of the first 5 x this)."""
    clock_offset_s: float = 0.0
    """Camera clock minus base clock: added to depth stamps before the pose lookup."""
    max_odom_gap_s: float = 0.2
    """A depth frame needs odometry within this on both sides of its stamp, else it is dropped."""
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    """Topic and frame names."""


@dataclass
class Pair:
    """One time-aligned (real, twin) depth pair."""

    stamp_ns: int
    """The real frame's stamp."""
    real: np.ndarray
    """Real depth (m, 0 invalid)."""
    twin: np.ndarray
    """Twin depth at the same pose and intrinsics (m, 0 invalid)."""
    camera_pose: np.ndarray
    """4x4 world pose of the optical frame used."""
    intrinsics: Intrinsics
    """From the real CameraInfo."""
    twin_person: np.ndarray | None = None
    """The twin's person pixels (bool), when its scene has persons."""


@dataclass
class FollowStats:
    """What happened to the stream's frames."""

    depth_frames: int = 0
    """Real depth frames seen."""
    pairs: int = 0
    """Pairs emitted."""
    dropped_no_odometry: int = 0
    """Frames without odometry around their stamp."""
    dropped_no_camera_info: int = 0
    """Frames that came before any camera_info."""
    malformed: dict[str, int] = field(default_factory=dict)
    """Messages that did not decode, by topic (logged with topic and stamp)."""

    @property
    def bad_messages(self) -> int:
        return sum(self.malformed.values())


class PoseTrack:
    """Planar base poses over time; linear in position and heading between samples."""

    def __init__(self) -> None:
        self.stamps: list[int] = []
        self.poses: list[tuple[float, float, float]] = []

    def add(self, stamp_ns: int, x: float, y: float, yaw: float) -> None:
        if self.stamps and stamp_ns <= self.stamps[-1]:
            if stamp_ns == self.stamps[-1]:
                return
            i = bisect.bisect_left(self.stamps, stamp_ns)  # out of order: keep the track sorted
            self.stamps.insert(i, stamp_ns)
            self.poses.insert(i, (x, y, yaw))
            return
        self.stamps.append(stamp_ns)
        self.poses.append((x, y, yaw))

    @property
    def last_ns(self) -> int:
        return self.stamps[-1] if self.stamps else -1

    def at(self, stamp_ns: int, max_gap_ns: int) -> tuple[float, float, float] | None:
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i < len(self.stamps) and self.stamps[i] == stamp_ns:
            return self.poses[i]
        if i == 0 or i == len(self.stamps):
            return None
        t0, t1 = self.stamps[i - 1], self.stamps[i]
        if stamp_ns - t0 > max_gap_ns or t1 - stamp_ns > max_gap_ns:
            return None
        a = (stamp_ns - t0) / (t1 - t0)
        (x0, y0, h0), (x1, y1, h1) = self.poses[i - 1], self.poses[i]
        dh = (h1 - h0 + math.pi) % (2 * math.pi) - math.pi
        return x0 + a * (x1 - x0), y0 + a * (y1 - y0), h0 + a * dh


def followed_streams(config: BridgeConfig) -> list[tuple[Topic, str]]:
    """(topic, ROS type) of what a Follower reads: every stream of the bridge but the commands."""
    return [s for s in bridge_streams(config) if s[0] != config.cmd_vel]


class Follower:
    """Consumes a real stream's samples (any transport) and yields (real, twin) pairs."""

    def __init__(self, scene: SceneSpec, config: FollowConfig | None = None):
        self.config = c = config or FollowConfig()
        self.scene = scene
        self.renderer = PoseRenderer(scene)
        origin = c.initial_pose or scene.robot_start
        self.world_from_odom = planar_matrix(origin.x, origin.y, origin.yaw)
        self.optical_in_base = self.renderer.world.robot.optical_in_base()  # the URDF at rest, until tf says
        self._tf = TransformTree()
        self.track = PoseTrack()
        self.camera_info: CameraInfo | None = None
        self.pending: list[DepthImage] = []
        self.stats = FollowStats()
        self.decoder = Decoder(self.stats.malformed)
        self._aligned = not c.align_icp
        self._warmup: list[tuple[DepthImage, tuple[float, float, float]]] = []  # frames held for the alignment
        self._max_gap_ns = round(c.max_odom_gap_s * 1e9)
        self._offset_ns = round(c.clock_offset_s * 1e9)

    def feed(self, sample: Sample) -> Iterator[Pair]:
        """Takes one sample; yields the pairs it completes."""
        b = self.config.bridge
        msg = self.decoder.decode(sample)
        if msg is None:
            return
        if isinstance(msg, Odometry):
            self.track.add(msg.stamp_ns, float(msg.position[0]), float(msg.position[1]), msg.yaw)
        elif isinstance(msg, TFMessage):
            for t in msg.transforms:
                if t.parent == b.frames.odom and t.child == b.frames.base:
                    self.track.add(t.stamp_ns, float(t.translation[0]), float(t.translation[1]),
                                   quaternion_yaw(t.rotation))
                else:  # the camera chain (base -> pan -> tilt -> camera -> optical), latest values
                    self._tf.add(t.parent, t.child, t.translation, t.rotation)
                    chained = self._tf.chain(b.frames.base, b.frames.depth_optical)
                    if chained is not None:
                        self.optical_in_base = chained
        elif isinstance(msg, CameraInfo):
            self.camera_info = msg
        elif isinstance(msg, DepthImage):
            self.stats.depth_frames += 1
            self.pending.append(msg)
        yield from self._ready()

    def _ready(self, final: bool = False) -> Iterator[Pair]:
        keep = []
        newest = max((img.stamp_ns for img in self.pending), default=0)
        for img in self.pending:
            stamp = img.stamp_ns + self._offset_ns
            waiting = (stamp > self.track.last_ns or self.camera_info is None) and \
                newest - img.stamp_ns < PENDING_LIMIT_NS
            if waiting and not final:
                keep.append(img)  # odometry after this stamp, or the first camera_info, may still come
                continue
            if self.camera_info is None:
                self.stats.dropped_no_camera_info += 1
                log.warning("depth at %s: no camera_info in the stream: frame dropped", format_stamp(img.stamp_ns))
                continue
            pose = self.track.at(stamp, self._max_gap_ns)
            if pose is None:
                self.stats.dropped_no_odometry += 1
                log.warning("depth at %s: no odometry within %.2f s of it: frame dropped", format_stamp(img.stamp_ns),
                            self.config.max_odom_gap_s)
                continue
            if self._aligned:
                yield self._pair(img, pose)
            else:
                self._warmup.append((img, pose))
        self.pending = keep
        if not self._aligned and (final or len(self._warmup) >= 5 * self.config.align_frames):
            from real.alignment import align_odom_origin

            chosen = self._warmup[::5]
            self.world_from_odom = align_odom_origin(
                self, [(img.metres(), pose, self.camera_info.intrinsics()) for img, pose in chosen])
            self._aligned = True
            for img, pose in self._warmup:
                yield self._pair(img, pose)
            self._warmup = []

    def camera_pose(self, base_pose: tuple[float, float, float]) -> np.ndarray:
        return self.world_from_odom_pose(self.world_from_odom, base_pose)

    def world_from_odom_pose(self, world_from_odom: np.ndarray, base_pose: tuple[float, float, float]) -> np.ndarray:
        """The optical frame's world pose for a base pose in odom, under a given odom placement."""
        return world_from_odom @ planar_matrix(*base_pose) @ self.optical_in_base

    def _pair(self, img: DepthImage, base_pose: tuple[float, float, float]) -> Pair:
        intrinsics = self.camera_info.intrinsics()
        real = img.metres()
        if real.shape != (intrinsics.height, intrinsics.width):
            raise MessageError(self.config.bridge.depth.name, img.stamp_ns,
                               f"{real.shape[1]}x{real.shape[0]} depth but camera_info says "
                               f"{intrinsics.width}x{intrinsics.height}")
        return self.pair_at(img.stamp_ns, real, intrinsics, self.camera_pose(base_pose))

    def pair_at(self, stamp_ns: int, real: np.ndarray, intrinsics: Intrinsics, camera_pose: np.ndarray) -> Pair:
        """The pair of a real frame whose optical-frame world pose is known (posed frames: TUM groundtruth,
        a pose per frame), rendered with its intrinsics."""
        self.stats.pairs += 1
        twin = self.renderer.render(camera_pose, intrinsics)
        person = self.renderer.person_mask(intrinsics) if self.renderer.has_persons else None
        return Pair(stamp_ns, real, twin, camera_pose, intrinsics, person)

    def follow_posed(self, frames: Iterable[tuple[int, np.ndarray, Intrinsics, np.ndarray | None]],
                     scene_from_frames: np.ndarray | None = None) -> Iterator[Pair]:
        """Pairs of posed frames (stamp ns, metres, intrinsics, optical-frame pose or None), without odometry.
        The poses are mapped into the scene by `scene_from_frames` (the transform `twin scenes from-scan` wrote
        for a scene fused from these frames); None: they are in the scene's frame already. A frame without a
        pose is dropped and counted with those without odometry."""
        transform = np.eye(4) if scene_from_frames is None else np.asarray(scene_from_frames, float)
        for stamp_ns, real, intrinsics, pose in frames:
            self.stats.depth_frames += 1
            if pose is None:
                self.stats.dropped_no_odometry += 1
                continue
            yield self.pair_at(stamp_ns, real, intrinsics, transform @ pose)

    def finish(self) -> Iterator[Pair]:
        """Yields what is still pending at the end of the stream."""
        yield from self._ready(final=True)

    def follow(self, samples: Iterable[Sample]) -> Iterator[Pair]:
        for s in samples:
            yield from self.feed(s)
        yield from self.finish()

    def close(self) -> None:
        self.renderer.close()
