"""The tracked robot in a SAPIEN scene: URDF loading, base pose and velocity, pan/tilt, wheel spin, contacts."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from scenes.spec import Pose2D
from twin.track_drive import TrackDriveConfig, body_twist, track_speeds

OPTICAL_FRAME = "camera_depth_optical_frame"


def default_urdf() -> Path:
    return Path(str(resources.files("assets.urdf"))) / "tracked_robot.urdf"


@dataclass(frozen=True)
class RobotGeometry:
    """Facts read from the URDF, so that one file defines the robot."""

    gauge: float
    """Distance between the track centre lines (m)."""
    length: float
    """Footprint length along x (m)."""
    width: float
    """Footprint width along y, tracks included (m)."""
    sprocket_radius: float
    """Drive sprocket pitch radius (m): belt speed / radius = sprocket rate."""
    road_wheel_radius: float
    """Road wheel radius (m)."""
    pan_limits: tuple[float, float]
    """Pan joint limits (rad)."""
    tilt_limits: tuple[float, float]
    """Tilt joint limits (rad); positive tilts the camera down."""


@lru_cache(maxsize=4)
def read_geometry(urdf: str) -> RobotGeometry:
    root = ET.parse(urdf).getroot()
    joints = {j.get("name"): j for j in root.iter("joint")}
    links = {link.get("name"): link for link in root.iter("link")}

    def origin(joint: str) -> list[float]:
        return [float(v) for v in joints[joint].find("origin").get("xyz").split()]

    def limits(joint: str) -> tuple[float, float]:
        lim = joints[joint].find("limit")
        return float(lim.get("lower")), float(lim.get("upper"))

    box = [float(v) for v in links["left_track"].find("collision/geometry/box").get("size").split()]
    gauge = origin("left_track_joint")[1] - origin("right_track_joint")[1]
    sprocket_r = origin("left_sprocket_joint")[2]
    road_r = float(links["left_road_wheel_1"].find("visual/geometry/cylinder").get("radius"))
    return RobotGeometry(gauge=gauge, length=box[0], width=gauge + box[1], sprocket_radius=sprocket_r,
                         road_wheel_radius=road_r, pan_limits=limits("pan_joint"), tilt_limits=limits("tilt_joint"))


@lru_cache(maxsize=4)
def read_collision_boxes(urdf: str) -> tuple[tuple[float, ...], ...]:
    """Each collision geometry's axis-aligned bounds in base_link with the head at rest: (x, y, z lowest, then
    highest; m). What a planner needs to tell which parts of the robot an overhang at some height can hit."""
    import yourdfpy

    robot = yourdfpy.URDF.load(urdf, build_scene_graph=False, build_collision_scene_graph=True, load_meshes=False,
                               load_collision_meshes=True)
    scene = robot.collision_scene
    if scene is None or not scene.geometry:
        raise ValueError(f"{urdf}: the robot has no collision geometry")
    boxes = []
    for name, geometry in scene.geometry.items():
        transform, _ = scene.graph.get(scene.graph.geometry_nodes[name][0])
        placed = geometry.copy()
        placed.apply_transform(transform)
        boxes.append(tuple(float(v) for v in np.asarray(placed.bounds).reshape(-1)))
    return tuple(boxes)


def urdf_optical_in_base(urdf: Path | None = None, pan: float = 0.0, tilt: float = 0.0) -> np.ndarray:
    """4x4 pose of the depth optical frame in base_link with the head at (pan, tilt), read from the URDF alone
    (no SAPIEN scene): for a live node that needs the camera mount but renders nothing."""
    import yourdfpy

    robot = yourdfpy.URDF.load(str(urdf or default_urdf()), build_scene_graph=True, load_meshes=False)
    robot.update_cfg({"pan_joint": pan, "tilt_joint": tilt})
    return np.asarray(robot.get_transform(OPTICAL_FRAME, "base_link"), float)


@dataclass(frozen=True)
class FrameLink:
    """One URDF joint on the camera's chain, as robot_state_publisher sends it on tf."""

    parent: str
    """Parent link name."""
    child: str
    """Child link name."""
    moving: bool
    """A joint that moves (/tf) rather than a fixed one (/tf_static)."""
    transform: np.ndarray
    """4x4 pose of the child in the parent at the head's current pan and tilt."""


def planar_quat(yaw: float) -> list[float]:
    """SAPIEN quaternion (w, x, y, z) for a rotation about z."""
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


