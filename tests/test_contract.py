"""Deployment reads what training wrote: a checkpoint carries its ObservationContract (depth range, size,
stack, rate, action table, sensor), and evaluation, drive-policy's node and the gap report's policy agreement
use it instead of their own defaults. A truncated or foreign checkpoint is one clear line, never a traceback."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from policy.checkpoint import CheckpointError, load_policy
from policy.config import make_config
from policy.run import train
from scenes.contract import Action, ActionTable, ObservationContract

CUSTOM_ACTIONS = ActionTable(actions=(Action("v", 0.3), Action("w", 0.5), Action("w", -0.5)), initial_v=0.3)
CUSTOM = dict(frame_stack=3, control_hz=4.0, max_depth=6.0, actions=CUSTOM_ACTIONS)
TINY = dict(scenes="real_a_two_boxes_wall", steps=30, learning_starts=10**6, replay_capacity=500, max_steps=15)


@pytest.fixture(scope="module")
def custom_checkpoint(tmp_path_factory):
    run = tmp_path_factory.mktemp("custom")
    return train(make_config(algo="lnd3qn", **TINY, **CUSTOM), run, progress=False)


def test_the_contract_round_trips_through_plain_types():
    c = ObservationContract(size=(64, 80), max_depth=6.0, frames=3, rate_hz=4.0, actions=CUSTOM_ACTIONS,
                            sensor="realsense", sensor_params={"hole_rate": 0.01})
    assert ObservationContract.from_dict(c.to_dict()) == c


def test_a_checkpoint_carries_the_contract_it_was_trained_with(custom_checkpoint):
    policy = load_policy(custom_checkpoint)
    c = policy.contract
    assert (c.frames, c.rate_hz, c.max_depth, c.actions) == (3, 4.0, 6.0, CUSTOM_ACTIONS)
    assert policy.agent.online.config.max_depth == 6.0  # the network normalises by the same range
    q = policy.agent.q_values(np.zeros((1, 3, 128, 160), np.float32), explore=False)
    assert q.shape == (1, 3)


def test_evaluation_feeds_the_policy_its_own_stack_and_actions(custom_checkpoint):
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate

    summary = evaluate(custom_checkpoint, EvalConfig(scenes="real_a_two_boxes_wall", episodes=1,
                                                     env=EnvSetup(max_steps=10)), progress=False)
    assert summary["contract"]["frames"] == 3 and summary["episodes"] == 1  # a 4-frame env would not even run


def test_the_policy_node_preprocesses_stacks_and_commands_with_the_checkpoints_contract(custom_checkpoint, tmp_path):
    from real.bag import BagTransport
    from real.messages import DepthImage, serialize
    from real.policy_node import PolicyNode
    from real.transport import Sample

    with BagTransport(write=tmp_path / "cmds") as transport:
        node = PolicyNode(load_policy(custom_checkpoint), transport)
        far = serialize(DepthImage.from_metres(np.full((480, 848), 9.0, np.float32), 1, "cam", "32FC1"))
        node.on_depth(Sample("/camera/depth/image_rect_raw", DepthImage.ROS_TYPE, far, 1))
        decision = node.tick()
        node.close()
    assert node.latest.max() == pytest.approx(6.0)  # clipped at the trained range, not the default 10 m
    assert len(node.policy.stack) == 3 and len(decision.q_values) == 3
    assert (decision.v, decision.w) in {(0.3, 0.0), (0.3, 0.5), (0.3, -0.5)}  # the custom table


def test_the_gap_reports_policy_agreement_uses_the_contracts_window(custom_checkpoint):
    from real.gap_report import policy_agreement

    frames = [np.full((48, 64), 2.0 + i, np.float32) for i in range(6)]
    assert policy_agreement(load_policy(custom_checkpoint), frames, frames)["windows"] == 4  # 6 - 3 + 1


def test_init_from_a_checkpoint_with_another_contract_is_refused(custom_checkpoint, tmp_path):
    with pytest.raises(CheckpointError, match="frames 3, this run uses 4"):
        train(make_config(algo="lnd3qn", **TINY, init_from=str(custom_checkpoint)), tmp_path, progress=False)


@pytest.mark.parametrize("command", [
    ["eval", "{ckpt}", "--episodes", "1"],
    ["train", "--init-from", "{ckpt}", "--steps", "5"],
    ["drive-policy", "{ckpt}", "--duration", "1"],
    ["gap", "{real}", "--checkpoint", "{ckpt}"],
])
def test_a_truncated_checkpoint_is_one_clear_line_for_every_command(command, custom_checkpoint, tmp_path):
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(custom_checkpoint.read_bytes()[:5000])
    real = tmp_path / "real"
    real.mkdir()
    args = [a.format(ckpt=bad, real=real) for a in command]
    out = subprocess.run([sys.executable, "-m", "twin.cli", *args, "--out" if command[0] != "drive-policy" else
                          "--log", str(tmp_path / ("o" if command[0] != "drive-policy" else "log.jsonl"))],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stderr
    assert "truncated.pt: not a readable checkpoint" in out.stderr and "Traceback" not in out.stderr


def test_resume_from_a_truncated_checkpoint_is_a_clear_error(custom_checkpoint, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(custom_checkpoint.read_bytes()[:5000])
    out = subprocess.run([sys.executable, "-m", "twin.cli", "train", "--resume", str(run)], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 2 and "not a readable checkpoint" in out.stderr and "Traceback" not in out.stderr
