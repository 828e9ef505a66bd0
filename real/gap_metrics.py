"""Real-vs-twin depth gap metrics: paired (a real frame and the twin's at the same pose) and unpaired
(statistics of one stream, comparable across streams with no pose at all).

Depth is float32 metres with 0 for invalid, as everywhere in tracktwin. In paired metrics the real
frame is the reference: AbsRel = mean(|twin - real| / real) over pixels valid in both, and so on.
Everything is vectorised numpy, so a 128x160 pair takes well under a millisecond.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import cv2
import numpy as np

RANGE_EDGES = np.arange(0.0, 10.5, 1.0)
"""Range bins (m) for error-versus-range and sigma(z)."""
HIST_EDGES = np.arange(0.0, 10.05, 0.05)
"""Depth histogram bins (m) for the Wasserstein distance."""
EDGE_JUMP = 0.1
"""A relative depth jump above this between neighbours is a depth edge."""
FLYING_TOLERANCE = 0.05
"""A real pixel at an edge more than this (relative) from the twin, between the surfaces, is flying."""


def depth_edges(depth: np.ndarray, jump: float = EDGE_JUMP, width: int = 1) -> np.ndarray:
    """Pixels next to a relative depth jump (or beside an invalid pixel), dilated by `width`."""
    d = depth.astype(np.float32)
    edge = np.zeros(d.shape, bool)
    for a, b, sl_a, sl_b in ((d[:, 1:], d[:, :-1], np.s_[:, 1:], np.s_[:, :-1]),
                             (d[1:, :], d[:-1, :], np.s_[1:, :], np.s_[:-1, :])):
        both = (a > 0) & (b > 0)
        step = both & (np.abs(a - b) > jump * np.minimum(a, b))
        edge[sl_a] |= step
        edge[sl_b] |= step
    if width > 0:
        edge = cv2.dilate(edge.astype(np.uint8), np.ones((2 * width + 1, 2 * width + 1), np.uint8)) > 0
    return edge


@dataclass
class PairMetrics:
    """One frame's paired metrics (NaN where undefined, e.g. no pixel valid in both)."""

    abs_rel: float
    """mean |twin - real| / real."""
    sq_rel: float
    """mean (twin - real)^2 / real."""
    rmse: float
    """sqrt mean (twin - real)^2 (m)."""
    mae: float
    """mean |twin - real| (m)."""
    delta1: float
    """Fraction with max(twin/real, real/twin) < 1.25."""
    delta2: float
    """... < 1.25^2."""
    delta3: float
    """... < 1.25^3."""
    bias: float
    """mean (twin - real) (m): positive = the twin sees farther."""
    valid_real: float
    """Fraction of real pixels valid (of those not excluded)."""
    valid_twin: float
    """Fraction of twin pixels valid."""
    valid_ratio_diff: float
    """valid_twin - valid_real."""
    invalid_iou: float
    """IoU of the two invalid masks (1 when both have no holes)."""
    flying_rate: float
    """Fraction of the real pixels at depth edges that float between the surfaces."""
    both_valid: int
    """Pixels valid in both."""


