"""`twin calibrate`: fit the twin's RealSense model to a real recording, from unpaired statistics.

Fitted: disparity noise (from the plane-fit sigma(z): sigma_z = z^2 sigma_d / (f B)), the random hole
rate (holes away from depth edges), edge dropout (holes near edges) and the valid range (the real
histogram's extent). With paired frames (`twin follow` output) the fit is by simulation: the model runs
on the twin's clean frames and each parameter is searched until the model's statistic matches the real
one. With real frames only, closed forms from the same statistics are used. The result is a sensor
profile (randomization.sensor_profile) whose values the randomisation uses as the centre of its ranges.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from randomization.depth_models import DepthFrame, RealSenseModel, RealSenseParams
from real.gap_metrics import depth_edges, fit_quadratic_noise, hole_statistics, sigma_by_range, spread_indices
from scenes.atomic import write_text_atomic
from scenes.contract import Intrinsics

FITTED = ("disparity_sigma_px", "hole_rate", "edge_hole_prob", "min_depth", "max_depth")
EDGE_WIDTH = 1
"""Pixels this close to a depth edge of the clean geometry count as near the edge."""


@dataclass
class Statistics:
    """The unpaired statistics the fit matches."""

    noise_b: float
    """b of sigma_z = a + b z^2 (m^-1)."""
    hole_far: float
    """Hole rate away from depth edges."""
    hole_near: float
    """Hole rate near depth edges."""
    min_valid_m: float
    """0.1th percentile of valid depth."""
    max_valid_m: float
    """99.9th percentile of valid depth."""

    @classmethod
    def of(cls, frames: list[np.ndarray], clean: list[np.ndarray] | None = None) -> Statistics:
        """With `clean` (the twin's frames at the same poses) the edges come from the true geometry;
        without, from the frames themselves (where a hole at an edge also hides the edge)."""
        _, b = fit_quadratic_noise(sigma_by_range(frames))
        valid = np.concatenate([f[f > 0] for f in frames]) if frames else np.zeros(1)
        if clean is None:
            holes = hole_statistics(frames)
            far, near = holes["hole_rate_away_from_edges"], holes["hole_rate_near_edges"]
        else:
            near_n = near_d = far_n = far_d = 0
            for f, c in zip(frames, clean, strict=True):
                edge, seen = depth_edges(c, width=EDGE_WIDTH), c > 0
                hole = f <= 0
                near_n += int((hole & edge & seen).sum())
                near_d += int((edge & seen).sum())
                far_n += int((hole & ~edge & seen).sum())
                far_d += int((~edge & seen).sum())
            far, near = far_n / max(far_d, 1), near_n / max(near_d, 1)
        return cls(b, far, near, float(np.percentile(valid, 0.1)), float(np.percentile(valid, 99.9)))


def _simulate(params: RealSenseParams, clean: list[np.ndarray], k: Intrinsics, seed: int = 0) -> list[np.ndarray]:
    model, rng = RealSenseModel(params), np.random.default_rng(seed)
    return [model.apply(DepthFrame(c, k), rng) for c in clean]


def _search(lo: float, hi: float, error: Callable[[float], float], steps: int = 9, rounds: int = 2) -> float:
    """Grid search, refined around the best value."""
    best = lo
    for _ in range(rounds):
        grid = np.linspace(lo, hi, steps)
        errs = [error(float(x)) for x in grid]
        i = int(np.argmin(errs))
        best = float(grid[i])
        span = (hi - lo) / (steps - 1)
        lo, hi = max(grid[0], best - span), min(grid[-1], best + span)
    return best


def fit_realsense(real: list[np.ndarray], k: Intrinsics, clean: list[np.ndarray] | None = None,
                  start: RealSenseParams | None = None, max_frames: int = 20,
                  progress: bool = False) -> tuple[RealSenseParams, dict]:
    """The fitted parameters and a report of the fit (target, default and fitted statistics, warnings).

    The simulation fit runs the model on at most `max_frames` of the pairs (spread evenly; its time is
    linear in them, 108 model runs each); the target statistics use every frame. The valid range is the
    sensor model's own, widened only where the data shows valid depth beyond it: a room's nearest and
    farthest surfaces are not the sensor's limits."""
    if not real:
        raise ValueError("calibration needs at least one real depth frame")
    if max_frames < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames}")
    p0 = start or RealSenseParams()
    target = Statistics.of(real, clean)
    warnings: list[str] = []
    if clean is not None:
        keep = spread_indices(len(clean), max_frames)
        clean = [clean[i] for i in keep]
    f_ref_b = p0.reference_focal_px * p0.baseline_m
    total = target.noise_b * f_ref_b if math.isfinite(target.noise_b) else p0.disparity_sigma_px
    # 8x8 plane fits absorb the spatially correlated part (12 px correlation length): what they see is
    # the per-pixel noise and the quantisation.
    closed_sigma = math.sqrt(max(total ** 2 - p0.subpixel_step_px ** 2 / 12, 1e-6))
    scale = k.fx / p0.reference_focal_px
    hole_area = math.pi * max(1.0, p0.hole_size_px * scale) ** 2 / 4
    edge_prob = float(np.clip((target.hole_near - target.hole_far) / max(1e-9, 1 - target.hole_far), 0, 1))
    if clean is None:
        # Without the true geometry a hole at an edge hides the edge it sits on: dropout is not identifiable.
        warnings.append("edge dropout is not identifiable from real frames alone (a hole at a depth edge hides "
                        f"the edge); kept at the model's {p0.edge_hole_prob:g}. Calibrate on `twin follow` "
                        "pairs to fit it")
        edge_prob = p0.edge_hole_prob
    closed = dataclasses.replace(
        p0, disparity_sigma_px=closed_sigma, min_depth=min(p0.min_depth, max(0.05, target.min_valid_m * 0.98)),
        max_depth=max(p0.max_depth, target.max_valid_m * 1.02),
        hole_rate=float(-math.log(max(1e-9, 1 - target.hole_far)) / hole_area), edge_hole_prob=edge_prob)
    fitted = closed

    def stat(params: RealSenseParams) -> Statistics:
        return Statistics.of(_simulate(params, clean, k), clean)

    if clean is not None:
        from tqdm import tqdm

        # Coordinate search: each parameter against the statistic it drives, twice round.
        searches = [("disparity_sigma_px", "noise_b", max(0.4, 3 * closed_sigma)),
                    ("hole_rate", "hole_far", max(0.02, 3 * closed.hole_rate)),
                    ("edge_hole_prob", "hole_near", 1.0)]
        with tqdm(total=2 * len(searches) * 2 * 9, desc=f"calibrate ({len(clean)} frames)", unit="run",
                  disable=not progress) as bar:
            for _ in range(2):
                for name, statistic, high in searches:
                    def error(x: float, base=fitted, name=name, statistic=statistic) -> float:
                        bar.update(1)
                        model = getattr(stat(dataclasses.replace(base, **{name: x})), statistic)
                        return abs(model - getattr(target, statistic))

                    fitted = dataclasses.replace(fitted, **{name: _search(0.0, high, error)})
    if fitted.disparity_sigma_px < 0.01:
        warnings.append(f"degenerate fit: disparity noise {fitted.disparity_sigma_px:.3g} px is below any real "
                        "sensor's (0.05-0.2 px); the frames may be smoothed, synthetic, or too few planes were "
                        "found. Check the sigma(z) plot before using this profile")
    if fitted.hole_rate <= 0 and target.hole_far > 0:
        warnings.append("degenerate fit: hole rate 0 while the frames have holes away from edges")
    report = {"method": "simulation on the twin's clean frames" if clean is not None else "closed form",
              "target": dataclasses.asdict(target)}
    if clean is not None:
        report["default_model"] = dataclasses.asdict(stat(p0))
        report["fitted_model"] = dataclasses.asdict(stat(fitted))
        report["fit_error"] = {name: abs(report["fitted_model"][name] - report["target"][name])
                               for name in ("noise_b", "hole_far", "hole_near")}
    report["params"] = {name: getattr(fitted, name) for name in FITTED}
    report["default_params"] = {name: getattr(p0, name) for name in FITTED}
    report["frames_used"] = {"statistics": len(real), "simulation": len(clean) if clean is not None else 0}
    report["warnings"] = warnings
    return fitted, report


