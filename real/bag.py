"""rosbag2 files through rosbags: MCAP (the Jazzy default) or sqlite3, Jazzy message types.

BagWriter adds each topic with its type, message definition and offered QoS (from BridgeConfig), so
`ros2 bag play` republishes with the right QoS. It closes properly on errors and on Ctrl-C (a bag
with its metadata.yaml), and makes its data durable every second so that even a killed recording can
be read (real.bag_salvage). BagReader turns every way a bag can be unreadable into BagError naming the
bag and what is wrong, and yields raw CDR bytes or typed messages.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from real.bag_salvage import data_files, salvage_samples, salvage_topics
from real.config import RELIABLE, BridgeConfig, QosProfile, Topic
from real.messages import TYPESTORE, Message, deserialize, format_stamp, serialize
from real.ros1_bag import Ros1Bag, Ros1BagError, is_ros1_bag
from real.transport import Sample, Transport

log = logging.getLogger(__name__)

Storage = Literal["mcap", "sqlite3"]
_PLUGINS = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


class BagError(ValueError):
    """A bag that cannot be read or written; names the bag."""

    def __init__(self, path: Path | str, problem: str):
        self.path, self.problem = Path(path), problem
        super().__init__(f"{path}: {problem}")


def to_rosbags_qos(profile: QosProfile) -> Qos:
    zero = QosTime(0, 0)
    return Qos(QosHistory.KEEP_LAST, profile.depth,
               QosReliability.RELIABLE if profile.reliability == "reliable" else QosReliability.BEST_EFFORT,
               QosDurability.TRANSIENT_LOCAL if profile.durability == "transient_local" else QosDurability.VOLATILE,
               zero, zero, QosLiveliness.AUTOMATIC, zero, False)


class BagWriter:
    """Writes typed messages (or raw CDR) into a new bag folder."""

    def __init__(self, path: Path | str, storage: Storage = "mcap", config: BridgeConfig | None = None,
                 durable_every_s: float = 1.0):
        if storage not in _PLUGINS:
            raise BagError(path, f"storage must be one of {sorted(_PLUGINS)}, got {storage!r}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(path, "exists already; a bag is never overwritten")
        self._qos = {t.name: t.qos for t in (config or BridgeConfig()).topics().values()}
        self._writer = Writer(self.path, version=9, storage_plugin=_PLUGINS[storage])
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.count = 0
        self.durable_every_s = durable_every_s
        self._durable_at = time.monotonic()
        self._unflushed = 0

    def add_topic(self, topic: Topic, ros_type: str) -> None:
        """Registers a topic with its own QoS (otherwise the config's, or reliable, on first write)."""
        self._qos[topic.name] = topic.qos
        self._connection(topic.name, ros_type)

    def _connection(self, topic: str, ros_type: str):
        conn = self._connections.get(topic)
        if conn is None:
            qos = to_rosbags_qos(self._qos.get(topic, RELIABLE))
            conn = self._writer.add_connection(topic, ros_type, typestore=TYPESTORE, offered_qos_profiles=[qos])
            self._connections[topic] = conn
        elif conn.msgtype != ros_type:
            raise BagError(self.path, f"topic {topic} carries {conn.msgtype}, cannot also take {ros_type}")
        return conn

    def write_raw(self, topic: str, ros_type: str, data: bytes | memoryview, log_ns: int) -> None:
        """Stores CDR bytes as they are (what a recorder receives)."""
        self._writer.write(self._connection(topic, ros_type), int(log_ns), data)
        self.count += 1
        self._unflushed += 1
        if time.monotonic() - self._durable_at > self.durable_every_s:
            self.make_durable()

    def make_durable(self) -> None:
        """Puts what was written so far on disk in a form that survives a kill (salvage reads it): the
        MCAP chunk in progress is finished and flushed, a sqlite3 bag commits. Reaches into rosbags'
        storage writers, whose version is pinned."""
        storage = self._writer.storage if self._writer is not None else None
        if storage is not None and self._unflushed:
            if hasattr(storage, "close_chunk"):
                storage.close_chunk()
                storage.bio.flush()
            elif hasattr(storage, "conn"):
                storage.conn.commit()
            self._unflushed = 0
        self._durable_at = time.monotonic()

    def write(self, topic: str, msg: Message, log_ns: int | None = None) -> None:
        """Stores a typed message; the log time defaults to its header stamp, else now."""
        stamp = getattr(msg, "stamp_ns", None) if log_ns is None else log_ns
        self.write_raw(topic, msg.ROS_TYPE, serialize(msg), stamp if stamp else time.time_ns())

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class TopicSummary:
    """What metadata.yaml says about one topic."""

    ros_type: str
    """Message type."""
    count: int
    """Messages stored."""
    qos: list[Qos]
    """Offered QoS profiles."""


class BagReader:
    """Reads a rosbag2 folder (or its .mcap / .db3 file) or a ROS 1 .bag file (as ROS 2 messages,
    real.ros1_bag); every failure is a BagError."""

    def __init__(self, path: Path | str):
        self.path = Path(path)
        folder = self.path.parent if self.path.is_file() else self.path
        if not folder.exists():
            raise BagError(path, "no such bag")
        self.folder = folder
        self.salvaged = False  # True: read from the data files alone (the recording never closed)
        self._reader = None
        self._ros1 = None
        if self.path.is_file() and is_ros1_bag(self.path):
            try:
                self._ros1 = Ros1Bag(self.path)
            except Ros1BagError as e:
                raise BagError(self.path, str(e)) from None
            return
        problem = "no metadata.yaml"
        if (folder / "metadata.yaml").exists():
            try:
                self._reader = Reader(folder)
                self._reader.open()
                return
            except Exception as e:  # rosbags raises ReaderError, YAML, sqlite and struct errors alike
                self._reader = None
                problem = f"cannot open ({type(e).__name__}: {e})"
        if not data_files(folder):
            raise BagError(folder, f"{problem}, and no .mcap or .db3 file: not a rosbag2 bag")
        self._salvaged_topics = salvage_topics(folder)
        if not self._salvaged_topics:
            raise BagError(folder, f"{problem}, and no message could be recovered from its data files")
        self.salvaged = True
        log.warning("%s: %s; read %d messages from the data files as a recording that did not close "
                    "(`twin bag repair` writes a closed copy)", folder, problem,
                    sum(t.count for t in self._salvaged_topics.values()))

    def topics(self) -> dict[str, TopicSummary]:
        if self._ros1 is not None:
            out: dict[str, TopicSummary] = {}
            for c in self._ros1.connections:
                prev = out.get(c.topic)
                out[c.topic] = TopicSummary(c.msgtype, c.msgcount + (prev.count if prev else 0), [])
            return out
        if self._reader is None:
            return {t: TopicSummary(s.ros_type, s.count, []) for t, s in self._salvaged_topics.items()}
        out: dict[str, TopicSummary] = {}
        for c in self._reader.connections:
            prev = out.get(c.topic)
            count = c.msgcount + (prev.count if prev else 0)
            out[c.topic] = TopicSummary(c.msgtype, count, list(getattr(c.ext, "offered_qos_profiles", [])))
        return out

    def records(self, topics: Iterable[str] | None = None) -> Iterator[Sample]:
        """Stored messages in log-time order (file order when salvaged), as raw CDR."""
        wanted = set(topics) if topics is not None else None
        if self._ros1 is not None:
            yield from self._ros1.samples([c for c in self._ros1.connections if wanted is None or c.topic in wanted])
            return
        if self._reader is None:
            yield from (s for s in salvage_samples(self.folder) if wanted is None or s.topic in wanted)
            return
        conns = [c for c in self._reader.connections if wanted is None or c.topic in wanted]
        it = self._reader.messages(connections=conns)
        last: int | None = None
        while True:
            try:
                conn, log_ns, data = next(it)
            except StopIteration:
                return
            except Exception as e:  # a corrupt chunk or row: stop with a clear error
                after = "the start" if last is None else format_stamp(last)
                raise BagError(self.folder, f"unreadable after {after} ({type(e).__name__}: {e})") from None
            last = int(log_ns)
            yield Sample(conn.topic, conn.msgtype, bytes(data), last)

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[Sample, Message]]:
        """Stored messages decoded to typed messages; MessageError (a ValueError) names the topic."""
        for rec in self.records(topics):
            yield rec, deserialize(rec.data, rec.ros_type, rec.topic)

    def close(self) -> None:
        if self._reader is not None:
            self._reader.close()
        if self._ros1 is not None:
            self._ros1.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()



