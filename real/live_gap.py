"""The comparison, live: `twin follow --live` publishes what it compares and prints a rolling gap summary.

For every pair it publishes the twin's depth at the real frame's stamp, the per-pixel error image
(twin - real in metres where both are valid, NaN elsewhere) and the twin's camera_info, so RViz or
Foxglove can show real | twin | error side by side while the robot drives. Once a second it prints the
gap over the pairs of that second: AbsRel, the valid-ratio difference and, in the dynamic scenario, the
person region's coverage and error (the person left out of the background figures, as in `twin gap`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from real.config import SENSOR_DATA, Topic
from real.follow import Pair
from real.gap_metrics import GapAccumulator
from real.gap_report import person_region
from real.messages import CameraInfo, DepthImage
from real.transport import Transport


@dataclass(frozen=True)
class ComparisonTopics:
    """Where the live comparison is published (best effort, like the camera's own streams)."""

    twin_depth: Topic = field(default_factory=lambda: Topic("/twin/depth", SENSOR_DATA))
    """The twin's depth at each real stamp (32FC1 m, NaN invalid)."""
    twin_camera_info: Topic = field(default_factory=lambda: Topic("/twin/camera_info", SENSOR_DATA))
    """The intrinsics it was rendered with (the real camera's)."""
    error: Topic = field(default_factory=lambda: Topic("/twin/depth_error", SENSOR_DATA))
    """twin - real (32FC1 m) where both are valid, NaN elsewhere."""


def error_image(real: np.ndarray, twin: np.ndarray) -> np.ndarray:
    """twin - real where both are valid, NaN elsewhere (float32 metres)."""
    both = (real > 0) & (twin > 0)
    return np.where(both, twin - real, np.nan).astype(np.float32)


@dataclass
class WindowSummary:
    """The gap over one window of pairs."""

    pairs: int
    """Pairs in the window."""
    abs_rel: float
    """Mean AbsRel (background only in the dynamic scenario)."""
    valid_ratio_diff: float
    """Mean valid_twin - valid_real."""
    person_coverage: float | None = None
    """Dynamic scenario: mean fraction of the image that is person."""
    person_mae_m: float | None = None
    """Dynamic scenario: mean |twin - real| on the person region."""

    def line(self, elapsed_s: float) -> str:
        text = (f"gap t={elapsed_s:6.1f} s: {self.pairs} pairs, AbsRel {self.abs_rel:.4f}, "
                f"valid-ratio diff {self.valid_ratio_diff:+.4f}")
        if self.person_coverage is not None:
            mae = "n/a" if self.person_mae_m is None else f"{self.person_mae_m:.3f} m"
            text += f", person {100 * self.person_coverage:.1f}% of the image, error {mae}"
        return text


class LiveComparison:
    """Takes pairs as `twin follow --live` makes them; publishes them and summarises each window."""

    def __init__(self, transport: Transport | None, frame_id: str, dynamic: bool = False, window_s: float = 1.0,
                 topics: ComparisonTopics | None = None, clock: Callable[[], float] | None = None):
        import time

        self.transport, self.frame_id, self.dynamic, self.window_s = transport, frame_id, dynamic, window_s
        self.topics = topics or ComparisonTopics()
        self.clock = clock or time.monotonic
        self.start = self.window_start = self.clock()
        self.window = GapAccumulator()
        self._coverage: list[float] = []
        self._person_err: list[float] = []
        self.total = GapAccumulator()
        self.published = 0
        if transport is not None:
            transport.advertise(self.topics.twin_depth, DepthImage.ROS_TYPE)
            transport.advertise(self.topics.twin_camera_info, CameraInfo.ROS_TYPE)
            transport.advertise(self.topics.error, DepthImage.ROS_TYPE)

    def add(self, pair: Pair) -> WindowSummary | None:
        """Publishes one pair and adds it to the window; returns the window's summary when it closes."""
        t = pair.stamp_ns
        if self.transport is not None:
            tp = self.topics
            self.transport.publish(tp.twin_depth, DepthImage.from_metres(pair.twin, t, self.frame_id, "32FC1"), t)
            self.transport.publish(tp.twin_camera_info, CameraInfo.from_intrinsics(pair.intrinsics, t, self.frame_id),
                                   t)
            self.transport.publish(tp.error, DepthImage(t, self.frame_id, error_image(pair.real, pair.twin)), t)
            self.published += 1
        person = None
        if self.dynamic:
            person = person_region(pair)
            self._coverage.append(float(person.mean()))
            both = person & (pair.real > 0) & (pair.twin > 0)
            if both.any():
                self._person_err.append(float(np.abs(pair.real[both] - pair.twin[both]).mean()))
        self.window.add(pair.real, pair.twin, person)
        self.total.add(pair.real, pair.twin, person)
        return self.poll()

    def poll(self) -> WindowSummary | None:
        """The summary of the window if it has lasted window_s (and holds pairs), starting the next one."""
        now = self.clock()
        if now - self.window_start < self.window_s or not self.window.frames:
            return None
        s = self.window.summary()
        out = WindowSummary(s["frames"], s["abs_rel"], s["valid_ratio_diff"])
        if self.dynamic:
            out.person_coverage = float(np.mean(self._coverage)) if self._coverage else 0.0
            out.person_mae_m = float(np.mean(self._person_err)) if self._person_err else None
        self.window, self._coverage, self._person_err = GapAccumulator(), [], []
        self.window_start = now
        return out
