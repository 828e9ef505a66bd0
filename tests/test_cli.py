"""The `twin` command line, run as a user would: real processes, real files, exit codes and messages."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

TWIN = [sys.executable, "-m", "twin.cli"]


def twin(*args: str, env: dict | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*TWIN, *args], capture_output=True, text=True, timeout=300, cwd=cwd,
                          env={**os.environ, **(env or {})})


def test_help_lists_every_subcommand():
    out = twin("--help")
    assert out.returncode == 0
    for command in ("drive", "demo", "check", "scenes"):
        assert command in out.stdout


def test_every_subcommand_has_help():
    for args in (["drive"], ["demo"], ["check"], ["scenes"], ["scenes", "show"], ["scenes", "list"]):
        out = twin(*args, "--help")
        assert out.returncode == 0 and "usage:" in out.stdout, args


def test_scenes_list_names_all_builtins():
    out = twin("scenes", "list")
    assert out.returncode == 0
    assert {line.split()[0] for line in out.stdout.splitlines()} >= {"env1_open", "env2_office", "env3_cafe"}


def test_scenes_show_prints_details_and_writes_a_map_png(tmp_path):
    out = twin("scenes", "show", "env2_office", "--out", str(tmp_path / "office.png"))
    assert out.returncode == 0
    assert "walls:" in out.stdout and "robot start:" in out.stdout
    img = cv2.imread(str(tmp_path / "office.png"))
    assert img is not None and img.shape[1] == 800 and img.std() > 10


def test_bad_scene_file_exits_2_naming_file_and_field_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nobstacles:\n- {shape: box, center: [0, 0], size: [1, 0, 1]}\n")
    out = twin("scenes", "show", str(bad))
    assert out.returncode == 2
    assert str(bad) in out.stderr and "obstacles[0].size[1]" in out.stderr
    assert "Traceback" not in out.stderr


def test_missing_scene_file_is_a_clear_error(tmp_path):
    out = twin("drive", str(tmp_path / "nope.yaml"), "--steps", "2")
    assert out.returncode == 2 and "cannot read" in out.stderr and "Traceback" not in out.stderr


def test_without_a_vulkan_device_twin_says_what_to_install():
    no_icd = {"VK_ICD_FILENAMES": "/nonexistent/icd.json", "VK_DRIVER_FILES": "/nonexistent/icd.json"}
    out = twin("check", env=no_icd)
    assert out.returncode == 3
    assert "mesa-vulkan-drivers" in out.stderr and "bookworm-backports" in out.stderr
    assert "Traceback" not in out.stderr
    assert "failed to find a rendering device" not in out.stderr


@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_drive_writes_video_png_frames_portrait_and_summary(tmp_path, fmt):
    out = twin("drive", "real_a_two_boxes_wall", "--steps", "6", "--format", fmt, "--out", str(tmp_path),
               "--png-every", "2")
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps"] == 6 and summary["distance_m"] > 0.5
    video = cv2.VideoCapture(str(tmp_path / f"drive.{fmt}"))
    assert video.isOpened() and int(video.get(cv2.CAP_PROP_FRAME_COUNT)) == 6
    depth = cv2.imread(str(tmp_path / "frames" / "depth_0004.png"), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (128, 160) and 200 < depth.max() <= 10000
    assert sorted(p.name for p in (tmp_path / "frames").glob("view_*.png")) == [
        "view_0000.png", "view_0002.png", "view_0004.png"]
    assert cv2.imread(str(tmp_path / "robot.png")).std() > 5
    assert "step" in out.stderr  # the progress bar
    assert not list(tmp_path.glob(".*tmp*"))


def test_demo_runs_on_its_built_in_default(tmp_path):
    out = twin("demo", "--steps", "3", "--train-steps", "60", "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert "render device" in out.stdout and (tmp_path / "drive.mp4").stat().st_size > 0
    assert (tmp_path / "scene.yaml").exists() and (tmp_path / "train" / "checkpoint.pt").exists()
    assert json.loads((tmp_path / "eval.json").read_text())["episodes"] == 2
    assert (tmp_path / "report" / "report.html").exists()
    validation = tmp_path / "validation"
    assert (validation / "synthetic_real_static" / "SYNTHETIC.txt").exists()  # labelled honestly
    report = json.loads((validation / "gap" / "report.json").read_text())
    scenarios = {r["label"]: r["scenario"] for r in report["recordings"]}
    assert sorted(scenarios.values()) == ["dynamic", "static", "static"]
    assert any(r["policy"] for r in report["recordings"])  # the demo's checkpoint was compared on both stacks
    assert (validation / "calibration" / "sensor_profile.yaml").exists()
    assert f"gap report (real vs twin depth; the 'real' recordings are synthetic, see the page): " \
           f"{validation / 'gap' / 'report.html'}" in out.stdout


def test_random_policy_is_reproducible_with_a_seed(tmp_path):
    runs = [twin("drive", "env1_open", "--policy", "random", "--seed", "5", "--steps", "8", "--png-every", "0",
                 "--out", str(tmp_path / str(i))) for i in range(2)]
    assert all(r.returncode == 0 for r in runs)
    a, b = (json.loads((tmp_path / str(i) / "summary.json").read_text()) for i in range(2))
    assert a["distance_m"] == b["distance_m"]


def test_drive_native_writes_848x480_depth_and_tilt_looks_down(tmp_path):
    out = twin("drive", "env1_open", "--steps", "1", "--native", "--tilt", "0.5", "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    native = cv2.imread(str(tmp_path / "frames" / "depth_native_0000.png"), cv2.IMREAD_UNCHANGED)
    assert native.shape == (480, 848) and native.dtype == np.uint16
    # Tilted 0.5 rad down from 0.245 m, the image centre sees the floor about half a metre away.
    assert 350 < native[240, 424] < 650
