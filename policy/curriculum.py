"""The paper's curriculum as one run: env 1 (open), then env 2 (office, narrow corridors), then env 3 (cafe with
walking persons), each stage starting from the weights the stage before ended with.

Each stage is a normal run folder (OUT/<n>_<scenes>) with its own log, checkpoint and report; OUT/curriculum.json
lists the stages with their checkpoints and held-out evaluation, and OUT/report/ draws them side by side.
Running the same command again continues: finished stages are skipped, an interrupted one resumes from its
checkpoint. What carries over is the network; the replay memory starts empty in each stage (the paper keeps
no replay across environments either) and `learning_starts` steps are collected before its updates begin.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from policy.config import TrainConfig
from policy.env_setup import EnvSetup
from scenes.atomic import write_json_atomic


class CurriculumError(ValueError):
    """A curriculum that cannot run (a bad stage list, or a folder that holds another curriculum)."""


@dataclass(frozen=True)
class Stage:
    """One stage: where it trains and for how long."""

    scenes: str
    """Built-in scene, file, folder or generator family."""
    episodes: int
    """Episodes of this stage."""

    @property
    def name(self) -> str:
        return Path(self.scenes).name


PAPER_STAGES = (Stage("open_many", 1500), Stage("office", 150), Stage("cafe", 150))
"""The paper's schedule: 1,500 episodes in env 1, then 150 in each of env 2 and env 3."""


def parse_stages(text: str) -> tuple[Stage, ...]:
    """'open_many:1500,office:150,cafe:150' -> stages."""
    stages = []
    for item in (s.strip() for s in text.split(",")):
        scenes, sep, episodes = item.rpartition(":")
        if not sep or not scenes or not episodes.isdigit() or int(episodes) < 1:
            raise CurriculumError(f"--stages: {item!r} is not SCENES:EPISODES with EPISODES >= 1 "
                                  f"(e.g. open_many:1500,office:150,cafe:150)")
        stages.append(Stage(scenes, int(episodes)))
    return tuple(stages)


@dataclass(frozen=True)
class CurriculumConfig:
    """A curriculum: the stages and the training every stage shares."""

    stages: tuple[Stage, ...] = PAPER_STAGES
    """Where and how long each stage trains, in order."""
    train: TrainConfig = field(default_factory=lambda: TrainConfig(env=EnvSetup(randomize=True, sensor="realsense")))
    """The algorithm, agent and env of every stage (its scenes, budget and init_from are the stage's)."""
    eval_episodes: int = 20
    """Held-out episodes evaluating each stage's checkpoint on its own family (0 = none)."""
    eval_scene_seed: int = 1000
    """Scene seed of those held-out scenes (training uses the run's seed)."""

    def __post_init__(self) -> None:
        if not self.stages:
            raise CurriculumError("a curriculum needs at least one stage")
        if self.eval_episodes < 0:
            raise CurriculumError(f"eval_episodes must be >= 0, got {self.eval_episodes}")

    def stage_config(self, index: int, init_from: str) -> TrainConfig:
        stage = self.stages[index]
        return dataclasses.replace(self.train, scenes=stage.scenes, episodes=stage.episodes, init_from=init_from)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def stage_dir(out: Path, index: int, stage: Stage) -> Path:
    return out / f"{index + 1}_{stage.name}"


def check_folder(config: CurriculumConfig, out: Path) -> None:
    """A folder continues only the curriculum it was started with."""
    path = out / "curriculum_config.json"
    if path.exists():
        theirs = json.loads(path.read_text())
        if theirs != json.loads(json.dumps(config.to_dict())):
            raise CurriculumError(f"{out}: holds a different curriculum ({path}); give another --out, or the "
                                  f"same options to continue it")
    else:
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(path, config.to_dict())


def run_curriculum(config: CurriculumConfig, out: Path, progress: bool = True) -> dict:
    """Trains the stages in order (or continues them), evaluates each on held-out scenes of its family, writes
    OUT/curriculum.json and OUT/report/; returns the curriculum summary."""
    from policy.evaluate import EvalConfig, evaluate, headline, write_summary
    from policy.report import report
    from policy.run import finish_run, training_minutes
    from policy.validation import chosen_checkpoint

    out = Path(out)
    check_folder(config, out)
    summary: dict = {"stages": [], "config": config.to_dict()}
    init_from = config.train.init_from
    for i, stage in enumerate(config.stages):
        run_dir = stage_dir(out, i, stage)
        if progress:
            print(f"stage {i + 1}/{len(config.stages)}: {stage.episodes} episodes in {stage.scenes} -> {run_dir}",
                  flush=True)
        last = finish_run(config.stage_config(i, init_from), run_dir, progress)
        ckpt = chosen_checkpoint(run_dir)  # a stage that validated hands on (and is judged by) its best.pt
        row = {"stage": i + 1, "scenes": stage.scenes, "episodes": stage.episodes, "run": str(run_dir),
               "checkpoint": str(ckpt), "init_from": init_from or None,
               **({"last_checkpoint": str(last)} if ckpt != last else {})}
        row["train_minutes"], timed_from = training_minutes(run_dir)
        if timed_from:
            row["train_minutes_from_step"] = timed_from
        if config.eval_episodes:
            evaluation = run_dir / "eval.json"
            if not evaluation.exists():
                env = dataclasses.replace(config.train.env, randomize=False)
                result = evaluate(ckpt, EvalConfig(scenes=stage.scenes, scene_seed=config.eval_scene_seed,
                                                   episodes=config.eval_episodes, env=env), progress=progress)
                write_summary(result, evaluation)
            row["held_out"] = headline(json.loads(evaluation.read_text()))
        summary["stages"].append(row)
        write_json_atomic(out / "curriculum.json", summary)
        init_from = str(ckpt)
    summary["report"] = str(report([stage_dir(out, i, s) for i, s in enumerate(config.stages)], out / "report"))
    write_json_atomic(out / "curriculum.json", summary)
    return summary


def stage_table(summary: dict) -> str:
    """Markdown: one row per stage with its held-out figures."""
    rows = ["| stage | scenes | episodes | held-out success | collisions / 100 m | m per episode |",
            "|---|---|---|---|---|---|"]
    for s in summary["stages"]:
        h = s.get("held_out")
        cells = (f"{h['success_rate']:.0%} | {h['collisions_per_100m']:.1f} | {h['mean_distance_before_end_m']:.1f}"
                 if h else "- | - | -")
        rows.append(f"| {s['stage']} | {s['scenes']} | {s['episodes']} | {cells} |")
    return "\n".join(rows)
