"""Domain randomisation in TrackedNav-v0: tiers, recorded draws, replay, sensor models, bad configs."""

from __future__ import annotations

import numpy as np
import pytest
from samples import open_floor, wall_ahead

from randomization.domain import DomainRandomization
from randomization.params import RandomizationConfigError, Uniform
from scenes.generate import generate_one
from twin.env import EnvConfig, TrackedNavEnv

V_FAST = 1
DR = DomainRandomization()


@pytest.fixture(scope="module")
def cafe():
    return generate_one("cafe", 0, 0)


def test_reset_records_startup_and_reset_draws_within_their_ranges(cafe):
    env = TrackedNavEnv(cafe, EnvConfig(sensor="realsense", randomization=DR))
    _, info = env.reset(seed=0)
    drawn = info["randomization"]
    assert set(drawn["startup"]) == {"materials"}
    assert len(drawn["startup"]["materials"]) == len(cafe.walls) + len(cafe.obstacles)
    assert set(drawn["reset"]) == {"lighting", "drive", "persons", "sensor"}
    assert 0.5 <= drawn["reset"]["persons"][0]["speed"] <= 1.5
    assert 0.05 <= drawn["reset"]["sensor"]["disparity_sigma_px"] <= 0.15
    assert env.episode_metadata["randomization"] == drawn and env.episode_metadata["seed"] == 0
    env.close()


def test_startup_draws_stay_for_the_scene_while_reset_draws_change_every_episode(cafe):
    env = TrackedNavEnv(cafe, EnvConfig(randomization=DR))
    first = env.reset(seed=0)[1]["randomization"]
    second = env.reset()[1]["randomization"]
    assert second["startup"] == first["startup"]
    assert second["reset"]["lighting"] != first["reset"]["lighting"]
    env.close()


def test_same_seed_gives_same_draws_and_observations(cafe):
    runs = []
    for _ in range(2):
        env = TrackedNavEnv(cafe, EnvConfig(sensor="realsense", randomization=DR))
        obs, info = env.reset(seed=4)
        for _ in range(5):
            obs, *_ = env.step(V_FAST)
        runs.append((info["randomization"], obs))
        env.close()
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_interval_parameters_are_drawn_every_step_and_reported():
    dr = DomainRandomization(lighting={"ambient": Uniform(0.1, 0.6, "interval")})
    env = TrackedNavEnv("env1_open", EnvConfig(randomization=dr))
    env.reset(seed=0)
    values = [env.step(V_FAST)[4]["randomization"]["lighting"]["ambient"] for _ in range(3)]
    assert len(set(values)) == 3 and all(0.1 <= v <= 0.6 for v in values)
    env.close()


def test_recorded_draws_replay_the_episode_under_another_seed(cafe):
    def run(seed, options=None):
        env = TrackedNavEnv(cafe, EnvConfig(randomization=DR))
        env.reset(seed=seed, options=options)
        trace = []
        for _ in range(10):
            _, _, terminated, _, step_info = env.step(V_FAST)
            trace.append((step_info["pose"], [p.position for p in env.sim.persons]))
            if terminated:
                break
        meta = env.episode_metadata
        env.close()
        return trace, meta

    original, meta = run(3)
    replayed, _ = run(77, options={"randomization": meta["randomization"]})
    other, _ = run(77)
    assert replayed == original
    assert other != original


def test_unmodelled_track_slip_makes_a_straight_command_veer():
    dr = DomainRandomization(lighting={}, materials={}, persons={},
                             drive={"slip_left": Uniform(0.3, 0.3), "slip_right": Uniform(0.0, 0.0)})
    env = TrackedNavEnv(open_floor(size=(20, 20)), EnvConfig(randomization=dr))
    env.reset(seed=0)
    for _ in range(5):
        info = env.step(V_FAST)[4]
    assert info["pose"][2] > 0.2  # the left track slips: the robot turns left
    env.close()


def test_realsense_sensor_adds_holes_and_noise_to_observations():
    spec = open_floor(walls=[wall_ahead(3.0, height=2.0)])
    clean = TrackedNavEnv(spec, EnvConfig(sensor="clean")).reset(seed=0)[0][-1]
    noisy = TrackedNavEnv(spec, EnvConfig(sensor="realsense", sensor_params={"hole_rate": 0.01})).reset(seed=0)[0][-1]
    both = (clean > 0) & (noisy > 0)
    assert (noisy[clean > 0] == 0).mean() > 0.01
    assert 0 < np.abs(noisy[both] - clean[both]).mean() < 0.05


def test_kinect_sensor_drops_returns_beyond_its_range():
    spec = open_floor(walls=[wall_ahead(6.0, height=3.0)], size=(20, 20))
    obs = TrackedNavEnv(spec, EnvConfig(sensor="kinect")).reset(seed=0)[0][-1]
    assert obs.max() <= 4.5 and (obs[:40] == 0).all()  # the wall at 5.9 m is out of Kinect range


def test_bad_ranges_are_rejected_when_the_env_is_made():
    with pytest.raises(RandomizationConfigError, match=r"lighting\.ambient: range min 0\.9 is above max 0\.1"):
        TrackedNavEnv("env1_open", EnvConfig(randomization=DomainRandomization(
            lighting={"ambient": Uniform(0.9, 0.1)})))
    with pytest.raises(RandomizationConfigError, match=r"sensor\.sparkle: no such parameter"):
        TrackedNavEnv("env1_open", EnvConfig(sensor="realsense", randomization=DomainRandomization(
            sensor={"sparkle": Uniform(0, 1)})))
    with pytest.raises(RandomizationConfigError, match="tier must be one of"):
        TrackedNavEnv("env1_open", EnvConfig(randomization=DomainRandomization(
            drive={"slip_left": Uniform(0.0, 0.1, "weekly")})))


def test_unknown_sensor_model_is_rejected():
    from randomization.depth_models import SensorModelError

    with pytest.raises(SensorModelError, match="unknown sensor model"):
        TrackedNavEnv("env1_open", EnvConfig(sensor="sonar"))


def test_lighting_and_material_draws_change_the_colour_image_but_not_the_depth(cafe):
    from twin.snapshot import robot_portrait

    env = TrackedNavEnv(cafe, EnvConfig(randomization=DR))
    obs_a, _ = env.reset(seed=1)
    rgb_a = robot_portrait(env.sim).astype(float)
    obs_b, _ = env.reset(seed=2)
    rgb_b = robot_portrait(env.sim).astype(float)
    assert np.abs(rgb_a - rgb_b).mean() > 5.0
    # Same start, persons at their starts: the exact depth does not see lights or colours.
    np.testing.assert_array_equal(obs_a, obs_b)
    env.close()
