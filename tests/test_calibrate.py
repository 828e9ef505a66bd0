"""`twin calibrate`: known RealSense parameters are recovered from synthetic data made with them; the
profile it writes drives training and evaluation; bad profiles are refused clearly."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from randomization.depth_models import RealSenseParams
from randomization.sensor_profile import load_profile, write_profile
from real.calibrate import fit_realsense, simulate
from real.follow import Pair
from real.pairs_io import PairWriter
from scenes.contract import D435_DEPTH

K = D435_DEPTH.scaled(160, 128)


def clean_frames(n: int = 8) -> list[np.ndarray]:
    frames = []
    for seed in range(n):
        v, u = np.mgrid[0:128, 0:160]
        d = (2.0 + 4.0 * (1 - v / 128) + 0.5 * np.sin(u / 20.0 + seed)).astype(np.float32)
        d[40:80, 60 + seed:100 + seed] = 1.5
        d[20:50, 10 + seed:30 + seed] = 2.5
        frames.append(d)
    return frames


@pytest.mark.parametrize("sigma,holes,edge,speckle_dominates", [(0.15, 0.006, 0.8, True), (0.06, 0.001, 0.3, False)])
def test_calibration_recovers_the_parameters_synthetic_data_was_made_with(sigma, holes, edge, speckle_dominates):
    """Data made by the model itself (correlated noise at the model's share of the per-pixel noise, which
    plane fits cannot separate). The speckle rate is pinned only where speckle makes most of the holes away
    from edges: at 0.1 % shadows and occlusion make more, and unpaired statistics see only their sum (the
    statistics are still matched, and the round trip holds)."""
    clean = clean_frames()
    p0 = RealSenseParams()
    true = dataclasses.replace(p0, disparity_sigma_px=sigma, hole_rate=holes, edge_hole_prob=edge,
                               correlated_sigma_px=sigma * p0.correlated_sigma_px / p0.disparity_sigma_px)
    fitted, report = fit_realsense(simulate(true, clean, K, seed=5), K, clean)
    assert fitted.disparity_sigma_px == pytest.approx(sigma, rel=0.1)
    if speckle_dominates:
        assert fitted.hole_rate == pytest.approx(holes, rel=0.3)
    assert fitted.edge_hole_prob == pytest.approx(edge, abs=0.1)
    for name, err in report["fit_error"].items():  # the model's statistics now match the data's
        assert err <= 0.1 * abs(report["target"][name]) + 1e-3, name
    assert report["round_trip"]["passed"], report["round_trip"]["failures"]


def test_twin_calibrate_writes_a_profile_that_training_uses(tmp_path):
    clean = clean_frames(6)
    true = dataclasses.replace(RealSenseParams(), disparity_sigma_px=0.12)
    with PairWriter(tmp_path / "pairs", "folder") as w:
        for i, (real, twin) in enumerate(zip(simulate(true, clean, K, seed=1), clean, strict=True)):
            w.write(Pair(i, real, twin, np.eye(4), K))
    run = subprocess.run([sys.executable, "-m", "twin.cli", "calibrate", str(tmp_path / "pairs"), "--out",
                          str(tmp_path / "cal")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "cal" / "calibration.html").exists() and "fit error" in run.stdout
    model, params, ranges = load_profile(tmp_path / "cal" / "sensor_profile.yaml")
    assert model == "realsense" and params["disparity_sigma_px"] == pytest.approx(0.12, rel=0.15)
    r = ranges["disparity_sigma_px"]
    assert r.low < params["disparity_sigma_px"] < r.high
    assert (r.low + r.high) / 2 == pytest.approx(params["disparity_sigma_px"], abs=0.051)

    from policy.env_setup import EnvSetup

    cfg = EnvSetup(50, "clean", True, str(tmp_path / "cal" / "sensor_profile.yaml")).env_config()
    assert cfg.sensor == "realsense" and cfg.sensor_params["disparity_sigma_px"] == params["disparity_sigma_px"]
    assert cfg.randomization.sensor["disparity_sigma_px"] == r
    # twin drive renders what the profile says, so a user can look at it.
    drive = subprocess.run([sys.executable, "-m", "twin.cli", "drive", "env1_open", "--sensor-profile",
                            str(tmp_path / "cal" / "sensor_profile.yaml"), "--steps", "2", "--png-every", "0",
                            "--out", str(tmp_path / "drive")], capture_output=True, text=True, timeout=300)
    assert drive.returncode == 0, drive.stderr
    summary = json.loads((tmp_path / "drive" / "summary.json").read_text())
    assert summary["sensor"] == "realsense" and summary["sensor_params"]["disparity_sigma_px"] == \
        params["disparity_sigma_px"]


def test_bad_profiles_name_the_file_and_the_field(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("schema: something/else\n")
    with pytest.raises(ValueError, match=r"p\.yaml: schema"):
        load_profile(path)
    write_profile(path, "realsense", {"no_such_knob": 1.0}, {}, "test")
    with pytest.raises(ValueError, match=r"p\.yaml: params: .*no_such_knob"):
        load_profile(path)


def test_calibrating_an_empty_or_intrinsics_free_recording_is_a_clear_error(tmp_path):
    from real.bag import BagWriter
    from real.messages import DepthImage

    with BagWriter(tmp_path / "bag") as bag:
        bag.write("/camera/depth/image_rect_raw", DepthImage.from_metres(clean_frames(1)[0], 5, "cam"))
    run = subprocess.run([sys.executable, "-m", "twin.cli", "calibrate", str(tmp_path / "bag"), "--out",
                          str(tmp_path / "cal")], capture_output=True, text=True, timeout=300)
    assert run.returncode == 2 and "intrinsics are missing" in run.stderr and "Traceback" not in run.stderr


@pytest.fixture(scope="module")
def tum_fit():
    """The bundled TUM RGB-D frames (a real Kinect v1, CC BY 4.0) and the profile fitted on them."""
    from real.tum import bundled_sample, read_tum

    frames = read_tum(bundled_sample())
    real = [f.depth for f in frames]
    fitted, report = fit_realsense(real, frames[0].intrinsics)
    return real, frames[0].intrinsics, fitted, report


def assert_round_trip_holds(trip: dict, min_bins: int) -> None:
    """Every compared range bin's sigma within 20 %, the invalid ratio within 3 points, the median hole within
    1 px: checked on the numbers, not only on the verdict."""
    compared = [b for b in trip["sigma_bins"] if b["passed"] is not None]
    assert len(compared) >= min_bins, trip["sigma_bins"]
    for b in compared:
        assert 0.8 <= b["ratio"] <= 1.2, b
    assert abs(trip["invalid_ratio"]["twin"] - trip["invalid_ratio"]["real"]) <= 0.03, trip["invalid_ratio"]
    assert abs(trip["median_hole_px"]["twin"] - trip["median_hole_px"]["real"]) <= 1, trip["median_hole_px"]
    assert trip["passed"] and not trip["failures"]


def test_a_profile_fitted_on_real_kinect_frames_reproduces_them_in_the_round_trip(tum_fit):
    """Data from outside the twin. The fitted model, rendered on the frames' own geometry with a new seed, shows
    the real frames' sigma(z), invalid ratio and hole sizes. It cannot pass by accident: the geometry alone is
    far quieter than the real frames, and the default model, on the same geometry, fails the same check
    (its holes: median 13 px against the real 5 px)."""
    from real.calibrate import Statistics, frame_geometry, round_trip

    real, k, _, report = tum_fit
    assert report["method"].startswith("simulation on the frames' own geometry")
    assert_round_trip_holds(report["round_trip"], min_bins=5)
    geometry = [frame_geometry(d) for d in real]
    quiet = {(b["from_m"], b["to_m"]): b["sigma_m"] for b in Statistics.of(geometry, geometry).sigma_bins}
    for b in report["round_trip"]["sigma_bins"]:
        if b["passed"] is not None:
            assert quiet[(b["from_m"], b["to_m"])] < 0.5 * b["real_sigma_m"], b
    default = round_trip(real, geometry, k, RealSenseParams())
    assert not default["passed"] and any("median hole" in f for f in default["failures"])


def test_the_range_is_the_sensors_and_edge_dropout_is_fitted_where_the_scene_has_edges(tum_fit):
    """On the real TUM frames the nearest surface is about 0.5 m: a fit that took the room's nearest thing as
    the sensor's minimum would blind a policy below it. The frames show a desk's edges, so edge dropout is
    fitted (a real Kinect loses few edge pixels: 2.6 % here, against the default model's 59 %)."""
    real, _, fitted, report = tum_fit
    nearest = min(float(np.percentile(d[d > 0], 0.1)) for d in real)
    p0 = RealSenseParams()
    assert nearest > 0.4 and fitted.min_depth == p0.min_depth and fitted.max_depth == p0.max_depth
    assert report["edge_dropout_identifiable"] and not any("edge dropout" in w for w in report["warnings"])
    assert report["target"]["hole_near"] < 0.05 and report["default_model"]["hole_near"] > 0.3
    assert abs(report["fitted_model"]["hole_near"] - report["target"]["hole_near"]) < 0.01


def test_edge_dropout_is_said_to_be_not_identifiable_on_a_scene_without_depth_edges():
    v, u = np.mgrid[0:128, 0:160]
    wall = [(2.0 + 0.002 * u + 0.001 * v + 0.0 * seed).astype(np.float32) for seed in range(3)]
    fitted, report = fit_realsense(simulate(RealSenseParams(), wall, K, seed=3), K, max_frames=3)
    assert not report["edge_dropout_identifiable"]
    assert any(w.startswith("edge dropout is not identifiable: the scene shows") for w in report["warnings"])
    assert fitted.edge_hole_prob == RealSenseParams().edge_hole_prob


def test_a_time_of_flight_frame_is_fitted_with_noise_that_does_not_grow_with_range_squared():
    """A real Azure Kinect frame (pyk4a test assets, MIT), read from its own layout (millimetres, distorted).
    Its plane-fit noise is nearly flat in range: a stereo-only fit (sigma proportional to z^2) through its
    1-2 m bin would put 0.25 mm at 0.7 m, where the frame shows about 0.9 mm. The fit finds the flat term, and
    the round trip holds."""
    from importlib import resources

    from real.tum import read_tum

    frames = read_tum(str(resources.files("assets.realdepth_tof")))
    real, k = [f.depth for f in frames], frames[0].intrinsics
    assert k.width == 640 and k.height == 576
    fitted, report = fit_realsense(real, k)
    bins = {b["from_m"]: b for b in report["sigma_by_range"]["real"]}
    near, mid = bins[0.0], bins[1.0]
    assert mid["sigma_m"] * (near["z_m"] / mid["z_m"]) ** 2 < 0.4 * near["sigma_m"]  # far from z^2
    assert fitted.depth_sigma_floor_m > 0.0003
    assert_round_trip_holds(report["round_trip"], min_bins=3)


def test_a_noise_free_recording_is_a_degenerate_fit_that_warns():
    clean = clean_frames(4)
    _, report = fit_realsense(clean, K, clean, max_frames=2)
    assert any(w.startswith("degenerate fit: depth noise") for w in report["warnings"])
    assert report["frames_used"] == 2


def test_holes_of_the_twins_own_geometry_are_not_fitted_as_the_sensors():
    """Twin frames with a gap (a scan that missed a patch the real sensor saw). Counted as sensor holes, the
    gap alone would be a hole rate of 5.9 % against the true 0.6 %; net of it, the hole rate is the one the
    complete geometry gives, the fit reproduces it, the round trip holds where the twin has geometry, and the
    gap is reported."""
    clean = clean_frames()
    true = dataclasses.replace(RealSenseParams(), hole_rate=0.006)
    real = simulate(true, clean, K, seed=5)
    with_gap = [c.copy() for c in clean]
    for c in with_gap:
        c[90:125, 100:135] = 0.0  # 35 x 35 of 160 x 128 = 6 %
    _, report = fit_realsense(real, K, with_gap)
    from real.calibrate import Statistics

    without_gap = Statistics.of(real, clean)
    assert report["target"]["hole_far"] == pytest.approx(without_gap.hole_far, rel=0.1)
    assert report["target"]["hole_far"] < 0.02
    assert abs(report["fitted_model"]["hole_far"] - report["target"]["hole_far"]) < 0.003  # the gap: 0.059
    assert report["round_trip"]["passed"], report["round_trip"]["failures"]
    assert report["round_trip"]["invalid_ratio"]["geometry_missing"] == pytest.approx(0.057, abs=0.01)
    assert any("have no geometry at 5." in w for w in report["warnings"])
