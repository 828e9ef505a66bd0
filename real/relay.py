"""Moving streams between transports: `twin record` (live to bag) and `twin replay` (bag to live).

Replay paces messages by their log times (scaled by `rate`) and can loop; record stores each message's
canonical CDR (live DDS pads samples to a multiple of 4 bytes, and the padding is not marked in the
header), so a bag replayed and recorded again holds the same bytes. Both show progress, and a recording
stopped by Ctrl-C, a duration or an error is closed properly.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from real.bag import BagReader, BagWriter, Storage
from real.config import BridgeConfig, Topic
from real.messages import CameraInfo, DepthImage, MessageError, Odometry, TFMessage, Twist, TwistStamped, deserialize
from real.messages import serialize as serialize_msg
from real.transport import Transport

log = logging.getLogger(__name__)


def bridge_streams(config: BridgeConfig) -> list[tuple[Topic, str]]:
    """(topic, ROS type) of every stream in the config."""
    cmd = TwistStamped.ROS_TYPE if config.cmd_vel_stamped else Twist.ROS_TYPE
    return [(config.depth, DepthImage.ROS_TYPE), (config.camera_info, CameraInfo.ROS_TYPE),
            (config.odom, Odometry.ROS_TYPE), (config.tf, TFMessage.ROS_TYPE), (config.cmd_vel, cmd)]


@dataclass
class RelayStats:
    """What a record or replay moved."""

    messages: int = 0
    """Messages moved."""
    undecodable: int = 0
    """Messages stored as received because they did not decode (record) or skipped (none for replay)."""
    loops: int = 0
    """Completed passes over the bag (replay)."""
    seconds: float = 0.0
    """Wall-clock duration."""


def canonical(data: bytes, ros_type: str, topic: str) -> bytes:
    """The typestore's encoding of the message in `data` (drops transport padding)."""
    return serialize_msg(deserialize(data, ros_type, topic))


def record(transport: Transport, out: Path, streams: list[tuple[Topic, str]], duration_s: float = 0.0,
           max_messages: int = 0, storage: Storage = "mcap", progress: bool = True,
           config: BridgeConfig | None = None) -> RelayStats:
    """Subscribes to `streams` and writes what arrives into a new bag until the duration or message
    count is reached (0 = no limit) or Ctrl-C."""
    stats, start = RelayStats(), time.perf_counter()
    for topic, ros_type in streams:
        transport.subscribe(topic, ros_type)
    bar = tqdm(unit="msg", desc=f"record {out.name}", disable=not progress)
    with BagWriter(out, storage, config) as bag:
        for topic, ros_type in streams:
            bag.add_topic(topic, ros_type)
        try:
            while (not duration_s or time.perf_counter() - start < duration_s) and \
                    (not max_messages or stats.messages < max_messages):
                samples = transport.receive(0.1)
                if samples is None:
                    break
                for s in samples:
                    try:
                        data = canonical(s.data, s.ros_type, s.topic)
                    except MessageError as e:
                        log.warning("%s: stored as received", e)
                        data, stats.undecodable = s.data, stats.undecodable + 1
                    bag.write_raw(s.topic, s.ros_type, data, s.time_ns)
                    stats.messages += 1
                bar.update(len(samples))
        except KeyboardInterrupt:
            log.info("recording stopped; closing %s", out)
        finally:
            bar.close()
    stats.seconds = time.perf_counter() - start
    return stats


def replay(bag_path: Path, transport: Transport, config: BridgeConfig | None = None, rate: float = 1.0,
           loop: bool = False, progress: bool = True, topics: list[str] | None = None) -> RelayStats:
    """Publishes a bag's messages live with their original spacing (divided by `rate`), stamped now."""
    if rate <= 0:
        raise ValueError(f"replay rate must be > 0, got {rate}")
    qos = {t.name: t for t in (config or BridgeConfig()).topics().values()}
    stats, start = RelayStats(), time.perf_counter()
    with BagReader(bag_path) as bag:
        declared = bag.topics()
        chosen = [t for t in declared if topics is None or t in topics]
        for name in chosen:
            transport.advertise(qos.get(name, Topic(name)), declared[name].ros_type)
        per_pass = sum(declared[t].count for t in chosen)
        bar = tqdm(total=per_pass * (1 if not loop else 0) or None, unit="msg", desc=f"replay {bag_path.name}",
                   disable=not progress)
        try:
            while True:
                first_log, pass_start = None, time.perf_counter()
                for s in bag.records(chosen):
                    first_log = s.time_ns if first_log is None else first_log
                    due = pass_start + (s.time_ns - first_log) / 1e9 / rate
                    wait = due - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
                    transport.publish_raw(s.topic, s.data, time.time_ns())
                    stats.messages += 1
                    bar.update(1)
                stats.loops += 1
                if not loop or first_log is None:
                    break
        except KeyboardInterrupt:
            log.info("replay stopped")
        finally:
            bar.close()
    stats.seconds = time.perf_counter() - start
    return stats
