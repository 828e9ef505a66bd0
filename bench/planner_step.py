"""What the planner shield's depth planner costs per step, by config, on the same recorded frames.

One oracle-driven episode of a scene family is recorded under a sensor model (bench/planner_verdicts.py's
recording); then each config's planner replays it, the configs taking turns in every round so that a noisy
machine's slow spells hit them alike. Reports milliseconds per planner step and each config's ratio to the
first one, measured in the same run. Run it on a quiet machine, on one core as a robot's planner runs:
OMP_NUM_THREADS=1 python bench/planner_step.py (OpenCV is at 1 thread already: twin.sensors sets it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

from planner_verdicts import add_recording_options, record, shield_configs  # a sibling script
from timing import interleaved

from policy.planner_shield import ShieldConfig
from scenes.atomic import write_text_atomic

DEFAULT_CONFIGS = ('{"pass-under off": {}, "pass_under_m 0.26": {"pass_under_m": 0.26}, '
                   '"pass_under_m 0.26, by part": {"pass_under_m": 0.26, "by_part": true}}')


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_recording_options(p, "open_few", "scene family")
    p.add_argument("--steps", type=int, default=60, help="steps recorded (default 60)")
    p.add_argument("--rounds", type=int, default=5, help="timing rounds; the median is reported (default 5)")
    p.add_argument("--configs", default=DEFAULT_CONFIGS,
                   help="JSON: row name -> ShieldConfig fields changed from the default; the first row is the "
                        "baseline of the ratios (default: pass-under off, 0.26, 0.26 by part)")
    p.add_argument("--out", type=Path, default=Path("bench/results/planner_step.json"),
                   help="results file (default bench/results/planner_step.json)")
    args = p.parse_args(argv)
    configs = shield_configs(args.configs)
    if configs is None:
        return 2
    if min(args.steps, args.rounds) < 1:
        print("--steps and --rounds must be >= 1", file=sys.stderr)
        return 2
    try:
        [(episode, planner)] = record(args.scenes, args.scene_seed, 1, args.steps, args.sensor)
    except ValueError as e:  # an unknown family or a bad scene file
        print(f"--scenes: {e}", file=sys.stderr)
        return 2

    def replay(shield: ShieldConfig) -> None:
        depth_planner = planner(shield.planner())
        for frame, _, info in episode:
            depth_planner(frame[None], info)

    seconds = interleaved({name: (lambda s=shield: replay(s)) for name, shield in configs.items()},
                          rounds=args.rounds, n=1)
    baseline = next(iter(seconds.values()))
    rows = {name: {"ms_per_step": round(s / len(episode) * 1000, 1), "ratio": round(s / baseline, 2),
                   "shield": dataclasses.asdict(configs[name])} for name, s in seconds.items()}
    for name, row in rows.items():
        print(f"{name}: {row['ms_per_step']} ms per step, {row['ratio']}x the first row")
    result = {"command": " ".join(["OMP_NUM_THREADS=1 python bench/planner_step.py", *(argv or sys.argv[1:])]),
              "measured": time.strftime("%Y-%m-%d"),
              "sensor": args.sensor, "scenes": args.scenes, "scene_seed": args.scene_seed,
              "steps": len(episode), "rounds": args.rounds, "rows": rows}
    write_text_atomic(args.out, json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
