"""Moving streams between transports: `twin record` (live to bag) and `twin replay` (bag to live).

Replay paces messages by their log times (scaled by `rate`) and can loop; record stores each message's
canonical CDR (live DDS pads samples to a multiple of 4 bytes, and the padding is not marked in the
header), so a bag replayed and recorded again holds the same bytes. Both show progress, and a recording
stopped by Ctrl-C, a duration or an error is closed properly.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from tqdm import tqdm

from real.bag import BagReader, BagWriter, Storage
from real.config import BridgeConfig, Topic
from real.messages import CameraInfo, Decoder, DepthImage, Odometry, TFMessage, Twist, TwistStamped, deserialize
from real.messages import serialize as serialize_msg
from real.transport import Transport

log = logging.getLogger(__name__)


def bridge_streams(config: BridgeConfig) -> list[tuple[Topic, str]]:
    """(topic, ROS type) of every stream in the config."""
    cmd = TwistStamped.ROS_TYPE if config.cmd_vel_stamped else Twist.ROS_TYPE
    return [(config.depth, DepthImage.ROS_TYPE), (config.camera_info, CameraInfo.ROS_TYPE),
            (config.odom, Odometry.ROS_TYPE), (config.tf, TFMessage.ROS_TYPE), (config.tf_static, TFMessage.ROS_TYPE),
            (config.cmd_vel, cmd)]


@dataclass
class RelayStats:
    """What a record or replay moved."""

    messages: int = 0
    """Messages moved."""
    per_topic: dict[str, int] = field(default_factory=dict)
    """Messages moved, by topic."""
    malformed: dict[str, int] = field(default_factory=dict)
    """Messages that did not decode, by topic: stored as received (record)."""
    rejected: dict[str, int] = field(default_factory=dict)
    """Malformed messages the middleware dropped before they reached us, by topic (record over DDS)."""
    loops: int = 0
    """Completed passes over the bag (replay)."""
    seconds: float = 0.0
    """Wall-clock duration."""
    ended: str = ""
    """Why it stopped."""

    def contents(self) -> str:
        """'N messages: /a 10, /b 3' (and the malformed ones)."""
        text = f"{self.messages} messages" + (": " + ", ".join(f"{t} {n}" for t, n in sorted(self.per_topic.items()))
                                              if self.per_topic else "")
        for counts, fate in ((self.malformed, "kept as received"), (self.rejected, "dropped by DDS")):
            if counts:
                text += f"; malformed ({fate}): " + ", ".join(f"{t} {n}" for t, n in sorted(counts.items()))
        return text


def canonical(data: bytes, ros_type: str, topic: str) -> bytes:
    """The typestore's encoding of the message in `data` (drops transport padding)."""
    return serialize_msg(deserialize(data, ros_type, topic))


RECORD_DEPTH = 100
"""History of record's subscriptions (matching ignores depth; a short one drops data while a write stalls)."""
PUBLISHERS_CHECK_S = 0.5
"""How often record looks whether the publishers it records are still there."""


def record(transport: Transport, out: Path, streams: list[tuple[Topic, str]], duration_s: float = 0.0,
           max_messages: int = 0, storage: Storage = "mcap", progress: bool = True,
           config: BridgeConfig | None = None, idle_timeout_s: float = 5.0) -> RelayStats:
    """Subscribes to `streams` and writes what arrives into a new bag until the duration or message count is
    reached (0 = no limit), Ctrl-C, every publisher that fed it has left, or nothing arrived for
    `idle_timeout_s` after the first message (a publisher that died without saying goodbye; 0 = never).
    The bag is closed properly in every case and `stats.ended` says why it stopped."""
    stats, start = RelayStats(), time.perf_counter()
    decoder = Decoder(stats.malformed)
    names = [topic.name for topic, _ in streams]
    seen_publishers: set[str] = set()
    last_message, next_check = None, start + PUBLISHERS_CHECK_S
    bar = tqdm(unit="msg", desc=f"record {out.name}", disable=not progress)
    with BagWriter(out, storage, config) as bag:
        for topic, ros_type in streams:
            bag.add_topic(topic, ros_type)
        for topic, ros_type in streams:  # once the bag is ready; a deep history so a slow write loses nothing
            transport.subscribe(Topic(topic.name, replace(topic.qos, depth=max(topic.qos.depth, RECORD_DEPTH))),
                                ros_type)

        def store(samples: list) -> None:
            for s in samples:
                msg = decoder.decode(s)  # canonical bytes; a malformed message is kept as received
                bag.write_raw(s.topic, s.ros_type, serialize_msg(msg) if msg is not None else s.data, s.time_ns)
                stats.messages += 1
                stats.per_topic[s.topic] = stats.per_topic.get(s.topic, 0) + 1
            bar.update(len(samples))

        try:
            while True:
                now = time.perf_counter()
                if duration_s and now - start >= duration_s:
                    stats.ended = f"{duration_s:g} s recorded"
                    break
                if max_messages and stats.messages >= max_messages:
                    stats.ended = f"{max_messages} messages recorded"
                    break
                samples = transport.receive(0.1)
                if samples is None:
                    stats.ended = "the stream ended"
                    break
                store(samples[:max_messages - stats.messages] if max_messages else samples)  # a batch can overshoot
                now = time.perf_counter()
                if samples:
                    last_message = now
                if idle_timeout_s and last_message is not None and now - last_message > idle_timeout_s:
                    stats.ended = f"nothing arrived for {idle_timeout_s:g} s (did the publisher die?)"
                    break
                if now >= next_check:
                    next_check = now + PUBLISHERS_CHECK_S
                    counts = {n: transport.matched(n) for n in names}
                    left = [n for n in seen_publishers if counts[n] == 0]
                    seen_publishers |= {n for n, c in counts.items() if c}
                    if left and not any(counts.values()):
                        store(transport.receive(0.2) or [])  # what was still on the way
                        stats.ended = "every publisher left (" + ", ".join(sorted(left)) + ")"
                        break
                    for n in left:
                        log.warning("%s: its publisher left; still recording the other topics", n)
                        seen_publishers.discard(n)
        except KeyboardInterrupt:
            stats.ended = "interrupted"
            log.info("recording stopped; closing %s", out)
        finally:
            bar.close()
    stats.rejected = transport.rejected()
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
