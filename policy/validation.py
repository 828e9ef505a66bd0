"""Validation during training: every `validate_every` env steps the greedy policy drives the validation scenes,
and the best one so far is kept as best.pt.

A greedy DQN policy can swing a lot from one checkpoint to the next (bench/ablations.py: one seed of the
recommended preset went 70 % -> 85 % -> 55 % success at 15k, 30k and 45k steps), so the last checkpoint is a
lottery ticket. The validation scenes come from their own scene seed: the held-out scenes that report a
policy's figures stay unseen by the choice. Each validation drives the same episodes (same scenes, same episode
seeds), so two validations differ only by the weights.

validation.csv has one row per validation; best.pt is a full checkpoint (it resumes, exports and evaluates
like checkpoint.pt). A resumed run reads its best score back from validation.csv.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from policy.agent import Agent
from policy.checkpoint import save_checkpoint
from policy.config import TrainConfig
from policy.episode_log import CsvLog, read_log
from policy.evaluate import EvalConfig, evaluate_agent
from scenes.contract import ObservationContract

VALIDATION_FIELDS = ["env_steps", "episode", "updates", "success_rate", "reward_mean", "collisions_per_100m",
                     "mean_distance_before_end_m", "best"]
"""The columns of validation.csv."""

BEST = "best.pt"
"""The run folder's best validated checkpoint."""


def chosen_checkpoint(run_dir: Path) -> Path:
    """The checkpoint that stands for a run: best.pt when it validated, else its last checkpoint."""
    run_dir = Path(run_dir)
    return run_dir / BEST if (run_dir / BEST).exists() else run_dir / "checkpoint.pt"


def score(row: dict) -> tuple[float, float]:
    """What "better" means: more successes, then more reward (how far and how fast it drove)."""
    return float(row["success_rate"]), float(row["reward_mean"])


class Validator:
    """Decides when a validation is due, runs it, logs it, and keeps the best checkpoint."""

    def __init__(self, config: TrainConfig, contract: ObservationContract, run_dir: Path):
        self.every, self.learning_starts = config.validate_every, config.learning_starts
        self.eval_config = EvalConfig(scenes=config.scenes, scene_seed=config.validate_scene_seed,
                                      family_count=config.family_count, episodes=config.validate_episodes,
                                      env=config.env, seed=0)
        self.contract = contract
        self.log_path, self.best_path = run_dir / "validation.csv", run_dir / BEST
        rows = read_log(self.log_path)
        self.best = max((score(r) for r in rows), default=None)
        self.last_step = max((int(r["env_steps"]) for r in rows), default=0)

    def due(self, env_steps: int) -> bool:
        """Whether a validation point was passed since the last validation, once learning has begun."""
        return (self.every > 0 and env_steps > self.learning_starts
                and env_steps // self.every > self.last_step // self.every)

    def due_at_end(self, env_steps: int) -> bool:
        """Whether the run's last weights still need judging: it validates, and not at these steps yet."""
        return self.every > 0 and self.last_step < env_steps

    def validate(self, agent: Agent, env_steps: int, episode: int, state: Callable[[], dict]) -> dict:
        """Drives the validation episodes with the agent's greedy policy; writes best.pt (from `state()`)
        when it beats every earlier validation. Returns the logged row."""
        summary = evaluate_agent(agent, self.contract, self.eval_config, progress=False)
        row = {"env_steps": env_steps, "episode": episode, "updates": agent.updates,
               **{k: round(float(summary[k]), 4) for k in VALIDATION_FIELDS[3:-1]}}
        better = self.best is None or score(row) > self.best
        if better:
            save_checkpoint(self.best_path, state())
            self.best = score(row)
        row["best"] = int(better)
        with CsvLog(self.log_path, VALIDATION_FIELDS) as log:
            log.write(row)
        self.last_step = env_steps
        return row
