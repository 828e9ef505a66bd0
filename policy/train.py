"""Training in the twin: episodes over a set of scenes, replay, learning, logs, checkpoints and resume.

A run folder holds: config.json (the full TrainConfig), versions.json (libraries, git commit),
episodes.csv (one row per completed episode), tb/ (TensorBoard events), checkpoint.pt (atomic).

The twins run as a Gymnasium vector env (`envs` of them; more than one run in their own processes)
with next-step autoreset: the step that returns a reset observation is not a transition, so the
replay starts a new episode there instead. Each env has its own replay lane. An episode still running
when the budget ends is not logged.

Resume (`resume(run_dir)`) restores the agent (networks, optimiser, its generators and step counts)
and the trainer's generator and counters from checkpoint.pt, and keeps every logged episode: episodes
completed after the last checkpoint stay in the log and numbering continues after them. It does not
restore the replay memory (it is refilled: learning restarts after `learning_starts` new steps), the
envs' episodes in progress (they restart, reseeded from the seed and the episode count), nor the
learning those last few episodes did, so a resumed run is a faithful continuation, not a bit-identical
one.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import os
import platform
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from policy.agent import Agent, AgentConfig, agent_config_from_dict, preset
from policy.replay import ParallelReplay
from randomization.domain import DomainRandomization
from randomization.sensor_profile import load_profile
from scenes.catalog import builtin_names, resolve_scene
from scenes.generate import FAMILIES, generate_one
from scenes.spec import SceneSpec, SceneSpecError, load_spec
from twin.env import EnvConfig
from twin.multi_scene import make_vector_env, seeds_for

EPISODE_FIELDS = ["episode", "env_steps", "scene", "reward", "length", "collision", "success", "distance_m",
                  "seconds"]


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    algo: str = "lnd3qn"
    """dqn, ddqn, d3qn or lnd3qn."""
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
    max_steps: int = 500
    """Episode length limit (success = surviving it)."""
    learning_starts: int = 1000
    """Environment steps collected before learning begins."""
    train_every: int = 1
    """One learning step every this many environment steps."""
    replay_capacity: int = 50_000
    """Replay size in frames."""
    checkpoint_every: int = 20
    """Write a checkpoint every this many episodes (and at the end)."""
    envs: int = 1
    """Parallel twins; more than one run in their own processes."""
    actors: int = 0
    """Ray actors collecting experience for this learner (Ape-X style; 0 = local envs only)."""
    ray_address: str = "local"
    """Where Ray runs: 'local', 'auto' or 'ray://host:10001' (with actors > 0)."""
    weights_every: int = 50
    """Learner updates between weight broadcasts to the actors."""
    collect_chunk: int = 50
    """Env steps an actor collects per call; a dead actor loses at most this many."""
    sensor: str = "clean"
    """Depth sensor model for training."""
    randomize: bool = False
    """Domain randomisation (lighting, materials, slip, persons, sensor)."""
    sensor_profile: str = ""
    """A calibrated sensor profile (twin calibrate): its model and values replace `sensor`, and its ranges
    centre the sensor randomisation."""
    init_from: str = ""
    """A checkpoint whose network weights start this run (env 1 -> env 2 -> env 3 transfer)."""
    agent: AgentConfig = field(default_factory=AgentConfig)
    """Learning hyper-parameters (filled from `algo` by make_config)."""


def make_config(**kwargs) -> TrainConfig:
    """A TrainConfig whose agent section is the algorithm's preset (with any agent overrides)."""
    agent_overrides = kwargs.pop("agent_overrides", {})
    cfg = TrainConfig(**kwargs)
    return dataclasses.replace(cfg, agent=preset(cfg.algo, **agent_overrides))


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


def env_config(max_steps: int, sensor: str, randomize: bool, sensor_profile: str = "") -> EnvConfig:
    """The env set-up training and evaluation share: the sensor (or a calibrated profile) and the
    randomisation."""
    params, ranges = {}, None
    if sensor_profile:
        sensor, params, ranges = load_profile(sensor_profile)
    return EnvConfig(max_steps=max_steps, sensor=sensor, sensor_params=params,
                     randomization=DomainRandomization(sensor=ranges) if randomize else None)


def library_versions() -> dict:
    import gymnasium
    import sapien

    commit = ""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                                cwd=Path(__file__).resolve().parent.parent).stdout.strip()
    return {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
            "sapien": sapien.__version__, "gymnasium": gymnasium.__version__, "git_commit": commit}


