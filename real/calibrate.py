"""`twin calibrate`: fit the twin's RealSense model to a real recording, from unpaired statistics.

Every fit is by simulation: the model runs on clean frames of the same scene and each parameter is searched
until the model's statistic matches the real one. The clean frames are the twin's at the real poses
(`twin follow` pairs) or, for real frames alone, the frames' own geometry (`frame_geometry`: small holes
filled from the background, noise smoothed away, large holes kept, as a scan of the frame would be).
Fitted: the depth noise against range (disparity noise, plus a flat and a proportional term that
time-of-flight sensors need), the speckle hole rate and size, net of the holes the model makes by itself
(shadows, occlusion, grazing angles), the edge dropout where the scene has depth edges, and the valid range
(the sensor's, widened only where the data shows depth beyond it). The round trip (`round_trip`) renders the
fitted model on the clean frames and compares the same unpaired statistics with the real ones.
The result is a sensor profile (randomization.sensor_profile) whose values the randomisation centres on.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from randomization.depth_models import DepthFrame, RealSenseModel, RealSenseParams
from real.gap_metrics import depth_edges, hole_sizes, invalid_ratio, sigma_by_range, spread_indices
from scenes.atomic import write_text_atomic
from scenes.contract import Intrinsics

FITTED = ("disparity_sigma_px", "correlated_sigma_px", "subpixel_step_px", "depth_sigma_floor_m",
          "depth_sigma_relative", "hole_rate", "hole_size_px", "hole_size_min_px", "edge_hole_prob",
          "edge_hole_size_px",
          "occlusion_dropout", "projector_offset_m", "projector_shadow_dropout", "grazing_dropout", "min_depth",
          "max_depth")
EDGE_WIDTH = 1
"""Pixels this close to a depth edge of the clean geometry count as near the edge."""
MIN_EDGE_PIXELS = 500
"""Fewer edge pixels than this in the clean frames and edge dropout is not identifiable."""
GEOMETRY_HOLE_PX = 64
"""Holes of at least this many pixels are the scene's (no surface in range), not the sensor's speckle."""
MIN_SHADOW_DROPOUT = 0.05
"""Below this shadow dropout the projector offset is not identifiable (and keeps the model's)."""
GEOMETRY_MISSING_WARN = 0.05
"""Warn when the clean frames lack geometry at more than this fraction of the pixels the real frames see."""
MIN_BIN_PATCHES = 20
"""A range bin needs this many flat patches in both streams for its sigma to be compared."""
SIGMA_TOLERANCE = 0.20
"""Round trip: the twin's sigma(z) within this fraction of the real one in every compared bin."""
INVALID_TOLERANCE = 0.03
"""Round trip: invalid-pixel ratios within this (3 points)."""
HOLE_SIZE_TOLERANCE_PX = 1.0
"""Round trip: median hole sizes within this many pixels."""
HOLE_SIZES = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64)
"""Hole areas (px) at which the fit compares the size distributions."""


