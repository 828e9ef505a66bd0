"""Depth sensor models: noise statistics against their formulas, dropouts, range limits, seeding, errors."""

from __future__ import annotations

import numpy as np
import pytest
from samples import open_floor, wall_ahead

from randomization.depth_models import (
    DepthFrame,
    KinectModel,
    RealSenseModel,
    RealSenseParams,
    SensorModelError,
    depth_edges,
    incidence_cosine,
    make_model,
    occluded_from,
)
from randomization.params import RandomizationConfigError, Uniform, check_ranges, draw
from scenes.contract import D435_DEPTH, Intrinsics
from twin.sim import TwinSim

NATIVE = D435_DEPTH
QUIET = dict(hole_rate=0.0, edge_hole_prob=0.0, flying_pixel_prob=0.0, projector_shadow_dropout=0.0)


def flat(z: float, shape=(480, 848)) -> DepthFrame:
    return DepthFrame(np.full(shape, z, np.float32), NATIVE)


def box_frame(fg=1.0, bg=3.0) -> DepthFrame:
    d = np.full((480, 848), bg, np.float32)
    d[150:330, 350:500] = fg
    return DepthFrame(d, NATIVE)


@pytest.fixture(scope="module")
def rendered_walls() -> dict[float, tuple[np.ndarray, object]]:
    """Exact depth of a flat wall rendered by SAPIEN at several distances (native 848x480)."""
    from twin.sim import SimConfig

    out = {}
    for distance in (1.0, 2.0, 3.0, 4.0):
        sim = TwinSim(open_floor(walls=[wall_ahead(distance + 0.12, height=3.0)], size=(30, 30)),
                      SimConfig(native_view=True, policy_view=False))
        sim.render()
        out[distance] = (sim.depth("native"), sim.cameras["native"].intrinsics)
        sim.close()
    return out


def test_realsense_noise_on_a_rendered_wall_follows_the_z_squared_law(rendered_walls):
    model = make_model("realsense", QUIET)
    zs, sigmas = [], []
    for distance, (depth, k) in rendered_walls.items():
        frame = DepthFrame(depth, k)
        noisy = model.apply(frame, np.random.default_rng(0))
        region = np.s_[200:280, 380:470]
        assert np.median(depth[region]) == pytest.approx(distance, abs=1e-3)
        valid = noisy[region] > 0
        zs.append(distance)
        sigmas.append((noisy[region] - depth[region])[valid].std())
    zs, sigmas = np.array(zs), np.array(sigmas)
    # Fit sigma = c * z^p: the exponent is 2 and c is the model's own coefficient.
    p, _ = np.polyfit(np.log(zs), np.log(sigmas), 1)
    assert p == pytest.approx(2.0, abs=0.1)
    np.testing.assert_allclose(sigmas, model.params.depth_sigma(zs), rtol=0.1)


def test_kinect_noise_follows_nguyen_et_al():
    model = KinectModel()
    for z in (0.8, 1.5, 2.5, 3.5):
        frame = DepthFrame(np.full((240, 320), z, np.float32), Intrinsics(320, 240, 262.5, 262.5, 160, 120))
        out = model.apply(frame, np.random.default_rng(1))
        valid = out[out > 0]
        assert valid.std() == pytest.approx(0.0012 + 0.0019 * (z - 0.4) ** 2, rel=0.05)


