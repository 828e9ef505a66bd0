"""The ROS 2 bridge's commands (ros doctor, bag, record, replay, sim-robot, follow, drive-policy) and `twin demo`;
the validation commands are in real/validation_commands.py."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from policy.commands import add_planner_shield_options, shield_config
from real.validation_commands import add_depth_reading_options
from twin.options import NONNEGATIVE, NONNEGATIVE_INT, POSITIVE, SENSORS, field_help

SIM = ("real.sim_robot", "SimRobotConfig")


def add_commands(sub: argparse._SubParsersAction) -> None:
    from twin.commands import add_drive_options

    demo = sub.add_parser(
        "demo", help="the whole pipeline on built-in defaults: scenes, driving, training, evaluation, gap report",
        description="Check the renderer, generate a randomised cafe scene (walking persons included) "
                    "and drive it through the RealSense noise model (video, frames); train LND3QN briefly, "
                    "evaluate it and draw its report; then make synthetic 'real' recordings (the active-stereo "
                    "model, with clutter and a walking person the twin lacks), follow them with the twin, and "
                    "write the real-vs-twin gap report and a sensor calibration. Ends with the report's path.")
    add_drive_options(demo, steps=150, out="out/demo", sensor="realsense", randomize=True)
    demo.add_argument("--train-steps", type=NONNEGATIVE_INT, default=400,
                      help="then train LND3QN briefly in such scenes for this many steps and evaluate it "
                           "(default 400; 0 skips)")
    demo.add_argument("--trained-policy", default="auto", metavar="NAME|CHECKPOINT",
                      help="then drive this trained policy (a shipped policy's name or a checkpoint) through a "
                           "cafe it never saw (held-out scene seed), with video; 'auto' (default) takes the "
                           "shipped one if there is one, 'none' skips")
    demo.add_argument("--no-gap", action="store_true", help="skip the recording, gap report and calibration")
    demo.set_defaults(func=cmd_demo)

    ros = sub.add_parser("ros", help="the live ROS 2 graph: why nothing arrives (twin ros doctor)",
                         description="Look at the live ROS 2 graph the way DDS discovery reports it.")
    ros_sub = ros.add_subparsers(dest="ros_command", required=True, metavar="ROS_COMMAND")
    doc = ros_sub.add_parser(
        "doctor", help="participants, topics, types and QoS on the domain, and the usual faults",
        description="Listens to DDS discovery on the domain for --wait seconds and lists every participant "
                    "(with its ROS nodes), every ROS topic with its type names, publishers and subscribers and "
                    "their QoS. Then it flags the usual reasons why nothing arrives: a type-name mismatch, a "
                    "reliable subscriber on a best-effort publisher, a transient-local subscriber on a volatile "
                    "publisher, a subscriber with no publisher, the bridge's topics (or --topic) without a "
                    "publisher, the topics on another domain (--scan), and UDP receive buffers too small for "
                    "large images. Exit 1 if an error is found, else 0.")
    _domain_option(doc)
    doc.add_argument("--wait", type=POSITIVE, default=4.0,
                     help="seconds to listen (default 4: Fast DDS sends node names after its first heartbeat)")
    doc.add_argument("--topic", action="append", default=None, metavar="NAME",
                     help="a topic that should have a publisher (repeatable; default: the bridge's depth, "
                          "camera_info, odom and cmd_vel)")
    doc.add_argument("--scan", default="0-20", metavar="A-B",
                     help="other domains to look at for a wrong ROS_DOMAIN_ID (default 0-20; 'none' to skip)")
    doc.add_argument("--json", action="store_true", help="print JSON instead of text")
    doc.set_defaults(func=cmd_ros_doctor)

    bag = sub.add_parser("bag", help="inspect rosbag2 bags (MCAP or sqlite3)",
                         description="Work with rosbag2 bags as `ros2 bag record` writes them, without ROS.")
    bag_sub = bag.add_subparsers(dest="bag_command", required=True, metavar="BAG_COMMAND")
    info = bag_sub.add_parser(
        "info", help="topics, rates, encodings, gaps and problems of a bag",
        description="Decodes every message and prints per topic: type, count, rate, gaps, depth encodings "
                    "and sizes; then every problem found (undecodable messages, unknown encodings, NaN/inf "
                    "depth, sizes that disagree with camera_info, stamps going backwards, gaps, depth "
                    "without camera_info), each naming its topic and stamp. Exit 0 even with warnings; "
                    "2 if the bag cannot be read.")
    info.add_argument("bag", type=Path, help="bag folder (or its .mcap / .db3 file)")
    info.add_argument("--json", action="store_true", help="print JSON instead of the table")
    info.set_defaults(func=cmd_bag_info)
    fix = bag_sub.add_parser(
        "repair", help="write a closed copy of a recording that was killed before it closed",
        description="Reads every message that survived in BAG's data files (a recording killed halfway has "
                    "no metadata.yaml and an unfinished MCAP or sqlite3 file) and writes a new, properly "
                    "closed bag that ros2 bag and other tools open.")
    fix.add_argument("bag", type=Path, help="the damaged bag folder")
    fix.add_argument("--out", type=Path, default=None, help="new bag folder (default BAG_repaired)")
    fix.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                     help="storage of the copy (default mcap)")
    fix.set_defaults(func=cmd_bag_repair)

    rec = sub.add_parser(
        "record", help="record live ROS 2 topics into a bag (no ROS needed)",
        description="Subscribes to the bridge's streams (depth, camera_info, odom, tf, cmd_vel) and writes a "
                    "rosbag2 bag with their QoS. Ctrl-C, --duration or --max-messages end it; the bag is "
                    "always closed properly.")
    rec.add_argument("out", type=Path, help="new bag folder")
    _live_options(rec)
    rec.add_argument("--duration", type=NONNEGATIVE, default=0.0, help="seconds to record (default: until Ctrl-C)")
    rec.add_argument("--max-messages", type=int, default=0, help="stop after N messages (default: no limit)")
    rec.add_argument("--idle-timeout", type=NONNEGATIVE, default=5.0,
                     help="stop when nothing arrived for this many seconds after the first message, e.g. a "
                          "publisher that died (default 5; 0 = never). Recording also stops when every "
                          "publisher it records has left")
    rec.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    rec.set_defaults(func=cmd_record)

    rep = sub.add_parser(
        "replay", help="publish a bag live, paced by its timestamps",
        description="Publishes every topic of BAG with its original spacing (divided by --rate), with the "
                    "bridge's QoS for known topics, looping with --loop.")
    rep.add_argument("bag", type=Path, help="bag folder")
    _live_options(rep)
    rep.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1.0)")
    rep.add_argument("--loop", action="store_true", help="start again at the end (Ctrl-C stops)")
    rep.set_defaults(func=cmd_replay)

    sim = sub.add_parser(
        "sim-robot", help="run the twin as if it were the real robot on ROS 2",
        description="Publishes depth (through a sensor model), camera_info, odom and tf at the real sensor's "
                    "rates and obeys /cmd_vel (Twist, or TwistStamped with --cmd-vel-stamped); with no command "
                    "for --command-timeout seconds the robot stops. Live over DDS (RViz, Foxglove or Nav2 "
                    "can use it), through rclpy, or into a bag with --bag.")
    sim.add_argument("scene", help="built-in scene name or SceneSpec YAML")
    _live_options(sim)
    sim.add_argument("--bag", type=Path, default=None, help="write the streams into this new bag instead")
    sim.add_argument("--duration", type=NONNEGATIVE, default=0.0, help="simulated seconds (default: until Ctrl-C)")
    sim.add_argument("--sensor", choices=SENSORS, default="realsense", help=field_help(*SIM, "sensor"))
    sim.add_argument("--resolution", default="848x480", help="depth WIDTHxHEIGHT (default 848x480)")
    sim.add_argument("--depth-hz", type=POSITIVE, default=30.0, help="depth rate (default 30)")
    sim.add_argument("--odom-hz", type=POSITIVE, default=50.0, help="odom and tf rate (default 50)")
    sim.add_argument("--encoding", choices=("16UC1", "32FC1"), default="16UC1", help=field_help(*SIM, "encoding"))
    sim.add_argument("--command-timeout", type=POSITIVE, default=0.5, help="watchdog timeout in s (default 0.5)")
    sim.add_argument("--cmd-vel-stamped", action="store_true", help="expect TwistStamped on /cmd_vel")
    sim.add_argument("--no-realtime", action="store_true", help="run as fast as possible (stamps in sim time)")
    sim.add_argument("--reliable-sensors", action="store_true",
                     help="offer depth, camera_info and odom reliable (as realsense2_camera does by default), so "
                          "subscribers with ROS 2's default QoS match too; default: best effort (SENSOR_DATA)")
    sim.set_defaults(func=cmd_sim_robot)

    fol = sub.add_parser(
        "follow", help="render the twin at the real camera's poses: (real, twin) depth pairs",
        description="For every depth frame of BAG (with camera_info and odom or tf), finds the camera pose at "
                    "its stamp (odometry interpolated, tf base -> optical or the URDF's extrinsics), renders "
                    "the twin's depth there with the real intrinsics, and writes the time-aligned pairs to a "
                    "bag (/real/depth, /twin/depth, /real/camera_info, /twin/camera_pose) or a folder of .npz. "
                    "--live follows the robot's live topics instead.")
    fol.add_argument("bag", type=Path, nargs="?", default=None,
                     help="the real recording: a bag (rosbag2 folder or ROS 1 .bag) with odometry, or a folder of "
                          "depth frames with groundtruth.txt poses (the scene's world frame, as `twin scenes "
                          "from-scan` of the same folder builds it)")
    fol.add_argument("--live", action="store_true", help="follow live topics instead of a bag (see --transport)")
    fol.add_argument("--duration", type=NONNEGATIVE, default=0.0,
                     help="with --live: seconds from the first message (default: until Ctrl-C)")
    fol.add_argument("--max-pairs", type=int, default=0, help="with --live: stop after N pairs (default: no limit)")
    fol.add_argument("--no-publish", action="store_true",
                     help="with --live: do not publish /twin/depth, /twin/depth_error and /twin/camera_info "
                          "(published by default, at each real stamp, for RViz or Foxglove)")
    fol.add_argument("--dynamic", action="store_true",
                     help="with --live: the dynamic scenario (a walking person): the rolling summary reports the "
                          "person region on its own and leaves it out of the background figures")
    _live_options(fol)
    fol.add_argument("--scene", required=True, help="twin SceneSpec of the real room (name or YAML)")
    fol.add_argument("--out", type=Path, required=True, help="new bag folder, or a folder with --format folder")
    fol.add_argument("--format", choices=("bag", "folder"), default="bag", help="output format (default bag)")
    fol.add_argument("--initial-pose", default=None, metavar="X,Y,YAW",
                     help="scene pose where odometry started (default: the scene's robot_start)")
    fol.add_argument("--align-icp", action="store_true",
                     help="refine the initial pose by ICP of the first frames against the twin (odometry drift)")
    fol.add_argument("--clock-offset", type=float, default=0.0,
                     help="camera clock minus base clock, seconds (default 0)")
    fol.add_argument("--max-odom-gap", type=float, default=0.2,
                     help="drop a frame without odometry within this many seconds of it (default 0.2)")
    add_depth_reading_options(fol)
    fol.set_defaults(func=cmd_follow)

    pol = sub.add_parser(
        "drive-policy", help="drive the real robot (or the twin) with a trained policy over ROS 2",
        description="Subscribes to depth, preprocesses it exactly as in training, builds the 4-frame stack at "
                    "5 Hz, runs the policy and publishes /cmd_vel. Zero velocity while depth is stale "
                    "(--depth-timeout) or invalid. Every decision (stamp, Q-values, action, command, reason) "
                    "goes to --log as JSON lines. --sim SCENE starts `twin sim-robot SCENE` in another process "
                    "on a private DDS domain and drives it.")
    pol.add_argument("checkpoint", help="checkpoint.pt from `twin train`, or a shipped policy's name (assets/policies)")
    _live_options(pol)
    pol.add_argument("--sim", default=None, metavar="SCENE", help="drive the twin of SCENE instead of a robot")
    pol.add_argument("--duration", type=NONNEGATIVE, default=0.0, help="seconds to drive (default: until Ctrl-C)")
    pol.add_argument("--depth-timeout", type=POSITIVE, default=0.5, help="stale-depth watchdog in s (default 0.5)")
    pol.add_argument("--log", type=Path, default=Path("out/drive_policy/decisions.jsonl"),
                     help="decision log, JSON lines (default out/drive_policy/decisions.jsonl)")
    pol.add_argument("--cmd-vel-stamped", action="store_true", help="publish TwistStamped on /cmd_vel")
    add_planner_shield_options(pol)
    pol.set_defaults(func=cmd_drive_policy)


def _domain_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: the environment's, or 0)")


def _live_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--transport", choices=("dds", "rclpy"), default="dds",
                   help="dds: the cyclonedds wheel, no ROS needed (default); rclpy: rclpy from `tracktwin[ros]` "
                        "or a sourced ROS 2 Jazzy")
    _domain_option(p)


def parse_domains(text: str) -> list[int]:
    """'0-20' or '0,5,7' or 'none' -> domain ids."""
    if text.strip().lower() in ("", "none"):
        return []
    out: list[int] = []
    try:
        for part in text.split(","):
            a, _, b = part.partition("-")
            out += list(range(int(a), int(b or a) + 1))
    except ValueError:
        raise ValueError(f"--scan must look like 0-20 or 0,5,7 (or none), got {text!r}") from None
    if any(not 0 <= d <= 232 for d in out):
        raise ValueError(f"--scan: DDS domain ids for ROS 2 lie in 0-232, got {text!r}")
    return out


def cmd_ros_doctor(args: argparse.Namespace) -> int:
    import json

    from real.discovery import diagnose, discover, format_graph, scan_domains

    config = _bridge(args)
    wanted = args.topic or [config.depth.name, config.camera_info.name, config.odom.name, config.cmd_vel.name]
    others = parse_domains(args.scan)
    print(f"listening on domain {config.domain_id} for {args.wait:g} s"
          + (f" (and on domains {args.scan} for a wrong ROS_DOMAIN_ID)" if others else "") + " ...", flush=True)
    graphs = scan_domains([config.domain_id, *others], args.wait) if others else {config.domain_id: discover(
        config.domain_id, args.wait)}
    graph = graphs[config.domain_id]
    findings = diagnose(graph, wanted, graphs)
    if args.json:
        topics = {t: [{"kind": e.kind, "type": e.type_name, "ros_type": e.ros_type, "owner": graph.owner(e),
                       "reliability": e.reliability, "durability": e.durability, "depth": e.depth}
                      for e in eps] for t, eps in graph.ros_topics().items()}
        print(json.dumps({"domain_id": config.domain_id,
                          "participants": [{"guid": p.key, "nodes": p.nodes, "process": p.process}
                                           for p in graph.remote()],
                          "topics": topics,
                          "other_domains": {d: len(g.remote()) for d, g in graphs.items() if d != config.domain_id},
                          "findings": [f.__dict__ for f in findings]}, indent=2))
    else:
        print(format_graph(graph))
        print(f"{len(findings)} finding(s)" + (":" if findings else ": nothing wrong seen"))
        for f in findings:
            print(f"  {f}")
    return 1 if any(f.level == "error" for f in findings) else 0


def _bridge(args: argparse.Namespace):
    import dataclasses

    from real.config import BridgeConfig

    config = BridgeConfig(cmd_vel_stamped=getattr(args, "cmd_vel_stamped", False))
    if getattr(args, "reliable_sensors", False):
        config = config.with_reliable_sensors()
    return config if args.domain_id is None else dataclasses.replace(config, domain_id=args.domain_id)


def cmd_demo(args: argparse.Namespace) -> int:
    from real.demo import run_demo

    return run_demo(args)


def cmd_bag_repair(args: argparse.Namespace) -> int:
    from real.bag import repair

    out = args.out or args.bag.with_name(args.bag.name + "_repaired")
    count = repair(args.bag, out, args.storage)
    print(f"repaired: {count} messages into {out}")
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from real.live import open_live
    from real.relay import bridge_streams, record

    config = _bridge(args)
    with open_live(args.transport, config.domain_id, "tracktwin_record") as transport:
        stats = record(transport, args.out, bridge_streams(config), args.duration, args.max_messages, args.storage,
                       config=config, idle_timeout_s=args.idle_timeout)
    print(f"record: {stats.ended or 'stopped'}; closed {args.out} with {stats.contents()} in {stats.seconds:.1f} s")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from real.live import open_live
    from real.relay import replay

    config = _bridge(args)
    with open_live(args.transport, config.domain_id, "tracktwin_replay") as transport:
        stats = replay(args.bag, transport, config, args.rate, args.loop)
    print(f"replayed {stats.messages} messages ({stats.loops} pass(es)) in {stats.seconds:.1f} s")
    return 0


def parse_resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--resolution must look like 848x480, got {text!r}") from None
    if w < 8 or h < 8 or w % 2 or h % 2:
        raise ValueError(f"--resolution must be even and at least 8x8, got {text!r}")
    return w, h


def cmd_sim_robot(args: argparse.Namespace) -> int:
    import logging

    from real.bag import BagTransport
    from real.live import open_live
    from real.sim_robot import SimRobot, SimRobotConfig
    from scenes.catalog import resolve_scene

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    width, height = parse_resolution(args.resolution)
    bridge = _bridge(args)
    config = SimRobotConfig(depth_hz=args.depth_hz, odom_hz=args.odom_hz, command_timeout_s=args.command_timeout,
                            sensor=args.sensor, encoding=args.encoding, width=width, height=height,
                            realtime=not args.no_realtime, bridge=bridge)
    scene = resolve_scene(args.scene)
    transport = BagTransport(write=args.bag) if args.bag else open_live(args.transport, bridge.domain_id,
                                                                        "tracktwin_sim_robot")
    with transport:
        robot = SimRobot(scene, transport, config)
        try:
            stats = robot.run(args.duration)
        finally:
            robot.close()
    print(f"sim-robot: {stats.summary(config.depth_hz)}")
    return 0


def cmd_bag_info(args: argparse.Namespace) -> int:
    import json

    from real.bag_summary import format_summary, summarize

    summary = summarize(args.bag)
    if args.json:
        print(json.dumps({
            "bag": str(summary.path), "storage": summary.storage, "start_ns": summary.start_ns,
            "end_ns": summary.end_ns, "warnings": summary.warnings,
            "topics": {t: {"type": s.ros_type, "count": s.count, "rate_hz": round(s.rate_hz(), 3),
                           "gaps": len(s.gaps()), "encodings": sorted(s.encodings),
                           "sizes": sorted(f"{w}x{h}" for w, h in s.sizes)} for t, s in summary.topics.items()},
        }, indent=2))
    else:
        print(format_summary(summary))
    return 0


def parse_pose(text: str):
    from scenes.spec import Pose2D

    try:
        x, y, yaw = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--initial-pose must be X,Y,YAW (metres, radians), got {text!r}") from None
    return Pose2D(x, y, yaw)


def _follow_posed_frames(args: argparse.Namespace, follower) -> None:
    """A folder of depth frames with a pose each (TUM groundtruth.txt): pairs without odometry."""
    from tqdm import tqdm

    from real.pairs_io import PairWriter
    from real.scan import scan_transform_path, scene_from_scan
    from real.tum import describe_reading, read_tum
    from real.validation_commands import depth_reading

    frames = read_tum(args.bag, depth_reading(args))
    print(f"{args.bag}: {describe_reading(frames[0])}")
    if not any(f.pose is not None for f in frames):
        raise ValueError(f"{args.bag}: no camera poses to follow: a folder of frames needs groundtruth.txt "
                         f"(timestamp tx ty tz qx qy qz qw), a bag needs odometry")
    posed = ((round(f.stamp_s * 1e9), f.depth, f.intrinsics, f.pose) for f in frames)
    transform = scene_from_scan(args.scene) if Path(args.scene).is_file() else None
    if transform is not None:
        print(f"{args.bag}: poses mapped into {args.scene} with {scan_transform_path(Path(args.scene))}")
    with PairWriter(args.out, args.format) as out:
        for pair in tqdm(follower.follow_posed(posed, transform), total=len(frames), unit="pair", desc="follow"):
            out.write(pair)


def cmd_follow(args: argparse.Namespace) -> int:
    import logging

    from tqdm import tqdm

    from real.bag import BagReader
    from real.follow import FollowConfig, Follower, followed_streams
    from real.pairs_io import PairWriter
    from real.recordings import recording_kind
    from scenes.catalog import resolve_scene

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
    logging.getLogger("real.alignment").setLevel(logging.INFO)  # --align-icp says what it does and finds
    config = FollowConfig(initial_pose=parse_pose(args.initial_pose) if args.initial_pose else None,
                          align_icp=args.align_icp, clock_offset_s=args.clock_offset,
                          max_odom_gap_s=args.max_odom_gap)
    scene = resolve_scene(args.scene)
    if args.live == (args.bag is not None):
        raise ValueError("twin follow needs a BAG or --live (not both)")
    b = config.bridge
    follower = Follower(scene, config)
    try:
        posed = not args.live and recording_kind(args.bag) == "tum"
        if args.live:
            _follow_live(args, follower)
        elif posed:
            _follow_posed_frames(args, follower)
        else:
            with BagReader(args.bag) as bag:
                topics = bag.topics()
                depth_count = topics.get(b.depth.name)
                if depth_count is None:
                    raise ValueError(f"{args.bag}: no {b.depth.name} topic to follow")
                if b.odom.name not in topics:
                    raise ValueError(f"{args.bag}: no {b.odom.name} to place the camera: the twin cannot follow a "
                                     f"bag without odometry (topics: {', '.join(sorted(topics))})")
                wanted = [topic.name for topic, _ in followed_streams(b)]
                with PairWriter(args.out, args.format) as out, tqdm(total=depth_count.count, unit="pair",
                                                                    desc="follow") as bar:
                    for pair in follower.follow(bag.records(wanted)):
                        out.write(pair)
                        bar.update(1)
    finally:
        follower.close()
    st = follower.stats
    print(f"follow: {st.pairs} pairs from {st.depth_frames} depth frames into {args.out}; dropped "
          f"{st.dropped_no_odometry} without {'a pose' if posed else 'odometry'}, {st.dropped_no_camera_info} "
          f"before camera_info, "
          f"{st.bad_messages} undecodable messages")
    if st.depth_frames and not st.pairs:
        print(f"twin follow: no pair was made from {st.depth_frames} depth frames (see the drops above)",
              file=sys.stderr)
        return 1
    return 0


def _follow_live(args: argparse.Namespace, follower) -> None:
    """Feeds live depth, camera_info, odom and tf to the follower until --duration or Ctrl-C."""
    import time

    from tqdm import tqdm

    from real.follow import followed_streams
    from real.live import open_live
    from real.live_gap import LiveComparison
    from real.pairs_io import PairWriter

    bridge = _bridge(args)

    def samples(transport):
        end = float("inf")  # the duration counts from the first message (discovery can take seconds)
        while time.monotonic() < end:
            batch = transport.receive(0.1) or []
            if batch and end == float("inf") and args.duration:
                end = time.monotonic() + args.duration
            yield from batch

    with open_live(args.transport, bridge.domain_id, "tracktwin_follow") as transport, \
            PairWriter(args.out, args.format) as out, tqdm(unit="pair", desc="follow (live)") as bar:
        for topic, ros_type in followed_streams(bridge):
            transport.subscribe(topic, ros_type)
        live = LiveComparison(None if args.no_publish else transport, bridge.frames.depth_optical, args.dynamic)
        try:
            for pair in follower.follow(samples(transport)):
                out.write(pair)
                bar.update(1)
                summary = live.add(pair)
                if summary is not None:
                    tqdm.write(summary.line(time.monotonic() - live.start))
                if args.max_pairs and out.count >= args.max_pairs:
                    break
        except KeyboardInterrupt:
            pass  # the pairs so far are written; the writer closes
        total = live.total.summary()
        if total["frames"]:
            tqdm.write(f"gap over all {total['frames']} pairs: AbsRel {total['abs_rel']:.4f}, valid-ratio diff "
                       f"{total['valid_ratio_diff']:+.4f}; published {live.published} twin and error images")


def cmd_drive_policy(args: argparse.Namespace) -> int:
    import dataclasses
    import logging
    import os
    import subprocess
    import time

    from policy.checkpoint import load_policy
    from real.live import open_live
    from real.policy_node import PolicyNode, PolicyNodeConfig

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
    policy = load_policy(args.checkpoint)
    bridge = _bridge(args)
    sim = None
    if args.sim:
        if args.domain_id is None:
            bridge = dataclasses.replace(bridge, domain_id=150 + os.getpid() % 80)  # a private domain
        cmd = [sys.executable, "-m", "twin.cli", "sim-robot", args.sim, "--domain-id", str(bridge.domain_id),
               "--resolution", "424x240", "--depth-hz", "15"]
        if args.duration:
            cmd += ["--duration", str(args.duration + 5.0)]
        if args.cmd_vel_stamped:
            cmd.append("--cmd-vel-stamped")
        sim = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    args.log.parent.mkdir(parents=True, exist_ok=True)
    config = PolicyNodeConfig(depth_timeout_s=args.depth_timeout, bridge=bridge, planner_shield=shield_config(args))
    try:
        with open_live(args.transport, bridge.domain_id, "tracktwin_policy") as transport:
            node = PolicyNode(policy, transport, config, decision_log=args.log)
            if sim is not None:  # wait for the twin's first frames before the clock starts
                end = time.monotonic() + 120
                while node.latest is None and time.monotonic() < end and sim.poll() is None:
                    node.poll(0.2)
            decisions = node.run(args.duration)
            node.close()
    finally:
        if sim is not None:
            if not args.duration:
                sim.terminate()
            out, _ = sim.communicate(timeout=120)
            print(out.strip())
    moving = sum(d.reason == "policy" for d in decisions)
    print(f"drive-policy: {len(decisions)} decisions, {moving} by the policy, {len(decisions) - moving} stops; "
          f"log: {args.log}")
    if args.planner_shield:
        f = bridge.frames
        tf = f"{bridge.tf.name} and {bridge.tf_static.name}"
        mount = (f"from {tf}" if node.mount is not None else
                 f"the URDF's, head at rest (no {f.base} -> {f.depth_optical} chain on {tf})")
        print(f"planner shield: {sum(bool(d.vetoed) for d in decisions)} vetoed; camera mount {mount}; memory "
              f"moved by {bridge.odom.name} in {node.odom_moves} of {moving} decisions (the others: by the commands)")
        blind = node.shield.blind_warning()
        if blind:
            print(f"WARNING {blind}", file=sys.stderr)
    return 0