@dataclass
class Statistics:
    """The unpaired statistics the fit matches."""

    sigma_bins: list[dict]
    """Plane-fit noise per range bin (real.gap_metrics.sigma_by_range)."""
    hole_far: float
    """Hole rate away from depth edges, over pixels the clean geometry sees."""
    hole_near: float
    """Hole rate near depth edges, over pixels the clean geometry sees."""
    edge_pixels: int
    """Pixels near depth edges of the clean geometry (what hole_near is measured on)."""
    invalid_ratio: float
    """Fraction of all pixels invalid."""
    invalid_seen: float
    """Fraction invalid of the pixels the clean geometry sees: the sensor's holes, net of the geometry's."""
    geometry_missing: float
    """Fraction of all pixels valid here where the clean geometry has nothing (a scan's gaps)."""
    median_hole_px: float
    """Median area of the connected invalid regions (px)."""
    hole_size_cdf: list[float]
    """Fraction of those regions with at most HOLE_SIZES[i] pixels."""
    min_valid_m: float
    """0.1th percentile of valid depth."""
    max_valid_m: float
    """99.9th percentile of valid depth."""

    @classmethod
    def of(cls, frames: list[np.ndarray], clean: list[np.ndarray], noise: bool = True) -> Statistics:
        """Hole rates are over the pixels `clean` (the scene's geometry at the same poses) sees, split by its
        depth edges: so the holes the geometry itself has are not counted as the sensor's. `noise=False`
        skips the plane fits (sigma_bins empty), for searches that only look at holes."""
        near_n = near_d = far_n = far_d = missing = 0
        for f, c in zip(frames, clean, strict=True):
            missing += int(((f > 0) & (c <= 0)).sum())
            edge, seen = depth_edges(c, width=EDGE_WIDTH), c > 0
            hole = f <= 0
            near_n += int((hole & edge & seen).sum())
            near_d += int((edge & seen).sum())
            far_n += int((hole & ~edge & seen).sum())
            far_d += int((~edge & seen).sum())
        all_sizes = hole_sizes(frames)  # labelled once: the size CDF and the median come from the same holes
        cdf = [float(np.mean(all_sizes <= s)) if all_sizes.size else 1.0 for s in HOLE_SIZES]
        valid = np.concatenate([f[f > 0] for f in frames]) if frames else np.zeros(0)
        valid = valid if valid.size else np.zeros(1)
        pixels = max(sum(f.size for f in frames), 1)
        median = float(np.median(all_sizes)) if all_sizes.size else 0.0
        return cls(sigma_by_range(frames) if noise else [], far_n / max(far_d, 1), near_n / max(near_d, 1), near_d,
                   invalid_ratio(frames), (far_n + near_n) / max(far_d + near_d, 1), missing / pixels,
                   median, cdf, float(np.percentile(valid, 0.1)),
                   float(np.percentile(valid, 99.9)))

    def summary(self) -> dict:
        """The scalar statistics (the bins and the size distribution are reported apart)."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in ("sigma_bins", "hole_size_cdf")}


def frame_geometry(depth: np.ndarray) -> np.ndarray:
    """The scene's geometry as one real frame shows it, for simulating the sensor on: holes smaller than
    GEOMETRY_HOLE_PX are filled from their farther neighbours (a hole beside an edge is the background's
    shadow), then the noise is smoothed away by an edge-preserving filter in inverse depth, where structured
    light and stereo quantise evenly. Larger holes stay: nothing in range was there to scan."""
    d = np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32)
    invalid = (d <= 0).astype(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(invalid, connectivity=8)
    small = np.isin(labels, np.flatnonzero(stats[:, cv2.CC_STAT_AREA] < GEOMETRY_HOLE_PX)) & (invalid > 0)
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(GEOMETRY_HOLE_PX):
        todo = small & (d <= 0)
        if not todo.any():
            break
        grown = cv2.dilate(d, kernel)  # the farthest valid neighbour
        d[todo] = grown[todo]
    inverse = np.divide(1.0, d, out=np.zeros_like(d), where=d > 0)
    for _ in range(2):
        inverse = cv2.bilateralFilter(inverse, 7, 0.01, 3.0)
    return np.divide(1.0, inverse, out=np.zeros_like(d), where=(inverse > 0) & (d > 0)).astype(np.float32)


Cameras = Intrinsics | Sequence[Intrinsics]
"""One camera for every frame, or each frame's own."""


def per_frame(k: Cameras, n: int) -> list[Intrinsics]:
    """Each of n frames' camera."""
    if isinstance(k, Intrinsics):
        return [k] * n
    if len(k) != n:
        raise ValueError(f"{len(k)} cameras for {n} frames")
    return list(k)


def simulate(params: RealSenseParams, clean: list[np.ndarray], k: Cameras, seed: int = 0) -> list[np.ndarray]:
    """The model's frames for clean ones (with one camera, or each frame's), one generator per call (same
    seed, same frames)."""
    model, rng = RealSenseModel(params), np.random.default_rng(seed)
    return [model.apply(DepthFrame(c, cam), rng) for c, cam in zip(clean, per_frame(k, len(clean)), strict=True)]


MIN_STEP_PX = 1e-4
"""The finest disparity quantisation a fit may set (the model divides by it)."""
SEARCH_STEPS = 7
"""Grid points of each round of a continuous parameter's search."""
SEARCH_ROUNDS = 3
"""Rounds of that search, each refined around the best point of the last."""
HOLE_SWEEPS = 2
"""Passes of the coordinate search over the hole parameters."""


