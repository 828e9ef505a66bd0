"""The hand-written baselines: the depth planner's view of the world, the planners' driving, `twin eval` by name."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from samples import open_floor, wall_ahead

from policy.planner import CLEARANCE_RANGE_M, DepthPlanner, MapPlanner, PlannerConfig, _place
from scenes.geometry import ClearanceMap
from scenes.spec import Box, Pose2D
from twin.env import TrackedNavEnv

FAST = 1  # the paper's table: action 1 sets v = 1.2 m/s


def boxes_and_wall():
    return open_floor(Box(center=(2.5, 0.8), size=(0.5, 0.5, 0.5)), Box(center=(3.0, -1.0), size=(0.4, 0.6, 1.0)),
                      walls=[wall_ahead(5.0)], size=(14.0, 14.0))


def to_world(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([x + c * points[:, 0] - s * points[:, 1], y + s * points[:, 0] + c * points[:, 1]], axis=1)


def test_the_depth_planners_obstacle_points_lie_on_the_scenes_obstacles_and_follow_the_robot():
    spec = boxes_and_wall()
    truth = ClearanceMap(spec)  # the spec's own footprints, not the planner's view of them
    env = TrackedNavEnv(spec)
    planner = DepthPlanner.for_env(env)
    obs, info = env.reset(seed=0)
    planner(obs, info)
    seen = to_world(planner.obstacle_points, info["pose"])
    # Cells are 5 cm; the grid distance is good to 4 cm.
    assert np.mean(truth.points_distance(seen) <= 0.1) > 0.97
    for centre, reach in (((2.5, 0.8), 0.4), ((3.0, -1.0), 0.45)):  # both boxes and the wall are seen
        assert (np.hypot(*(seen - centre).T) < reach).sum() >= 5
    assert (seen[:, 0] > 4.9).sum() >= 5
    # Straight on at 1.2 m/s for 1 s: the first frame's points, moved by dead reckoning, are still on the
    # obstacles where the physics put the robot.
    for _ in range(5):
        obs, _, terminated, _, info = env.step(FAST)
        assert not terminated
        planner(obs, info)
    remembered = to_world(planner.obstacle_points, info["pose"])
    assert np.mean(truth.points_distance(remembered) <= 0.1) > 0.97
    assert info["pose"][0] > 1.0
    env.close()


def test_the_footprints_distance_to_the_points_is_true_within_the_clearance_range_and_at_least_it_beyond():
    env = TrackedNavEnv(boxes_and_wall())
    planner = DepthPlanner.for_env(env)
    obs, info = env.reset(seed=0)
    planner(obs, info)
    env.close()
    points = planner.obstacle_points
    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(-3, 8, 3000), rng.uniform(-6, 6, 3000), rng.uniform(-np.pi, np.pi, 3000)])
    found = planner._nearest(poses)
    outline = _place(planner._body, poses)
    true = np.sqrt(((outline[:, :, None] - points[None, None]) ** 2).sum(-1)).min(axis=(1, 2))
    near, cell = true < CLEARANCE_RANGE_M, planner.config.cell_m
    assert near.sum() > 500 and (~near).sum() > 500
    # the grid's cells and the remembered points' are offset, and a cell is taken off: short, never a cell long
    assert np.all(found[near] >= true[near] - 3 * cell) and np.all(found[near] <= true[near] + cell)
    assert np.all(found[~near] >= CLEARANCE_RANGE_M - 2 * cell)


def test_remembered_points_the_newest_frame_sees_through_are_forgotten_and_those_out_of_its_view_kept():
    spec = boxes_and_wall()
    truth = ClearanceMap(spec)
    env = TrackedNavEnv(spec)
    obs, info = env.reset(seed=0)
    planners = {m: DepthPlanner.for_env(env, PlannerConfig(see_through_m=m)) for m in (0.0, 0.2)}
    control_dt = 1.0 / env.config.sim.control_hz
    env.close()
    speckled = obs.copy()
    speckled[-1, 50:53, 80:83] = 1.5  # flying pixels 1.5 m ahead, 0.2-0.4 m up, where the wall is 5 m away
    for planner in planners.values():
        planner(speckled, {**info, "step": 0, "command": (0.0, 0.0)})
        planner(obs, {**info, "step": 1, "command": (0.0, 0.0)})  # standing still, the next frame is clean

    def off_obstacles(points: np.ndarray) -> int:
        return int((truth.points_distance(to_world(points, info["pose"])) > 0.15).sum())

    assert off_obstacles(planners[0.0].obstacle_points) > 0  # kept for the whole memory
    assert off_obstacles(planners[0.2].obstacle_points) == 0  # the clean frame saw the wall through it
    # A quarter turn left in one step, to a frame of nothing within 9 m: the box ahead-left is now on the
    # right, out of view, and is kept (no frame saw through it).
    carving = planners[0.2]
    carving(np.full_like(obs, 9.0), {**info, "step": 2, "command": (0.0, np.pi / 2 / control_dt)})
    beside = np.hypot(*(carving.obstacle_points - (0.8, -2.5)).T) < 0.4
    assert beside.sum() >= 5


def test_points_above_the_robot_with_open_floor_seen_under_them_go_and_floor_standing_ones_stay():
    from scenes.geometry import leg_positions
    from scenes.spec import Chair

    # A box stands on the floor; a chair's seat and back stand on thin legs, which are all the robot can hit.
    box, chair = Box(center=(1.5, 0.6), size=(0.4, 0.4, 0.5)), Chair(center=(1.6, -0.6))
    spec = open_floor(box, chair, walls=[wall_ahead(4.0)], size=(14.0, 14.0))
    env = TrackedNavEnv(spec)
    obs, info = env.reset(seed=0)
    config = PlannerConfig(see_through_m=0.2)
    planners = {m: DepthPlanner.for_env(env, dataclasses.replace(config, pass_under_m=m)) for m in (0.0, 0.26)}
    env.close()
    still = {**info, "command": (0.0, 0.0), "motion": (0.0, 0.0, 0.0)}
    # Active stereo's mismatches: a blob 0.3 m from the camera, 0.35-0.45 m up, over the floor; in its
    # columns the frame sees the floor and the wall beyond (a new blob), or nothing (a remembered one).
    floating, hidden = obs.copy(), obs.copy()
    floating[-1, 4:14, 50:110] = 0.3
    hidden[-1, 4:14, 50:110] = 0.3
    hidden[-1, 14:, 50:110] = 0.0
    near = lambda points: int((points[:, 0] < 0.8).sum())  # noqa: E731 (the robot's front is at 0.22 m)
    for planner in planners.values():
        planner(floating, {**still, "step": 0})
    assert near(planners[0.0].obstacle_points) >= 3 and near(planners[0.26].obstacle_points) == 0
    for planner in planners.values():
        planner(hidden, {**still, "step": 0})
        planner(obs, {**still, "step": 1})  # the next frame sees the floor under the remembered blob
    assert near(planners[0.0].obstacle_points) >= 3 and near(planners[0.26].obstacle_points) == 0
    for planner in planners.values():
        planner(obs, {**still, "step": 0})
    passing, plain = (to_world(planners[m].obstacle_points, info["pose"]) for m in (0.26, 0.0))
    legs = np.array(leg_positions(chair))

    def on_chair(points: np.ndarray) -> tuple[int, int]:
        """(points of the chair within 0.1 m of a leg, the others: its seat and back, in the air)."""
        chair_points = points[np.hypot(*(points - chair.center).T) < 0.35]
        by_leg = np.hypot(*(chair_points[:, None] - legs[None]).transpose(2, 0, 1)).min(axis=1) < 0.1
        return int(by_leg.sum()), int((~by_leg).sum())

    assert on_chair(plain)[1] >= 10  # without it the seat and back are obstacles down to the floor
    assert on_chair(passing)[0] >= 2 and on_chair(passing)[1] == 0  # with it, the legs are left
    assert (np.hypot(*(passing - box.center).T) < 0.35).sum() >= 10  # and the box, which stands on the floor
    with pytest.raises(ValueError, match="pass_under_m"):
        PlannerConfig(pass_under_m=0.26)  # it sees past the space under a point: it needs see_through_m


def test_a_low_point_floating_over_open_floor_blocks_only_the_parts_of_the_robot_that_reach_its_height():
    from twin.robot import read_collision_boxes

    env = TrackedNavEnv(open_floor(walls=[wall_ahead(4.0)], size=(14.0, 14.0)))
    obs, info = env.reset(seed=0)
    k, mount = env.config.sim.camera.policy_intrinsics(), env.sim.robot.optical_in_base()
    config = PlannerConfig(see_through_m=0.2, pass_under_m=0.26)
    planners = {by_part: DepthPlanner.for_env(env, dataclasses.replace(config, by_part=by_part))
                for by_part in (False, True)}
    env.close()

    def with_blob(at: tuple[float, float, float], floor_hidden: bool = False) -> np.ndarray:
        """The frame with a 7x7 px blob at base-frame point `at` (active stereo's mismatches at the camera's
        own height), over the floor the frame sees, or over nothing (a floor-standing obstacle's top)."""
        local = np.linalg.inv(mount) @ np.array([*at, 1.0])
        u, v = round(k.fx * local[0] / local[2] + k.cx), round(k.fy * local[1] / local[2] + k.cy)
        frame = obs.copy()
        frame[-1, v - 3:v + 4, u - 3:u + 4] = local[2]
        if floor_hidden:
            frame[-1, v + 4:, u - 3:u + 4] = 0.0
        return frame

    def safe(frame: np.ndarray) -> dict[bool, int]:
        for planner in planners.values():
            planner(frame, {**info, "motion": (0.0, 0.0, 0.0), "step": 0})
        return {by_part: int(planner.safe_actions.sum()) for by_part, planner in planners.items()}

    assert safe(obs) == {False: 7, True: 7}  # open floor, a wall 4 m ahead
    # 0.28 m ahead of the camera, 0.23 m up, in the left track's path but beside the camera and its pan base:
    # with the whole footprint it blocks every manoeuvre; by part, only the parts as high as it count
    assert safe(with_blob((0.40, 0.20, 0.23))) == {False: 0, True: 7}
    # the same blob with nothing seen under it may stand on the floor, and blocks the whole footprint
    assert safe(with_blob((0.40, 0.20, 0.23), floor_hidden=True)) == {False: 0, True: 0}
    # floating straight ahead of the camera at its own height, it is still in the camera's way
    assert safe(with_blob((0.40, 0.0, 0.245))) == {False: 0, True: 0}
    # once seen floating, a point stays so out of view (the next frame sees nothing there)
    safe(with_blob((0.40, 0.20, 0.23)))
    planners[True](np.zeros_like(obs), {**info, "motion": (0.0, 0.0, 0.0), "step": 1})
    assert planners[True].safe_actions.all()
    # with the head moved, the parts read at rest no longer hold: the whole footprint counts again
    moved = mount.copy()
    moved[:3, 3] += (0.0, 0.05, 0.0)
    planners[True].set_mount(moved)
    planners[True](np.zeros_like(obs), {**info, "motion": (0.0, 0.0, 0.0), "step": 2})
    assert not planners[True].safe_actions.any()
    # and so for a live robot's planner built while its head is away from rest (the URDF's rest holds the parts)
    live = DepthPlanner.for_robot(env.config.actions, k, 0.2, dataclasses.replace(config, by_part=True),
                                  optical_in_base=moved)
    live(with_blob((0.40, 0.20, 0.23)), {**info, "motion": (0.0, 0.0, 0.0), "step": 0})
    assert not live.safe_actions.any()
    live.set_mount(mount)  # back at rest
    live(with_blob((0.40, 0.20, 0.23)), {**info, "motion": (0.0, 0.0, 0.0), "step": 0})
    assert live.safe_actions.all()
    with pytest.raises(ValueError, match="by_part needs pass_under_m"):
        PlannerConfig(see_through_m=0.2, by_part=True)
    with pytest.raises(ValueError, match="by_part needs the robot's parts"):
        DepthPlanner(env.config.actions, k, mount, (0.43, 0.37), 0.2, dataclasses.replace(config, by_part=True))
    assert len(read_collision_boxes(str(env.sim.robot.urdf))) == 5  # tracks, chassis, pan base, camera


def sightings_of_a_blob(configs: dict[bool, PlannerConfig], at_base: tuple[float, float, float]):
    """Open floor with a wall 4 m ahead: its first frame, that frame with a 7x7 blob of depth at the base-frame
    point `at_base`, and safe(frames) -> {key: safe actions} after a planner of each config has planned on
    `frames`, from its own step 0, the robot standing still."""
    env = TrackedNavEnv(open_floor(walls=[wall_ahead(4.0)], size=(14.0, 14.0)))
    obs, info = env.reset(seed=0)
    k, mount = env.config.sim.camera.policy_intrinsics(), env.sim.robot.optical_in_base()
    planners = {key: DepthPlanner.for_env(env, config) for key, config in configs.items()}
    env.close()
    local = np.linalg.inv(mount) @ np.array([*at_base, 1.0])
    u, v = round(k.fx * local[0] / local[2] + k.cx), round(k.fy * local[1] / local[2] + k.cy)
    blob = obs.copy()
    blob[-1, v - 3:v + 4, u - 3:u + 4] = local[2]

    def safe(frames: list[np.ndarray]) -> dict[bool, int]:
        for step, frame in enumerate(frames):
            for planner in planners.values():
                planner(frame, {**info, "motion": (0.0, 0.0, 0.0), "step": step})
        return {key: int(planner.safe_actions.sum()) for key, planner in planners.items()}

    return obs, blob, safe


def test_a_floating_point_seen_in_one_frame_only_never_counts_and_one_seen_in_two_frames_running_does():
    config = PlannerConfig(see_through_m=0.2, pass_under_m=0.26, by_part=True)
    # straight ahead of the camera at its own height, over open floor: in the camera's way (by part too)
    obs, blob, safe = sightings_of_a_blob(
        {confirm: dataclasses.replace(config, confirm_floating=confirm) for confirm in (False, True)},
        (0.40, 0.0, 0.245))
    assert safe([blob]) == {False: 0, True: 7}  # seen once: not yet
    assert safe([blob, blob]) == {False: 0, True: 0}  # seen again the next frame: it counts
    assert safe([blob, obs, blob, obs, blob]) == {False: 0, True: 7}  # flickering, never twice running
    # once confirmed, it is remembered where the next frame sees nothing (seen through, it would go)
    assert safe([blob, blob, np.zeros_like(obs)]) == {False: 0, True: 0}
    with pytest.raises(ValueError, match="confirm_floating needs by_part"):
        PlannerConfig(see_through_m=0.2, pass_under_m=0.26, confirm_floating=True)


def test_with_confirm_all_a_standing_point_seen_in_one_frame_only_never_counts_and_one_seen_twice_does():
    # low in front of the tracks, lower than any part's top: never floating, so confirm_floating would pass it
    obs, blob, safe = sightings_of_a_blob(
        {confirm: PlannerConfig(see_through_m=0.2, confirm_all=confirm) for confirm in (False, True)},
        (0.60, 0.0, 0.08))
    open_floor_safe = safe([obs, obs])
    assert open_floor_safe == {False: 7, True: 7}
    blocked = safe([obs, blob])[False]
    assert blocked < 7  # the point is in the way
    assert safe([obs, blob]) == {False: blocked, True: 7}  # seen once: not yet
    assert safe([obs, blob, blob]) == {False: blocked, True: blocked}  # seen again the next frame: it counts
    assert safe([obs, blob, obs, blob, obs, blob])[True] == 7  # flickering, never twice running


@pytest.mark.parametrize("planner_type", [DepthPlanner, MapPlanner])
def test_a_planner_keeps_the_robot_off_the_walls_of_a_small_room_where_full_speed_crashes(planner_type):
    room = open_floor(walls=[wall_ahead(2.0)], size=(5.0, 5.0), start=Pose2D(-0.5, 0.0, 0.0))
    env = TrackedNavEnv(room)
    env.reset(seed=0)
    for _ in range(20):  # the control: straight on at full speed hits the wall within seconds
        *_, terminated, _, info = env.step(FAST)
        if terminated:
            break
    assert terminated and info["step"] < 15
    planner = planner_type.for_env(env)
    obs, info = env.reset(seed=0)
    for _ in range(150):  # 30 s: more than two laps of the room
        obs, _, terminated, _, info = env.step(planner(obs, info))
        assert not terminated, f"{planner_type.__name__} hit {info['collided_with']}"
    assert info["closest_obstacle_distance"] > 0.0
    env.close()


def test_the_oracle_steers_round_a_person_standing_in_its_way():
    from scenes.spec import Person

    standing = Person(start=(2.0, 0.0), waypoints=((2.0, 0.0),), loop=False, speed=0.5)
    spec = dataclasses.replace(open_floor(size=(14.0, 14.0)), persons=(standing,))
    env = TrackedNavEnv(spec)
    env.reset(seed=0)
    for _ in range(15):  # the control: straight on at full speed walks into the person
        *_, terminated, _, info = env.step(FAST)
        if terminated:
            break
    assert terminated and info["collided_with"].startswith("persons")
    oracle = MapPlanner.for_env(env)
    obs, info = env.reset(seed=0)
    for _ in range(40):
        obs, _, terminated, _, info = env.step(oracle(obs, info))
        assert not terminated, f"the oracle hit {info['collided_with']}"
    env.close()


def test_a_planner_config_with_an_impossible_roll_out_is_refused():
    with pytest.raises(ValueError, match="rollout_dt"):
        PlannerConfig(rollout_dt=0.0)
    with pytest.raises(ValueError, match="memory_frames"):
        PlannerConfig(memory_frames=0)


def test_twin_eval_runs_a_baseline_by_name_and_names_it_in_the_summary(tmp_path):
    from twin.cli import main

    out = tmp_path / "eval"
    assert main(["eval", "oracle", "--scenes", "open_few", "--episodes", "1", "--max-steps", "15",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "eval.json").read_text())
    assert summary["checkpoint"] == "oracle" and summary["episodes"] == 1
    assert summary["per_episode"][0]["length"] == 15 and summary["success_rate"] == 1.0
    assert summary["per_episode"][0]["hit"] == ""


def test_the_depth_planner_warns_when_phantom_points_beside_it_block_every_manoeuvre(caplog):
    env = TrackedNavEnv(open_floor(size=(14.0, 14.0)))
    planner = DepthPlanner.for_env(env)
    obs, info = env.reset(seed=0)
    with caplog.at_level("WARNING", logger="policy.planner"):
        planner(obs, info)
        assert "driving blind" not in caplog.text  # an empty floor blocks nothing
        phantom = obs.copy()
        phantom[-1, -20:, :] = 0.25  # the near floor read 25 cm away, as stereo mismatches do
        planner(phantom, info)
    assert "driving blind" in caplog.text
    env.close()


def test_an_evaluations_planner_config_reaches_the_depth_planner():
    from policy.evaluate import baseline_policy

    env = TrackedNavEnv(open_floor())
    env.reset(seed=0)
    planner = baseline_policy("planner", env, np.random.default_rng(0), PlannerConfig(memory_frames=3))
    env.close()
    assert isinstance(planner, DepthPlanner) and planner.config.memory_frames == 3


def test_the_circle_baseline_reads_no_depth_and_drives_the_tables_smallest_circle():
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate
    from scenes.contract import ActionTable
    from twin.drive import circle_policy
    from twin.env import EnvConfig

    table = ActionTable()
    env = TrackedNavEnv(open_floor(), EnvConfig(max_steps=80))
    obs, info = env.reset(seed=0)
    act, xy = circle_policy(table), []
    for _ in range(75):  # a lap at pi/6 rad/s takes 12 s, 60 steps
        obs, _, terminated, _, info = env.step(act(np.zeros_like(obs), info))  # blind: depth unused
        assert not terminated, info["collided_with"]
        xy.append(info["pose"][:2])
    env.close()
    v = min(a.value for a in table.actions if a.component == "v")
    w = max(a.value for a in table.actions if a.component == "w")
    assert info["command"] == pytest.approx((v, w))
    x, y = np.array(xy[5:]).T  # past the tracks' start-up
    # Least-squares circle: x^2 + y^2 + D x + E y + F = 0.
    (d, e, f), *_ = np.linalg.lstsq(np.stack([x, y, np.ones_like(x)], 1), -(x ** 2 + y ** 2), rcond=None)
    radius = np.sqrt(d ** 2 / 4 + e ** 2 / 4 - f)
    assert radius == pytest.approx(v / w, rel=0.15)
    assert np.abs(np.hypot(x + d / 2, y + e / 2) - radius).max() < 0.1 * radius  # one circle, held
    summary = evaluate("circle", EvalConfig(scenes="arena", episodes=1, env=EnvSetup(max_steps=15)), progress=False)
    assert summary["checkpoint"] == "circle" and summary["turn_reversals_per_100_steps"] == 0
    left = next(i for i, a in enumerate(table.actions) if a.component == "w" and a.value == w)
    assert summary["action_share"][left] == 1.0


def test_a_judging_planner_agrees_with_its_twin_blames_a_dash_at_a_wall_on_the_policy_and_not_a_circles_crash(
        tmp_path):
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate, evaluate_policy
    from scenes.contract import ActionTable
    from twin.cli import main

    # the planner baseline and its judge both remember 4 frames: the same planner, so they must agree
    config = EvalConfig(scenes="real_a_two_boxes_wall", episodes=1, env=EnvSetup(max_steps=60),
                        planner=PlannerConfig(memory_frames=4), judge_memory=4)
    itself = evaluate("planner", config, progress=False)["judged"]
    assert itself == {"memory_frames": 4, "driver": "policy", "steps": 60, "agreement": 1.0, "unsafe_choice_share": 0.0,
                      "no_safe_action_share": itself["no_safe_action_share"],
                      "crashes": {"refused_escape": 0, "unforeseen": 0, "no_escape_seen": 0},
                      "refused_escape_steps_before_crash": []}
    # full speed straight at the boxes: the planner offered a turn away and the policy refused it
    table = ActionTable()
    fast = max((i for i, a in enumerate(table.actions) if a.component == "v"), key=lambda i: table.actions[i].value)
    dash = evaluate_policy(lambda env: lambda obs, info: fast, None, config, progress=False)
    assert dash["per_episode"][0]["collision"] and dash["judged"]["crashes"]["refused_escape"] == 1
    steps = dash["per_episode"][0]["length"]
    assert dash["per_episode"][0]["judged"] == {"steps": steps, "unsafe_choices": 1, "last_escape_at": steps - 2,
                                                "last_escape_taken": False}
    assert dash["judged"]["refused_escape_steps_before_crash"] == [3]  # an escape 3 steps before the crash
    # the blind circle never took an action the planner found unsafe, yet drove where no escape was: the
    # crash came from what the planner's four frames did not show at its last escape
    circle = evaluate("circle", config, progress=False)
    judged, episode = circle["judged"], circle["per_episode"][0]
    assert episode["collision"] and judged["steps"] == episode["length"]
    assert judged["agreement"] < 0.5 and judged["no_safe_action_share"] > 0.2
    assert judged["crashes"] == {"refused_escape": 0, "unforeseen": 1, "no_escape_seen": 0}
    assert episode["judged"]["unsafe_choices"] == 0 and episode["judged"]["last_escape_taken"]
    assert judged["refused_escape_steps_before_crash"] == []
    assert "judged" not in evaluate("circle", dataclasses.replace(config, judge_memory=0), progress=False)
    assert main(["eval", "circle", "--scenes", "real_a_two_boxes_wall", "--episodes", "1", "--max-steps", "60",
                 "--judge-memory", "4", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "eval.json").read_text())["judged"] == judged


def test_a_driving_judge_takes_the_wheel_and_scores_the_policys_choices_on_the_planners_own_states(tmp_path):
    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate, evaluate_policy
    from scenes.contract import ActionTable
    from twin.cli import main

    planner_run = evaluate("planner", EvalConfig(scenes="real_a_two_boxes_wall", episodes=1,
                                                 env=EnvSetup(max_steps=60), planner=PlannerConfig(memory_frames=4)),
                           progress=False)
    config = EvalConfig(scenes="real_a_two_boxes_wall", episodes=1, env=EnvSetup(max_steps=60), judge_memory=4,
                        judge_drives=True)
    table = ActionTable()
    fast = max((i for i, a in enumerate(table.actions) if a.component == "v"), key=lambda i: table.actions[i].value)
    # the full-speed dash crashes when it drives (the test above); driven by its judge, it drives the planner's
    # episode, and agrees exactly where the planner chose full speed too
    scored = evaluate_policy(lambda env: lambda obs, info: fast, None, config, progress=False)
    ours, theirs = scored["per_episode"][0], planner_run["per_episode"][0]
    assert (ours["length"], ours["collision"], ours["actions"]) == (theirs["length"], theirs["collision"],
                                                                     theirs["actions"])
    judged = scored["judged"]
    assert scored["driver"] == "judging planner" and judged["driver"] == "planner"
    assert judged["agreement"] == round(theirs["actions"][fast] / theirs["length"], 4) < 1.0
    # its own choices are counted apart from the planner's, and the planner's crashes get no verdict
    assert judged["policy_action_share"] == [1.0 if i == fast else 0.0 for i in range(len(table.actions))]
    assert "crashes" not in judged and ours["judged"]["policy_actions"][fast] == ours["length"]
    assert judged["unsafe_choice_share"] == round(ours["judged"]["unsafe_choices"] / ours["length"], 4)
    assert main(["eval", "circle", "--scenes", "real_a_two_boxes_wall", "--episodes", "1", "--max-steps", "60",
                 "--judge-memory", "4", "--judge-drives", "--out", str(tmp_path)]) == 0
    written = json.loads((tmp_path / "eval.json").read_text())
    assert written["driver"] == "judging planner" and written["per_episode"][0]["actions"] == theirs["actions"]
    with pytest.raises(ValueError, match="judge_drives needs a judge"):
        dataclasses.replace(config, judge_memory=0)
