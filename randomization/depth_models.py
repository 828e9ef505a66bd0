"""Depth sensor models, pure numpy/OpenCV: turn the twin's exact depth into what a real sensor reports.

- ``clean``: exact depth, range limits only (for ablations).
- ``realsense``: a parametric RealSense D4xx active-stereo model in the disparity domain.
- ``kinect``: Kinect v1 structured light, axial noise after Nguyen et al. (2012).

Every model maps a DepthFrame (metres, 0 = invalid) to a new depth image using only the generator it is
given, so one seed gives one noise sequence. Image x points right, as in the optical frame.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from randomization.params import Uniform, apply
from scenes.contract import D435_MAX_DEPTH_M, Intrinsics


@dataclass(frozen=True)
class DepthFrame:
    """One exact depth image and what a sensor model may use besides it."""

    depth: np.ndarray
    """(H, W) float32 metres along the optical axis, 0 = invalid."""
    intrinsics: Intrinsics
    """The camera at this resolution."""
    segmentation: np.ndarray | None = None
    """(H, W) int entity ids, for per-object reflectivity."""
    reflectivity: Mapping[int, float] = field(default_factory=dict)
    """Infrared reflectivity in [0, 1] per entity id; missing ids count as `default_reflectivity`."""
    default_reflectivity: float = 0.6
    """Reflectivity of surfaces not in `reflectivity`."""

    @property
    def fx(self) -> float:
        """Focal length x (px) at this resolution."""
        return self.intrinsics.fx

    @property
    def fy(self) -> float:
        """Focal length y (px) at this resolution."""
        return self.intrinsics.fy


# --- geometry helpers ------------------------------------------------------------------------------

@lru_cache(maxsize=8)
def _rays(h: int, w: int, fx: float, fy: float, cx: float, cy: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalised image coordinates (r_x row, r_y column) and |r| of the rays r = (r_x, r_y, 1)."""
    rx = ((np.arange(w, dtype=np.float32) - cx) / fx)[None, :]
    ry = ((np.arange(h, dtype=np.float32) - cy) / fy)[:, None]
    return rx, ry, np.sqrt(rx * rx + ry * ry + 1.0)


def incidence_cosine(frame: DepthFrame) -> np.ndarray:
    """|cos| of the angle between each pixel's viewing ray and its surface normal; 1 = head-on.

    With P = z r, r = ((u - cx)/fx, (v - cy)/fy, 1), the normal dP/du x dP/dv is proportional to
    n = (-fx z_u, -fy z_v, fx z_u r_x + fy z_v r_y + z) and n . r = z, so cos = z / (|n| |r|).
    This closed form avoids building 3-D point and normal images (about 20x faster).
    """
    z = frame.depth.astype(np.float32, copy=False)
    k = frame.intrinsics
    rx, ry, norm_r = _rays(*z.shape, float(k.fx), float(k.fy), float(k.cx), float(k.cy))
    # Central differences (ksize=1 Sobel gives z[x+1] - z[x-1]), in C rather than np.gradient.
    zu = cv2.Sobel(z, cv2.CV_32F, 1, 0, ksize=1, scale=0.5 * frame.fx, borderType=cv2.BORDER_REPLICATE)
    zv = cv2.Sobel(z, cv2.CV_32F, 0, 1, ksize=1, scale=0.5 * frame.fy, borderType=cv2.BORDER_REPLICATE)
    nz = zu * rx + zv * ry + z
    norm_n = np.sqrt(zu * zu + zv * zv + nz * nz)
    return np.divide(np.abs(z), norm_n * norm_r, out=np.zeros_like(z), where=norm_n > 0)


