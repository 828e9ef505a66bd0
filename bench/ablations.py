"""What limits learning: a resumable grid of training variants x seeds, each evaluated on held-out scenes.

Every variant trains on a scene family (default open_few; the trial's seed is also its scene seed) for the
same number of env steps and is evaluated deterministically on 20 scenes of that family generated with a scene
seed training never used (1000). Results go to a JSON file one trial at a time (atomic), so the grid can be
stopped and run again: finished trials are skipped, an interrupted one resumes from its checkpoint. The queue
runs seed by seed, so a partial grid already holds a one-seed row for every variant. `--table` prints the
markdown table (means and SD over the seeds found, one row per variant and budget).

A variant that validates during training (`validate_every`) is judged by its best validated checkpoint
(best.pt, chosen on scene seed 500, never on the held-out scenes); its last checkpoint's figures are in the
row too, under `last_checkpoint`, and in the table's last column.

`--extend` measures a larger budget without paying again for the steps already trained: a trial with more
steps starts from a copy of the same variant and seed's longest finished shorter trial and goes on from its
checkpoint (a finished trial keeps no replay memory, so it refills: learning pauses for `learning_starts`
steps at the join). Its row names the trial it continued and counts both trainings' minutes.

Held-out figures compare only on the same scenes, so each row records the scene generator version its
held-out scenes came from, and the table shows only rows of today's generator. `--reevaluate` evaluates the
older rows' checkpoints again on today's held-out scenes (their first figures stay, under
`evaluated_before`; their training scenes stay what they were, `train_scene_generator`).

Usage: python bench/ablations.py [--steps 15000] [--seeds 0,1,2] [--variants a,b] [--threads 1] [--extend]
       python bench/ablations.py --reevaluate
       python bench/ablations.py --sensor-shift --variants a,b --seeds 0
       python bench/ablations.py --unshielded --variants a,b --seeds 0
       python bench/ablations.py --training-scenes --variants a,b --seeds 0
       python bench/ablations.py --table
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import shutil
from collections import Counter
from pathlib import Path

from baselines import blind_floor, blind_sentence  # bench/baselines.py
from learning import PARTLY_TIMED, mean_sd, paper_ordering, seed_list, train_minutes_cell  # bench/learning.py

from scenes.atomic import update_json_locked
from scenes.generate import UNRECORDED_VERSION, generator_version, on_current_scenes

RESULTS = Path(__file__).parent / "results" / "ablations.json"
DEFAULT_STEPS = 15_000
LEARNING_STARTS = 2000
"""Env steps each trial drives before its first update."""

CLONE_AGENT = {"tau": 0.01, "aggregation": "plain", "imitation_weight": 1.0, "td_weight": 0.0}
"""The behaviour clones' agent: the teacher's labels alone, no TD loss."""
SAFE_RANK_CLONE_AGENT = {**CLONE_AGENT, "augment_shift": 4, "safe_rank_weight": 1.0}
"""The best clone's agent: shift 4 and the safe-rank loss."""
MEM4_CLONE_TRAINING = {"teacher": "planner", "teacher_drive": 1.0, "teacher_memory": 4, "command_input": True}
"""DAgger from a planner that remembers the policy's 4 frames, the network seeing the command."""

RANGE_RANDOMISED_PROFILE = "randomization/profiles/realsense_range_randomised.yaml"
"""The RealSense model's ranges with its nearest and farthest reading randomised too."""