def pair_metrics(real: np.ndarray, twin: np.ndarray, exclude: np.ndarray | None = None) -> PairMetrics:
    """Paired metrics of one frame; `exclude` (bool) removes pixels (e.g. a person) from all of them."""
    if real.shape != twin.shape:
        raise ValueError(f"real and twin depth differ in size: {real.shape} vs {twin.shape}")
    keep = np.ones(real.shape, bool) if exclude is None else ~exclude
    vr, vt = (real > 0) & keep, (twin > 0) & keep
    both = vr & vt
    n_keep = max(int(keep.sum()), 1)
    r, t = real[both].astype(np.float64), twin[both].astype(np.float64)
    nan = float("nan")
    if r.size:
        diff = t - r
        ratio = np.maximum(t / r, r / t)
        abs_rel, sq_rel = float(np.mean(np.abs(diff) / r)), float(np.mean(diff * diff / r))
        rmse, mae, bias = float(np.sqrt(np.mean(diff * diff))), float(np.mean(np.abs(diff))), float(np.mean(diff))
        deltas = [float(np.mean(ratio < 1.25 ** k)) for k in (1, 2, 3)]
    else:
        abs_rel = sq_rel = rmse = mae = bias = nan
        deltas = [nan] * 3
    ir, it = ~vr & keep, ~vt & keep
    union = int((ir | it).sum())
    iou = 1.0 if union == 0 else float((ir & it).sum() / union)
    edges = depth_edges(twin) & vr & keep
    if edges.any():
        lo = cv2.erode(np.where(twin > 0, twin, np.float32(1e9)).astype(np.float32), np.ones((3, 3), np.uint8))
        hi = cv2.dilate(twin.astype(np.float32), np.ones((3, 3), np.uint8))
        e_real, e_twin = real[edges], twin[edges]
        far = np.abs(e_real - e_twin) > FLYING_TOLERANCE * np.maximum(e_twin, 1e-3)
        between = (e_real > lo[edges]) & (e_real < hi[edges])
        flying = float(np.mean(far & between))
    else:
        flying = nan
    valid_real, valid_twin = float(vr.sum() / n_keep), float(vt.sum() / n_keep)
    return PairMetrics(abs_rel, sq_rel, rmse, mae, *deltas, bias, valid_real, valid_twin, valid_twin - valid_real,
                       iou, flying, int(both.sum()))


@dataclass
class GapAccumulator:
    """Sums over many pairs: per-frame metrics, error versus range, and the signed bias map."""

    frames: list[PairMetrics] = field(default_factory=list)
    """Every frame's metrics, in order."""
    range_abs: np.ndarray = field(default_factory=lambda: np.zeros(len(RANGE_EDGES) - 1))
    """Sum of |twin - real| per real-range bin."""
    range_signed: np.ndarray = field(default_factory=lambda: np.zeros(len(RANGE_EDGES) - 1))
    """Sum of (twin - real) per bin."""
    range_count: np.ndarray = field(default_factory=lambda: np.zeros(len(RANGE_EDGES) - 1))
    """Pixels per bin."""
    bias_sum: np.ndarray | None = None
    """Per-pixel sum of (twin - real) where both are valid."""
    bias_count: np.ndarray | None = None
    """Per-pixel count."""

    def add(self, real: np.ndarray, twin: np.ndarray, exclude: np.ndarray | None = None) -> PairMetrics:
        m = pair_metrics(real, twin, exclude)
        self.frames.append(m)
        both = (real > 0) & (twin > 0)
        if exclude is not None:
            both &= ~exclude
        diff = (twin - real).astype(np.float64)
        idx = np.digitize(real[both], RANGE_EDGES) - 1
        ok = (idx >= 0) & (idx < len(self.range_count))
        np.add.at(self.range_abs, idx[ok], np.abs(diff[both][ok]))
        np.add.at(self.range_signed, idx[ok], diff[both][ok])
        np.add.at(self.range_count, idx[ok], 1)
        if self.bias_sum is None or self.bias_sum.shape != real.shape:
            self.bias_sum, self.bias_count = np.zeros(real.shape), np.zeros(real.shape)
        self.bias_sum[both] += diff[both]
        self.bias_count[both] += 1
        return m

    def bias_map(self) -> np.ndarray:
        """Mean signed error per pixel (m), NaN where never valid in both."""
        if self.bias_sum is None:
            return np.zeros((0, 0))
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.bias_count > 0, self.bias_sum / np.maximum(self.bias_count, 1), np.nan)

    def error_by_range(self) -> list[dict]:
        out = []
        for i, n in enumerate(self.range_count):
            if n:
                out.append({"from_m": float(RANGE_EDGES[i]), "to_m": float(RANGE_EDGES[i + 1]), "pixels": int(n),
                            "mae_m": float(self.range_abs[i] / n), "bias_m": float(self.range_signed[i] / n)})
        return out

    def summary(self) -> dict:
        """Mean over frames of every metric (NaN frames skipped), and the frame count."""
        out: dict = {"frames": len(self.frames)}
        if not self.frames:
            return out
        for name in PairMetrics.__dataclass_fields__:
            values = np.array([getattr(f, name) for f in self.frames], float)
            values = values[np.isfinite(values)]
            out[name] = float(values.mean()) if values.size else float("nan")
        return out