class TrackedRobot:
    """The URDF as a floating SAPIEN articulation driven by setting the base twist every physics substep.

    Gravity is off and the floor is visual only: the tracks' ground contact is modelled by the track
    drive's kinematics, and PhysX is used for what it does well, contacts with everything else.
    """

    def __init__(self, scene, drive: TrackDriveConfig | None = None, urdf: Path | None = None):
        import sapien

        self._sapien = sapien
        self.urdf = urdf or default_urdf()
        self.geometry = read_geometry(str(self.urdf))
        drive = drive or TrackDriveConfig()
        self.drive = drive if drive.gauge is not None else replace(drive, gauge=self.geometry.gauge)
        self.ground = self.drive  # how the tracks really grip; differs from `drive` under unmodelled slip
        loader = scene.create_urdf_loader()
        loader.fix_root_link = False
        self.articulation = loader.load(str(self.urdf))
        self.links = {link.name: link for link in self.articulation.links}
        for link in self.articulation.links:
            link.disable_gravity = True
        names = [j.name for j in self.articulation.active_joints]
        self._pan, self._tilt = names.index("pan_joint"), names.index("tilt_joint")
        self._left_wheels = [i for i, n in enumerate(names) if n.startswith("left_")]
        self._right_wheels = [i for i, n in enumerate(names) if n.startswith("right_")]
        self._wheel_radius = np.array([self._radius(names[i]) for i in range(len(names))])
        self._qpos = np.zeros(len(names), dtype=np.float32)
        self.link_entities = {link.entity for link in self.articulation.links}
        self._camera_joints: list | None = None  # base_link -> optical frame, found on first use
        self.entity_ids = {e.per_scene_id for e in self.link_entities}
        self.twist = (0.0, 0.0)  # the body (v, w) the tracks currently produce
        self.belt = (0.0, 0.0)

    def _radius(self, joint: str) -> float:
        big = "sprocket" in joint or "idler" in joint
        return self.geometry.sprocket_radius if big else self.geometry.road_wheel_radius

    # --- pose -----------------------------------------------------------------------------------
    def set_pose(self, pose: Pose2D) -> None:
        """Places the base and zeroes every joint, so an episode never inherits the last one's state."""
        self._qpos[:] = 0.0
        self.articulation.set_qpos(self._qpos)
        self.articulation.set_qvel(self._qpos)
        self.articulation.set_root_pose(self._sapien.Pose([pose.x, pose.y, 0.0], planar_quat(pose.yaw)))
        self.articulation.set_root_linear_velocity([0.0, 0.0, 0.0])
        self.articulation.set_root_angular_velocity([0.0, 0.0, 0.0])
        self.twist = (0.0, 0.0)

    def pose(self) -> Pose2D:
        p = self.articulation.get_root_pose()
        w, x, y, z = p.q
        return Pose2D(float(p.p[0]), float(p.p[1]), math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))

    def keep_planar(self) -> None:
        """Contacts can nudge the free base out of the floor plane; put it back (z = 0, level)."""
        pose = self.pose()
        self.articulation.set_root_pose(self._sapien.Pose([pose.x, pose.y, 0.0], planar_quat(pose.yaw)))

    # --- head -----------------------------------------------------------------------------------
    def set_head(self, pan: float, tilt: float) -> tuple[float, float]:
        """Sets pan/tilt, clamped to the URDF limits; returns what was applied."""
        pan = float(np.clip(pan, *self.geometry.pan_limits))
        tilt = float(np.clip(tilt, *self.geometry.tilt_limits))
        self._qpos[self._pan], self._qpos[self._tilt] = pan, tilt
        self.articulation.set_qpos(self._qpos)
        return pan, tilt

    @property
    def head(self) -> tuple[float, float]:
        return float(self._qpos[self._pan]), float(self._qpos[self._tilt])

    def optical_in_base(self) -> np.ndarray:
        """4x4 pose of the depth optical frame in base_link, with the current pan and tilt."""
        base = self.links["base_link"].entity.pose.to_transformation_matrix()
        optical = self.links[OPTICAL_FRAME].entity.pose.to_transformation_matrix()
        return np.linalg.inv(base) @ optical

    def camera_chain(self) -> list[FrameLink]:
        """base_link -> depth optical frame one joint at a time, base first, at the current pan and tilt."""
        if self._camera_joints is None:  # the joints never change: walk the tree once, not at every tf tick
            by_child = {j.child_link.name: j for j in self.articulation.get_joints() if j.parent_link is not None}
            joints, link = [], OPTICAL_FRAME
            while link != "base_link":
                joints.append(by_child[link])
                link = joints[-1].parent_link.name
            self._camera_joints = joints[::-1]
        return [FrameLink(j.parent_link.name, j.child_link.name, j.type != "fixed",
                          np.linalg.inv(j.parent_link.entity.pose.to_transformation_matrix())
                          @ j.child_link.entity.pose.to_transformation_matrix())
                for j in self._camera_joints]

    # --- drive ----------------------------------------------------------------------------------
    def command(self, v: float, w: float) -> None:
        """Sets the commanded twist; the belt speeds and the resulting body twist follow the drive model."""
        self.belt = track_speeds(v, w, self.drive)
        self.twist = body_twist(*self.belt, self.ground)

    def set_ground(self, slip_left: float, slip_right: float, icr_factor: float) -> None:
        """The slip the tracks actually have (the drive still compensates only its configured slip)."""
        self.ground = replace(self.drive, slip_left=slip_left, slip_right=slip_right, icr_factor=icr_factor)

    def apply_twist(self, yaw: float) -> None:
        """Called every physics substep: the body-frame twist expressed in the world at heading yaw."""
        v, w = self.twist
        self.articulation.set_root_linear_velocity([v * math.cos(yaw), v * math.sin(yaw), 0.0])
        self.articulation.set_root_angular_velocity([0.0, 0.0, w])

    def spin_wheels(self, dt: float) -> None:
        """Advances the wheel joints by the belt travel over dt (visual only), keeping pan/tilt."""
        left, right = self.belt
        for idx, speed in ((self._left_wheels, left), (self._right_wheels, right)):
            self._qpos[idx] = (self._qpos[idx] + speed * dt / self._wheel_radius[idx]) % (2 * math.pi)
        self.articulation.set_qpos(self._qpos)
        self.articulation.set_qvel(np.zeros_like(self._qpos))