def hole_mismatch(model: Statistics, target: Statistics, with_edges: bool) -> float:
    """How far the model's holes are from the target's, each statistic in units of what it may miss by:
    the round trip's tolerances for the invalid ratio and the median hole size, 20 % for the hole rates away
    from (and, when identifiable, near) edges, 5 points for the size distribution. The sum of squares."""
    def miss(name: str, unit: float) -> float:
        return ((getattr(model, name) - getattr(target, name)) / unit) ** 2

    terms = [miss("hole_far", 0.2 * max(target.hole_far, 0.01)), miss("invalid_seen", INVALID_TOLERANCE),
             miss("median_hole_px", HOLE_SIZE_TOLERANCE_PX)]
    # The median alone jumps between hole sizes; the size distribution tells the search which way to go.
    terms += [((m - t) / 0.05) ** 2 / len(HOLE_SIZES) for m, t in zip(model.hole_size_cdf, target.hole_size_cdf,
                                                                       strict=True)]
    if with_edges:
        terms.append(miss("hole_near", 0.2 * max(target.hole_near, 0.01)))
    return float(sum(terms))


def _search(lo: float, hi: float, error: Callable[[float], float], steps: int = SEARCH_STEPS,
            rounds: int = SEARCH_ROUNDS) -> float:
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


def _matched_bins(a: list[dict], b: list[dict], min_patches: int = MIN_BIN_PATCHES) -> list[tuple[dict, dict]]:
    """The range bins both sigma(z) lists have, with enough patches in each."""
    by_range = {(x["from_m"], x["to_m"]): x for x in b}
    return [(x, by_range[(x["from_m"], x["to_m"])]) for x in a
            if (x["from_m"], x["to_m"]) in by_range and min(x["patches"], by_range[(x["from_m"], x["to_m"])]
                                                             ["patches"]) >= min_patches]


def noise_terms(bins: list[dict], p: RealSenseParams) -> dict[str, float]:
    """Disparity noise, flat and proportional depth noise whose sigma(z) = sqrt(a + r z^2 + c z^4) fits the
    bins (those with MIN_BIN_PATCHES patches, all if none has): the smallest worst relative error in any
    bin, since the round trip judges each bin alone; non-negative least squares on the variance starts it."""
    from scipy.optimize import minimize, nnls

    bins = [b for b in bins if b["patches"] >= MIN_BIN_PATCHES] or bins
    z = np.array([b["z_m"] for b in bins])
    s = np.maximum(np.array([b["sigma_m"] for b in bins]), 1e-6)
    basis = np.stack([np.ones_like(z), z ** 2, z ** 4], axis=1)
    start, _ = nnls(basis / s[:, None] ** 2, np.ones_like(s))

    def worst(x: np.ndarray) -> float:
        rel = np.abs(np.sqrt(basis @ (x ** 2) + 1e-18) / s - 1)
        return float(rel.max() + 0.1 * rel.mean())

    x = minimize(worst, np.sqrt(start) + 1e-9, method="Nelder-Mead",
                 options={"xatol": 1e-9, "fatol": 1e-6, "maxiter": 2000}).x
    a, r, c = (float(v) ** 2 for v in x)
    # The z^4 term is the stereo noise in disparity: per-pixel noise, correlated noise and quantisation, as
    # RealSenseParams.depth_sigma adds them. Plane fits cannot tell them apart, so the correlated noise keeps
    # its default share of the per-pixel noise, and the quantisation takes at most half the variance (for a
    # sensor with little stereo noise, e.g. time of flight, it shrinks with it).
    stereo_var = c * (p.reference_focal_px * p.baseline_m) ** 2
    step = min(p.subpixel_step_px, math.sqrt(6 * stereo_var))
    share = p.correlated_sigma_px / max(p.disparity_sigma_px, 1e-9)
    disparity = math.sqrt(max(stereo_var - step ** 2 / 12, 0.0) / (1 + share ** 2))
    return {"disparity_sigma_px": disparity, "correlated_sigma_px": share * disparity,
            "subpixel_step_px": max(step, MIN_STEP_PX), "depth_sigma_floor_m": math.sqrt(a),
            "depth_sigma_relative": math.sqrt(r)}


