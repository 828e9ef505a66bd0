"""Reading a bag whose recording was killed before it closed: no metadata.yaml, an MCAP file without its
summary and footer, or a sqlite3 file with only its committed rows.

BagWriter makes its data durable every second (a finished MCAP chunk, a sqlite commit), so a kill loses
at most the last second. Salvage streams what is there: MCAP records one by one with the `mcap`
package (stopping cleanly at the cut), sqlite3 rows with the standard library.
"""

from __future__ import annotations

import contextlib
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from real.transport import Sample


@dataclass(frozen=True)
class SalvagedTopic:
    """A topic found in the data file itself."""

    ros_type: str
    """Message type."""
    count: int
    """Messages recovered."""


def data_files(folder: Path) -> list[Path]:
    return sorted(folder.glob("*.mcap")) + sorted(folder.glob("*.db3"))


def _mcap_samples(path: Path) -> Iterator[Sample]:
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, "rb") as f:
        records = StreamReader(f, record_size_limit=1 << 30).records
        while True:
            try:
                rec = next(records)
            except StopIteration:
                return
            except Exception:  # the cut: a truncated record or chunk ends the salvage
                return
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                channels[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
            elif isinstance(rec, Message) and rec.channel_id in channels:
                topic, ros_type = channels[rec.channel_id]
                yield Sample(topic, ros_type, bytes(rec.data), int(rec.log_time))


def _sqlite_samples(path: Path) -> Iterator[Sample]:
    try:
        with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
            topics = {tid: (name, kind) for tid, name, kind in db.execute("SELECT id, name, type FROM topics")}
            rows = db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp")
            for tid, stamp, data in rows:
                if tid in topics:
                    yield Sample(topics[tid][0], topics[tid][1], bytes(data), int(stamp))
    except Exception:  # a damaged database (sqlite, text decoding errors): what was read is what there is
        return


def salvage_samples(folder: Path) -> Iterator[Sample]:
    """Every message that can be recovered from the folder's data files, file by file."""
    for path in data_files(folder):
        yield from (_mcap_samples(path) if path.suffix == ".mcap" else _sqlite_samples(path))


def salvage_topics(folder: Path) -> dict[str, SalvagedTopic]:
    counts: dict[str, list] = {}
    for s in salvage_samples(folder):
        entry = counts.setdefault(s.topic, [s.ros_type, 0])
        entry[1] += 1
    return {t: SalvagedTopic(kind, n) for t, (kind, n) in counts.items()}
