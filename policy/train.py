"""The training loop: episodes over a set of scenes, replay, learning, logs and checkpoints.

A run folder holds: config.json (the full TrainConfig), versions.json (libraries, git commit),
episodes.csv (one row per completed episode), tb/ (TensorBoard events), checkpoint.pt (atomic, with the
policy's ObservationContract). policy.run starts, resumes or distributes a run.

The twins run as a Gymnasium vector env (`envs` of them; more than one run in their own processes)
with next-step autoreset: the step that returns a reset observation is not a transition, so the
replay starts a new episode there instead. Each env has its own replay lane. With a teacher
(TrainConfig.teacher) each env is wrapped in policy.teacher.TeacherLabels and every stored frame carries
the teacher's action in the state it ends. An episode still running
when the budget ends is not logged.

Resume (`policy.run.resume(run_dir)`) restores the agent (networks, optimiser, its generators and step counts)
and the trainer's generator and counters from checkpoint.pt, and keeps every logged episode: episodes
completed after the last checkpoint stay in the log and numbering continues after them. Ctrl-C also saves
the replay memory beside the checkpoint (replay.npz, about 41 kB a frame), and resume takes it back, so
learning goes on at once from the same memory. Without it (a run killed harder, or a finished one given a
larger budget) the replay refills and learning waits `learning_starts` new steps. Resume does not restore
the envs' episodes in progress (they restart, reseeded from the seed and the episode count), nor, after a
hard kill, the learning since the last checkpoint, so a resumed run is a faithful continuation, not a
bit-identical one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from policy.agent import Agent
from policy.checkpoint import (
    CheckpointError,
    acting_weights,
    contract_of,
    load_online_weights,
    read_checkpoint,
    save_checkpoint,
)
from policy.config import TrainConfig
from policy.env_setup import load_scenes
from policy.episode_log import LEARNING_FIELDS, CsvLog
from policy.provenance import library_versions
from policy.replay import NO_LABEL, ParallelReplay
from policy.teacher import LABEL_KEY, SAFE_KEY, WithTeacher
from policy.validation import Validator
from scenes.atomic import write_json_atomic
from twin import interrupts
from twin.multi_scene import make_vector_env, seeds_for

log = logging.getLogger(__name__)

REPLAY_FILE = "replay.npz"
"""An interrupted run's replay memory, beside its checkpoint; resume takes it back (a finished run has none)."""


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during training, after the checkpoint of where it stood was written."""

    def __init__(self, checkpoint: Path, episode: int, env_steps: int):
        super().__init__(f"interrupted at episode {episode}, {env_steps} env steps; checkpoint {checkpoint} "
                         f"(continue with --resume {checkpoint.parent})")
        self.checkpoint, self.episode, self.env_steps = checkpoint, episode, env_steps


class Trainer:
    """Runs the envs, fills the replay, learns, logs; one instance per run folder."""

    def __init__(self, config: TrainConfig, run_dir: Path, progress: bool = True):
        self.config, self.run_dir, self.progress = config, Path(run_dir), progress
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.scenes = load_scenes(config.scenes, config.seed, config.family_count)
        self.env_config = config.env.env_config()
        self.contract = self.env_config.contract()
        # The network normalises depth by the range the observation is clipped to.
        network = dataclasses.replace(config.agent.network, max_depth=self.contract.max_depth)
        self.agent_config = dataclasses.replace(config.agent, network=network)
        obs_shape, n_actions, lanes = self._open_envs()
        self.agent = Agent(self.agent_config, n_actions, seed=config.seed, frames=obs_shape[0],
                           image_hw=obs_shape[1:], command_inputs=self.contract.command_inputs)
        self.replay = ParallelReplay(config.replay_capacity, lanes, obs_shape[1:], obs_shape[0],
                                     alpha=config.agent.priority_alpha, commands=self.contract.command,
                                     safe_actions=n_actions if config.agent.learns_from_verdicts else 0)
        self.rng = np.random.default_rng([config.seed, 1])
        self.episode = 0
        self.env_steps = 0
        self.learning_from = config.learning_starts  # env step after which updates are due (start_schedule)
        self.clock = TrainingClock()
        self.losses: list[float] = []
        self.q_means: list[float] = []
        self.agreements: list[float] = []  # with the teacher, per update (nan without one)
        self.safety_accuracies: list[float] = []  # of the safety head against the teacher, per update (nan: none)
        if config.init_from:
            self._init_from(Path(config.init_from))

    def _init_from(self, path: Path) -> None:
        """Starts from the weights another run's policy acts with; its observation must be this run's (stack,
        size, actions)."""
        state = read_checkpoint(path, self.agent.device)
        theirs, ours = contract_of(state, path), self.contract
        for name in ("frames", "size", "actions", "max_depth", "command"):
            if getattr(theirs, name) != getattr(ours, name):
                raise CheckpointError(f"{path}: --init-from was trained with {name} {getattr(theirs, name)}, this "
                                      f"run uses {getattr(ours, name)}")
        load_online_weights(self.agent.online, acting_weights(state["agent"]))
        self.agent.copy_online_weights()

    def _open_envs(self) -> tuple[tuple[int, ...], int, int]:
        """Starts the experience source; returns (observation shape, actions, replay lanes)."""
        c = self.config
        if c.learner_threads:
            import torch

            torch.set_num_threads(c.learner_threads)
        self.envs = make_vector_env(self.scenes, self.env_config, c.envs, in_workers=c.overlap,
                                    render_threads=1 if c.overlap or c.envs > 1 else 0,
                                    wrapper=WithTeacher(c.teacher, c.teacher_memory) if c.teacher else None)
        return self.envs.single_observation_space.shape, int(self.envs.single_action_space.n), self.config.envs

    def _close_envs(self) -> None:
        # After Ctrl-C the env workers may be gone already; closing must not hide the interrupt.
        with contextlib.suppress(Exception):
            self.envs.close()

    def progress_fields(self) -> dict:
        """Extra live figures for the progress bar."""
        return {}

    # --- state ------------------------------------------------------------------------------------
    def state(self) -> dict:
        return {"agent": self.agent.state_dict(), "episode": self.episode, "env_steps": self.env_steps,
                "rng": self.rng.bit_generator.state, "config": dataclasses.asdict(self.config),
                "contract": self.contract.to_dict(), **self.clock.state()}

    def restore(self, state: dict) -> None:
        """Takes back a checkpoint's state, and the replay memory saved beside it when the run was interrupted."""
        self.agent.load_state_dict(state["agent"])
        self.episode, self.env_steps = int(state["episode"]), int(state["env_steps"])
        self.rng.bit_generator.state = state["rng"]
        self.clock = TrainingClock.restored(state, self.env_steps)
        self._restore_replay()

    def _restore_replay(self) -> None:
        path = self.run_dir / REPLAY_FILE
        if not path.exists():
            log.info("%s: no replay memory saved with the checkpoint; it refills, and learning waits %d steps",
                     self.run_dir, self.config.learning_starts)
            return
        try:
            self.replay.load(path, self.env_steps)
        except (ValueError, OSError, KeyError) as e:  # KeyError: an npz that lacks a field
            log.warning("%s: replay memory not restored (%s); it refills, and learning waits %d steps", path, e,
                        self.config.learning_starts)
            return
        log.info("%s: replay memory restored, %d transitions", path, len(self.replay))

    def write_metadata(self) -> None:
        write_json_atomic(self.run_dir / "config.json", dataclasses.asdict(self.config))
        write_json_atomic(self.run_dir / "versions.json", library_versions())

    # --- loop -------------------------------------------------------------------------------------
    def done(self) -> bool:
        c = self.config
        return self.episode >= c.episodes if c.episodes > 0 else self.env_steps >= c.steps

    def updates_due(self) -> int:
        """Learning steps the schedule asks for by now: `updates_per_step` per `train_every` env steps after
        `learning_from`."""
        c = self.config
        return max(0, self.env_steps - self.learning_from) // c.train_every * c.updates_per_step

    def start_schedule(self) -> int:
        """Where learning starts, called as the envs start; returns the updates due now. An empty replay (a
        new run, or one resumed without its replay memory) fills for learning_starts steps first: learning
        at once would fit its first few transitions, drawn again and again."""
        if len(self.replay) == 0:
            self.learning_from = self.env_steps + self.config.learning_starts
        return self.updates_due()

    def learn(self, updates_done: int, after_update=None) -> int:
        """Takes the learning steps due since `updates_done` (however many envs stepped); returns the new
        count. `after_update(count)` runs after each (the distributed learner broadcasts weights there)."""
        while self.updates_due() > updates_done:
            a = self.config.agent
            batch = self.replay.sample(a.batch_size, self.rng, a.n_step, a.gamma, self.agent.priority_beta())
            self.losses.append(self.agent.update(batch))
            if self.agent.last_td_errors is not None:
                self.replay.update_priorities(batch, self.agent.last_td_errors)
            self.q_means.append(self.agent.last_q_mean)
            self.agreements.append(self.agent.last_teacher_agreement)
            self.safety_accuracies.append(self.agent.last_safety_accuracy)
            updates_done += 1
            if after_update is not None:
                after_update(updates_done)
        return updates_done

    def episodes(self):
        """Steps all envs until the budget is spent; yields each completed episode's log row."""
        c, n = self.config, self.config.envs
        obs, info = self.envs.reset(seed=seeds_for(c.seed * 100_003 + self.episode, n))
        commands = self._commands(info)
        for i in range(n):
            self.replay.lanes[i].add_first(obs[i, -1], command=_row(commands, i), **_teacher(info, i))
        reward, length, distance = np.zeros(n), np.zeros(n, int), np.zeros(n)
        started = np.full(n, time.perf_counter())
        resetting = np.zeros(n, bool)  # the next step of this env is Gymnasium's autoreset step
        updates_done = self.start_schedule()
        while not self.done():
            interrupts.check()
            actions = self._teacher_overrides(self.agent.act_batch(obs, commands=commands), info)
            if c.overlap:  # the twins step in their processes while this one learns
                self.envs.step_async(actions)
                updates_done = self.learn(updates_done)
                obs, rewards, terminated, truncated, info = self.envs.step_wait()
            else:
                obs, rewards, terminated, truncated, info = self.envs.step(actions)
            commands = self._commands(info)
            for i in range(n):
                if resetting[i]:  # obs[i] is a new episode's first frame, not the result of actions[i]
                    self.replay.lanes[i].add_first(obs[i, -1], command=_row(commands, i), **_teacher(info, i))
                    resetting[i] = False
                    reward[i], length[i], distance[i], started[i] = 0.0, 0, 0.0, time.perf_counter()
                    continue
                self.replay.lanes[i].add(int(actions[i]), float(rewards[i]), bool(terminated[i]), obs[i, -1],
                                         command=_row(commands, i), **_teacher(info, i))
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
                        break
            if not c.overlap:  # overlapped, the next step's wait does this step's learning
                updates_done = self.learn(updates_done)
        self.learn(updates_done)  # what is still due when the budget ends

    def _commands(self, info: dict) -> np.ndarray | None:
        """(envs, 2) commands in force that the envs report, as the policy sees them (None: it sees none)."""
        if not self.contract.command:
            return None
        return np.stack([self.contract.command_vector(*command) for command in info["command"]])

    def teacher_drive_share(self) -> float:
        """The share of steps the teacher drives now: TrainConfig.teacher_drive, falling linearly to 0 at half
        the budget."""
        c = self.config
        done = self.episode / c.episodes if c.episodes > 0 else self.env_steps / c.steps
        return c.teacher_drive * max(0.0, 1.0 - 2.0 * done)

    def _teacher_overrides(self, actions: np.ndarray, info: dict) -> np.ndarray:
        """`actions` with the teacher's in the steps it drives (none without teacher_drive)."""
        share = self.teacher_drive_share()
        if share <= 0:
            return actions
        labels = np.asarray(info[LABEL_KEY], dtype=actions.dtype)
        drives = (self.rng.random(len(actions)) < share) & (labels != NO_LABEL)
        return np.where(drives, labels, actions)

    def _validate(self, validator: Validator, writer) -> None:
        row = validator.validate(self.agent, self.env_steps, self.episode, self.state)
        for key in ("success_rate", "reward_mean"):
            writer.add_scalar(f"validation/{key}", row[key], self.episode)
        log.info("validation at %d env steps: success %.0f%%, reward %.1f%s", self.env_steps,
                 100 * row["success_rate"], row["reward_mean"], " (best so far: best.pt)" if row["best"] else "")

    def train(self) -> Path:
        """Runs until the budget is spent; returns the final checkpoint path. Ctrl-C stops it cleanly: the
        envs close, a checkpoint of where it stood is written (`--resume` continues from it), and
        TrainingInterrupted carries its path."""
        from torch.utils.tensorboard import SummaryWriter

        self.write_metadata()
        writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=self.episode + 1 if self.episode else None)
        total = self.config.episodes or self.config.steps
        bar = tqdm(total=total, initial=self.episode if self.config.episodes else self.env_steps,
                   unit="ep" if self.config.episodes else "step", desc=f"train {self.config.algo}",
                   disable=not self.progress)
        recent: list[dict] = []
        ckpt = self.run_dir / "checkpoint.pt"
        validator = Validator(self.config, self.contract, self.run_dir)
        t_start, steps_start, shown = time.perf_counter(), self.env_steps, self.env_steps
        self.clock.start()
        try:
            with CsvLog(self.run_dir / "episodes.csv") as episode_log, \
                    CsvLog(self.run_dir / "learning.csv", LEARNING_FIELDS) as learning:
                logged_updates = len(self.losses)
                for row in self.episodes():
                    episode_log.write(row)
                    if len(self.losses) > logged_updates:
                        learning.write({"episode": row["episode"], "env_steps": row["env_steps"],
                                        "updates": self.agent.updates,
                                        "loss": round(float(np.mean(self.losses[logged_updates:])), 6),
                                        "q_mean": round(float(np.mean(self.q_means[logged_updates:])), 6),
                                        **_mean_seen("teacher_agreement", self.agreements[logged_updates:]),
                                        **_mean_seen("safety_accuracy", self.safety_accuracies[logged_updates:])})
                        logged_updates = len(self.losses)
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
                    if validator.due(self.env_steps):
                        self._validate(validator, writer)
            bar.update((self.episode if self.config.episodes else self.env_steps) - bar.n)  # the bar ends at its total
            save_checkpoint(ckpt, self.state())
            (self.run_dir / REPLAY_FILE).unlink(missing_ok=True)  # a finished run resumes from nothing in it
            if validator.due_at_end(self.env_steps):  # the last checkpoint is judged too
                self._validate(validator, writer)
        except KeyboardInterrupt:
            save_checkpoint(ckpt, self.state())  # first: a second Ctrl-C during the longer replay write loses only that
            self.replay.save(self.run_dir / REPLAY_FILE, self.env_steps)
            raise TrainingInterrupted(ckpt, self.episode, self.env_steps) from None
        finally:
            writer.close()
            bar.close()
            self._close_envs()
        if self.agent.updates == 0:
            log.warning("no learning updates were made: learning_starts (%d) was never passed in %d env steps; the "
                        "checkpoint holds the initial weights", self.config.learning_starts, self.env_steps)
        elif not self.losses:
            log.warning("this session made no learning updates: its replay refilled from empty and the budget "
                        "ended before %d new steps (learning_starts); the weights are the resumed checkpoint's",
                        self.config.learning_starts)
        return ckpt