def _fit_noise(target: list[dict], start: RealSenseParams, model_bins: Callable[[RealSenseParams], list[dict]],
               rounds: int = 3) -> RealSenseParams:
    """noise_terms, corrected by what the simulation shows. What a plane fit sees of the model differs from
    the model's sigma(z) by a factor per range bin (only part of the correlated noise, the quantisation's
    real spread, the clean frames' own roughness) that hardly depends on the parameters: each round measures
    it and fits the real bins divided by it. The candidate whose simulation is off by least in its worst
    bin wins."""
    aim = [dict(b) for b in target]
    best, best_error = start, math.inf
    # Scored on the bins noise_terms fits: those with MIN_BIN_PATCHES patches, or all when none has.
    min_patches = MIN_BIN_PATCHES if any(b["patches"] >= MIN_BIN_PATCHES for b in target) else 1
    for _ in range(rounds + 1):
        fitted = dataclasses.replace(start, **noise_terms(aim, start))
        simulated = {(m["from_m"], m["to_m"]): m for m in model_bins(fitted)}
        errors = [abs(m["sigma_m"] / t["sigma_m"] - 1) for t, m in _matched_bins(target, list(simulated.values()),
                                                                                 min_patches) if t["sigma_m"] > 0]
        error = max(errors) if errors else math.inf
        if error < best_error:
            best, best_error = fitted, error
        for a, t in zip(aim, target, strict=True):
            m = simulated.get((t["from_m"], t["to_m"]))
            if m is not None and m["sigma_m"] > 0:
                a["sigma_m"] = t["sigma_m"] * float(fitted.depth_sigma(t["z_m"])) / m["sigma_m"]
    return best


