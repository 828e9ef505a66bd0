"""The `twin` command line, run as a user would: real processes, real files, exit codes and messages."""

from __future__ import annotations

import argparse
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


def commands(parser=None, path=()) -> list[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """Every command of the `twin` parser tree, leaves and groups, with its path."""
    from twin.cli import build_parser

    parser = parser or build_parser()
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.append(((*path, name), sub))
                out += commands(sub, (*path, name))
    return out


COMMANDS = [path for path, _ in commands()]


def run_main(argv: list[str], capsys) -> tuple[int, str]:
    """(exit code, stderr) of `twin ARGV` run in this process, whether it exits or returns."""
    from twin.cli import main

    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


def test_help_lists_every_command_with_a_one_line_summary():
    out = twin("--help")
    assert out.returncode == 0
    top = {path[0] for path in COMMANDS}
    assert len(top) >= 17 and all(name in out.stdout for name in top)
    from twin.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert all(choice.help for choice in sub._choices_actions)  # a summary beside each name


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_every_command_answers_help(path, capsys):
    from twin.cli import main

    with pytest.raises(SystemExit) as done:
        main([*path, "--help"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: twin {' '.join(path)}")


def test_a_field_docstring_with_a_percent_sign_reaches_help_as_written(tmp_path, monkeypatch):
    from twin.options import field_help

    (tmp_path / "percent_doc.py").write_text('class Config:\n    share: float = 0.5\n'
                                             '    """Half the frames (50 % of them), 0%o oddities kept."""\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    parser = argparse.ArgumentParser(prog="x")
    parser.add_argument("--share", default=0.5, help=field_help("percent_doc", "Config", "share"))
    assert "Half the frames (50 % of them), 0%o oddities kept (default 0.5)" in " ".join(parser.format_help().split())


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_every_option_with_a_default_says_it_in_its_help(path):
    parser = dict(commands())[path]
    missing = [a.option_strings[0] for a in parser._actions
               if a.option_strings and a.default not in (None, False, "", argparse.SUPPRESS, [])
               and "default" not in (a.help or "")]
    assert not missing, f"twin {' '.join(path)}: {missing}"


@pytest.mark.parametrize("argv", [
    ["train", "--steps", "-5"], ["train", "--episodes", "-1"], ["train", "--tau", "-1"], ["train", "--lr", "0"],
    ["train", "--gamma", "1"], ["train", "--gamma", "0"],
    ["eval", "random", "--episodes", "0"], ["sim-robot", "env1_open", "--duration", "-1"],
    ["record", "out/x", "--duration", "-1"], ["drive", "env1_open", "--steps", "-5"],
    ["drive", "env1_open", "--sensor", "sonar"], ["sim-robot", "env1_open", "--sensor", "sonar"],
    ["ros", "doctor", "--wait", "0"], ["follow", "--live", "--scene", "env1_open", "--out", "o", "--duration", "-2"],
    ["scenes", "generate", "--family", "cafe", "--count", "0", "--out", "o"], ["demo", "--train-steps", "-1"],
])
def test_bad_input_is_one_line_and_exit_2(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing may be written, but if it were, not into the checkout
    code, err = run_main(argv, capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("twin"), err
    assert not list(tmp_path.iterdir())  # refused before anything was written


@pytest.mark.parametrize("path", [p for p in COMMANDS if not dict(commands())[p]._subparsers], ids=" ".join)
def test_every_command_refuses_an_unknown_option_in_one_line(path, capsys):
    code, err = run_main([*path, "--no-such-option"], capsys)
    # Missing arguments are named first where the command has required ones.
    assert code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("twin"), err
    assert "--no-such-option" in err or "required" in err, err


def test_a_flag_that_cannot_work_is_refused(tmp_path):
    out = twin("drive", "env1_open", "--sensor", "stereo", "--native", "--steps", "1", "--out", str(tmp_path))
    assert out.returncode == 2 and "--native with --sensor stereo" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "drive.webm").exists()


def test_scenes_list_names_all_builtins():
    out = twin("scenes", "list")
    assert out.returncode == 0
    assert {line.split()[0] for line in out.stdout.splitlines()} >= {"env1_open", "env2_office", "env3_cafe"}


def test_scenes_show_writes_its_map_under_out_by_default(tmp_path):
    out = twin("scenes", "show", "env1_open", cwd=tmp_path)
    assert out.returncode == 0 and (tmp_path / "out" / "scenes" / "env1_open_map.png").exists()
    assert not list(tmp_path.glob("*.png"))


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


@pytest.mark.parametrize("fmt", ["webm", "mp4", "gif"])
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
    video = (tmp_path / "drive.webm").read_bytes()
    # A WebM (Matroska EBML header) holding VP9: what browsers play, unlike OpenCV's MPEG-4 Part 2 MP4.
    assert "render device" in out.stdout and video[:4] == b"\x1a\x45\xdf\xa3" and b"V_VP9" in video[:4096]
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


def test_values_that_start_with_a_dash_are_read_as_values_not_options():
    from twin.cli import build_parser, join_dashed_values

    argv = join_dashed_values(["scenes", "from-scan", "in", "--world-up", "-y", "--out", "o.yaml"])
    assert build_parser().parse_args(argv).world_up == "-y"
    argv = join_dashed_values(["follow", "bag", "--scene", "s", "--out", "o", "--initial-pose", "-3,0,0"])
    assert build_parser().parse_args(argv).initial_pose == "-3,0,0"
