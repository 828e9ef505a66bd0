"""The twin against a stock RL library: Stable-Baselines3 checks, trains and is evaluated through the Gymnasium
interface alone (bench/stock_dqn.py measures it at the ablations' budget)."""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "bench"))
import stock_dqn

pytestmark = pytest.mark.slow


@pytest.fixture
def env():
    env = stock_dqn.training_env("open_few", seed=0, count=2, max_steps=30)
    yield env
    env.close()


def test_stable_baselines3s_env_checker_accepts_the_twin_without_a_warning(env):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []


def test_sb3s_dqn_bootstraps_through_the_time_limit_and_not_through_a_collision(env):
    steps, starts = 240, 40
    model, counts = stock_dqn.train(env, steps, seed=0, learning_starts=starts, batch_size=8)
    buffer = model.replay_buffer
    assert model._n_updates == steps - starts
    assert buffer.size() == steps
    # SB3 marks every episode end done and the time-limit ones also as time-outs, which it bootstraps.
    assert int(buffer.dones.sum()) == counts["episodes"] >= 1
    assert int(buffer.timeouts.sum()) == counts["successes"]
    # What SB3 stored is the twin's depth in 255 steps of max_depth, with 0 (invalid) kept as 0.
    stored = buffer.observations[:steps, 0]
    assert stored.dtype == np.uint8 and stored.max() > 0 and (stored == 0).any()


def test_an_sb3_model_is_judged_by_tracktwins_held_out_evaluation(env):
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate_policy

    model, _ = stock_dqn.train(env, 60, seed=0, learning_starts=20, batch_size=8)
    config = EvalConfig(scenes="open_few", scene_seed=1000, episodes=2, env=EnvSetup(max_steps=20))
    seen = []

    def policy_for(eval_env):
        act = stock_dqn.greedy_policy(model, EnvSetup().max_depth)(eval_env)
        return lambda obs, info: seen.append(act(obs, info)) or seen[-1]

    summary = evaluate_policy(policy_for, None, config, progress=False)
    assert summary["episodes"] == 2
    assert len(seen) == sum(e["length"] for e in summary["per_episode"])
    assert set(seen) <= set(range(env.action_space.n))
