"""The command in force as a policy input (EnvSetup.command_input, ObservationContract.command).

An action sets v or w and keeps the other, so what it does depends on the command in force; a policy that
sees only depth has to guess it. These tests pin how the command reaches the network, the replay, the
checkpoint, evaluation, the ROS node's running command and the gap report."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from policy.checkpoint import load_policy
from policy.config import make_config
from policy.env_setup import EnvSetup
from policy.evaluate import EvalConfig, evaluate_agent
from policy.networks import QNetwork
from policy.replay import FrameReplay
from policy.train import Trainer
from scenes.contract import ActionTable, ObservationContract


def frame(value_mm: int) -> np.ndarray:
    return np.full((8, 8), value_mm / 1000.0, np.float32)


def test_the_command_is_scaled_by_the_largest_v_and_w_the_action_table_sets():
    contract = ObservationContract(command=True)
    assert np.allclose(contract.command_vector(1.2, -math.pi / 6), [1.0, -1.0])
    assert np.allclose(contract.command_vector(0.4, math.pi / 12), [1 / 3, 0.5])
    assert ObservationContract.from_dict(contract.to_dict()) == contract
    older = ObservationContract().to_dict()
    del older["command"]  # a checkpoint from before the field: the paper's depth-only policy
    assert ObservationContract.from_dict(older).command is False


def test_the_table_lists_every_command_it_can_put_in_force_the_initial_one_first():
    commands = ActionTable().reachable_commands()
    assert commands[0] == (0.4, 0.0) and len(commands) == len(set(commands)) == 2 * 5


@pytest.mark.parametrize("n_step", [1, 3])
def test_a_batch_carries_the_command_of_each_state_and_of_the_state_it_bootstraps_from(n_step):
    replay = FrameReplay(capacity=50, frame_shape=(8, 8), commands=True)
    replay.add_first(frame(100), command=np.array([100.0, 0.0]))
    for k in range(1, 12):  # the command in force at frame 100 + k is (100 + k, -k)
        replay.add(1, 0.0, k == 11, frame(100 + k), command=np.array([100.0 + k, -k]))
    batch = replay.sample(40, np.random.default_rng(0), n_step=n_step)
    assert np.array_equal(batch.commands[:, 0], batch.states[:, -1, 0, 0])
    assert np.array_equal(batch.next_commands[:, 0], batch.next_states[:, -1, 0, 0])
    assert np.array_equal(batch.commands[:, 1], 100.0 - batch.commands[:, 0])
    with pytest.raises(ValueError, match="command in force"):
        replay.add(1, 0.0, False, frame(1))


def test_a_network_that_sees_the_command_needs_it_and_its_q_values_depend_on_it():
    torch.manual_seed(0)
    net = QNetwork(7, frames=4, image_hw=(128, 160), command_inputs=2)
    depth = torch.full((2, 4, 128, 160), 3.0)
    with pytest.raises(ValueError, match="takes 2 command inputs, given none"):
        net(depth)
    q = net(depth, torch.tensor([[1.0, 0.0], [1 / 3, -1.0]]))
    assert not torch.allclose(q[0], q[1])
    with pytest.raises(ValueError, match="takes 0 command inputs"):
        QNetwork(7)(depth, torch.zeros(2, 2))


@pytest.fixture(scope="module")
def command_checkpoint(tmp_path_factory):
    run = tmp_path_factory.mktemp("command")
    config = make_config(algo="lnd3qn", scenes="real_a_two_boxes_wall", steps=60, learning_starts=20,
                         replay_capacity=500, max_steps=25, command_input=True)
    trainer = Trainer(config, run, progress=False)
    checkpoint = trainer.train()
    assert trainer.losses  # the updates ran on stored commands
    stored = trainer.replay.lanes[0]._command[:trainer.replay.lanes[0].total]
    table = trainer.contract.actions
    reachable = {tuple(np.round(trainer.contract.command_vector(v, w), 5)) for v, w in table.reachable_commands()}
    assert {tuple(c) for c in np.round(stored, 5)} <= reachable and len({tuple(c) for c in stored}) > 1
    return checkpoint


def test_a_checkpoint_that_sees_the_command_says_so_and_evaluation_feeds_it(command_checkpoint):
    policy = load_policy(command_checkpoint)
    assert policy.contract.command and policy.agent.online.command_inputs == 2
    fed = []
    real_q_values = policy.agent.q_values  # what every deterministic decision in evaluation goes through
    policy.agent.q_values = lambda obs, explore=False, commands=None: (fed.append(commands[0]) or
                                                                        real_q_values(obs, explore, commands))
    summary = evaluate_agent(policy.agent, policy.contract, EvalConfig(scenes="real_a_two_boxes_wall", episodes=1,
                                                                       env=EnvSetup(max_steps=20)), progress=False)
    length = summary["per_episode"][0]["length"]
    assert len(fed) == length > 1
    assert np.allclose(fed[0], policy.contract.command_vector(0.4, 0.0))  # the table's initial command
    assert summary["contract"]["command"] is True


def test_the_ros_policy_node_feeds_its_running_command(command_checkpoint):
    from real.policy_node import StackedPolicy

    stacked = StackedPolicy(load_policy(command_checkpoint))
    seen = []
    real_values = stacked.agent.ranked_values
    stacked.agent.ranked_values = lambda obs, commands: seen.append(commands) or real_values(obs, commands)
    v0, w0 = stacked.v, stacked.w
    stacked.decide(np.full((128, 160), 2.0, np.float32))
    stacked.decide(np.full((128, 160), 2.0, np.float32))
    assert np.allclose(seen[0], stacked.contract.command_vector(v0, w0)[None])
    assert seen[1] is not None and seen[1].shape == (1, 2)


def test_the_gap_report_compares_real_and_twin_under_every_command_in_force(command_checkpoint):
    from real.gap_report import policy_agreement

    frames = [np.full((48, 64), 2.0 + i, np.float32) for i in range(6)]
    same = policy_agreement(load_policy(command_checkpoint), frames, frames)
    assert same["windows"] == 6 - 4 + 1 and same["commands"] == 10 and same["action_agreement"] == 1.0


def test_the_command_input_with_ray_actors_is_refused():
    with pytest.raises(ValueError, match="command_input works with local envs only"):
        make_config(algo="lnd3qn", command_input=True, actors=2)
