"""TrackedNav-v0: spaces, reward, termination and truncation, info, seeding, rendering, vector envs."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from samples import open_floor, wall_ahead

import twin  # noqa: F401  (registers TrackedNav-v0)
from scenes.contract import PAPER_ACTIONS, ActionTable
from scenes.spec import save_spec
from twin.env import EnvConfig, RewardConfig, TrackedNavEnv

V_FAST, TURN_LEFT = 1, 2  # action indices in the paper's table


@pytest.fixture(scope="module")
def env():
    e = gym.make("TrackedNav-v0", scene="env1_open", render_mode="rgb_array")
    yield e
    e.close()


def test_gymnasium_env_checker_passes(env):
    check_env(env.unwrapped, skip_render_check=False)


def test_observation_is_four_stacked_128x160_float32_depth_frames_in_metres(env):
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 128, 160) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert obs[-1][obs[-1] > 0].min() > 0 and obs.max() <= 10.0
    np.testing.assert_array_equal(obs[0], obs[3])  # reset fills the stack with the first frame
    obs2, *_ = env.step(V_FAST)
    np.testing.assert_array_equal(obs2[:3], obs[1:])  # the stack shifts by one each step
    assert not np.array_equal(obs2[3], obs[3])


def test_action_table_has_two_speed_and_five_turn_actions():
    assert [a.component for a in PAPER_ACTIONS].count("v") == 2
    assert sorted(a.value for a in PAPER_ACTIONS if a.component == "v") == [0.4, 1.2]
    assert sorted(a.value for a in PAPER_ACTIONS if a.component == "w") == pytest.approx(
        [-math.pi / 6, -math.pi / 12, 0, math.pi / 12, math.pi / 6])
    table = ActionTable()
    assert table.apply(V_FAST, 0.4, 0.2) == (1.2, 0.2)  # setting v keeps w
    assert table.apply(TURN_LEFT, 1.2, 0.0) == (1.2, math.pi / 6)  # setting w keeps v


def test_step_reward_is_the_papers_formula(env):
    env.reset(seed=0)
    _, reward, *_ = env.step(TURN_LEFT)
    v, w = 0.4, math.pi / 6
    assert reward == pytest.approx(3 * v * v * math.cos(3 * v * w) - 0.1)


def test_clearance_penalty_charges_steps_near_a_wall_by_the_sims_clearance():
    reward = RewardConfig(clearance_penalty=2.0, clearance_margin=0.75)
    e = TrackedNavEnv(open_floor(walls=[wall_ahead(1.2)]), EnvConfig(reward=reward))
    e.reset(seed=0)
    charged = []
    for _ in range(20):
        _, r, terminated, _, info = e.step(TURN_LEFT)  # 0.4 m/s, turning: towards the wall, then along it
        if terminated:
            break
        v, w = info["command"]
        paper = 3 * v * v * math.cos(3 * v * w) - 0.1
        near = max(0.0, 1 - info["closest_obstacle_distance"] / 0.75)
        assert r == pytest.approx(paper - 2.0 * near)
        charged.append(near > 0)
    e.close()
    assert any(charged) and not all(charged)  # far from the wall at first, then within the margin
    with pytest.raises(ValueError, match="clearance_margin must be > 0"):
        RewardConfig(clearance_penalty=1.0, clearance_margin=0.0)


def test_collision_gives_minus_10_and_terminates():
    e = TrackedNavEnv(open_floor(walls=[wall_ahead(1.0)]))
    e.reset(seed=0)
    for _ in range(20):
        _, reward, terminated, truncated, info = e.step(V_FAST)
        if terminated:
            break
    assert terminated and not truncated
    assert reward == -10.0
    assert info["collision"] and info["collided_with"] == "walls[0]" and not info["success"]
    e.close()


def test_surviving_max_steps_truncates_with_success():
    e = TrackedNavEnv("env1_open")
    e.reset(seed=0)
    steps, truncated = 0, False
    while not truncated and steps < 600:
        _, _, terminated, truncated, info = e.step(TURN_LEFT)  # circles of 0.76 m radius: no contact
        assert not terminated
        steps += 1
    assert steps == 500 and info["success"]
    e.close()


def test_info_reports_pose_collision_clearance_and_success(env):
    _, info = env.reset(seed=0)
    assert set(info) >= {"pose", "collision", "closest_obstacle_distance", "success"}
    _, _, _, _, info = env.step(V_FAST)
    x, y, _ = info["pose"]
    assert x == pytest.approx(0.24, abs=0.01) and abs(y) < 1e-3
    assert info["closest_obstacle_distance"] > 0.5 and info["collision"] is False


def run_episode(seed: int, steps: int = 40, config: EnvConfig | None = None):
    e = gym.make("TrackedNav-v0", scene="env3_cafe", config=config)
    obs, info = e.reset(seed=seed)
    e.action_space.seed(seed)
    trace = [info["pose"]]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = e.step(e.action_space.sample())
        trace.append((*info["pose"], reward))
        if terminated or truncated:
            break
    e.close()
    return trace, obs


def test_same_seed_gives_the_same_episode():
    cfg = EnvConfig(start_jitter_xy=0.5, start_jitter_yaw=math.pi)
    (a, obs_a), (b, obs_b) = run_episode(7, config=cfg), run_episode(7, config=cfg)
    assert a == b
    np.testing.assert_array_equal(obs_a, obs_b)
    c, _ = run_episode(8, config=cfg)
    assert c[0] != a[0]  # another seed, another start


def test_jittered_starts_are_collision_free():
    e = TrackedNavEnv("real_c_cluttered_room", EnvConfig(start_jitter_xy=1.0, start_jitter_yaw=math.pi))
    for seed in range(10):
        _, info = e.reset(seed=seed)
        assert info["closest_obstacle_distance"] >= 0.15
    e.close()


def test_custom_reward_and_episode_length_are_configurable():
    cfg = EnvConfig(max_steps=3, reward=RewardConfig(c1=0.0, c3=1.0))
    e = TrackedNavEnv("env1_open", cfg)
    e.reset(seed=0)
    rewards = [e.step(TURN_LEFT)[1] for _ in range(3)]
    assert rewards == [-1.0, -1.0, -1.0]
    e.close()


def test_rgb_render_shows_what_the_camera_sees_beside_where_the_robot_is():
    from twin.env import TrackedNavEnv

    e = TrackedNavEnv(open_floor(walls=[wall_ahead(3.0)]), render_mode="rgb_array")
    e.reset(seed=0)
    before = e.render()
    half = before.shape[1] // 2
    for _ in range(5):
        e.step(1)  # 1.2 m/s straight at the wall
    after = e.render()
    e.close()
    assert before.dtype == np.uint8 and before.shape == after.shape and before.shape[2] == 3
    # The camera panel changes because the wall came nearer, and the map panel because the robot moved.
    assert np.abs(after[:, :half].astype(int) - before[:, :half]).mean() > 5
    moved = np.abs(after[:, half:].astype(int) - before[:, half:]).sum(axis=2) > 30
    assert 0 < moved.mean() < 0.2  # a local change (the robot's marker and path), not a different picture


def test_env_takes_a_scene_file(tmp_path):
    path = tmp_path / "corridor.yaml"
    save_spec(open_floor(walls=[wall_ahead(2.0)]), path)
    e = gym.make("TrackedNav-v0", scene=str(path))
    obs, _ = e.reset(seed=0)
    assert obs.shape == (4, 128, 160)
    e.close()


def test_invalid_action_is_rejected(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.unwrapped.step(7)


def test_parallel_vector_env_in_processes_steps_independently():
    # "spawn": a forked child would inherit the parent's Vulkan device and hang. "twin:" imports the
    # registering module in each child.
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("twin:TrackedNav-v0", scene="env1_open"),
                                      lambda: gym.make("twin:TrackedNav-v0", scene="real_a_two_boxes_wall")],
                                     context="spawn")
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs.shape == (2, 4, 128, 160)
        for _ in range(3):
            obs, rewards, *_ = envs.step(np.array([V_FAST, TURN_LEFT]))
        assert not np.array_equal(obs[0], obs[1])
        assert rewards.shape == (2,)
    finally:
        envs.close()


def test_scripted_wander_policy_turns_away_from_a_wall_ahead():
    from twin.drive import wander_policy

    e = TrackedNavEnv(open_floor(walls=[wall_ahead(3.0)], size=(20.0, 20.0)))
    act = wander_policy(e.config.actions)
    obs, info = e.reset(seed=0)
    for _ in range(60):
        obs, _, terminated, _, info = e.step(act(obs, info))
        assert not terminated
    assert abs(info["pose"][2]) > 1.0  # it has turned well away from +x
    e.close()