class BagTransport(Transport):
    """A bag as a transport: `read` replays a bag's subscribed topics (as fast as asked; pacing is the
    caller's), `write` records what is published. Either or both."""

    def __init__(self, read: Path | str | None = None, write: Path | str | None = None, storage: Storage = "mcap",
                 config: BridgeConfig | None = None, batch: int = 64):
        self._reader = BagReader(read) if read is not None else None
        self._writer = BagWriter(write, storage, config) if write is not None else None
        self._wanted: set[str] = set()
        self._records: Iterator[Sample] | None = None
        self._types: dict[str, str] = {}
        self.batch = batch

    def advertise(self, topic: Topic, ros_type: str) -> None:
        if self._writer is None:
            raise BagError("<no bag>", f"cannot publish {topic.name}: this bag transport only reads")
        if topic.name not in self._types:
            self._writer.add_topic(topic, ros_type)
            self._types[topic.name] = ros_type

    def subscribe(self, topic: Topic, ros_type: str) -> None:
        if self._reader is None:
            return  # a bag being written has nothing to deliver
        if self._records is not None:
            raise RuntimeError("subscribe to every topic before the first receive")
        found = self._reader.topics().get(topic.name)
        if found is not None and found.ros_type != ros_type:
            raise BagError(self._reader.folder, f"{topic.name} holds {found.ros_type}, not {ros_type}")
        self._wanted.add(topic.name)

    def publish_raw(self, topic: str, data: bytes, time_ns: int) -> None:
        if self._writer is None or topic not in self._types:
            raise KeyError(f"{topic}: advertise the topic before publishing")
        self._writer.write_raw(topic, self._types[topic], data, time_ns)

    def receive(self, timeout_s: float = 0.0) -> list[Sample] | None:
        if self._reader is None:
            return None
        if self._records is None:
            self._records = self._reader.records(self._wanted)
        out = [s for _, s in zip(range(self.batch), self._records, strict=False)]
        return out or None

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        if self._reader is not None:
            self._reader.close()


def repair(path: Path | str, out: Path | str, storage: Storage = "mcap") -> int:
    """Copies every message that can be read from `path` (a killed recording too) into a new, properly
    closed bag at `out`; returns how many. QoS come from the bridge config for its topics."""
    with BagReader(path) as src, BagWriter(out, storage) as dst:
        for s in src.records():
            dst.write_raw(s.topic, s.ros_type, s.data, s.time_ns)
        return dst.count
