"""Depth-gap metrics and `twin gap`: zero gap for identical streams, known perturbations, sigma(z)
recovery, a localised unmodelled person, the TUM reader on the shared real frames (TUM RGB-D benchmark,
Sturm et al. 2012, CC BY 4.0), and clear errors on bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from real.follow import Pair
from real.gap_metrics import (
    depth_histogram,
    fit_quadratic_noise,
    hole_statistics,
    pair_metrics,
    sigma_by_range,
    wasserstein,
)
from real.gap_report import GapInputError, assess_pairs, discrepancy_mask
from real.pairs_io import PairWriter
from real.tum import TumError, bundled_sample, read_tum
from scenes.contract import D435_DEPTH

SAMPLE = bundled_sample()
K = D435_DEPTH.scaled(160, 128)


def room(seed: int = 0, h: int = 128, w: int = 160) -> np.ndarray:
    """A synthetic depth frame: a floor-to-wall gradient with a box in front and a few holes."""
    v, u = np.mgrid[0:h, 0:w]
    d = (2.0 + 4.0 * (1 - v / h) + 0.5 * np.sin(u / 20.0 + seed)).astype(np.float32)
    d[40:80, 60:100] = 1.5  # a box
    d[5:9, 5:12] = 0.0  # a hole
    return d


def test_identical_frames_have_zero_gap():
    d = room()
    m = pair_metrics(d, d)
    assert (m.abs_rel, m.sq_rel, m.rmse, m.mae, m.bias) == (0, 0, 0, 0, 0)
    assert (m.delta1, m.delta2, m.delta3, m.invalid_iou) == (1, 1, 1, 1)
    assert m.valid_ratio_diff == 0 and m.flying_rate == 0
    assert wasserstein(depth_histogram([d]), depth_histogram([d])) == 0


def test_a_constant_offset_shows_as_bias_mae_and_rmse():
    d = room()
    m = pair_metrics(d, np.where(d > 0, d + 0.1, 0).astype(np.float32))
    assert m.bias == pytest.approx(0.1, abs=1e-5) and m.mae == pytest.approx(0.1, abs=1e-5)
    assert m.rmse == pytest.approx(0.1, abs=1e-5)
    assert m.abs_rel == pytest.approx(float(np.mean(0.1 / d[d > 0])), rel=1e-4)
    shifted = depth_histogram([np.where(d > 0, d + 0.5, 0).astype(np.float32)])
    assert wasserstein(depth_histogram([d]), shifted) == pytest.approx(0.5, abs=0.03)


def test_multiplicative_noise_gives_the_expected_abs_rel_and_deltas():
    d = room()
    rng = np.random.default_rng(0)
    s = 0.05
    twin = np.where(d > 0, d * (1 + rng.normal(0, s, d.shape)), 0).astype(np.float32)
    m = pair_metrics(d, twin)
    assert m.abs_rel == pytest.approx(s * np.sqrt(2 / np.pi), rel=0.05)  # E|N(0, s)|
    assert m.delta1 == pytest.approx(1.0, abs=1e-3) and m.bias == pytest.approx(0.0, abs=0.01)


def test_a_masked_region_shows_in_validity_and_the_invalid_iou():
    d = room()
    twin = d.copy()
    twin[100:128, :] = 0.0  # 28 rows the twin does not see
    m = pair_metrics(d, twin)
    real_holes, twin_holes = (d <= 0).sum(), (twin <= 0).sum()
    assert m.valid_ratio_diff == pytest.approx(-(28 * 160) / d.size, abs=1e-9)
    assert m.invalid_iou == pytest.approx(real_holes / twin_holes)  # the real holes lie inside the twin's
    assert m.abs_rel == 0


def test_plane_fit_sigma_recovers_the_synthetic_noise_parameter():
    rng = np.random.default_rng(1)
    v, u = np.mgrid[0:128, 0:160]
    frames = []
    for _ in range(12):
        z = 1.0 + 6.0 * u / 160 + 0.3 * v / 128  # a slanted wall from 1 m to 7.3 m
        frames.append((z + rng.normal(0, 1, z.shape) * (0.002 + 0.004 * z ** 2)).astype(np.float32))
    _a, b = fit_quadratic_noise(sigma_by_range(frames))
    assert b == pytest.approx(0.004, rel=0.1)


def test_holes_are_counted_and_edge_holes_told_apart():
    d = room()
    d[40:80, 58:60] = 0.0  # a shadow band beside the box edge
    stats = hole_statistics([d])
    assert stats["holes"] == 2 and stats["hole_rate_near_edges"] > stats["hole_rate_away_from_edges"]


def person_pairs(n: int = 6, person: bool = True) -> list[Pair]:
    pairs = []
    for i in range(n):
        twin = room(i)
        real = twin.copy()
        if person:
            real[30:110, 20 + 5 * i: 45 + 5 * i] = 1.2  # someone the twin does not model, walking across
        pairs.append(Pair(i, real, twin, np.eye(4), K))
    return pairs


def test_an_unmodelled_person_is_localised_not_a_global_gap():
    dynamic = assess_pairs("walk", person_pairs(), "dynamic", "synthetic", progress=False)
    static_view = assess_pairs("walk", person_pairs(), "static", "synthetic", progress=False)
    area = 80 * 25 / (128 * 160)
    assert dynamic.person["coverage_mean"] == pytest.approx(area, rel=0.1)
    assert dynamic.person["mae_m"] > 0.5
    assert dynamic.summary()["abs_rel"] < 0.005  # the background still matches
    assert static_view.summary()["abs_rel"] > 20 * dynamic.summary()["abs_rel"]  # unmasked: a global gap
    truth = np.zeros((128, 160), bool)
    truth[30:110, 20:45] = True
    found = discrepancy_mask(person_pairs()[0].real, person_pairs()[0].twin)
    assert (found & truth).sum() / (found | truth).sum() > 0.9


def test_the_twins_own_person_mask_is_used_when_it_has_one():
    pairs = person_pairs(3)
    for p in pairs:
        p.twin_person = np.zeros(p.real.shape, bool)
        p.twin_person[0:10, 0:10] = True  # the twin's person, elsewhere: its mask wins over the discrepancy
    r = assess_pairs("walk", pairs, "dynamic", "synthetic", progress=False)
    assert r.person["coverage_mean"] == pytest.approx(100 / (128 * 160))


def test_mismatched_resolutions_and_empty_recordings_are_clear_errors():
    pairs = person_pairs(2, person=False)
    pairs[1] = Pair(1, room(h=64, w=80), room(h=64, w=80), np.eye(4), K)
    with pytest.raises(GapInputError, match=r"frame 1 is 80x64 .* started at 160x128: mismatched resolutions"):
        assess_pairs("x", pairs, "static", "rec", progress=False)
    with pytest.raises(GapInputError, match="rec: an empty recording"):
        assess_pairs("x", [], "static", "rec", progress=False)


def test_the_tum_reader_reads_the_shared_real_frames():
    frames = read_tum(SAMPLE)
    assert [f.path.name for f in frames] == ["fr2desk_1_depth.png", "fr2desk_2_depth.png", "open3d_tum_depth.png"]
    assert frames[0].intrinsics.fx == 520.9 and frames[2].intrinsics.fx == 525.0
    for f in frames:
        valid = f.depth[f.depth > 0]
        assert f.depth.shape == (480, 640) and 0.5 < np.median(valid) < 5.0 and 0.5 < valid.size / f.depth.size < 0.95
    bins = [b for b in sigma_by_range([f.depth for f in frames]) if b["patches"] >= 100]
    # The plane-fit sigma(z) of these real Kinect frames follows Nguyen et al.'s published model.
    for b in bins:
        nguyen = 0.0012 + 0.0019 * (b["z_m"] - 0.4) ** 2
        assert 0.5 * nguyen < b["sigma_m"] < 2.0 * nguyen, b
    assert len(bins) >= 3 and [b["sigma_m"] for b in bins] == sorted(b["sigma_m"] for b in bins)


def test_a_tum_folder_without_intrinsics_is_a_clear_error(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "a_depth.png"), np.full((4, 4), 20000, np.uint16))  # 4 m at TUM scale
    with pytest.raises(TumError, match=r"a_depth\.png: no intrinsics: pass --intrinsics"):
        read_tum(tmp_path)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(TumError, match="no depth frames"):
        read_tum(empty)


def test_twin_gap_cli_writes_html_json_and_fails_above_a_threshold(tmp_path):
    with PairWriter(tmp_path / "pairs", "folder") as w:
        for p in person_pairs(6, person=False):
            p.twin = np.where(p.twin > 0, p.twin + 0.05, 0).astype(np.float32)
            w.write(p)
    with PairWriter(tmp_path / "walk", "folder") as w:
        for p in person_pairs(6):
            w.write(p)
    base = [sys.executable, "-m", "twin.cli", "gap", f"lab={tmp_path / 'pairs'}", f"person_walk={tmp_path / 'walk'}",
            str(SAMPLE), "--out", str(tmp_path / "report")]
    ok = subprocess.run([*base, "--fail-above", "abs_rel=0.5"], capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    by_label = {r["label"]: r for r in report["recordings"]}
    assert by_label["lab"]["summary"]["mae"] == pytest.approx(0.05, abs=1e-4)
    assert by_label["person_walk"]["scenario"] == "dynamic" and by_label["person_walk"]["person"]["coverage_mean"] > 0
    assert by_label["realdepth_sample"]["paired"] is False
    page = (tmp_path / "report" / "report.html").read_text()
    assert "Static scenario" in page and "Dynamic scenario" in page and "data:image/png;base64" in page
    bad = subprocess.run([*base, "--fail-above", "abs_rel=0.001"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 1 and "FAIL lab: abs_rel" in bad.stdout
    missing = subprocess.run([sys.executable, "-m", "twin.cli", "gap", str(tmp_path / "nope"), "--out",
                              str(tmp_path / "r2")], capture_output=True, text=True, timeout=300)
    assert missing.returncode == 2 and "no such recording" in missing.stderr and "Traceback" not in missing.stderr


def test_policy_agreement_is_total_on_identical_stacks_and_drops_when_they_differ(tmp_path):
    import torch

    from policy.agent import Agent, preset
    from policy.checkpoint import TrainedPolicy
    from real.gap_report import policy_agreement
    from scenes.contract import ObservationContract

    agent = TrainedPolicy(Agent(preset("lnd3qn"), 7, seed=0, device=torch.device("cpu")), ObservationContract(),
                          tmp_path / "untrained.pt")
    frames = [room(i) for i in range(8)]
    same = policy_agreement(agent, frames, frames)
    assert same["windows"] == 5 and same["action_agreement"] == 1.0 and same["q_gap_mean_abs"] == 0.0
    other = policy_agreement(agent, frames, [np.full_like(f, 0.5) for f in frames])
    assert other["q_gap_mean_abs"] > 0


@pytest.mark.parametrize("sigma,step", [(0.003, 0.005), (0.002, 0.0), (0.004, 0.002)])
def test_temporal_noise_of_quantised_depth_is_the_sensor_noise_not_zero(sigma, step):
    """Kinect-like depth in 5 mm steps: most frame-to-frame differences are exactly 0, so a median-based
    spread read 0.0 mm; the Sheppard-corrected RMS recovers the noise."""
    from real.gap_metrics import temporal_noise

    rng = np.random.default_rng(0)
    frames = []
    for _ in range(20):
        d = 2.5 + rng.normal(0, sigma, (60, 80))
        frames.append((np.round(d / step) * step if step else d).astype(np.float32))
    (row,) = temporal_noise(frames)
    assert row["step_m"] == pytest.approx(step, abs=1e-5) and row["sigma_m"] == pytest.approx(sigma, rel=0.1)
