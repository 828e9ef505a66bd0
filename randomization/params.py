"""Randomised parameters: each declares its tier and range; all draws come from one seeded generator.

Tiers follow Isaac Lab / ManiSkill: ``startup`` (once per scene build), ``reset`` (once per episode) and
``interval`` (every control step). A model keeps its parameters as a plain dataclass of numbers with
documented defaults; a ranges mapping (field name -> Uniform) says which of them vary, how and when.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np

Tier = Literal["startup", "reset", "interval"]
TIERS: tuple[Tier, ...] = ("startup", "reset", "interval")
P = TypeVar("P")


class RandomizationConfigError(ValueError):
    """A range, tier or parameter name that cannot be used; the message names it."""


@dataclass(frozen=True)
class Uniform:
    """A number drawn uniformly from [low, high] at its tier."""

    low: float
    """Lower bound."""
    high: float
    """Upper bound (>= low); equal bounds fix the value."""
    tier: Tier = "reset"
    """When it is drawn: startup (scene build), reset (episode) or interval (control step)."""

    def check(self, name: str) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise RandomizationConfigError(f"{name}: range must be finite, got [{self.low}, {self.high}]")
        if self.low > self.high:
            raise RandomizationConfigError(f"{name}: range min {self.low} is above max {self.high}")
        if self.tier not in TIERS:
            raise RandomizationConfigError(f"{name}: tier must be one of {list(TIERS)}, got {self.tier!r}")

    def draw(self, rng: np.random.Generator) -> float:
        return float(self.low) if self.low == self.high else float(rng.uniform(self.low, self.high))


def check_ranges(ranges: Mapping[str, Uniform], params_type: type, section: str) -> None:
    """Every range must name a numeric field of `params_type` and be well formed."""
    fields = {f.name for f in dataclasses.fields(params_type)}
    for name, rng_spec in ranges.items():
        if name not in fields:
            raise RandomizationConfigError(
                f"{section}.{name}: no such parameter of {params_type.__name__}; known: {sorted(fields)}")
        if not isinstance(rng_spec, Uniform):
            raise RandomizationConfigError(f"{section}.{name}: expected a Uniform range, got {rng_spec!r}")
        rng_spec.check(f"{section}.{name}")


def draw(ranges: Mapping[str, Uniform], tier: Tier, rng: np.random.Generator) -> dict[str, float]:
    """Draws the parameters of `tier`, in sorted name order so that one seed gives one sequence."""
    return {name: ranges[name].draw(rng) for name in sorted(ranges) if ranges[name].tier == tier}


def apply(params: P, values: Mapping[str, float]) -> P:
    """`params` with the drawn values put in."""
    return dataclasses.replace(params, **dict(values)) if values else params
