"""The validation commands: `twin gap` (the real-vs-twin depth gap report), `twin calibrate` (a sensor profile
fitted to a real recording) and `twin scenes from-scan` (the real room's twin)."""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

from real.tum import DISTORTION_COUNTS
from twin.options import COUNT, POSITIVE, number, numbers


def add_scene_commands(scenes_sub: argparse._SubParsersAction) -> None:
    """`twin scenes from-scan`, added to the scenes group by the CLI (it needs real-data readers)."""
    scan = scenes_sub.add_parser(
        "from-scan", help="a SceneSpec of a real room from a scanned mesh or posed depth frames",
        description="INPUT is a mesh (PLY, OBJ, GLB, in its world frame) or posed depth frames: a TUM folder "
                    "with groundtruth.txt, or `twin follow` pairs (their real frames and camera poses), fused "
                    "with open3d TSDF. The scan is turned so --world-up is up, its floor is fitted (not its "
                    "lowest point) and moved to z = 0, then cut off (the twin has its own); the rest becomes one "
                    "mesh obstacle at its fitted heights. OUT, OUT_mesh.ply and OUT_scan.json (the transform "
                    "`twin follow` applies to the same posed frames) are written; from posed frames the robot "
                    "starts where the first frame's camera stood. The twin renders such a scene (follow, gap); "
                    "its footprint is the mesh's hull, so it is not for driving.")
    scan.add_argument("input", type=Path, help="mesh file, TUM folder with poses, or twin-follow pairs")
    scan.add_argument("--out", type=Path, required=True, help="SceneSpec YAML to write")
    scan.add_argument("--name", default="", help="scene name (default: OUT's stem)")
    scan.add_argument("--voxel", type=float, default=0.02, help="TSDF voxel size in m (default 0.02)")
    scan.add_argument("--world-up", choices=("z", "y", "-y"), default="z",
                      help="the input's up axis: z (default), y, or -y (y down: KinectFusion, 7-Scenes); checked "
                           "against the scan's floor, with a warning when they disagree")
    add_depth_reading_options(scan)
    scan.set_defaults(func=cmd_from_scan)


def add_depth_topic_option(p: argparse.ArgumentParser, context: str = "") -> None:
    """--depth-topic: where a bag's depth is."""
    from real.config import BridgeConfig

    p.add_argument("--depth-topic", default=None,
                   help=f"{context}a bag's depth topic (default {BridgeConfig().depth.name})")


def add_depth_reading_options(p: argparse.ArgumentParser) -> None:
    """--depth-scale, --invalid-value, --intrinsics: what a reader of a folder of depth images would otherwise
    take from meta.json or infer (and refuse when it cannot tell)."""
    p.add_argument("--depth-scale", type=POSITIVE, default=None, metavar="M_PER_UNIT",
                   help="metres per unit of 16-bit depth images: 0.001 for millimetres, 0.0002 for TUM (default: "
                        "meta.json's scale_m_per_unit, TUM's for its depth.txt layout, else inferred from the "
                        "data and refused when ambiguous)")
    p.add_argument("--invalid-value", type=float, action="append", default=[], metavar="RAW",
                   help="a raw value that means no return, besides 0 and 65535 (repeatable)")
    p.add_argument("--intrinsics", type=numbers((4,), positive=True, what="fx,fy,cx,cy"), default=None,
                   metavar="FX,FY,CX,CY",
                   help="pinhole intrinsics in pixels of the images as stored (default: meta.json)")
    p.add_argument("--distortion", type=numbers(DISTORTION_COUNTS), default=None, metavar="K1,K2,P1,P2[,K3...]",
                   help="OpenCV distortion coefficients of the images as stored; they are undistorted to the "
                        "pinhole before use (default: meta.json's, else none)")


def depth_reading(args: argparse.Namespace):
    """The real.tum.DepthReading of add_depth_reading_options' arguments."""
    from real.tum import DepthReading

    return DepthReading(scale=args.depth_scale, invalid=tuple(args.invalid_value), intrinsics=args.intrinsics,
                        distortion=args.distortion)


