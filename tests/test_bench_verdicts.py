"""The verdicts bench/learning.py and bench/ablations.py print under their tables (the benchmarks themselves take
hours and are not tests)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "bench"))
from learning import paper_ordering, tables


def test_the_papers_ordering_reproduces_only_when_each_algorithm_strictly_beats_the_next():
    assert paper_ordering({"dqn": 0.1, "ddqn": 0.3, "d3qn": 0.4, "lnd3qn": 0.5}) == (
        "Ordering by mean success: lnd3qn (50%) > d3qn (40%) > ddqn (30%) > dqn (10%); "
        "the paper's (LND3QN > D3QN > DDQN > DQN) reproduces here.")
    tie = paper_ordering({"lnd3qn": 0.5, "d3qn": 0.5, "dqn": 0.1})
    assert "lnd3qn (50%) = d3qn (50%) > dqn (10%)" in tie and tie.endswith("does not reproduce here.")
    assert paper_ordering({"lnd3qn": 0.2, "d3qn": 0.35}).startswith("Ordering by mean success: d3qn (35%) > lnd3qn")
    assert "does not reproduce" in paper_ordering({"lnd3qn": 0.9})  # one algorithm orders nothing


def test_the_learning_table_without_results_says_that_nothing_is_measured_yet():
    assert tables({"units": {}}).startswith("no finished units yet")


def test_the_sensor_shift_is_judged_against_the_better_of_clean_and_the_training_sensor():
    from learning import PROTOCOL

    # Seen in a curriculum trained under RealSense noise: clean depth, which it never saw, scored 10 %.
    success = {"clean": 0.10, "realsense": 0.55, "stereo": 0.20, "kinect": 0.15}

    def row(sensor: str, rate: float, family: str = "open_many") -> dict:
        return {"scenes": family, "sensor": sensor, "success_rate": rate, "collisions_per_100m": 1.0,
                "mean_distance_before_end_m": 10.0, "episodes": 20}

    unit = {"settings": PROTOCOL, "train_minutes": 1.0,
            "evaluation": [*(row(s, r) for s, r in success.items()), row("realsense", 0.8, "office"),
                           row("realsense", 0.8, "cafe")]}
    circle = {"scenes": "cafe", "success_rate": 0.4, "episodes": 20}
    text = tables({"units": {"curriculum/randomised/s0": unit}}, blind={"cafe": circle})
    other = tables({"units": {"curriculum/randomised/s0": unit}}, blind={"cafe": {**circle, "episodes": 50}})
    assert "| cafe | realsense | 1 | 80% | 1.0 | 10.0 | – |" in other  # other episodes: not set beside
    assert "| cafe | realsense | 1 | 80% | 1.0 | 10.0 | 40% |" in text  # the blind circle's, beside
    assert "| office | realsense | 1 | 80% | 1.0 | 10.0 | – |" in text  # not measured
    assert "- stereo keeps 36% of unshifted success (realsense, the better of clean" in text
    assert "- kinect keeps 27% of unshifted success" in text and "PASS" not in text.split("- stereo")[1]
    assert "- open_many: success 55% (needs >= 90%): FAIL" in text
    assert "- office: success 80% (needs >= 70%): PASS" in text


def test_a_learning_run_away_from_the_protocols_settings_keeps_its_own_results_and_judges_nothing(tmp_path):
    import json
    import subprocess

    from learning import PROTOCOL, settings_tag

    assert settings_tag(PROTOCOL) == "" and settings_tag({**PROTOCOL, "scale": 0.05}) == "scale0.05"
    results = tmp_path / "learning.json"
    script = Path(__file__).parents[1] / "bench" / "learning.py"
    run = [sys.executable, str(script), "--parts", "curriculum", "--seeds", "0", "--max-steps", "10",
           "--eval-episodes", "1", "--replay-capacity", "2000", "--threads", "1", "--quiet",
           "--results", str(results), "--out", str(tmp_path / "runs")]
    done = subprocess.run([*run, "--scale", "0.001"], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    (key, unit), = json.loads(results.read_text())["units"].items()
    assert key == "curriculum/randomised/s0"
    assert unit["settings"] == {"scale": 0.001, "max_steps": 10, "replay_capacity": 2000, "eval_episodes": 1}
    assert "--scale 0.001 --max-steps 10 --replay-capacity 2000 --eval-episodes 1" in unit["command"]
    table = subprocess.run([sys.executable, str(script), "--results", str(results), "--table"],
                           capture_output=True, text=True, timeout=120).stdout
    assert table.startswith("Not the protocol (scale0.001_max-steps10_replay-capacity2000_eval-episodes1)")
    assert "- open_many: success" in table and "not judged" in table
    assert "PASS" not in table and "FAIL" not in table
    before = results.read_bytes()
    other = subprocess.run([*run, "--scale", "0.002"], capture_output=True, text=True, timeout=300)
    assert other.returncode != 0 and "Traceback" not in other.stderr
    assert f"{results}: units.curriculum/randomised/s0.settings" in other.stderr
    assert results.read_bytes() == before  # the result measured otherwise is kept


def test_a_background_learning_run_stops_on_sigint_and_says_the_same_command_resumes(tmp_path):
    import signal
    import subprocess
    import time

    script = Path(__file__).parents[1] / "bench" / "learning.py"
    stage = tmp_path / "runs" / "curriculum" / "s0" / "1_open_many"
    # A worker started with `nohup ... &` inherits an ignored SIGINT; `kill -INT` must still stop it.
    worker = subprocess.Popen(
        [sys.executable, str(script), "--parts", "curriculum", "--seeds", "0", "--scale", "0.01", "--quiet",
         "--threads", "1", "--results", str(tmp_path / "learning.json"), "--out", str(tmp_path / "runs")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    deadline = time.monotonic() + 300
    while not (stage / "config.json").exists() and worker.poll() is None and time.monotonic() < deadline:
        time.sleep(0.5)
    time.sleep(3)
    worker.send_signal(signal.SIGINT)
    _, err = worker.communicate(timeout=300)
    assert worker.returncode == 130, err[-3000:]
    assert "the same command resumes" in err and "Traceback" not in err
    assert not (tmp_path / "learning.json").exists()  # nothing half-measured is stored


def test_the_baselines_run_stores_each_cell_once_and_its_table_shows_them_per_sensor(tmp_path):
    import json
    import subprocess

    results = tmp_path / "baselines.json"
    script = Path(__file__).parents[1] / "bench" / "baselines.py"
    run = [sys.executable, str(script), "--results", str(results), "--episodes", "1", "--quiet"]
    bad = subprocess.run([*run, "--policies", "oracle,nobody"], capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "--policies" in bad.stderr and "Traceback" not in bad.stderr
    done = subprocess.run([*run, "--policies", "oracle,random", "--sensors", "clean,kinect"], capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    cells = json.loads(results.read_text())["cells"]
    # The oracle reads no depth: one clean cell; random gets one per sensor.
    assert sorted(cells) == ["oracle|open_few|clean|1", "random|open_few|clean|1", "random|open_few|kinect|1"]
    again = subprocess.run([*run, "--policies", "random", "--sensors", "clean"], capture_output=True, text=True,
                           timeout=120)
    assert again.returncode == 0 and again.stdout == ""  # a finished cell is skipped
    table = subprocess.run([sys.executable, str(script), "--results", str(results), "--table"],
                           capture_output=True, text=True, timeout=120).stdout
    rows = {line.split("|")[1].strip(): line for line in table.splitlines()[2:]}
    assert rows.keys() == {"random", "oracle"}
    assert f"| {cells['oracle|open_few|clean|1']['success_rate']:.2f} | – | – | – |" in rows["oracle"]


def test_the_baselines_run_names_a_depth_planner_with_another_memory_in_a_row_of_its_own(tmp_path):
    import json
    import subprocess

    results = tmp_path / "baselines.json"
    script = Path(__file__).parents[1] / "bench" / "baselines.py"
    done = subprocess.run([sys.executable, str(script), "--results", str(results), "--episodes", "1", "--quiet",
                           "--policies", "planner", "--sensors", "clean", "--memory-frames", "2"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    (key, cell), = json.loads(results.read_text())["cells"].items()
    assert key == "planner (2-frame memory)|open_few|clean|1" and cell["command"].endswith("--memory-frames 2")
    bad = subprocess.run([sys.executable, str(script), "--results", str(results), "--memory-frames", "0"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "--memory-frames" in bad.stderr and "Traceback" not in bad.stderr


def test_the_ablation_table_pairs_a_shielded_variant_with_its_own_weights_unshielded():
    from ablations import table

    def row(seed: int, shielded: float, unshielded: float | None) -> dict:
        r = {"variant": "v_shield", "seed": seed, "steps": 100, "success_rate": shielded, "collisions_per_100m": 1.0,
             "mean_distance_before_end_m": 10.0, "reward_mean": 5.0, "train_minutes": 1.0,
             "family": "open_few", "scene_generator": "1.1", "agent": {"shield": 0.5}}
        return r if unshielded is None else {**r, "unshielded": {"success_rate": unshielded}}

    text = table({"trials": {"a": row(0, 0.8, 0.4), "b": row(1, 0.6, 0.2), "c": row(2, 0.7, None)}})
    assert "v_shield, 100 steps, the same weights with the shield off (2 seed(s)): success 0.30 against 0.70" in text


def test_the_ablation_table_sets_success_on_the_training_scenes_beside_the_same_trials_held_out_success():
    from ablations import table

    def row(seed: int, held_out: float, own: float | None) -> dict:
        r = {"variant": "v", "seed": seed, "steps": 100, "success_rate": held_out, "collisions_per_100m": 1.0,
             "mean_distance_before_end_m": 10.0, "reward_mean": 5.0, "train_minutes": 1.0,
             "family": "open_few", "scene_generator": "1.1", "agent": {}}
        return r if own is None else {**r, "training_scenes": {"success_rate": own}}

    text = table({"trials": {"a": row(0, 0.2, 0.6), "b": row(1, 0.4, 0.5), "c": row(2, 0.9, None)}})
    assert "v, 100 steps, on its own training scenes (2 seed(s)): success 0.55 against 0.30 held out" in text
    assert "shield off" not in text


def test_the_ablation_table_gives_the_judging_planners_mean_verdicts_beside_the_judged_trials():
    from ablations import judge_driving_config, judged_config, table

    def row(seed: int, judged: dict | None) -> dict:
        r = {"variant": "v", "seed": seed, "steps": 100, "success_rate": 0.5, "collisions_per_100m": 1.0,
             "mean_distance_before_end_m": 10.0, "reward_mean": 5.0, "train_minutes": 1.0,
             "family": "open_few", "scene_generator": "1.1", "agent": {}, "train": {}}
        return r if judged is None else {**r, "judged": {"success_rate": 0.5, "judged": judged}}

    verdicts = [{"memory_frames": 4, "steps": 900, "agreement": a, "unsafe_choice_share": u,
                 "no_safe_action_share": n, "crashes": {"refused_escape": r, "unforeseen": 1, "no_escape_seen": 0},
                 "refused_escape_steps_before_crash": leads}
                for a, u, n, r, leads in ((0.6, 0.1, 0.02, 3, [1, 2, 9]), (0.8, 0.3, 0.04, 2, [4, 5]))]
    text = table({"trials": {"a": row(0, verdicts[0]), "b": row(1, verdicts[1]), "c": row(2, None)}})
    assert ("v, 100 steps, judged by a depth planner that remembers its frames (2 seed(s)): success 0.50 against "
            "0.50 held out; it took the planner's action in 0.70 of its steps, an action the planner found no "
            "escape after where another had one in 0.20, and was where no action had one in 0.03; 5 of its 7 crashes "
            "came after it refused the planner's last escape, a median of 4 steps before the crash") in text
    # the judge remembers what the policy sees
    assert judged_config(row(0, None), Path()).judge_memory == 4
    twelve = {**row(0, None), "train": {"frame_stack": 12}}
    assert judged_config(twelve, Path()).judge_memory == 12 and judged_config(twelve, Path()).scene_seed == 1000
    # with the judge driving, the policy is only scored: the table says so, and lays no crash at its door
    driven = {**row(0, None), "judge_driving": {"success_rate": 0.9, "judged": {**verdicts[0], "driver": "planner"}}}
    assert ("v, 100 steps, driven by the judging planner (its memory; the success is the planner's) with the "
            "policy only scored (1 seed(s)): success 0.90 against 0.50 when the policy drives; the policy would "
            "have taken the planner's action in 0.60 of the planner's steps, and one the planner found no escape "
            "after where another had one in 0.10; no action had one in 0.02\n"
            ) in table({"trials": {"a": driven}}) + "\n"
    assert judge_driving_config(twelve, Path()).judge_drives and judge_driving_config(twelve, Path()).judge_memory == 12


def test_the_ablation_table_names_the_variants_not_measured_yet_and_those_short_of_three_seeds():
    from ablations import DEFAULT_STEPS, VARIANTS, table

    def row(variant: str, seed: int) -> dict:
        return {"variant": variant, "seed": seed, "steps": DEFAULT_STEPS, "success_rate": 0.5,
                "collisions_per_100m": 1.0, "mean_distance_before_end_m": 10.0, "reward_mean": 5.0,
                "train_minutes": 1.0, "family": "open_few", "scene_generator": "1.1"}

    text = table({"trials": {"a": row("paper", 0), "b": row("tau0.01", 0), "c": row("tau0.01", 1),
                             "d": row("tau0.01", 2)}})
    line = next(line for line in text.splitlines() if line.startswith("Not measured yet"))
    unmeasured = line.split(": ", 1)[1].rstrip(".").split(", ")
    assert unmeasured == [name for name in VARIANTS if name not in ("paper", "tau0.01")]
    assert "Fewer than 3 seeds at 15000 steps (a screen, not a verdict): paper (1)." in text


def test_the_ablation_table_sets_each_variant_against_the_preset_on_the_seeds_both_ran():
    from ablations import PRESET_VARIANT, table

    def row(variant: str, seed: int, success: float) -> dict:
        return {"variant": variant, "seed": seed, "steps": 100, "success_rate": success,
                "collisions_per_100m": 1.0, "mean_distance_before_end_m": 10.0, "reward_mean": 5.0,
                "train_minutes": 1.0, "family": "open_few", "scene_generator": "1.1"}

    # The preset's seed 0 is its best: a variant run on seed 0 alone looks worse than the preset's mean.
    trials = [row(PRESET_VARIANT, 0, 0.7), row(PRESET_VARIANT, 1, 0.4), row(PRESET_VARIANT, 2, 0.5),
              row("v", 0, 0.6), row("v", 1, 0.6), row("w", 5, 0.9)]
    lines = {line.split(" | ")[0]: line for line in table({"trials": dict(enumerate(trials))}).splitlines()}
    assert "| 0.60 ± 0.00 | +0.05 over 2 seeds |" in lines["| v"]
    assert "| 0.53 ± 0.12 | – |" in lines[f"| {PRESET_VARIANT}"]
    assert "| 0.90 | – |" in lines["| w"]  # no seed in common with the preset


def test_the_ablation_table_leaves_partly_timed_trials_out_of_the_train_minutes_and_says_so():
    from ablations import PARTLY_TIMED, table

    def row(seed: int, minutes: float, **extra) -> dict:
        return {"variant": "tau0.01", "seed": seed, "steps": 100, "success_rate": 0.5, "collisions_per_100m": 1.0,
                "mean_distance_before_end_m": 10.0, "reward_mean": 5.0, "train_minutes": minutes,
                "family": "open_few", "scene_generator": "1.1", **extra}

    mixed = table({"trials": {"a": row(0, 40.0), "b": row(1, 50.0), "c": row(2, 8.0, **{PARTLY_TIMED: 12910})}})
    assert "| 45.0 ± 5.0 (2 of 3 timed in full) |" in mixed
    untimed = table({"trials": {"a": row(0, 8.0, **{PARTLY_TIMED: 12910})}})
    assert "| – (not timed in full) |" in untimed


def test_a_baseline_cell_measured_on_an_older_generators_scenes_is_left_out_then_measured_again_and_kept(tmp_path):
    import json
    import subprocess

    results = tmp_path / "baselines.json"
    old = {"scenes": "cafe", "sensor": "clean", "episodes": 1, "success_rate": 0.0, "policy": "random",
           "mean_distance_before_end_m": 1.0, "scene_generator": "1.1"}
    results.write_text(json.dumps({"cells": {"random|cafe|clean|1": old}}))
    script = Path(__file__).parents[1] / "bench" / "baselines.py"
    table = subprocess.run([sys.executable, str(script), "--results", str(results), "--table"],
                           capture_output=True, text=True, timeout=120).stdout
    assert "random" not in table and "1 cell(s) measured on scenes of an older generator are left out" in table
    done = subprocess.run([sys.executable, str(script), "--results", str(results), "--episodes", "1", "--quiet",
                           "--policies", "random", "--families", "cafe", "--sensors", "clean"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    cell = json.loads(results.read_text())["cells"]["random|cafe|clean|1"]
    assert cell["scene_generator"] == "1.2" and cell["measured_before"] == [old]


def test_every_ablation_variant_builds_an_agent_and_a_network_field_changes_only_the_network():
    from ablations import VARIANTS, agent_overrides

    from policy.agent import preset

    for algo, agent, _ in VARIANTS.values():
        preset(algo, **agent_overrides(algo, agent))  # an unknown key would raise here
    fp32 = preset("lnd3qn", **agent_overrides("lnd3qn", VARIANTS["tau0.01_plain_fp32"][1]))
    mixed = preset("lnd3qn", **agent_overrides("lnd3qn", VARIANTS["tau0.01_plain"][1]))
    assert not fp32.network.bfloat16 and mixed.network.bfloat16
    assert not fp32.network.leaky_aggregation and fp32.tau == mixed.tau == 0.01


def test_the_training_scenes_evaluation_drives_only_scenes_the_trial_trained_on(tmp_path):
    import json

    from ablations import training_scenes_config

    (tmp_path / "config.json").write_text(json.dumps({"seed": 2, "family_count": 8}))
    config = training_scenes_config({"family": "open_few", "eval_episodes": 20}, tmp_path)
    assert (config.scene_seed, config.family_count, config.episodes) == (2, 8, 8)
    (tmp_path / "config.json").write_text(json.dumps({"seed": 1, "family_count": 20}))
    assert training_scenes_config({"family": "open_few", "eval_episodes": 20}, tmp_path).episodes == 20


def test_the_benchmarks_refuse_seeds_that_are_not_distinct_integers_with_one_line_and_no_traceback():
    import subprocess

    bench = Path(__file__).parents[1] / "bench"
    for script, seeds in (("ablations.py", "0,x"), ("stock_dqn.py", "1.5"), ("learning.py", "2,2")):
        done = subprocess.run([sys.executable, str(bench / script), "--seeds", seeds], capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 2, done.stderr
        assert "argument --seeds: seeds" in done.stderr and repr(seeds) in done.stderr
        assert "Traceback" not in done.stderr


def test_the_ablation_table_names_the_variants_that_beat_the_blind_circle_on_the_same_scenes():
    from ablations import DEFAULT_STEPS, table

    def row(variant: str, seed: int, success: float, episodes: int = 20) -> dict:
        return {"variant": variant, "seed": seed, "steps": DEFAULT_STEPS, "success_rate": success,
                "collisions_per_100m": 1.0, "mean_distance_before_end_m": 10.0, "reward_mean": 5.0,
                "train_minutes": 1.0, "family": "open_few", "scene_generator": "1.1", "eval_episodes": episodes}

    blind = {"scenes": "open_few", "success_rate": 0.6, "episodes": 20}
    trials = {"a": row("paper", 0, 0.6), "b": row("tau0.01", 0, 0.5), "c": row("tau0.01", 1, 0.8),
              "d": row("tau0.01_plain", 0, 0.9, episodes=50)}  # other episodes than the circle's: left out
    text = table({"trials": trials}, blind)
    assert "succeeds in 0.60 of the same 20 held-out open_few episodes" in text
    assert "1 of 2 variants beat it on mean success: tau0.01." in text  # 0.65 > 0.60; equal is no better
    trials["c"] = row("tau0.01", 1, 0.6)
    assert "none of the 2 variants beats it on mean success." in table({"trials": trials}, blind)
    assert "blind policy" not in table({"trials": trials})  # not measured: no verdict


def test_the_ablation_table_marks_trials_resumed_before_the_replay_fix_and_a_rerun_replaces_only_those(tmp_path):
    from ablations import RESUMED_UNFILLED, set_aside, table, trial_due

    def row(seed: int, **extra) -> dict:
        return {"variant": "tau0.01", "seed": seed, "steps": 100, "success_rate": 0.5, "collisions_per_100m": 1.0,
                "mean_distance_before_end_m": 10.0, "reward_mean": 5.0, "train_minutes": 1.0,
                "family": "open_few", "scene_generator": "1.1", **extra}

    suspect = row(1, **{RESUMED_UNFILLED: [12280]})
    text = table({"trials": {"a": row(0), "b": suspect}})
    assert "| tau0.01 | 100 | 2 (1 ‡) |" in text
    assert "suspect until rerun: tau0.01 seed 1 at 100 steps (resumed at 12,280)." in text
    assert "‡" not in table({"trials": {"a": row(0)}})
    assert trial_due(None, False) and not trial_due(row(0), True) and not trial_due(suspect, False)
    assert trial_due(suspect, True)
    finished = tmp_path / "tau0.01_s1"
    finished.mkdir()
    (finished / "eval.json").write_text("{}")
    set_aside(finished)  # a finished suspect folder moves aside, kept, so training starts from scratch
    assert not finished.exists() and (tmp_path / "tau0.01_s1.suspect" / "eval.json").exists()
    finished.mkdir()
    (finished / "checkpoint.pt").write_text("")
    set_aside(finished)  # an interrupted rerun stays, to resume
    assert (finished / "checkpoint.pt").exists()


def test_an_ablation_ensemble_is_evaluated_beside_its_members_alone_stored_once_and_tabled(tmp_path):
    import json
    import subprocess

    from ablations import trial_dir

    from policy.config import make_config
    from policy.run import finish_run

    family, steps = "real_a_two_boxes_wall", 30
    for seed in (0, 1):
        finish_run(make_config(algo="lnd3qn", scenes=family, steps=steps, seed=seed, learning_starts=10**6,
                               replay_capacity=500, max_steps=15),
                   trial_dir(tmp_path / "out", "tau0.01_plain", seed, steps), progress=False)
    results = tmp_path / "ablations.json"
    run = [sys.executable, str(Path(__file__).parents[1] / "bench" / "ablations.py"), "--ensemble", "--variants",
           "tau0.01_plain", "--steps", str(steps), "--family", family, "--eval-episodes", "1", "--quiet",
           "--out", str(tmp_path / "out"), "--results", str(results)]
    missing = subprocess.run([*run, "--seeds", "0,2"], capture_output=True, text=True, timeout=300)
    assert missing.returncode == 0 and "holds no finished trial; skipped" in missing.stdout, missing.stderr
    assert not results.exists()
    done = subprocess.run([*run, "--seeds", "0,1"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    row = json.loads(results.read_text())["ensembles"][f"tau0.01_plain/s0+1/{steps}/{family}"]
    assert [m["seed"] for m in row["members"]] == [0, 1] and row["eval_episodes"] == 1
    assert all(0.0 <= m["success_rate"] <= 1.0 for m in row["members"]) and "collisions_per_100m" in row
    again = subprocess.run([*run, "--seeds", "0,1"], capture_output=True, text=True, timeout=300)
    assert "evaluated already; skipped" in again.stdout
    table = subprocess.run([*run[:2], "--table", "--results", str(results)], capture_output=True, text=True,
                           timeout=120).stdout
    alone = ", ".join(f"{m['success_rate']:.2f}" for m in row["members"])
    assert f"| tau0.01_plain | {steps} | 0,1 | {alone} |" in table


def test_the_planner_step_bench_times_each_config_against_the_first_and_refuses_a_bad_config(tmp_path):
    import json
    import subprocess

    script = Path(__file__).parents[1] / "bench" / "planner_step.py"
    out = tmp_path / "planner_step.json"
    bad = subprocess.run([sys.executable, str(script), "--configs", '{"x": {"no_such_field": 1}}', "--out", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "--configs" in bad.stderr and "Traceback" not in bad.stderr
    configs = '{"off": {}, "by part": {"pass_under_m": 0.26, "by_part": true}}'
    done = subprocess.run([sys.executable, str(script), "--steps", "3", "--rounds", "1", "--configs", configs,
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    result = json.loads(out.read_text())
    assert list(result["rows"]) == ["off", "by part"] and result["steps"] == 3
    assert result["rows"]["off"]["ratio"] == 1.0 and result["rows"]["by part"]["shield"]["by_part"] is True
    assert all(row["ms_per_step"] > 0 for row in result["rows"].values())