# name -> (algorithm, agent overrides, training overrides): what each row changes from the paper.
VARIANTS: dict[str, tuple[str, dict, dict]] = {
    "paper": ("lnd3qn", {}, {}),
    "tau0.01": ("lnd3qn", {"tau": 0.01}, {}),
    "tau0.01_plain": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"}, {}),
    "d3qn_tau0.01": ("d3qn", {"tau": 0.01}, {}),
    "ddqn_tau0.01": ("ddqn", {"tau": 0.01}, {}),
    "dqn_tau0.01": ("dqn", {"tau": 0.01}, {}),
    "tau0.01_plain_lr3e-4": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "lr": 3e-4}, {}),
    "tau0.01_plain_every2": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"}, {"train_every": 2}),
    # Two updates per env step: every2 (half an update per step) fell to 0.10, so the replay ratio may limit.
    "tau0.01_plain_upd2": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"}, {"updates_per_step": 2}),
    "tau0.01_plain_batch64": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "batch_size": 64}, {}),
    "tau0.01_plain_nstep3": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "n_step": 3}, {}),
    "tau0.01_plain_shift4": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "augment_shift": 4}, {}),
    "plain_hard1000": ("lnd3qn", {"aggregation": "plain", "target_update_every": 1000}, {}),
    "tau0.01_plain_rscale0.1": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "reward_scale": 0.1}, {}),
    "tau0.01_plain_per0.6": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "priority_alpha": 0.6}, {}),
    # The greedy policy acts with an average of the last ~1,000 updates' weights: the validations swing.
    "tau0.01_plain_avg0.999": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "average_decay": 0.999}, {}),
    # Validates every 1,000 steps on scene seed 500 and keeps the best (best.pt): the greedy policy swings.
    "tau0.01_plain_best": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"},
                           {"validate_every": 1000, "validate_episodes": 10}),
    # A depth planner labels every visited state; the agent adds DQfD's margin loss towards the labels.
    "tau0.01_plain_teacher10": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "imitation_weight": 10.0},
                                {"teacher": "planner"}),
    # 12 stacked frames (2.4 s) instead of 4: the depth planner with 4 / 12 / 60 frames of memory reaches
    # 80 / 90 / 100 % on held-out open_few, so memory limits what four frames allow.
    "tau0.01_plain_stack12": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"}, {"frame_stack": 12}),
    "tau0.01_plain_stack12_teacher10": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "imitation_weight": 10.0},
                                        {"teacher": "planner", "frame_stack": 12}),
    # The same, and the teacher drives at first (DAgger's beta: all steps at the start, none from half the budget).
    "tau0.01_plain_stack12_teacher10_drive1": ("lnd3qn", {"tau": 0.01, "aggregation": "plain",
                                                          "imitation_weight": 10.0},
                                               {"teacher": "planner", "frame_stack": 12, "teacher_drive": 1.0}),
    # Behaviour cloning, no TD loss: the planner drives at first and labels every state, and the agent learns
    # the labels alone (DAgger). What four frames (and the command) allow the network with a perfect signal.
    "tau0.01_plain_bc": ("lnd3qn", CLONE_AGENT, {"teacher": "planner", "teacher_drive": 1.0}),
    "tau0.01_plain_bc_command": ("lnd3qn", CLONE_AGENT,
                                 {"teacher": "planner", "teacher_drive": 1.0, "command_input": True}),
    # The same, taught by a planner that remembers only the policy's 4 frames (80 % held out on its own):
    # its labels are a function of what the student sees, so a student can match them exactly.
    "tau0.01_plain_bc_command_mem4": ("lnd3qn", CLONE_AGENT, MEM4_CLONE_TRAINING),
    # ...with DrQ's random shift: the clone matches 97 % of its replay's labels but 73 % on its own greedy
    # states; does augmentation close that gap, or is it the states themselves?
    "tau0.01_plain_bc_command_mem4_shift4": ("lnd3qn", {**CLONE_AGENT, "augment_shift": 4}, MEM4_CLONE_TRAINING),
    # ...and every action the planner found safe ranked a margin above every unsafe one: the label names one
    # of several near-tied actions, and 17 of 31 crashes came after the clone refused the planner's escape.
    "tau0.01_plain_bc_command_mem4_shift4_saferank1": ("lnd3qn", SAFE_RANK_CLONE_AGENT, MEM4_CLONE_TRAINING),
    # ...with a quarter of the hidden width (5120 x 128 instead of 5120 x 512 per stream): the mem4 clone fit 97 %
    # of its replay's labels but 73 % on its own states; a quarter of the heads' parameters for the same states.
    "tau0.01_plain_bc_command_mem4_shift4_saferank1_hidden128": ("lnd3qn", {**SAFE_RANK_CLONE_AGENT, "hidden": 128},
                                                                 MEM4_CLONE_TRAINING),
    # The safe-rank clone at full width with a shift of up to 8 pixels: 4 took the clone from 0.25 to 0.48,
    # while a quarter of the heads' width lost 0.18. Less capacity does not carry the fit to new states; does
    # more augmentation?
    "tau0.01_plain_bc_command_mem4_shift8_saferank1": ("lnd3qn", {**SAFE_RANK_CLONE_AGENT, "augment_shift": 8},
                                                       MEM4_CLONE_TRAINING),
    # The shift-4 clone seeing 12 frames and taught by a planner that remembers 12 (90 % held out on its own,
    # against 80 % for 4).
    "tau0.01_plain_stack12_bc_command_mem12_shift4": ("lnd3qn", {**CLONE_AGENT, "augment_shift": 4},
                                                      {**MEM4_CLONE_TRAINING, "teacher_memory": 12,
                                                       "frame_stack": 12}),
    # The network also sees the command in force (v, w): an action sets one of them and keeps the other, so
    # four depth frames alone do not tell what an action will do.
    "tau0.01_plain_command": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"}, {"command_input": True}),
    "tau0.01_plain_stack12_command": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"},
                                      {"frame_stack": 12, "command_input": True}),
    # A safety head learns the planner's per-action verdicts (is there a safe escape after this action?), and
    # the shield takes only actions it deems safe at even odds; `_head` learns the head but does not shield.
    "tau0.01_plain_safety1_shield0.5": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "safety_weight": 1.0,
                                                   "shield": 0.5}, {"teacher": "planner"}),
    "tau0.01_plain_safety1_shield0.5_command": ("lnd3qn", {"tau": 0.01, "aggregation": "plain",
                                                           "safety_weight": 1.0, "shield": 0.5},
                                                {"teacher": "planner", "command_input": True}),
    "tau0.01_plain_safety1_head": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "safety_weight": 1.0},
                                   {"teacher": "planner"}),
    # A collision costs 100 instead of the paper's 10: with -10, crashing at full speed after 60 steps earns more
    # than surviving all 500 at the slow speed, so the reward does not ask for what success measures.
    "tau0.01_plain_crash100": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"}, {"collision_reward": -100.0}),
    # A charge per step near walls and obstacles (2 at contact, none beyond 0.75 m, about the slowest turning
    # radius): 60 of 80 held-out crashes were into walls, often after turning too late.
    "tau0.01_plain_near2": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"}, {"clearance_penalty": 2.0}),
    # Trains on randomised RealSense depth (and lighting, materials, slip, persons): the sensor-shift runs.
    "tau0.01_plain_realsense_rand": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"},
                                     {"sensor": "realsense", "randomize": True}),
    # ...with the sensor's range limits randomised too (nearest 0.2-0.6 m, farthest 4-10 m): the shipped policy
    # kept 20 % under the Kinect model (0.5-4.5 m) but 50 % with the Kinect's far limit moved to 10 m.
    "tau0.01_plain_realsense_rand_range": ("lnd3qn", {"tau": 0.01, "aggregation": "plain"},
                                           {"sensor": "realsense", "randomize": True,
                                            "sensor_profile": RANGE_RANDOMISED_PROFILE}),
    # Learning in float32 throughout: the update's trunk and hidden layers run in bfloat16 (3 significant
    # digits) for speed, and the greedy policy fails even on its own training scenes about half the time.
    "tau0.01_plain_fp32": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "bfloat16": False}, {}),
    # Noisy layers start at a quarter of the default sigma (0.4): does less exploration noise help a learner
    # that drives its own training scenes no better than held-out ones?
    "tau0.01_plain_sigma0.1": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "sigma0": 0.1}, {}),
    # A faster target: tau 0.001 -> 0.01 was the largest lift measured, and at 15,000 steps the mean Q is still
    # rising linearly (values have not propagated); gamma 0.998 makes the discounted horizon the episode's 500
    # steps, so a crash costs what it costs success (at 0.99 a fast, risky drive out-earns a slow, safe one).
    "tau0.05_plain": ("lnd3qn", {"tau": 0.05, "aggregation": "plain"}, {}),
    "tau0.05_plain_gamma0.998": ("lnd3qn", {"tau": 0.05, "aggregation": "plain", "gamma": 0.998}, {}),
    # Huber TD loss (delta 1) and a gradient-norm clip of 10, as the Nature DQN and Stable-Baselines3's DQN
    # (bench/stock_dqn.py) learn: the paper's squared error lets a crash's TD error of 10 outweigh a batch.
    "tau0.01_plain_huber": ("lnd3qn", {"tau": 0.01, "aggregation": "plain", "huber_delta": 1.0, "grad_clip": 10.0},
                            {}),
    "dqn_tau0.01_huber": ("dqn", {"tau": 0.01, "huber_delta": 1.0, "grad_clip": 10.0}, {}),
}


