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


def _row(scenes: str, sensor: str, success: float, **extra) -> dict:
    return {"scenes": scenes, "scene_seed": 1000, "sensor": sensor, "episodes": 20, "success_rate": success,
            "collisions_per_100m": 2.0, "mean_distance_before_end_m": 20.0, **extra}


def test_the_card_sets_each_row_beside_the_blind_circle_and_names_the_rows_that_do_not_beat_it(trained, tmp_path):
    rows = [_row("open_few", "clean", 0.65), _row("cafe", "realsense", 0.35), _row("cafe", "clean", 0.40)]
    references = [_row("open_few", "clean", 0.60, policy="circle"), _row("cafe", "clean", 0.40, policy="circle"),
                  _row("cafe", "clean", 0.0, policy="random")]
    _, card = ship(trained, "beside", tmp_path, evaluation=rows, references=references, progress=False)
    text = card.read_text()
    assert "| open_few (scene seed 1000) | clean | 20 | 65% | 2.0 | 20.0 | 60% |" in text
    assert "| cafe (scene seed 1000) | realsense | 20 | 35% | 2.0 | 20.0 | 40% |" in text
    assert "| random | cafe (scene seed 1000) | 20 | 0% | 2.0 | 20.0 |" in text
    verdict = next(x for x in text.splitlines() if x.startswith("**Not above the blind circle:**"))
    # A tie does not beat it; open_few's 65 % against 60 % does.
    assert "cafe under realsense (35% against 40%)" in verdict and "cafe under clean (40% against 40%)" in verdict
    assert "open_few" not in verdict


def test_a_card_whose_rows_all_beat_the_circle_or_have_no_circle_beside_them_warns_of_nothing(trained, tmp_path):
    rows = [_row("open_few", "clean", 0.65), _row("office", "clean", 0.0)]
    _, card = ship(trained, "clear", tmp_path, evaluation=rows,
                   references=[_row("open_few", "clean", 0.60, policy="circle")], progress=False)
    text = card.read_text()
    assert "Not above the blind circle" not in text
    assert "| office (scene seed 1000) | clean | 20 | 0% | 2.0 | 20.0 | - |" in text


def test_a_shipped_policy_exported_again_keeps_its_weights_and_provenance_and_gets_a_new_card(trained, tmp_path):
    policy_file, _ = ship(trained, "again", tmp_path, evaluation=[], progress=False)
    before = torch.load(policy_file, weights_only=False)
    _, card = ship(policy_file, "again", tmp_path, evaluation=[_row("cafe", "clean", 0.5)], progress=False)
    after = torch.load(policy_file, weights_only=False)
    assert after["trained"] == before["trained"] and after["trained"]["source"] == str(trained)
    assert all(torch.equal(after["agent"]["online"][k], v) for k, v in before["agent"]["online"].items())
    assert "| cafe (scene seed 1000) | clean | 20 | 50% |" in card.read_text()
    copied, _ = ship(policy_file, "copy", tmp_path / "elsewhere", evaluation=[], progress=False)
    assert torch.load(copied, weights_only=False)["trained"] == before["trained"]


def test_an_export_evaluates_the_random_policy_and_the_circle_beside_it_on_each_pairs_scenes(trained, tmp_path):
    scene = SMALL["scenes"]
    _, card = ship(trained, "measured", tmp_path / "out", pairs=[(scene, "clean")], episodes=1, progress=False)
    text = card.read_text()
    assert f"| {scene} (scene seed 1000) | clean | 1 |" in text
    for baseline in ("random", "circle"):
        assert f"| {baseline} | {scene} (scene seed 1000) | 1 |" in text
    rows_file = card_rows_file(trained, "measured")  # it served only while the export ran
    assert not rows_file.exists() and not rows_file.with_name(rows_file.name + ".lock").exists()


@pytest.mark.parametrize("pairs, message", [("open_few", "'open_few' is not FAMILY:SENSOR"),
                                            ("open_few:lidar", "--eval-pairs: unknown sensor 'lidar'")])
def test_a_malformed_eval_pair_is_a_one_line_error_before_anything_is_written(trained, tmp_path, pairs, message):
    r = subprocess.run([sys.executable, "-m", "twin.cli", "export-policy", str(trained), "--name", "bad",
                        "--eval-pairs", pairs, "--out-dir", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())
