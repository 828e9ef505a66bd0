"""`twin drive`, `twin demo` and `twin check`: drive the simulated robot and watch its depth camera."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from randomization.depth_models import MODELS
from randomization.domain import DomainRandomization
from scenes.generate import generate_one
from scenes.spec import save_spec
from twin.drive import POLICIES, drive
from twin.env import EnvConfig
from twin.sim import SimConfig

DEMO_FAMILY = "cafe"


def add_commands(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser(
        "drive", help="drive the robot through a scene; write a video and PNG frames",
        description="Drive the tracked robot through a scene with a scripted or random policy. Writes "
                    "OUT/drive.mp4 (or .gif): the depth camera beside a top-down view; OUT/frames/depth_NNNN.png "
                    "(uint16 millimetres, 128x160) and view_NNNN.png; OUT/summary.json.")
    d.add_argument("scene", help="built-in scene name (see `twin scenes list`) or a SceneSpec YAML file")
    _drive_options(d, steps=150, out="out/drive")
    d.set_defaults(func=cmd_drive)

    demo = sub.add_parser(
        "demo", help="the whole pipeline on built-in defaults: scenes, driving, training, evaluation, gap report",
        description=f"Check the renderer, generate a randomised {DEMO_FAMILY} scene (walking persons included) "
                    "and drive it through the RealSense noise model (video, frames); train LND3QN briefly, "
                    "evaluate it and draw its report; then make synthetic 'real' recordings (the active-stereo "
                    "model, with clutter and a walking person the twin lacks), follow them with the twin, and "
                    "write the real-vs-twin gap report and a sensor calibration. Ends with the report's path.")
    _drive_options(demo, steps=150, out="out/demo", sensor="realsense", randomize=True)
    demo.add_argument("--train-steps", type=int, default=400,
                      help="then train LND3QN briefly in such scenes for this many steps and evaluate it "
                           "(default 400; 0 skips)")
    demo.add_argument("--no-gap", action="store_true", help="skip the recording, gap report and calibration")
    demo.set_defaults(func=cmd_demo)

    chk = sub.add_parser("check", help="check that SAPIEN can render here (Vulkan device)",
                         description="Create a SAPIEN scene and print the render device; explains what "
                                     "to install when there is none.")
    chk.set_defaults(func=cmd_check)


def _drive_options(p: argparse.ArgumentParser, steps: int, out: str, sensor: str = "clean",
                   randomize: bool = False) -> None:
    p.add_argument("--steps", type=int, default=steps, help=f"control steps at 5 Hz (default {steps})")
    p.add_argument("--policy", choices=POLICIES, default="wander",
                   help="wander: reactive, turns away from close depth (default); random: uniform actions")
    p.add_argument("--seed", type=int, default=0, help="seed for the episode and the random policy (default 0)")
    p.add_argument("--out", type=Path, default=Path(out), help=f"output folder (default {out})")
    p.add_argument("--format", choices=("mp4", "gif"), default="mp4", help="video format (default mp4)")
    p.add_argument("--png-every", type=int, default=1, metavar="K",
                   help="write PNG frames every K steps; 0 = none (default 1)")
    p.add_argument("--native", action="store_true",
                   help="also write depth PNGs at the camera's native 848x480 (slower)")
    p.add_argument("--pan", type=float, default=0.0, help="camera head pan in rad, + = left (default 0)")
    p.add_argument("--tilt", type=float, default=0.0, help="camera head tilt in rad, + = down (default 0)")
    p.add_argument("--sensor", choices=(*sorted(MODELS), "stereo"), default=sensor,
                   help=f"depth sensor model (default {sensor}); stereo renders and matches an IR pair (slow)")
    p.add_argument("--randomize", action=argparse.BooleanOptionalAction, default=randomize,
                   help="randomise lighting, materials, track slip, person speeds and sensor parameters "
                        f"(default {'on' if randomize else 'off'})")


def cmd_drive(args: argparse.Namespace) -> int:
    if args.steps < 1:
        raise SystemExit("twin: --steps must be >= 1")
    config = EnvConfig(sim=SimConfig(head_pan=args.pan, head_tilt=args.tilt), sensor=args.sensor,
                       randomization=DomainRandomization() if args.randomize else None)
    result = drive(args.scene, args.out, steps=args.steps, policy=args.policy, seed=args.seed,
                   video_format=args.format, png_every=args.png_every, config=config, native=args.native)
    print(json.dumps(result.as_dict(), indent=2))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    print(f"render device: {_device()}")
    spec = generate_one(DEMO_FAMILY, args.seed, 0)
    args.out.mkdir(parents=True, exist_ok=True)
    save_spec(spec, args.out / "scene.yaml")
    print(f"scene: {args.out / 'scene.yaml'} ({len(spec.obstacles)} obstacles, {len(spec.persons)} persons)")
    args.scene = spec
    cmd_drive(args)
    checkpoint = _demo_train_and_eval(args) if args.train_steps > 0 else None
    if not args.no_gap:
        from real.demo import validate  # the CLI sits on top of every package

        page = validate(args.out / "validation", checkpoint, args.seed)
        print(f"calibration: {args.out / 'validation' / 'calibration' / 'calibration.html'}")
        print(f"gap report (real vs twin depth; the 'real' recordings are synthetic, see the page): {page}")
    return 0


def _demo_train_and_eval(args: argparse.Namespace) -> Path:
    """A taste of the training pipeline: a short LND3QN run, then a held-out evaluation and a report."""
    import json

    from policy.config import make_config
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate, write_summary
    from policy.report import report
    from policy.run import train

    run = args.out / "train"
    config = make_config(algo="lnd3qn", scenes=DEMO_FAMILY, family_count=4, steps=args.train_steps,
                         seed=args.seed, learning_starts=min(200, args.train_steps // 2), replay_capacity=5000,
                         max_steps=200, sensor=args.sensor, randomize=args.randomize)
    checkpoint = train(config, run)
    summary = evaluate(checkpoint, EvalConfig(scenes=DEMO_FAMILY, family_count=2, episodes=2,
                                              env=EnvSetup(max_steps=200, sensor=args.sensor)))
    write_summary(summary, args.out / "eval.json")
    report([run], args.out / "report")
    print(json.dumps({k: summary[k] for k in ("success_rate", "reward_mean", "collisions_per_100m",
                                              "mean_speed_mps")}, indent=2))
    print(f"training run: {run}  evaluation: {args.out / 'eval.json'}  report: {args.out / 'report' / 'report.html'}")
    return checkpoint


def cmd_check(args: argparse.Namespace) -> int:
    print(f"render device OK: {_device()}")
    return 0


def _device() -> str:
    from twin.rendering import check_render_device

    summary = check_render_device().strip()
    return summary.splitlines()[0] if summary else "unknown"
