"""`twin eval --recording`: the policy's decisions, frame by frame, on recorded real depth."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from policy.checkpoint import load_policy
from policy.config import make_config
from policy.run import train
from real.bag import BagWriter
from real.config import BridgeConfig
from real.messages import DepthImage
from real.policy_replay import evaluate_recording, recorded_depth, replay
from real.tum import bundled_sample, read_tum


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    return train(make_config(algo="lnd3qn", steps=60, scenes="real_a_two_boxes_wall", learning_starts=30,
                             replay_capacity=500, max_steps=30), run, progress=False)


def test_on_the_bundled_real_kinect_frames_each_still_gets_the_policys_own_decision(checkpoint, tmp_path):
    summary = evaluate_recording(checkpoint, "tum-sample", tmp_path)
    assert summary["every_frame"] and summary["decisions"] == 3 and summary["stops"] == 0
    policy = load_policy(checkpoint)
    decisions = [json.loads(line) for line in (tmp_path / "decisions.jsonl").read_text().splitlines()]
    for d, frame in zip(decisions, read_tum(bundled_sample()), strict=True):
        # A still is decided as if the robot had just started: the frame, preprocessed, repeated in the stack.
        stack = np.stack([policy.contract.preprocess(frame.depth)] * policy.contract.frames)
        q = policy.agent.q_values(stack[None], explore=False)[0]
        assert d["action"] == int(q.argmax()) and np.allclose(d["q_values"], q, atol=1e-3)
        assert 0.3 < d["valid_fraction"] < 1.0  # real Kinect frames have holes
    strip = cv2.imread(str(tmp_path / "strip.png"))
    assert strip is not None and strip.shape[1] > strip.shape[0]
    assert sum(summary["actions"].values()) == 3


def test_a_bag_is_replayed_at_the_policys_decision_rate_and_an_empty_frame_is_a_stop(checkpoint, tmp_path):
    real = [f.depth for f in read_tum(bundled_sample())]
    topic = BridgeConfig().depth.name
    t0 = 1_700_000_000_000_000_000
    with BagWriter(tmp_path / "bag") as bag:
        for i in range(60):  # 2 s at 30 Hz
            stamp = t0 + round(i * 1e9 / 30)
            bag.write(topic, DepthImage.from_metres(real[i % 2], stamp, "camera_depth_optical_frame"), log_ns=stamp)
    frames = list(recorded_depth(tmp_path / "bag"))
    assert len(frames) == 60
    decisions, seen = replay(load_policy(checkpoint), iter(frames))
    assert [d.index for d in decisions] == list(range(0, 60, 6)) and len(seen) == 10  # 5 Hz out of 30 Hz
    frames[30] = (frames[30][0], np.zeros_like(frames[30][1]))  # a frame with no valid depth
    decisions, _ = replay(load_policy(checkpoint), iter(frames))
    stop = decisions[5]
    assert (stop.index, stop.action, stop.v, stop.reason) == (30, None, 0.0, "invalid depth")
    assert all(d.action is not None for d in decisions if d.index != 30)


def test_twin_eval_of_a_missing_recording_is_a_one_line_error(checkpoint, tmp_path):
    r = subprocess.run([sys.executable, "-m", "twin.cli", "eval", str(checkpoint), "--recording",
                        str(tmp_path / "nothing"), "--out", str(tmp_path / "out")], capture_output=True, text=True)
    assert r.returncode == 2 and "nothing" in r.stderr and "Traceback" not in r.stderr
