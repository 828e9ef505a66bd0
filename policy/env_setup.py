"""How the twin is set up for a policy: the scenes and the env. One config serves training and evaluation.

`EnvSetup` holds what training and evaluation both choose (episode length, sensor or calibrated profile,
randomisation) and what a policy's observation is made of (frame stack, control rate, depth range, the
action table): those become the checkpoint's ObservationContract. `load_scenes` turns a scenes argument
(a built-in name, a file, a folder, or a generator family) into SceneSpecs.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from scenes.catalog import builtin_names, resolve_scene
from scenes.contract import D435_MAX_DEPTH_M, ActionTable, ObservationContract
from scenes.generate import FAMILIES, generate_one
from scenes.spec import SceneSpec, SceneSpecError, load_spec
from twin.env import EnvConfig, RewardConfig, sensor_setup
from twin.sim import SimConfig


@dataclass(frozen=True)
class EnvSetup:
    """The env a policy trains or is evaluated in."""

    max_steps: int = 500
    """Episode length limit (success = surviving it)."""
    sensor: str = "clean"
    """Depth sensor model: clean, realsense, kinect or stereo."""
    randomize: bool = False
    """Domain randomisation (lighting, materials, slip, persons, sensor)."""
    sensor_profile: str = ""
    """A calibrated sensor profile (twin calibrate): its model and values replace `sensor`, and its ranges
    centre the sensor randomisation."""
    frame_stack: int = 4
    """Consecutive depth frames in an observation."""
    control_hz: float = 5.0
    """Decisions per second."""
    max_depth: float = D435_MAX_DEPTH_M
    """Depth range of the camera (m): farther reads invalid, and observations are clipped to it."""
    actions: ActionTable = field(default_factory=ActionTable)
    """How an action becomes a (v, w) command."""
    command_input: bool = False
    """The policy also sees the command in force (ObservationContract.command); off is the paper's."""
    collision_reward: float = RewardConfig.collision
    """Reward on the colliding step (the paper's -10, about two steps at full speed: a run at full speed that
    crashes after 60 steps earns more than one at the slow speed that survives all 500)."""
    clearance_penalty: float = RewardConfig.clearance_penalty
    """Reward charged per step at zero clearance, linearly less out to clearance_margin; 0 charges nothing."""
    clearance_margin: float = RewardConfig.clearance_margin
    """Clearance (m) at which the clearance penalty ends."""

    def env_config(self) -> EnvConfig:
        """The TrackedNav env config of this set-up."""
        sensor, params, randomization = sensor_setup(self.sensor, self.sensor_profile, self.randomize)
        base = EnvConfig(max_steps=self.max_steps, sensor=sensor, sensor_params=params, randomization=randomization,
                         reward=RewardConfig(collision=self.collision_reward,
                                             clearance_penalty=self.clearance_penalty,
                                             clearance_margin=self.clearance_margin))
        return base.with_contract(self.contract(sensor, params))

    def contract(self, sensor: str | None = None, sensor_params: dict | None = None) -> ObservationContract:
        """The observation a policy trained in this set-up has."""
        return ObservationContract(max_depth=self.max_depth, frames=self.frame_stack, rate_hz=self.control_hz,
                                   actions=self.actions, command=self.command_input, sensor=sensor or self.sensor,
                                   sensor_params=dict(sensor_params or {}))

    def for_contract(self, contract: ObservationContract) -> EnvSetup:
        """This set-up with a trained policy's observation (its sensor stays this set-up's own)."""
        return replace(self, frame_stack=contract.frames, control_hz=contract.rate_hz, max_depth=contract.max_depth,
                       actions=contract.actions, command_input=contract.command)

    def __post_init__(self) -> None:
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        if self.frame_stack < 1:
            raise ValueError(f"frame_stack must be >= 1, got {self.frame_stack}")
        SimConfig(control_hz=self.control_hz)  # checks the rate
        if not self.max_depth > 0:
            raise ValueError(f"max_depth must be > 0, got {self.max_depth}")
        if not self.collision_reward <= 0:
            raise ValueError(f"collision_reward must be <= 0, got {self.collision_reward}")
        RewardConfig(clearance_penalty=self.clearance_penalty, clearance_margin=self.clearance_margin)  # checks them


ENV_SETUP_FIELDS = tuple(f.name for f in fields(EnvSetup))
"""The names a flat dictionary (an old config.json, command-line options) may give for an EnvSetup."""


def env_setup_from_dict(d: dict) -> EnvSetup:
    """An EnvSetup from its asdict() form (the action table rebuilt)."""
    d = dict(d)
    if isinstance(d.get("actions"), dict):
        d["actions"] = ObservationContract.from_dict({"actions": d["actions"]}).actions
    return EnvSetup(**d)


def load_scenes(arg: str, seed: int, count: int) -> list[SceneSpec]:
    """Scenes from a built-in name, a file, a folder of YAML files, or a family (generated, seeded)."""
    if arg in FAMILIES:
        return [generate_one(arg, seed, i) for i in range(count)]
    path = Path(arg)
    if arg not in builtin_names() and path.is_dir():
        files = sorted(path.glob("*.yaml")) + sorted(path.glob("*.yml"))
        if not files:
            raise SceneSpecError(arg, "", "folder holds no .yaml scene files")
        return [load_spec(f) for f in files]
    return [resolve_scene(arg)]