class TrainingClock:
    """Wall-clock seconds a run has trained, carried in its checkpoint so a resumed run counts its earlier
    sessions too. A checkpoint written before the clock existed starts it at the step it resumes from
    (`timed_from_step`), so a partial figure is never taken for the whole. A run killed without Ctrl-C loses
    only the time since its last checkpoint."""

    def __init__(self, seconds: float = 0.0, timed_from_step: int = 0):
        self.before, self.timed_from_step = seconds, timed_from_step
        self.started: float | None = None

    @classmethod
    def restored(cls, state: dict, env_steps: int) -> TrainingClock:
        if "train_seconds" not in state:
            return cls(0.0, env_steps)
        return cls(float(state["train_seconds"]), int(state.get("timed_from_step", 0)))

    def start(self) -> None:
        self.started = time.perf_counter()

    def seconds(self) -> float:
        return self.before + (time.perf_counter() - self.started if self.started is not None else 0.0)

    def state(self) -> dict:
        return {"train_seconds": round(self.seconds(), 3), "timed_from_step": self.timed_from_step}


def _mean_seen(column: str, values: list[float]) -> dict:
    """learning.csv's `column` (teacher_agreement, safety_accuracy) over some updates: blank where no update
    saw a label."""
    seen = [v for v in values if not np.isnan(v)]
    return {column: round(float(np.mean(seen)), 4)} if seen else {}


def _row(values: np.ndarray | None, i: int) -> np.ndarray | None:
    return None if values is None else values[i]


def _teacher(info: dict, i: int) -> dict:
    """FrameReplay's `label` (the teacher's action, NO_LABEL without a teacher) and `safe` (its per-action safety
    verdicts, None) for env i's newest observation."""
    labels, safe = info.get(LABEL_KEY), info.get(SAFE_KEY)
    return {"label": NO_LABEL if labels is None else int(labels[i]),
            "safe": None if safe is None else np.asarray(safe[i], bool)}
