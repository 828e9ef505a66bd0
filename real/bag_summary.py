"""`twin bag info`: what a bag holds (topics, rates, encodings, gaps) and what is wrong with it.

Every message is decoded, so the problems a consumer would hit later show up here first, each named by
topic and stamp: undecodable messages, unknown encodings, NaN / inf depth, sizes that disagree with
camera_info, stamps that go backwards, gaps, and depth without camera_info.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from real.bag import BagReader
from real.messages import CameraInfo, DepthImage, MessageError, deserialize, format_stamp

GAP_FACTOR = 3.0
"""An interval longer than this many times the topic's median interval is a gap (a dropped stretch)."""
MAX_WARNINGS_PER_KIND = 5
"""Warnings of one kind on one topic beyond this are counted, not listed."""


@dataclass
class TopicStats:
    """One topic's figures."""

    topic: str
    """Topic name."""
    ros_type: str
    """Message type."""
    count: int = 0
    """Messages."""
    log_ns: list[int] = field(default_factory=list)
    """Log times."""
    encodings: set[str] = field(default_factory=set)
    """Depth encodings seen."""
    sizes: set[tuple[int, int]] = field(default_factory=set)
    """Image (width, height) seen."""

    def rate_hz(self) -> float:
        span = (self.log_ns[-1] - self.log_ns[0]) / 1e9 if len(self.log_ns) > 1 else 0.0
        return (len(self.log_ns) - 1) / span if span > 0 else 0.0

    def gaps(self) -> list[tuple[int, float]]:
        """(log time before the gap, gap length s) for intervals over GAP_FACTOR x the median."""
        if len(self.log_ns) < 3:
            return []
        dt = np.diff(np.asarray(self.log_ns, np.int64)) / 1e9
        median = float(np.median(dt))
        idx = np.flatnonzero(dt > GAP_FACTOR * median) if median > 0 else []
        return [(self.log_ns[i], float(dt[i])) for i in idx]


@dataclass
class BagSummary:
    """A bag's contents and its problems."""

    path: Path
    """The bag."""
    storage: str
    """mcap or sqlite3."""
    start_ns: int
    """First log time."""
    end_ns: int
    """Last log time."""
    topics: dict[str, TopicStats]
    """Per topic."""
    warnings: list[str]
    """Problems, each naming topic and stamp."""


class _Warnings:
    def __init__(self) -> None:
        self.lines: list[str] = []
        self._counts: dict[tuple[str, str], int] = {}

    def add(self, topic: str, kind: str, line: str) -> None:
        n = self._counts.get((topic, kind), 0) + 1
        self._counts[(topic, kind)] = n
        if n <= MAX_WARNINGS_PER_KIND:
            self.lines.append(line)

    def finish(self) -> list[str]:
        extra = [f"{topic}: {n - MAX_WARNINGS_PER_KIND} more '{kind}' warnings" for (topic, kind), n in
                 self._counts.items() if n > MAX_WARNINGS_PER_KIND]
        return self.lines + extra


def summarize(path: Path | str, progress: bool = True) -> BagSummary:
    """Reads and decodes the whole bag (BagError if it cannot be read at all)."""
    warn = _Warnings()
    with BagReader(path) as bag:
        declared = bag.topics()
        stats = {t: TopicStats(t, s.ros_type) for t, s in declared.items()}
        last_stamp: dict[str, int] = {}
        info_size: dict[str, tuple[int, int]] = {}
        total = sum(s.count for s in declared.values())
        for rec in tqdm(bag.records(), total=total, desc="bag info", unit="msg", disable=not progress):
            st = stats[rec.topic]
            st.count += 1
            st.log_ns.append(rec.time_ns)
            try:
                msg = deserialize(rec.data, rec.ros_type, rec.topic)
            except MessageError as e:
                warn.add(rec.topic, "undecodable", f"{e} (logged at {format_stamp(rec.time_ns)})")
                continue
            stamp = getattr(msg, "stamp_ns", None)
            if stamp is not None:
                if rec.topic in last_stamp and stamp < last_stamp[rec.topic]:
                    warn.add(rec.topic, "stamps go backwards", f"{rec.topic} at {format_stamp(stamp)}: header stamp "
                             f"is before the previous one ({format_stamp(last_stamp[rec.topic])})")
                last_stamp[rec.topic] = max(stamp, last_stamp.get(rec.topic, stamp))
            if isinstance(msg, CameraInfo):
                info_size[msg.frame_id] = (msg.width, msg.height)
            if isinstance(msg, DepthImage):
                st.encodings.add(msg.encoding)
                h, w = msg.data.shape
                st.sizes.add((w, h))
                bad = msg.nonfinite_count()
                if bad:
                    warn.add(rec.topic, "non-finite depth", f"{rec.topic} at {format_stamp(stamp)}: {bad} NaN/inf "
                             f"pixels (read as invalid)")
                expected = info_size.get(msg.frame_id)
                if expected is not None and expected != (w, h):
                    warn.add(rec.topic, "size mismatch", f"{rec.topic} at {format_stamp(stamp)}: {w}x{h} image but "
                             f"camera_info for {msg.frame_id} says {expected[0]}x{expected[1]}")
        storage = "mcap" if list(bag.folder.glob("*.mcap")) else "sqlite3"
    logged = [st.log_ns for st in stats.values() if st.log_ns]
    start, end = (min(t[0] for t in logged), max(t[-1] for t in logged)) if logged else (0, 0)
    for st in stats.values():
        for before, length in st.gaps()[:MAX_WARNINGS_PER_KIND]:
            warn.add(st.topic, "gap", f"{st.topic}: {length:.3f} s gap after {format_stamp(before)} "
                                      f"(rate {st.rate_hz():.1f} Hz)")
    types = {s.ros_type for s in stats.values()}
    if DepthImage.ROS_TYPE in types and CameraInfo.ROS_TYPE not in types:
        depth_topics = ", ".join(t for t, s in stats.items() if s.ros_type == DepthImage.ROS_TYPE)
        warn.add("", "no camera_info", f"{depth_topics}: depth without any camera_info topic; pass the "
                                       f"intrinsics another way")
    return BagSummary(Path(path), storage, start, end, stats, warn.finish())


def format_summary(s: BagSummary) -> str:
    duration = max(0, s.end_ns - s.start_ns) / 1e9
    lines = [f"bag:      {s.path} ({s.storage})",
             f"start:    {format_stamp(s.start_ns)}   end: {format_stamp(s.end_ns)}   duration: {duration:.3f} s",
             "", f"{'topic':40s} {'type':32s} {'count':>7s} {'rate Hz':>8s} {'gaps':>5s}  details"]
    for st in s.topics.values():
        details = []
        if st.encodings:
            details.append("/".join(sorted(st.encodings)))
        if st.sizes:
            details.append(", ".join(f"{w}x{h}" for w, h in sorted(st.sizes)))
        lines.append(f"{st.topic:40s} {st.ros_type:32s} {st.count:7d} {st.rate_hz():8.2f} {len(st.gaps()):5d}  "
                     + " ".join(details))
    lines.append("")
    lines += [f"warning: {w}" for w in s.warnings] or ["no problems found"]
    return "\n".join(lines)
