"""Benchmark: 848x480 16UC1 depth between tracktwin's DDS transport and a stock rclpy node (Fast DDS), each
direction beside tracktwin-to-tracktwin measured in the same run (the baseline).

Per pairing (publisher -> subscriber, each in its own process), reliable QoS:
- unpaced: N frames written as fast as the publisher can (history deep enough to keep them all): frames
  received per second and how many arrived;
- paced at 30 Hz for --seconds (default 60, keep-last 10 as a camera driver would): frames received, drops,
  and latency p50 / p95 from the header stamp (set just before publishing) to the subscriber's take.
Targets (issue 12): 30 Hz sustained with 0 drops when reliable, p95 < 10 ms. A dropped frame at the very start
of an rclpy -> tracktwin stream is cyclonedds' volatile-reader rule: the first (fragmented) sample is still in
flight when Fast DDS's piggybacked heartbeat syncs the new reader, so it counts as history and is skipped;
`dropped_after_first_received` counts the gaps after that.
The rclpy side is plain rclpy code in this file (its own node, message classes and QoS), run as a role.
Prints one JSON object. Usage: python bench/cross_vendor.py [--seconds 60] [--frames 300]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

TOPIC = "/camera/depth/image_rect_raw"
H, W = 480, 848


# --- the four roles, each run in its own process -----------------------------------------------------
def _report(received: list[tuple[int, int]]) -> None:
    """(stamp_ns, take_ns) per frame, as JSON on stdout."""
    print(json.dumps(received), flush=True)


def _run_sub_dds(domain: int, expect: int, depth: int, idle_s: float) -> None:
    from real.config import QosProfile, Topic
    from real.dds import DdsTransport
    from real.messages import DepthImage, deserialize

    t = DdsTransport(domain, "bench_sub")
    t.subscribe(Topic(TOPIC, QosProfile("reliable", "volatile", depth)), DepthImage.ROS_TYPE)
    print("ready", flush=True)
    got: list[tuple[int, int]] = []
    last = time.monotonic() + 60
    while len(got) < expect and time.monotonic() - last < idle_s:
        for s in t.receive(0.2):
            now = time.time_ns()
            got.append((deserialize(s.data, s.ros_type).stamp_ns, now))
            last = time.monotonic()
    _report(got)


def _rclpy_node(domain: int, name: str):
    import rclpy
    import rclpy.executors

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node(name, context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    return node, ex


def _run_sub_rclpy(domain: int, expect: int, depth: int, idle_s: float) -> None:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    node, ex = _rclpy_node(domain, "bench_sub")
    got: list[tuple[int, int]] = []

    def on_image(m: Image) -> None:
        got.append((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, time.time_ns()))

    node.create_subscription(Image, TOPIC, on_image, QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
    print("ready", flush=True)
    last = time.monotonic() + 60
    while len(got) < expect and time.monotonic() - last < idle_s:
        before = len(got)
        ex.spin_once(timeout_sec=0.2)
        if len(got) > before:
            last = time.monotonic()
    _report(got)


def _pace(n: int, hz: float, send) -> float:
    t0 = time.perf_counter()
    for i in range(n):
        if hz:
            while (wait := t0 + i / hz - time.perf_counter()) > 0:
                time.sleep(min(wait, 0.002))
        send(i)
    return time.perf_counter() - t0


def _run_pub_dds(domain: int, n: int, hz: float, depth: int) -> None:
    from real.config import QosProfile, Topic
    from real.dds import DdsTransport
    from real.messages import DepthImage, serialize

    t = DdsTransport(domain, "bench_pub")
    topic = Topic(TOPIC, QosProfile("reliable", "volatile", depth))
    t.advertise(topic, DepthImage.ROS_TYPE)
    end = time.time() + 30
    while t.matched(TOPIC) == 0 and time.time() < end:
        time.sleep(0.02)
    time.sleep(1.0)  # both sides matched
    img = DepthImage(0, "camera_depth_optical_frame", np.full((H, W), 1500, np.uint16))

    def send(_: int) -> None:
        img.stamp_ns = time.time_ns()
        t.publish_raw(TOPIC, serialize(img), img.stamp_ns)

    seconds = _pace(n, hz, send)
    print(json.dumps({"publish_s": seconds}), flush=True)
    time.sleep(3.0)  # reliable repairs finish before the writer goes


def _run_pub_rclpy(domain: int, n: int, hz: float, depth: int) -> None:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image

    node, ex = _rclpy_node(domain, "bench_pub")
    pub = node.create_publisher(Image, TOPIC, QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
    end = time.time() + 30
    while pub.get_subscription_count() == 0 and time.time() < end:
        ex.spin_once(timeout_sec=0.02)
    time.sleep(1.0)
    msg = Image(height=H, width=W, encoding="16UC1", is_bigendian=0, step=2 * W)
    msg.header.frame_id = "camera_depth_optical_frame"
    msg.data = np.full((H, W), 1500, np.uint16).tobytes()

    def send(_: int) -> None:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
        pub.publish(msg)

    seconds = _pace(n, hz, send)
    print(json.dumps({"publish_s": seconds}), flush=True)
    end = time.time() + 3.0
    while time.time() < end:
        ex.spin_once(timeout_sec=0.05)


ROLES = {"sub-dds": _run_sub_dds, "sub-rclpy": _run_sub_rclpy, "pub-dds": _run_pub_dds, "pub-rclpy": _run_pub_rclpy}


# --- the driver ----------------------------------------------------------------------------------
def _spawn(role: str, *args) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")])}
    return subprocess.Popen([sys.executable, __file__, "--role", role, *map(str, args)], stdout=subprocess.PIPE,
                            text=True, env=env)


def pairing(pub: str, sub: str, domain: int, n: int, hz: float, depth: int) -> dict:
    """One publisher -> subscriber run: what arrived, how fast, how late."""
    receiver = _spawn(f"sub-{sub}", domain, n, depth, 5.0)
    assert receiver.stdout.readline().strip() == "ready"
    sender = _spawn(f"pub-{pub}", domain, n, hz, depth)
    publish_s = json.loads(sender.stdout.readline())["publish_s"]
    got = json.loads(receiver.stdout.readline())
    sender.wait(timeout=60)
    receiver.wait(timeout=60)
    stamps = sorted({s for s, _ in got})
    takes = np.array([t for _, t in got], float)
    lat = np.array([(t - s) / 1e6 for s, t in got]) if got else np.array([np.nan])
    span = (takes.max() - takes.min()) / 1e9 if len(got) > 1 else 0.0
    return {"sent": n, "received": len(got), "dropped": n - len(stamps),
            "dropped_after_first_received": int(sum(np.round(np.diff(stamps) * hz / 1e9) - 1)) if hz and stamps else 0,
            "publish_fps": round(n / publish_s, 1), "received_fps": round((len(got) - 1) / span, 1) if span else 0.0,
            "latency_p50_ms": round(float(np.percentile(lat, 50)), 2),
            "latency_p95_ms": round(float(np.percentile(lat, 95)), 2)}


def run(seconds: float, frames: int) -> dict:
    base = 60 + os.getpid() % 40
    pairs = (("dds", "dds"), ("dds", "rclpy"), ("rclpy", "dds"))  # tracktwin->tracktwin is the baseline
    out: dict = {"image": f"{W}x{H} 16UC1", "qos": "reliable"}
    rmem = Path("/proc/sys/net/core/rmem_default")
    out["net.core.rmem_default"] = int(rmem.read_text()) if rmem.exists() else None
    for i, (pub, sub) in enumerate(pairs):
        out[f"unpaced_{pub}_to_{sub}"] = pairing(pub, sub, base + 2 * i, frames, 0.0, frames)
        print(f"unpaced {pub} -> {sub}: {out[f'unpaced_{pub}_to_{sub}']}", file=sys.stderr, flush=True)
    for i, (pub, sub) in enumerate(pairs):
        out[f"paced_30hz_{pub}_to_{sub}"] = pairing(pub, sub, base + 2 * i + 1, round(30 * seconds), 30.0, 10)
        print(f"30 Hz {pub} -> {sub}: {out[f'paced_30hz_{pub}_to_{sub}']}", file=sys.stderr, flush=True)
    ref = out["paced_30hz_dds_to_dds"]
    for pub, sub in pairs[1:]:
        run_ = out[f"paced_30hz_{pub}_to_{sub}"]
        run_["p95_vs_tracktwin_to_tracktwin"] = round(run_["latency_p95_ms"] / max(ref["latency_p95_ms"], 1e-9), 2)
        un, un_ref = out[f"unpaced_{pub}_to_{sub}"], out["unpaced_dds_to_dds"]
        un["fps_vs_tracktwin_to_tracktwin"] = round(un["received_fps"] / max(un_ref["received_fps"], 1e-9), 2)
    out["targets_met"] = {k: bool(v["dropped"] == 0 and v["latency_p95_ms"] < 10.0 and v["received_fps"] >= 29.0)
                          for k, v in out.items() if k.startswith("paced_30hz")}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=60.0, help="length of each 30 Hz run (default 60)")
    p.add_argument("--frames", type=int, default=300, help="frames of each unpaced run (default 300)")
    p.add_argument("--role", help=argparse.SUPPRESS)
    a, rest = p.parse_known_args()
    if a.role:
        ROLES[a.role](*[float(x) if "." in x else int(x) for x in rest])
        return
    print(json.dumps({"bench": "cross_vendor", "cpus": os.cpu_count(), **run(a.seconds, a.frames)}, indent=2))


if __name__ == "__main__":
    main()
