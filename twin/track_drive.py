"""Skid-steer track kinematics: commanded (v, w) to track speeds and back, with a slip model.

The slip model follows the usual tracked-vehicle kinematics (Mandow et al., 2007): each track's ground
speed is its belt speed times (1 - slip), and lateral skidding widens the effective gauge by the
ICR factor chi >= 1. All parameters are plain fields so randomisation can draw them per episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrackDriveConfig:
    """Track drive parameters."""

    gauge: float | None = None
    """Distance between the track centre lines (m); None = read it from the robot's URDF."""
    slip_left: float = 0.0
    """Longitudinal slip of the left track, in [0, 1): ground speed = belt speed * (1 - slip)."""
    slip_right: float = 0.0
    """Longitudinal slip of the right track, in [0, 1)."""
    icr_factor: float = 1.0
    """Effective-gauge multiplier chi >= 1 from lateral skidding; turning rate is divided by it."""
    max_track_speed: float = 1.6
    """Belt speed limit (m/s); commands beyond it are scaled down keeping the curvature."""

    def __post_init__(self) -> None:
        for name in ("slip_left", "slip_right"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ValueError(f"TrackDriveConfig.{name} must be in [0, 1), got {getattr(self, name)}")
        if self.icr_factor < 1.0:
            raise ValueError(f"TrackDriveConfig.icr_factor must be >= 1, got {self.icr_factor}")
        if (self.gauge is not None and self.gauge <= 0) or self.max_track_speed <= 0:
            raise ValueError("TrackDriveConfig.gauge and max_track_speed must be > 0")


def _gauge(cfg: TrackDriveConfig) -> float:
    if cfg.gauge is None:
        raise ValueError("TrackDriveConfig.gauge is unset; TrackedRobot fills it from the URDF")
    return cfg.gauge


def track_speeds(v: float, w: float, cfg: TrackDriveConfig) -> tuple[float, float]:
    """Belt speeds (left, right) in m/s that realise (v, w) on a no-slip ground, speed-limited."""
    half = _gauge(cfg) * cfg.icr_factor / 2
    left, right = v - w * half, v + w * half
    # Compensate the expected slip so that the commanded twist is what the robot would do nominally.
    left /= 1.0 - cfg.slip_left
    right /= 1.0 - cfg.slip_right
    peak = max(abs(left), abs(right))
    if peak > cfg.max_track_speed:
        left, right = left * cfg.max_track_speed / peak, right * cfg.max_track_speed / peak
    return left, right


def body_twist(left: float, right: float, cfg: TrackDriveConfig,
               actual_slip: tuple[float, float] | None = None) -> tuple[float, float]:
    """The body's (v, w) for belt speeds (left, right); `actual_slip` overrides the config's slip."""
    sl, sr = actual_slip if actual_slip is not None else (cfg.slip_left, cfg.slip_right)
    gl, gr = left * (1.0 - sl), right * (1.0 - sr)
    return (gr + gl) / 2, (gr - gl) / (_gauge(cfg) * cfg.icr_factor)


def integrate_planar(x: float, y: float, yaw: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """Exact unicycle integration over dt with constant (v, w)."""
    if abs(w) < 1e-9:
        return x + v * dt * np.cos(yaw), y + v * dt * np.sin(yaw), yaw
    yaw1 = yaw + w * dt
    r = v / w
    return x + r * (np.sin(yaw1) - np.sin(yaw)), y - r * (np.cos(yaw1) - np.cos(yaw)), yaw1
