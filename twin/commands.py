"""`twin drive` and `twin check`: drive the simulated robot and watch its depth camera; the drive options
`twin demo` (real.commands, on top of every package) reuses."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from twin.drive import POLICIES, drive
from twin.env import EnvConfig, sensor_setup
from twin.options import COUNT, NONNEGATIVE_INT, SENSORS
from twin.recording import VIDEO_FORMATS
from twin.sim import SimConfig


def add_commands(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser(
        "drive", help="drive the robot through a scene; write a video and PNG frames",
        description="Drive the tracked robot through a scene with a scripted or random policy. Writes "
                    "OUT/drive.webm (VP9, plays in browsers; or .mp4, .gif): the depth camera beside a top-down "
                    "view; OUT/frames/depth_NNNN.png "
                    "(uint16 millimetres, 128x160) and view_NNNN.png; OUT/summary.json.")
    d.add_argument("scene", help="built-in scene name (see `twin scenes list`) or a SceneSpec YAML file")
    add_drive_options(d, steps=150, out="out/drive")
    d.set_defaults(func=cmd_drive)

    chk = sub.add_parser("check", help="check that SAPIEN can render here (Vulkan device)",
                         description="Create a SAPIEN scene and print the render device; explains what "
                                     "to install when there is none.")
    chk.set_defaults(func=cmd_check)


def add_drive_options(p: argparse.ArgumentParser, steps: int, out: str, sensor: str = "clean",
                      randomize: bool = False) -> None:
    """The options of `twin drive` (and the driving part of `twin demo`), with their defaults."""
    p.add_argument("--steps", type=COUNT, default=steps, help=f"control steps at 5 Hz (default {steps})")
    p.add_argument("--policy", choices=POLICIES, default="wander",
                   help="wander: reactive, turns away from close depth (default); random: uniform actions")
    p.add_argument("--seed", type=int, default=0, help="seed for the episode and the random policy (default 0)")
    p.add_argument("--out", type=Path, default=Path(out), help=f"output folder (default {out})")
    p.add_argument("--format", choices=VIDEO_FORMATS, default="webm",
                   help="video format: webm (VP9, plays in browsers), mp4 (MPEG-4 Part 2: VLC, not browsers) or gif "
                        "(default webm)")
    p.add_argument("--png-every", type=NONNEGATIVE_INT, default=1, metavar="K",
                   help="write PNG frames every K steps; 0 = none (default 1)")
    p.add_argument("--native", action="store_true",
                   help="also write depth PNGs at the camera's native 848x480 (slower)")
    p.add_argument("--pan", type=float, default=0.0, help="camera head pan in rad, + = left (default 0)")
    p.add_argument("--tilt", type=float, default=0.0, help="camera head tilt in rad, + = down (default 0)")
    p.add_argument("--sensor", choices=SENSORS, default=sensor,
                   help=f"depth sensor model (default {sensor}); stereo renders and matches an IR pair (slow)")
    p.add_argument("--randomize", action=argparse.BooleanOptionalAction, default=randomize,
                   help="randomise lighting, materials, track slip, person speeds and sensor parameters "
                        f"(default {'on' if randomize else 'off'})")
    p.add_argument("--sensor-profile", default="", metavar="YAML",
                   help="a calibrated sensor profile (twin calibrate): its model and values replace --sensor, and "
                        "its ranges centre the sensor randomisation (default none)")


def cmd_drive(args: argparse.Namespace) -> int:
    """Drives the scene in args.scene (a name, a file or a SceneSpec) and prints the summary."""
    sensor, params, randomization = sensor_setup(args.sensor, args.sensor_profile, args.randomize)
    if args.native and sensor == "stereo":
        raise ValueError("--native with --sensor stereo: the stereo sensor renders its own infrared pair and "
                         "has no native-resolution depth of its own to write; drop --native")
    config = EnvConfig(sim=SimConfig(head_pan=args.pan, head_tilt=args.tilt), sensor=sensor, sensor_params=params,
                       randomization=randomization)
    result = drive(args.scene, args.out, steps=args.steps, policy=args.policy, seed=args.seed,
                   video_format=args.format, png_every=args.png_every, config=config, native=args.native)
    print(json.dumps(result.as_dict(), indent=2))
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    print(f"render device OK: {render_device()}")
    return 0


def render_device() -> str:
    """The Vulkan device SAPIEN renders with, in one line."""
    from twin.rendering import check_render_device

    summary = check_render_device().strip()
    return summary.splitlines()[0] if summary else "unknown"
