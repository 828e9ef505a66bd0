"""Training runs: logs, checkpoints, same-seed reproducibility, resume without gaps, the CLI."""

from __future__ import annotations

import csv
import json
import math
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from policy.config import make_config
from policy.run import BudgetError, finish_run, resume, train
from policy.train import Trainer

SMALL = dict(scenes="real_a_two_boxes_wall", learning_starts=40, replay_capacity=1000, checkpoint_every=2,
             max_steps=60)


def rows(run_dir):
    with open(run_dir / "episodes.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_two_same_seed_runs_of_200_steps_give_identical_losses(tmp_path):
    losses = []
    for i in range(2):
        trainer = Trainer(make_config(algo="lnd3qn", steps=200, seed=5, **SMALL), tmp_path / str(i), progress=False)
        trainer.train()
        losses.append(trainer.losses)
    assert len(losses[0]) >= 150 and losses[0] == losses[1]
    assert [r["reward"] for r in rows(tmp_path / "0")] == [r["reward"] for r in rows(tmp_path / "1")]


def test_run_folder_holds_config_versions_log_tensorboard_and_checkpoint(tmp_path):
    ckpt = train(make_config(algo="d3qn", episodes=3, **SMALL), tmp_path, progress=False)
    assert json.loads((tmp_path / "config.json").read_text())["agent"]["algo"] == "d3qn"
    versions = json.loads((tmp_path / "versions.json").read_text())
    assert {"torch", "sapien", "gymnasium", "git_commit"} <= set(versions)
    assert [int(r["episode"]) for r in rows(tmp_path)] == [1, 2, 3]
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))
    state = torch.load(ckpt, weights_only=False)
    assert state["episode"] == 3 and not list(tmp_path.glob(".*tmp"))


def test_resume_continues_the_log_without_gaps_or_duplicates(tmp_path):
    train(make_config(algo="lnd3qn", episodes=4, **SMALL), tmp_path, progress=False)
    shutil.copy(tmp_path / "checkpoint.pt", tmp_path / "at4.pt")
    resume(tmp_path, progress=False, episodes=6)
    assert [int(r["episode"]) for r in rows(tmp_path)] == [1, 2, 3, 4, 5, 6]
    # A crash after episode 6 was logged but before its checkpoint: the log keeps 5 and 6.
    shutil.copy(tmp_path / "at4.pt", tmp_path / "checkpoint.pt")
    resume(tmp_path, progress=False, episodes=8)
    log = rows(tmp_path)
    assert [int(r["episode"]) for r in log] == list(range(1, 9))
    steps = [int(r["env_steps"]) for r in log]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)


def _interrupted_at(tmp_path, monkeypatch, steps: int) -> Trainer:
    """A run stopped by Ctrl-C once it has made `steps` env steps."""
    import policy.train as train_module

    trainer = Trainer(make_config(algo="lnd3qn", steps=400, seed=2, **SMALL), tmp_path, progress=False)

    def ctrl_c():
        if trainer.env_steps >= steps:
            raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(train_module.interrupts, "check", ctrl_c)
        with pytest.raises(train_module.TrainingInterrupted):
            trainer.train()
    return trainer


def _resumed(tmp_path, steps: int) -> Trainer:
    from policy.checkpoint import read_checkpoint

    trainer = Trainer(make_config(algo="lnd3qn", steps=steps, seed=2, **SMALL), tmp_path, progress=False)
    trainer.restore(read_checkpoint(tmp_path / "checkpoint.pt"))
    return trainer


