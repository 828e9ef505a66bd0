"""Several checkpoints as one policy (`load_ensemble`, `twin eval A B C`): it acts on the mean of its members'
Q-values, every consumer (scene evaluation, a recording) takes it, and members that do not see the same
observation are refused by name."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from policy.checkpoint import CheckpointError, load_ensemble, load_policy
from policy.config import make_config
from policy.run import train

TINY = dict(scenes="real_a_two_boxes_wall", steps=30, learning_starts=10**6, replay_capacity=500, max_steps=15)


@pytest.fixture(scope="module")
def members(tmp_path_factory):
    """Two checkpoints of one variant, seeds 0 and 1 (untrained: their weights differ by seed alone)."""
    return [train(make_config(algo="lnd3qn", seed=seed, **TINY), tmp_path_factory.mktemp(f"seed{seed}"),
                  progress=False) for seed in (0, 1)]


def observations(n: int = 8) -> np.ndarray:
    return np.random.default_rng(3).uniform(0.3, 8.0, (n, 4, 128, 160)).astype(np.float32)


def test_an_ensemble_acts_on_the_mean_of_its_members_q_values(members):
    obs = observations()
    alone = [load_policy(m).agent.q_values(obs, explore=False) for m in members]
    assert not np.allclose(alone[0], alone[1])  # else the mean would prove nothing
    ensemble = load_ensemble(members)
    q = ensemble.agent.q_values(obs, explore=False)
    assert np.allclose(q, (alone[0] + alone[1]) / 2, atol=1e-5)
    actions, raw = ensemble.agent.greedy_decisions(obs)
    assert np.array_equal(actions, q.argmax(axis=1)) and np.allclose(raw, q)
    assert ensemble.members == tuple(members) and ensemble.contract == load_policy(members[0]).contract


def test_an_ensemble_of_one_checkpoint_is_that_checkpoint(members):
    obs = observations(2)
    one = load_ensemble(members[:1])
    assert one.members == ()
    assert np.array_equal(one.agent.q_values(obs, explore=False),
                          load_policy(members[0]).agent.q_values(obs, explore=False))


def test_members_that_see_another_observation_are_refused_naming_the_member_and_the_field(members, tmp_path):
    three_frames = train(make_config(algo="lnd3qn", frame_stack=3, **TINY), tmp_path / "three", progress=False)
    with pytest.raises(CheckpointError, match=r"three.*differs from .*seed0.* in frames"):
        load_ensemble([members[0], three_frames])


def run_twin(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "twin.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=600)


def test_twin_eval_of_several_checkpoints_evaluates_their_ensemble_in_scenes_and_on_a_recording(members, tmp_path):
    scenes = run_twin("eval", *members, "--scenes", "real_a_two_boxes_wall", "--episodes", "1", "--max-steps", "10",
                      "--out", tmp_path / "scenes")
    assert scenes.returncode == 0, scenes.stderr
    summary = json.loads((tmp_path / "scenes" / "eval.json").read_text())
    assert summary["checkpoint"] == [str(m) for m in members] and summary["episodes"] == 1
    recording = run_twin("eval", *members, "--recording", "tum-sample", "--out", tmp_path / "recording")
    assert recording.returncode == 0, recording.stderr
    decided = json.loads((tmp_path / "recording" / "summary.json").read_text())
    assert decided["checkpoint"] == [str(m) for m in members] and decided["decisions"] == 3


def test_a_baseline_in_an_ensemble_is_a_one_line_error(members, tmp_path):
    r = run_twin("eval", members[0], "circle", "--episodes", "1", "--out", tmp_path / "eval")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "'circle' is a baseline: it acts alone" in r.stderr
