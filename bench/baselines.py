"""What the scenes allow and what depth alone allows: the untrained policies on the held-out scenes.

Each cell is one policy of `policy.evaluate.BASELINES` on one family's held-out scenes (scene seed 1000,
the learned policies' evaluation scenes) under one sensor model. The oracle plans on the true map and pose:
its success is what a family allows this robot at least (it is a heuristic, not an optimal planner). The
depth planner plans on what its depth frames showed: where it succeeds, depth alone is enough. A learned
policy should beat `wander`, `circle` (blind: it holds its tightest circle) and `random`. The oracle and
`circle` read no depth, so they are evaluated on clean depth only. Cells go to a JSON file one at a time
(atomic, under a lock), so a run can be stopped and started again: finished cells are skipped.

Usage: python bench/baselines.py [--policies oracle,planner,wander,circle,random] [--families open_few]
                                 [--sensors clean,realsense,stereo,kinect] [--episodes 20]
                                 [--memory-frames 60]
       python bench/baselines.py --table
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from policy.evaluate import BASELINES, SENSOR_SHIFT, EvalConfig, evaluate_grid
from policy.planner import PlannerConfig
from scenes.atomic import update_json_locked
from scenes.generate import generator_version, on_current_scenes

BLIND = ("oracle", "circle")
"""Baselines that read no depth: one sensor model tells all there is."""

RESULTS = Path(__file__).parent / "results" / "baselines.json"
DEFAULT_MEMORY = PlannerConfig().memory_frames
"""The depth planner's own memory (frames): its rows keep the plain name 'planner'."""


def cell_key(policy: str, family: str, sensor: str, episodes: int) -> str:
    return f"{policy}|{family}|{sensor}|{episodes}"


def store_cell(path: Path, key: str, row: dict) -> None:
    """Puts one cell in the results file, which parallel runs may share."""
    def put(results: dict) -> None:
        results.setdefault("cells", {})[key] = row
        results["note"] = "bench/baselines.py: untrained policies on held-out scenes (scene seed 1000)."

    update_json_locked(path, put)


def load_cells(path: Path) -> dict:
    """The cells of a results file (none where there is no file)."""
    import json

    return json.loads(path.read_text()).get("cells", {}) if path.exists() else {}


def blind_floor(family: str, episodes: int = EvalConfig().episodes, results: Path = RESULTS) -> dict | None:
    """The blind `circle` baseline's cell on `family`'s first `episodes` held-out episodes of today's generator,
    or None where it was not measured: the success a learned policy must beat to have learnt more than circling."""
    cell = load_cells(results).get(cell_key("circle", family, "clean", episodes))
    return cell if cell is not None and on_current_scenes(family, cell.get("scene_generator")) else None


def blind_sentence(cell: dict) -> str:
    """What a blind_floor cell says, for the tables that set it beside learned policies."""
    return (f"A blind policy that holds its tightest circle (`circle`, reading no depth) succeeds in "
            f"{cell['success_rate']:.2f} of the same {cell['episodes']} held-out {cell['scenes']} episodes "
            f"(bench/results/baselines.json).")


def policy_label(policy: str, memory_frames: int) -> str:
    """A results row's policy: the depth planner with another memory than its default is named with it."""
    return (policy if policy != "planner" or memory_frames == DEFAULT_MEMORY
            else f"planner ({memory_frames}-frame memory)")


def run(a: argparse.Namespace) -> None:
    import json

    done = load_cells(a.results)
    planner = PlannerConfig(memory_frames=a.memory_frames)
    memory = "" if a.memory_frames == DEFAULT_MEMORY else f" --memory-frames {a.memory_frames}"
    for policy in a.policies:
        label = policy_label(policy, a.memory_frames)
        for family in a.families:
            for sensor in ["clean"] if policy in BLIND else a.sensors:
                key = cell_key(label, family, sensor, a.episodes)
                before = done.get(key)
                if before is not None and on_current_scenes(family, before.get("scene_generator")):
                    continue
                start = time.perf_counter()
                row = evaluate_grid(policy, [(family, sensor)], a.episodes, progress=not a.quiet, planner=planner)[0]
                row.update(policy=label, minutes=round((time.perf_counter() - start) / 60, 1),
                           scene_generator=generator_version(family),
                           command=f"python bench/baselines.py --policies {policy} --families {family} "
                                   f"--sensors {sensor} --episodes {a.episodes}{memory}")
                if before is not None:  # measured on an older generator's scenes: kept beside today's
                    row["measured_before"] = [*before.pop("measured_before", []), before]
                store_cell(a.results, key, row)
                print(json.dumps(row), flush=True)