def test_ctrl_c_keeps_the_replay_memory_and_the_resumed_run_learns_from_it_at_once(tmp_path, monkeypatch):
    from policy.train import REPLAY_FILE

    stopped = _interrupted_at(tmp_path, monkeypatch, 60)
    assert (tmp_path / REPLAY_FILE).exists()
    with np.load(tmp_path / REPLAY_FILE) as saved:  # numpy reads it back without tracktwin
        assert int(saved["env_steps"]) == stopped.env_steps
        assert (saved["0/_frame"] == stopped.replay.lanes[0]._frame).all()
    resumed = _resumed(tmp_path, stopped.env_steps + 20)
    before, after = stopped.replay.lanes[0], resumed.replay.lanes[0]
    assert len(after) == len(before) > SMALL["learning_starts"] and after.total == before.total
    for name in ("_frame", "_action", "_reward", "_terminal", "_has_next", "_episode_start"):
        assert (getattr(after, name) == getattr(before, name)).all(), name
    resumed.train()
    assert len(resumed.losses) >= 19  # about one update per step from the first step on: no refill
    assert not (tmp_path / REPLAY_FILE).exists()  # a finished run keeps no replay


def test_a_run_resumed_without_its_replay_memory_refills_it_before_learning_again(tmp_path, monkeypatch, caplog):
    from policy.replay import ParallelReplay
    from policy.train import REPLAY_FILE

    stopped = _interrupted_at(tmp_path, monkeypatch, 60)
    (tmp_path / REPLAY_FILE).unlink()
    first_updates = []

    def sample_spy(self, *args, **kwargs):
        first_updates.append(len(self))
        return real_sample(self, *args, **kwargs)

    real_sample = ParallelReplay.sample
    monkeypatch.setattr(ParallelReplay, "sample", sample_spy)
    resumed = _resumed(tmp_path, stopped.env_steps + 30)
    resumed.train()
    assert not resumed.losses and not first_updates  # 30 steps < learning_starts (40): none drawn from 1-30
    resumed = _resumed(tmp_path, stopped.env_steps + 80)
    resumed.train()
    assert resumed.losses and min(first_updates) >= SMALL["learning_starts"]


def test_a_replay_memory_saved_at_another_step_than_the_checkpoint_is_not_taken_back(tmp_path, monkeypatch,
                                                                                      caplog):
    import logging

    from policy.train import REPLAY_FILE

    stopped = _interrupted_at(tmp_path, monkeypatch, 30)
    shutil.copy(tmp_path / REPLAY_FILE, tmp_path / "early.npz")
    _interrupted_at(tmp_path, monkeypatch, 50)  # the run, started again here, stopped later: a later checkpoint
    shutil.copy(tmp_path / "early.npz", tmp_path / REPLAY_FILE)
    with caplog.at_level(logging.WARNING, logger="policy.train"):
        resumed = _resumed(tmp_path, 400)
    assert f"written at env step {stopped.env_steps}" in caplog.text and "not restored" in caplog.text
    assert len(resumed.replay) == 0


def test_a_finished_folder_asked_for_more_steps_goes_on_and_asked_for_fewer_is_refused(tmp_path):
    finish_run(make_config(algo="d3qn", steps=80, **SMALL), tmp_path, progress=False)
    first = torch.load(tmp_path / "checkpoint.pt", weights_only=False)["env_steps"]
    assert first >= 80
    finish_run(make_config(algo="d3qn", steps=80, **SMALL), tmp_path, progress=False)  # done: nothing runs
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["env_steps"] == first
    finish_run(make_config(algo="d3qn", steps=160, **SMALL), tmp_path, progress=False)
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=False)["env_steps"] >= 160
    assert json.loads((tmp_path / "config.json").read_text())["steps"] == 160
    steps = [int(r["env_steps"]) for r in rows(tmp_path)]
    assert steps == sorted(steps) and len(set(steps)) == len(steps)
    with pytest.raises(BudgetError, match="budget of 160 steps; asked for 80 steps"):
        finish_run(make_config(algo="d3qn", steps=80, **SMALL), tmp_path, progress=False)


