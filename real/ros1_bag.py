"""ROS 1 bags (`.bag`, such as RealSense's recordings) read as the ROS 2 messages the bridge speaks.

rosbags reads the bag with the message definitions stored in it; each message is then rebuilt as its ROS 2
Jazzy counterpart field by field, by name: ROS 1's header `seq` is dropped, CameraInfo's upper-case D, K,
R, P become d, k, r, p, and time's `nsec` becomes `nanosec`. The result is CDR bytes, so everything
downstream (the decoder, follow, gap, calibrate) reads a ROS 1 bag exactly like a rosbag2.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import fields, is_dataclass
from pathlib import Path

from real.messages import TYPESTORE
from real.transport import Sample


class Ros1BagError(ValueError):
    """A ROS 1 bag, or one of its messages, that cannot be read (BagReader names the file)."""


def is_ros1_bag(path: Path) -> bool:
    """A file that starts with the ROS 1 bag magic (#ROSBAG V2.0)."""
    try:
        with open(path, "rb") as f:
            return f.read(13) == b"#ROSBAG V2.0\n"
    except OSError:
        return False


def _field_of(source, name: str):
    """ROS 1's value for a ROS 2 field name (same name, another case, or nsec for nanosec)."""
    for candidate in (name, name.upper(), "nsec" if name == "nanosec" else None):
        if candidate and hasattr(source, candidate):
            return getattr(source, candidate)
    raise KeyError(name)


def to_ros2(source, ros2_type: str):
    """A ROS 1 message object rebuilt as the ROS 2 message class of `ros2_type`."""
    cls = TYPESTORE.types[ros2_type]
    values = {}
    for f in fields(cls):
        if f.name == "__msgtype__":
            continue
        try:
            value = _field_of(source, f.name)
        except KeyError:
            raise Ros1BagError(f"{ros2_type}.{f.name}: not in the ROS 1 message") from None
        values[f.name] = _convert(value)
    return cls(**values)


def _convert(value):
    """Nested messages (and lists of them) are rebuilt; numbers, strings and arrays pass as they are."""
    if is_dataclass(value):
        return to_ros2(value, value.__msgtype__)
    if isinstance(value, list):
        return [_convert(v) for v in value]
    return value


class Ros1Bag:
    """A ROS 1 bag's connections and messages, as rosbag2-like topics and CDR samples."""

    def __init__(self, path: Path):
        from rosbags.rosbag1 import Reader

        self.path = path
        try:
            self._reader = Reader(path)
            self._reader.open()
        except Exception as e:  # rosbags raises ReaderError and struct errors alike
            raise Ros1BagError(f"not a readable ROS 1 bag ({type(e).__name__}: {e})") from None
        self._typestore = self._bag_typestore()

    def _bag_typestore(self):
        """Noetic's definitions, plus those the bag carries for types Noetic lacks (a vendor's own)."""
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.ROS1_NOETIC)
        types = {}
        for c in self._reader.connections:
            msgdef = getattr(c, "msgdef", None)
            if msgdef and c.msgtype not in store.types:
                types |= get_types_from_msg(msgdef.data if hasattr(msgdef, "data") else msgdef, c.msgtype)
        if types:
            store.register(types)
        return store

    @property
    def connections(self):
        return self._reader.connections

    def samples(self, connections) -> Iterator[Sample]:
        """The messages of `connections` in time order, as ROS 2 CDR samples (types unknown to ROS 2 Jazzy
        are skipped: the bridge has no use for them)."""
        usable = [c for c in connections if c.msgtype in TYPESTORE.types]
        for conn, log_ns, raw in self._reader.messages(connections=usable):
            msg = to_ros2(self._typestore.deserialize_ros1(raw, conn.msgtype), conn.msgtype)
            yield Sample(conn.topic, conn.msgtype, bytes(TYPESTORE.serialize_cdr(msg, conn.msgtype)), int(log_ns))

    def close(self) -> None:
        self._reader.close()
