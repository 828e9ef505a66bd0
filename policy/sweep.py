"""`twin sweep CONFIG`: a grid of training runs (algorithms x scene sets x seeds) as plain Ray tasks.

Every trial writes a normal run folder (OUT/<algo>_<scenes>_s<seed>) and marks it done with done.json.
Running the sweep again skips finished trials and resumes interrupted ones from their checkpoints.
Afterwards `twin report` runs over all of them: the paper's tables, boxplots and curves for the grid.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from policy.config import TRAIN_FIELDS, TrainConfig, make_config


class SweepConfigError(ValueError):
    """A sweep file that cannot be run; names the file and the field."""


@dataclass(frozen=True)
class SweepConfig:
    """A grid of training runs."""

    algos: tuple[str, ...] = ("lnd3qn", "d3qn")
    """Algorithms."""
    scenes: tuple[str, ...] = ("open_few",)
    """Scene arguments (built-in, folder or family), one axis of the grid."""
    seeds: tuple[int, ...] = (0,)
    """Seeds."""
    steps: int = 10_000
    """Environment steps per trial."""
    out: str = "runs/sweep"
    """Where the run folders and the report go."""
    train: dict = field(default_factory=dict)
    """Further TrainConfig fields for every trial (e.g. learning_starts, max_steps)."""
    agent: dict = field(default_factory=dict)
    """AgentConfig overrides for every trial (e.g. tau)."""
    cpus_per_trial: float = 1.0
    """Ray CPUs each trial reserves."""


def load_sweep(path: Path | str) -> SweepConfig:
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise SweepConfigError(f"{path}: cannot read ({e})") from None
    if not isinstance(doc, dict):
        raise SweepConfigError(f"{path}: expected a mapping of sweep fields")
    known = set(SweepConfig.__dataclass_fields__)
    for key in doc:
        if key not in known:
            raise SweepConfigError(f"{path}: {key}: unknown field; known: {sorted(known)}")
    try:
        cfg = SweepConfig(**{k: tuple(v) if k in ("algos", "scenes", "seeds") else v for k, v in doc.items()})
    except TypeError as e:
        raise SweepConfigError(f"{path}: {e}") from None
    for name in ("algos", "scenes", "seeds"):
        if not getattr(cfg, name):
            raise SweepConfigError(f"{path}: {name}: needs at least one value")
    bad = set(cfg.train) - set(TRAIN_FIELDS)
    if bad:
        raise SweepConfigError(f"{path}: train.{sorted(bad)[0]}: not a TrainConfig field")
    return cfg


def trials(cfg: SweepConfig) -> list[tuple[str, TrainConfig]]:
    """(run folder name, config) of every trial in the grid."""
    out = []
    for algo, scenes, seed in itertools.product(cfg.algos, cfg.scenes, cfg.seeds):
        name = f"{algo}_{Path(scenes).name}_s{seed}"
        config = make_config(algo=algo, scenes=scenes, seed=seed, steps=cfg.steps, agent_overrides=dict(cfg.agent),
                             **cfg.train)
        out.append((name, config))
    return out


def run_trial(config: TrainConfig, run_dir: Path) -> str:
    """Trains (or resumes) one trial; returns its checkpoint path."""
    from policy.run import finish_run

    return str(finish_run(config, run_dir, progress=False))


def run_sweep(cfg: SweepConfig, address: str = "local", progress: bool = True) -> Path:
    """Runs the unfinished trials on Ray, then the report over all; returns the report page."""
    from tqdm import tqdm

    from policy.report import report
    from policy.run import DONE
    from scenes.ray_cluster import connect

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    grid = trials(cfg)
    todo = [(name, c) for name, c in grid if not (out / name / DONE).exists()]
    if todo:
        ray = connect(address)
        remote = ray.remote(num_cpus=cfg.cpus_per_trial)(run_trial)
        pending = {remote.remote(c, out / name): name for name, c in todo}
        with tqdm(total=len(grid), initial=len(grid) - len(todo), unit="trial", desc="sweep",
                  disable=not progress) as bar:
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                ray.get(done[0])  # a failed trial raises here, naming itself in Ray's error
                bar.set_postfix_str(pending.pop(done[0]))
                bar.update(1)
    return report([out / name for name, _ in grid], out / "report")
