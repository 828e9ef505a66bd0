"""How often the planner shield's depth planner judges a sensor model's frames otherwise than exact depth.

The oracle (policy.planner.MapPlanner) drives validation scenes while each step's frame under `--sensor` and
the exact depth of the same state are kept. Then a depth planner with the shield's config plans on each
stream, and its verdicts (which actions keep an escape) are compared step by step: on the sensor's frames,
how often it saw no escape at all (boxed in), how often all 7 verdicts matched those on exact depth, and how
many actions per step it called safe that exact depth did not (false safe) or the reverse (false unsafe).
Each config in `--configs` (ShieldConfig fields as JSON) is one row; the default rows are the shield with
pass_under_m 0.26 (the twin robot's height) and 0.

    python bench/planner_verdicts.py --sensor stereo --scenes open_few,cafe --episodes 3
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from tqdm import tqdm

from policy.env_setup import EnvSetup, load_scenes
from policy.planner import DepthPlanner, MapPlanner, PlannerConfig
from policy.planner_shield import ShieldConfig
from scenes.atomic import write_text_atomic
from twin.env import TrackedNavEnv
from twin.robot import read_collision_boxes

Step = tuple[np.ndarray, np.ndarray, dict]
"""(the sensor's frame, the exact depth of the same state, the info the planner is given)."""


def record(scenes: str, scene_seed: int, episodes: int, steps: int, sensor: str
           ) -> list[tuple[list[Step], Callable[[PlannerConfig], DepthPlanner]]]:
    """Per episode: the oracle-driven steps, and a depth planner for the episode's robot and camera."""
    recorded = []
    for i, spec in enumerate(tqdm(load_scenes(scenes, scene_seed, episodes)[:episodes], desc=f"record {scenes}")):
        env = TrackedNavEnv(spec, EnvSetup(sensor=sensor).env_config())
        obs, info = env.reset(seed=scene_seed + i)
        oracle, episode = MapPlanner.for_env(env), []
        for _ in range(steps):
            exact = env.contract.preprocess(env.sim.depth("policy"))
            episode.append((obs[-1].copy(), exact, {k: info[k] for k in ("command", "step")}))
            obs, _, terminated, truncated, info = env.step(oracle(obs, info))
            if terminated or truncated:
                break
        robot = env.sim.robot
        recorded.append((episode, functools.partial(
            DepthPlanner, env.config.actions, env.config.sim.camera.policy_intrinsics(), robot.optical_in_base(),
            (robot.geometry.length, robot.geometry.width), 1.0 / env.config.sim.control_hz,
            parts=read_collision_boxes(str(robot.urdf)))))
        env.close()
    return recorded


def verdicts(recorded: list[tuple[list[Step], Callable[[PlannerConfig], DepthPlanner]]], shield: ShieldConfig
             ) -> dict:
    """The depth planner of `shield` on the sensor's frames against the same planner on exact depth."""
    tally = {"steps": 0, "boxed_in": 0, "boxed_in_on_exact_depth": 0, "all_agree": 0, "false_safe": 0,
             "false_unsafe": 0}
    for episode, planner in recorded:
        on_sensor, on_exact = planner(shield.planner()), planner(shield.planner())
        for frame, exact, info in episode:
            on_sensor(frame[None], info)
            on_exact(exact[None], info)
            tally["steps"] += 1
            tally["boxed_in"] += int(not on_sensor.escape_seconds.any())
            tally["boxed_in_on_exact_depth"] += int(not on_exact.escape_seconds.any())
            tally["all_agree"] += int((on_sensor.safe_actions == on_exact.safe_actions).all())
            tally["false_safe"] += int((on_sensor.safe_actions & ~on_exact.safe_actions).sum())
            tally["false_unsafe"] += int((~on_sensor.safe_actions & on_exact.safe_actions).sum())
    n = max(tally["steps"], 1)
    return {"steps": tally["steps"], **{f"{k}_share": round(tally[k] / n, 3) for k in
                                        ("boxed_in", "boxed_in_on_exact_depth", "all_agree")},
            **{f"{k}_per_step": round(tally[k] / n, 3) for k in ("false_safe", "false_unsafe")}}


def add_recording_options(p: argparse.ArgumentParser, scenes: str, scenes_help: str) -> None:
    """--sensor, --scenes and --scene-seed: what is recorded (this bench's and bench/planner_step.py's)."""
    p.add_argument("--sensor", default="stereo", choices=("clean", "realsense", "kinect", "stereo"),
                   help="the sensor model of the recorded frames (default stereo)")
    p.add_argument("--scenes", default=scenes, help=f"{scenes_help} (default {scenes})")
    p.add_argument("--scene-seed", type=int, default=500, help="scene seed (default 500: validation scenes)")


def shield_configs(text: str) -> dict[str, ShieldConfig] | None:
    """--configs' rows (JSON: row name -> ShieldConfig fields changed from the default), or None after saying
    on stderr why they cannot be read."""
    try:
        configs = {name: dataclasses.replace(ShieldConfig(), **fields) for name, fields in json.loads(text).items()}
    except (json.JSONDecodeError, TypeError, ValueError, AttributeError) as e:
        print(f"--configs: {e}", file=sys.stderr)
        return None
    if not configs:
        print("--configs: no row", file=sys.stderr)
        return None
    return configs


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_recording_options(p, "open_few,cafe", "comma-separated families")
    p.add_argument("--episodes", type=int, default=3, help="episodes per family (default 3)")
    p.add_argument("--steps", type=int, default=120, help="steps per episode at most (default 120)")
    p.add_argument("--configs", default='{"pass_under_m 0.26": {"pass_under_m": 0.26}, "pass_under_m 0": '
                                        '{"pass_under_m": 0}}',
                   help="JSON: row name -> ShieldConfig fields changed from the default (default: passing under "
                        "points higher than 0.26 m, the twin robot's height, and not)")
    p.add_argument("--out", type=Path, default=Path("bench/results/planner_verdicts.json"),
                   help="results file (default bench/results/planner_verdicts.json); rows are merged in")
    args = p.parse_args(argv)
    configs = shield_configs(args.configs)
    if configs is None:
        return 2
    if min(args.episodes, args.steps) < 1:
        print("--episodes and --steps must be >= 1", file=sys.stderr)
        return 2
    results = json.loads(args.out.read_text()) if args.out.exists() else {}
    for family in args.scenes.split(","):
        try:
            recorded = record(family, args.scene_seed, args.episodes, args.steps, args.sensor)
        except ValueError as e:  # an unknown family or a bad scene file
            print(f"--scenes: {e}", file=sys.stderr)
            return 2
        for name, shield in configs.items():
            row = {"command": " ".join(["python bench/planner_verdicts.py", *(argv or sys.argv[1:])]),
                   "scenes": family, "scene_seed": args.scene_seed, "sensor": args.sensor,
                   "episodes": args.episodes, "shield": dataclasses.asdict(shield), **verdicts(recorded, shield)}
            results[f"{family}:{args.sensor}, {name}"] = row
            print(f"{family}:{args.sensor}, {name}: boxed in {row['boxed_in_share']:.0%} (exact depth "
                  f"{row['boxed_in_on_exact_depth_share']:.0%}), all verdicts agree {row['all_agree_share']:.0%}, "
                  f"false safe {row['false_safe_per_step']:.2f} and false unsafe {row['false_unsafe_per_step']:.2f} "
                  f"actions per step")
            write_text_atomic(args.out, json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