def test_a_resumed_run_counts_the_training_time_of_every_session(tmp_path):
    import time

    from policy.run import training_minutes

    walls = []
    for steps in (80, 160):
        t = time.perf_counter()
        finish_run(make_config(algo="d3qn", steps=steps, **SMALL), tmp_path, progress=False)
        walls.append(time.perf_counter() - t)
        state = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
        assert state["timed_from_step"] == 0
        if steps == 80:
            first = state["train_seconds"]
    total = state["train_seconds"]
    assert 0 < first <= walls[0] and first < total <= first + walls[1]
    minutes, timed_from = training_minutes(tmp_path)
    assert minutes == round(total / 60, 1) and timed_from == 0


def test_a_run_resumed_from_a_checkpoint_without_a_clock_times_only_the_steps_after_it(tmp_path):
    from policy.checkpoint import save_checkpoint
    from policy.run import training_minutes

    finish_run(make_config(algo="d3qn", steps=80, **SMALL), tmp_path, progress=False)
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    for key in ("train_seconds", "timed_from_step"):  # as written before runs kept a clock
        del state[key]
    save_checkpoint(tmp_path / "checkpoint.pt", state)
    finish_run(make_config(algo="d3qn", steps=160, **SMALL), tmp_path, progress=False)
    assert training_minutes(tmp_path)[1] == state["env_steps"] > 0


