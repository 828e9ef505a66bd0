"""`twin demo`: the whole pipeline on built-in defaults, on top of every package.

A randomised cafe driven through the RealSense model (twin), a short LND3QN run with its held-out
evaluation and report (policy), then the validation half: a synthetic "real" recording, twin-follows-real,
the gap report and a calibration (real).

There is no real robot here, so the "real" recordings are made by the twin itself and labelled SYNTHETIC
everywhere: the active-stereo sensor model (a rendered infrared pair matched with SGBM) in scenes with
things the twin's scenes lack: clutter in the static scenario, a walking person in the dynamic one. The
twin then follows each recording in its own (incomplete) scene, so the gap report has something real to
find: the stereo model's noise and holes everywhere, and localised gaps where the clutter and the
person stand. The bundled real Kinect frames get their own, unpaired section.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from tqdm import tqdm

from real.bag import BagReader, BagTransport
from real.follow import Follower
from real.pairs_io import PairWriter, read_pairs
from real.sim_robot import SimRobot, SimRobotConfig
from scenes.catalog import resolve_scene
from scenes.spec import Box, Cylinder, SceneSpec

SYNTHETIC_NOTE = ("SYNTHETIC recording: made by the tracktwin twin with the active-stereo sensor model, in a "
                  "scene with {what} that the twin's own scene lacks. Not real-robot data.")


def with_clutter(spec: SceneSpec) -> SceneSpec:
    """The scene plus things its twin does not know about."""
    clutter = (Box(center=(1.6, -1.3), size=(0.4, 0.4, 0.6), color=(0.3, 0.3, 0.35)),
               Cylinder(center=(2.6, 0.3), radius=0.15, height=0.9, color=(0.6, 0.2, 0.2)))
    return dataclasses.replace(spec, name=spec.name + "_cluttered", obstacles=spec.obstacles + clutter)


def record(spec: SceneSpec, out: Path, what: str, seconds: float = 5.0, seed: int = 0) -> Path:
    """The twin driving a gentle right-hand arc from the scene's start (clear of the built-in scenes'
    obstacles), recorded as a robot's bag: stereo depth at 10 Hz, odometry and tf at 50 Hz."""
    with BagTransport(write=out) as bag:
        robot = SimRobot(spec, bag, SimRobotConfig(realtime=False, sensor="stereo", width=424, height=240,
                                                   depth_hz=10, odom_hz=50, seed=seed))
        steps = round(seconds * robot.config.physics_hz)
        for i in tqdm(range(steps), desc=f"record {out.name} (synthetic)", unit="step", leave=False):
            robot.obey(0.3, -0.15 - 0.1 * math.sin(2 * math.pi * i / steps))
            robot.step()
        collisions = robot.stats.collisions
        robot.close()
    if collisions:
        tqdm.write(f"note: the scripted drive touched something {collisions} time(s) in {spec.name}")
    (out / "SYNTHETIC.txt").write_text(SYNTHETIC_NOTE.format(what=what) + "\n")
    return out


def follow(bag_path: Path, twin_scene: SceneSpec, out: Path) -> Path:
    follower = Follower(twin_scene)
    with BagReader(bag_path) as bag, PairWriter(out, "folder") as writer:
        for pair in follower.follow(bag.records()):
            writer.write(pair)
    follower.close()
    return out


def validate(out: Path, checkpoint: Path | None = None, seed: int = 0) -> Path:
    """Records, follows, reports and calibrates; returns the gap report's HTML page."""
    from policy.checkpoint import load_policy
    from randomization.sensor_profile import write_profile
    from real.calibrate import fit_realsense
    from real.calibrate import write_report as write_calibration
    from real.gap_html import write_report
    from real.gap_report import DEFAULT_THRESHOLDS, assess_pairs, assess_unpaired
    from real.tum import bundled_sample, read_tum

    out.mkdir(parents=True, exist_ok=True)
    static_twin = resolve_scene("real_a_two_boxes_wall")
    dynamic_real = resolve_scene("real_d_dynamic_arena")
    dynamic_twin = dataclasses.replace(dynamic_real, persons=())  # the twin does not model the walker
    static_bag = record(with_clutter(static_twin), out / "synthetic_real_static", "unmodelled clutter", seed=seed)
    dynamic_bag = record(dynamic_real, out / "synthetic_real_dynamic", "a walking person", seed=seed + 1)
    static_pairs = list(read_pairs(follow(static_bag, static_twin, out / "pairs_static")))
    dynamic_pairs = list(read_pairs(follow(dynamic_bag, dynamic_twin, out / "pairs_dynamic")))
    policy = load_policy(checkpoint) if checkpoint is not None else None
    results = [assess_pairs("static (synthetic real: stereo + clutter)", static_pairs, "static",
                            str(static_bag), policy),
               assess_pairs("dynamic person (synthetic real: stereo + walker)", dynamic_pairs, "dynamic",
                            str(dynamic_bag), policy)]
    sample = read_tum(bundled_sample())
    results.append(assess_unpaired("bundled real Kinect frames (TUM RGB-D)", [f.depth for f in sample],
                                   "assets/realdepth_sample"))
    note = ("<h2>About these recordings</h2><p>The two paired recordings are <b>synthetic</b>: the twin made them "
            "with its active-stereo sensor model in scenes with clutter and a walking person that the twin's own "
            "scenes lack, to show what the report finds; the gaps are real measurements of those differences. "
            "The last section uses three <b>real</b> Kinect v1 frames from the TUM RGB-D benchmark (Sturm et al., "
            "IROS 2012, CC BY 4.0), unpaired: their noise sigma(z) from plane fits, depth histogram and holes, "
            "for comparison with the twin's sensor models.</p>")
    page = write_report(results, DEFAULT_THRESHOLDS, out / "gap", extra_sections=note)
    calibration_frames = static_pairs[:20]
    k = calibration_frames[0].intrinsics
    _, report = fit_realsense([p.real for p in calibration_frames], k, [p.twin for p in calibration_frames])
    write_calibration(out / "calibration", k, report)
    write_profile(out / "calibration" / "sensor_profile.yaml", "realsense", report["params"],
                  {k_: v for k_, v in report.items() if k_ != "params"}, str(static_bag) + " (synthetic)")
    return page