COMPARISON = {"lnd3qn": "tau0.01", "d3qn": "d3qn_tau0.01", "ddqn": "ddqn_tau0.01", "dqn": "dqn_tau0.01"}
"""The paper's four algorithms at the same tau (0.01) and budget: algorithm -> its variant."""


RESUMED_UNFILLED = "resumed_unfilled_at"
"""A trial's field: the env steps at which it was resumed (--extend, or after Ctrl-C) before session 22's fix,
when a resumed run learnt at once from a replay of a handful of transitions. Its figures are suspect."""

PRESET_VARIANT = "tau0.01_plain"
"""The variant that is the recommended preset (policy.agent.RECOMMENDED): each row is paired with it seed by seed."""

NETWORK_FIELDS = ("bfloat16", "sigma0", "hidden")
"""Variant keys that are NetworkConfig fields rather than AgentConfig ones."""


def agent_overrides(algo: str, overrides: dict) -> dict:
    """A variant's agent overrides as make_config takes them: 'aggregation' and NETWORK_FIELDS become the
    algorithm's network with those changes."""
    from policy.agent import aggregation_network, preset

    out = dict(overrides)
    network_changes = {k: out.pop(k) for k in NETWORK_FIELDS if k in out}
    if "aggregation" in out or network_changes:
        network = (aggregation_network(algo, out.pop("aggregation")) if "aggregation" in out
                   else preset(algo).network)
        out["network"] = dataclasses.replace(network, **network_changes)
    return out


def load_results(path: Path = RESULTS) -> dict:
    return json.loads(path.read_text()) if path.exists() else {"trials": {}}


def trial_key(name: str, seed: int, steps: int, family: str) -> str:
    return f"{name}/s{seed}/{steps}/{family}"


def trial_dir(out: Path, name: str, seed: int, steps: int) -> Path:
    """The run folder; the default budget keeps the plain name older grids used."""
    return out / (f"{name}_s{seed}" if steps == DEFAULT_STEPS else f"{name}_s{seed}_{steps}")


def shorter_trial(results: dict, name: str, seed: int, steps: int, family: str) -> dict | None:
    """The same variant and seed's finished trial with the most steps below `steps`, if any."""
    rows = [t for t in results["trials"].values()
            if t["variant"] == name and t["seed"] == seed and t["family"] == family and t["steps"] < steps]
    return max(rows, key=lambda t: t["steps"], default=None)


def held_out(family: str, episodes: int, **options):
    """The EvalConfig of a trial's held-out evaluation: `episodes` on the family's scenes of scene seed 1000
    (`options`: other EvalConfig fields)."""
    from policy.evaluate import EvalConfig

    return EvalConfig(scenes=family, scene_seed=1000, episodes=episodes, **options)


def evaluate_held_out(run_dir: Path, family: str, episodes: int, progress: bool) -> dict:
    """The run's policy on the family's held-out scenes (scene seed 1000); writes run_dir/eval.json. A run
    that validated is judged by its best validated checkpoint (best.pt); its last one is evaluated too, under
    `last_checkpoint`, so each such row shows what the choice was worth."""
    from policy.evaluate import evaluate, headline, write_summary
    from policy.validation import BEST, chosen_checkpoint

    config = held_out(family, episodes)
    last = evaluate(run_dir / "checkpoint.pt", config, progress=progress)
    summary = last
    if chosen_checkpoint(run_dir).name == BEST:
        summary = {**evaluate(run_dir / BEST, config, progress=progress), "last_checkpoint": headline(last)}
    write_summary(summary, run_dir / "eval.json")
    return summary


def store_trial(path: Path, key: str, row: dict) -> None:
    """Puts one row in the results file, which workers of one grid share."""
    def put(results: dict) -> None:
        results["trials"][key] = row
        results["note"] = ("bench/ablations.py: each trial trains on the family at scene seed = its seed and is "
                           "evaluated on held-out scenes (scene seed 1000).")

    update_json_locked(path, put, empty=lambda: {"trials": {}})


def trial_finished(run_dir: Path) -> bool:
    """Whether the trial in `run_dir` finished training. eval.json is written only after training ended:
    trials older than the done marker have just that."""
    from policy.run import DONE

    return (run_dir / DONE).exists() or (run_dir / "eval.json").exists()