def test_validation_keeps_the_best_greedy_policy_and_leaves_the_learning_unchanged(tmp_path):
    from policy.evaluate import EvalConfig, evaluate
    from policy.validation import score

    plain = Trainer(make_config(algo="lnd3qn", steps=200, seed=2, **SMALL), tmp_path / "plain", progress=False)
    plain.train()
    run = tmp_path / "validated"
    config = make_config(algo="lnd3qn", steps=200, seed=2, validate_every=50, validate_episodes=1, **SMALL)
    validated = Trainer(config, run, progress=False)
    validated.train()
    assert validated.losses == plain.losses  # validating draws nothing from training's generators

    with open(run / "validation.csv", newline="") as f:
        log = list(csv.DictReader(f))
    steps = [int(r["env_steps"]) for r in log]
    # Once per 50 steps after learning starts (40), at the first episode end past each mark, and at the end.
    assert [s // 50 for s in steps[:-1]] == [1, 2, 3] and steps[-1] == 200
    best_so_far = None
    for r in log:
        assert int(r["best"]) == int(best_so_far is None or score(r) > best_so_far)
        best_so_far = max(best_so_far or score(r), score(r))
    # best.pt holds the weights of the best row: evaluated on its own, it drives that row's episode again.
    best = [r for r in log if int(r["best"])][-1]
    again = evaluate(run / "best.pt", EvalConfig(scenes=SMALL["scenes"], episodes=1,
                                                 env=config.env), progress=False)
    assert (again["success_rate"], round(again["reward_mean"], 4)) == score(best)
    from policy.report import report

    report([run], tmp_path / "rep")
    assert cv2.imread(str(tmp_path / "rep" / "validation.png")).std() > 5

    resume(run, progress=False, steps=300)  # the best score comes back from the log: a worse row is not best
    with open(run / "validation.csv", newline="") as f:
        more = list(csv.DictReader(f))[len(log):]
    assert more and int(more[0]["env_steps"]) > 200
    assert int(more[0]["best"]) == int(score(more[0]) > best_so_far)


def test_the_autoreset_step_is_never_stored_as_a_transition(tmp_path):
    config = make_config(algo="lnd3qn", steps=40, **{**SMALL, "max_steps": 6, "learning_starts": 10**6})
    trainer = Trainer(config, tmp_path, progress=False)
    trainer.train()
    lane = trainer.replay.lanes[0]
    assert len(lane) == trainer.env_steps == 40  # one transition per env step, none for the resets
    entries = np.arange(lane.total - 1)
    transitions = entries[lane._has_next[entries]]
    assert (lane._episode_start[transitions] == lane._episode_start[transitions + 1]).all()
    assert len(np.unique(lane._episode_start[: lane.total])) == trainer.episode + 1  # the last one is running
    assert all(int(r["length"]) == 6 or r["collision"] == "1" for r in rows(tmp_path))  # truncated at max_steps


def test_parallel_envs_run_in_processes_and_log_every_envs_episodes(tmp_path):
    config = make_config(algo="d3qn", steps=100, envs=2, **{**SMALL, "max_steps": 20})
    trainer = Trainer(config, tmp_path, progress=False)
    trainer.train()
    log = rows(tmp_path)
    assert len(log) >= 4 and [int(r["episode"]) for r in log] == list(range(1, len(log) + 1))
    assert all(len(lane) > 0 for lane in trainer.replay.lanes) and trainer.losses
    assert trainer.env_steps >= 100


def test_init_from_copies_the_network_weights(tmp_path):
    first = train(make_config(algo="lnd3qn", episodes=1, **SMALL), tmp_path / "a", progress=False)
    trainer = Trainer(make_config(algo="lnd3qn", episodes=1, init_from=str(first), **SMALL), tmp_path / "b",
                      progress=False)
    saved = torch.load(first, weights_only=False)["agent"]["online"]
    for name, value in trainer.agent.online.state_dict().items():
        torch.testing.assert_close(value, saved[name])


def test_twin_train_cli_smoke_run(tmp_path):
    out = subprocess.run([sys.executable, "-m", "twin.cli", "train", "--algo", "dqn", "--scenes", "arena",
                          "--steps", "120", "--learning-starts", "60", "--replay-capacity", "500", "--max-steps",
                          "50", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "checkpoint.pt").exists() and rows(tmp_path)
    assert "sps=" in out.stderr  # the progress bar reports steps per second


def test_plain_aggregation_ablation_is_kept_in_the_checkpoint_and_named_in_the_report(tmp_path):
    from policy.agent import agent_config_from_dict, aggregation_network
    from policy.report import load_run

    network = aggregation_network("lnd3qn", "plain")
    ckpt = train(make_config(algo="lnd3qn", episodes=1, agent_overrides={"network": network}, **SMALL),
                 tmp_path / "run", progress=False)
    saved = agent_config_from_dict(torch.load(ckpt, weights_only=False)["agent"]["config"])
    assert saved.network.leaky_aggregation is False and saved.network.noisy and saved.network.layer_norm
    assert load_run(tmp_path / "run").algo == "lnd3qn (leaky_aggregation=False)"


def test_aggregation_for_an_algorithm_without_a_dueling_head_is_a_clear_error(tmp_path):
    out = subprocess.run([sys.executable, "-m", "twin.cli", "train", "--algo", "ddqn", "--aggregation", "plain",
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "dueling" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "episodes.csv").exists()


def test_unknown_scenes_argument_is_a_clear_error(tmp_path):
    out = subprocess.run([sys.executable, "-m", "twin.cli", "train", "--scenes", "moon_base", "--steps", "5",
                          "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "moon_base" in out.stderr and "Traceback" not in out.stderr


def test_resume_without_a_checkpoint_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        resume(tmp_path)


def test_eval_reports_success_reward_collision_rate_and_speed(tmp_path):
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate

    ckpt = train(make_config(algo="lnd3qn", episodes=2, **SMALL), tmp_path / "run", progress=False)
    config = EvalConfig(scenes="arena", episodes=3, env=EnvSetup(max_steps=40))
    a, b = evaluate(ckpt, config, progress=False), evaluate(ckpt, config, progress=False)
    assert a["per_episode"] == b["per_episode"]  # evaluation is deterministic
    assert {"success_rate", "reward_mean", "reward_sd", "collisions_per_100m", "mean_speed_mps"} <= set(a)
    assert 0.0 <= a["success_rate"] <= 1.0 and 0.0 < a["mean_speed_mps"] <= 1.21
    collisions = sum(e["collision"] for e in a["per_episode"])
    distance = sum(e["distance_m"] for e in a["per_episode"])
    assert a["collisions_per_100m"] == pytest.approx(100 * collisions / distance)
    random = evaluate(None, config, progress=False)
    assert random["checkpoint"] == "random" and random["episodes"] == 3
    assert random["collisions_by_kind"]  # the random policy hits something in these 3 episodes
    for summary in (a, random):  # each collision is counted once, under the kind of thing it hit
        hits = [e["hit"] for e in summary["per_episode"] if e["collision"]]
        assert sum(summary["collisions_by_kind"].values()) == len(hits)
        assert all(h.split("[")[0] in summary["collisions_by_kind"] for h in hits)


def test_eval_reports_each_actions_share_and_how_often_a_dithering_policy_swaps_its_turn():
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate_policy, turn_reversals
    from scenes.contract import ActionTable

    table = ActionTable().actions
    left, right = (next(i for i, a in enumerate(table) if a.component == "w" and a.value == sign * math.pi / 6)
                   for sign in (1, -1))

    def dithering(env):  # hard left, hard right, ... : the command in force swaps sides every step
        steps = iter(range(10_000))
        return lambda obs, info: left if next(steps) % 2 == 0 else right

    config = EvalConfig(scenes="arena", episodes=2, env=EnvSetup(max_steps=12))
    summary = evaluate_policy(dithering, None, config, progress=False)
    steps = sum(e["length"] for e in summary["per_episode"])
    share = [0.0] * len(table)
    share[left] = share[right] = 0.5
    assert summary["action_share"] == pytest.approx(share, abs=1.0 / steps)
    assert [e["turn_reversals"] for e in summary["per_episode"]] == [e["length"] - 1 for e in summary["per_episode"]]
    assert summary["turn_reversals_per_100_steps"] == pytest.approx(100.0 * (steps - 2) / steps)
    # Straight stretches between two turns to one side are no reversal; to the other side, one.
    assert turn_reversals([0.5, 0.0, 0.0, 0.5, 0.0, -0.2, -0.5]) == 1 and turn_reversals([0.0, 0.0]) == 0


def test_an_evaluation_grid_keeps_each_row_as_it_finishes_and_drives_only_what_is_not_there(tmp_path, monkeypatch):
    import policy.evaluate as evaluate_module
    from policy.env_setup import EnvSetup

    ckpt = train(make_config(algo="lnd3qn", episodes=1, **SMALL), tmp_path / "run", progress=False)
    rows_file, env, driven = tmp_path / "rows.json", EnvSetup(max_steps=5), []
    real_evaluate = evaluate_module.evaluate

    def counting(policy, config, **kw):
        driven.append((config.env.sensor, config.episodes))
        if len(driven) == 2 and config.episodes == 1:
            raise KeyboardInterrupt  # interrupted on the second row: the first is kept
        return real_evaluate(policy, config, **kw)

    monkeypatch.setattr(evaluate_module, "evaluate", counting)
    pairs = [("arena", "clean"), ("arena", "kinect")]
    with pytest.raises(KeyboardInterrupt):
        evaluate_module.evaluate_grid(ckpt, pairs, 1, env, progress=False, rows_file=rows_file)
    assert len(json.loads(rows_file.read_text())) == 1
    rows = evaluate_module.evaluate_grid(ckpt, pairs, 1, env, progress=False, rows_file=rows_file)
    assert driven == [("clean", 1), ("kinect", 1), ("kinect", 1)]  # the finished row was not driven again
    assert [(r["sensor"], r["episodes"]) for r in rows] == [("clean", 1), ("kinect", 1)]
    assert evaluate_module.evaluate_grid(ckpt, pairs, 1, env, progress=False, rows_file=rows_file) == rows
    assert len(driven) == 3
    evaluate_module.evaluate_grid(ckpt, pairs[:1], 2, env, progress=False, rows_file=rows_file)
    assert driven[-1] == ("clean", 2)  # another evaluation is driven
    copy = tmp_path / "elsewhere.pt"
    shutil.copy(ckpt, copy)  # the same weights under another path are the same policy
    assert evaluate_module.evaluate_grid(copy, pairs, 1, env, progress=False, rows_file=rows_file) == rows
    other = train(make_config(algo="lnd3qn", episodes=1, seed=1, **SMALL), tmp_path / "other", progress=False)
    evaluate_module.evaluate_grid(other, pairs[:1], 1, env, progress=False, rows_file=rows_file)
    assert len(driven) == 5  # other weights are another policy


def test_more_episodes_than_a_familys_scenes_drive_more_scenes_and_exact_repeats_are_counted_and_warned(caplog):
    from policy.agent import Agent, preset
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate_agent
    from scenes.contract import ObservationContract

    contract = ObservationContract()
    agent = Agent(preset("lnd3qn"), len(contract.actions), seed=0, device=torch.device("cpu"))
    family = evaluate_agent(agent, contract, EvalConfig(scenes="open_few", family_count=2, episodes=3,
                                                        env=EnvSetup(max_steps=3)), progress=False)
    assert len({e["scene"] for e in family["per_episode"]}) == 3 and family["repeated_episodes"] == 0
    one_scene = evaluate_agent(agent, contract, EvalConfig(scenes="env1_open", episodes=2, env=EnvSetup(max_steps=3)),
                               progress=False)
    assert one_scene["repeated_episodes"] == 1  # deterministic policy, clean depth, the same start
    assert "1 of 2 episodes repeat an earlier one exactly" in caplog.text


def test_eval_and_report_cli_write_json_video_png_csv_and_html(tmp_path):
    run = tmp_path / "run"
    train(make_config(algo="d3qn", episodes=3, **SMALL), run, progress=False)
    ev = subprocess.run([sys.executable, "-m", "twin.cli", "eval", str(run / "checkpoint.pt"), "--scenes",
                         "real_a_two_boxes_wall", "--episodes", "1", "--max-steps", "20", "--sensor", "realsense",
                         "--video", "--out", str(tmp_path / "eval")], capture_output=True, text=True, timeout=300)
    assert ev.returncode == 0, ev.stderr
    summary = json.loads((tmp_path / "eval" / "eval.json").read_text())
    assert summary["config"]["env"]["sensor"] == "realsense" and (tmp_path / "eval" / "episode.webm").stat().st_size > 0
    rep = subprocess.run([sys.executable, "-m", "twin.cli", "report", str(run), "--out", str(tmp_path / "rep")],
                         capture_output=True, text=True, timeout=300)
    assert rep.returncode == 0, rep.stderr
    for name in ("rewards.png", "boxplot.png", "success.png"):
        image = cv2.imread(str(tmp_path / "rep" / name))
        assert image is not None and image.std() > 5, name  # a picture, not an empty canvas
    with open(tmp_path / "rep" / "summary.csv", newline="") as f:
        (summary_row,) = list(csv.DictReader(f))
    episodes = rows(run)
    assert summary_row["algo"] == "d3qn" and int(summary_row["episodes"]) == len(episodes) == 3
    assert float(summary_row["reward_mean"]) == pytest.approx(np.mean([float(r["reward"]) for r in episodes]),
                                                              abs=1e-3)
    page = (tmp_path / "rep" / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 3 and "reward_iqr" in page


def test_eval_of_a_missing_checkpoint_is_a_clear_error(tmp_path):
    out = subprocess.run([sys.executable, "-m", "twin.cli", "eval", str(tmp_path / "nope.pt"), "--out",
                          str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 2 and "checkpoint not found" in out.stderr and "Traceback" not in out.stderr


def _train_process(out, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "twin.cli", "train", "--scenes", "real_a_two_boxes_wall",
                             "--steps", "5000", "--learning-starts", "20", "--max-steps", "30", "--out", str(out),
                             *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_ctrl_c_while_training_saves_a_checkpoint_that_resume_continues(tmp_path):
    import signal
    import time

    from policy.checkpoint import read_checkpoint

    p = _train_process(tmp_path)
    end = time.time() + 120
    while time.time() < end and len(rows(tmp_path) if (tmp_path / "episodes.csv").exists() else []) < 2:
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "interrupted at episode" in out and f"--resume {tmp_path}" in out
    assert "Fatal Python error" not in err and "Traceback" not in err
    state = read_checkpoint(tmp_path / "checkpoint.pt")
    assert state["episode"] >= 2 and state["env_steps"] > 0
    logged = len(rows(tmp_path))
    done = subprocess.run([sys.executable, "-m", "twin.cli", "train", "--resume", str(tmp_path), "--episodes",
                           str(logged + 2)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    log = rows(tmp_path)
    assert [int(r["episode"]) for r in log] == list(range(1, logged + 3))  # continued, nothing lost or twice


@pytest.mark.parametrize("delay_s", [1.5, 2.5, 3.5])
def test_ctrl_c_in_the_first_seconds_ends_the_run_cleanly(tmp_path, delay_s):
    import signal
    import time

    p = _train_process(tmp_path)
    time.sleep(delay_s)  # imports, the scene, the first render: where a swallowed Ctrl-C once went unnoticed
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)  # it ends: no hang, no training on as if nothing happened
    assert p.returncode in (130, -signal.SIGINT), err
    assert "Segmentation fault" not in err and "Fatal Python error" not in err and "Traceback" not in err


def test_the_progress_bar_ends_at_its_total_and_no_learning_is_a_warning(tmp_path):
    run = subprocess.run([sys.executable, "-m", "twin.cli", "train", "--scenes", "real_a_two_boxes_wall",
                          "--steps", "45", "--learning-starts", "1000", "--max-steps", "20", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "45/45" in run.stderr.replace("\r", "\n").splitlines()[-2]  # the bar's last state: its total
    assert "no learning updates were made" in run.stderr and "learning_starts (1000)" in run.stderr


def test_the_report_draws_learning_curves_shows_each_config_and_compares_with_the_random_policy(tmp_path):
    run = tmp_path / "run"
    train(make_config(algo="lnd3qn", episodes=4, seed=3, **SMALL), run, progress=False)
    from policy.episode_log import read_log

    learning = read_log(run / "learning.csv")
    assert learning and all(np.isfinite(float(r["loss"])) and np.isfinite(float(r["q_mean"])) for r in learning)
    assert [int(r["updates"]) for r in learning] == sorted(int(r["updates"]) for r in learning)
    rep = subprocess.run([sys.executable, "-m", "twin.cli", "report", str(run), "--out", str(tmp_path / "rep"),
                          "--eval-episodes", "2", "--eval-scenes", "real_a_two_boxes_wall"],
                         capture_output=True, text=True, timeout=600)
    assert rep.returncode == 0, rep.stderr
    evaluation = json.loads((tmp_path / "rep" / "evaluation.json").read_text())
    assert set(evaluation) == {"random", "circle", "lnd3qn (run)"}
    assert all(v["episodes"] == 2 for v in evaluation.values())
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "Against the random policy and a blind circle" in page and "<h2>Config</h2>" in page
    assert "<td>3</td>" in page  # the seed
    assert "turn reversals / 100 steps" in page
    for name in ("learning.png", "evaluation.png", "driving.png"):
        assert cv2.imread(str(tmp_path / "rep" / name)).std() > 5, name


def test_n_step_target_copies_reward_scale_augmentation_huber_loss_priorities_and_clearance_penalty_train_end_to_end(
        tmp_path):
    out = subprocess.run([sys.executable, "-m", "twin.cli", "train", "--scenes", "real_a_two_boxes_wall", "--steps",
                          "90", "--learning-starts", "30", "--max-steps", "25", "--n-step", "3",
                          "--target-update-every", "10", "--reward-scale", "0.1", "--augment-shift", "4",
                          "--batch-size", "8", "--huber-delta", "1", "--grad-clip", "10",
                          "--priority-alpha", "0.6", "--clearance-penalty", "2",
                          "--clearance-margin", "0.5", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    env = json.loads((tmp_path / "config.json").read_text())["env"]
    assert (env["clearance_penalty"], env["clearance_margin"]) == (2.0, 0.5)
    from policy.checkpoint import read_checkpoint

    agent = read_checkpoint(tmp_path / "checkpoint.pt")["agent"]
    c = agent["config"]
    assert (c["n_step"], c["target_update_every"], c["reward_scale"], c["augment_shift"], c["batch_size"],
            c["huber_delta"], c["grad_clip"], c["priority_alpha"]) == (3, 10, 0.1, 4, 8, 1.0, 10.0, 0.6)
    assert agent["updates"] == 60  # one per env step after learning_starts


def test_the_overlapped_loop_learns_at_the_same_updates_per_step(tmp_path):
    trainer = Trainer(make_config(algo="d3qn", steps=80, overlap=True, learner_threads=1,
                                  **{**SMALL, "learning_starts": 20, "max_steps": 25}), tmp_path, progress=False)
    trainer.train()
    assert trainer.env_steps == 80 and len(trainer.losses) == 60  # one update per step after learning_starts
    assert [int(r["episode"]) for r in rows(tmp_path)] == list(range(1, len(rows(tmp_path)) + 1))


def test_updates_per_step_takes_that_many_learning_steps_per_env_step(tmp_path):
    trainer = Trainer(make_config(algo="d3qn", steps=80, updates_per_step=3,
                                  **{**SMALL, "learning_starts": 20, "max_steps": 25}), tmp_path, progress=False)
    trainer.train()
    assert trainer.env_steps == 80 and len(trainer.losses) == 3 * 60 == trainer.agent.updates
    with pytest.raises(ValueError, match="updates_per_step"):
        make_config(algo="d3qn", updates_per_step=0)


def test_prioritised_replay_learns_the_priorities_of_what_it_samples(tmp_path):
    trainer = Trainer(make_config(algo="lnd3qn", steps=80, agent_overrides={"priority_alpha": 0.6},
                                  **{**SMALL, "learning_starts": 20, "max_steps": 25}), tmp_path, progress=False)
    trainer.train()
    lane = trainer.replay.lanes[0]
    p = lane._priority[: lane.total]
    assert len(trainer.losses) == 60 and np.isfinite(trainer.losses).all()
    assert len(np.unique(np.round(p[p > 0], 6))) > 10  # TD errors, not the one initial priority
    assert trainer.agent.priority_beta() > trainer.agent.config.priority_beta  # annealing towards 1


def test_a_log_written_by_an_older_version_keeps_its_columns_when_a_resumed_run_appends(tmp_path):
    from policy.episode_log import LEARNING_FIELDS, CsvLog

    path = tmp_path / "learning.csv"
    path.write_text("episode,env_steps,updates,loss,q_mean\n1,10,5,0.5,1.0\n")
    with CsvLog(path, LEARNING_FIELDS) as log:
        log.write({"episode": 2, "env_steps": 20, "updates": 15, "loss": 0.4, "q_mean": 1.5, "teacher_agreement": 0.9})
    assert path.read_text().splitlines() == ["episode,env_steps,updates,loss,q_mean", "1,10,5,0.5,1.0",
                                             "2,20,15,0.4,1.5"]


def test_the_collision_reward_set_for_training_is_what_the_replay_learns_from(tmp_path):
    config = make_config(algo="lnd3qn", steps=150, collision_reward=-100.0,
                         **{**SMALL, "learning_starts": 1000})  # no learning: only what the env gave
    trainer = Trainer(config, tmp_path, progress=False)
    trainer.train()
    lane = trainer.replay.lanes[0]
    stored = lane._has_next[:lane.total]
    crashed = stored & lane._terminal[:lane.total]
    assert crashed.any() and np.all(lane._reward[:lane.total][crashed] == -100.0)
    assert np.all(lane._reward[:lane.total][stored & ~lane._terminal[:lane.total]] > -100.0)
    with pytest.raises(ValueError, match="collision_reward must be <= 0"):
        make_config(algo="lnd3qn", collision_reward=5.0)