# --- unpaired statistics -------------------------------------------------------------------------
def depth_histogram(frames: list[np.ndarray]) -> np.ndarray:
    """Normalised histogram of valid depth over HIST_EDGES."""
    h = np.zeros(len(HIST_EDGES) - 1)
    for d in frames:
        h += np.histogram(d[d > 0], HIST_EDGES)[0]
    return h / max(h.sum(), 1)


def wasserstein(hist_a: np.ndarray, hist_b: np.ndarray) -> float:
    """Earth mover's distance (m) between two histograms on HIST_EDGES."""
    width = HIST_EDGES[1] - HIST_EDGES[0]
    return float(np.abs(np.cumsum(hist_a) - np.cumsum(hist_b)).sum() * width)


def _patch_design(size: int) -> np.ndarray:
    v, u = np.mgrid[0:size, 0:size]
    return np.stack([np.ones(size * size), u.ravel(), v.ravel()], axis=1).astype(np.float64)


def plane_fit_noise(depth: np.ndarray, patch: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """(z, sigma_z) of every fully valid patch: inverse depth of a plane is linear in (u, v), so each
    patch's 1/z is fitted by least squares and its residual spread, times z^2, is the depth noise."""
    h, w = (depth.shape[0] // patch) * patch, (depth.shape[1] // patch) * patch
    tiles = depth[:h, :w].reshape(h // patch, patch, w // patch, patch).transpose(0, 2, 1, 3)
    tiles = tiles.reshape(-1, patch * patch).astype(np.float64)
    full = (tiles > 0).all(axis=1)
    tiles = tiles[full]
    if not len(tiles):
        return np.zeros(0), np.zeros(0)
    inv = 1.0 / tiles
    a = _patch_design(patch)
    residual = inv - inv @ np.linalg.pinv(a).T @ a.T
    dof = patch * patch - 3
    z = tiles.mean(axis=1)
    sigma = np.sqrt((residual ** 2).sum(axis=1) / dof) * z ** 2
    return z, sigma


def sigma_by_range(frames: list[np.ndarray], patch: int = 8, edges: np.ndarray = RANGE_EDGES) -> list[dict]:
    """Noise sigma(z) per range bin: the median over the flat patches in the bin (corners and edges are a
    minority and the median ignores them)."""
    zs, sigmas = [], []
    for d in frames:
        z, s = plane_fit_noise(d, patch)
        zs.append(z)
        sigmas.append(s)
    z, s = np.concatenate(zs) if zs else np.zeros(0), np.concatenate(sigmas) if sigmas else np.zeros(0)
    out = []
    for lo, hi in itertools.pairwise(edges):
        sel = (z >= lo) & (z < hi)
        if sel.sum() >= 5:
            out.append({"from_m": float(lo), "to_m": float(hi), "patches": int(sel.sum()),
                        "z_m": float(np.median(z[sel])), "sigma_m": float(np.median(s[sel]))})
    return out


def fit_quadratic_noise(bins: list[dict]) -> tuple[float, float]:
    """(a, b) of sigma = a + b z^2 fitted to sigma(z) bins (least squares, weighted by patches)."""
    if len(bins) < 2:
        return float("nan"), float("nan")
    z = np.array([b["z_m"] for b in bins])
    s = np.array([b["sigma_m"] for b in bins])
    wts = np.sqrt([b["patches"] for b in bins])
    a_mat = np.stack([np.ones_like(z), z ** 2], axis=1) * wts[:, None]
    (a, b), *_ = np.linalg.lstsq(a_mat, s * wts, rcond=None)
    return float(a), float(b)


def hole_sizes(frames: list[np.ndarray]) -> np.ndarray:
    """The pixel count of every hole (8-connected region of invalid depth) in the frames."""
    sizes = [cv2.connectedComponentsWithStats((d <= 0).astype(np.uint8), connectivity=8)[2][1:, cv2.CC_STAT_AREA]
             for d in frames]
    return np.concatenate(sizes) if sizes else np.zeros(0)


def invalid_ratio(frames: list[np.ndarray]) -> float:
    """The share of the frames' pixels without depth."""
    return float(sum(int((d <= 0).sum()) for d in frames) / max(sum(d.size for d in frames), 1))


def hole_statistics(frames: list[np.ndarray], edge_width: int = 2) -> dict:
    """Hole (connected invalid region) sizes, and the hole rate near depth edges against away from them."""
    near_holes, near_total, far_holes, far_total = 0, 0, 0, 0
    for d in frames:
        invalid = d <= 0
        near = depth_edges(d, width=edge_width)
        near_holes += int((invalid & near).sum())
        near_total += int(near.sum())
        far_holes += int((invalid & ~near).sum())
        far_total += int((~near).sum())
    sizes_arr = hole_sizes(frames)
    bins = [1, 4, 16, 64, 256, 1024, 4096, 1 << 30]
    return {"holes": int(sizes_arr.size), "hole_rate": invalid_ratio(frames),
            "size_histogram": {(f"{lo}-{hi - 1}" if hi < bins[-1] else f"{lo}+"):
                               int(((sizes_arr >= lo) & (sizes_arr < hi)).sum())
                               for lo, hi in itertools.pairwise(bins)},
            "median_size_px": float(np.median(sizes_arr)) if sizes_arr.size else 0.0,
            "hole_rate_near_edges": near_holes / max(near_total, 1),
            "hole_rate_away_from_edges": far_holes / max(far_total, 1)}


def spread_indices(n: int, most: int) -> list[int]:
    """At most `most` indices of n items, spread evenly from the first to the last (all when n <= most)."""
    if n <= most:
        return list(range(n))
    return sorted({round(i * (n - 1) / (most - 1)) for i in range(most)}) if most > 1 else [0]


def temporal_noise(frames: list[np.ndarray], edges: np.ndarray = RANGE_EDGES,
                   max_median_change: float = 0.01) -> list[dict]:
    """Per-range sigma from consecutive frames of a still camera (pairs whose median change is small; empty
    when the camera never stood still).

    Quantisation-aware: real sensors report depth in steps (Kinect v1: several mm at 2 m), so most
    frame-to-frame differences are exactly 0 and a median-based spread reads 0. Instead the RMS of the
    differences (trimmed at their 99th percentile, against edge flicker) gives var(d_t - d_t-1) = 2 sigma^2 +
    2 q^2 / 12 for a step q, which is taken out (Sheppard's correction); q is the smallest step the
    differences show. Each bin reports sigma, q and the pixels used."""
    diffs, depths = [], []
    for a, b in itertools.pairwise(frames):
        both = (a > 0) & (b > 0)
        if not both.any():
            continue
        d = (b[both] - a[both]).astype(np.float64)
        if abs(np.median(d)) > max_median_change or np.median(np.abs(d)) > 5 * max_median_change:
            continue
        diffs.append(d)
        depths.append(a[both])
    if not diffs:
        return []
    d, z = np.concatenate(diffs), np.concatenate(depths)
    out = []
    for lo, hi in itertools.pairwise(edges):
        sel = (z >= lo) & (z < hi)
        if sel.sum() < 50:
            continue
        x = d[sel] - np.median(d[sel])
        x = x[np.abs(x) <= np.percentile(np.abs(x), 99)]
        step = quantisation_step(d[sel])
        variance = float(np.mean(x ** 2)) / 2 - step ** 2 / 12
        out.append({"from_m": float(lo), "to_m": float(hi), "pixels": int(sel.sum()), "step_m": step,
                    "sigma_m": float(np.sqrt(max(variance, 0.0)))})
    return out


def quantisation_step(differences: np.ndarray, resolution: float = 1e-5) -> float:
    """The smallest non-zero |difference| that recurs (at least 1 % of the non-zero ones): the sensor's depth
    step; 0 for unquantised data (no value recurs)."""
    nonzero = np.round(np.abs(differences[np.abs(differences) > resolution]) / resolution).astype(np.int64)
    if nonzero.size == 0:
        return 0.0
    values, counts = np.unique(nonzero, return_counts=True)
    recurring = values[counts >= max(2, 0.01 * nonzero.size)]
    return float(recurring.min() * resolution) if recurring.size else 0.0


def unpaired_statistics(frames: list[np.ndarray]) -> dict:
    """Everything computable from one stream alone."""
    return {"frames": len(frames), "histogram": depth_histogram(frames).tolist(),
            "sigma_by_range": sigma_by_range(frames), "holes": hole_statistics(frames),
            "temporal_noise": temporal_noise(frames)}
