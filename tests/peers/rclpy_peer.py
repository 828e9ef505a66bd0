"""A stock ROS 2 Jazzy node for the live interop tests: plain rclpy, its own message classes, its own QoS.

It imports nothing of tracktwin, so what it receives proves that tracktwin speaks to ROS 2 as ROS 2 nodes
do. Each mode runs for a while and writes what it saw as JSON.

  listen  subscribe like a navigation stack (depth, camera_info, odom, and the twin's comparison topics),
          optionally publishing /cmd_vel once depth arrives
  camera  play a real robot: publish depth frames from an .npz with camera_info and odom; count /cmd_vel
  garbage publish malformed CDR bytes on a topic, then valid messages
  echo    take every kind the bridge uses on /echo_in/<kind> into rclpy's own message classes and publish
          it again on /echo_out/<kind>
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import rclpy
import rclpy.executors
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image

INFO, ODOM, CMD = "/camera/depth/camera_info", "/odom", "/cmd_vel"
DEPTH = "/camera/depth/image_rect_raw"


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def set_stamp(header, ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(int(ns), 1_000_000_000)


def spin_for(node, executor, seconds: float, tick=None, done=None) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end and not (done is not None and done()):
        executor.spin_once(timeout_sec=0.01)
        if tick is not None:
            tick()


def image_array(msg: Image) -> np.ndarray:
    dtype = np.uint16 if msg.encoding == "16UC1" else np.float32
    return np.frombuffer(bytes(msg.data), dtype).reshape(msg.height, msg.width)


def listen(a, node, executor) -> dict:
    sensor = qos_profile_sensor_data if a.qos == "sensor" else QoSProfile(depth=10)
    out = {"depth": [], "camera_info": [], "odom": [], "twin_depth": [], "twin_error": [], "commands_sent": 0}

    first_depth, last_depth = [0.0], [0.0]

    def on_depth(m: Image):
        first_depth[0] = first_depth[0] or time.monotonic()
        last_depth[0] = time.monotonic()
        out["depth"].append({"stamp_ns": stamp_ns(m.header), "t": time.time_ns(), "width": m.width,
                             "height": m.height, "encoding": m.encoding, "frame_id": m.header.frame_id})

    node.create_subscription(Image, DEPTH, on_depth, sensor)
    node.create_subscription(CameraInfo, INFO, lambda m: out["camera_info"].append(
        {"stamp_ns": stamp_ns(m.header), "k": list(m.k), "width": m.width, "height": m.height}), sensor)
    node.create_subscription(Odometry, ODOM, lambda m: out["odom"].append(
        {"stamp_ns": stamp_ns(m.header), "x": m.pose.pose.position.x, "y": m.pose.pose.position.y,
         "frame_id": m.header.frame_id, "child_frame_id": m.child_frame_id}), sensor)

    def on_twin(key: str):
        def cb(m: Image):
            values = image_array(m)
            finite = values[np.isfinite(values)]
            out[key].append({"stamp_ns": stamp_ns(m.header), "encoding": m.encoding, "width": m.width,
                             "finite": int(finite.size),
                             "mean_abs": float(np.abs(finite).mean()) if finite.size else None})
        return cb

    node.create_subscription(Image, "/twin/depth", on_twin("twin_depth"), qos_profile_sensor_data)
    node.create_subscription(Image, "/twin/depth_error", on_twin("twin_error"), qos_profile_sensor_data)
    pub = node.create_publisher(Twist, CMD, 10)
    started = [None]

    def tick():
        if a.cmd_v is None or not out["depth"]:
            return
        now = time.monotonic()
        started[0] = started[0] or now
        if now - started[0] > a.cmd_seconds or now - getattr(tick, "last", 0.0) < 0.1:
            return
        tick.last = now
        cmd = Twist()
        cmd.linear.x = a.cmd_v
        pub.publish(cmd)
        out["commands_sent"] += 1

    def listened_enough() -> bool:
        if not out["depth"]:
            return False
        now = time.monotonic()
        return ((a.until_quiet is not None and now - last_depth[0] > a.until_quiet)
                or (a.depth_seconds is not None and now - first_depth[0] > a.depth_seconds))

    spin_for(node, executor, a.seconds, tick, listened_enough)
    return out


def camera(a, node, executor) -> dict:
    z = np.load(a.frames)
    frames = z["depth_mm"] if "depth_mm" in z else z["depth_m"]
    encoding = "16UC1" if frames.dtype == np.uint16 else "32FC1"
    k = z["k"]
    qos = qos_profile_sensor_data
    pubs = {DEPTH: node.create_publisher(Image, a.depth_topic, qos), INFO: node.create_publisher(CameraInfo, INFO, qos),
            ODOM: node.create_publisher(Odometry, ODOM, qos)}
    out = {"sent": [], "commands": [], "twin_depth": [], "twin_error": []}
    node.create_subscription(Twist, CMD, lambda m: out["commands"].append(
        {"t": time.time_ns(), "v": m.linear.x, "w": m.angular.z}), 10)

    def on_twin(key: str):
        def cb(m: Image):
            values = image_array(m)
            finite = values[np.isfinite(values)]
            out[key].append({"stamp_ns": stamp_ns(m.header), "finite": int(finite.size),
                             "mean_abs": float(np.abs(finite).mean()) if finite.size else None})
        return cb

    node.create_subscription(Image, "/twin/depth", on_twin("twin_depth"), qos)
    node.create_subscription(Image, "/twin/depth_error", on_twin("twin_error"), qos)
    end = time.monotonic() + (0.0 if a.no_wait else a.wait_match)
    while pubs[DEPTH].get_subscription_count() == 0 and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    time.sleep(a.settle)
    period, t0 = 1.0 / a.hz, time.monotonic()
    stop_at = t0 + a.seconds
    i = 0
    while time.monotonic() < stop_at:
        due = t0 + i * period
        while time.monotonic() < due:
            executor.spin_once(timeout_sec=max(0.0, min(0.005, due - time.monotonic())))
        now_ns = time.time_ns()
        index = (i // a.repeat) % len(frames)
        depth = frames[index]
        img = Image(height=depth.shape[0], width=depth.shape[1], encoding=encoding, is_bigendian=0,
                    step=depth.shape[1] * depth.itemsize)
        set_stamp(img.header, now_ns)
        img.header.frame_id = "camera_depth_optical_frame"
        img.data = np.ascontiguousarray(depth).tobytes()
        info = CameraInfo(height=depth.shape[0], width=depth.shape[1], distortion_model="plumb_bob")
        info.header = img.header
        info.k = [float(v) for v in np.asarray(k, float).reshape(9)]
        info.p = [float(k[0][0]), 0.0, float(k[0][2]), 0.0, 0.0, float(k[1][1]), float(k[1][2]), 0.0, 0.0, 0.0, 1.0,
                  0.0]
        odom = Odometry()
        odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
        odom.pose.pose.orientation.w = 1.0
        for dt in (-20_000_000, 0, 20_000_000):  # odometry around the frame's stamp, as a base at 50 Hz gives
            set_stamp(odom.header, now_ns + dt)
            pubs[ODOM].publish(odom)
        pubs[INFO].publish(info)
        pubs[DEPTH].publish(img)
        out["sent"].append({"stamp_ns": now_ns, "index": int(index)})
        i += 1
    spin_for(node, executor, a.linger)
    return out


def garbage(a, node, executor) -> dict:
    pub = node.create_publisher(Twist, a.topic, 10)
    end = time.monotonic() + a.wait_match
    while pub.get_subscription_count() < a.subscribers and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    time.sleep(a.settle)
    for _ in range(a.count):
        pub.publish(b"\x00\x01\x00\x00\xff")  # a CDR header and one byte: no Twist fits in it
        time.sleep(0.05)
    good = Twist()
    good.linear.x = 0.25
    for _ in range(a.count):
        pub.publish(good)
        time.sleep(0.05)
    spin_for(node, executor, a.linger)
    return {"malformed_sent": a.count, "valid_sent": a.count}


ECHO_KINDS = {"image": Image, "camera_info": CameraInfo, "odometry": Odometry, "twist": Twist,
              "twist_stamped": TwistStamped}


def echo(a, node, executor) -> dict:
    qos = QoSProfile(depth=50)
    counts = dict.fromkeys(ECHO_KINDS, 0)
    for kind, cls in ECHO_KINDS.items():
        pub = node.create_publisher(cls, f"/echo_out/{kind}", qos)

        def on_message(m, kind=kind, pub=pub):
            assert isinstance(m, ECHO_KINDS[kind])  # decoded into rclpy's own class, then encoded again
            counts[kind] += 1
            pub.publish(m)

        node.create_subscription(cls, f"/echo_in/{kind}", on_message, qos)
    spin_for(node, executor, a.seconds)
    return counts


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mode", choices=("listen", "camera", "garbage", "echo"))
    p.add_argument("--domain", type=int, required=True)
    p.add_argument("--out", required=True, help="JSON file to write what was seen")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--until-quiet", type=float, default=None,
                   help="listen: stop this many seconds after the last depth frame (--seconds stays the limit)")
    p.add_argument("--depth-seconds", type=float, default=None,
                   help="listen: stop this many seconds after the first depth frame (--seconds stays the limit)")
    p.add_argument("--qos", choices=("sensor", "default"), default="sensor", help="listen: the sensor streams' QoS")
    p.add_argument("--cmd-v", type=float, default=None, help="listen: publish /cmd_vel with this v once depth comes")
    p.add_argument("--cmd-seconds", type=float, default=3.0)
    p.add_argument("--frames", help="camera: .npz with depth_mm (uint16) or depth_m (float32) and k (3x3)")
    p.add_argument("--hz", type=float, default=15.0)
    p.add_argument("--depth-topic", default=DEPTH, help="camera: where depth goes")
    p.add_argument("--repeat", type=int, default=1, help="camera: send each frame this many times in a row")
    p.add_argument("--no-wait", action="store_true", help="camera: publish without waiting for a subscriber")
    p.add_argument("--topic", default=CMD)
    p.add_argument("--count", type=int, default=10)
    p.add_argument("--subscribers", type=int, default=1, help="garbage: wait for this many subscribers")
    p.add_argument("--wait-match", type=float, default=20.0)
    p.add_argument("--settle", type=float, default=0.5)
    p.add_argument("--linger", type=float, default=1.0)
    a = p.parse_args()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=a.domain)
    node = rclpy.create_node(f"stock_peer_{a.mode}", context=context)
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    print("ready", flush=True)
    result = {"listen": listen, "camera": camera, "garbage": garbage, "echo": echo}[a.mode](a, node, executor)
    with open(a.out, "w") as f:
        json.dump(result, f)
    node.destroy_node()
    rclpy.shutdown(context=context)


if __name__ == "__main__":
    main()