def occluded_from(depth: np.ndarray, fx: float, offset_m: float) -> np.ndarray:
    """Pixels of this view that a second viewpoint `offset_m` along image x cannot see.

    A pixel u with disparity d(u) = fx * |offset| / z lands at u - d(u) in the other view (offset > 0);
    it is hidden when some pixel v > u lands at or left of it: d(v) - v >= d(u) - u. So one running
    maximum of d(v) - v per row, taken from the far side, answers every pixel at once.
    """
    if offset_m == 0:
        return np.zeros(depth.shape, bool)
    valid = depth > 0
    disp = np.divide(fx * abs(offset_m), depth, out=np.zeros(depth.shape, np.float32), where=valid)
    cols = np.arange(depth.shape[1], dtype=np.float32)
    # Work in the direction the occluders lie, on a contiguous copy (a reversed view is slow to scan).
    key = np.ascontiguousarray((disp - cols)[:, ::-1]) if offset_m > 0 else disp + cols
    running = np.maximum.accumulate(key, axis=1)
    hidden = np.zeros(depth.shape, bool)
    hidden[:, 1:] = running[:, :-1] >= key[:, 1:]
    if offset_m > 0:
        hidden = hidden[:, ::-1]
    return hidden & valid


def depth_edges(depth: np.ndarray, relative_jump: float) -> np.ndarray:
    """Valid pixels beside a depth discontinuity: where the second difference of depth (along x or y)
    exceeds `relative_jump` of the depth. A steep but continuous surface (a floor far ahead) changes
    depth quickly yet smoothly, so its second difference stays small and it is not an edge."""
    z = depth.astype(np.float32)
    kx = np.array([[1.0, -2.0, 1.0]], np.float32)
    d2x = cv2.filter2D(z, -1, kx, borderType=cv2.BORDER_REPLICATE)
    d2y = cv2.filter2D(z, -1, kx.T, borderType=cv2.BORDER_REPLICATE)
    jump = (np.maximum(np.abs(d2x), np.abs(d2y)) > relative_jump * np.maximum(z, 1e-3)).astype(np.uint8)
    return (z > 0) & (cv2.dilate(jump, np.ones((3, 3), np.uint8)) > 0)


def reflectivity_map(frame: DepthFrame) -> np.ndarray:
    """Per-pixel infrared reflectivity from the segmentation and the per-entity table."""
    if frame.segmentation is None or not frame.reflectivity:
        return np.full(frame.depth.shape, frame.default_reflectivity, np.float32)
    ids = np.asarray(list(frame.reflectivity.keys()), dtype=np.int64)
    vals = np.asarray(list(frame.reflectivity.values()), dtype=np.float32)
    lut = np.full(max(int(ids.max()), int(frame.segmentation.max())) + 1, frame.default_reflectivity, np.float32)
    lut[ids] = vals
    return lut[frame.segmentation]


def _coarse_grid(shape: tuple[int, int], correlation_px: float) -> tuple[int, int]:
    h, w = shape
    return max(2, int(np.ceil(h / correlation_px)) + 1), max(2, int(np.ceil(w / correlation_px)) + 1)


@lru_cache(maxsize=16)
def _field_gain(shape: tuple[int, int], correlation_px: float) -> float:
    """1 / the standard deviation bicubic upsampling leaves; measured once on a fixed sample."""
    gh, gw = _coarse_grid(shape, correlation_px)
    sample = np.random.default_rng(0).standard_normal((64, gh, gw)).astype(np.float32)
    fine = np.stack([cv2.resize(c, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC) for c in sample])
    return 1.0 / max(float(fine.std()), 1e-6)


def correlated_field(shape: tuple[int, int], correlation_px: float, rng: np.random.Generator) -> np.ndarray:
    """Zero-mean, unit-variance noise whose correlation length is about `correlation_px` pixels."""
    coarse = rng.standard_normal(_coarse_grid(shape, correlation_px), dtype=np.float32)
    fine = cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)
    fine *= _field_gain(shape, correlation_px)
    return fine


