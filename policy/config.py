"""The training run's config: one typed dataclass, its defaults from the algorithm's preset, and its JSON form."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from policy.agent import AgentConfig, agent_config_from_dict, preset
from policy.env_setup import ENV_SETUP_FIELDS, EnvSetup, env_setup_from_dict
from policy.planner import PLANNERS


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    algo: str = "lnd3qn"
    """dqn, ddqn, d3qn or lnd3qn."""
    preset: str = "paper"
    """The hyper-parameters `agent` started from: 'paper' (exactly the paper) or 'recommended' (the
    deviations the ablations support, policy.agent.RECOMMENDED); `twin train` defaults to recommended."""
    scenes: str = "env1_open"
    """A built-in scene, a SceneSpec file, a folder of them, or a generator family (scenes drawn on the fly)."""
    family_count: int = 20
    """How many scenes to generate when `scenes` is a family."""
    episodes: int = 0
    """Stop after this many episodes (0 = use `steps`)."""
    steps: int = 10_000
    """Stop after this many environment steps (when `episodes` is 0)."""
    seed: int = 0
    """Seeds the scenes order, the envs, the agent and the replay sampling."""
    env: EnvSetup = field(default_factory=EnvSetup)
    """The env: episode length, sensor, randomisation, and the observation (stack, rate, range, actions)."""
    learning_starts: int = 1000
    """Environment steps collected before learning begins."""
    train_every: int = 1
    """One learning step every this many environment steps."""
    updates_per_step: int = 1
    """Learning steps taken each time `train_every` comes round: above 1, each transition is learnt from more
    often (a replay ratio of updates_per_step / train_every)."""
    replay_capacity: int = 50_000
    """Replay size in frames."""
    checkpoint_every: int = 20
    """Write a checkpoint every this many episodes (and at the end)."""
    envs: int = 1
    """Parallel twins; more than one run in their own processes."""
    overlap: bool = False
    """Step the twins in worker processes while the learner updates (acting and learning overlap; the updates
    of a step see the replay up to the step before)."""
    learner_threads: int = 0
    """torch threads of the learner (0 = torch's default); with twins in worker processes beside it, fewer
    threads than cores avoid oversubscription."""
    actors: int = 0
    """Ray actors collecting experience for this learner (Ape-X style; 0 = local envs only)."""
    ray_address: str = "local"
    """Where Ray runs: 'local', 'auto' or 'ray://host:10001' (with actors > 0)."""
    weights_every: int = 50
    """Learner updates between weight broadcasts to the actors."""
    collect_chunk: int = 50
    """Env steps an actor collects per call; a dead actor loses at most this many."""
    validate_every: int = 0
    """Env steps between validations: the greedy policy on validation scenes, the best one kept as best.pt
    (0 = none). Greedy DQN policies swing from one checkpoint to the next; this keeps the good one."""
    validate_episodes: int = 10
    """Episodes of each validation (one per scene, scenes in turn)."""
    validate_scene_seed: int = 500
    """Scene seed of a family's validation scenes: neither training's nor the held-out evaluation's (1000).
    Scenes that are not a family are validated on themselves."""
    teacher: str = ""
    """A planner that labels every state the agent visits with its own action, for the agent's imitation
    loss (policy.teacher; 'planner' sees depth only, 'oracle' the map; '' = none, as in the paper). The
    labels steer the robot only where `teacher_drive` lets the teacher drive, and the trained policy acts on
    depth alone."""
    teacher_memory: int = 0
    """Depth frames the `planner` teacher remembers (0 = its own 60, 12 s). At the policy's frame stack its
    labels depend only on what the policy sees (and on the command in force, which `env.command_input` shows
    the policy), so a student can match them."""
    teacher_drive: float = 0.0
    """Share of steps at the start in which the teacher's action is taken instead of the agent's, falling
    linearly to 0 at half the budget (DAgger's beta): early replay holds the teacher's driving, later the
    agent's own (0 = the agent always drives)."""
    init_from: str = ""
    """A checkpoint whose network weights start this run (env 1 -> env 2 -> env 3 transfer)."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """Learning hyper-parameters (filled from `algo` by make_config)."""

    def __post_init__(self) -> None:
        for name in ("family_count", "learning_starts", "replay_capacity", "checkpoint_every", "weights_every",
                     "collect_chunk", "episodes", "steps", "actors", "validate_every"):
            if getattr(self, name) < 0:
                raise ValueError(f"TrainConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("envs", "train_every", "updates_per_step", "validate_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.teacher and self.teacher not in PLANNERS:
            raise ValueError(f"TrainConfig.teacher must be one of {', '.join(PLANNERS)} or empty, got {self.teacher!r}")
        if self.teacher and self.actors:
            raise ValueError("TrainConfig.teacher works with local envs only, not with Ray actors (actors > 0)")
        if self.env.command_input and self.actors:
            raise ValueError("TrainConfig: env.command_input works with local envs only, not with Ray actors "
                             "(actors > 0)")
        if self.teacher_memory < 0 or (self.teacher_memory and self.teacher != "planner"):
            raise ValueError(f"TrainConfig.teacher_memory must be >= 0 and needs the planner as teacher, got "
                             f"{self.teacher_memory} with teacher {self.teacher!r}")
        if not 0 <= self.teacher_drive <= 1:
            raise ValueError(f"TrainConfig.teacher_drive must be in [0, 1], got {self.teacher_drive}")
        if self.teacher_drive > 0 and not self.teacher:
            raise ValueError("TrainConfig: teacher_drive > 0 needs a teacher to drive")
        if self.agent.imitation_weight > 0 and not self.teacher:
            raise ValueError("TrainConfig: agent.imitation_weight > 0 needs a teacher to label the states")
        if self.agent.learns_from_verdicts and not self.teacher:
            weight = "safety_weight" if self.agent.safety_weight > 0 else "safe_rank_weight"
            raise ValueError(f"TrainConfig: agent.{weight} > 0 needs a teacher to judge each action's safety")
        if self.episodes == 0 and self.steps == 0:
            raise ValueError("TrainConfig: a budget is needed: episodes or steps > 0")


def make_config(**kwargs) -> TrainConfig:
    """A TrainConfig whose agent section is the algorithm's `preset` (with any `agent_overrides`); EnvSetup's
    fields (max_steps, sensor, randomize, sensor_profile, frame_stack, control_hz, max_depth, actions) may
    be given flat."""
    agent_overrides = kwargs.pop("agent_overrides", {})
    env = {k: kwargs.pop(k) for k in ENV_SETUP_FIELDS if k in kwargs}
    if env:
        kwargs["env"] = dataclasses.replace(kwargs.get("env", EnvSetup()), **env)
    cfg = TrainConfig(**kwargs)
    return dataclasses.replace(cfg, agent=preset(cfg.algo, cfg.preset, **agent_overrides))


TRAIN_FIELDS = tuple(f.name for f in dataclasses.fields(TrainConfig)) + ENV_SETUP_FIELDS
"""Every name make_config takes."""


def config_from_dict(d: dict) -> TrainConfig:
    """A TrainConfig from its asdict() form (a checkpoint's or config.json); an older flat form, with the env
    fields at the top, reads too."""
    d = dict(d)
    env = d.pop("env", None) or {k: d.pop(k) for k in ENV_SETUP_FIELDS if k in d}
    return TrainConfig(**{**d, "env": env_setup_from_dict(env), "agent": agent_config_from_dict(d["agent"])})
