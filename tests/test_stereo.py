"""Active stereo in the twin: SAPIEN-rendered infrared pair with a projected dot pattern, matched by SGBM."""

from __future__ import annotations

import numpy as np
import pytest
from samples import open_floor, wall_ahead

from scenes.spec import Box
from twin.env import EnvConfig, TrackedNavEnv
from twin.sim import TwinSim
from twin.stereo import StereoSensor

WALL_ROWS, WALL_COLS = slice(48, 108), slice(212, 340)  # above the horizon, right of the left invalid band


def stereo_of(spec, **params):
    sim = TwinSim(spec)
    sensor = StereoSensor(params, sim)
    sim.render()
    depth = sensor.measure({}, np.random.default_rng(0))
    return sim, sensor, depth


@pytest.fixture(scope="module")
def walls():
    out = {}
    for d in (1.0, 2.0, 3.0):
        sim, sensor, depth = stereo_of(open_floor(walls=[wall_ahead(d + 0.12, height=3.0)], size=(30, 30)))
        out[d] = (depth, sensor)
        sim.close()
    return out


def test_flat_wall_depth_has_plane_fit_rms_consistent_with_d435_theory(walls):
    rms = {}
    for d, (depth, sensor) in walls.items():
        patch = depth[WALL_ROWS, WALL_COLS]
        assert (patch > 0).mean() > 0.95
        v = patch[patch > 0]
        assert v.mean() == pytest.approx(d, rel=0.1)
        rows, cols = np.nonzero(patch > 0)
        a = np.c_[rows, cols, np.ones_like(rows)].astype(np.float64)
        coef, *_ = np.linalg.lstsq(a, v.astype(np.float64), rcond=None)
        rms[d] = float(np.sqrt(np.mean((a @ coef - v) ** 2)))
        # D4xx theory: sigma_z = z^2 sigma_d / (f B), sigma_d about 0.08 px; SGBM on rendered dots is
        # within a small factor of it at this resolution.
        theory = d * d * 0.08 / (sensor.intrinsics.fx * sensor.params.baseline_m)
        assert theory / 3 < rms[d] < 3 * theory, (d, rms[d], theory)
    assert rms[1.0] < rms[2.0] < rms[3.0]  # errors grow with distance


def test_holes_appear_on_the_left_of_a_box_edge_where_the_right_imager_is_occluded():
    spec = open_floor(Box(center=(1.2, 0.0), size=(0.3, 0.3, 1.2)), walls=[wall_ahead(3.12, height=3.0)])
    sim, sensor, depth = stereo_of(spec)
    k = sensor.intrinsics
    row = int(k.cy) - 20
    # Box faces at y = +-0.15 from 1.05 m: image columns cx -+ fx * 0.15 / (1.05 - 0.12).
    left_edge = int(k.cx - k.fx * 0.15 / 0.93)
    right_edge = int(k.cx + k.fx * 0.15 / 0.93)
    band = depth[row, left_edge - 8: left_edge - 1]
    beyond = depth[row, right_edge + 2: right_edge + 9]
    assert (band == 0).mean() > 0.6  # occlusion shadow: beside the box, on its left
    assert (beyond > 0).mean() > 0.9  # nothing missing on its right
    sim.close()


def test_without_the_projector_textureless_surfaces_give_no_depth(walls):
    spec = open_floor(walls=[wall_ahead(2.12, height=3.0)], size=(30, 30))
    sim, _, depth = stereo_of(spec, projector_on=False)
    assert (depth[WALL_ROWS, WALL_COLS] > 0).mean() < 0.2
    with_projector = walls[2.0][0]
    assert (with_projector[WALL_ROWS, WALL_COLS] > 0).mean() > 0.95
    sim.close()


def test_left_border_is_invalid_as_on_a_real_d4xx(walls):
    depth = walls[1.0][0]
    assert (depth[:, :40] == 0).all()


def test_env_can_use_stereo_as_its_sensor_and_restores_the_colour_lights():
    env = TrackedNavEnv(open_floor(walls=[wall_ahead(2.0, height=2.0)]), EnvConfig(sensor="stereo"),
                        render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (4, 128, 160) and (obs[-1] > 0).mean() > 0.3
    colors = np.array([light.get_color() for light in env.sim.world.lights.values()])
    env.step(1)
    np.testing.assert_array_equal([light.get_color() for light in env.sim.world.lights.values()], colors)
    env.close()


def test_unknown_stereo_parameter_is_rejected():
    from randomization.depth_models import SensorModelError

    with pytest.raises(SensorModelError, match="no parameter 'fov'"):
        TrackedNavEnv("env1_open", EnvConfig(sensor="stereo", sensor_params={"fov": 1.0}))


def test_the_infrared_pass_waits_for_pictures_the_sim_cameras_are_still_drawing():
    sim = TwinSim(open_floor(walls=[wall_ahead(2.0)]))
    sensor = StereoSensor({}, sim)
    sim.render()
    assert all(cam.unread for cam in sim.cameras.values())
    sensor.render_ir({})
    assert not any(cam.unread for cam in sim.cameras.values())
    sim.close()
