"""Skid-steer track kinematics and the slip model."""

from __future__ import annotations

import math

import pytest

from twin.track_drive import TrackDriveConfig, body_twist, integrate_planar, track_speeds

CFG = TrackDriveConfig(gauge=0.3)


def test_straight_command_drives_both_tracks_equally():
    assert track_speeds(0.8, 0.0, CFG) == (0.8, 0.8)


def test_turning_in_place_drives_tracks_opposite_by_half_the_gauge():
    left, right = track_speeds(0.0, 1.0, CFG)
    assert left == pytest.approx(-0.15) and right == pytest.approx(0.15)


@pytest.mark.parametrize("cfg", [CFG, TrackDriveConfig(gauge=0.3, slip_left=0.1, slip_right=0.2, icr_factor=1.4)])
def test_expected_slip_is_compensated_so_the_commanded_twist_results(cfg):
    v, w = body_twist(*track_speeds(0.4, math.pi / 6, cfg), cfg)
    assert v == pytest.approx(0.4) and w == pytest.approx(math.pi / 6)


def test_unexpected_slip_slows_the_robot_and_bends_its_path():
    left, right = track_speeds(1.0, 0.0, CFG)
    v, w = body_twist(left, right, CFG, actual_slip=(0.2, 0.0))
    assert v == pytest.approx(0.9)
    assert w > 0  # the slipping left track lags: the robot veers left


def test_icr_factor_needs_faster_tracks_for_the_same_turn():
    plain = track_speeds(0.0, 1.0, CFG)[1]
    skidding = track_speeds(0.0, 1.0, TrackDriveConfig(gauge=0.3, icr_factor=1.5))[1]
    assert skidding == pytest.approx(1.5 * plain)


def test_speed_limit_scales_both_tracks_and_keeps_the_curvature():
    cfg = TrackDriveConfig(gauge=0.3, max_track_speed=1.0)
    left, right = track_speeds(1.2, 2.0, cfg)
    assert max(abs(left), abs(right)) == pytest.approx(1.0)
    v, w = body_twist(left, right, cfg)
    assert w / v == pytest.approx(2.0 / 1.2)


@pytest.mark.parametrize("kwargs", [{"slip_left": 1.0}, {"slip_right": -0.1}, {"icr_factor": 0.9}, {"gauge": 0}])
def test_invalid_drive_parameters_are_rejected(kwargs):
    with pytest.raises(ValueError, match="TrackDriveConfig"):
        TrackDriveConfig(**kwargs)


def test_planar_integration_closes_a_full_circle():
    x, y, yaw = integrate_planar(0.0, 0.0, 0.0, 0.5, 1.0, 2 * math.pi)
    assert (x, y) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert yaw == pytest.approx(2 * math.pi)
