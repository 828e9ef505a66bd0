"""Benchmark: the ROS 2 bridge on this machine, each figure beside a baseline measured in the same run.

- bag write and read (+ decode) frames/s for 640x480 16UC1 depth, MCAP and sqlite3; baseline: rosbags'
  raw writer/reader on the same bytes (our typed layer's overhead is the ratio);
- DDS between two processes: 640x480 depth throughput (reliable, paced at 300 and 600 frames/s: what
  arrives, and how fast) and latency at 30 Hz (best effort, as the camera publishes; p50 / p95 from the
  publisher's stamp to the subscriber's take); baseline: the same publisher using cyclonedds' own
  per-element serialiser for the image (what the typestore-bytes trick avoids);
- twin-follows-real pairs/s at 848x480 and 128x160; baseline: the twin's raw render at that size;
- cross-vendor (bench/cross_vendor.py): 848x480 16UC1 between tracktwin's DDS and a stock rclpy node both
  ways, unpaced and at 30 Hz, beside tracktwin-to-tracktwin.
Prints one JSON object. Usage: python bench/bridge.py [--frames 300] [--cross-vendor-seconds 60]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from real.bag import BagReader, BagWriter
from real.follow import Follower
from real.messages import DepthImage, serialize

DEPTH = "/camera/depth/image_rect_raw"


def frames_640(n: int) -> list[DepthImage]:
    rng = np.random.default_rng(0)
    base = rng.uniform(0.3, 8.0, (480, 640)).astype(np.float32)
    return [DepthImage.from_metres(base, 1_000_000_000 + i * 33_333_333, "cam") for i in range(n)]


def bench_bags(tmp: Path, n: int) -> dict:
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    from real.messages import TYPESTORE

    frames = frames_640(n)
    out = {}
    for storage, plugin in (("mcap", StoragePlugin.MCAP), ("sqlite3", StoragePlugin.SQLITE3)):
        path = tmp / f"bag_{storage}"
        t = time.perf_counter()
        with BagWriter(path, storage) as bag:
            for f in frames:
                bag.write(DEPTH, f)
        write = n / (time.perf_counter() - t)
        t = time.perf_counter()
        with BagReader(path) as bag:
            count = sum(1 for _ in bag.messages())
        read = count / (time.perf_counter() - t)
        raw_path, data = tmp / f"raw_{storage}", [serialize(f) for f in frames]
        t = time.perf_counter()
        w = Writer(raw_path, version=9, storage_plugin=plugin)
        w.open()
        conn = w.add_connection(DEPTH, DepthImage.ROS_TYPE, typestore=TYPESTORE)
        for i, d in enumerate(data):
            w.write(conn, 1_000_000_000 + i, d)
        w.close()
        raw_write = n / (time.perf_counter() - t)
        t = time.perf_counter()
        with Reader(raw_path) as r:
            raw_count = sum(1 for _ in r.messages())
        raw_read = raw_count / (time.perf_counter() - t)
        out[storage] = {"write_fps": round(write, 1), "read_decode_fps": round(read, 1),
                        "raw_write_fps": round(raw_write, 1), "raw_read_fps": round(raw_read, 1),
                        "write_vs_raw": round(write / raw_write, 2), "read_vs_raw": round(read / raw_read, 2)}
    return out


SUBSCRIBER = textwrap.dedent("""
    import json, sys, time
    from real.config import SENSOR_DATA, QosProfile, Topic
    from real.dds import DdsTransport
    from real.messages import DepthImage
    domain, expect, reliable = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3] == "1"
    peer = DdsTransport(domain)
    qos = QosProfile("reliable", "volatile", expect) if reliable else SENSOR_DATA
    peer.subscribe(Topic("/camera/depth/image_rect_raw", qos), DepthImage.ROS_TYPE)
    print("ready", flush=True)
    got, latencies, first, last = 0, [], None, None
    end = time.time() + 120
    while got < expect and time.time() < end:
        for s in peer.receive(0.5):
            now = time.time_ns()
            first = first or now
            last = now
            latencies.append((now - s.time_ns) / 1e6)
            got += 1
        if got and time.time_ns() - last > 3e9:
            break
    print(json.dumps({"received": got, "seconds": (last - first) / 1e9 if got > 1 else 0.0,
                      "latencies_ms": latencies}), flush=True)
