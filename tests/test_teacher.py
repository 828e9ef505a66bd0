"""A planner teaching the learner: labels in the replay, DQfD's margin loss, the wrapper on a real twin, training."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch

from policy.agent import Agent, preset
from policy.config import make_config
from policy.env_setup import load_scenes
from policy.episode_log import read_log
from policy.planner import DepthPlanner, PlannerConfig
from policy.replay import NO_LABEL, Batch, FrameReplay, ParallelReplay
from policy.teacher import LABEL_KEY, TeacherLabels
from policy.train import Trainer
from twin.multi_scene import MultiSceneEnv

N_ACTIONS = 7


def frame(value_mm: int) -> np.ndarray:
    return np.full((8, 8), value_mm / 1000.0, np.float32)


@pytest.mark.parametrize("n_step", [1, 3])
def test_a_batch_carries_the_teachers_label_of_each_samples_state(n_step):
    replay = FrameReplay(capacity=50, frame_shape=(8, 8))
    replay.add_first(frame(100), label=0)
    for k in range(1, 12):  # frame 100 + k is labelled k % 7, the last one (an episode's end) not at all
        replay.add(1, 0.0, k == 11, frame(100 + k), label=NO_LABEL if k == 11 else k % 7)
    batch = replay.sample(40, np.random.default_rng(0), n_step=n_step)
    newest_frame_of_state = batch.states[:, -1, 0, 0].astype(int) - 100
    assert np.array_equal(batch.labels, newest_frame_of_state % 7)


def test_batches_of_an_untaught_replay_carry_no_labels_and_lanes_without_labels_read_as_unlabelled():
    untaught = FrameReplay(capacity=20, frame_shape=(8, 8))
    untaught.add_first(frame(1))
    untaught.add(0, 0.0, False, frame(2))
    assert untaught.sample(4, np.random.default_rng(0)).labels is None
    lanes = ParallelReplay(40, 2, frame_shape=(8, 8))
    lanes.lanes[0].add_first(frame(1), label=3)
    lanes.lanes[0].add(0, 0.0, False, frame(2), label=4)
    lanes.lanes[1].add_first(frame(5))
    lanes.lanes[1].add(0, 0.0, False, frame(6))
    batch = lanes.sample(64, np.random.default_rng(1))
    assert set(batch.labels[batch.lanes == 0]) == {3} and set(batch.labels[batch.lanes == 1]) == {NO_LABEL}


def test_the_imitation_loss_is_dqfds_margin_loss_averaged_over_the_batch():
    agent = Agent(dataclasses.replace(preset("d3qn"), imitation_weight=1.0, imitation_margin=0.5), 3,
                  device=torch.device("cpu"))
    q = torch.tensor([[1.0, 2.0, 0.0],    # label 1 leads by 1.0 > margin: 0
                      [1.0, 1.2, 0.0],    # label 1 leads by 0.2: 0.5 - 0.2 = 0.3
                      [3.0, 1.0, 0.0],    # label 2 trails by 3: 3.5
                      [9.0, 0.0, 0.0]])   # unlabelled: 0
    loss = agent.imitation_loss(q, np.array([1, 1, 2, NO_LABEL]))
    assert float(loss) == pytest.approx((0.0 + 0.3 + 3.5 + 0.0) / 4)
    assert float(agent.imitation_loss(q, np.full(4, NO_LABEL))) == 0.0


def test_the_safe_rank_loss_asks_every_safe_action_to_lead_every_unsafe_one_by_the_margin():
    agent = Agent(dataclasses.replace(preset("d3qn"), safe_rank_weight=1.0, imitation_margin=0.5), 3,
                  device=torch.device("cpu"))
    q = torch.tensor([[2.0, 1.0, 0.0],    # safe 0, 1 lead unsafe 2 by 1.0 > margin: 0
                      [2.0, 0.2, 0.0],    # safe 0, 1; unsafe 2 is 0.2 below the worst safe: 0.5 - 0.2 = 0.3
                      [3.0, 1.0, 0.0],    # safe 2 only; the best unsafe leads it by 3: 3.5
                      [9.0, 0.0, 5.0],    # all safe: 0
                      [9.0, 0.0, 5.0]])   # none safe (or not judged): 0
    safe = np.array([[1, 1, 0], [1, 1, 0], [0, 0, 1], [1, 1, 1], [0, 0, 0]], bool)
    assert float(agent.safe_rank_loss(q, safe)) == pytest.approx((0.0 + 0.3 + 3.5 + 0.0 + 0.0) / 5)
    assert float(agent.safe_rank_loss(q, safe[[3, 4, 3, 4, 3]])) == 0.0


def test_updates_with_the_safe_rank_loss_rank_every_safe_action_above_every_unsafe_one():
    rng = np.random.default_rng(2)
    window = rng.integers(500, 9000, (16, 5, 128, 160)).astype(np.uint16)
    safe = rng.random((16, N_ACTIONS)) < 0.5
    safe[:, 0], safe[:, 1] = True, False  # every state mixed
    batch = Batch(window=window, actions=rng.integers(0, N_ACTIONS, 16), rewards=np.zeros(16, np.float32),
                  terminals=np.zeros(16, np.float32), labels=np.zeros(16, np.int64), safe=safe)
    ranked = []
    for weight in (0.0, 10.0):
        agent = Agent(dataclasses.replace(preset("d3qn", lr=1e-3), safe_rank_weight=weight), N_ACTIONS, seed=0,
                      device=torch.device("cpu"))
        for _ in range(150):
            agent.update(batch)
        with torch.no_grad():
            q = agent.online(torch.from_numpy(window[:, :4].astype(np.float32) / 1000))
        ranked.append(bool((q.masked_fill(~torch.from_numpy(safe), np.inf).min(1).values
                            > q.masked_fill(torch.from_numpy(safe), -np.inf).max(1).values).all()))
    assert ranked == [False, True]


def test_updates_with_the_imitation_loss_make_the_teachers_action_the_greedy_one():
    rng = np.random.default_rng(0)
    window = rng.integers(500, 9000, (16, 5, 128, 160)).astype(np.uint16)
    labels = rng.integers(0, N_ACTIONS, 16)
    batch = Batch(window=window, actions=rng.integers(0, N_ACTIONS, 16), rewards=np.zeros(16, np.float32),
                  terminals=np.zeros(16, np.float32), labels=labels)
    greedy = []
    for weight in (0.0, 10.0):
        agent = Agent(dataclasses.replace(preset("d3qn", lr=1e-3), imitation_weight=weight), N_ACTIONS, seed=0,
                      device=torch.device("cpu"))
        for _ in range(150):
            agent.update(batch)
        greedy.append(agent.act_batch(window[:, :4].astype(np.float32) / 1000, explore=False))
    assert (greedy[1] == labels).mean() == 1.0
    assert (greedy[0] == labels).mean() < 0.5  # the TD loss alone does not learn the labels


def test_behaviour_cloning_without_the_td_loss_learns_the_labels_and_ignores_the_rewards():
    rng = np.random.default_rng(1)
    window = rng.integers(500, 9000, (16, 5, 128, 160)).astype(np.uint16)
    labels, actions = rng.integers(0, N_ACTIONS, 16), rng.integers(0, N_ACTIONS, 16)
    config = dataclasses.replace(preset("d3qn", lr=1e-3), imitation_weight=1.0, td_weight=0.0)
    greedy, weights = [], []
    for rewards in (np.zeros(16, np.float32), rng.normal(0, 10, 16).astype(np.float32)):
        batch = Batch(window=window, actions=actions, rewards=rewards, terminals=np.zeros(16, np.float32),
                      labels=labels)
        agent = Agent(config, N_ACTIONS, seed=0, device=torch.device("cpu"))
        for _ in range(150):
            agent.update(batch)
        greedy.append(agent.act_batch(window[:, :4].astype(np.float32) / 1000, explore=False))
        weights.append(torch.cat([p.detach().flatten() for p in agent.online.parameters()]))
    assert (greedy[0] == labels).all()
    assert torch.equal(weights[0], weights[1])  # the rewards reach no gradient
    with pytest.raises(ValueError, match="td_weight"):
        dataclasses.replace(config, imitation_weight=0.0)


@pytest.mark.parametrize("memory_frames", [0, 4])
def test_the_wrapper_labels_each_state_with_an_independent_depth_planners_action_and_ends_unlabelled(memory_frames):
    env = TeacherLabels(MultiSceneEnv(load_scenes("real_a_two_boxes_wall", 0, 1)), "planner", memory_frames)
    obs, info = env.reset(seed=3)
    # a second planner, fed the same frames, remembering as many (0: the planner's default)
    reference = DepthPlanner.for_env(env.unwrapped.current,
                                     PlannerConfig(memory_frames=memory_frames) if memory_frames else None)
    labels = []
    for _ in range(200):
        assert info[LABEL_KEY] == reference(obs, info)
        labels.append(info[LABEL_KEY])
        obs, _, terminated, truncated, info = env.step(3 if len(labels) % 4 else 0)  # not the teacher's choice
        if terminated or truncated:
            assert info[LABEL_KEY] == NO_LABEL
            break
    env.close()
    assert len(labels) > 5 and len(set(labels)) > 1
    assert env._planner.config.memory_frames == (memory_frames or PlannerConfig().memory_frames)


def trained_with_the_planner(tmp_path, steps: int, **agent_overrides) -> Trainer:
    """A short training on the real twin, the planner teaching."""
    config = make_config(algo="lnd3qn", scenes="real_a_two_boxes_wall", steps=steps, learning_starts=40,
                         replay_capacity=500, max_steps=60, teacher="planner", agent_overrides=agent_overrides)
    trainer = Trainer(config, tmp_path, progress=False)
    trainer.train()
    return trainer


def test_training_with_a_teacher_fills_the_replay_with_labels_and_learns_from_them(tmp_path):
    trainer = trained_with_the_planner(tmp_path, 160, imitation_weight=5.0)
    labels = trainer.replay.sample(256, np.random.default_rng(0)).labels
    assert labels.min() >= 0 and labels.max() < N_ACTIONS  # every state a transition leaves is labelled
    assert len(set(labels)) > 1 and len(trainer.losses) > 0
    agreement = [float(r["teacher_agreement"]) for r in read_log(tmp_path / "learning.csv")]
    assert agreement and all(0.0 <= a <= 1.0 for a in agreement)


def test_training_with_the_safe_rank_loss_alone_keeps_the_teachers_verdicts_in_the_replay(tmp_path):
    trainer = trained_with_the_planner(tmp_path, 120, safe_rank_weight=1.0)
    safe = trainer.replay.sample(256, np.random.default_rng(0)).safe
    assert safe is not None and safe.shape == (256, N_ACTIONS) and safe.any() and len(trainer.losses) > 0
    with pytest.raises(ValueError, match="safe_rank_weight > 0 needs a teacher"):
        make_config(algo="lnd3qn", agent_overrides={"safe_rank_weight": 1.0})


def test_the_teacher_drives_the_early_steps_and_hands_over_by_half_the_budget(tmp_path):
    config = make_config(algo="lnd3qn", scenes="real_a_two_boxes_wall", steps=200, learning_starts=40,
                         replay_capacity=500, max_steps=60, teacher="planner", teacher_drive=1.0)
    trainer = Trainer(config, tmp_path, progress=False)
    shares = []
    for steps in (0, 50, 100, 150):
        trainer.env_steps = steps
        shares.append(trainer.teacher_drive_share())
    assert shares == [1.0, 0.5, 0.0, 0.0]
    trainer.env_steps = 0
    trainer.train()
    lane = trainer.replay.lanes[0]
    taken = lane._has_next[:lane.total] & (lane._label[:lane.total] != NO_LABEL)
    followed = lane._action[:lane.total] == lane._label[:lane.total]
    early = np.flatnonzero(taken)[:20]  # the teacher's share is above 0.8 there
    assert followed[early].mean() >= 0.8
    with pytest.raises(ValueError, match="teacher_drive > 0 needs a teacher"):
        make_config(algo="lnd3qn", teacher_drive=0.5)


def test_twin_train_offers_exactly_the_planners_as_teachers():
    import argparse

    from policy.commands import add_commands
    from policy.planner import PLANNERS

    sub = argparse.ArgumentParser().add_subparsers()
    add_commands(sub)
    train = sub.choices["train"]
    teacher = next(a for a in train._actions if "--teacher" in a.option_strings)
    assert tuple(teacher.choices) == PLANNERS


def test_imitation_without_a_teacher_is_refused_with_a_clear_error():
    with pytest.raises(ValueError, match="needs a teacher"):
        make_config(algo="lnd3qn", agent_overrides={"imitation_weight": 1.0})
    with pytest.raises(ValueError, match="teacher_memory"):
        make_config(algo="lnd3qn", teacher="oracle", teacher_memory=4)
    with pytest.raises(ValueError, match="teacher must be one of"):
        make_config(algo="lnd3qn", teacher="tutor")
    done = subprocess.run([sys.executable, "-m", "twin.cli", "train", "--imitation-weight", "5", "--steps", "10"],
                          capture_output=True, text=True)
    assert done.returncode != 0 and "needs a teacher" in done.stderr and "Traceback" not in done.stderr
