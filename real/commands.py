"""`twin bag ...`: the ROS 2 bridge's command-line side."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_commands(sub: argparse._SubParsersAction) -> None:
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