""")


def _publish(domain: int, n: int, rate_hz: float, reliable: bool, native_serialiser: bool) -> dict:
    from real.config import SENSOR_DATA, QosProfile, Topic
    from real.dds import DdsTransport

    sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, str(domain), str(n), "1" if reliable else "0"],
                           stdout=subprocess.PIPE, text=True)
    assert sub.stdout.readline().strip() == "ready"
    # Reliable with a history as long as the run: every frame is delivered, the rate is the wire's.
    topic = Topic(DEPTH, QosProfile("reliable", "volatile", n) if reliable else SENSOR_DATA)
    peer = DdsTransport(domain)
    peer.advertise(topic, DepthImage.ROS_TYPE)
    end = time.time() + 20
    while peer.matched(DEPTH) == 0 and time.time() < end:
        time.sleep(0.02)
    time.sleep(0.3)
    frame = frames_640(1)[0]
    if native_serialiser:
        writer, sample = _native_writer(peer, frame, topic)
    t0 = time.perf_counter()
    for i in range(n):
        if rate_hz:
            while time.perf_counter() < t0 + i / rate_hz:
                time.sleep(0.0005)
        stamp = time.time_ns()
        if native_serialiser:
            sample.header.stamp.sec, sample.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            writer.write(sample)
        else:
            frame.stamp_ns = stamp
            peer.publish_raw(DEPTH, serialize(frame), stamp)
    publish_s = time.perf_counter() - t0
    result = json.loads(sub.stdout.readline())
    sub.wait(timeout=60)
    lat = np.array(result["latencies_ms"]) if result["latencies_ms"] else np.array([np.nan])
    return {"sent": n, "received": result["received"], "publish_fps": round(n / publish_s, 1),
            "received_fps": round(result["received"] / result["seconds"], 1) if result["seconds"] else 0.0,
            "latency_p50_ms": round(float(np.percentile(lat, 50)), 2),
            "latency_p95_ms": round(float(np.percentile(lat, 95)), 2)}


def _native_writer(peer, frame: DepthImage, topic):
    """cyclonedds' own serialiser for sensor_msgs/Image: the mirror type, sample built field by field."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic as DdsTopic

    from real.dds import _mirror, dds_qos

    image, header, stamp_t = (_mirror(t) for t in ("sensor_msgs/msg/Image", "std_msgs/msg/Header",
                                                   "builtin_interfaces/msg/Time"))
    ros = frame.to_ros()
    dds_topic = DdsTopic(peer.participant, "rt" + DEPTH, image)
    writer = DataWriter(peer.participant, dds_topic, qos=dds_qos(topic.qos))
    sample = image(header=header(stamp=stamp_t(sec=0, nanosec=0), frame_id="cam"), height=ros.height,
                   width=ros.width, encoding=ros.encoding, is_bigendian=0, step=ros.step, data=ros.data.tolist())
    return writer, sample


def bench_dds(n: int) -> dict:
    base = 120 + os.getpid() % 50
    # An unpaced flood of 600 KB samples overruns the socket buffers and reliable repair then dominates;
    # a camera-like stream is paced, so throughput is measured at paced rates.
    at_300 = _publish(base, n, 300.0, reliable=True, native_serialiser=False)
    at_600 = _publish(base + 1, n, 600.0, reliable=True, native_serialiser=False)
    paced = _publish(base + 2, min(n, 150), 30.0, reliable=False, native_serialiser=False)
    # Publishing cost, unpaced and best effort, ours against cyclonedds' own serialiser.
    ours = _publish(base + 3, min(n, 60), 0.0, reliable=False, native_serialiser=False)
    native = _publish(base + 4, min(n, 60), 0.0, reliable=False, native_serialiser=True)
    return {"reliable_paced_300fps": at_300, "reliable_paced_600fps": at_600, "latency_30hz_best_effort": paced,
            "unpaced_publish": ours, "baseline_native_serialiser_unpaced": native,
            "publish_fps_vs_native": round(ours["publish_fps"] / max(native["publish_fps"], 1e-9), 1)}


def bench_follow(tmp: Path) -> dict:
    from real.bag import BagTransport
    from real.sim_robot import SimRobot, SimRobotConfig
    from scenes.catalog import resolve_scene
    from scenes.contract import D435_DEPTH
    from twin.pose_render import PoseRenderer

    scene = resolve_scene("real_a_two_boxes_wall")
    out = {}
    for w, h in ((848, 480), (160, 128)):
        path = tmp / f"real_{w}x{h}"
        with BagTransport(write=path) as bag:
            robot = SimRobot(scene, bag, SimRobotConfig(realtime=False, sensor="clean", width=w, height=h,
                                                        depth_hz=25, odom_hz=50))
            for _ in range(100):
                robot.obey(0.4, 0.2)
                robot.step()
            robot.close()
        follower = Follower(scene)
        with BagReader(path) as bag:
            records = list(bag.records())
        t = time.perf_counter()
        pairs = sum(1 for _ in follower.follow(records))
        rate = pairs / (time.perf_counter() - t)
        follower.close()
        renderer, k = PoseRenderer(scene), D435_DEPTH.scaled(w, h)
        pose = np.eye(4)
        pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
        pose[2, 3] = 0.25
        renderer.render(pose, k)
        t = time.perf_counter()
        for _ in range(20):
            renderer.render(pose, k)
        render_ms = (time.perf_counter() - t) / 20 * 1e3
        renderer.close()
        out[f"{w}x{h}"] = {"pairs_per_s": round(rate, 1), "raw_render_ms": round(render_ms, 2),
                           "pair_ms_vs_render": round(1e3 / rate / render_ms, 2)}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=300, help="640x480 frames for the bag and DDS runs")
    p.add_argument("--cross-vendor-seconds", type=float, default=60.0,
                   help="length of each 30 Hz cross-vendor run (default 60; 0 skips the cross-vendor part)")
    a = p.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_bridge_"))
    try:
        result = {"bench": "bridge", "cpus": os.cpu_count(), "bags_640x480": bench_bags(tmp, a.frames),
                  "dds_640x480": bench_dds(a.frames), "follow": bench_follow(tmp)}
        if a.cross_vendor_seconds:
            import cross_vendor  # a sibling script

            result["cross_vendor_848x480"] = cross_vendor.run(a.cross_vendor_seconds, a.frames)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
