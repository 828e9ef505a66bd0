"""`twin train`: train DQN / DDQN / D3QN / LND3QN in the twin."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from twin.options import COUNT, NONNEGATIVE_INT, POSITIVE, SENSORS, field_help, number

TRAIN = ("policy.config", "TrainConfig")
ENV = ("policy.env_setup", "EnvSetup")
AGENT = ("policy.agent", "AgentConfig")
SHIELD = ("policy.planner_shield", "ShieldConfig")

if TYPE_CHECKING:
    from policy.config import TrainConfig
    from policy.planner_shield import ShieldConfig


def add_env_setup_options(p: argparse.ArgumentParser, sensor: str = "clean", randomize: bool = False) -> None:
    """--max-steps, --sensor, --randomize, --sensor-profile: the EnvSetup training and evaluation share."""
    p.add_argument("--max-steps", type=COUNT, default=500, help=field_help(*ENV, "max_steps"))
    p.add_argument("--sensor", choices=SENSORS, default=sensor, help=field_help(*ENV, "sensor"))
    p.add_argument("--randomize", action=argparse.BooleanOptionalAction, default=randomize,
                   help=field_help(*ENV, "randomize"))
    p.add_argument("--sensor-profile", default="", metavar="YAML", help=field_help(*ENV, "sensor_profile", "none"))


SHIELD_PRESET_NAMES = ("plain", "stereo")
"""The names of policy.planner_shield.SHIELD_PRESETS, here so that `--help` imports no torch."""
SHIELD_CLEARANCE_MAX_M = 2.0
"""policy.planner.CLEARANCE_RANGE_M, the most --shield-clearance can ask (a test pins the two together)."""


def add_planner_shield_options(p: argparse.ArgumentParser, knows_sensor: bool = False) -> None:
    """--planner-shield, --shield-preset and the --shield-* options (ShieldConfig), for `twin eval` and `twin
    drive-policy`; `shield_config` reads them. Where the command has --sensor (knows_sensor), the preset
    follows it by default."""
    p.add_argument("--planner-shield", type=NONNEGATIVE_INT, default=0, metavar="FRAMES",
                   help="a depth planner remembering FRAMES frames vetoes the policy's action where it finds no "
                        "escape after it but one after another action; the policy then takes its best-valued "
                        "action with an escape, or the planner's own choice where none is roomy "
                        "(--shield-recover) (a safety filter; the weights are unchanged; default 0: none; "
                        "60 is the planner baseline's memory)")
    p.add_argument("--shield-preset", choices=("auto", *SHIELD_PRESET_NAMES) if knows_sensor else SHIELD_PRESET_NAMES,
                   default=None,
                   help="with --planner-shield: the shield's settings for a kind of depth camera, which the "
                        "--shield-* options below override one by one; 'stereo' (active stereo: --shield-pass-under "
                        "0.26 --shield-by-part --shield-confirm-floating) or 'plain' (the ShieldConfig defaults)"
                        + ("; 'auto': stereo under --sensor stereo, plain otherwise (default auto)" if knows_sensor
                           else "; use stereo with an active-stereo camera such as a RealSense D400 (default "
                                "plain)"))

    def with_shield(field: str) -> str:
        text = field_help(*SHIELD, field)
        return f"with --planner-shield: {text[0].lower()}{text[1:]}"

    p.add_argument("--shield-clearance", type=number(float, 0, SHIELD_CLEARANCE_MAX_M), default=None, metavar="METRES",
                   help=with_shield("clearance_m"))
    p.add_argument("--shield-see-through", type=number(float, 0, 10), default=None, metavar="METRES",
                   help=with_shield("see_through_m"))
    p.add_argument("--shield-pass-under", type=number(float, 0, 10), default=None, metavar="METRES",
                   help=with_shield("pass_under_m"))
    p.add_argument("--shield-by-part", action=argparse.BooleanOptionalAction, default=None, help=with_shield("by_part"))
    p.add_argument("--shield-confirm-floating", action=argparse.BooleanOptionalAction, default=None,
                   help=with_shield("confirm_floating"))
    p.add_argument("--shield-confirm-all", action=argparse.BooleanOptionalAction, default=None,
                   help=with_shield("confirm_all"))
    p.add_argument("--shield-recover", action=argparse.BooleanOptionalAction, default=None,
                   help=with_shield("recover"))


def shield_config(args: argparse.Namespace, sensor: str | None = None) -> ShieldConfig | None:
    """The ShieldConfig that add_planner_shield_options' options ask for: the preset's settings, then each
    --shield-* option given; None without --planner-shield. `sensor`: the --sensor of a command that has one
    (the 'auto' preset follows it)."""
    import sys

    from policy.planner_shield import SHIELD_PRESETS, ShieldConfig

    tuned = {"clearance_m": args.shield_clearance, "see_through_m": args.shield_see_through,
             "pass_under_m": args.shield_pass_under, "by_part": args.shield_by_part,
             "confirm_floating": args.shield_confirm_floating,
             "confirm_all": args.shield_confirm_all, "recover": args.shield_recover}
    if not args.planner_shield:
        if args.shield_preset is not None or any(v is not None for v in tuned.values()):
            raise ValueError("--shield-preset, --shield-clearance, --shield-see-through, --shield-pass-under, "
                             "--shield-by-part, --shield-confirm-floating, --shield-confirm-all and --shield-recover "
                             "need --planner-shield FRAMES")
        return None
    def listed(settings: dict[str, object]) -> str:
        return ", ".join(f"{k} {v}" for k, v in settings.items())

    preset = args.shield_preset or "auto"  # without a --sensor (drive-policy) auto is plain
    if preset == "auto":
        preset = "stereo" if sensor == "stereo" else "plain"
        if preset == "stereo":
            print(f"planner shield: the stereo preset, as for any active-stereo camera "
                  f"({listed(SHIELD_PRESETS[preset])}); "
                  "--shield-preset plain for the default shield", file=sys.stderr)
    given = {k: v for k, v in tuned.items() if v is not None}
    try:
        return ShieldConfig(args.planner_shield, **{**SHIELD_PRESETS[preset], **given})
    except ValueError as e:
        from_preset = {k: v for k, v in SHIELD_PRESETS[preset].items() if k not in given}
        if not from_preset:
            raise
        raise ValueError(f"{e} (the {preset} preset sets {listed(from_preset)}; give those --shield-* options too, or "
                         f"--shield-preset plain)") from None


def add_training_options(p: argparse.ArgumentParser, sensor: str = "clean", randomize: bool = False) -> None:
    """What a training run chooses besides its scenes and budget: `twin train` and `twin curriculum` share it."""
    p.add_argument("--algo", choices=("dqn", "ddqn", "d3qn", "lnd3qn"), default="lnd3qn",
                   help="algorithm (default lnd3qn)")
    p.add_argument("--preset", choices=("recommended", "paper"), default="recommended",
                   help="hyper-parameters: 'paper' is exactly the paper; 'recommended' (default) has the "
                        "deviations the ablations support: soft target tau 0.01 and, for the dueling "
                        "algorithms, the plain aggregation (README, Training presets); options below override")
    p.add_argument("--seed", type=int, default=0, help=field_help(*TRAIN, "seed"))
    p.add_argument("--init-from", default="", metavar="CHECKPOINT", help=field_help(*TRAIN, "init_from", "none"))
    add_env_setup_options(p, sensor, randomize)
    p.add_argument("--envs", type=COUNT, default=1, help=field_help(*TRAIN, "envs"))
    p.add_argument("--actors", type=NONNEGATIVE_INT, default=0,
                   help=field_help(*TRAIN, "actors") + "; needs tracktwin[ray]")
    p.add_argument("--ray-address", default="local", help=field_help(*TRAIN, "ray_address"))
    p.add_argument("--learning-starts", type=NONNEGATIVE_INT, default=1000,
                   help=field_help(*TRAIN, "learning_starts"))
    p.add_argument("--train-every", type=COUNT, default=1, help=field_help(*TRAIN, "train_every"))
    p.add_argument("--updates-per-step", type=COUNT, default=1, help=field_help(*TRAIN, "updates_per_step"))
    p.add_argument("--tau", type=number(float, 0, 1, strict_low=True), default=None,
                   help="soft target update factor in (0, 1] (default: the preset's, 0.01 recommended, 0.001 "
                        "paper)")
    p.add_argument("--lr", type=POSITIVE, default=None, help="Adam learning rate (default: the preset's, 1e-4)")
    p.add_argument("--gamma", type=number(float, 0, 1, strict_low=True, strict_high=True), default=None,
                   help="discount in (0, 1) (default: the preset's, 0.99 as in the paper)")
    p.add_argument("--aggregation", choices=["leaky", "plain"], default=None,
                   help="dueling aggregation: Q = LeakyReLU(V + A - mean A) or V + A - mean A (default: the "
                        "preset's: plain when recommended; paper: leaky for lnd3qn, plain for d3qn)")
    p.add_argument("--n-step", type=COUNT, default=None, help=field_help(*AGENT, "n_step", "the preset's, 1"))
    p.add_argument("--target-update-every", type=NONNEGATIVE_INT, default=None,
                   help=field_help(*AGENT, "target_update_every", "the preset's, 0"))
    p.add_argument("--reward-scale", type=POSITIVE, default=None,
                   help=field_help(*AGENT, "reward_scale", "the preset's, 1"))
    p.add_argument("--augment-shift", type=NONNEGATIVE_INT, default=None,
                   help=field_help(*AGENT, "augment_shift", "the preset's, 0"))
    p.add_argument("--batch-size", type=COUNT, default=None, help=field_help(*AGENT, "batch_size", "the preset's, 32"))
    p.add_argument("--huber-delta", type=number(float, 0, None), default=None,
                   help=field_help(*AGENT, "huber_delta", "the preset's, 0"))
    p.add_argument("--grad-clip", type=number(float, 0, None), default=None,
                   help=field_help(*AGENT, "grad_clip", "the preset's, 0"))
    p.add_argument("--priority-alpha", type=number(float, 0, None), default=None,
                   help=field_help(*AGENT, "priority_alpha", "the preset's, 0"))
    p.add_argument("--average-decay", type=number(float, 0, 1), default=None,
                   help=field_help(*AGENT, "average_decay", "the preset's, 0"))
    p.add_argument("--teacher", choices=("planner", "oracle"), default="", help=field_help(*TRAIN, "teacher", "none"))
    p.add_argument("--teacher-memory", type=NONNEGATIVE_INT, default=0, metavar="FRAMES",
                   help=field_help(*TRAIN, "teacher_memory", "0; needs --teacher planner"))
    p.add_argument("--teacher-drive", type=number(float, 0, 1), default=0.0, metavar="SHARE",
                   help=field_help(*TRAIN, "teacher_drive", "0; needs --teacher"))
    p.add_argument("--frame-stack", type=COUNT, default=4, help=field_help(*ENV, "frame_stack", "4, the paper's"))
    p.add_argument("--command-input", action="store_true", help=field_help(*ENV, "command_input"))
    p.add_argument("--collision-reward", type=number(float, None, 0), default=-10.0,
                   help=field_help(*ENV, "collision_reward", "-10, the paper's"))
    p.add_argument("--clearance-penalty", type=number(float, 0, None), default=0.0,
                   help=field_help(*ENV, "clearance_penalty", "0, the paper's"))
    p.add_argument("--clearance-margin", type=number(float, 0, None, strict_low=True), default=0.75, metavar="M",
                   help=field_help(*ENV, "clearance_margin", "0.75"))
    p.add_argument("--imitation-weight", type=number(float, 0, None), default=None,
                   help=field_help(*AGENT, "imitation_weight", "the preset's, 0; try 10 with --teacher"))
    p.add_argument("--td-weight", type=number(float, 0, None), default=None,
                   help=field_help(*AGENT, "td_weight", "the preset's, 1; 0 with --teacher and --imitation-weight"))
    p.add_argument("--safety-weight", type=number(float, 0, None), default=None,
                   help=field_help(*AGENT, "safety_weight", "the preset's, 0; try 1 with --teacher"))
    p.add_argument("--safe-rank-weight", type=number(float, 0, None), default=None,
                   help=field_help(*AGENT, "safe_rank_weight", "the preset's, 0; try 1 with --teacher"))
    p.add_argument("--shield", type=number(float, 0, 1), default=None, metavar="PROBABILITY",
                   help=field_help(*AGENT, "shield", "the preset's, 0; try 0.5 with --safety-weight"))
    p.add_argument("--replay-capacity", type=COUNT, default=50_000, help=field_help(*TRAIN, "replay_capacity"))
    p.add_argument("--validate-every", type=NONNEGATIVE_INT, default=0, metavar="STEPS",
                   help=field_help(*TRAIN, "validate_every"))
    p.add_argument("--validate-episodes", type=COUNT, default=10, help=field_help(*TRAIN, "validate_episodes"))


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train", help="train a navigation policy in the twin (LND3QN or a DQN baseline)",
        description="Train in the twin. The run folder gets config.json, versions.json, episodes.csv, "
                    "TensorBoard events (tb/) and checkpoint.pt (atomic, with the policy's observation "
                    "contract). --resume RUN_DIR continues a run: the agent and counters come back from the "
                    "checkpoint, every logged episode is kept, and the replay memory Ctrl-C saved (replay.npz) "
                    "comes back; without it the replay refills before learning goes on.")
    p.add_argument("--scenes", default="env1_open", help=field_help(*TRAIN, "scenes"))
    budget = p.add_mutually_exclusive_group()
    budget.add_argument("--episodes", type=COUNT, default=0, help="stop after N episodes (default: use --steps)")
    budget.add_argument("--steps", type=COUNT, default=0, help="stop after N env steps (default 10000)")
    add_training_options(p)
    p.add_argument("--out", type=Path, default=Path("out/train"), help="run folder (default out/train)")
    p.add_argument("--resume", type=Path, default=None, metavar="RUN_DIR",
                   help="continue this run (default: start a new one)")
    p.set_defaults(func=cmd_train)

    c = sub.add_parser(
        "curriculum", help="the paper's curriculum in one run: open -> office -> cafe with walking persons",
        description="Trains stage after stage, each starting from the weights the stage before ended with: by "
                    "default the paper's 1,500 episodes in open scenes (env 1), 150 in offices with narrow "
                    "corridors (env 2) and 150 in cafes with walking persons (env 3), with domain randomisation "
                    "(lighting, materials, sensor noise, persons) and the RealSense noise model on. Each stage "
                    "is a run folder OUT/<n>_<scenes> evaluated on held-out scenes of its family; "
                    "OUT/curriculum.json and OUT/report/ show the stages. Run the same command again to "
                    "continue: finished stages are skipped, an interrupted one resumes.")
    c.add_argument("--stages", default="open_many:1500,office:150,cafe:150", metavar="SCENES:EPISODES,...",
                   help="stages in order, each scenes (family, folder, file or built-in) and episodes "
                        "(default open_many:1500,office:150,cafe:150, the paper's)")
    add_training_options(c, sensor="realsense", randomize=True)
    c.add_argument("--eval-episodes", type=NONNEGATIVE_INT, default=20,
                   help="held-out episodes evaluating each stage (scene seed 1000; default 20, 0 = none)")
    c.add_argument("--out", type=Path, default=Path("out/curriculum"), help="output folder (default out/curriculum)")
    c.set_defaults(func=cmd_curriculum)

    x = sub.add_parser(
        "export-policy", help="ship a checkpoint: evaluation-only weights and a model card in assets/policies",
        description="Writes OUT_DIR/NAME.pt (the online network's mean weights in bfloat16 with the observation "
                    "contract and provenance: about a tenth of a checkpoint) and OUT_DIR/NAME.md, its model card "
                    "(config, commit, scenes, contract, and an evaluation on held-out scenes of each --eval-scenes "
                    "family under each --eval-sensors model, or of each --eval-pairs pair, beside the random "
                    "policy and the blind circle on the same episodes). Then `twin eval NAME`, `twin "
                    "drive-policy NAME` and `twin demo --trained-policy NAME` use it by name. Given a shipped "
                    "policy (NAME.pt), it keeps the weights and their provenance and writes a new card.")
    x.add_argument("checkpoint", type=Path, help="checkpoint.pt of a training run, or a shipped policy's .pt")
    x.add_argument("--name", required=True, help="the policy's name (letters, digits, _ and -)")
    x.add_argument("--eval-scenes", default="open_few,office,cafe",
                   help="families (or scenes) of the card's evaluation, comma-separated (default open_few,office,cafe)")
    x.add_argument("--eval-sensors", default="clean,realsense,stereo,kinect",
                   help="sensor models of the card's evaluation (default clean,realsense,stereo,kinect)")
    x.add_argument("--eval-pairs", default="", metavar="FAMILY:SENSOR,...",
                   help="evaluate just these (scenes, sensor) pairs, e.g. open_few:clean,cafe:realsense, instead "
                        "of every --eval-scenes family under every --eval-sensors model (a stereo row can take an "
                        "hour)")
    x.add_argument("--eval-episodes", type=COUNT, default=20, help="episodes per row of the card (default 20)")
    x.add_argument("--notes", type=Path, default=None, metavar="MARKDOWN", help="text appended to the card")
    x.add_argument("--out-dir", type=Path, default=None,
                   help="where NAME.pt and NAME.md go (default: assets/policies, where names are looked up)")
    x.set_defaults(func=cmd_export_policy)

    e = sub.add_parser(
        "eval", help="evaluate a checkpoint on held-out scenes, with any sensor model",
        description="Deterministic evaluation (noise off, no epsilon). Reports success rate, mean and SD "
                    "reward, collisions per 100 m, mean speed and what the collisions hit (walls, obstacles, persons); "
                    "writes OUT/eval.json and, with --video, "
                    "OUT/episode.webm (VP9) of the first episode. The observation (frame stack, rate, depth range, "
                    "actions) is the checkpoint's; use a different --sensor (e.g. stereo) for the zero-shot "
                    "transfer test.")
    e.add_argument("checkpoint", nargs="+",
                   help="checkpoint.pt of a run, a shipped policy's name (assets/policies), or a "
                        "baseline: 'random' (uniform actions), 'circle' (blind: its tightest "
                        "circle, held), 'wander' (a reactive rule on depth), "
                        "'planner' (a roll-out planner on depth) or 'oracle' (the same planner on "
                        "the true map: what the scenes allow). Several checkpoints act as one policy on the "
                        "mean of their Q-values (an ensemble, e.g. one variant's seeds); they must share the "
                        "observation contract")
    e.add_argument("--scenes", default="open_few",
                   help="scene, file, folder or family (default open_few, generated with --scene-seed)")
    e.add_argument("--scene-seed", type=int, default=1000, help="seed for family scenes (default 1000: held out)")
    e.add_argument("--episodes", type=COUNT, default=20, help="episodes (default 20)")
    add_env_setup_options(e)
    e.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    e.add_argument("--shield", type=number(float, 0, 1), default=None, metavar="PROBABILITY",
                   help="act with this shield instead of the policy's own (0: none; needs a policy trained with "
                        "--safety-weight; default its own)")
    add_planner_shield_options(e, knows_sensor=True)
    e.add_argument("--judge-memory", type=NONNEGATIVE_INT, default=0, metavar="FRAMES",
                   help="a depth planner remembering FRAMES frames judges every decision: the share that agree "
                        "with it, the share it found unsafe where a safe action was on offer, and each crash by "
                        "whether the policy had refused the planner's last escape (default 0: none; 4 sees what "
                        "the paper's policy sees, 60 is the planner baseline)")
    e.add_argument("--judge-drives", action="store_true",
                   help="with --judge-memory: the judging planner drives and the policy's choices are only "
                        "scored, its agreement on states its own driving did not lead to; success, collisions and "
                        "the video are then the planner's (default off)")
    e.add_argument("--video", action="store_true", help="also write OUT/episode.webm (default off)")
    e.add_argument("--out", type=Path, default=Path("out/eval"), help="output folder (default out/eval)")
    e.set_defaults(func=cmd_eval)

    sw = sub.add_parser(
        "sweep", help="a grid of training runs (algorithms x scenes x seeds) on Ray, then the report",
        description="CONFIG is YAML with algos, scenes, seeds, steps, out, and optional train (TrainConfig "
                    "and EnvSetup fields), agent (AgentConfig overrides) and cpus_per_trial. Each trial writes a "
                    "run folder OUT/<algo>_<scenes>_s<seed>; finished trials are skipped and interrupted ones "
                    "resumed when the sweep runs again; then `twin report` covers them all (OUT/report/report.html).")
    sw.add_argument("config", type=Path, help="sweep YAML")
    sw.add_argument("--ray-address", default="local",
                    help="'local' (a Ray on this machine, default), 'auto', or 'ray://host:10001'")
    sw.set_defaults(func=cmd_sweep)

    r = sub.add_parser(
        "report", help="the paper's figures and tables for a set of training runs",
        description="Reward panels (per episode, EMA 0.99, 10-episode average and variance), boxplots per "
                    "algorithm, success over training, and a mean/SD/IQR table: PNG, CSV and one HTML page.")
    r.add_argument("runs", nargs="+", type=Path, help="run folders written by `twin train`")
    r.add_argument("--out", type=Path, default=Path("out/report"), help="output folder (default out/report)")
    r.add_argument("--eval-episodes", type=NONNEGATIVE_INT, default=0,
                   help="also evaluate every checkpoint, the random policy and the blind circle on N held-out "
                        "episodes (default 0: no evaluation)")
    r.add_argument("--eval-scenes", default="open_few",
                   help="scenes of that evaluation: scene, file, folder or family (default open_few, scene seed 1000)")
    r.set_defaults(func=cmd_report)


def cmd_train(args: argparse.Namespace) -> int:
    from policy.train import TrainingInterrupted  # torch loads only when training

    try:
        ckpt = _train(args)
    except TrainingInterrupted as e:
        print(f"twin train: {e}")
        return 130
    print(f"checkpoint: {ckpt}")
    return 0


def _train(args: argparse.Namespace) -> Path:
    from policy.run import resume, train

    if args.resume is not None:
        budget = {k: v for k, v in (("episodes", args.episodes), ("steps", args.steps)) if v}
        return resume(args.resume, **budget)
    else:
        config = training_config(args, scenes=args.scenes, episodes=args.episodes,
                                 steps=args.steps or (0 if args.episodes else 10_000))
        return train(config, args.out)


def cmd_curriculum(args: argparse.Namespace) -> int:
    from policy.curriculum import CurriculumConfig, parse_stages, run_curriculum, stage_table
    from policy.train import TrainingInterrupted

    stages = parse_stages(args.stages)
    config = CurriculumConfig(stages=stages, train=training_config(args, episodes=stages[0].episodes, steps=0),
                              eval_episodes=args.eval_episodes)
    try:
        summary = run_curriculum(config, args.out)
    except TrainingInterrupted as e:
        print(f"twin curriculum: interrupted in {e.checkpoint.parent} at episode {e.episode}; run the same command "
              f"again to continue")
        return 130
    print(stage_table(summary))
    print(f"report: {summary['report']}")
    return 0


def training_config(args: argparse.Namespace, **where) -> TrainConfig:
    """The TrainConfig of add_training_options' arguments; `where` gives scenes and budget."""
    from policy.config import make_config

    if args.init_from and not Path(args.init_from).is_file():
        raise FileNotFoundError(f"{args.init_from}: --init-from checkpoint not found")
    overrides = {k: getattr(args, k) for k in ("tau", "lr", "gamma", "n_step", "target_update_every", "reward_scale",
                                               "augment_shift", "batch_size", "huber_delta", "grad_clip",
                                               "priority_alpha", "average_decay",
                                               "imitation_weight", "td_weight", "safety_weight", "safe_rank_weight",
                                               "shield")
                 if getattr(args, k) is not None}
    if args.aggregation is not None:
        from policy.agent import aggregation_network

        overrides["network"] = aggregation_network(args.algo, args.aggregation)
    return make_config(algo=args.algo, preset=args.preset, seed=args.seed, init_from=args.init_from,
                       sensor=args.sensor, randomize=args.randomize, sensor_profile=args.sensor_profile,
                       learning_starts=args.learning_starts, train_every=args.train_every,
                       updates_per_step=args.updates_per_step, envs=args.envs,
                       actors=args.actors, ray_address=args.ray_address, replay_capacity=args.replay_capacity,
                       max_steps=args.max_steps, validate_every=args.validate_every,
                       validate_episodes=args.validate_episodes, teacher=args.teacher,
                       teacher_drive=args.teacher_drive, teacher_memory=args.teacher_memory,
                       frame_stack=args.frame_stack,
                       command_input=args.command_input, collision_reward=args.collision_reward,
                       clearance_penalty=args.clearance_penalty, clearance_margin=args.clearance_margin,
                       agent_overrides=overrides,
                       **where)