def _bernoulli(mask: np.ndarray, prob: float | np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Each True pixel of `mask` stays True with probability `prob` (scalar or per pixel).

    Draws only for the masked pixels: far cheaper than a full-frame draw when few pixels qualify.
    """
    idx = np.flatnonzero(mask)
    out = np.zeros(mask.shape, bool)
    if idx.size:
        p = prob if np.isscalar(prob) else np.asarray(prob).ravel()[idx]
        out.ravel()[idx[rng.random(idx.size, dtype=np.float32) < p]] = True
    return out


def _speckle_holes(shape: tuple[int, int], rate: float, size_px: int, rng: np.random.Generator,
                   min_size_px: int = 0) -> np.ndarray:
    """Round holes grown from seeds at `rate` per pixel: of diameter `size_px`, or, with `min_size_px` > 0,
    of diameters drawn uniformly from min_size_px to size_px."""
    draw = rng.random(shape, dtype=np.float32)
    seeds = draw < rate
    if min_size_px <= 0 or min_size_px >= size_px or not seeds.any():
        sizes = {size_px: seeds}
    else:  # a seed's own draw, rescaled to [0, 1), picks its diameter: no second draw
        n = size_px - min_size_px + 1
        pick = np.full(shape, -1, np.int32)
        pick[seeds] = np.minimum((draw[seeds] / rate * n).astype(np.int32), n - 1)
        sizes = {min_size_px + i: pick == i for i in range(n)}
    out = np.zeros(shape, np.uint8)
    for size, mask in sizes.items():
        m = mask.astype(np.uint8)
        if size > 1:
            m = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size)))
        out |= m
    return out.astype(bool)


def _edge_holes(edges: np.ndarray, prob: float, size_px: int, rng: np.random.Generator) -> np.ndarray:
    """Edge pixels lost, each with probability `prob`: alone (size 1) or in clumps, discs of `size_px` grown
    from seeds on the edge. A pixel is lost when a seed falls on any of the A edge pixels of its disc, so
    seeds are drawn at 1 - (1 - prob)^(1/A), with A the mean count over the edge pixels."""
    if size_px <= 1 or prob <= 0 or not edges.any():
        return _bernoulli(edges, prob, rng)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size_px, size_px))
    reach = cv2.filter2D(edges.astype(np.float32), -1, disc.astype(np.float32), borderType=cv2.BORDER_CONSTANT)
    area = max(float(reach[edges].mean()), 1.0)
    seeds = _bernoulli(edges, 1.0 - (1.0 - min(prob, 1.0 - 1e-9)) ** (1.0 / area), rng).astype(np.uint8)
    return (cv2.dilate(seeds, disc) > 0) & edges


def _flying_pixels(z: np.ndarray, edges: np.ndarray, prob: float, rng: np.random.Generator) -> np.ndarray:
    """Edge pixels that take a depth between foreground and background (mixed returns)."""
    fly = _bernoulli(edges, prob, rng)
    if not fly.any():
        return z
    big = cv2.dilate(z, np.ones((3, 3), np.uint8))
    small = cv2.erode(np.where(z > 0, z, big), np.ones((3, 3), np.uint8))
    mix = 0.2 + 0.6 * rng.random(int(fly.sum()), dtype=np.float32)
    out = z.copy()
    out[fly] = small[fly] + mix * (big[fly] - small[fly])
    return out


def _limit_range(z: np.ndarray, lo: float, hi: float) -> np.ndarray:
    z[(z < lo) | (z > hi) | ~np.isfinite(z)] = 0.0
    return z


# --- models ------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class CleanParams:
    """The clean model: exact depth within range."""

    min_depth: float = 0.2
    """Nearer returns are invalid (m)."""
    max_depth: float = D435_MAX_DEPTH_M
    """Farther returns are invalid (m)."""


class CleanModel:
    """Exact depth, range limits only."""

    name = "clean"
    params_type = CleanParams
    default_ranges: Mapping[str, Uniform] = {}

    def __init__(self, params: CleanParams | None = None):
        self.params = params or CleanParams()

    def apply(self, frame: DepthFrame, rng: np.random.Generator) -> np.ndarray:
        return _limit_range(frame.depth.astype(np.float32, copy=True), self.params.min_depth, self.params.max_depth)


@dataclass(frozen=True)
class RealSenseParams:
    """RealSense D4xx depth (defaults: a D435 at 848x480); disparity-domain quantities refer to that size."""

    baseline_m: float = 0.050
    """Distance between the left and right IR imagers (m); depth is in the left imager's frame."""
    reference_focal_px: float = 430.0
    """Focal length (px) the disparity parameters refer to (D435 depth at 848x480)."""
    disparity_sigma_px: float = 0.08
    """Per-frame, per-pixel subpixel matching noise (px RMS); depth sigma = z^2 * this / (f * B)."""
    correlated_sigma_px: float = 0.03
    """Spatially correlated disparity noise (px RMS), redrawn every frame."""
    correlation_px: float = 12.0
    """Correlation length of that noise (px at the reference size)."""
    subpixel_step_px: float = 1.0 / 32.0
    """Disparity quantisation step (px); an assumed 5 fractional bits."""
    depth_sigma_floor_m: float = 0.0
    """Per-pixel depth noise that does not grow with range (m RMS): 0 for stereo; what a calibration on a
    time-of-flight sensor's frames needs, whose noise is nearly flat in range."""
    depth_sigma_relative: float = 0.0
    """Per-pixel depth noise proportional to range (fraction of z, RMS); 0 for stereo."""
    min_depth: float = 0.2
    """Nearer returns are invalid (m); about a D435's MinZ at 848x480."""
    max_depth: float = D435_MAX_DEPTH_M
    """Farther returns are invalid (m)."""
    edge_relative_jump: float = 0.05
    """A depth step larger than this fraction of the depth is a discontinuity."""
    edge_hole_prob: float = 0.5
    """Probability that a pixel at a discontinuity is invalid."""
    edge_hole_size_px: int = 1
    """Edge holes come in clumps of about this many pixels along the edge (px at the reference size; 1 =
    each pixel alone). Real sensors lose whole stretches of an edge."""
    flying_pixel_prob: float = 0.3
    """Probability that a remaining discontinuity pixel takes a mixed foreground/background depth."""
    hole_rate: float = 0.002
    """Rate of random hole seeds per pixel (texture-less patches, specular glints)."""
    hole_size_px: int = 3
    """Diameter of those holes (px at the reference size; at least 1 px at any size)..."""
    hole_size_min_px: int = 0
    """...or, when this is above 0, the largest of diameters drawn uniformly from this one up (real speckle
    ranges from single pixels to patches)."""
    occlusion_dropout: float = 1.0
    """Probability that a pixel the right imager cannot see is invalid: 1 for stereo, near 0 when a
    calibration fits the model to a sensor with one imager (time of flight)."""
    projector_offset_m: float = 0.025
    """Projector position along x from the left imager (m); its shadow has no dot pattern."""
    projector_shadow_dropout: float = 0.6
    """Probability that a pixel in the projector's shadow is invalid."""
    dark_reflectivity: float = 0.15
    """Below this IR reflectivity, dropout rises linearly to `dark_dropout` at reflectivity 0."""
    dark_dropout: float = 0.9
    """Dropout probability on a perfectly black surface."""
    grazing_angle_deg: float = 80.0
    """Surfaces seen more obliquely than this (from the normal) lose returns..."""
    grazing_dropout: float = 0.3
    """...with this probability."""

    def depth_sigma(self, z: np.ndarray | float) -> np.ndarray | float:
        """Expected depth noise (m) at depth z from the per-frame, correlated and quantisation terms."""
        var = self.disparity_sigma_px ** 2 + self.correlated_sigma_px ** 2 + self.subpixel_step_px ** 2 / 12
        stereo = np.square(z) * np.sqrt(var) / (self.reference_focal_px * self.baseline_m)
        return np.sqrt(stereo ** 2 + self.depth_sigma_floor_m ** 2 + (self.depth_sigma_relative * np.asarray(z)) ** 2)


REALSENSE_RANGES: Mapping[str, Uniform] = {
    "disparity_sigma_px": Uniform(0.05, 0.15),
    "correlated_sigma_px": Uniform(0.0, 0.06),
    "hole_rate": Uniform(0.0, 0.008),
    "edge_hole_prob": Uniform(0.3, 0.8),
    "flying_pixel_prob": Uniform(0.1, 0.5),
    "projector_shadow_dropout": Uniform(0.3, 0.9),
    "dark_reflectivity": Uniform(0.08, 0.25),
    "grazing_angle_deg": Uniform(75.0, 85.0),
    "grazing_dropout": Uniform(0.1, 0.6),
}


class RealSenseModel:
    """Parametric D4xx active stereo: noise, quantisation and dropouts in the disparity domain."""

    name = "realsense"
    params_type = RealSenseParams
    default_ranges = REALSENSE_RANGES

    def __init__(self, params: RealSenseParams | None = None):
        self.params = params or RealSenseParams()

    def apply(self, frame: DepthFrame, rng: np.random.Generator) -> np.ndarray:
        """The RealSense model's depth for one exact frame (m, 0 = invalid)."""
        p = self.params
        z = frame.depth.astype(np.float32, copy=False)
        valid = z > 0
        scale = frame.fx / p.reference_focal_px  # disparity parameters are given at the reference size
        fb = np.float32(frame.fx * p.baseline_m)
        # In-place arithmetic on float32 buffers: this runs on every training frame.
        disp = np.divide(fb, z, out=np.zeros(z.shape, np.float32), where=valid)
        noisy = rng.standard_normal(z.shape, dtype=np.float32)
        noisy *= p.disparity_sigma_px * scale
        if p.correlated_sigma_px > 0:
            noisy += correlated_field(z.shape, p.correlation_px * scale, rng) * (p.correlated_sigma_px * scale)
        noisy += disp
        step = np.float32(p.subpixel_step_px * scale)
        noisy /= step
        np.rint(noisy, out=noisy)
        noisy *= step
        out = np.divide(fb, noisy, out=np.zeros(z.shape, np.float32), where=valid & (noisy > 0))
        if p.depth_sigma_floor_m > 0 or p.depth_sigma_relative > 0:  # drawn only when used: seeds stay stable
            sigma = np.sqrt(p.depth_sigma_floor_m ** 2 + np.square(p.depth_sigma_relative * z, dtype=np.float32))
            out += np.where(out > 0, rng.standard_normal(z.shape, dtype=np.float32) * sigma, 0).astype(np.float32)

        drop = occluded_from(z, frame.fx, p.baseline_m)  # the right imager cannot see these
        if p.occlusion_dropout < 1:  # no draw at the default: seeds stay stable
            drop = _bernoulli(drop, p.occlusion_dropout, rng)
        shadow = occluded_from(z, frame.fx, p.projector_offset_m)
        drop |= _bernoulli(shadow, p.projector_shadow_dropout, rng)
        if frame.segmentation is not None or frame.default_reflectivity < p.dark_reflectivity:
            refl = reflectivity_map(frame)
            dark = valid & (refl < p.dark_reflectivity)
            drop |= _bernoulli(dark, (1.0 - refl / max(p.dark_reflectivity, 1e-6)) * p.dark_dropout, rng)
        edges = depth_edges(frame.depth, p.edge_relative_jump)
        # A discontinuity is not a grazing surface: the edge terms handle it.
        grazing = valid & ~edges & (incidence_cosine(frame) < np.cos(np.radians(p.grazing_angle_deg)))
        drop |= _bernoulli(grazing, p.grazing_dropout, rng)
        drop |= _speckle_holes(z.shape, p.hole_rate, max(1, round(p.hole_size_px * scale)), rng,
                               round(p.hole_size_min_px * scale) if p.hole_size_min_px > 0 else 0)
        # Clumps only when asked for: at size 1 the per-pixel draw stays, at any resolution.
        clump = max(1, round(p.edge_hole_size_px * scale)) if p.edge_hole_size_px > 1 else 1
        drop |= _edge_holes(edges, p.edge_hole_prob, clump, rng)
        out = _flying_pixels(out, edges & ~drop, p.flying_pixel_prob, rng)
        out[drop] = 0.0
        return _limit_range(out, p.min_depth, p.max_depth)


@dataclass(frozen=True)
class KinectParams:
    """Kinect v1 structured light (Nguyen, Izadi, Lovell 2012)."""

    sigma_a: float = 0.0012
    """Axial noise constant term (m): sigma_z = a + b (z - z0)^2."""
    sigma_b: float = 0.0019
    """Axial noise quadratic term (m^-1)."""
    sigma_z0: float = 0.4
    """Depth of least noise (m)."""
    min_depth: float = 0.5
    """Nearer returns are invalid (m)."""
    max_depth: float = 4.5
    """Farther returns are invalid (m)."""
    projector_offset_m: float = -0.075
    """Projector position along image x from the IR camera (m); its shadow is invalid."""
    edge_relative_jump: float = 0.05
    """A depth step larger than this fraction of the depth is a discontinuity."""
    edge_hole_prob: float = 0.6
    """Probability that a pixel at a discontinuity is invalid."""
    hole_rate: float = 0.001
    """Rate of random hole seeds per pixel."""
    hole_size_px: int = 3
    """Diameter of those holes (px)."""

    def depth_sigma(self, z: np.ndarray | float) -> np.ndarray | float:
        return self.sigma_a + self.sigma_b * np.square(np.asarray(z) - self.sigma_z0)


KINECT_RANGES: Mapping[str, Uniform] = {
    "sigma_a": Uniform(0.0008, 0.002),
    "sigma_b": Uniform(0.0012, 0.0028),
    "edge_hole_prob": Uniform(0.3, 0.9),
    "hole_rate": Uniform(0.0, 0.004),
}


class KinectModel:
    """Kinect v1: axial noise growing with (z - z0)^2, projector shadows, edge holes."""

    name = "kinect"
    params_type = KinectParams
    default_ranges = KINECT_RANGES

    def __init__(self, params: KinectParams | None = None):
        self.params = params or KinectParams()

    def apply(self, frame: DepthFrame, rng: np.random.Generator) -> np.ndarray:
        p = self.params
        z = frame.depth.astype(np.float32, copy=True)
        valid = z > 0
        out = z + rng.standard_normal(z.shape, dtype=np.float32) * p.depth_sigma(z).astype(np.float32)
        out[~valid] = 0.0
        drop = occluded_from(frame.depth, frame.fx, p.projector_offset_m)
        drop |= _speckle_holes(z.shape, p.hole_rate, p.hole_size_px, rng)
        drop |= _bernoulli(depth_edges(frame.depth, p.edge_relative_jump), p.edge_hole_prob, rng)
        out[drop] = 0.0
        return _limit_range(out, p.min_depth, p.max_depth)


MODELS = {m.name: m for m in (CleanModel, RealSenseModel, KinectModel)}


class SensorModelError(ValueError):
    """An unknown model name or bad parameters for it."""


def params_with_overrides(name: str, params_type: type, overrides: Mapping[str, float] | None):
    """The model's default parameters with `overrides` put in; an unknown name is a SensorModelError."""
    known = {f.name for f in dataclasses.fields(params_type)}
    unknown = sorted(set(overrides or {}) - known)
    if unknown:
        raise SensorModelError(f"sensor model {name!r} has no parameter {unknown[0]!r}; known: {sorted(known)}")
    return apply(params_type(), overrides or {})


def make_model(name: str, overrides: Mapping[str, float] | None = None):
    """A sensor model by name, with some parameters overridden."""
    if name not in MODELS:
        raise SensorModelError(f"unknown sensor model {name!r}; choose one of {sorted(MODELS)}")
    cls = MODELS[name]
    return cls(params_with_overrides(name, cls.params_type, overrides))
