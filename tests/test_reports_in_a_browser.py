"""The gap and calibration reports, opened in a real headless browser (Debian's chromium): the page renders,
no script or console error, every image loads. A broken base64 image or a script error would fail this."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from browser import browser, open_page
from test_gap import person_pairs

from real.pairs_io import PairWriter
from real.tum import bundled_sample

pytestmark = pytest.mark.skipif(browser() is None, reason="chromium not installed (scripts/test.sh installs it)")


def twin_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "twin.cli", *args], capture_output=True, text=True, timeout=600)


def check(page) -> dict:
    seen = open_page(page)
    assert seen["errors"] == [] and seen["console"] == [], seen
    assert seen["images"] and all(i["ok"] and i["width"] > 100 for i in seen["images"]), seen["images"]
    assert seen["text_length"] > 200
    return seen


def test_the_gap_report_renders_with_every_image_and_no_error(tmp_path):
    with PairWriter(tmp_path / "pairs", "folder") as w:
        for p in person_pairs(4):
            w.write(p)
    run = twin_cli("gap", f"person_walk={tmp_path / 'pairs'}", f"tum={bundled_sample()}", "--out",
                   str(tmp_path / "report"))
    assert run.returncode == 0, run.stderr
    seen = check(tmp_path / "report" / "report.html")
    assert seen["title"] == "Real vs twin depth gap" and len(seen["images"]) >= 4


def test_the_calibration_report_renders_with_every_image_and_no_error(tmp_path):
    with PairWriter(tmp_path / "pairs", "folder") as w:
        for p in person_pairs(4, person=False):
            p.real = np.where(p.real > 0, p.real + np.random.default_rng(0).normal(0, 0.01, p.real.shape), 0)
            w.write(p)
    run = twin_cli("calibrate", str(tmp_path / "pairs"), "--out", str(tmp_path / "cal"), "--max-frames", "2")
    assert run.returncode == 0, run.stderr
    check(tmp_path / "cal" / "calibration.html")
