"""What the twin randomises, with the D435-era defaults and the ranges they are drawn from.

Plain parameter dataclasses (LightingParams, MaterialParams, ...) hold one concrete world; a
DomainRandomization holds, per section, the ranges (name -> Uniform with its tier) to draw from.
Materials are drawn once per object, in SceneSpec order (walls, then obstacles).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from randomization.params import Tier, Uniform, apply, check_ranges, draw


@dataclass(frozen=True)
class LightingParams:
    """One lighting set-up: ambient, a directional (sun/ceiling), a point and a spot light."""

    ambient: float = 0.35
    """Ambient grey level."""
    directional_intensity: float = 0.9
    """Directional light strength."""
    directional_azimuth: float = 0.5
    """Direction the light comes from, about z (rad)."""
    directional_elevation: float = 1.1
    """Elevation of the light above the horizon (rad)."""
    point_intensity: float = 2.0
    """Point light strength."""
    point_x: float = 0.0
    """Point light x as a fraction of the floor's half-length, in [-1, 1]."""
    point_y: float = 0.0
    """Point light y as a fraction of the floor's half-width."""
    point_height: float = 2.5
    """Point light height (m)."""
    spot_intensity: float = 0.0
    """Spot light strength (0 = off)."""
    spot_x: float = 0.0
    """Spot light x as a fraction of the floor's half-length."""
    spot_y: float = 0.0
    """Spot light y as a fraction of the floor's half-width."""
    spot_height: float = 2.8
    """Spot light height (m); it points straight down."""
    spot_angle: float = 0.6
    """Spot cone half-angle (rad)."""
    warmth: float = 0.0
    """Colour of every light: -1 cool blue .. 0 white .. +1 warm orange."""

    def rgb(self, intensity: float) -> list[float]:
        """The light's RGB at `intensity`, tinted warm or cool by its warmth."""
        w = float(np.clip(self.warmth, -1, 1))
        tint = (1.0 + 0.25 * w, 1.0, 1.0 - 0.3 * w)
        return [intensity * c for c in tint]

    def directional_vector(self) -> list[float]:
        """Where the light travels (from the sky towards the floor)."""
        ce = math.cos(self.directional_elevation)
        return [-ce * math.cos(self.directional_azimuth), -ce * math.sin(self.directional_azimuth),
                -math.sin(self.directional_elevation)]


LIGHTING_RANGES: Mapping[str, Uniform] = {
    "ambient": Uniform(0.1, 0.6),
    "directional_intensity": Uniform(0.2, 1.5),
    "directional_azimuth": Uniform(-math.pi, math.pi),
    "directional_elevation": Uniform(0.4, 1.45),
    "point_intensity": Uniform(0.0, 4.0),
    "point_x": Uniform(-0.8, 0.8),
    "point_y": Uniform(-0.8, 0.8),
    "spot_intensity": Uniform(0.0, 6.0),
    "spot_x": Uniform(-0.8, 0.8),
    "spot_y": Uniform(-0.8, 0.8),
    "warmth": Uniform(-0.5, 0.5),
}


@dataclass(frozen=True)
class MaterialParams:
    """How one object looks to the colour camera and to the infrared depth sensor."""

    color_shift_r: float = 0.0
    """Added to the spec's red channel (then clipped to [0, 1])."""
    color_shift_g: float = 0.0
    """Added to the green channel."""
    color_shift_b: float = 0.0
    """Added to the blue channel."""
    roughness: float = 0.8
    """PBR roughness in [0, 1]."""
    metallic: float = 0.0
    """PBR metallic in [0, 1]."""
    ir_reflectivity: float = 0.6
    """Infrared reflectivity in [0, 1]: dark or absorbing surfaces lose stereo returns."""


MATERIAL_RANGES: Mapping[str, Uniform] = {
    "color_shift_r": Uniform(-0.12, 0.12, "startup"),
    "color_shift_g": Uniform(-0.12, 0.12, "startup"),
    "color_shift_b": Uniform(-0.12, 0.12, "startup"),
    "roughness": Uniform(0.2, 1.0, "startup"),
    "metallic": Uniform(0.0, 0.4, "startup"),
    "ir_reflectivity": Uniform(0.05, 0.95, "startup"),
}


