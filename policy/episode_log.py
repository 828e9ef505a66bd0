"""episodes.csv: one row per completed episode, flushed as it is written, read back by resume and reports."""

from __future__ import annotations

import csv
from pathlib import Path

EPISODE_FIELDS = ["episode", "env_steps", "scene", "reward", "length", "collision", "success", "distance_m",
                  "seconds"]
"""The columns."""


class EpisodeLog:
    """Appends rows to a run's episodes.csv (the header once); every row is on disk before the next step."""

    def __init__(self, path: Path):
        self.path = Path(path)
        new = not self.path.exists()
        self._file = open(self.path, "a", newline="")  # noqa: SIM115 (closed in close())
        self._csv = csv.DictWriter(self._file, fieldnames=EPISODE_FIELDS)
        if new:
            self._csv.writeheader()

    def write(self, row: dict) -> None:
        self._csv.writerow(row)
        self._file.flush()  # a crash loses no completed episode

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> EpisodeLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def last_logged(path: Path) -> tuple[int, int] | None:
    """(episode, env_steps) of the last complete row of an episode log."""
    if not Path(path).exists():
        return None
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("seconds")]
    return (int(rows[-1]["episode"]), int(rows[-1]["env_steps"])) if rows else None
