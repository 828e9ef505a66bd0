"""TrackedNav-v0: collision-free navigation from 4 stacked depth frames, as in the LND3QN paper.

Observation: float32 array (4, 128, 160), depth in metres along the optical axis, clipped to
[0, max_depth]; 0 means invalid (no return, or closer than min_depth). Index 3 is the newest frame.
Actions: Discrete(7) from scenes.contract (two set v, five set w). Reward: the paper's
c1 * v^2 * cos(c2 * v * w) - c3 per step, -10 on collision, which also ends the episode. An optional
clearance penalty (off by default, not the paper's) charges each step spent near walls, obstacles or persons.
Episodes are truncated after max_steps; an episode that reaches it without collision is a success.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from randomization.domain import DomainRandomization, apply_drawn, draw_values, fresh_state
from scenes.catalog import resolve_scene
from scenes.contract import ActionTable, ObservationContract
from scenes.spec import Pose2D, SceneSpec
from twin.appearance import apply_lighting, apply_materials
from twin.sensors import make_sensor
from twin.sim import SimConfig, TwinSim
from twin.view import TopDownPainter, colorize_depth, side_by_side


@dataclass(frozen=True)
class RewardConfig:
    """The paper's reward, r = c1 * v^2 * cos(c2 * v * w) - c3, and the collision penalty."""

    c1: float = 3.0
    """Speed gain."""
    c2: float = 3.0
    """Turning penalty inside the cosine."""
    c3: float = 0.1
    """Per-step cost."""
    collision: float = -10.0
    """Reward on the colliding step (the episode ends)."""
    clearance_penalty: float = 0.0
    """Charge per step at zero clearance, falling linearly to 0 at clearance_margin; 0 = the paper's reward.
    It tells the learner a wall is near steps before the crash does."""
    clearance_margin: float = 0.75
    """Clearance (m, footprint to the nearest wall, obstacle or person) beyond which nothing is charged."""

    def step_reward(self, v: float, w: float, clearance: float = float("inf")) -> float:
        """The reward of a step without collision, at command (v, w), `clearance` metres from everything."""
        near = max(0.0, 1.0 - clearance / self.clearance_margin)
        return float(self.c1 * v * v * np.cos(self.c2 * v * w) - self.c3 - self.clearance_penalty * near)

    def __post_init__(self) -> None:
        if self.clearance_penalty < 0:
            raise ValueError(f"clearance_penalty must be >= 0, got {self.clearance_penalty}")
        if not self.clearance_margin > 0:
            raise ValueError(f"clearance_margin must be > 0, got {self.clearance_margin}")


@dataclass(frozen=True)
class EnvConfig:
    """Everything TrackedNav-v0 can be set up with."""

    max_steps: int = 500
    """Truncate after this many steps; reaching it without collision is a success."""
    frame_stack: int = 4
    """How many consecutive depth frames make an observation."""
    actions: ActionTable = field(default_factory=ActionTable)
    """Discrete action table."""
    command_input: bool = False
    """A policy of this env also sees the command in force (its contract says so); the env reports the
    command in info["command"] either way."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Reward terms."""
    sim: SimConfig = field(default_factory=SimConfig)
    """Physics, drive and camera."""
    start_jitter_xy: float = 0.0
    """Uniform jitter of the start position per episode (m); 0 = always the spec's start."""
    start_jitter_yaw: float = 0.0
    """Uniform jitter of the start heading per episode (rad)."""
    min_start_clearance: float = 0.15
    """A jittered start closer than this to an obstacle is redrawn (m)."""
    sensor: str = "clean"
    """Depth sensor model: clean, realsense, kinect (randomization.depth_models) or stereo (twin.stereo)."""
    sensor_params: Mapping[str, float] = field(default_factory=dict)
    """Overrides of the sensor model's parameters (names as in its params dataclass)."""
    randomization: DomainRandomization | None = None
    """Ranges and tiers of everything randomised; None = no randomisation (defaults everywhere)."""

    def contract(self) -> ObservationContract:
        """What a policy trained in this env sees and does (stored in its checkpoint)."""
        cam = self.sim.camera
        return ObservationContract(size=tuple(cam.policy_size), max_depth=cam.max_depth, frames=self.frame_stack,
                                   rate_hz=self.sim.control_hz, actions=self.actions, sensor=self.sensor,
                                   sensor_params=dict(self.sensor_params), command=self.command_input)

    def with_contract(self, contract: ObservationContract) -> EnvConfig:
        """This env set up for a policy of `contract`: its frame size, depth range, stack, rate, actions and
        command input. The sensor stays this env's own (evaluating under another sensor is the transfer test)."""
        camera = replace(self.sim.camera, policy_size=tuple(contract.size), max_depth=contract.max_depth)
        return replace(self, frame_stack=contract.frames, actions=contract.actions, command_input=contract.command,
                       sim=replace(self.sim, control_hz=contract.rate_hz, camera=camera))