def write_json_atomic(path: Path, data) -> None:
    """JSON written to a temporary file, then renamed: a reader never sees half a file."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    tmp.replace(path)


def save_checkpoint(path: Path, state: dict) -> None:
    """torch.save to a temporary file, then an atomic rename: a crash never leaves half a checkpoint."""
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


class Trainer:
    """Runs the envs, fills the replay, learns, logs; one instance per run folder."""

    def __init__(self, config: TrainConfig, run_dir: Path, progress: bool = True):
        self.config, self.run_dir, self.progress = config, Path(run_dir), progress
        if config.envs < 1:
            raise ValueError(f"envs must be >= 1, got {config.envs}")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.scenes = load_scenes(config.scenes, config.seed, config.family_count)
        self.env_config = env_config(config.max_steps, config.sensor, config.randomize, config.sensor_profile)
        obs_shape, n_actions, lanes = self._open_envs()
        self.agent = Agent(config.agent, n_actions, seed=config.seed, frames=obs_shape[0], image_hw=obs_shape[1:])
        self.replay = ParallelReplay(config.replay_capacity, lanes, obs_shape[1:], obs_shape[0])
        self.rng = np.random.default_rng([config.seed, 1])
        self.episode = 0
        self.env_steps = 0
        self.losses: list[float] = []
        if config.init_from:
            state = torch.load(config.init_from, map_location=self.agent.device, weights_only=False)
            self.agent.online.load_state_dict(state["agent"]["online"])
            self.agent.target.load_state_dict(state["agent"]["online"])

    def _open_envs(self) -> tuple[tuple[int, ...], int, int]:
        """Starts the experience source; returns (observation shape, actions, replay lanes)."""
        self.envs = make_vector_env(self.scenes, self.env_config, self.config.envs)
        return self.envs.single_observation_space.shape, int(self.envs.single_action_space.n), self.config.envs

    def _close_envs(self) -> None:
        self.envs.close()

    def progress_fields(self) -> dict:
        """Extra live figures for the progress bar."""
        return {}

    # --- state ------------------------------------------------------------------------------------
    def state(self) -> dict:
        return {"agent": self.agent.state_dict(), "episode": self.episode, "env_steps": self.env_steps,
                "rng": self.rng.bit_generator.state, "config": dataclasses.asdict(self.config)}

    def restore(self, state: dict) -> None:
        self.agent.load_state_dict(state["agent"])
        self.episode, self.env_steps = int(state["episode"]), int(state["env_steps"])
        self.rng.bit_generator.state = state["rng"]

    def write_metadata(self) -> None:
        write_json_atomic(self.run_dir / "config.json", dataclasses.asdict(self.config))
        write_json_atomic(self.run_dir / "versions.json", library_versions())

    # --- loop -------------------------------------------------------------------------------------
    def done(self) -> bool:
        c = self.config
        return self.episode >= c.episodes if c.episodes > 0 else self.env_steps >= c.steps

    def episodes(self):
        """Steps all envs until the budget is spent; yields each completed episode's log row."""
        c, n = self.config, self.config.envs
        obs, _ = self.envs.reset(seed=seeds_for(c.seed * 100_003 + self.episode, n))
        for i in range(n):
            self.replay.lanes[i].add_first(obs[i, -1])
        reward, length, distance = np.zeros(n), np.zeros(n, int), np.zeros(n)
        started = np.full(n, time.perf_counter())
        resetting = np.zeros(n, bool)  # the next step of this env is Gymnasium's autoreset step
        updates_done = max(0, self.env_steps - c.learning_starts) // c.train_every
        while not self.done():
            actions = self.agent.act_batch(obs)
            obs, rewards, terminated, truncated, info = self.envs.step(actions)
            for i in range(n):
                if resetting[i]:  # obs[i] is a new episode's first frame, not the result of actions[i]
                    self.replay.lanes[i].add_first(obs[i, -1])
                    resetting[i] = False
                    reward[i], length[i], distance[i], started[i] = 0.0, 0, 0.0, time.perf_counter()
                    continue
                self.replay.lanes[i].add(int(actions[i]), float(rewards[i]), bool(terminated[i]), obs[i, -1])
                self.env_steps += 1
                reward[i] += rewards[i]
                length[i] += 1
                distance[i] += info["distance"][i]
                if terminated[i] or truncated[i]:
                    resetting[i] = True
                    self.episode += 1
                    yield {"episode": self.episode, "env_steps": self.env_steps, "scene": str(info["scene"][i]),
                           "reward": round(float(reward[i]), 4), "length": int(length[i]),
                           "collision": int(terminated[i]), "success": int(truncated[i] and not terminated[i]),
                           "distance_m": round(float(distance[i]), 3),
                           "seconds": round(time.perf_counter() - started[i], 3)}
                    if self.done():
                        return
            # One learning step per `train_every` env steps, however many envs stepped.
            while max(0, self.env_steps - c.learning_starts) // c.train_every > updates_done:
                self.losses.append(self.agent.update(self.replay.sample(c.agent.batch_size, self.rng)))
                updates_done += 1

    def train(self) -> Path:
        """Runs until the budget is spent; returns the final checkpoint path."""
        from torch.utils.tensorboard import SummaryWriter

        self.write_metadata()
        csv_path = self.run_dir / "episodes.csv"
        new_file = not csv_path.exists()
        writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=self.episode + 1 if self.episode else None)
        total = self.config.episodes or self.config.steps
        bar = tqdm(total=total, initial=self.episode if self.config.episodes else self.env_steps,
                   unit="ep" if self.config.episodes else "step", desc=f"train {self.config.algo}",
                   disable=not self.progress)
        recent: list[dict] = []
        ckpt = self.run_dir / "checkpoint.pt"
        t_start, steps_start, shown = time.perf_counter(), self.env_steps, self.env_steps
        try:
            with open(csv_path, "a", newline="") as f:
                log = csv.DictWriter(f, fieldnames=EPISODE_FIELDS)
                if new_file:
                    log.writeheader()
                for row in self.episodes():
                    log.writerow(row)
                    f.flush()  # a crash loses no completed episode
                    recent = ([*recent, row])[-20:]
                    for key in ("reward", "length", "success", "distance_m"):
                        writer.add_scalar(f"episode/{key}", row[key], row["episode"])
                    if self.losses:
                        writer.add_scalar("learn/loss", float(np.mean(self.losses[-100:])), row["episode"])
                    sps = (self.env_steps - steps_start) / max(time.perf_counter() - t_start, 1e-9)
                    writer.add_scalar("speed/env_steps_per_s", sps, row["episode"])
                    bar.update(1 if self.config.episodes else self.env_steps - shown)
                    shown = self.env_steps
                    bar.set_postfix(ep=self.episode, reward=f"{np.mean([r['reward'] for r in recent]):.1f}",
                                    success=f"{np.mean([r['success'] for r in recent]):.0%}", sps=f"{sps:.0f}",
                                    **self.progress_fields())
                    if self.episode % self.config.checkpoint_every == 0:
                        save_checkpoint(ckpt, self.state())
            save_checkpoint(ckpt, self.state())
        finally:
            writer.close()
            bar.close()
            self._close_envs()
        return ckpt