def known_sensors(names: list[str], option: str) -> tuple[str, ...]:
    """The sensor models named, stripped; ValueError naming `option` at the first unknown one."""
    sensors = tuple(x.strip() for x in names)
    unknown = [x for x in sensors if x not in SENSORS]
    if unknown:
        raise ValueError(f"{option}: unknown sensor {unknown[0]!r}; choose from {', '.join(SENSORS)}")
    return sensors


def eval_pairs(text: str) -> list[tuple[str, str]]:
    """--eval-pairs 'open_few:clean,cafe:realsense' as (scenes, sensor) pairs; ValueError on a malformed one."""
    pairs = []
    for item in text.split(","):
        family, sep, sensor = item.strip().partition(":")
        if not sep or not family or not sensor:
            raise ValueError(f"--eval-pairs: {item.strip()!r} is not FAMILY:SENSOR (e.g. open_few:stereo)")
        pairs.append((family, known_sensors([sensor], "--eval-pairs")[0]))
    return pairs


def cmd_export_policy(args: argparse.Namespace) -> int:
    from policy.checkpoint import policies_dir
    from policy.shipped import ship

    sensors = known_sensors(args.eval_sensors.split(","), "--eval-sensors")
    pairs = eval_pairs(args.eval_pairs) if args.eval_pairs else None
    notes = args.notes.read_text() if args.notes else ""
    policy_file, card = ship(args.checkpoint, args.name, args.out_dir or policies_dir(),
                             scenes=tuple(x.strip() for x in args.eval_scenes.split(",")), sensors=sensors,
                             episodes=args.eval_episodes, notes=notes, pairs=pairs)
    print(card.read_text())
    print(f"policy: {policy_file} ({policy_file.stat().st_size / 1e6:.1f} MB)  model card: {card}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    import json

    from policy.env_setup import EnvSetup
    from policy.evaluate import EvalConfig, evaluate, write_summary

    env = EnvSetup(max_steps=args.max_steps, sensor=args.sensor, randomize=args.randomize,
                   sensor_profile=args.sensor_profile)
    config = EvalConfig(scenes=args.scenes, scene_seed=args.scene_seed, episodes=args.episodes, env=env,
                        seed=args.seed, shield=args.shield, planner_shield=shield_config(args, args.sensor),
                        judge_memory=args.judge_memory, judge_drives=args.judge_drives)
    args.out.mkdir(parents=True, exist_ok=True)
    video = args.out / "episode.webm" if args.video else None
    summary = evaluate(args.checkpoint, config, video_path=video)
    write_summary(summary, args.out / "eval.json")
    print(json.dumps({k: v for k, v in summary.items() if k not in ("per_episode", "config")}, indent=2))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from policy.report import report

    evaluation = None
    if args.eval_episodes:
        from policy.evaluate import EvalConfig

        evaluation = EvalConfig(scenes=args.eval_scenes, episodes=args.eval_episodes)
    page = report(args.runs, args.out, evaluation)
    print(f"report: {page}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from policy.sweep import load_sweep, run_sweep

    page = run_sweep(load_sweep(args.config), args.ray_address)
    print(f"report: {page}")
    return 0
