"""TwinSim: the twin's physics and sensing loop, with no RL in it.

One control step holds the commanded (v, w) for 1/control_hz seconds of physics at physics_hz, checks
robot contacts after every substep (so a thin wall cannot be skipped), then renders the depth camera.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scenes.geometry import robot_footprint
from scenes.spec import Pose2D, SceneSpec, SceneSpecError
from twin.camera import DepthCamera, DepthCameraConfig
from twin.robot import OPTICAL_FRAME
from twin.track_drive import TrackDriveConfig
from twin.world import BuiltWorld, build_world


@dataclass(frozen=True)
class SimConfig:
    """Physics, drive and sensor settings of the twin."""

    physics_hz: float = 100.0
    """Physics substep rate (Hz); at least 100 so 1.2 m/s moves at most 12 mm a substep."""
    control_hz: float = 5.0
    """Control rate (Hz): one step() holds a command this long."""
    contact_distance: float = 0.002
    """A robot contact closer than this (m) counts as a collision; PhysX reports contacts a bit early."""
    solver_position_iterations: int = 4
    """PhysX position iterations for the robot; the free joints need few, contacts end the episode anyway."""
    head_pan: float = 0.0
    """Initial pan of the camera head (rad)."""
    head_tilt: float = 0.0
    """Initial tilt of the camera head (rad), positive = down."""
    drive: TrackDriveConfig = field(default_factory=TrackDriveConfig)
    """Track drive and slip model."""
    camera: DepthCameraConfig = field(default_factory=DepthCameraConfig)
    """Depth sensor model."""
    policy_view: bool = True
    """Render the 128x160 policy view."""
    native_view: bool = False
    """Also render the native 848x480 view (slower)."""

    def __post_init__(self) -> None:
        if self.physics_hz < 100:
            raise ValueError(f"SimConfig.physics_hz must be >= 100, got {self.physics_hz}")
        if not 0 < self.control_hz <= self.physics_hz:
            raise ValueError(f"SimConfig.control_hz must be in (0, physics_hz], got {self.control_hz}")

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return max(1, round(self.physics_hz / self.control_hz))


@dataclass(frozen=True)
class StepOutcome:
    """What one control step did."""

    pose: Pose2D
    """Robot base pose after the step."""
    collided: bool
    """A contact with anything but the floor happened during the step."""
    collided_with: str
    """SceneSpec path of what was hit ('walls[2]'), '' if nothing."""
    substep: int
    """Substep of the first contact, -1 if none."""
    distance: float
    """Travelled path length during the step (m)."""


class TwinSim:
    """A built world plus the loop that drives the robot and reads its camera."""

    def __init__(self, spec: SceneSpec, config: SimConfig | None = None):
        self.config = config or SimConfig()
        self.world: BuiltWorld | None = None
        self.load(spec)

    def load(self, spec: SceneSpec) -> None:
        """(Re)builds the SAPIEN scene for `spec`, releasing the previous one."""
        self.close()
        cfg = self.config
        self.spec = spec
        self.world = build_world(spec, cfg.physics_hz, cfg.drive)
        self.robot = self.world.robot
        self.robot.articulation.set_solver_position_iterations(cfg.solver_position_iterations)
        optical = self.robot.links[OPTICAL_FRAME].entity
        self.cameras: dict[str, DepthCamera] = {}
        if cfg.policy_view:
            self.cameras["policy"] = DepthCamera(optical, cfg.camera.policy_intrinsics(), cfg.camera)
        if cfg.native_view:
            self.cameras["native"] = DepthCamera(optical, cfg.camera.native, cfg.camera)
        self.clearance = self.world.clearance
        self.persons = self.world.persons
        self.person_entities = {e.per_scene_id: p.index for p in self.persons for e in p.entities}
        self._persons_yield = any(p.spec.yields for p in self.persons)  # they need the robot's footprint
        if self.clearance_distance(spec.robot_start) <= 0.0:
            raise SceneSpecError(spec.name, "robot_start", "the robot's footprint overlaps a wall or obstacle")
        self.reset()

    def close(self) -> None:
        """Waits for any picture still being drawn (Ctrl-C can stop us mid-render), then releases the
        cameras and the scene: removing entities under a picture in flight crashed lavapipe."""
        if self.world is not None:
            self.finish_render()
            self.cameras.clear()
            self.world.close()
            self.world = None

    def reset(self, start: Pose2D | None = None, person_speeds: list[float] | None = None,
              rng: np.random.Generator | None = None) -> None:
        """Puts the robot at `start` (default: the spec's start), stopped, head at its initial pose, and
        the persons at their starts walking at `person_speeds` (default: their nominal speeds)."""
        self.robot.set_pose(start or self.spec.robot_start)
        self.robot.set_head(self.config.head_pan, self.config.head_tilt)
        self.robot.command(0.0, 0.0)
        rng = rng or np.random.default_rng(0)
        speeds = person_speeds or [p.spec.speed for p in self.persons]
        for person, speed in zip(self.persons, speeds, strict=True):
            person.reset(speed, rng)

    def step(self, v: float, w: float) -> StepOutcome:
        """Holds (v, w) for one control period; stops at the first collision."""
        robot, scene = self.robot, self.world.scene
        robot.command(v, w)
        dt = scene.timestep
        start = robot.pose()
        pose, travelled, hit, hit_at = start, 0.0, "", -1
        g = robot.geometry
        for i in range(self.config.substeps):
            robot.apply_twist(pose.yaw)
            footprint = robot_footprint(pose, g.length, g.width) if self._persons_yield else None
            for person in self.persons:
                person.advance(dt, footprint)
            scene.step()
            new = robot.pose()
            travelled += float(np.hypot(new.x - pose.x, new.y - pose.y))
            pose = new
            hit = self._collision(scene.get_contacts())
            if hit:
                hit_at = i
                break
        robot.keep_planar()
        robot.spin_wheels(dt * (hit_at + 1 if hit else self.config.substeps))
        return StepOutcome(pose=robot.pose(), collided=bool(hit), collided_with=hit, substep=hit_at,
                           distance=travelled)

    def _collision(self, contacts) -> str:
        robot_entities, limit = self.robot.link_entities, self.config.contact_distance
        for contact in contacts:
            a, b = contact.bodies[0].entity, contact.bodies[1].entity
            a_robot, b_robot = a in robot_entities, b in robot_entities
            if a_robot == b_robot:
                continue
            if any(p.separation < limit for p in contact.points):
                other = b if a_robot else a
                return self.world.names.get(other.per_scene_id, other.name)
        return ""

    def render(self) -> None:
        """Renders every camera for the current state."""
        self.finish_render()  # update_render must not move the scene under a picture still being drawn
        self.world.scene.update_render()
        for cam in self.cameras.values():
            cam.render()

    def finish_render(self) -> None:
        """Waits for every camera's last picture (see DepthCamera.finish) before the scene changes."""
        for cam in self.cameras.values():
            cam.finish()

    def depth(self, view: str = "policy") -> np.ndarray:
        """Depth (m, 0 = invalid) of `view` from the last render()."""
        return self.cameras[view].depth()

    def segmentation(self, view: str = "policy") -> np.ndarray:
        """Per-pixel entity ids of `view` from the last render()."""
        return self.cameras[view].segmentation()

    def clearance_distance(self, pose: Pose2D | None = None) -> float:
        """Distance (m) from the robot's footprint to the nearest wall, obstacle or person."""
        g = self.robot.geometry
        footprint = robot_footprint(pose or self.robot.pose(), g.length, g.width)
        return min([self.clearance.distance(footprint), *(footprint.distance(p.footprint()) for p in self.persons)])

    def person_labels(self, segmentation: np.ndarray) -> np.ndarray:
        """(H, W) int16 image: 1 + the person's index where a person is seen, 0 elsewhere."""
        labels = np.zeros(segmentation.shape, np.int16)
        for entity_id, index in self.person_entities.items():
            labels[segmentation == entity_id] = index + 1
        return labels
