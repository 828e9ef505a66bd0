"""The planner shield: a depth planner's veto on a learned policy's actions (`twin eval --planner-shield`)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policy.commands import SHIELD_CLEARANCE_MAX_M
from policy.env_setup import EnvSetup
from policy.evaluate import EvalConfig, evaluate_policy
from policy.planner import CLEARANCE_RANGE_M, DepthPlanner
from policy.planner_shield import PlannerShield, ShieldConfig
from scenes.contract import ActionTable

SCENE = dict(scenes="real_a_two_boxes_wall", episodes=1, env=EnvSetup(max_steps=60))


def full_speed_first() -> tuple[int, np.ndarray]:
    """Values that rank full speed straight ahead first and the rest in table order."""
    table = ActionTable()
    fast = max((i for i, a in enumerate(table.actions) if a.component == "v"), key=lambda i: table.actions[i].value)
    values = -np.arange(len(table.actions), dtype=float)
    values[fast] = 1.0
    return fast, values


def test_the_shield_turns_a_dash_at_the_boxes_away_where_unshielded_it_crashes():
    fast, values = full_speed_first()
    config = EvalConfig(**SCENE)
    dash = evaluate_policy(lambda env: lambda obs, info: fast, None, config, progress=False)
    assert dash["per_episode"][0]["collision"]  # the same dash as the judge's test: into the boxes
    shield = PlannerShield(ShieldConfig(memory_frames=4))
    guarded = evaluate_policy(lambda env: shield.guard(lambda obs, info: values, env), None, config, progress=False)
    episode = guarded["per_episode"][0]
    assert not episode["collision"] and episode["length"] == 60
    summary = shield.summary()
    assert summary["memory_frames"] == 4 and summary["steps"] == 60
    # it vetoed some steps and only some: where full speed had an escape, the policy's own choice stood
    assert 0 < summary["vetoed_share"] < 1
    assert episode["actions"][fast] == round(60 * (1 - summary["vetoed_share"]))


def test_a_clearance_vetoes_an_action_whose_every_escape_grazes_an_obstacle_while_a_roomier_one_is_on_offer():
    from policy.env_setup import load_scenes
    from twin.env import TrackedNavEnv

    fast, values = full_speed_first()
    env = TrackedNavEnv(load_scenes("real_a_two_boxes_wall", 0, 1)[0], EnvSetup(max_steps=60).env_config())
    try:
        obs, info = env.reset(seed=0)
        one_frame = ShieldConfig(memory_frames=1, see_through_m=0).planner()
        for _ in range(40):  # dash at the boxes until full speed's escapes are tighter than another action's
            probe = DepthPlanner.for_env(env, one_frame)
            probe(obs, info)
            room = probe.escape_clearance
            if 0 < room[fast] < room.max():
                break
            obs, _, terminated, _, info = env.step(fast)
            assert not terminated
        else:
            pytest.fail("the dash never reached a state where full speed had a tighter escape than another action")
        between = (room[fast] + room.max()) / 2
        chosen = {c: PlannerShield(ShieldConfig(memory_frames=1, clearance_m=c, see_through_m=0)).guard(
            lambda o, i: values, env)(obs, info) for c in (0.0, between)}
    finally:
        env.close()
    assert chosen[0.0] == fast  # full speed keeps an escape: no veto
    assert chosen[between] != fast and room[chosen[between]] >= between  # the best-valued roomy one
    with pytest.raises(ValueError, match="clearance_m, see_through_m and pass_under_m >= 0"):
        ShieldConfig(clearance_m=-0.1)


class PlannerVerdicts:
    """A stand-in for a depth planner's per-action verdicts on one state (what PlannerShield.choose reads), so
    the shield's ranking can be pinned case by case; the real planner's are pinned in tests/test_planner.py."""

    def __init__(self, safe, clearance, seconds, choice=None):
        self.safe_actions, self.escape_clearance = np.array(safe, bool), np.array(clearance, float)
        self.escape_seconds = np.array(seconds, float)
        self.choice = int(self.escape_clearance.argmax()) if choice is None else choice

    def __call__(self, obs, info):
        return self.choice


def test_without_recovery_the_shield_prefers_roomy_escapes_then_any_then_the_longest_lasting_or_the_policys_own():
    shield = PlannerShield(ShieldConfig(clearance_m=0.3, recover=False))
    values = np.array([3.0, 2.0, 1.0, 0.0])  # the policy ranks action 0 first
    cases = [  # (safe, clearance, seconds) -> action
        (([1, 1, 1, 0], [0.1, 0.2, 0.4, 0], [16, 16, 16, 2]), 2),  # only action 2's escape is roomy
        (([0, 1, 1, 0], [0, 0.1, 0.2, 0], [4, 16, 16, 2]), 1),  # none roomy: the best-valued safe one
        (([0, 0, 0, 0], [0, 0, 0, 0], [1.2, 3.4, 3.4, 0.2]), 1),  # none safe: the best of the longest lasting
        (([0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]), 0),  # boxed in (or blinded): the policy's own action
        (([1, 1, 1, 1], [0.5, 0.5, 0.5, 0.5], [16, 16, 16, 16]), 0),  # all roomy: no veto
    ]
    for verdicts, expected in cases:
        assert shield.choose(values, PlannerVerdicts(*verdicts), np.zeros((1, 4, 4)), {}) == expected, verdicts
    summary = shield.summary()
    assert summary["steps"] == 5 and summary["vetoed_share"] == 0.6
    assert summary["no_safe_action_share"] == 0.4 and summary["no_roomy_escape_share"] == 0.2


def test_a_recovering_shield_lets_the_planner_choose_where_no_escape_is_roomy_and_only_there():
    shield = PlannerShield(ShieldConfig(clearance_m=0.3, recover=True))
    values = np.array([3.0, 2.0, 1.0, 0.0])
    cases = [  # (safe, clearance, seconds, the planner's choice) -> action
        (([0, 1, 1, 0], [0, 0.1, 0.2, 0], [4, 16, 16, 2], 2), 2),  # none roomy: the planner's choice, not 1
        (([1, 1, 1, 0], [0.1, 0.2, 0.4, 0], [16, 16, 16, 2], 1), 2),  # a roomy one: the policy's best of those
        (([0, 0, 0, 0], [0, 0, 0, 0], [1.2, 3.4, 3.4, 0.2], 2), 1),  # none safe: as without recovery
        (([1, 1, 1, 1], [0.5, 0.5, 0.5, 0.5], [16, 16, 16, 16], 3), 0),  # all roomy: no veto
    ]
    for verdicts, expected in cases:
        assert shield.choose(values, PlannerVerdicts(*verdicts), np.zeros((1, 4, 4)), {}) == expected, verdicts
    assert shield.summary()["recover"] is True and shield.summary()["vetoed_share"] == 0.75


def test_the_shields_ranking_keeps_the_policys_argmax_when_nothing_is_safe_and_takes_the_best_safe_one():
    from policy.agent import shielded

    q = np.array([[0.0, 3.0, 1.0]])
    assert shielded(q, np.zeros((1, 3)), 0.5).argmax() == 1  # nothing safe: no veto
    assert shielded(q, np.array([[1.0, 0.0, 1.0]]), 0.5).argmax() == 2  # the best-valued safe action


def test_a_shielded_checkpoint_reports_its_vetoes_and_shielding_a_baseline_or_a_recording_is_an_error(
        tmp_path, capsys):
    from twin.cli import main

    assert main(["eval", "lnd3qn_curriculum_randomised", "--scenes", "real_a_two_boxes_wall", "--episodes", "1",
                 "--max-steps", "20", "--planner-shield", "4", "--shield-pass-under", "0.26", "--shield-by-part",
                 "--shield-confirm-floating", "--out", str(tmp_path)]) == 0
    written = json.loads((tmp_path / "eval.json").read_text())
    assert written["planner_shield"]["memory_frames"] == 4 and written["planner_shield"]["pass_under_m"] == 0.26
    assert written["planner_shield"]["by_part"] is True and written["planner_shield"]["confirm_floating"] is True
    assert written["planner_shield"]["steps"] == written["per_episode"][0]["length"]
    assert main(["eval", "circle", "--scenes", "real_a_two_boxes_wall", "--planner-shield", "4",
                 "--out", str(tmp_path / "c")]) == 2
    assert "'circle' is a baseline: the planner shield ranks a learned policy's Q-values" in capsys.readouterr().err
    assert main(["eval", "lnd3qn_curriculum_randomised", "--recording", "tum-sample", "--planner-shield", "4",
                 "--out", str(tmp_path / "r")]) == 2
    assert "--planner-shield drives in scenes; on a recording" in capsys.readouterr().err
    assert main(["eval", "lnd3qn_curriculum_randomised", "--shield-clearance", "0.2",
                 "--out", str(tmp_path / "x")]) == 2
    assert ("--shield-clearance, --shield-see-through, --shield-pass-under, --shield-by-part, "
            "--shield-confirm-floating, --shield-confirm-all and --shield-recover need --planner-shield"
            in capsys.readouterr().err)
    assert main(["eval", "lnd3qn_curriculum_randomised", "--scenes", "real_a_two_boxes_wall", "--planner-shield",
                 "4", "--shield-see-through", "0", "--shield-pass-under", "0.26", "--out", str(tmp_path / "y")]) == 2
    assert "pass_under_m needs see_through_m > 0" in capsys.readouterr().err
    assert main(["eval", "lnd3qn_curriculum_randomised", "--scenes", "real_a_two_boxes_wall", "--planner-shield",
                 "4", "--shield-by-part", "--out", str(tmp_path / "z")]) == 2
    assert "by_part needs pass_under_m > 0" in capsys.readouterr().err
    assert main(["eval", "lnd3qn_curriculum_randomised", "--scenes", "real_a_two_boxes_wall", "--planner-shield",
                 "4", "--shield-pass-under", "0.26", "--shield-confirm-floating", "--out", str(tmp_path / "w")]) == 2
    assert "confirm_floating needs by_part" in capsys.readouterr().err
    # a setting the user did not give, from the preset, is named as the preset's
    assert main(["eval", "lnd3qn_curriculum_randomised", "--scenes", "real_a_two_boxes_wall", "--sensor", "stereo",
                 "--planner-shield", "4", "--shield-see-through", "0", "--out", str(tmp_path / "v")]) == 2
    err = capsys.readouterr().err
    assert "pass_under_m needs see_through_m > 0" in err and "the stereo preset sets pass_under_m 0.26" in err
    with pytest.raises(SystemExit):  # the planner counts distances up to CLEARANCE_RANGE_M only
        main(["eval", "lnd3qn_curriculum_randomised", "--planner-shield", "4", "--shield-clearance",
              str(CLEARANCE_RANGE_M + 0.5)])
    assert f"must be <= {CLEARANCE_RANGE_M:g}" in capsys.readouterr().err
    assert SHIELD_CLEARANCE_MAX_M == CLEARANCE_RANGE_M


def test_a_shield_that_saw_no_escape_in_most_of_its_steps_says_it_drove_blind_and_names_the_stereo_preset():
    plain, stereo = PlannerShield(ShieldConfig()), PlannerShield(ShieldConfig(pass_under_m=0.26, by_part=True))
    boxed_in, open_floor = ([0, 0, 0, 0], [0] * 4, [0] * 4), ([1] * 4, [0.5] * 4, [16] * 4)
    for shield in (plain, stereo):
        for verdicts in (boxed_in, open_floor, boxed_in, open_floor):  # half the steps boxed in: not yet blind
            shield.choose(np.array([3.0, 2.0, 1.0, 0.0]), PlannerVerdicts(*verdicts), np.zeros((1, 4, 4)), {})
        assert shield.blind_warning() is None and shield.summary()["blind"] is None
        shield.choose(np.array([3.0, 2.0, 1.0, 0.0]), PlannerVerdicts(*boxed_in), np.zeros((1, 4, 4)), {})
    assert "no escape after any action in 60 % of its 5 steps" in plain.blind_warning()
    assert plain.summary()["blind"] == plain.blind_warning() and "--shield-preset stereo" in plain.blind_warning()
    assert "--shield-preset" not in stereo.blind_warning()  # already by part: no hint to turn it on


def test_under_active_stereo_the_plain_shield_warns_it_is_blind_and_the_auto_preset_is_the_stereo_one(
        tmp_path, capsys, caplog):
    from twin.cli import main

    run = ["eval", "lnd3qn_curriculum_randomised", "--scenes", "open_few", "--sensor", "stereo", "--episodes", "1",
           "--max-steps", "12", "--planner-shield", "60"]
    assert main([*run, "--shield-preset", "plain", "--out", str(tmp_path / "plain")]) == 0
    plain = json.loads((tmp_path / "plain" / "eval.json").read_text())["planner_shield"]
    assert plain["by_part"] is False and plain["no_safe_action_share"] > 0.5
    assert plain["blind"] and plain["blind"] in caplog.text
    assert main([*run, "--out", str(tmp_path / "auto")]) == 0
    auto = json.loads((tmp_path / "auto" / "eval.json").read_text())["planner_shield"]
    assert (auto["pass_under_m"], auto["by_part"], auto["confirm_floating"]) == (0.26, True, True)
    assert auto["no_safe_action_share"] < 0.5 and auto["blind"] is None
    assert "planner shield: the stereo preset" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "expected"), [
    (["eval", "x", "--planner-shield", "60"], dict(pass_under_m=0.0, by_part=False, confirm_floating=False)),
    (["eval", "x", "--planner-shield", "60", "--sensor", "stereo"],
     dict(pass_under_m=0.26, by_part=True, confirm_floating=True)),
    (["eval", "x", "--planner-shield", "60", "--sensor", "stereo", "--no-shield-confirm-floating"],
     dict(pass_under_m=0.26, by_part=True, confirm_floating=False)),
    (["eval", "x", "--planner-shield", "60", "--sensor", "realsense", "--shield-preset", "stereo",
      "--shield-pass-under", "0.3"], dict(pass_under_m=0.3, by_part=True, confirm_floating=True)),
    (["drive-policy", "x", "--planner-shield", "60"], dict(pass_under_m=0.0, by_part=False)),
    (["drive-policy", "x", "--planner-shield", "60", "--shield-preset", "stereo"],
     dict(pass_under_m=0.26, by_part=True)),
])
def test_the_shield_preset_follows_evals_sensor_and_each_shield_option_overrides_it(argv, expected):
    from policy.commands import shield_config
    from twin.cli import build_parser

    args = build_parser().parse_args(argv)
    config = shield_config(args, getattr(args, "sensor", None) if argv[0] == "eval" else None)
    assert {k: getattr(config, k) for k in expected} == expected


def test_drive_policy_offers_no_auto_preset_and_the_cli_names_the_shields_presets(capsys):
    from policy.commands import SHIELD_PRESET_NAMES
    from policy.planner_shield import SHIELD_PRESETS
    from twin.cli import build_parser

    assert tuple(SHIELD_PRESETS) == SHIELD_PRESET_NAMES
    with pytest.raises(SystemExit):
        build_parser().parse_args(["drive-policy", "x", "--planner-shield", "60", "--shield-preset", "auto"])
    assert "invalid choice: 'auto'" in capsys.readouterr().err