DEMO_FAMILY = "cafe"
"""The generator family the demo drives and trains in."""


def run_demo(args) -> int:
    """The demo for parsed `twin demo` arguments (the drive options, --train-steps, --no-gap)."""
    from scenes.generate import generate_one
    from scenes.spec import save_spec
    from twin.commands import cmd_drive, render_device

    print(f"render device: {render_device()}")
    spec = generate_one(DEMO_FAMILY, args.seed, 0)
    args.out.mkdir(parents=True, exist_ok=True)
    save_spec(spec, args.out / "scene.yaml")
    print(f"scene: {args.out / 'scene.yaml'} ({len(spec.obstacles)} obstacles, {len(spec.persons)} persons)")
    args.scene = spec
    cmd_drive(args)
    checkpoint = train_and_evaluate(args.out, args.train_steps, args.seed, args.sensor, args.randomize) \
        if args.train_steps > 0 else None
    trained = demo_policy(args.trained_policy)
    if trained is not None:
        drive_unseen_cafe(trained, args.out / "trained_policy", args.seed)
    if not args.no_gap:
        page = validate(args.out / "validation", checkpoint, args.seed)
        print(f"calibration: {args.out / 'validation' / 'calibration' / 'calibration.html'}")
        print(f"gap report (real vs twin depth; the 'real' recordings are synthetic, see the page): {page}")
    return 0


def demo_policy(arg: str) -> str | None:
    """The policy the demo drives: the argument, or with 'auto' the first shipped policy (None if none)."""
    from policy.checkpoint import shipped_names

    if arg == "none":
        return None
    if arg != "auto":
        return arg
    names = shipped_names()
    if not names:
        print("no shipped policy in assets/policies: skipping the trained-policy drive (twin export-policy "
              "ships one)")
        return None
    return names[0]


def drive_unseen_cafe(policy: str, out: Path, seed: int) -> dict:
    """The trained policy drives a cafe with walking persons generated from a scene seed no training used,
    through the RealSense model; writes OUT/episode.webm and OUT/eval.json."""
    import json

    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate, headline, write_summary

    config = EvalConfig(scenes=DEMO_FAMILY, scene_seed=100_000 + seed, family_count=1, episodes=1,
                        env=EnvSetup(max_steps=300, sensor="realsense"))
    summary = evaluate(policy, config, video_path=out / "episode.webm")
    write_summary(summary, out / "eval.json")
    episode = summary["per_episode"][0]
    print(json.dumps({"policy": policy, "scene": episode["scene"], **headline(summary)}, indent=2))
    print(f"trained policy in an unseen cafe ({'survived' if episode['success'] else 'collided'} after "
          f"{episode['length']} decisions, {episode['distance_m']:.1f} m): {out / 'episode.webm'}")
    return summary


def train_and_evaluate(out: Path, steps: int, seed: int, sensor: str, randomize: bool) -> Path:
    """A taste of the training pipeline: a short LND3QN run, then a held-out evaluation and a report."""
    import json

    from policy.config import make_config
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate, write_summary
    from policy.report import report
    from policy.run import train

    run = out / "train"
    config = make_config(algo="lnd3qn", scenes=DEMO_FAMILY, family_count=4, steps=steps, seed=seed,
                         learning_starts=min(200, steps // 2), replay_capacity=5000, max_steps=200, sensor=sensor,
                         randomize=randomize)
    checkpoint = train(config, run)
    summary = evaluate(checkpoint, EvalConfig(scenes=DEMO_FAMILY, family_count=2, episodes=2,
                                              env=EnvSetup(max_steps=200, sensor=sensor)))
    write_summary(summary, out / "eval.json")
    report([run], out / "report")
    print(json.dumps({k: summary[k] for k in ("success_rate", "reward_mean", "collisions_per_100m",
                                              "mean_speed_mps")}, indent=2))
    print(f"training run: {run}  evaluation: {out / 'eval.json'}  report: {out / 'report' / 'report.html'}")
    return checkpoint