def add_recording_options(eval_parser: argparse.ArgumentParser) -> None:
    """`twin eval CHECKPOINT --recording PATH`, added to policy's eval command by the CLI (it needs the
    real-data readers): the policy's decisions frame by frame on recorded real depth."""
    eval_parser.add_argument(
        "--recording", default=None, metavar="PATH",
        help="instead of scenes, replay recorded depth through the policy: a robot's rosbag2, `twin follow` "
             "pairs, a TUM-style folder of depth PNGs, or 'tum-sample' (the bundled real Kinect frames); "
             "writes OUT/decisions.jsonl, OUT/summary.json and OUT/strip.png (each frame with its action and "
             "Q-values)")
    add_depth_topic_option(eval_parser, "--recording: ")
    eval_parser.add_argument("--strip-frames", type=number(int, 2), default=12,
                             help="--recording: frames drawn in strip.png, spread over the recording (default 12)")
    add_depth_reading_options(eval_parser)
    eval_parser.set_defaults(func=functools.partial(_eval_or_replay, eval_parser.get_default("func")))


def _eval_or_replay(evaluate_in_scenes, args: argparse.Namespace) -> int:
    if args.recording is None:
        return evaluate_in_scenes(args)
    import json

    from policy.evaluate import BASELINES
    from real.policy_replay import evaluate_recording

    baselines = [c for c in args.checkpoint if c in BASELINES]
    if baselines:
        raise ValueError(f"--recording needs a trained policy, not the baseline {baselines[0]!r}")
    if args.planner_shield:
        raise ValueError("--planner-shield drives in scenes; on a recording the robot's commands are the "
                         "recorded ones, so there is nothing to veto (leave --planner-shield out)")
    summary = evaluate_recording(args.checkpoint, args.recording, args.out, args.depth_topic,
                                 strip_frames=args.strip_frames, reading=depth_reading(args), shield=args.shield)
    print(json.dumps(summary, indent=2))
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    gap = sub.add_parser(
        "gap", help="real-vs-twin depth gap report (HTML + JSON), with pass/fail thresholds",
        description="Assesses recordings: paired ones (`twin follow` output: AbsRel, SqRel, RMSE, MAE, "
                    "delta < 1.25^k, valid-ratio difference, invalid-mask IoU, flying pixels, error by range, "
                    "bias map) and real-only ones (a bag's depth or a TUM folder: histograms, sigma(z) from "
                    "plane fits, holes, temporal noise). Dynamic-person recordings leave the person region "
                    "out of the background metrics and report it on its own. Writes OUT/report.html and "
                    "OUT/report.json. Exit 1 when a --fail-above threshold is exceeded.")
    gap.add_argument("recordings", nargs="+", metavar="[LABEL=]PATH",
                     help="pairs (bag or folder from twin follow), a real bag, or a TUM folder")
    gap.add_argument("--out", type=Path, default=Path("out/gap"), help="report folder (default out/gap)")
    gap.add_argument("--dynamic", action="append", default=[], metavar="LABEL",
                     help="a recording of the dynamic-person scenario (labels with 'dynamic' or 'person' are)")
    gap.add_argument("--checkpoint", default=None,
                     help="policy for the agreement section: a checkpoint or a shipped policy's name")
    gap.add_argument("--fail-above", action="append", default=[], metavar="METRIC=VALUE",
                     help="exit 1 if METRIC exceeds VALUE in any recording (e.g. abs_rel=0.05); repeatable; an "
                          "unknown metric is refused")
    gap.add_argument("--fail-below", action="append", default=[], metavar="METRIC=VALUE",
                     help="exit 1 if METRIC is under VALUE in any recording (e.g. delta1=0.9); repeatable")
    add_depth_reading_options(gap)
    add_depth_topic_option(gap)
    gap.set_defaults(func=cmd_gap)

    cal = sub.add_parser(
        "calibrate", help="fit the twin's sensor model to a real recording; write a sensor profile",
        description="Fits the RealSense model's depth noise against range, speckle hole rate and size, edge "
                    "dropout and valid range to a recording's unpaired statistics, by simulation: on the twin's "
                    "frames for `twin follow` pairs, on the frames' own geometry (small holes filled, noise "
                    "smoothed) for real-only recordings (a bag with camera_info, or a folder of depth images). "
                    "Then renders the fitted model on those frames and checks that it reproduces the real "
                    "statistics (the round trip: sigma(z) per range bin, invalid ratio, median hole size). "
                    "Writes OUT/sensor_profile.yaml (for --sensor-profile), OUT/calibration.html and .json.")
    cal.add_argument("recording", type=Path, help="pairs (twin follow), a real bag, or a TUM folder")
    cal.add_argument("--model", choices=("realsense",), default="realsense",
                     help="sensor model to fit (default realsense)")
    cal.add_argument("--out", type=Path, default=Path("out/calibration"),
                     help="output folder (default out/calibration)")
    cal.add_argument("--max-frames", type=COUNT, default=10,
                     help="frames the fit uses, spread over the recording; its time is linear in them, about "
                          "20 s per 640x480 frame on 2 busy cores (default 10)")
    add_depth_reading_options(cal)
    add_depth_topic_option(cal)
    cal.set_defaults(func=cmd_calibrate)


