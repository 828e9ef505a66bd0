"""A run's CSV logs, flushed row by row: episodes.csv (one row per completed episode, read back by resume and
reports) and learning.csv (loss and Q-values between episodes, for the report's learning curves)."""

from __future__ import annotations

import csv
from pathlib import Path

EPISODE_FIELDS = ["episode", "env_steps", "scene", "reward", "length", "collision", "success", "distance_m",
                  "seconds"]
"""The columns of episodes.csv."""
LEARNING_FIELDS = ["episode", "env_steps", "updates", "loss", "q_mean", "teacher_agreement", "safety_accuracy"]
"""The columns of learning.csv: mean loss and mean Q of the taken actions over the updates since the last row;
with a teacher the share of labelled samples whose greedy action was the teacher's, and with a safety head
the share of the teacher's per-action verdicts it predicted."""


class CsvLog:
    """Appends rows to a CSV log (the header once); every row is on disk before the next step. A log that
    exists keeps its own columns (a run resumed from an older version): fields it lacks are dropped."""

    def __init__(self, path: Path, fields: list[str] = EPISODE_FIELDS):
        self.path = Path(path)
        new = not self.path.exists() or self.path.stat().st_size == 0
        if not new:
            with open(self.path, newline="") as f:
                fields = next(csv.reader(f), None) or fields
        self._file = open(self.path, "a", newline="")  # noqa: SIM115 (closed in close())
        self._csv = csv.DictWriter(self._file, fieldnames=fields, extrasaction="ignore")
        if new:
            self._csv.writeheader()

    def write(self, row: dict) -> None:
        self._csv.writerow(row)
        self._file.flush()  # a crash loses no completed episode

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> CsvLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_log(path: Path) -> list[dict]:
    """The rows of a CSV log (empty when it does not exist)."""
    if not Path(path).exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def last_logged(path: Path) -> tuple[int, int] | None:
    """(episode, env_steps) of the last complete row of an episode log."""
    if not Path(path).exists():
        return None
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("seconds")]
    return (int(rows[-1]["episode"]), int(rows[-1]["env_steps"])) if rows else None