def fit_realsense(real: list[np.ndarray], k: Cameras, clean: list[np.ndarray] | None = None,
                  start: RealSenseParams | None = None, max_frames: int = 10,
                  progress: bool = False) -> tuple[RealSenseParams, dict]:
    """The fitted parameters and a report of the fit (target, default and fitted statistics, the round trip,
    warnings). `k` is one camera or each frame's. Without `clean` the frames' own geometry stands in
    (frame_geometry).

    The fit runs the model on at most `max_frames` frames (spread evenly; time linear in them); the
    target statistics use the same frames, so that both sides see the same scene."""
    if not real:
        raise ValueError("calibration needs at least one real depth frame")
    if max_frames < 1:
        raise ValueError(f"max_frames must be >= 1, got {max_frames}")
    p0 = start or RealSenseParams()
    warnings: list[str] = []
    keep = spread_indices(len(real), max_frames)
    cameras = per_frame(k, len(real))
    k = [cameras[i] for i in keep]
    method = "simulation on the twin's clean frames"
    if clean is None:
        clean = [frame_geometry(real[i]) for i in keep]
        method = "simulation on the frames' own geometry (small holes filled, noise smoothed)"
    else:
        clean = [clean[i] for i in keep]
    real = [real[i] for i in keep]
    target = Statistics.of(real, clean)
    if len(target.sigma_bins) < 1:
        warnings.append("no flat 8x8 patches were found: the depth noise is not identifiable; kept the model's")

    def stat(params: RealSenseParams, noise: bool = True) -> Statistics:
        return Statistics.of(simulate(params, clean, k), clean, noise)

    from tqdm import tqdm

    edges_identifiable = target.edge_pixels >= MIN_EDGE_PIXELS
    if not edges_identifiable:
        warnings.append(f"edge dropout is not identifiable: the scene shows {target.edge_pixels} pixels at depth "
                        f"edges (at least {MIN_EDGE_PIXELS} needed); kept at the model's {p0.edge_hole_prob:g}")
    # Every hole source starts off, so that each is switched on only as far as the real holes ask for it.
    # Discrete parameters are searched over their values, continuous ones on a square-root scale (small
    # rates and probabilities need the finer steps).
    sources = ["occlusion_dropout", "projector_shadow_dropout", "grazing_dropout", "hole_rate"]
    if edges_identifiable:
        sources.append("edge_hole_prob")
    hole_params: list[tuple[str, list | tuple[float, float]]] = [
        (name, (0.0, max(0.02, 6 * target.hole_far) if name == "hole_rate" else 1.0)) for name in sources]
    hole_params += [("projector_offset_m", [round(float(x), 3) for x in np.linspace(-0.1, 0.1, 9)]),
                    ("hole_size_px", list(range(1, 9))), ("hole_size_min_px", list(range(0, 8))),
                    ("edge_hole_size_px", list(range(1, 7)))]
    runs = 10 + HOLE_SWEEPS * sum(len(g) if isinstance(g, list) else SEARCH_ROUNDS * SEARCH_STEPS
                                 for _, g in hole_params)
    fitted = dataclasses.replace(
        p0, min_depth=min(p0.min_depth, max(0.05, target.min_valid_m * 0.98)),
        max_depth=max(p0.max_depth, target.max_valid_m * 1.02), **dict.fromkeys(sources, 0.0))
    with tqdm(total=runs, desc=f"calibrate ({len(clean)} frames)", unit="run", disable=not progress) as bar:
        def counted(params: RealSenseParams, noise: bool = True) -> Statistics:
            bar.update(1)
            return stat(params, noise)

        if target.sigma_bins:
            fitted = _fit_noise(target.sigma_bins, fitted, lambda p: counted(p).sigma_bins)
        # Coordinate search over every source of holes against all hole statistics at once: shadows,
        # occlusion and grazing dropout make holes of their own, so the speckle is fitted net of them.
        for _ in range(HOLE_SWEEPS):
            for name, grid in hole_params:
                def error(x: float, base=fitted, name=name) -> float:
                    model = counted(dataclasses.replace(base, **{name: x}), noise=False)
                    return hole_mismatch(model, target, edges_identifiable)

                if isinstance(grid, list):
                    value = grid[int(np.argmin([error(x) for x in grid]))]
                else:
                    lo, hi = grid
                    value = _search(math.sqrt(lo), math.sqrt(hi), lambda u, error=error: error(u * u)) ** 2
                fitted = dataclasses.replace(fitted, **{name: value})
        if target.sigma_bins:  # again: the holes decide which patches are whole, and so what they see
            fitted = _fit_noise(target.sigma_bins, fitted, lambda p: counted(p).sigma_bins)
        bar.n = bar.total
    if fitted.projector_shadow_dropout < MIN_SHADOW_DROPOUT:  # the offset's search then saw only noise
        fitted = dataclasses.replace(fitted, projector_offset_m=p0.projector_offset_m)
        warnings.append(f"projector offset is not identifiable: the fitted shadow dropout "
                        f"{fitted.projector_shadow_dropout:.2g} leaves no shadow; kept at the model's "
                        f"{p0.projector_offset_m:g} m")
    if target.sigma_bins and not any(b["patches"] >= MIN_BIN_PATCHES for b in target.sigma_bins):
        warnings.append(f"the depth noise is uncertain: no range bin has {MIN_BIN_PATCHES} flat 8x8 patches "
                        f"(most: {max(b['patches'] for b in target.sigma_bins)}); use more or larger frames")
    if float(fitted.depth_sigma(2.0)) < 2e-4:
        warnings.append(f"degenerate fit: depth noise {1000 * float(fitted.depth_sigma(2.0)):.3g} mm at 2 m is "
                        "below any real sensor's (a D435 about 4 mm, a Kinect v1 about 5 mm); the frames may be "
                        "smoothed, synthetic, or too few planes were found. Check the sigma(z) plot")
    if fitted.hole_rate <= 0 and target.hole_far > 0.01:
        warnings.append("degenerate fit: hole rate 0 while the frames have holes away from edges")
    fitted_stats, default_stats = stat(fitted), stat(p0)
    report = {"method": method, "target": target.summary(), "default_model": default_stats.summary(),
              "fitted_model": fitted_stats.summary(),
              "fit_error": {name: abs(getattr(fitted_stats, name) - getattr(target, name))
                            for name in ("hole_far", "hole_near", "median_hole_px")},
              "params": {name: getattr(fitted, name) for name in FITTED},
              "default_params": {name: getattr(p0, name) for name in FITTED},
              "frames_used": len(real), "edge_dropout_identifiable": edges_identifiable}
    report["sigma_by_range"] = {"real": target.sigma_bins, "default model": default_stats.sigma_bins,
                                "calibrated model": fitted_stats.sigma_bins}
    report["round_trip"] = round_trip(real, clean, k, fitted)
    missing = report["round_trip"]["invalid_ratio"]["geometry_missing"]
    if missing > GEOMETRY_MISSING_WARN:
        warnings.append(f"the twin's frames have no geometry at {100 * missing:.1f} % of the pixels where the real "
                        "frames have depth (the scan's gaps, or a different scene): hole statistics are taken "
                        "where the twin sees, and the all-pixel invalid ratios differ by about that much")
    if not report["round_trip"]["passed"]:
        warnings.append("round trip failed: the fitted model does not reproduce the real statistics ("
                        + "; ".join(report["round_trip"]["failures"]) + ")")
    report["warnings"] = warnings
    return fitted, report