def cmd_gap(args: argparse.Namespace) -> int:
    from policy.checkpoint import load_policy
    from real.gap_html import report_json, write_report
    from real.gap_report import (
        DEFAULT_THRESHOLDS,
        assess_pairs,
        assess_unpaired,
        check_thresholds,
        parse_thresholds,
    )
    from real.recordings import read_recording

    failing = parse_thresholds(args.fail_above, args.fail_below)
    reading = depth_reading(args)
    policy = load_policy(args.checkpoint) if args.checkpoint else None
    results = []
    for spec in args.recordings:
        label, _, path = spec.rpartition("=") if "=" in spec else ("", "", spec)
        path = Path(path)
        label = label or path.name
        dynamic = label in args.dynamic or any(w in label.lower() for w in ("dynamic", "person"))
        recording = read_recording(path, reading, args.depth_topic)
        print(f"{label}: {recording.note}")
        source = f"{path}; read as: {recording.note}"  # the report says what was assumed
        if recording.paired:
            results.append(assess_pairs(label, recording.pairs, "dynamic" if dynamic else "static", source, policy))
        else:
            results.append(assess_unpaired(label, recording.real, source))
    page = write_report(results, {**DEFAULT_THRESHOLDS, **failing}, args.out)
    failed = []
    for rec in report_json(results, failing)["recordings"]:
        shown = ("frames", "abs_rel", "rmse", "delta1", "person_coverage_mean") if rec["paired"] else (
            "frames", "real_noise_b", "real_hole_rate")
        line = ", ".join(f"{k} {rec['summary'][k]:.4g}" for k in shown if rec["summary"].get(k) is not None)
        print(f"{rec['label']} ({rec['scenario']}, {'paired' if rec['paired'] else 'real only'}): {line}")
        failed += [f"{rec['label']}: {k} = {c['value']:.4g} {'>' if c['direction'] == 'max' else '<'} "
                   f"{c['limit']:g}" for k, c in check_thresholds(rec["summary"], failing).items() if not c["passed"]]
    print(f"report: {page}")
    for f in failed:
        print(f"FAIL {f}")
    return 1 if failed else 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from randomization.sensor_profile import write_profile
    from real.calibrate import FITTED, fit_realsense, load_input, round_trip_rows, write_report

    real, clean, k, note = load_input(args.recording, depth_reading(args), args.depth_topic)
    print(f"{args.recording}: {note}")
    _, report = fit_realsense(real, k, clean, max_frames=args.max_frames, progress=True)
    report["reading"] = f"{args.recording}; read as: {note}"
    page = write_report(args.out, k, report)
    profile = write_profile(args.out / "sensor_profile.yaml", "realsense", report["params"],
                            {k_: v for k_, v in report.items() if k_ != "params"}, str(args.recording))
    print(f"method: {report['method']}, {report['frames_used']} frames")
    for name in FITTED:
        print(f"{name:21s} default {report['default_params'][name]:9.5g}  calibrated {report['params'][name]:9.5g}")
    print("fit error: " + ", ".join(f"{k_} {v:.3g}" for k_, v in report["fit_error"].items()))
    trip = report["round_trip"]
    print(f"round trip ({'passed' if trip['passed'] else 'FAILED'}): real against the calibrated model")
    for row in round_trip_rows(trip):
        print(f"  {row['statistic']:22s} real {row['real']:>8s}  twin {row['twin']:>8s}  {row['result']}")
    for warning in report["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    print(f"profile: {profile}\nreport: {page}")
    return 0


def cmd_from_scan(args: argparse.Namespace) -> int:
    from real.scan import posed_frames, scene_from_frames, scene_from_mesh

    src = args.input
    if src.is_file():
        spec = scene_from_mesh(src, args.out, args.name, up=args.world_up)
    else:
        frames = posed_frames(src, depth_reading(args))
        spec = scene_from_frames(frames, args.out, args.name, args.voxel, up=args.world_up)
    print(f"scene: {args.out} ({spec.description}); robot_start {spec.robot_start.x}, {spec.robot_start.y}")
    return 0

