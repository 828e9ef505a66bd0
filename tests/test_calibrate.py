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
from real.calibrate import _simulate, fit_realsense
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


@pytest.mark.parametrize("sigma,holes,edge", [(0.15, 0.006, 0.8), (0.06, 0.001, 0.3)])
def test_calibration_recovers_the_parameters_synthetic_data_was_made_with(sigma, holes, edge):
    clean = clean_frames()
    true = dataclasses.replace(RealSenseParams(), disparity_sigma_px=sigma, hole_rate=holes, edge_hole_prob=edge)
    fitted, report = fit_realsense(_simulate(true, clean, K, seed=5), K, clean)
    assert fitted.disparity_sigma_px == pytest.approx(sigma, rel=0.1)
    assert fitted.hole_rate == pytest.approx(holes, rel=0.3)
    assert fitted.edge_hole_prob == pytest.approx(edge, abs=0.1)
    for name, err in report["fit_error"].items():  # the model's statistics now match the data's
        assert err <= 0.1 * abs(report["target"][name]) + 1e-4, name


def test_twin_calibrate_writes_a_profile_that_training_uses(tmp_path):
    clean = clean_frames(6)
    true = dataclasses.replace(RealSenseParams(), disparity_sigma_px=0.12)
    with PairWriter(tmp_path / "pairs", "folder") as w:
        for i, (real, twin) in enumerate(zip(_simulate(true, clean, K, seed=1), clean, strict=True)):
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


def test_noise_fitted_on_real_kinect_frames_reproduces_their_noise():
    """Data from outside the twin: the bundled TUM RGB-D frames (a real Kinect v1). The model with the
    fitted noise, run on the frames' own geometry (their smoothed depth, holes kept), must show the real
    frames' plane-fit noise; the smoothed geometry alone is far quieter, so this cannot pass by accident."""
    import cv2

    from real.calibrate import Statistics
    from real.tum import bundled_sample, read_tum

    frames = read_tum(bundled_sample())
    real = [f.depth for f in frames]
    k = frames[0].intrinsics
    fitted, report = fit_realsense(real, k)
    assert report["method"] == "closed form"
    geometry = []
    for d in real:
        valid = (d > 0).astype(np.float32)
        blurred = cv2.GaussianBlur(np.where(d > 0, d, 0).astype(np.float32), (0, 0), 2.0)
        weight = cv2.GaussianBlur(valid, (0, 0), 2.0)
        geometry.append(np.where(d > 0, blurred / np.maximum(weight, 1e-6), 0).astype(np.float32))
    real_b = Statistics.of(real, None).noise_b
    assert Statistics.of(geometry, None).noise_b < 0.5 * real_b  # the smoothing removed most of the noise
    model_b = Statistics.of(_simulate(fitted, geometry, k, seed=0), None).noise_b
    assert model_b == pytest.approx(real_b, rel=0.25)


def test_the_range_is_the_sensors_and_what_real_frames_cannot_show_is_said():
    """On the real TUM frames the nearest surface is about 0.5 m: a fit that took the room's nearest thing as
    the sensor's minimum would blind a policy below it. Edge dropout is not identifiable without geometry."""
    from real.tum import bundled_sample, read_tum

    frames = read_tum(bundled_sample())
    real = [f.depth for f in frames]
    nearest = min(float(np.percentile(d[d > 0], 0.1)) for d in real)
    fitted, report = fit_realsense(real, frames[0].intrinsics)
    p0 = RealSenseParams()
    assert nearest > 0.4 and fitted.min_depth == p0.min_depth and fitted.max_depth == p0.max_depth
    assert fitted.edge_hole_prob == p0.edge_hole_prob
    assert any("edge dropout is not identifiable" in w for w in report["warnings"])


def test_a_noise_free_recording_is_a_degenerate_fit_that_warns():
    clean = clean_frames(4)
    _, report = fit_realsense(clean, K, clean, max_frames=2)
    assert any(w.startswith("degenerate fit: disparity noise") for w in report["warnings"])
    assert report["frames_used"] == {"statistics": 4, "simulation": 2}