def test_same_seed_gives_the_same_noise_and_another_seed_does_not():
    model, frame = RealSenseModel(), box_frame()
    a = model.apply(frame, np.random.default_rng(3))
    b = model.apply(frame, np.random.default_rng(3))
    c = model.apply(frame, np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_range_limits_invalidate_near_and_far_returns():
    model = make_model("realsense", {"min_depth": 0.5, "max_depth": 4.0})
    rng = np.random.default_rng(0)
    assert (model.apply(flat(0.3), rng) == 0).all()
    assert (model.apply(flat(6.0), rng) == 0).all()
    assert (model.apply(flat(2.0), rng) > 0).mean() > 0.95


def test_random_hole_rate_sets_the_invalid_ratio():
    rates = []
    for rate in (0.0, 0.002, 0.01):
        model = make_model("realsense", {**QUIET, "hole_rate": rate, "hole_size_px": 1})
        rates.append((model.apply(flat(2.0), np.random.default_rng(0)) == 0).mean())
    assert rates[0] == 0.0
    assert rates[1] == pytest.approx(0.002, rel=0.15) and rates[2] == pytest.approx(0.01, rel=0.1)


def test_stereo_occlusion_leaves_holes_on_the_left_of_a_foreground_box():
    frame = box_frame()
    hidden = occluded_from(frame.depth, frame.fx, 0.05)
    # Band width = f B (1/z_fg - 1/z_bg) = 430 * 0.05 * (1 - 1/3) = 14.3 px, left of the box at column 350.
    row = hidden[240]
    assert row[336:350].all() and not row[330:334].any() and not row[350:].any()
    out = make_model("realsense", QUIET).apply(frame, np.random.default_rng(0))
    assert (out[240, 337:349] == 0).all() and (out[240, 505:520] > 0).all()


def test_edge_dropout_probability_is_as_configured():
    frame = box_frame()
    for prob in (0.0, 0.5, 1.0):
        model = make_model("realsense", {**QUIET, "edge_hole_prob": prob,
                                          "projector_offset_m": 0.0})
        out = model.apply(frame, np.random.default_rng(0))
        right_edge = out[160:320, 499:501]  # the box's right edge: no occlusion there
        assert (right_edge == 0).mean() == pytest.approx(prob, abs=0.08)


def test_flying_pixels_take_depths_between_foreground_and_background():
    model = make_model("realsense", {**QUIET, "flying_pixel_prob": 1.0, "disparity_sigma_px": 0.0,
                                      "correlated_sigma_px": 0.0, "projector_offset_m": 0.0})
    out = model.apply(box_frame(), np.random.default_rng(0))
    edge = out[200, 498:502]
    assert ((edge > 1.1) & (edge < 2.9)).any()


def test_dark_and_grazing_surfaces_lose_returns():
    frame = box_frame()
    seg = np.zeros((480, 848), np.int32)
    seg[150:330, 350:500] = 7
    dark = DepthFrame(frame.depth, NATIVE, segmentation=seg, reflectivity={7: 0.02})
    out = make_model("realsense", QUIET).apply(dark, np.random.default_rng(0))
    assert (out[170:310, 370:480] == 0).mean() > 0.7
    assert (out[20:100, 20:300] == 0).mean() < 0.05  # the bright background keeps its returns
    # A floor seen at a grazing angle: depth grows steeply along the image rows.
    v = (np.arange(480, dtype=np.float32) - 240) / 430
    floor = np.where(v > 0.01, 0.25 / np.maximum(v, 1e-3), 0).astype(np.float32)[:, None].repeat(848, 1)
    cos = incidence_cosine(DepthFrame(floor, NATIVE))
    out = make_model("realsense", {**QUIET, "grazing_dropout": 1.0}).apply(DepthFrame(floor, NATIVE),
                                                                           np.random.default_rng(0))
    # Where the floor's depth jumps more than 5% a row it counts as a discontinuity (edge terms) instead.
    grazing = (cos < np.cos(np.radians(RealSenseParams().grazing_angle_deg))) & (floor > 0) & ~depth_edges(floor, 0.05)
    assert grazing.sum() > 1000 and (out[grazing] == 0).all()
    assert (out[(cos > 0.5) & (floor > 0)] > 0).mean() > 0.95


def test_ranges_are_drawn_per_tier_from_the_seeded_generator():
    ranges = {"disparity_sigma_px": Uniform(0.05, 0.15, "reset"), "hole_rate": Uniform(0.0, 0.01, "interval")}
    check_ranges(ranges, RealSenseParams, "sensor")
    a = draw(ranges, "reset", np.random.default_rng(0))
    assert list(a) == ["disparity_sigma_px"] and 0.05 <= a["disparity_sigma_px"] <= 0.15
    assert a == draw(ranges, "reset", np.random.default_rng(0))


def test_a_range_with_min_above_max_is_rejected_naming_it():
    with pytest.raises(RandomizationConfigError, match=r"sensor.hole_rate: range min 0.5 is above max 0.1"):
        check_ranges({"hole_rate": Uniform(0.5, 0.1)}, RealSenseParams, "sensor")


def test_unknown_parameter_and_unknown_model_are_rejected():
    with pytest.raises(RandomizationConfigError, match="no such parameter"):
        check_ranges({"sparkle": Uniform(0, 1)}, RealSenseParams, "sensor")
    with pytest.raises(SensorModelError, match="unknown sensor model 'lidar'"):
        make_model("lidar")
    with pytest.raises(SensorModelError, match="no parameter 'sparkle'"):
        make_model("realsense", {"sparkle": 1.0})


def test_clean_model_only_applies_range_limits():
    frame = box_frame()
    np.testing.assert_array_equal(make_model("clean").apply(frame, np.random.default_rng(0)), frame.depth)


@pytest.mark.parametrize("offset", [0.05, -0.075])
def test_occlusion_matches_a_brute_force_visibility_check(offset):
    rng = np.random.default_rng(0)
    fx = 100.0
    for _ in range(10):
        d = rng.uniform(0.5, 5, (6, 40)).astype(np.float32)
        d[rng.random(d.shape) < 0.1] = 0
        z = d if offset > 0 else d[:, ::-1]
        disp = np.where(z > 0, fx * abs(offset) / np.maximum(z, 1e-6), 0)
        expected = np.zeros(z.shape, bool)
        for r in range(z.shape[0]):
            for u in range(z.shape[1]):
                expected[r, u] = z[r, u] > 0 and any(disp[r, v] - disp[r, u] >= v - u for v in range(u + 1, z.shape[1]))
        expected = expected if offset > 0 else expected[:, ::-1]
        np.testing.assert_array_equal(occluded_from(d, fx, offset), expected)


# --- the terms a calibration on other sensors needs (off by default: the stereo model is unchanged) ------

def test_a_flat_noise_floor_is_the_same_at_every_range_as_time_of_flight_needs():
    model = make_model("realsense", {**QUIET, "disparity_sigma_px": 0.0, "correlated_sigma_px": 0.0,
                                      "subpixel_step_px": 1e-4, "depth_sigma_floor_m": 0.002})
    for z in (1.0, 4.0):
        out = model.apply(flat(z), np.random.default_rng(1))
        assert np.std(out[out > 0] - z) == pytest.approx(0.002, rel=0.05)
        assert float(model.params.depth_sigma(z)) == pytest.approx(0.002, rel=0.01)


def test_speckle_diameters_spread_from_the_minimum_to_the_size():
    import cv2

    def areas(params: dict) -> np.ndarray:
        out = make_model("realsense", {**QUIET, "hole_rate": 0.0005, **params}).apply(flat(2.0),
                                                                                     np.random.default_rng(2))
        stats = cv2.connectedComponentsWithStats((out == 0).astype(np.uint8))[2]
        return stats[1:, cv2.CC_STAT_AREA]

    fixed, spread = areas({"hole_size_px": 7}), areas({"hole_size_px": 7, "hole_size_min_px": 1})
    assert np.median(fixed) >= 30 and (fixed >= 30).mean() > 0.9  # one 7 px disc each (37 px)
    assert spread.min() == 1 and np.median(spread) < 20 and np.unique(spread).size >= 5
    # Each seed gets one disc, so the count of holes is about the same.
    assert spread.size == pytest.approx(fixed.size, rel=0.15)


def test_clumped_edge_dropout_loses_stretches_of_an_edge_at_about_the_same_rate():
    import cv2

    frame = box_frame()
    lost = {}
    for size in (1, 4):
        model = make_model("realsense", {**QUIET, "edge_hole_prob": 0.3, "edge_hole_size_px": size,
                                          "projector_offset_m": 0.0})
        out = model.apply(frame, np.random.default_rng(0))
        right_edge = (out[160:320, 499:501] == 0).astype(np.uint8)
        runs = cv2.connectedComponentsWithStats(right_edge)[2][1:, cv2.CC_STAT_AREA]
        lost[size] = (right_edge.mean(), np.median(runs))
    assert lost[1][1] <= 2 and lost[4][1] >= 4  # single pixels against stretches
    assert lost[4][0] == pytest.approx(lost[1][0], abs=0.12)


def test_occlusion_dropout_below_one_keeps_some_of_what_the_right_imager_cannot_see():
    frame = box_frame()
    band = np.s_[160:320, 337:349]  # hidden from the right imager (see the occlusion test above)
    for p, low, high in ((1.0, 1.0, 1.0), (0.5, 0.4, 0.6), (0.0, 0.0, 0.0)):
        out = make_model("realsense", {**QUIET, "occlusion_dropout": p}).apply(frame, np.random.default_rng(0))
        assert low <= (out[band] == 0).mean() <= high


def test_the_default_edge_dropout_stays_per_pixel_at_high_resolution():
    """Clumps are asked for, never implied by a large focal length: the default model at 1280x720 (fx 649)
    draws each edge pixel alone, as at 848x480."""
    import cv2

    k = NATIVE.scaled(1280, 720)
    d = np.full((720, 1280), 3.0, np.float32)
    d[200:520, 500:760] = 1.0
    out = make_model("realsense", {**QUIET, "edge_hole_prob": 0.3, "projector_offset_m": 0.0}).apply(
        DepthFrame(d, k), np.random.default_rng(0))
    right_edge = (out[220:500, 758:762] == 0).astype(np.uint8)
    runs = cv2.connectedComponentsWithStats(right_edge, connectivity=4)[2][1:, cv2.CC_STAT_AREA]
    assert 0.15 < right_edge.mean() < 0.45 and np.median(runs) <= 2


def test_the_range_randomised_profile_keeps_the_realsense_ranges_and_draws_its_nearest_and_farthest_reading():
    from pathlib import Path

    from randomization.depth_models import REALSENSE_RANGES
    from randomization.params import apply
    from randomization.sensor_profile import load_profile

    profile = Path(__file__).parents[1] / "randomization" / "profiles" / "realsense_range_randomised.yaml"
    model, params, ranges = load_profile(profile)
    assert model == "realsense" and params == {}
    assert {k: ranges[k] for k in REALSENSE_RANGES} == dict(REALSENSE_RANGES)
    limits = set()
    for seed in range(4):
        drawn = apply(RealSenseParams(**QUIET), draw(ranges, "reset", np.random.default_rng(seed)))
        assert 0.2 <= drawn.min_depth <= 0.6 and 4.0 <= drawn.max_depth <= 10.0
        limits.add(drawn.max_depth)
        far = RealSenseModel(drawn).apply(flat(drawn.max_depth + 1.0), np.random.default_rng(seed))
        assert far.max() <= drawn.max_depth and (far > 0).mean() < 0.2  # beyond the farthest reading: (almost) none
        near = RealSenseModel(drawn).apply(flat(drawn.min_depth - 0.02), np.random.default_rng(seed))
        assert not near.any()
    assert len(limits) == 4
