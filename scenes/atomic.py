"""Files that appear complete or not at all: written beside their destination under a hidden name, then
renamed over it (a rename within a folder is atomic), so a reader, a crash or Ctrl-C never leaves half a file.
At the bottom of the dependency order so every package writes its outputs the same way.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path


def temp_path(path: Path | str) -> Path:
    """Where `path` is written before the rename: same folder, hidden, same suffix (so writers that go by
    the extension pick the right format)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp{path.suffix}")


@contextlib.contextmanager
def atomic_path(path: Path | str) -> Iterator[Path]:
    """The temporary path to write `path`'s content to; renamed over `path` when the block ends, removed
    if it raises."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path | str, text: str) -> None:
    """`text` written atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: Path | str, data) -> None:
    """JSON (indented, anything else as str) written atomically."""
    write_text_atomic(path, json.dumps(data, indent=2, default=str) + "\n")


def update_json_locked(path: Path | str, update: Callable[[dict], None], empty: Callable[[], dict] = dict) -> None:
    """Reads the JSON object at `path` (or `empty()` where there is none) afresh under an exclusive lock
    file beside it, lets `update` change it and writes it back atomically: processes sharing a results
    file would otherwise lose each other's rows to two read-modify-writes at once."""
    import fcntl

    path = Path(path)
    with open(path.with_name(path.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        data = json.loads(path.read_text()) if path.exists() else empty()
        update(data)
        write_json_atomic(path, data)
