"""Sensor profiles: a sensor model's calibrated parameters, and randomisation ranges centred on them.

`twin calibrate` writes them; `twin train --sensor-profile` and `twin eval --sensor-profile` read them.
YAML, schema tracktwin/sensor-profile@1; a bad file is refused naming the file and the field.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import yaml

from randomization.depth_models import MODELS, params_with_overrides
from randomization.params import Uniform
from scenes.atomic import write_text_atomic

PROFILE_SCHEMA = "tracktwin/sensor-profile@1"


def centred_ranges(params: Mapping[str, float], defaults: Mapping[str, Uniform]) -> dict[str, Uniform]:
    """The default ranges moved to centre on the calibrated values (same half-widths, never below 0)."""
    out = {}
    for name, rng in defaults.items():
        if name in params:
            half = (rng.high - rng.low) / 2
            out[name] = Uniform(max(0.0, params[name] - half), params[name] + half, rng.tier)
        else:
            out[name] = rng
    return out


def write_profile(path: Path, model: str, params: Mapping[str, float], fit: dict, source: str) -> Path:
    """Writes a sensor profile YAML (model, fitted values, ranges centred on them, the fit)."""
    ranges = centred_ranges(params, getattr(MODELS[model], "default_ranges", {}))
    doc = {"schema": PROFILE_SCHEMA, "model": model, "source": source,
           "params": {k: float(v) for k, v in params.items()},
           "ranges": {k: {"low": float(r.low), "high": float(r.high), "tier": r.tier} for k, r in ranges.items()},
           "fit": fit}
    write_text_atomic(path, yaml.safe_dump(doc, sort_keys=False))
    return path


def load_profile(path: Path | str) -> tuple[str, dict[str, float], dict[str, Uniform]]:
    """(model name, parameter overrides, randomisation ranges) from a profile file."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise ValueError(f"{path}: cannot read the sensor profile ({e})") from None
    if not isinstance(doc, dict) or doc.get("schema") != PROFILE_SCHEMA:
        raise ValueError(f"{path}: schema: expected {PROFILE_SCHEMA!r}")
    model = doc.get("model")
    if model not in MODELS:
        raise ValueError(f"{path}: model: unknown sensor model {model!r}; choose one of {sorted(MODELS)}")
    params = doc.get("params") or {}
    try:
        params_with_overrides(model, MODELS[model].params_type, params)
    except ValueError as e:
        raise ValueError(f"{path}: params: {e}") from None
    ranges = {}
    for name, r in (doc.get("ranges") or {}).items():
        try:
            ranges[name] = Uniform(float(r["low"]), float(r["high"]), r.get("tier", "reset"))
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"{path}: ranges.{name}: expected low, high and tier") from None
        ranges[name].check(f"{path}: ranges.{name}")
    return model, {k: float(v) for k, v in params.items()}, ranges
