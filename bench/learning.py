"""The acceptance protocol for a policy that navigates and transfers (hours; resumable; not a test).

Three parts, each over --seeds, every figure on held-out scenes (scene seed 1000, never used in training):

- comparison: LND3QN, D3QN, DDQN and DQN with the paper's preset at equal budget (the paper's 1,500
  episodes in env 1, open_many), evaluated there; the paper's panels come from `twin report` over the runs.
- curriculum: the recommended preset through the paper's curriculum (open_many -> office -> cafe with
  walking persons) with randomisation and the RealSense noise model; the final checkpoint is evaluated in
  each family, and in the open family under every sensor model (clean, RealSense, active stereo, Kinect):
  the zero-shot sensor shift.
- clean: the same curriculum on clean depth without randomisation, evaluated the same way: the ablation
  that shows what randomisation buys.

Results go to bench/results/learning.json one unit (part x seed) at a time, each with the command that
reruns it; running again skips finished units and resumes interrupted trainings from their checkpoints.
`--table` prints the markdown tables and the acceptance verdicts from what is there. `--scale` multiplies
every episode budget (0.01 for a smoke run). A run at settings other than the protocol's (scale 1, 500-step
episodes, 50,000 replay frames, 20 held-out episodes) goes to its own results file and run folders, named
after the settings, and its table judges nothing.

Usage: python bench/learning.py [--parts comparison,curriculum,clean] [--seeds 0,1,2] [--scale 1]
       python bench/learning.py --table
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
from pathlib import Path

RESULTS = Path(__file__).parent / "results" / "learning.json"
ALGOS = ("lnd3qn", "d3qn", "ddqn", "dqn")
FAMILIES = ("open_many", "office", "cafe")
STAGE_EPISODES = (1500, 150, 150)
ACCEPT = {"open_many": 0.9, "office": 0.7, "cafe": 0.7}
"""Held-out success each family must reach (the issue's acceptance)."""
PROTOCOL = {"scale": 1.0, "max_steps": 500, "replay_capacity": 50_000, "eval_episodes": 20}
"""The settings the acceptance is judged at; a run at any other keeps its results and run folders apart."""
PARTLY_TIMED = "train_minutes_from_step"
"""A result row's field: its train minutes cover only the env steps from this one on (it was resumed from a
checkpoint that kept no clock)."""


def settings_tag(settings: dict) -> str:
    """'' at the protocol's settings, else the ones that differ (e.g. 'scale0.05'): a smoke run's name."""
    return "_".join(f"{k.replace('_', '-')}{v:g}" for k, v in settings.items() if v != PROTOCOL[k])


def episodes(n: int, scale: float) -> int:
    return max(1, round(n * scale))


def evaluate_rows(checkpoint: Path, pairs: list[tuple[str, str]], a: argparse.Namespace, run: Path) -> list[dict]:
    """The held-out rows of a unit; each is kept in RUN/held_out_rows.json as it finishes, so an interrupted
    evaluation resumes (a row under active stereo takes most of an hour)."""
    from policy.env_setup import EnvSetup
    from policy.evaluate import evaluate_grid

    return evaluate_grid(checkpoint, pairs, a.eval_episodes, EnvSetup(max_steps=a.max_steps), a.progress,
                         rows_file=run / "held_out_rows.json")


def comparison_unit(algo: str, seed: int, a: argparse.Namespace) -> dict:
    from policy.config import make_config
    from policy.run import finish_run

    config = make_config(algo=algo, preset="paper", scenes=FAMILIES[0], episodes=episodes(STAGE_EPISODES[0], a.scale),
                         seed=seed, max_steps=a.max_steps, replay_capacity=a.replay_capacity)
    ckpt = finish_run(config, a.out / "comparison" / f"{algo}_s{seed}", a.progress)
    return {**timing([ckpt.parent]), "run": str(ckpt.parent),
            "evaluation": evaluate_rows(ckpt, [(FAMILIES[0], "clean")], a, ckpt.parent)}


def curriculum_unit(randomised: bool, seed: int, a: argparse.Namespace) -> dict:
    from policy.config import make_config
    from policy.curriculum import CurriculumConfig, Stage, run_curriculum
    from policy.evaluate import SENSOR_SHIFT

    stages = tuple(Stage(f, episodes(n, a.scale)) for f, n in zip(FAMILIES, STAGE_EPISODES, strict=True))
    train = make_config(algo="lnd3qn", preset="recommended", seed=seed, max_steps=a.max_steps,
                        replay_capacity=a.replay_capacity, randomize=randomised,
                        sensor="realsense" if randomised else "clean")
    out = a.out / ("curriculum" if randomised else "clean") / f"s{seed}"
    summary = run_curriculum(CurriculumConfig(stages=stages, train=train, eval_episodes=0), out, a.progress)
    final = Path(summary["stages"][-1]["checkpoint"])
    grid = [(FAMILIES[0], s) for s in SENSOR_SHIFT] + [(f, "realsense") for f in FAMILIES[1:]]
    runs = [Path(stage["run"]) for stage in summary["stages"]]
    return {**timing(runs), "stage1_minutes": timing(runs[:1])["train_minutes"], "run": str(out),
            "checkpoint": str(final), "evaluation": evaluate_rows(final, grid, a, out)}


def timing(run_dirs: list[Path]) -> dict:
    """train_minutes of finished runs together, over every session of each (resumes included); None, and
    `partly_timed` naming the runs, where a run's clock starts after its first step or is missing."""
    from policy.run import training_minutes

    timed = {str(d): training_minutes(d) for d in run_dirs}
    partial = [d for d, (minutes, from_step) in timed.items() if minutes is None or from_step > 0]
    if partial:  # the sum would pass for the whole
        return {"train_minutes": None, "partly_timed": partial}
    return {"train_minutes": round(sum(minutes for minutes, _ in timed.values()), 1)}


def load_results(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {"units": {}}


def units(a: argparse.Namespace) -> list[tuple[str, object]]:
    """(key, thunk) of every unit the arguments ask for, seed by seed so a partial run covers every part."""
    todo = []
    for seed in a.seeds:
        if "comparison" in a.parts:
            todo += [(f"comparison/{algo}/s{seed}", lambda algo=algo, seed=seed: comparison_unit(algo, seed, a))
                     for algo in a.algos]
        if "curriculum" in a.parts:
            todo.append((f"curriculum/randomised/s{seed}", lambda seed=seed: curriculum_unit(True, seed, a)))
        if "clean" in a.parts:
            todo.append((f"curriculum/clean/s{seed}", lambda seed=seed: curriculum_unit(False, seed, a)))
    return todo


def train_minutes_cell(rows: list[dict]) -> str:
    """Mean (and SD) train minutes of the rows timed from their first step. Rows resumed from a checkpoint that
    kept no clock are left out and counted, so a partial time never passes for a whole one."""
    timed = [r["train_minutes"] for r in rows if r.get("train_minutes") is not None and PARTLY_TIMED not in r]
    if not timed:
        return "– (not timed in full)"
    text = mean_sd(timed, ".1f")
    return text if len(timed) == len(rows) else f"{text} ({len(timed)} of {len(rows)} timed in full)"


def seed_list(text: str) -> list[int]:
    """--seeds as argparse takes it: distinct non-negative integers separated by commas ("0,1,2")."""
    try:
        seeds = [int(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds are integers separated by commas (0,1,2), got {text!r}") from None
    if any(s < 0 for s in seeds) or len(set(seeds)) < len(seeds):
        raise argparse.ArgumentTypeError(f"seeds must be distinct and >= 0, got {text!r}")
    return seeds


def mean_sd(values: list[float], fmt: str) -> str:
    import numpy as np

    x = np.array(values, float)
    return f"{x.mean():{fmt}} ± {x.std():{fmt}}" if len(x) > 1 else f"{x.mean():{fmt}}"


def paper_ordering(means: dict[str, float]) -> str:
    """One sentence: the algorithms by mean success, and whether the paper's ordering (ALGOS, best first)
    reproduces; it does only if every algorithm present beats the next one strictly (a tie is no ordering)."""
    order = sorted(means, key=lambda algo: (-means[algo], ALGOS.index(algo)))
    present = [algo for algo in ALGOS if algo in means]
    strict = all(means[x] > means[y] for x, y in itertools.pairwise(present))
    ranked = f"{order[0]} ({means[order[0]]:.0%})" + "".join(
        f" {'=' if means[x] == means[y] else '>'} {y} ({means[y]:.0%})" for x, y in itertools.pairwise(order))
    verdict = "reproduces" if strict and len(present) > 1 else "does not reproduce"
    return f"Ordering by mean success: {ranked}; the paper's (LND3QN > D3QN > DDQN > DQN) {verdict} here."


def blind_floors(episodes: int) -> dict[str, dict]:
    """The blind circle's cell (baselines.blind_floor) on each of FAMILIES that bench/baselines.py measured on
    `episodes` held-out episodes."""
    from baselines import blind_floor  # bench/baselines.py

    cells = {family: blind_floor(family, episodes) for family in FAMILIES}
    return {family: cell for family, cell in cells.items() if cell is not None}


def tables(results: dict, blind: dict[str, dict] | None = None) -> str:
    """The comparison table, the curriculum table with the sensor shift, and the acceptance verdicts; `blind`
    (blind_floors) sets the blind circle's success beside each curriculum row evaluated on the same episodes."""
    from baselines import blind_sentence  # bench/baselines.py

    from policy.evaluate import SENSOR_SHIFT

    blind = blind or {}

    def circle_beside(family: str, rows: list[dict]) -> dict | None:
        """The circle's cell where it drove the episodes `rows` were evaluated on."""
        cell = blind.get(family)
        return cell if cell is not None and all(r["episodes"] == cell["episodes"] for r in rows) else None

    def circle(family: str, rows: list[dict]) -> str:
        cell = circle_beside(family, rows)
        return f"{cell['success_rate']:.0%}" if cell else "–"

    out: list[str] = []
    tags = sorted({settings_tag(u["settings"]) if "settings" in u else "settings unrecorded"
                   for u in results["units"].values()})
    judged = tags == [""]
    if results["units"] and not judged:
        out += [f"Not the protocol ({', '.join(t or 'protocol' for t in tags)}): these figures are not judged "
                "against the acceptance.", ""]
    by: dict[tuple, list[dict]] = {}
    for key, unit in results["units"].items():
        part, name, _ = key.split("/")
        for row in unit["evaluation"]:
            by.setdefault((part, name, row["scenes"], row["sensor"]), []).append({**row, **unit})
    comparison = sorted({k[1] for k in by if k[0] == "comparison"}, key=lambda n: ALGOS.index(n))
    if comparison:
        out += ["### The paper's comparison (paper preset, equal budget, open_many held out, clean depth)", "",
                "| algorithm | seeds | success | collisions / 100 m | m per episode | reward | train min |",
                "|---|---|---|---|---|---|---|"]
        for algo in comparison:
            rows = by[("comparison", algo, FAMILIES[0], "clean")]
            out.append(f"| {algo} | {len(rows)} | {mean_sd([r['success_rate'] for r in rows], '.0%')} | "
                       f"{mean_sd([r['collisions_per_100m'] for r in rows], '.1f')} | "
                       f"{mean_sd([r['mean_distance_before_end_m'] for r in rows], '.1f')} | "
                       f"{mean_sd([r['reward_mean'] for r in rows], '.0f')} | "
                       f"{train_minutes_cell(rows)} |")
        means = {algo: sum(r["success_rate"] for r in by[("comparison", algo, FAMILIES[0], "clean")]) /
                 len(by[("comparison", algo, FAMILIES[0], "clean")]) for algo in comparison}
        out += ["", paper_ordering(means), ""]
        cell = circle_beside(FAMILIES[0], [r for algo in comparison
                                           for r in by[("comparison", algo, FAMILIES[0], "clean")]])
        if cell:
            out += [blind_sentence(cell), ""]
    for part in ("randomised", "clean"):
        keys = [k for k in by if k[0] == "curriculum" and k[1] == part]
        if not keys:
            continue
        trained = "randomised, RealSense noise" if part == "randomised" else "clean depth, no randomisation"
        out += [f"### Curriculum trained with {trained} (recommended preset)", "",
                "| held-out scenes | sensor | seeds | success | collisions / 100 m | m per episode | "
                "blind circle's success |",
                "|---|---|---|---|---|---|---|"]
        for k in sorted(keys, key=lambda k: (FAMILIES.index(k[2]), SENSOR_SHIFT.index(k[3]))):
            rows = by[k]
            out.append(f"| {k[2]} | {k[3]} | {len(rows)} | {mean_sd([r['success_rate'] for r in rows], '.0%')} | "
                       f"{mean_sd([r['collisions_per_100m'] for r in rows], '.1f')} | "
                       f"{mean_sd([r['mean_distance_before_end_m'] for r in rows], '.1f')} | {circle(k[2], rows)} |")
        out.append("")
        out += acceptance(by, part, judged)
    if not out:
        return "no finished units yet: every acceptance line is unmeasured (run without --table to measure them)"
    return "\n".join(out)


def acceptance(by: dict, part: str, judged: bool) -> list[str]:
    """The issue's acceptance lines for one curriculum part; each says 'not judged' unless every unit ran at the
    protocol's settings (a smoke run must not read as a pass or a fail)."""
    from policy.evaluate import SENSOR_SHIFT, shift_kept

    def verdict(ok: bool) -> str:
        return ("PASS" if ok else "FAIL") if judged else "not judged"

    def success(family: str, sensor: str) -> float | None:
        rows = by.get(("curriculum", part, family, sensor))
        return sum(r["success_rate"] for r in rows) / len(rows) if rows else None

    lines = []
    train_sensor = "realsense" if part == "randomised" else "clean"
    for family, need in ACCEPT.items():
        s = success(family, train_sensor if family == FAMILIES[0] else "realsense")
        if s is not None:
            lines.append(f"- {family}: success {s:.0%} (needs >= {need:.0%}): {verdict(s >= need)}")
    measured = {s: success(FAMILIES[0], s) for s in SENSOR_SHIFT}
    if all(v is not None for v in measured.values()):
        reference, shares = shift_kept(measured, train_sensor)
        for sensor, kept in shares.items():
            if kept is not None:
                lines.append(f"- {sensor} keeps {kept:.0%} of unshifted success ({reference}, the better of clean "
                             f"and the training sensor; needs >= 90 %): {verdict(kept >= 0.9)}")
    return [*lines, ""]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--parts", default="comparison,curriculum,clean", help="which parts (default all three)")
    p.add_argument("--algos", default=",".join(ALGOS), help="comparison algorithms (default all four)")
    p.add_argument("--seeds", type=seed_list, default="0,1,2", help="seeds (default 0,1,2)")
    p.add_argument("--scale", type=float, default=1.0, help="multiplies every episode budget (default 1)")
    p.add_argument("--max-steps", type=int, default=500, help="episode length limit (default 500)")
    p.add_argument("--replay-capacity", type=int, default=50_000, help="replay frames (default 50000)")
    p.add_argument("--eval-episodes", type=int, default=20, help="held-out episodes per row (default 20)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's; 1 beside other work)")
    p.add_argument("--out", type=Path, help="run folders (default out/bench_learning/protocol, or the settings' "
                   "name, e.g. out/bench_learning/scale0.05, away from the protocol)")
    p.add_argument("--results", type=Path, help=f"results file (default {RESULTS}; away from the protocol's "
                   "settings learning_<settings>.json beside it, e.g. learning_scale0.05.json)")
    p.add_argument("--table", action="store_true", help="print the tables and verdicts and stop")
    p.add_argument("--quiet", dest="progress", action="store_false", help="no progress bars")
    a = p.parse_args()
    a.parts, a.algos = a.parts.split(","), a.algos.split(",")
    bad = [x for x in a.parts if x not in ("comparison", "curriculum", "clean")] + \
          [x for x in a.algos if x not in ALGOS]
    if bad:
        raise SystemExit(f"unknown part or algorithm {bad[0]!r}")
    nonpositive = [k for k in PROTOCOL if getattr(a, k) <= 0]
    if nonpositive:
        raise SystemExit(f"--{nonpositive[0].replace('_', '-')} must be > 0, got {getattr(a, nonpositive[0])}")
    settings = {k: type(PROTOCOL[k])(getattr(a, k)) for k in PROTOCOL}
    tag = settings_tag(settings)
    a.out = a.out or Path("out/bench_learning") / (tag or "protocol")
    a.results = a.results or (RESULTS.with_name(f"learning_{tag}.json") if tag else RESULTS)
    if a.table:
        print(tables(load_results(a.results), blind_floors(a.eval_episodes)))
        others = sorted(p.name for p in a.results.parent.glob("learning*.json") if p != a.results)
        if others:
            print(f"\nAt other settings, beside it: {', '.join(others)} (show one with --results FILE --table)")
        return
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)
    a.results.parent.mkdir(parents=True, exist_ok=True)
    from twin.interrupts import leave_on_interrupt

    with leave_on_interrupt("learning.py", "the same command resumes where it stopped"):
        run_units(a, settings)
    print(tables(load_results(a.results), blind_floors(a.eval_episodes)))


def run_units(a: argparse.Namespace, settings: dict) -> None:
    """Measures each unit asked for that the results file lacks, storing it as soon as it is done."""
    from scenes.atomic import write_json_atomic

    for key, run in units(a):
        done = load_results(a.results)["units"].get(key)
        if done is not None and done.get("settings") == settings:
            continue
        if done is not None:  # rerunning it would overwrite a result measured otherwise
            raise SystemExit(f"{a.results}: units.{key}.settings is {done.get('settings')}, this run asks for "
                             f"{settings}; pass another --results (and --out) for these settings")
        unit = {**run(), "settings": settings}
        part, name, seed = key.split("/")
        flag = "comparison --algos " + name if part == "comparison" else ("curriculum" if name == "randomised"
                                                                        else "clean")
        unit["command"] = (f"python bench/learning.py --parts {flag} --seeds {seed[1:]} "
                           + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in settings.items()))
        results = load_results(a.results)  # another process may have added units meanwhile
        results["units"][key] = unit
        write_json_atomic(a.results, results)
        print(json.dumps({key: unit}), flush=True)


if __name__ == "__main__":
    os.environ.setdefault("LP_NUM_THREADS", "1")  # lavapipe's render threads: one core for the env
    main()
