"""A safety head that learns the planner teacher's per-action verdicts, and the shield that acts on them."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch

from policy.agent import Agent, AgentConfig, preset, shielded
from policy.checkpoint import CheckpointError, load_policy
from policy.config import make_config
from policy.env_setup import load_scenes
from policy.episode_log import read_log
from policy.networks import QNetwork
from policy.planner import DepthPlanner
from policy.replay import NO_LABEL, Batch, FrameReplay, ParallelReplay
from policy.shipped import export_policy
from policy.teacher import LABEL_KEY, SAFE_KEY, TeacherLabels
from policy.train import Trainer
from real.gap_report import policy_agreement
from real.policy_node import StackedPolicy
from twin.multi_scene import MultiSceneEnv

N_ACTIONS = 7


def frame(value_mm: int) -> np.ndarray:
    return np.full((8, 8), value_mm / 1000.0, np.float32)


def verdicts(k: int) -> np.ndarray:
    """A distinct per-action pattern for frame k."""
    return np.array([(k >> a) & 1 for a in range(N_ACTIONS)], bool)


def own_q_values(agent: Agent, stacks: np.ndarray) -> np.ndarray:
    """The network's Q-values read straight from it, past the agent and its shield."""
    agent.online.eval()
    with torch.no_grad():
        return agent.online(torch.from_numpy(np.asarray(stacks, np.float32))).float().numpy()


def test_the_shield_moves_refused_actions_below_every_allowed_one_keeping_their_order():
    q = np.array([[5.0, 1.0, 3.0, 4.0]])
    safe = np.array([[0.2, 0.9, 0.6, 0.1]])
    out = shielded(q, safe, 0.5)
    assert out.argmax() == 2  # the best of the allowed (1 and 2), not the best overall (0)
    assert out[0, [1, 2]].min() > out[0, [0, 3]].max()
    assert out[0, 0] > out[0, 3] and np.array_equal(out[0, [1, 2]], q[0, [1, 2]])


def test_where_the_shield_allows_nothing_it_takes_the_action_likeliest_to_be_safe():
    q = np.array([[5.0, 1.0, 3.0], [0.0, 2.0, 1.0]])
    safe = np.array([[0.1, 0.3, 0.2], [0.9, 0.8, 0.7]])
    assert list(shielded(q, safe, 0.5).argmax(axis=1)) == [1, 1]  # row 1: all allowed, plain argmax


def test_the_wrapper_gives_an_independent_planners_verdicts_and_its_action_is_safe_whenever_any_is():
    env = TeacherLabels(MultiSceneEnv(load_scenes("real_a_two_boxes_wall", 0, 1)), "planner")
    obs, info = env.reset(seed=3)
    reference = DepthPlanner.for_env(env.unwrapped.current)
    unsafe_seen = any_safe_seen = False
    for step in range(200):
        assert info[LABEL_KEY] == reference(obs, info)
        assert np.array_equal(info[SAFE_KEY], reference.safe_actions)
        if info[SAFE_KEY].any():
            any_safe_seen = True
            assert info[SAFE_KEY][info[LABEL_KEY]]
        unsafe_seen |= not info[SAFE_KEY].all()
        obs, _, terminated, truncated, info = env.step(0 if step % 3 else 3)  # drives at a wall, not as taught
        if terminated or truncated:
            assert info[LABEL_KEY] == NO_LABEL and not info[SAFE_KEY].any()
            break
    env.close()
    assert any_safe_seen and unsafe_seen


@pytest.mark.parametrize("n_step", [1, 3])
def test_a_batch_carries_the_teachers_verdicts_in_each_samples_state(n_step):
    replay = FrameReplay(capacity=50, frame_shape=(8, 8), safe_actions=N_ACTIONS)
    replay.add_first(frame(100), label=0, safe=verdicts(0))
    for k in range(1, 12):
        replay.add(1, 0.0, False, frame(100 + k), label=k % N_ACTIONS, safe=verdicts(k))
    batch = replay.sample(40, np.random.default_rng(0), n_step=n_step)
    newest = batch.states[:, -1, 0, 0].astype(int) - 100
    assert np.array_equal(batch.safe, np.stack([verdicts(k) for k in newest]))


def test_joined_lanes_keep_the_commands_and_read_a_lane_without_a_teacher_as_unjudged():
    lanes = ParallelReplay(40, 2, frame_shape=(8, 8), commands=True, safe_actions=N_ACTIONS)
    for lane, taught in zip(lanes.lanes, (True, False), strict=True):
        lane.add_first(frame(1), label=2 if taught else NO_LABEL, command=np.array([0.5, 0.0]),
                       safe=np.ones(N_ACTIONS, bool))
        lane.add(0, 0.0, False, frame(2), label=2 if taught else NO_LABEL, command=np.array([0.5, -1.0]),
                 safe=np.ones(N_ACTIONS, bool))
    batch = lanes.sample(64, np.random.default_rng(1))
    assert set(batch.lanes) == {0, 1}
    assert np.array_equal(batch.commands, np.tile([0.5, 0.0], (64, 1)))
    assert np.array_equal(batch.next_commands, np.tile([0.5, -1.0], (64, 1)))
    assert batch.safe[batch.lanes == 0].all() and not batch.safe[batch.lanes == 1].any()  # no label, no verdict


