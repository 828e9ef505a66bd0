"""Walking persons in the twin: shape, motion, obstacle avoidance, collisions, segmentation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenes.spec import Box, Floor, Person, Pose2D, SceneSpec
from twin.sim import TwinSim

ORIGIN = Pose2D()


def scene(*persons, obstacles=(), start=ORIGIN) -> SceneSpec:
    return SceneSpec(name="persons", floor=Floor((14.0, 14.0)), persons=tuple(persons), obstacles=tuple(obstacles),
                     robot_start=start)


def test_a_person_walks_its_waypoints_at_its_speed():
    sim = TwinSim(scene(Person(start=(3.0, -3.0), waypoints=((3.0, 3.0),), speed=1.0, loop=False)))
    for _ in range(5):  # 1 s
        sim.step(0.0, 0.0)
    x, y = sim.persons[0].position
    assert (x, y) == pytest.approx((3.0, -2.0), abs=0.02)
    sim.close()


def test_legs_swing_while_walking():
    sim = TwinSim(scene(Person(start=(3.0, -3.0), waypoints=((3.0, 3.0),))))
    angles = []
    for _ in range(6):
        sim.step(0.0, 0.0)
        q = sim.persons[0].legs[0].pose.q
        angles.append(2 * math.atan2(q[2], q[0]) if abs(q[3]) < 0.9 else 0.0)
    assert np.ptp(angles) > 0.3


def test_a_person_walking_into_the_robot_is_a_collision():
    sim = TwinSim(scene(Person(start=(0.0, -2.5), waypoints=((0.0, 2.5),), speed=1.2)))
    outcome = None
    for _ in range(20):
        outcome = sim.step(0.0, 0.0)
        if outcome.collided:
            break
    assert outcome.collided and outcome.collided_with == "persons[0]"
    sim.close()


def test_a_yielding_person_keeps_its_personal_space_from_the_robot_and_walks_on_once_it_has_passed():
    from twin.persons import PERSONAL_SPACE_M

    sim = TwinSim(scene(Person(start=(0.0, -2.5), waypoints=((0.0, 2.5),), speed=1.2, loop=False, yields=True)))
    for _ in range(20):  # the robot stands in the person's way
        assert not sim.step(0.0, 0.0).collided
    assert sim.clearance_distance() >= PERSONAL_SPACE_M - 0.01
    waiting_at = sim.persons[0].position
    sim.robot.set_pose(Pose2D(x=3.0, y=0.0))  # out of the way: the person walks on
    for _ in range(10):
        sim.step(0.0, 0.0)
    assert sim.persons[0].position[1] > waiting_at[1] + 1.0
    sim.close()


def test_a_waypoint_path_through_an_obstacle_makes_the_person_wait_not_walk_through():
    box = Box(center=(3.0, 0.0), size=(1.0, 2.0, 1.0))
    sim = TwinSim(scene(Person(start=(1.5, 0.0), waypoints=((4.5, 0.0),), loop=False), obstacles=[box]))
    for _ in range(20):
        sim.step(0.0, 0.0)
        x, _ = sim.persons[0].position
        assert x < 3.0 - 0.5 - 0.2
    sim.close()


def test_random_walkers_stay_clear_of_walls_and_obstacles():
    from scenes.generate import perimeter

    walls = tuple(perimeter(4.0, 4.0))
    spec = SceneSpec(name="pen", floor=Floor((4.4, 4.4)), walls=walls,
                     obstacles=(Box(center=(1.0, 1.0), size=(0.6, 0.6, 1.0)),),
                     persons=(Person(start=(-1.0, -1.0), motion="random_walk", speed=1.5),),
                     robot_start=Pose2D(1.2, -1.2, 0.0))
    sim = TwinSim(spec)
    sim.reset(rng=np.random.default_rng(0))
    positions = []
    for _ in range(150):  # 30 s
        sim.step(0.0, 0.0)
        positions.append(sim.persons[0].position)
    for x, y in positions:
        assert sim.clearance.point_distance(x, y) > 0.2
    assert np.ptp(np.asarray(positions), axis=0).min() > 1.0  # it really wandered
    sim.close()


def test_person_is_seen_by_the_depth_camera_with_its_own_label():
    sim = TwinSim(scene(Person(start=(2.5, 0.0), waypoints=((2.5, 1.0),)),
                        Person(start=(4.0, -1.5), waypoints=((4.0, -2.5),))))
    sim.render()
    labels = sim.person_labels(sim.segmentation())
    assert (labels == 1).sum() > 200 and (labels == 2).sum() > 20
    depth = sim.depth()
    # Walking along +y, the person shows the camera its side: 0.2 m half-width of the torso.
    assert np.median(depth[labels == 1]) == pytest.approx(2.5 - 0.2 - 0.12, abs=0.05)
    sim.close()


def test_clearance_counts_persons():
    sim = TwinSim(scene(Person(start=(1.5, 0.0), waypoints=((1.5, 1.0),))))
    assert sim.clearance_distance() == pytest.approx(1.5 - 0.22 - 0.215, abs=0.01)
    sim.close()