def round_trip(real: list[np.ndarray], clean: list[np.ndarray], k: Cameras, params: RealSenseParams,
               seed: int = 1) -> dict:
    """The fitted model rendered on the clean frames (a seed the fit did not use) against the real frames,
    on the same unpaired statistics: sigma(z) per range bin, the invalid ratio and the median hole size."""
    twin = Statistics.of(simulate(params, clean, k, seed), clean)
    ref = Statistics.of(real, clean)
    twin_bins = {(b["from_m"], b["to_m"]): b for b in twin.sigma_bins}
    bins, failures = [], []
    for r in ref.sigma_bins:
        t = twin_bins.get((r["from_m"], r["to_m"]))
        row = {"from_m": r["from_m"], "to_m": r["to_m"], "real_patches": r["patches"], "real_sigma_m": r["sigma_m"],
               "twin_patches": t["patches"] if t else 0, "twin_sigma_m": t["sigma_m"] if t else None}
        compared = t is not None and min(r["patches"], t["patches"]) >= MIN_BIN_PATCHES
        row["ratio"] = t["sigma_m"] / r["sigma_m"] if t and r["sigma_m"] > 0 else None
        row["passed"] = (abs(row["ratio"] - 1) <= SIGMA_TOLERANCE) if compared and row["ratio"] else None
        if row["passed"] is False:
            failures.append(f"sigma at {r['from_m']:g}-{r['to_m']:g} m is {row['ratio']:.2f}x the real")
        bins.append(row)
    # Judged where the twin has geometry: a scan's gaps are not the sensor's holes (shown apart).
    invalid = {"real": ref.invalid_seen, "twin": twin.invalid_seen,
               "passed": abs(twin.invalid_seen - ref.invalid_seen) <= INVALID_TOLERANCE,
               "real_all_pixels": ref.invalid_ratio, "twin_all_pixels": twin.invalid_ratio,
               "geometry_missing": ref.geometry_missing}
    holes = {"real": ref.median_hole_px, "twin": twin.median_hole_px,
             "passed": abs(twin.median_hole_px - ref.median_hole_px) <= HOLE_SIZE_TOLERANCE_PX}
    if not invalid["passed"]:
        failures.append(f"invalid ratio {twin.invalid_seen:.3f} against {ref.invalid_seen:.3f}")
    if not holes["passed"]:
        failures.append(f"median hole {twin.median_hole_px:g} px against {ref.median_hole_px:g} px")
    compared = [b for b in bins if b["passed"] is not None]
    if not compared:
        failures.append(f"no range bin has {MIN_BIN_PATCHES} flat patches in both")
    return {"sigma_bins": bins, "invalid_ratio": invalid, "median_hole_px": holes, "failures": failures,
            "tolerances": {"sigma_relative": SIGMA_TOLERANCE, "invalid_points": 100 * INVALID_TOLERANCE,
                           "median_hole_px": HOLE_SIZE_TOLERANCE_PX, "min_bin_patches": MIN_BIN_PATCHES},
            "passed": not failures}


def load_input(path: Path, reading=None, depth_topic: str | None = None
               ) -> tuple[list[np.ndarray], list[np.ndarray] | None, list[Intrinsics], str]:
    """(real frames, the twin's clean frames or None, each frame's camera, what the reading assumed) of a
    recording (real.recordings: pairs, a bag with camera_info, or a folder of depth images read with
    `reading`)."""
    from real.recordings import read_recording

    recording = read_recording(path, reading, depth_topic).require_frames()
    first = recording.require_intrinsics()
    return recording.real, recording.twin, [c or first for c in recording.frame_intrinsics], recording.note