def trainer_for(config: TrainConfig, run_dir: Path, progress: bool = True) -> Trainer:
    """The local trainer, or the Ray one when the config asks for actors."""
    if config.actors > 0:
        from policy.distributed import DistributedTrainer

        return DistributedTrainer(config, run_dir, progress)
    return Trainer(config, run_dir, progress)


def train(config: TrainConfig, run_dir: Path, progress: bool = True) -> Path:
    return trainer_for(config, run_dir, progress).train()


def resume(run_dir: Path, progress: bool = True, **budget) -> Path:
    """Continues a run from its checkpoint; `budget` may raise `episodes` or `steps`."""
    run_dir = Path(run_dir)
    ckpt = run_dir / "checkpoint.pt"
    if not ckpt.exists():
        raise FileNotFoundError(f"{ckpt}: no checkpoint to resume from")
    state = torch.load(ckpt, map_location="cpu", weights_only=False)
    config = config_from_dict(state["config"])
    if budget:
        config = dataclasses.replace(config, **budget)
    trainer = trainer_for(config, run_dir, progress)
    trainer.restore(state)
    # Episodes completed after the checkpoint stay in the log; numbering and step counts go on from the
    # last logged one, so nothing is lost or counted twice.
    last = _last_logged(run_dir / "episodes.csv")
    if last is not None and last[0] > trainer.episode:
        trainer.episode, trainer.env_steps = last
    return trainer.train()


def _last_logged(path: Path) -> tuple[int, int] | None:
    """(episode, env_steps) of the last complete row of an episode log."""
    if not path.exists():
        return None
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("seconds")]
    return (int(rows[-1]["episode"]), int(rows[-1]["env_steps"])) if rows else None


def config_from_dict(d: dict) -> TrainConfig:
    return TrainConfig(**{**d, "agent": agent_config_from_dict(d["agent"])})