def start_from_shorter(name: str, seed: int, a: argparse.Namespace, run_dir: Path) -> dict | None:
    """With --extend: copies the longest finished shorter trial's folder to `run_dir` so training goes on
    from it. Returns the row of the trial `run_dir` continues (None when it is a fresh trial)."""
    marker = run_dir / "continued_from.json"
    if run_dir.exists():  # an interrupted trial: whatever it started from still holds
        return json.loads(marker.read_text()) if marker.exists() else None
    base = shorter_trial(load_results(a.results), name, seed, a.steps, a.family)
    if base is None:
        return None
    source = trial_dir(a.out, name, seed, base["steps"])
    if not trial_finished(source):
        raise SystemExit(f"--extend: {source} does not hold the finished {base['steps']}-step trial "
                         f"{trial_key(name, seed, base['steps'], a.family)} (its row is in {a.results}); "
                         f"rerun it or drop --extend")
    tmp = run_dir.with_name(run_dir.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(source, tmp, ignore=shutil.ignore_patterns("eval.json"))
    (tmp / marker.name).write_text(json.dumps(base))
    tmp.rename(run_dir)  # all or nothing: a half copy is never resumed
    return base


def trial_due(trial: dict | None, rerun_suspect: bool) -> bool:
    """Whether a trial runs now: it has no row yet, or its row is suspect (RESUMED_UNFILLED) and
    --rerun-suspect asks for it again."""
    return trial is None or (rerun_suspect and RESUMED_UNFILLED in trial)


def set_aside(run_dir: Path) -> None:
    """Before a suspect trial runs again: its finished folder moves to NAME.suspect (nothing is deleted), so
    training starts from scratch. A rerun interrupted before it finished is left to resume."""
    if trial_finished(run_dir):
        aside = next(path for n in itertools.count() if not (path := run_dir.with_name(
            f"{run_dir.name}.suspect{n or ''}")).exists())
        run_dir.rename(aside)


def run_trial(name: str, seed: int, a: argparse.Namespace) -> dict:
    """Trains (or resumes, or with --extend continues a shorter trial) one variant at one seed, evaluates
    it on the held-out scenes."""
    import torch

    from policy.config import make_config
    from policy.evaluate import headline
    from policy.run import finish_run, training_minutes

    algo, agent, training = VARIANTS[name]
    run_dir = trial_dir(a.out, name, seed, a.steps)
    base = start_from_shorter(name, seed, a, run_dir) if a.extend else None
    config = make_config(algo=algo, preset="paper", scenes=a.family, steps=a.steps, seed=seed,
                         learning_starts=LEARNING_STARTS, replay_capacity=30_000, checkpoint_every=25,
                         agent_overrides=agent_overrides(algo, agent), **training)
    finish_run(config, run_dir, progress=a.progress)
    minutes, timed_from = training_minutes(run_dir)  # every session of the trial, resumes included
    if minutes is None:  # finished before runs kept a clock
        timed_from = a.steps
    summary = evaluate_held_out(run_dir, a.family, a.eval_episodes, a.progress)
    # Torch's thread count changes the order of float sums, and a trial diverges from its first update on:
    # a rerun gives the row's figures only with the same count.
    threads = torch.get_num_threads()
    command = (f"python bench/ablations.py --variants {name} --seeds {seed} --steps {a.steps} --family {a.family} "
               f"--eval-episodes {a.eval_episodes} --threads {threads}" + (" --extend" if base else ""))
    version = generator_version(a.family)
    row = {"variant": name, "seed": seed, "command": command, "torch_threads": threads, "algo": algo, "agent": agent,
           "train": training, "steps": a.steps, "family": a.family, "eval_episodes": a.eval_episodes,
           "train_minutes": minutes, **headline(summary), **selection(summary),
           "scene_generator": version, "train_scene_generator": version}
    if base:
        row["continued_from"] = trial_key(name, seed, base["steps"], a.family)
        if timed_from > 0 and minutes is not None and base.get("train_minutes") is not None:
            # the shorter trial predates the clock: its own row holds its minutes
            row["train_minutes"] = round(minutes + base["train_minutes"], 1)
            timed_from = base.get(PARTLY_TIMED, 0)
    if timed_from > 0:
        row[PARTLY_TIMED] = timed_from
        trained_on = generator_of(base, "train_scene_generator")
        if trained_on != version:
            row["train_scene_generator"] = f"{trained_on} then {version}"
    return row


def trials_lacking(results: dict, field: str, names: list[str], seeds: list[int], a: argparse.Namespace):
    """(key, row, run folder) of each finished trial of the variants `names` at `seeds` and --steps, on
    today's held-out scenes, whose row has no `field` yet and whose checkpoint is still there."""
    for key, trial in results["trials"].items():
        if (trial["variant"] not in names or trial["seed"] not in seeds or trial["steps"] != a.steps
                or field in trial or not on_todays_scenes(trial)):
            continue
        run_dir = trial_dir(a.out, trial["variant"], trial["seed"], trial["steps"])
        if not (run_dir / "checkpoint.pt").exists():
            print(f"{key}: no checkpoint in {run_dir}; skipped", flush=True)
            continue
        yield key, trial, run_dir


def sensor_shift(results: dict, names: list[str], seeds: list[int], a: argparse.Namespace) -> int:
    """Evaluates each finished trial of the variants `names` at `seeds` and --steps (its chosen checkpoint, on
    the held-out scenes) under every sensor model, unless its row has them already; returns how many it did."""
    from policy.evaluate import SENSOR_SHIFT, evaluate_grid
    from policy.validation import chosen_checkpoint

    done = 0
    for key, trial, run_dir in trials_lacking(results, "sensor_shift", names, seeds, a):
        rows = evaluate_grid(chosen_checkpoint(run_dir), [(trial["family"], s) for s in SENSOR_SHIFT],
                             int(trial.get("eval_episodes", 20)), progress=a.progress,
                             rows_file=run_dir / "held_out_rows.json")  # an interrupted shift resumes by row
        store_trial(a.results, key, {**trial, "sensor_shift": rows})
        print(json.dumps({"sensor_shift": key, "rows": rows}), flush=True)
        done += 1
    return done


def evaluate_again(results: dict, field: str, names: list[str], seeds: list[int], a: argparse.Namespace,
                   config_of) -> int:
    """Evaluates each finished trial of the variants `names` at `seeds` and --steps (its chosen checkpoint)
    again under `config_of(trial, run_dir)` (an EvalConfig; None skips the trial), unless its row has `field`
    already, and stores the figures under `field`; returns how many it did."""
    from policy.evaluate import evaluate, headline
    from policy.validation import chosen_checkpoint

    done = 0
    for key, trial, run_dir in trials_lacking(results, field, names, seeds, a):
        config = config_of(trial, run_dir)
        if config is None:
            continue
        summary = evaluate(chosen_checkpoint(run_dir), config, progress=a.progress)
        row = {**headline(summary), **({"judged": summary["judged"]} if "judged" in summary else {}),
               "episodes": config.episodes}
        store_trial(a.results, key, {**trial, field: row})
        print(json.dumps({field: key, **row}), flush=True)
        done += 1
    return done


def ensemble_key(name: str, seeds: list[int], steps: int, family: str) -> str:
    return f"{name}/s{'+'.join(map(str, seeds))}/{steps}/{family}"


def evaluate_ensembles(names: list[str], seeds: list[int], a: argparse.Namespace) -> int:
    """For each variant of `names`, its finished trials at `seeds` and --steps (run folders under --out) act as
    one policy on the mean of their Q-values, on the held-out episodes; each member is evaluated alone on the
    same episodes in the same run. Stores the row under the results' `ensembles`; returns how many it did."""
    from policy.evaluate import evaluate, headline
    from policy.validation import chosen_checkpoint

    done = 0
    for name in names:
        key = ensemble_key(name, seeds, a.steps, a.family)
        if key in load_results(a.results).get("ensembles", {}):
            print(f"{key}: evaluated already; skipped", flush=True)
            continue
        run_dirs = [trial_dir(a.out, name, seed, a.steps) for seed in seeds]
        unfinished = [d for d in run_dirs if not trial_finished(d) or not (d / "checkpoint.pt").exists()]
        if unfinished:
            print(f"{key}: {unfinished[0]} holds no finished trial; skipped", flush=True)
            continue
        config = held_out(a.family, a.eval_episodes)
        checkpoints = [chosen_checkpoint(d) for d in run_dirs]
        members = [{"seed": seed, "checkpoint": str(c), **headline(evaluate(c, config, progress=a.progress))}
                   for seed, c in zip(seeds, checkpoints, strict=True)]
        ensemble = headline(evaluate(checkpoints, config, progress=a.progress))
        row = {"variant": name, "seeds": seeds, "steps": a.steps, "family": a.family, "eval_episodes": a.eval_episodes,
               "command": f"python bench/ablations.py --ensemble --variants {name} --seeds "
                          f"{','.join(map(str, seeds))} --steps {a.steps} --family {a.family} --out {a.out}",
               "members": members, **ensemble, "scene_generator": generator_version(a.family)}
        update_json_locked(a.results, lambda r, key=key, row=row: r.setdefault("ensembles", {}).__setitem__(key, row),
                           empty=lambda: {"trials": {}})
        print(json.dumps({"ensemble": key, **ensemble}), flush=True)
        done += 1
    return done


def ensemble_table(results: dict) -> str:
    """Markdown: each ensemble's held-out success and collisions beside its members' alone, on the same
    episodes (rows of today's scene generator)."""
    rows = [r for r in results.get("ensembles", {}).values() if on_todays_scenes(r)]
    if not rows:
        return ""
    lines = ["| variant | steps | seeds | members alone | members' mean | ensemble | ensemble coll/100 m |",
             "|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["variant"], r["steps"], r["seeds"])):
        alone = [m["success_rate"] for m in r["members"]]
        lines.append(f"| {r['variant']} | {r['steps']} | {','.join(map(str, r['seeds']))} | "
                     f"{', '.join(f'{x:.2f}' for x in alone)} | {sum(alone) / len(alone):.2f} | "
                     f"{r['success_rate']:.2f} | {r['collisions_per_100m']:.2f} |")
    return "\n".join(lines)


def unshielded_config(trial: dict, run_dir: Path):
    """A shielded trial's held-out evaluation with its shield off (the same weights and episodes)."""
    if not trial["agent"].get("shield"):
        return None
    return held_out(trial["family"], int(trial.get("eval_episodes", 20)), shield=0.0)


def training_scenes_config(trial: dict, run_dir: Path):
    """The trial's evaluation on the scenes it trained on (its run's scene seed and count), as many episodes
    as held out but no more than it has training scenes (evaluation would generate further, unseen ones): a
    policy that fails there too is not failing to generalise."""
    from policy.evaluate import EvalConfig

    trained = json.loads((run_dir / "config.json").read_text())
    count = int(trained["family_count"])
    return EvalConfig(scenes=trial["family"], scene_seed=int(trained["seed"]), family_count=count,
                      episodes=min(int(trial.get("eval_episodes", 20)), count))


def judged_config(trial: dict, run_dir: Path):
    """The trial's held-out evaluation with a depth planner that remembers as many frames as the policy sees
    judging each decision: how often the policy leaves what its own input allows."""
    from policy.env_setup import EnvSetup

    return held_out(trial["family"], int(trial.get("eval_episodes", 20)),
                    judge_memory=int(trial["train"].get("frame_stack", EnvSetup().frame_stack)))


def judge_driving_config(trial: dict, run_dir: Path):
    """judged_config with the judging planner driving: the policy's agreement on the planner's states, beside
    its agreement on the states it drives into."""
    return dataclasses.replace(judged_config(trial, run_dir), judge_drives=True)


EVALUATED_AGAIN = {
    "unshielded": (unshielded_config, "without their shield", "the same weights with the shield off", "shielded"),
    "training_scenes": (training_scenes_config, "on their training scenes", "on its own training scenes",
                        "held out"),
    "judged": (judged_config, "judged by a depth planner", "judged by a depth planner that remembers its frames",
               "held out"),
    "judge_driving": (judge_driving_config, "with the judging planner driving",
                      "driven by the judging planner (its memory; the success is the planner's) with the policy "
                      "only scored", "when the policy drives"),
}
"""Row field -> (EvalConfig of a trial, None to skip; what the run says it did; the table's words for the
figures; its words for the trial's held-out success they stand against)."""


def judged_clause(rows: list[dict]) -> str:
    """The judge's mean verdicts over evaluations that had one ("" when none did)."""
    import numpy as np

    verdicts = [r["judged"] for r in rows if "judged" in r]
    if not verdicts:
        return ""

    def share(key: str) -> str:
        return f"{np.mean([v[key] for v in verdicts]):.2f}"
    if all(v.get("driver") == "planner" for v in verdicts):  # the planner's crashes are not the policy's
        return (f"; the policy would have taken the planner's action in {share('agreement')} of the planner's "
                f"steps, and one the planner found no escape after where another had one in "
                f"{share('unsafe_choice_share')}; no action had one in {share('no_safe_action_share')}")
    crashes = Counter()
    for v in verdicts:
        crashes.update(v.get("crashes", {}))
    leads = [n for v in verdicts for n in v.get("refused_escape_steps_before_crash", [])]
    refused = (f"; {crashes['refused_escape']} of its {sum(crashes.values())} crashes came after it refused the "
               f"planner's last escape" if sum(crashes.values()) else "")
    if leads:
        refused += f", a median of {np.median(leads):g} steps before the crash"
    return (f"; it took the planner's action in {share('agreement')} of its steps, an action the planner found "
            f"no escape after where another had one in {share('unsafe_choice_share')}, and was where no action "
            f"had one in {share('no_safe_action_share')}" + refused)


def shift_table(results: dict) -> str:
    """Markdown: success under each sensor model of the trials evaluated with --sensor-shift, and the share
    of unshifted success (the better of clean and the training sensor) kept under active stereo and Kinect (the
    issue asks >= 90 %)."""
    from policy.evaluate import SENSOR_SHIFT, shift_kept

    trials = [t for t in results["trials"].values() if "sensor_shift" in t and on_todays_scenes(t)]
    if not trials:
        return ""
    rows = ["| variant | seed | steps | trained on | " + " | ".join(SENSOR_SHIFT) + " | stereo kept | kinect kept |",
            "|---|---|---|---|" + "---|" * (len(SENSOR_SHIFT) + 2)]
    groups: dict[tuple[str, int], list[dict]] = {}
    for t in sorted(trials, key=lambda t: (t["variant"], t["steps"], t["seed"])):
        groups.setdefault((t["variant"], t["steps"]), []).append(t)
    for (variant, steps), group in groups.items():
        sensor = group[0]["train"].get("sensor", "clean")
        trained = sensor + (" randomised" if group[0]["train"].get("randomize") else "")
        per_seed = [({r["sensor"]: r["success_rate"] for r in t["sensor_shift"]}, str(t["seed"])) for t in group]
        if len(group) > 1:  # the mean over seeds, kept shares of the mean success
            per_seed.append(({s: sum(x[s] for x, _ in per_seed) / len(group) for s in SENSOR_SHIFT},
                             f"mean of {len(group)}"))
        for success, seed in per_seed:
            kept = ["–" if k is None else f"{k:.0%}" for k in shift_kept(success, sensor)[1].values()]
            rows.append(f"| {variant} | {seed} | {steps} | {trained} | "
                        + " | ".join(f"{success[s]:.2f}" for s in SENSOR_SHIFT) + f" | {kept[0]} | {kept[1]} |")
    return "\n".join(rows)


def selection(summary: dict) -> dict:
    """A validated run's last-checkpoint figures (its row's main figures are best.pt's)."""
    return {"last_checkpoint": summary["last_checkpoint"]} if "last_checkpoint" in summary else {}


def generator_of(trial: dict, key: str = "scene_generator") -> str:
    """The scene generator version a row's held-out (or training) scenes came from; rows written before
    the field existed are generator 1.0's."""
    return str(trial.get(key, UNRECORDED_VERSION))


def on_todays_scenes(trial: dict) -> bool:
    """Whether a row's held-out scenes came from the generator version its family has today."""
    return on_current_scenes(trial["family"], trial.get("scene_generator"))


def reevaluate(results: dict, a: argparse.Namespace) -> int:
    """Evaluates again (as many episodes as before), on today's held-out scenes, every finished trial
    whose held-out scenes came from an older scene generator; its earlier figures move to
    `evaluated_before`. Returns how many were redone."""
    from policy.evaluate import headline

    redone = 0
    for key, trial in results["trials"].items():
        if on_todays_scenes(trial):
            continue
        run_dir = trial_dir(a.out, trial["variant"], trial["seed"], trial["steps"])
        if not (run_dir / "checkpoint.pt").exists():
            print(f"{key}: no checkpoint in {run_dir}; left at generator {generator_of(trial)}", flush=True)
            continue
        episodes = int(trial.get("eval_episodes", 20))  # rows without the field were all evaluated on 20
        summary = evaluate_held_out(run_dir, trial["family"], episodes, a.progress)
        before = {"scene_generator": generator_of(trial), **headline(trial)}
        row = {**trial, "train_scene_generator": generator_of(trial, "train_scene_generator"),
               "evaluated_before": [*trial.get("evaluated_before", []), before],
               **headline(summary), **selection(summary), "scene_generator": generator_version(trial["family"])}
        store_trial(a.results, key, row)
        print(json.dumps({"reevaluated": key, **row}), flush=True)
        redone += 1
    return redone


def last_success(trials: list[dict]) -> str:
    """The mean success of the validated trials' last checkpoints ("–" when none validated)."""
    last = [t["last_checkpoint"]["success_rate"] for t in trials if "last_checkpoint" in t]
    return f"{sum(last) / len(last):.2f} ({len(last)} of {len(trials)})" if last else "–"


def against_preset(trials: list[dict], preset: list[dict]) -> str:
    """Mean of the success differences from the preset's trial of the same seed ("–" when no seed is shared):
    the seeds of one variant spread as widely as variants differ, so a row compares on the same seeds."""
    preset_success = {t["seed"]: t["success_rate"] for t in preset}
    diffs = [t["success_rate"] - preset_success[t["seed"]] for t in trials if t["seed"] in preset_success]
    if not diffs:
        return "–"
    return f"{sum(diffs) / len(diffs):+.2f} over {len(diffs)} seed{'s' if len(diffs) > 1 else ''}"


def eval_episodes_of(trial: dict) -> int:
    """The held-out episodes a row was evaluated on; rows older than the field name them in their command."""
    if "eval_episodes" in trial:
        return int(trial["eval_episodes"])
    words = trial["command"].split()
    return int(words[words.index("--eval-episodes") + 1])


def table(results: dict, blind: dict | None = None) -> str:
    """Markdown: one row per variant, mean and SD over its seeds, and its difference from the preset on the
    same seeds; with `blind` (baselines.blind_floor's cell), the variants evaluated on the same episodes whose
    mean success beats it."""
    import numpy as np

    rows = ["| variant | steps | seeds | success | against the preset, same seeds | collisions / 100 m | "
            "m per episode | reward | train min | last checkpoint's success |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    groups: dict[tuple[str, int], list[dict]] = {}
    for trial in results["trials"].values():
        if on_todays_scenes(trial):  # held-out figures compare only on the same scenes
            groups.setdefault((trial["variant"], trial["steps"]), []).append(trial)
    stale = len(results["trials"]) - sum(len(g) for g in groups.values())
    order = {name: i for i, name in enumerate(VARIANTS)}
    for name, steps in sorted(groups, key=lambda g: (order.get(g[0], len(order)), g[0], g[1])):
        trials = groups[(name, steps)]
        extended = " (continued)" if any("continued_from" in t for t in trials) else ""

        def cell(key: str, fmt: str = ".2f", trials=trials) -> str:
            return mean_sd([t[key] for t in trials], fmt)

        paired = "–" if name == PRESET_VARIANT else against_preset(trials, groups.get((PRESET_VARIANT, steps), []))
        suspect = sum(RESUMED_UNFILLED in t for t in trials)
        seeds = f"{len(trials)} ({suspect} ‡)" if suspect else str(len(trials))
        rows.append(f"| {name} | {steps}{extended} | {seeds} | {cell('success_rate')} | "
                    f"{paired} | {cell('collisions_per_100m', '.1f')} | "
                    f"{cell('mean_distance_before_end_m', '.1f')} | {cell('reward_mean', '.0f')} | "
                    f"{train_minutes_cell(trials)} | {last_success(trials)} |")
    for steps in sorted({s for name, s in groups if name in COMPARISON.values()}):
        means = {algo: float(np.mean([t["success_rate"] for t in groups[(name, steps)]]))
                 for algo, name in COMPARISON.items() if (name, steps) in groups}
        if len(means) < 2:
            continue
        seeds = {algo: len(groups[(COMPARISON[algo], steps)]) for algo in means}
        rows.append(f"\nThe four algorithms at tau 0.01, {steps} steps "
                    f"({', '.join(f'{a} {n} seed(s)' for a, n in seeds.items())}): {paper_ordering(means)}")
    for field, (_, _, evaluated, against) in EVALUATED_AGAIN.items():
        for (name, steps), trials in groups.items():
            paired = [t for t in trials if field in t]
            if paired:
                rows.append(f"\n{name}, {steps} steps, {evaluated} ({len(paired)} seed(s)): success "
                            f"{np.mean([t[field]['success_rate'] for t in paired]):.2f} against "
                            f"{np.mean([t['success_rate'] for t in paired]):.2f} {against}"
                            + judged_clause([t[field] for t in paired]))
    if blind is not None:
        level = blind["success_rate"]
        at_default = [(name, trials) for (name, steps), trials in groups.items() if steps == DEFAULT_STEPS
                      and all(t["family"] == blind["scenes"] and eval_episodes_of(t) == blind["episodes"]
                              for t in trials)]
        better = sorted((name for name, trials in at_default if np.mean([t["success_rate"] for t in trials]) > level),
                        key=lambda name: order.get(name, len(order)))
        verdict = (f"{len(better)} of {len(at_default)} variants beat it on mean success: {', '.join(better)}"
                   if better else f"none of the {len(at_default)} variants beats it on mean success")
        rows.append(f"\n{blind_sentence(blind)} At {DEFAULT_STEPS} steps {verdict}.")
    seeds_run = {name: len(groups.get((name, DEFAULT_STEPS), [])) for name in VARIANTS}
    unmeasured = [name for name, n in seeds_run.items() if n == 0]
    short = [f"{name} ({n})" for name, n in seeds_run.items() if 0 < n < 3]
    if unmeasured:
        rows.append(f"\nNot measured yet at {DEFAULT_STEPS} steps: {', '.join(unmeasured)}.")
    if short:
        rows.append(f"\nFewer than 3 seeds at {DEFAULT_STEPS} steps (a screen, not a verdict): {', '.join(short)}.")
    resumed = [f"{t['variant']} seed {t['seed']} at {t['steps']} steps (resumed at "
               f"{', '.join(f'{step:,}' for step in t[RESUMED_UNFILLED])})"
               for trials in groups.values() for t in trials if RESUMED_UNFILLED in t]
    if resumed:
        rows.append(f"\n‡ Resumed before the fix of session 22, so learning went on at once from a replay of a "
                    f"handful of transitions; these figures are suspect until rerun: {'; '.join(resumed)}.")
    if stale:
        rows.append(f"\n{stale} trial(s) evaluated on scenes of an older generator are left out: "
                    f"run with --reevaluate.")
    return "\n".join(rows)


def print_table(a: argparse.Namespace) -> dict:
    """Prints the results table, with the blind circle's verdict for --family; returns the results read."""
    results = load_results(a.results)
    print(table(results, blind_floor(a.family, a.eval_episodes)))
    return results


def add_trial_arguments(p: argparse.ArgumentParser) -> None:
    """The options that say which trials to run and how (this grid's, and bench/stock_dqn.py's)."""
    p.add_argument("--family", default="open_few", help="scene family (default open_few)")
    p.add_argument("--steps", type=int, default=DEFAULT_STEPS, help=f"env steps per trial (default {DEFAULT_STEPS})")
    p.add_argument("--seeds", type=seed_list, default="0,1,2", help="seeds (default 0,1,2)")
    p.add_argument("--eval-episodes", type=int, default=20, help="held-out evaluation episodes (default 20)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's; 1 beside other work)")
    p.add_argument("--quiet", dest="progress", action="store_false", help="no progress bars")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_trial_arguments(p)
    p.add_argument("--variants", default=",".join(VARIANTS), help="variants to run (default all)")
    p.add_argument("--out", type=Path, default=Path("out/ablations"), help="run folders (default out/ablations)")
    p.add_argument("--extend", action="store_true",
                   help="continue each trial from the same variant and seed's longest finished shorter one")
    p.add_argument("--results", type=Path, default=RESULTS, help=f"results file (default {RESULTS})")
    p.add_argument("--reevaluate", action="store_true",
                   help="evaluate again every finished trial whose held-out scenes came from an older scene "
                        "generator, then stop")
    p.add_argument("--sensor-shift", action="store_true",
                   help="evaluate the finished trials of --variants / --seeds / --steps under every sensor model "
                        "(clean, realsense, stereo, kinect) on the held-out scenes, then stop")
    p.add_argument("--unshielded", action="store_true",
                   help="evaluate the finished shielded trials of --variants / --seeds / --steps again with the "
                        "shield off (the same weights and episodes), then stop")
    p.add_argument("--training-scenes", action="store_true",
                   help="evaluate the finished trials of --variants / --seeds / --steps on the scenes they trained "
                        "on (as many episodes as held out): failing to learn, or failing to generalise? Then stop")
    p.add_argument("--judged", action="store_true",
                   help="evaluate the finished trials of --variants / --seeds / --steps again on the held-out scenes "
                        "with a depth planner that remembers the policy's frames judging every decision "
                        "(agreement, unsafe choices), then stop")
    p.add_argument("--judge-driving", action="store_true",
                   help="as --judged, but the judging planner drives and the policy's choices are only scored: its "
                        "agreement on states its own driving did not lead to, then stop")
    p.add_argument("--rerun-suspect", action="store_true",
                   help="train again from scratch each trial of --variants / --seeds / --steps that the table "
                        "marks with a double dagger (resumed before the fix of session 22), replacing its row")
    p.add_argument("--ensemble", action="store_true",
                   help="evaluate the finished trials of --variants at --seeds and --steps as one policy acting on "
                        "the mean of their Q-values, beside each alone on the same held-out episodes, then stop")
    p.add_argument("--table", action="store_true", help="print the results table and stop")
    a = p.parse_args()
    if a.table:
        results = print_table(a)
        for extra in (shift_table(results), ensemble_table(results)):
            if extra:
                print("\n" + extra)
        return
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)
    if a.reevaluate:
        print(f"{reevaluate(load_results(a.results), a)} trial(s) evaluated again")
        print_table(a)
        return
    seeds = a.seeds
    names = a.variants.split(",")
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variant {unknown[0]!r}; choose from {', '.join(VARIANTS)}")
    if a.sensor_shift:
        print(f"{sensor_shift(load_results(a.results), names, seeds, a)} trial(s) evaluated under every sensor model")
        print(shift_table(load_results(a.results)))
        return
    if a.ensemble:
        print(f"{evaluate_ensembles(names, seeds, a)} ensemble(s) evaluated")
        print(ensemble_table(load_results(a.results)))
        return
    field = next((f for f in EVALUATED_AGAIN if getattr(a, f)), None)
    if field:
        config_of, what, _, _ = EVALUATED_AGAIN[field]
        print(f"{evaluate_again(load_results(a.results), field, names, seeds, a, config_of)} trial(s) evaluated {what}")
        print_table(a)
        return
    a.results.parent.mkdir(parents=True, exist_ok=True)
    # A worker started in the background (`nohup ... &`) inherits an ignored SIGINT; this makes `kill -INT`
    # stop it at a checkpoint, as Ctrl-C stops `twin train`.
    from twin.interrupts import leave_on_interrupt

    with leave_on_interrupt("ablations.py", "the same command resumes the trial"):
        for seed in seeds:
            for name in names:
                key = trial_key(name, seed, a.steps, a.family)
                before = load_results(a.results)["trials"].get(key)
                if not trial_due(before, a.rerun_suspect):
                    continue
                if before is not None:
                    set_aside(trial_dir(a.out, name, seed, a.steps))
                trial = run_trial(name, seed, a)
                store_trial(a.results, key, trial)
                print(json.dumps(trial), flush=True)
    print_table(a)


if __name__ == "__main__":
    os.environ.setdefault("LP_NUM_THREADS", "1")  # lavapipe's render threads: one core for the env
    main()