def load_input(path: Path, reading=None) -> tuple[list[np.ndarray], list[np.ndarray] | None, Intrinsics, str]:
    """(real frames, the twin's clean frames or None, intrinsics, what the reading assumed) of a recording:
    `twin follow` pairs, a bag with depth and camera_info, or a folder of depth images (read with `reading`,
    a real.tum.DepthReading)."""
    from real.config import BridgeConfig
    from real.gap_report import GapInputError, load_recording

    kind, content, intrinsics, note = load_recording(path, reading)
    if not content:
        raise GapInputError(f"{path}: an empty recording (no {'pairs' if kind == 'pairs' else 'depth frames'})")
    if kind == "pairs":
        return [p.real for p in content], [p.twin for p in content], intrinsics, note
    if intrinsics is None:
        raise GapInputError(f"{path}: no {BridgeConfig().camera_info.name} in the bag: the intrinsics are missing")
    return content, None, intrinsics, note


def write_report(out: Path, real: list[np.ndarray], clean: list[np.ndarray] | None, k: Intrinsics,
                 fitted: RealSenseParams, report: dict) -> Path:
    """calibration.html (before / after against the real statistics) and calibration.json."""
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from policy.report import embedded_png, figure_png, html_table, write_page

    default = RealSenseParams()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    real_bins = sigma_by_range(real)
    axes[0].plot([b["z_m"] for b in real_bins], [b["sigma_m"] for b in real_bins], "ko-", label="real")
    if clean is not None:
        for params, name, style in ((default, "default model", "s--"), (fitted, "calibrated model", "o-")):
            bins = sigma_by_range(_simulate(params, clean, k))
            axes[0].plot([b["z_m"] for b in bins], [b["sigma_m"] for b in bins], style, label=name)
    else:
        z = np.linspace(0.3, 8, 50)
        axes[0].plot(z, default.depth_sigma(z), "--", label="default model")
        axes[0].plot(z, fitted.depth_sigma(z), "-", label="calibrated model")
    axes[0].set(title="noise sigma(z)", xlabel="z (m)", ylabel="sigma (m)")
    axes[0].legend()
    names = ["hole_far", "hole_near"]
    x = np.arange(len(names))
    axes[1].bar(x - 0.25, [report["target"][n] for n in names], 0.25, label="real")
    if "default_model" in report:
        axes[1].bar(x, [report["default_model"][n] for n in names], 0.25, label="default model")
        axes[1].bar(x + 0.25, [report["fitted_model"][n] for n in names], 0.25, label="calibrated model")
    axes[1].set_xticks(x, ["holes away from edges", "holes near edges"])
    axes[1].set(title="hole rates")
    axes[1].legend()
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    png = figure_png(fig, out / "calibration.png")
    plt.close(fig)
    rows = [{"parameter": n, "default": f"{report['default_params'][n]:.5g}",
             "calibrated": f"{report['params'][n]:.5g}"} for n in FITTED]
    stats = []
    for n in ("noise_b", "hole_far", "hole_near", "min_valid_m", "max_valid_m"):
        row = {"statistic": n, "real": f"{report['target'][n]:.5g}"}
        if "default_model" in report:
            row |= {"default model": f"{report['default_model'][n]:.5g}",
                    "calibrated model": f"{report['fitted_model'][n]:.5g}"}
        stats.append(row)
    body = (f"<p>Method: {report['method']}. {len(real)} real frames at {k.width}x{k.height}.</p>"
            f"<h2>Parameters</h2>{html_table(rows)}<h2>Statistics: real against the models</h2>{html_table(stats)}"
            f"{embedded_png(png, 'calibration')}")
    write_text_atomic(out / "calibration.json", json.dumps(report, indent=2, default=float) + "\n")
    return write_page(out / "calibration.html", "Sensor calibration (RealSense model)", body)
