"""Running a training: fresh or resumed, locally or on Ray actors. Sits above the trainers so they need not
know each other."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from policy.checkpoint import read_checkpoint
from policy.config import TrainConfig, config_from_dict
from policy.episode_log import last_logged
from policy.train import Trainer
from scenes.atomic import write_json_atomic

DONE = "done.json"
"""Marks a run folder whose budget is spent (its checkpoint path inside)."""


def trainer_for(config: TrainConfig, run_dir: Path, progress: bool = True) -> Trainer:
    """The local trainer, or the Ray one when the config asks for actors."""
    if config.actors > 0:
        from policy.distributed import DistributedTrainer

        return DistributedTrainer(config, run_dir, progress)
    return Trainer(config, run_dir, progress)


def train(config: TrainConfig, run_dir: Path, progress: bool = True) -> Path:
    """Trains until the budget is spent; returns the checkpoint path."""
    return trainer_for(config, run_dir, progress).train()


def resume(run_dir: Path, progress: bool = True, **budget) -> Path:
    """Continues a run from its checkpoint; `budget` may raise `episodes` or `steps`."""
    run_dir = Path(run_dir)
    ckpt = run_dir / "checkpoint.pt"
    if not ckpt.exists():
        raise FileNotFoundError(f"{ckpt}: no checkpoint to resume from")
    state = read_checkpoint(ckpt)
    config = config_from_dict(state["config"])
    if budget:
        config = dataclasses.replace(config, **budget)
    trainer = trainer_for(config, run_dir, progress)
    trainer.restore(state)
    # Episodes completed after the checkpoint stay in the log; numbering and step counts go on from the
    # last logged one, so nothing is lost or counted twice.
    last = last_logged(run_dir / "episodes.csv")
    if last is not None and last[0] > trainer.episode:
        trainer.episode, trainer.env_steps = last
    return trainer.train()


class BudgetError(ValueError):
    """A finished run folder was asked for a smaller budget than it was trained with."""


def budget_of(config: TrainConfig) -> tuple[str, int]:
    """What ends the run: ("episodes", n) when an episode count is set, else ("steps", n)."""
    return ("episodes", config.episodes) if config.episodes > 0 else ("steps", config.steps)


def _finished_budget(run_dir: Path) -> tuple[str, int]:
    """The budget a finished folder was trained to: from its done marker, or (older markers) its config."""
    marker = json.loads((run_dir / DONE).read_text())
    if "budget" in marker:
        kind, n = marker["budget"]
        return str(kind), int(n)
    return budget_of(config_from_dict(json.loads((run_dir / "config.json").read_text())))


def finish_run(config: TrainConfig, run_dir: Path, progress: bool = True) -> Path:
    """Brings a run folder to the end of its budget: skipped when done, resumed from its checkpoint when
    interrupted or when the budget asked for is larger than the one it finished, else started; marks it done.
    Returns the checkpoint path. Grids and curricula use it so that running them again continues where they
    stopped. A finished folder asked for less than it was trained with is refused (BudgetError): its
    checkpoint is not the run asked for."""
    run_dir = Path(run_dir)
    wanted = budget_of(config)
    if (run_dir / DONE).exists():
        done = _finished_budget(run_dir)
        if done == wanted:
            return run_dir / "checkpoint.pt"
        if done[0] != wanted[0] or done[1] > wanted[1]:
            raise BudgetError(f"{run_dir}: finished with a budget of {done[1]} {done[0]}; asked for "
                              f"{wanted[1]} {wanted[0]}. Use another folder.")
        (run_dir / DONE).unlink()  # a larger budget: the run goes on from its checkpoint
    if (run_dir / "checkpoint.pt").exists():
        ckpt = resume(run_dir, progress=progress, episodes=config.episodes, steps=config.steps)
    else:
        ckpt = train(config, run_dir, progress=progress)
    clock = {k: v for k, v in read_checkpoint(ckpt).items() if k in ("train_seconds", "timed_from_step")}
    write_json_atomic(run_dir / DONE, {"checkpoint": str(ckpt), "budget": list(wanted), **clock})
    return ckpt


def training_minutes(run_dir: Path) -> tuple[float | None, int]:
    """(minutes a finished run trained, over all its sessions; the env step its timing starts at: 0 when it
    covers the whole run). None when its done marker predates the clock."""
    marker = json.loads((Path(run_dir) / DONE).read_text())
    if "train_seconds" not in marker:
        return None, 0
    return round(marker["train_seconds"] / 60, 1), int(marker.get("timed_from_step", 0))
