"""The live comparison of `twin follow --live`: what it publishes per pair, and the rolling summary, including
the dynamic scenario's person region (the live run against a stock rclpy robot is in test_ros2_interop.py)."""

from __future__ import annotations

import numpy as np

from real.bag import BagReader, BagTransport
from real.follow import Pair
from real.live_gap import ComparisonTopics, LiveComparison, error_image
from scenes.contract import D435_DEPTH

K = D435_DEPTH.scaled(64, 48)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def pair(stamp: int, real_offset: float = 0.0, person: bool = False) -> Pair:
    twin = np.full((48, 64), 3.0, np.float32)
    real = twin + real_offset
    real[:4] = 0.0  # a band the real sensor misses
    mask = None
    if person:
        real[20:40, 20:40] = 1.2  # someone 1.8 m in front of the wall, which the twin lacks
        mask = np.zeros_like(twin, bool)
    return Pair(stamp, real, twin, np.eye(4), K, mask)


def test_each_pair_publishes_twin_depth_and_error_at_the_real_stamp(tmp_path):
    with BagTransport(write=tmp_path / "bag") as bag:
        live = LiveComparison(bag, "camera_depth_optical_frame", clock=Clock())
        for i in range(3):
            live.add(pair(1_000 + i, real_offset=0.1))
    topics = ComparisonTopics()
    with BagReader(tmp_path / "bag") as b:
        got = {}
        for sample, msg in b.messages():
            got.setdefault(sample.topic, []).append(msg)
    assert [m.stamp_ns for m in got[topics.twin_depth.name]] == [1000, 1001, 1002]
    err = got[topics.error.name][0]
    assert err.encoding == "32FC1" and np.isnan(err.data[:4]).all()  # invalid where the real one is
    np.testing.assert_allclose(err.data[4:], -0.1, atol=1e-5)  # twin - real
    assert got[topics.twin_camera_info.name][0].intrinsics() == K
    np.testing.assert_array_equal(error_image(pair(0).real, pair(0).twin)[4:], 0.0)


def test_the_summary_closes_each_window_with_absrel_and_the_valid_ratio_difference():
    clock = Clock()
    live = LiveComparison(None, "f", window_s=1.0, clock=clock)
    assert live.add(pair(1, real_offset=0.3)) is None  # the window is still open
    clock.t = 1.2
    s = live.add(pair(2, real_offset=0.3))
    assert s.pairs == 2 and abs(s.abs_rel - 0.3 / 3.3) < 1e-4
    assert abs(s.valid_ratio_diff - 4 / 48) < 1e-6  # the twin sees the band the real one misses
    assert s.person_coverage is None and "AbsRel 0.0909" in s.line(1.2)


def test_the_dynamic_scenario_reports_the_person_on_its_own_and_leaves_it_out_of_the_background():
    clock = Clock()
    live = LiveComparison(None, "f", dynamic=True, clock=clock)
    live.add(pair(1, person=True))
    clock.t = 1.5
    s = live.add(pair(2, person=True))
    assert abs(s.person_coverage - 400 / (48 * 64)) < 0.02  # the 20 x 20 px person
    assert abs(s.person_mae_m - 1.8) < 0.05
    assert s.abs_rel < 1e-6  # the background agrees exactly once the person is left out
    assert "person" in s.line(1.5)
