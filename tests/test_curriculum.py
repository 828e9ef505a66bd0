"""The paper's curriculum as one command: stages in order, weights carried over, randomisation on, resumable."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import pytest
import torch

from policy.config import make_config
from policy.curriculum import CurriculumConfig, CurriculumError, Stage, parse_stages, run_curriculum

# learning_starts above what stage 2 collects: stage 2 makes no update, so its weights are stage 1's exactly.
TINY = dict(family_count=2, learning_starts=40, replay_capacity=500, checkpoint_every=1, max_steps=25,
            randomize=True, sensor="realsense")


def episodes_logged(run_dir) -> int:
    with open(run_dir / "episodes.csv", newline="") as f:
        return len(list(csv.DictReader(f)))


def test_stages_run_in_order_each_starting_from_the_weights_the_last_one_ended_with(tmp_path):
    config = CurriculumConfig(stages=(Stage("open_few", 3), Stage("cafe", 1)),
                              train=make_config(algo="d3qn", **TINY), eval_episodes=1)
    summary = run_curriculum(config, tmp_path, progress=False)
    first, second = tmp_path / "1_open_few", tmp_path / "2_cafe"
    assert [s["scenes"] for s in summary["stages"]] == ["open_few", "cafe"]
    assert episodes_logged(first) == 3 and episodes_logged(second) == 1
    one, two = (torch.load(d / "checkpoint.pt", weights_only=False) for d in (first, second))
    assert one["agent"]["updates"] > 0 and two["agent"]["updates"] == 0
    for name, weights in one["agent"]["online"].items():
        assert torch.equal(weights, two["agent"]["online"][name]), name
    assert two["config"]["init_from"] == str(first / "checkpoint.pt")
    assert two["config"]["env"]["randomize"] and two["config"]["scenes"] == "cafe"
    # Each stage is evaluated on held-out scenes of its family, and the report draws every stage.
    stages = json.loads((tmp_path / "curriculum.json").read_text())["stages"]
    assert all(0 <= s["held_out"]["success_rate"] <= 1 for s in stages)
    assert all(s["train_minutes"] is not None and "train_minutes_from_step" not in s for s in stages)  # each timed
    assert json.loads((second / "eval.json").read_text())["config"]["scene_seed"] == 1000
    assert (tmp_path / "report" / "report.html").exists()


def test_a_stage_that_validates_hands_on_its_best_checkpoint(tmp_path):
    config = CurriculumConfig(stages=(Stage("open_few", 3), Stage("open_few", 1)), eval_episodes=1,
                              train=make_config(algo="d3qn", validate_every=20, validate_episodes=1, **TINY))
    summary = run_curriculum(config, tmp_path, progress=False)
    first, second = tmp_path / "1_open_few", tmp_path / "2_open_few"
    assert summary["stages"][0]["checkpoint"] == str(first / "best.pt")
    assert summary["stages"][0]["last_checkpoint"] == str(first / "checkpoint.pt")
    two = torch.load(second / "checkpoint.pt", weights_only=False)
    assert two["config"]["init_from"] == str(first / "best.pt")
    best = torch.load(first / "best.pt", weights_only=False)["agent"]["online"]
    for name, weights in best.items():  # stage 2 makes no update: its weights are stage 1's best exactly
        assert torch.equal(weights, two["agent"]["online"][name]), name
    assert json.loads((first / "eval.json").read_text())["checkpoint"] == str(first / "best.pt")


def test_running_it_again_continues_and_a_folder_keeps_its_own_curriculum(tmp_path):
    config = CurriculumConfig(stages=(Stage("open_few", 2), Stage("open_few", 1)),
                              train=make_config(algo="dqn", **TINY), eval_episodes=0)
    run_curriculum(config, tmp_path, progress=False)
    before = (tmp_path / "2_open_few" / "checkpoint.pt").stat().st_mtime_ns
    run_curriculum(config, tmp_path, progress=False)  # all done: nothing retrains
    assert (tmp_path / "2_open_few" / "checkpoint.pt").stat().st_mtime_ns == before
    assert episodes_logged(tmp_path / "1_open_few") == 2
    other = CurriculumConfig(stages=(Stage("open_few", 5),), train=config.train, eval_episodes=0)
    with pytest.raises(CurriculumError, match="holds a different curriculum"):
        run_curriculum(other, tmp_path, progress=False)


def test_stage_lists_parse_and_bad_ones_are_named():
    assert parse_stages("open_many:1500,office:150,cafe:150") == (
        Stage("open_many", 1500), Stage("office", 150), Stage("cafe", 150))
    assert parse_stages("scenes/my:set:7") == (Stage("scenes/my:set", 7),)
    for bad in ("open_many", "open_many:0", "office:ten", ":5"):
        with pytest.raises(CurriculumError, match="SCENES:EPISODES"):
            parse_stages(bad)


def test_twin_curriculum_defaults_to_the_paper_schedule_with_randomisation_and_rejects_bad_stages(tmp_path):
    from twin.cli import build_parser

    args = build_parser().parse_args(["curriculum"])
    assert (args.stages, args.sensor, args.randomize) == ("open_many:1500,office:150,cafe:150", "realsense", True)
    bad = subprocess.run([sys.executable, "-m", "twin.cli", "curriculum", "--stages", "office:lots", "--out",
                          str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 2 and "office:lots" in bad.stderr and "Traceback" not in bad.stderr