@dataclass(frozen=True)
class DriveParams:
    """Track slip that the drive does not know about (the robot's model still assumes none)."""

    slip_left: float = 0.0
    """Actual longitudinal slip of the left track, in [0, 1)."""
    slip_right: float = 0.0
    """Actual longitudinal slip of the right track."""
    icr_factor: float = 1.0
    """Actual effective-gauge factor (>= 1)."""


DRIVE_RANGES: Mapping[str, Uniform] = {
    "slip_left": Uniform(0.0, 0.08),
    "slip_right": Uniform(0.0, 0.08),
    "icr_factor": Uniform(1.0, 1.3),
}


@dataclass(frozen=True)
class PersonParams:
    """How fast each person walks this episode."""

    speed: float = 1.0
    """Walking speed (m/s)."""


PERSON_RANGES: Mapping[str, Uniform] = {"speed": Uniform(0.5, 1.5)}


@dataclass(frozen=True)
class DomainRandomization:
    """Ranges and tiers for every randomised parameter of the twin."""

    lighting: Mapping[str, Uniform] = field(default_factory=lambda: dict(LIGHTING_RANGES))
    """LightingParams ranges."""
    materials: Mapping[str, Uniform] = field(default_factory=lambda: dict(MATERIAL_RANGES))
    """MaterialParams ranges, drawn once per object."""
    drive: Mapping[str, Uniform] = field(default_factory=lambda: dict(DRIVE_RANGES))
    """DriveParams ranges (unmodelled slip)."""
    persons: Mapping[str, Uniform] = field(default_factory=lambda: dict(PERSON_RANGES))
    """PersonParams ranges, drawn once per person."""
    sensor: Mapping[str, Uniform] | None = None
    """Ranges for the sensor model's parameters; None = the model's documented default ranges."""

    def check(self, sensor_params_type: type | None = None) -> None:
        """Refuses ranges with min above max, unknown parameters or tiers, by name."""
        check_ranges(self.lighting, LightingParams, "lighting")
        check_ranges(self.materials, MaterialParams, "materials")
        check_ranges(self.drive, DriveParams, "drive")
        check_ranges(self.persons, PersonParams, "persons")
        if self.sensor is not None and sensor_params_type is not None:
            check_ranges(self.sensor, sensor_params_type, "sensor")


@dataclass
class WorldDraw:
    """The concrete values in force, and what was drawn at the last call."""

    lighting: LightingParams = field(default_factory=LightingParams)
    materials: list[MaterialParams] = field(default_factory=list)
    drive: DriveParams = field(default_factory=DriveParams)
    persons: list[PersonParams] = field(default_factory=list)
    sensor: dict[str, float] = field(default_factory=dict)


def draw_values(config: DomainRandomization, sensor_ranges: Mapping[str, Uniform], tier: Tier, n_objects: int,
                n_persons: int, rng: np.random.Generator) -> dict:
    """Draws every parameter of `tier`, section by section in a fixed order; omits empty sections."""
    drawn: dict = {
        "lighting": draw(config.lighting, tier, rng),
        "materials": [draw(config.materials, tier, rng) for _ in range(n_objects)],
        "drive": draw(config.drive, tier, rng),
        "persons": [draw(config.persons, tier, rng) for _ in range(n_persons)],
        "sensor": draw(sensor_ranges, tier, rng),
    }
    return {k: v for k, v in drawn.items() if (any(v) if isinstance(v, list) else v)}


def apply_drawn(state: WorldDraw, drawn: Mapping) -> None:
    """Puts drawn (or recorded, for a replay) values into `state`."""
    if "lighting" in drawn:
        state.lighting = apply(state.lighting, drawn["lighting"])
    if "materials" in drawn:
        state.materials = [apply(m, v) for m, v in zip(state.materials, drawn["materials"], strict=True)]
    if "drive" in drawn:
        state.drive = apply(state.drive, drawn["drive"])
    if "persons" in drawn:
        state.persons = [apply(p, v) for p, v in zip(state.persons, drawn["persons"], strict=True)]
    if "sensor" in drawn:
        state.sensor.update(drawn["sensor"])


def fresh_state(n_objects: int, n_persons: int) -> WorldDraw:
    """Defaults everywhere: what an episode sees before anything is drawn."""
    return WorldDraw(materials=[MaterialParams() for _ in range(n_objects)],
                     persons=[PersonParams() for _ in range(n_persons)])