def write_report(out: Path, k: Cameras, report: dict) -> Path:
    """calibration.html (the real statistics against the default and the calibrated model, and the round
    trip) and calibration.json."""
    import html
    import json

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from policy.report import embedded_png, figure_png, html_table, write_page

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for name, style in (("real", "ko-"), ("default model", "s--"), ("calibrated model", "o-")):
        bins = report["sigma_by_range"][name]
        axes[0].plot([b["z_m"] for b in bins], [1000 * b["sigma_m"] for b in bins], style, label=name)
    axes[0].set(title="noise sigma(z) (plane fits)", xlabel="z (m)", ylabel="sigma (mm)", yscale="log")
    names = ["hole_far", "hole_near", "invalid_ratio"]
    x = np.arange(len(names))
    for offset, (key, label) in zip((-0.25, 0, 0.25), (("target", "real"), ("default_model", "default model"),
                                                      ("fitted_model", "calibrated model")), strict=True):
        axes[1].bar(x + offset, [report[key][n] for n in names], 0.25, label=label)
    axes[1].set_xticks(x, ["holes away from edges", "holes near edges", "all invalid"])
    axes[1].set(title="hole rates", ylabel="fraction of pixels")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    png = figure_png(fig, out / "calibration.png")
    plt.close(fig)
    rows = [{"parameter": n, "default": f"{report['default_params'][n]:.5g}",
             "calibrated": f"{report['params'][n]:.5g}"} for n in FITTED]
    stats = [{"statistic": n, "real": f"{report['target'][n]:.5g}",
              "default model": f"{report['default_model'][n]:.5g}",
              "calibrated model": f"{report['fitted_model'][n]:.5g}"}
             for n in ("hole_far", "hole_near", "invalid_ratio", "median_hole_px", "min_valid_m", "max_valid_m")]
    trip = report["round_trip"]
    verdict = "passed" if trip["passed"] else "FAILED: " + "; ".join(trip["failures"])
    reading = f"<p>{html.escape(report['reading'])}</p>" if "reading" in report else ""
    k = k if isinstance(k, Intrinsics) else k[0]
    body = (f"{reading}<p>Method: {report['method']}. {report['frames_used']} real frames at "
            f"{k.width}x{k.height}.</p>"
            f"<h2>Parameters</h2>{html_table(rows)}<h2>Statistics: real against the models</h2>{html_table(stats)}"
            f"{embedded_png(png, 'calibration')}<h2>Round trip: {verdict}</h2>"
            f"<p>The calibrated model rendered on the clean frames with a new seed, against the real frames. "
            f"Tolerances: sigma within {100 * SIGMA_TOLERANCE:g} % in bins with {MIN_BIN_PATCHES} patches in both, "
            f"invalid ratio within {100 * INVALID_TOLERANCE:g} points, median hole within "
            f"{HOLE_SIZE_TOLERANCE_PX:g} px.</p>{html_table(round_trip_rows(trip))}")
    write_text_atomic(out / "calibration.json", json.dumps(report, indent=2, default=float) + "\n")
    return write_page(out / "calibration.html", "Sensor calibration (RealSense model)", body)


def round_trip_rows(trip: dict) -> list[dict]:
    """The round trip as table rows: one per range bin, then the invalid ratio and the median hole size."""
    def verdict(passed: bool | None) -> str:
        return {True: "pass", False: "FAIL", None: "not compared"}[passed]

    rows = [{"statistic": f"sigma {b['from_m']:g}-{b['to_m']:g} m (mm)", "real": f"{1000 * b['real_sigma_m']:.3g}",
             "twin": f"{1000 * b['twin_sigma_m']:.3g}" if b["twin_sigma_m"] is not None else "-",
             "patches real / twin": f"{b['real_patches']} / {b['twin_patches']}",
             "result": verdict(b["passed"])} for b in trip["sigma_bins"]]
    for key, label, fmt in (("invalid_ratio", "invalid ratio where the twin has geometry", ".3f"),
                            ("median_hole_px", "median hole (px)", "g")):
        rows.append({"statistic": label, "real": format(trip[key]["real"], fmt),
                     "twin": format(trip[key]["twin"], fmt), "patches real / twin": "",
                     "result": verdict(trip[key]["passed"])})
    inv = trip["invalid_ratio"]
    rows.append({"statistic": "invalid ratio, all pixels", "real": f"{inv['real_all_pixels']:.3f}",
                 "twin": f"{inv['twin_all_pixels']:.3f}", "patches real / twin": "",
                 "result": f"shown ({100 * inv['geometry_missing']:.1f} % of pixels: depth the twin lacks)"})
    return rows