def test_the_safety_loss_is_binary_cross_entropy_averaged_over_actions_and_the_whole_batch():
    agent = Agent(preset("d3qn", safety_weight=1.0), 2, device=torch.device("cpu"))
    logits = torch.tensor([[0.0, 0.0], [10.0, -10.0], [3.0, 3.0]])
    batch = Batch(window=np.zeros((3, 5, 8, 8), np.uint16), actions=np.zeros(3, np.int64),
                  rewards=np.zeros(3, np.float32), terminals=np.zeros(3, np.float32),
                  labels=np.array([0, 1, NO_LABEL]), safe=np.array([[True, False], [True, False], [False, False]]))
    assert float(agent.safety_loss(logits, batch)) == pytest.approx((np.log(2) + np.log1p(np.exp(-10))) / 3, rel=1e-4)


def test_updates_with_the_safety_loss_learn_the_verdicts_and_leave_a_network_without_the_head_unchanged():
    rng = np.random.default_rng(0)
    window = rng.integers(500, 9000, (16, 5, 128, 160)).astype(np.uint16)
    safe = rng.random((16, N_ACTIONS)) < 0.5
    batch = Batch(window=window, actions=rng.integers(0, N_ACTIONS, 16), rewards=np.zeros(16, np.float32),
                  terminals=np.zeros(16, np.float32), labels=np.zeros(16, np.int64), safe=safe)
    agent = Agent(preset("lnd3qn", lr=1e-3, safety_weight=1.0), N_ACTIONS, seed=0, device=torch.device("cpu"))
    accuracies = []
    for _ in range(60):
        agent.update(batch)
        accuracies.append(agent.last_safety_accuracy)
    assert accuracies[0] < 0.8 and accuracies[-1] == 1.0
    with pytest.raises(ValueError, match="no safety head"):
        QNetwork(N_ACTIONS)(torch.zeros(1, 4, 128, 160), with_safety=True)


def test_a_shielded_run_logs_its_heads_accuracy_and_its_checkpoint_and_every_consumer_act_shielded(tmp_path):
    config = make_config(algo="lnd3qn", scenes="real_a_two_boxes_wall", steps=160, learning_starts=40,
                         replay_capacity=500, max_steps=60, teacher="planner",
                         agent_overrides={"safety_weight": 1.0, "shield": 0.5})
    trainer = Trainer(config, tmp_path / "run", progress=False)
    checkpoint = trainer.train()
    safe = trainer.replay.sample(256, np.random.default_rng(0)).safe
    assert safe.shape == (256, N_ACTIONS) and safe.any() and not safe.all()
    accuracy = [float(r["safety_accuracy"]) for r in read_log(tmp_path / "run" / "learning.csv")]
    assert accuracy and all(0.0 <= a <= 1.0 for a in accuracy)
    shipped = export_policy(checkpoint, tmp_path / "shipped.pt")
    obs = np.random.default_rng(1).uniform(0.3, 6.0, (32, 4, 128, 160)).astype(np.float32)
    for path in (checkpoint, shipped):
        agent = load_policy(path).agent
        assert agent.config.shield == 0.5
        with torch.no_grad():
            q, logits = agent.online(torch.from_numpy(obs), with_safety=True)
        allowed = torch.sigmoid(logits).numpy() >= 0.5
        chosen = agent.act_batch(obs, explore=False)
        has_allowed = allowed.any(axis=1)
        assert allowed[has_allowed, chosen[has_allowed]].all()
        raw = q.numpy().argmax(axis=1)
        assert np.array_equal(chosen[allowed[np.arange(32), raw]], raw[allowed[np.arange(32), raw]])
        assert np.array_equal(load_policy(path, shield=0.0).agent.act_batch(obs, explore=False), raw)
    # The gap report compares the actions the shielded policy takes, but the network's own Q-values.
    policy = load_policy(checkpoint)
    real, twin = [list(obs[:, 0] * s) for s in (1.0, 0.7)]
    agreement = policy_agreement(policy, real, twin)
    seen = [[policy.contract.preprocess(f) for f in frames] for frames in (real, twin)]
    stacks = [np.stack([frames[i:i + 4] for i in range(len(frames) - 3)]) for frames in seen]
    q_raw = [own_q_values(policy.agent, s) for s in stacks]
    acted = [policy.agent.act_batch(s, explore=False) for s in stacks]
    assert agreement["q_gap_mean_abs"] == pytest.approx(float(np.abs(q_raw[0] - q_raw[1]).mean()), rel=1e-5)
    assert agreement["action_agreement"] == pytest.approx(float((acted[0] == acted[1]).mean()))
    # So do the ROS policy node's and `twin eval --recording`'s decisions: the shielded action, the own Q-values.
    stacked = StackedPolicy(policy)
    for i, f in enumerate(seen[0]):
        action, q = stacked.decide(f)
        window = np.stack([seen[0][max(0, j)] for j in range(i - 3, i + 1)])[None]
        assert action == policy.agent.act_batch(window, explore=False)[0]
        assert np.allclose(q, own_q_values(policy.agent, window)[0], rtol=1e-5, atol=1e-4)


def test_a_safety_head_without_a_teacher_or_a_shield_without_a_head_is_refused_with_a_clear_error():
    with pytest.raises(ValueError, match="needs a teacher to judge"):
        make_config(algo="lnd3qn", agent_overrides={"safety_weight": 1.0})
    with pytest.raises(ValueError, match="shield"):
        dataclasses.replace(AgentConfig(), shield=0.5)
    with pytest.raises(CheckpointError, match="needs a safety head"):
        load_policy("lnd3qn_curriculum_randomised", shield=0.5)
    done = subprocess.run([sys.executable, "-m", "twin.cli", "train", "--safety-weight", "1", "--steps", "10"],
                          capture_output=True, text=True)
    assert done.returncode != 0 and "needs a teacher" in done.stderr and "Traceback" not in done.stderr
