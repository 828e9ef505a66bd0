"""Shipped policies: evaluation-only weights under 12 MB that act like the checkpoint, a model card, names."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

import policy.checkpoint as checkpoint_module
from policy.checkpoint import CheckpointError, load_policy, policies_dir, shipped_names
from policy.config import make_config
from policy.run import train
from policy.shipped import EVAL_ONLY_FORMAT, card_rows_file, ship

SMALL = dict(scenes="real_a_two_boxes_wall", learning_starts=30, replay_capacity=500, checkpoint_every=5,
             max_steps=40)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    return train(make_config(algo="lnd3qn", steps=80, **SMALL), run, progress=False)


def test_the_evaluation_only_file_is_small_and_acts_like_the_checkpoint(trained, tmp_path):
    rows = [{"scenes": "open_few", "scene_seed": 1000, "sensor": "clean", "episodes": 1, "success_rate": 0.0,
             "collisions_per_100m": 12.5, "mean_distance_before_end_m": 3.2}]
    policy_file, card = ship(trained, "tiny", tmp_path, evaluation=rows, progress=False)
    assert policy_file.stat().st_size <= 12e6 and policy_file.stat().st_size < trained.stat().st_size / 5
    state = torch.load(policy_file, weights_only=False)
    assert state["format"] == EVAL_ONLY_FORMAT and not [k for k in state["agent"]["online"] if "sigma" in k]
    assert all(v.dtype == torch.bfloat16 for v in state["agent"]["online"].values() if v.is_floating_point())
    full, shipped = load_policy(trained), load_policy(policy_file)
    assert shipped.contract == full.contract
    frames, (h, w) = full.contract.frames, full.contract.size
    obs = np.random.default_rng(0).uniform(0, 6, (16, frames, h, w)).astype(np.float32)
    q_full, q_shipped = full.agent.q_values(obs), shipped.agent.q_values(obs)
    assert np.abs(q_full - q_shipped).max() <= 0.02 * np.abs(q_full).max() + 1e-3
    text = card.read_text()
    assert "| open_few (scene seed 1000) | clean | 1 | 0% | 12.5 | 3.2 |" in text
    assert "4 stacked depth frames" in text and "lnd3qn" in text


def test_a_shipped_policy_is_found_by_name_and_an_unknown_name_lists_the_shipped_ones(trained, tmp_path,
                                                                                     monkeypatch):
    ship(trained, "tiny_named", tmp_path, evaluation=[], progress=False)
    monkeypatch.setattr(checkpoint_module, "policies_dir", lambda: tmp_path)
    assert load_policy("tiny_named").path == tmp_path / "tiny_named.pt"
    with pytest.raises(CheckpointError, match="shipped: tiny_named"):
        load_policy("no_such_policy")


def test_an_evaluation_only_policy_can_start_a_training_run(trained, tmp_path):
    policy_file, _ = ship(trained, "seed_weights", tmp_path, evaluation=[], progress=False)
    ckpt = train(make_config(algo="lnd3qn", steps=20, init_from=str(policy_file), **SMALL), tmp_path / "run",
                 progress=False)
    assert torch.load(ckpt, weights_only=False)["config"]["init_from"] == str(policy_file)


def test_the_model_card_of_a_fine_tuned_policy_names_every_training_that_made_it_oldest_first(trained, tmp_path):
    import shutil

    start = tmp_path / "start.pt"
    shutil.copy(trained, start)
    tuned = train(make_config(algo="lnd3qn", steps=20, init_from=str(start), **SMALL), tmp_path / "tuned",
                  progress=False)
    first = torch.load(trained, weights_only=False)
    _, card = ship(tuned, "tuned", tmp_path, evaluation=[], progress=False)
    line = next(x for x in card.read_text().splitlines() if x.startswith("- trained in stages: "))
    assert line == (f"- trained in stages: real_a_two_boxes_wall (clean; {first['episode']} episodes, 80 env steps)"
                    f" -> real_a_two_boxes_wall (clean; {torch.load(tuned, weights_only=False)['episode']} episodes,"
                    f" 20 env steps)")
    start.unlink()  # where the earlier training is gone, the card names only what it can read
    _, card = ship(tuned, "tuned_alone", tmp_path, evaluation=[], progress=False)
    assert "trained in stages" not in card.read_text()


def test_an_export_keeps_its_rows_beside_the_checkpoint_and_none_with_a_warning_where_it_cannot_write(
        tmp_path, monkeypatch, caplog):
    checkpoint = tmp_path / "run" / "checkpoint.pt"
    checkpoint.parent.mkdir()
    assert card_rows_file(checkpoint, "mine") == tmp_path / "run" / "mine.card_rows.json"
    # Simulated: a read-only folder cannot be made here, where the tests run as root.
    monkeypatch.setattr("policy.shipped.os.access", lambda path, mode: False)
    with caplog.at_level("WARNING", logger="policy.shipped"):
        assert card_rows_file(checkpoint, "mine") is None
    assert "read-only" in caplog.text and str(checkpoint.parent) in caplog.text


@pytest.mark.parametrize("name", shipped_names() or ["(none shipped)"])
def test_every_shipped_policy_loads_fits_12_mb_and_has_its_model_card(name):
    if name == "(none shipped)":
        pytest.skip("no policy in assets/policies")
    path = policies_dir() / f"{name}.pt"
    assert path.stat().st_size <= 12 * 1024 * 1024
    policy = load_policy(name)
    assert policy.contract.frames >= 1 and len(policy.contract.actions) >= 2
    card = (policies_dir() / f"{name}.md").read_text()
    assert "Held-out evaluation" in card and "stereo" in card and "kinect" in card


def test_twin_eval_of_an_unknown_policy_name_is_a_one_line_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "twin.cli", "eval", "no_such_policy", "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "no_such_policy" in r.stderr and "shipped:" in r.stderr
    assert "Traceback" not in r.stderr


def test_the_demo_drives_a_trained_policy_through_a_cafe_no_training_saw(trained, tmp_path):
    r = subprocess.run([sys.executable, "-m", "twin.cli", "demo", "--steps", "2", "--train-steps", "0", "--no-gap",
                        "--trained-policy", str(trained), "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "trained_policy" / "eval.json").read_text())
    assert summary["config"]["scenes"] == "cafe" and summary["config"]["scene_seed"] >= 100_000  # held out
    assert summary["per_episode"][0]["length"] >= 1
    assert (tmp_path / "trained_policy" / "episode.webm").read_bytes()[:4] == b"\x1a\x45\xdf\xa3"
    assert "trained policy in an unseen cafe" in r.stdout