def row_order(row: tuple[str, str, int]) -> tuple:
    """Table order: BASELINES' order, the depth planner's rows from the longest memory down, then family."""
    policy, family, _ = row
    base, _, memory = policy.partition(" (")
    frames = int(memory.split("-")[0]) if memory else DEFAULT_MEMORY
    return BASELINES.index(base) if base in BASELINES else len(BASELINES), -frames, family


def table(results: Path) -> str:
    everything = load_cells(results)
    cells = {key: cell for key, cell in everything.items()
             if on_current_scenes(cell["scenes"], cell.get("scene_generator"))}
    rows = sorted({(c["policy"], c["scenes"], c["episodes"]) for c in cells.values()},
                  key=row_order)
    lines = ["| policy | scenes | episodes | " + " | ".join(SENSOR_SHIFT) + " | m per episode (clean) |",
             "|---|---|---|" + "---|" * (len(SENSOR_SHIFT) + 1)]
    for policy, family, episodes in rows:
        found = {c["sensor"]: c for c in cells.values()
                 if (c["policy"], c["scenes"], c["episodes"]) == (policy, family, episodes)}
        shown = [f"{found[s]['success_rate']:.2f}" if s in found else "–" for s in SENSOR_SHIFT]
        distance = f"{found['clean']['mean_distance_before_end_m']:.1f}" if "clean" in found else "–"
        lines.append(f"| {policy} | {family} | {episodes} | " + " | ".join(shown) + f" | {distance} |")
    stale = len(everything) - len(cells)
    if stale:
        lines.append(f"\n{stale} cell(s) measured on scenes of an older generator are left out: run them again.")
    return "\n".join(lines)


def names(text: str, allowed: tuple[str, ...], option: str) -> list[str]:
    chosen = [x.strip() for x in text.split(",") if x.strip()]
    unknown = [x for x in chosen if x not in allowed]
    if unknown or not chosen:
        sys.exit(f"baselines.py: {option} {text!r}: use names from {', '.join(allowed)}")
    return chosen


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policies", default="oracle,planner,wander,circle,random", help="baselines to evaluate")
    p.add_argument("--families", default="open_few", help="scene families (held-out scene seed 1000)")
    p.add_argument("--sensors", default=",".join(SENSOR_SHIFT), help="sensor models")
    p.add_argument("--episodes", type=int, default=EvalConfig().episodes, help="episodes per cell (default 20)")
    p.add_argument("--memory-frames", type=int, default=DEFAULT_MEMORY,
                   help="depth frames the depth planner remembers (default %(default)s); another count is a row of "
                        "its own, which shows what a policy's frame stack allows")
    p.add_argument("--results", type=Path, default=RESULTS, help="results file (default bench/results/baselines.json)")
    p.add_argument("--threads", type=int, default=1, help="torch and OpenCV threads (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--table", action="store_true", help="print the markdown table of the results and exit")
    a = p.parse_args()
    if a.table:
        print(table(a.results))
        return
    if a.episodes < 1 or a.memory_frames < 1:
        sys.exit(f"baselines.py: --episodes and --memory-frames must be >= 1, got {a.episodes}, {a.memory_frames}")
    a.policies = names(a.policies, BASELINES, "--policies")
    a.sensors = names(a.sensors, SENSOR_SHIFT, "--sensors")
    a.families = [x.strip() for x in a.families.split(",") if x.strip()]
    os.environ.setdefault("OMP_NUM_THREADS", str(a.threads))
    import cv2

    cv2.setNumThreads(a.threads)
    run(a)


if __name__ == "__main__":
    main()