def sensor_setup(sensor: str = "clean", sensor_profile: str = "", randomize: bool = False
                 ) -> tuple[str, dict[str, float], DomainRandomization | None]:
    """(sensor model, its parameters, randomisation) of a sensor name or a calibrated profile (`twin
    calibrate`): the profile's model and values replace `sensor`, and its ranges centre the sensor
    randomisation when `randomize` is on."""
    params, ranges = {}, None
    if sensor_profile:
        from randomization.sensor_profile import load_profile

        sensor, params, ranges = load_profile(sensor_profile)
    return sensor, params, DomainRandomization(sensor=ranges) if randomize else None


class TrackedNavEnv(gym.Env):
    """The tracked robot in one scene; see the module docstring for spaces and reward."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(self, scene: str | SceneSpec = "env1_open", config: EnvConfig | None = None,
                 render_mode: str | None = None):
        self.config = config or EnvConfig()
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.scene_spec = scene if isinstance(scene, SceneSpec) else resolve_scene(scene)
        self.config = replace(self.config, sim=replace(self.config.sim, policy_view=True))
        self.sim = TwinSim(self.scene_spec, self.config.sim)
        self.sensor = make_sensor(self.config.sensor, self.config.sensor_params, self.sim)
        self.randomization = self.config.randomization
        if self.randomization is not None:
            self.randomization.check(getattr(self.sensor.model, "params_type", None))
        self._sensor_ranges = (self.randomization.sensor if self.randomization and self.randomization.sensor
                               is not None else getattr(self.sensor.model, "default_ranges", {}))
        self._n_objects = len(self.scene_spec.walls) + len(self.scene_spec.obstacles)
        self._world = fresh_state(self._n_objects, len(self.scene_spec.persons))
        self._reflectivity: dict[int, float] = {}
        self._startup_drawn: dict | None = None
        self.episode_metadata: dict[str, Any] = {}
        cam = self.config.sim.camera
        h, w = cam.policy_intrinsics().height, cam.policy_intrinsics().width
        self.max_depth = cam.max_depth
        self.contract = self.config.contract()
        self.observation_space = gym.spaces.Box(0.0, self.max_depth, (self.config.frame_stack, h, w), np.float32)
        self.action_space = gym.spaces.Discrete(len(self.config.actions))
        self._frames: deque[np.ndarray] = deque(maxlen=self.config.frame_stack)
        self._painter: TopDownPainter | None = None
        self._path: list[tuple[float, float]] = []
        self._v = self._w = 0.0
        self._steps = 0
        self._last_info: dict[str, Any] = {}

    # --- gymnasium API --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """`options={"randomization": env.episode_metadata["randomization"]}` replays a recorded episode:
        the same world, start and walks. Sensor noise comes from the seed, so pass the seed too for
        identical noisy frames."""
        super().reset(seed=seed)
        replay = (options or {}).get("randomization")
        drawn = self._randomize_episode(new_seed=seed is not None, replay=replay)
        # The random walks get their own recorded seed, so a replay needs only the metadata.
        drawn["walk_seed"] = int(replay["walk_seed"]) if replay else int(self.np_random.integers(2**31))
        start = Pose2D(*replay["start"]) if replay else self._draw_start()
        drawn["start"] = [start.x, start.y, start.yaw]
        speeds = [p.speed for p in self._world.persons] if self.randomization else None
        self.sim.reset(start, person_speeds=speeds, rng=np.random.default_rng(drawn["walk_seed"]))
        self._v, self._w = self.config.actions.initial_v, self.config.actions.initial_w
        self._steps = 0
        frame = self._observe()
        self._frames.clear()
        for _ in range(self.config.frame_stack):
            self._frames.append(frame)
        pose = self.sim.robot.pose()
        self._path = [(pose.x, pose.y)]
        info = self._info(pose, collided=False, hit="", success=False)
        info["start"] = (start.x, start.y, start.yaw)
        info["randomization"] = drawn
        self.episode_metadata = {"scene": self.scene_spec.name, "seed": seed, "sensor": self.sensor.name,
                                 "randomization": drawn, "start": info["start"]}
        return self._stack(), info

    def step(self, action):
        """One control step: the action's command for 1 / control_hz, then observation, reward, ends."""
        if not self.action_space.contains(action):
            raise ValueError(f"action must be an int in [0, {self.action_space.n}), got {action!r}")
        self._v, self._w = self.config.actions.apply(int(action), self._v, self._w)
        interval = self._randomize("interval") if self.randomization else {}
        outcome = self.sim.step(self._v, self._w)
        self._steps += 1
        self._frames.append(self._observe())
        self._path.append((outcome.pose.x, outcome.pose.y))
        terminated = outcome.collided
        truncated = not terminated and self._steps >= self.config.max_steps
        info = self._info(outcome.pose, outcome.collided, outcome.collided_with, success=truncated)
        reward = self.config.reward.collision if terminated else self.config.reward.step_reward(
            self._v, self._w, info["closest_obstacle_distance"])
        info["distance"] = outcome.distance
        if interval:
            info["randomization"] = interval
        return self._stack(), reward, terminated, truncated, info

    def render(self):
        """The depth camera beside a top-down map (rgb_array mode)."""
        if self.render_mode != "rgb_array":
            return None
        if self._painter is None:
            g = self.sim.robot.geometry
            hfov = np.radians(self.config.sim.camera.native.fov_deg[0])
            self._painter = TopDownPainter(self.scene_spec, (g.length, g.width), hfov)
        info = self._last_info
        pose = Pose2D(*info["pose"])
        depth = colorize_depth(self._frames[-1], self.max_depth)
        top = self._painter.draw(pose, np.asarray(self._path), info["collision"], self.sim.robot.head[0])
        caption = (f"{self.scene_spec.name}  step {self._steps}  v={self._v:.2f} m/s  w={self._w:+.2f} rad/s  "
                   f"clearance {info['closest_obstacle_distance']:.2f} m" + ("  COLLISION" if info["collision"]
                                                                               else ""))
        return side_by_side(depth, top, caption)

    def close(self):
        """Releases the SAPIEN scene."""
        self.sim.close()

    # --- randomisation --------------------------------------------------------------------------
    def _randomize(self, tier: str, replay: dict | None = None) -> dict:
        """Draws (or replays) one tier and applies it to the world; returns what was drawn."""
        drawn = replay if replay is not None else draw_values(
            self.randomization, self._sensor_ranges, tier, self._n_objects, len(self.scene_spec.persons),
            self.np_random)
        apply_drawn(self._world, drawn)
        world = self.sim.world
        if "lighting" in drawn:
            apply_lighting(world, self._world.lighting)
        if "materials" in drawn:
            self._reflectivity = apply_materials(world, self._world.materials)
        if "drive" in drawn:
            d = self._world.drive
            self.sim.robot.set_ground(d.slip_left, d.slip_right, d.icr_factor)
        if "sensor" in drawn:
            self.sensor.set_params(self._world.sensor)
        return drawn

    def _randomize_episode(self, new_seed: bool, replay: dict | None) -> dict:
        """Startup draws on the first reset and on every reset with a seed; reset draws every episode."""
        if self.randomization is None:
            return {}
        if replay is not None:
            self._startup_drawn = self._randomize("startup", replay.get("startup", {}))
            return {"startup": self._startup_drawn, "reset": self._randomize("reset", replay.get("reset", {}))}
        if new_seed or self._startup_drawn is None:
            self._startup_drawn = self._randomize("startup")
        return {"startup": self._startup_drawn, "reset": self._randomize("reset")}

    # --- helpers --------------------------------------------------------------------------------
    def _observe(self) -> np.ndarray:
        self.sim.render()
        return self.contract.preprocess(self.sensor.measure(self._reflectivity, self.np_random))

    def _stack(self) -> np.ndarray:
        return np.stack(self._frames, axis=0)

    def _draw_start(self) -> Pose2D:
        base = self.scene_spec.robot_start
        cfg = self.config
        if cfg.start_jitter_xy <= 0 and cfg.start_jitter_yaw <= 0:
            return base
        for _ in range(100):
            dx, dy = self.np_random.uniform(-cfg.start_jitter_xy, cfg.start_jitter_xy, 2)
            dyaw = self.np_random.uniform(-cfg.start_jitter_yaw, cfg.start_jitter_yaw)
            pose = Pose2D(base.x + float(dx), base.y + float(dy), base.yaw + float(dyaw))
            if self.sim.clearance_distance(pose) >= cfg.min_start_clearance:
                return pose
        return base

    def _info(self, pose: Pose2D, collided: bool, hit: str, success: bool) -> dict[str, Any]:
        info = {
            "pose": (pose.x, pose.y, pose.yaw),
            "collision": collided,
            "collided_with": hit,
            "closest_obstacle_distance": self.sim.clearance_distance(pose),
            "success": success,
            "command": (self._v, self._w),
            "step": self._steps,
        }
        self._last_info = info
        return info
