"""Evaluation of a checkpoint (or a random policy) on held-out scenes, with any sensor model.

Reports what the paper and a deployment need: success rate (max_steps without collision), mean and SD
episode reward, collisions per 100 m driven, and mean speed. The policy acts deterministically (noise
off, no epsilon). Sensor and scenes can differ from training: that is the zero-shot transfer test.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from policy.agent import Agent
from policy.checkpoint import load_ensemble, resolve_policy
from policy.env_setup import EnvSetup, load_scenes
from policy.planner import PLANNERS, PlannerConfig, planner_for
from policy.planner_shield import ActionValues, PlannerShield, ShieldConfig
from scenes.atomic import update_json_locked, write_json_atomic
from scenes.contract import ObservationContract
from twin.drive import Policy, circle_policy, wander_policy
from twin.env import TrackedNavEnv

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalConfig:
    """One evaluation."""

    scenes: str = "env1_open"
    """Built-in scene, file, folder, or generator family (held-out: use a seed not used in training)."""
    scene_seed: int = 1000
    """Seed for scenes generated from a family (training uses 0 by default)."""
    family_count: int = 20
    """Scenes to generate for a family; more are generated when there are more episodes, so that none
    drives a scene again (scene i is the same whatever the count)."""
    episodes: int = 20
    """Episodes in all: on a family each drives a scene of its own; given scenes are driven in turn."""
    env: EnvSetup = field(default_factory=EnvSetup)
    """Episode length, sensor (another than training's is the transfer test), randomisation; the observation
    (stack, rate, range, actions) comes from the checkpoint's contract."""
    seed: int = 0
    """Episode seeds."""
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    """How the planner baselines look ahead and see (memory_frames: the depth frames the depth planner
    remembers); a trained policy ignores it."""
    judge_memory: int = 0
    """Beside the policy, a depth planner remembering this many frames (0 = none) plans in every state the
    policy reaches, and the summary's `judged` says how often the policy took the planner's action and how
    often one the planner found no safe escape after, where another had one: where a learner parts from what
    depth allows."""
    judge_drives: bool = False
    """The judging planner drives and the policy's choices are only scored: its agreement on states its own
    driving did not lead to. Against the agreement when it drives, that splits a clone's misfit from the
    compounding error of the states its own driving reaches."""
    shield: float | None = None
    """The shield (AgentConfig.shield) a policy with a safety head acts with here; None = the checkpoint's own,
    0 = none, so the same weights can be measured with and without it."""
    planner_shield: ShieldConfig | None = None
    """A depth planner vetoes the learned policy's action where it finds no escape after it but one after
    another action (policy.planner_shield); the summary's `planner_shield` says how often. None = none. A
    baseline has no Q-values to rank, so it cannot be shielded."""

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"EvalConfig.episodes must be >= 1, got {self.episodes}")
        if self.judge_memory < 0:
            raise ValueError(f"EvalConfig.judge_memory must be >= 0, got {self.judge_memory}")
        if self.judge_drives and not self.judge_memory:
            raise ValueError("EvalConfig.judge_drives needs a judge: judge_memory (--judge-memory) >= 1")
        if self.shield is not None and not 0 <= self.shield < 1:
            raise ValueError(f"EvalConfig.shield must be in [0, 1), got {self.shield}")


BASELINES = ("random", "circle", "wander", *PLANNERS)
"""Policies that are not trained, by name: uniform random actions; `circle`, blind, the smallest circle the
table can drive; `wander`, a reactive rule on the newest depth frame; `planner`, a roll-out planner on the
obstacles its depth frames showed; `oracle`, the same planner on the scene's true map and pose
(policy.planner). A learned policy should beat the first four; the oracle's success shows what a family
allows this robot at least."""

REFERENCE_POLICIES = ("random", "circle")
"""The untrained policies set beside a trained one on the same episodes (twin report, a model card): uniform
random actions, and the blind circle. Neither reads depth, so clean depth tells all there is."""

def evaluate(checkpoint: str | Path | list[str | Path] | None, config: EvalConfig, progress: bool = True,
             video_path: Path | None = None) -> dict:
    """Runs the episodes; `checkpoint` may also name a baseline (BASELINES; None is 'random'), or be a list of
    checkpoints acting as one policy on their mean Q-values (load_ensemble)."""
    checkpoints = checkpoint if isinstance(checkpoint, list) else [checkpoint]
    names = ["random" if c is None else str(c) for c in checkpoints]
    baselines = [n for n in names if n in BASELINES]
    if baselines and len(names) > 1:
        raise ValueError(f"{baselines[0]!r} is a baseline: it acts alone, not in an ensemble of checkpoints")
    if baselines:
        return {"checkpoint": names[0], **evaluate_agent(None, None, config, progress, video_path, names[0])}
    policy = load_ensemble(checkpoints, shield=config.shield)
    return {"checkpoint": names[0] if len(names) == 1 else names,
            **evaluate_agent(policy.agent, policy.contract, config, progress, video_path)}


def baseline_policy(name: str, env: TrackedNavEnv, rng: np.random.Generator,
                    planner: PlannerConfig | None = None) -> Policy:
    """The BASELINES policy `name` for one episode in `env`; `random` draws from `rng`, the planners are
    set up by `planner`."""
    if name == "random":
        return lambda obs, info: int(rng.integers(env.action_space.n))
    if name == "circle":
        return circle_policy(env.config.actions)
    if name == "wander":
        return wander_policy(env.config.actions)
    if name in PLANNERS:
        return planner_for(name, env, planner)
    raise ValueError(f"unknown baseline {name!r}; use one of {', '.join(BASELINES)}")


def agent_values(agent: Agent, contract: ObservationContract | None) -> ActionValues:
    """The agent's deterministic Q-values `(observation, info) -> (actions,)` (its own shield applied), given
    the command in force from info["command"] when its contract says it sees it."""
    if contract is not None and contract.command:
        return lambda obs, info: agent.q_values(obs[None], commands=np.asarray(
            contract.command_vector(*info["command"]))[None])[0]
    return lambda obs, _info: agent.q_values(obs[None])[0]


def agent_policy(agent: Agent, contract: ObservationContract | None) -> Policy:
    """The agent's deterministic policy `(observation, info) -> action`: the argmax of agent_values."""
    values = agent_values(agent, contract)
    return lambda obs, info: int(values(obs, info).argmax())


def evaluate_agent(agent: Agent | None, contract: ObservationContract | None, config: EvalConfig,
                   progress: bool = True, video_path: Path | None = None, baseline: str = "random") -> dict:
    """Runs the episodes with an agent in memory (a training's validation uses it) acting deterministically
    on observations of `contract`; with `agent=None`, the BASELINES policy `baseline` acts."""
    if config.planner_shield and agent is None:
        raise ValueError(f"{baseline!r} is a baseline: the planner shield ranks a learned policy's Q-values, "
                         "and it has none (the planner baseline is the shield's planner driving)")
    rng = np.random.default_rng(config.seed)
    shield = PlannerShield(config.planner_shield, config.planner) if config.planner_shield else None

    def policy_for(env: TrackedNavEnv) -> Policy:
        if shield is not None:
            return shield.guard(agent_values(agent, contract), env)
        return agent_policy(agent, contract) if agent else baseline_policy(baseline, env, rng, config.planner)

    summary = evaluate_policy(policy_for, contract, config, progress, video_path)
    if shield is None:
        return summary
    report = shield.summary()
    if report["blind"]:
        log.warning("%s", report["blind"])
    return {**summary, "planner_shield": report}


def watching_planner(config: EvalConfig, memory_frames: int) -> PlannerConfig:
    """The planner config of the judge: the evaluation's, with its own memory and no boxed-in warning (a
    policy that drives into walls makes that no news)."""
    return dataclasses.replace(config.planner, memory_frames=memory_frames, warn_blind=False)


def evaluate_policy(policy_for: Callable[[TrackedNavEnv], Policy], contract: ObservationContract | None,
                    config: EvalConfig, progress: bool = True, video_path: Path | None = None) -> dict:
    """Runs the episodes with the policy `policy_for(env)` gives for each episode's env, on observations of
    `contract` (None: config.env's own). Any policy serves: a checkpoint, a baseline, another library's model."""
    scenes = load_scenes(config.scenes, config.scene_seed, max(config.family_count, config.episodes))
    env_cfg = (config.env.for_contract(contract) if contract else config.env).env_config()
    episodes = []
    judge = PlannerJudge(watching_planner(config, config.judge_memory),
                         drives=config.judge_drives) if config.judge_memory else None
    video = None
    if video_path is not None:
        from twin.recording import VideoWriter

        video = VideoWriter(video_path, fps=5)
    for i in tqdm(range(config.episodes), desc="eval", unit="ep", disable=not progress):
        spec = scenes[i % len(scenes)]
        env = TrackedNavEnv(spec, env_cfg, render_mode="rgb_array" if video is not None and i == 0 else None)
        obs, info = env.reset(seed=config.seed * 100_003 + i)
        act = policy_for(env)
        if judge is not None:
            act = judge.watch(act, env)
        total, length, distance, terminated, truncated = 0.0, 0, 0.0, False, False
        actions, turns = np.zeros(env.action_space.n, int), []
        while not (terminated or truncated):
            action = act(obs, info)
            obs, reward, terminated, truncated, info = env.step(action)
            total, length, distance = total + reward, length + 1, distance + info["distance"]
            actions[action] += 1
            turns.append(info["command"][1])
            if video is not None and i == 0:
                video.add(env.render())
        env.close()
        episodes.append({"scene": spec.name, "reward": total, "length": length, "collision": bool(terminated),
                         "success": bool(truncated and not terminated), "distance_m": distance,
                         "hit": info["collided_with"], "actions": actions.tolist(),
                         "turn_reversals": turn_reversals(turns)})
        if judge is not None:
            episodes[-1]["judged"] = judge.end_episode(episodes[-1]["collision"])
    if video is not None:
        video.close()
    repeated = repeated_episodes(episodes)
    if repeated:
        log.warning("%s: %d of %d episodes repeat an earlier one exactly (same scene, same outcome): a "
                    "deterministic policy drives a scene the same way every time on noise-free depth, so they "
                    "add no evidence; give more scenes or a noisy sensor", config.scenes, repeated, len(episodes))
    rewards = np.array([e["reward"] for e in episodes])
    distance = sum(e["distance_m"] for e in episodes)
    control_dt = 1.0 / env_cfg.sim.control_hz
    return {
        "config": dataclasses.asdict(config),
        # With the judge driving, every figure below but `judged` is the planner's, not the policy's.
        "driver": "judging planner" if config.judge_drives else "policy",
        "contract": contract.to_dict() if contract else None,
        # Which generator (and version) drew the scenes: held-out figures compare only on the same one.
        "scene_generators": sorted({spec.generator.split(" ")[0] or "hand-written" for spec in scenes}),
        "episodes": len(episodes),
        "repeated_episodes": repeated,
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "reward_mean": float(rewards.mean()),
        "reward_sd": float(rewards.std()),
        "collisions_per_100m": float(100.0 * sum(e["collision"] for e in episodes) / max(distance, 1e-9)),
        "mean_distance_before_end_m": float(distance / len(episodes)),
        "mean_speed_mps": float(distance / max(sum(e["length"] for e in episodes) * control_dt, 1e-9)),
        "collisions_by_kind": collisions_by_kind(episodes),
        **driving_style(episodes),
        **({"judged": judge.summary()} if judge is not None else {}),
        "per_episode": episodes,
    }


class PlannerJudge:
    """Tallies, over the steps of every episode it watches, a depth planner's verdict on the policy's actions.
    The planner sees what the policy sees and is told the command in force; it acts only when it `drives`,
    and then the policy's choices are scored on the planner's states (and counted, as `policy_actions`).
    When the policy drives, a crash is laid at its door when, in the last state where the planner saw an
    escape, it took another action; the planner's own crashes get no verdict."""

    def __init__(self, planner: PlannerConfig, drives: bool = False):
        self.planner = planner
        self.drives = drives
        self.agreed = self.none_safe = 0  # over all steps; the rest is in each episode's verdict
        self.episodes: list[dict] = []  # the verdicts, the last one of the episode being driven

    def watch(self, act: Policy, env: TrackedNavEnv) -> Policy:
        """`act`, with every decision judged by a fresh planner for `env`'s episode (one episode at a time);
        when the judge drives, the planner's action is the one taken."""
        planner = planner_for("planner", env, self.planner)
        episode = {"steps": 0, "unsafe_choices": 0}
        episode.update({"policy_actions": [0] * env.action_space.n} if self.drives else
                       {"last_escape_at": None, "last_escape_taken": None})
        self.episodes.append(episode)

        def judged(obs: np.ndarray, info: dict) -> int:
            action = act(obs, info)
            wanted, safe = planner(obs, info), planner.safe_actions
            episode["steps"] += 1
            self.agreed += int(action == wanted)
            self.none_safe += int(not safe.any())
            if safe.any():
                episode["unsafe_choices"] += int(not safe[action])
                if not self.drives:
                    episode["last_escape_taken"] = bool(safe[action])
                    episode["last_escape_at"] = episode["steps"]
            if self.drives:
                episode["policy_actions"][action] += 1
                return wanted
            return action

        return judged

    def end_episode(self, collided: bool) -> dict:
        """The verdict on the episode just driven; a crash is counted by whether the policy had refused the
        planner's last escape (`refused_escape`), took it and crashed all the same (`unforeseen`: what the
        planner's view of the same frames did not foresee), or never had one (`no_escape_seen`)."""
        episode = self.episodes[-1]
        if collided and not self.drives:
            taken = episode["last_escape_taken"]
            episode["crash"] = "no_escape_seen" if taken is None else "unforeseen" if taken else "refused_escape"
        return {k: v for k, v in episode.items() if k != "crash"}

    def summary(self) -> dict:
        """Who drove, and shares of the steps judged: the policy chose the planner's own action, chose an unsafe
        one where a safe one was on offer, no action was safe at all. When the policy drove, the crashes by
        verdict and how many control steps before its crash each refused escape came (1: the step the crash
        followed); when the planner drove, the share of each action the policy chose."""
        judged = sum(e["steps"] for e in self.episodes)
        steps = max(judged, 1)
        shares = {"memory_frames": self.planner.memory_frames, "driver": "planner" if self.drives else "policy",
                  "steps": judged, "agreement": round(self.agreed / steps, 4),
                  "unsafe_choice_share": round(sum(e["unsafe_choices"] for e in self.episodes) / steps, 4),
                  "no_safe_action_share": round(self.none_safe / steps, 4)}
        if self.drives:  # the episode's own figures are the planner's; these are what the policy would have done
            return {**shares, "policy_action_share": action_shares([e["policy_actions"] for e in self.episodes])}
        crashes = Counter(e["crash"] for e in self.episodes if "crash" in e)
        return {**shares, "crashes": {k: crashes[k] for k in ("refused_escape", "unforeseen", "no_escape_seen")},
                "refused_escape_steps_before_crash": sorted(e["steps"] - e["last_escape_at"] + 1 for e in self.episodes
                                                            if e.get("crash") == "refused_escape")}


def collisions_by_kind(episodes: list[dict]) -> dict[str, int]:
    """How many episodes ended on each kind of thing (walls, obstacles, persons, ...): where a policy fails."""
    kinds = Counter(e["hit"].split("[")[0] or "unnamed" for e in episodes if e["collision"])
    return dict(sorted(kinds.items()))


def turn_reversals(turn_rates: Sequence[float]) -> int:
    """How often the turn in force swaps sides (left to right or back; straight stretches between do not
    count). A policy that dithers between hard left and hard right drives straight at what it turns from."""
    sides = [side for side in np.sign(turn_rates) if side != 0]
    return int(sum(a != b for a, b in itertools.pairwise(sides)))


def driving_style(episodes: list[dict]) -> dict:
    """How a policy drives, over all steps of `episodes`: the share of each action it took, and its turn
    reversals per 100 steps (turn_reversals). Two policies of one success rate can fail differently."""
    steps = max(sum(sum(e["actions"]) for e in episodes), 1)
    return {"action_share": action_shares([e["actions"] for e in episodes]),
            "turn_reversals_per_100_steps": 100.0 * sum(e["turn_reversals"] for e in episodes) / steps}


def action_shares(counts: Sequence[Sequence[int]]) -> list[float]:
    """The share of each action over episodes' per-action step counts, to 4 places."""
    total = np.sum(counts, axis=0)
    steps = max(int(total.sum()), 1)
    return [round(float(c) / steps, 4) for c in total]


def repeated_episodes(episodes: list[dict]) -> int:
    """How many episodes are exact repeats of an earlier one (scene, reward, length and distance alike)."""
    seen = {(e["scene"], e["reward"], e["length"], e["distance_m"]) for e in episodes}
    return len(episodes) - len(seen)


HEADLINE = ("success_rate", "mean_distance_before_end_m", "collisions_per_100m", "reward_mean", "reward_sd")
"""The figures a comparison of policies reports."""


def headline(summary: dict) -> dict:
    """The HEADLINE figures of an `evaluate` summary."""
    return {k: summary[k] for k in HEADLINE}


SENSOR_SHIFT = ("clean", "realsense", "stereo", "kinect")
"""The sensor models a zero-shot sensor shift is measured under: clean depth, the RealSense noise model
training randomises, and two a policy never trains with (rendered active stereo, the Kinect model)."""


UNSEEN_SENSORS = ("stereo", "kinect")
"""The sensor models of SENSOR_SHIFT that no training run uses: the shift is what they keep."""


def shift_kept(success: dict[str, float], trained_sensor: str) -> tuple[str, dict[str, float | None]]:
    """(the unshifted sensor, the share of its success a policy keeps under each unseen sensor: None where there
    is none to keep). Unshifted is the better of clean depth and the sensor it trained with: a policy trained
    under RealSense noise can fail on clean depth it never saw, and measured against that a collapse under a
    new sensor would read as robustness."""
    reference = max(("clean", trained_sensor), key=lambda s: success.get(s, 0.0))
    unshifted = success[reference]
    return reference, {s: success[s] / unshifted if unshifted else None for s in UNSEEN_SENSORS}


def evaluate_grid(checkpoint: str | Path, pairs: Iterable[tuple[str, str]], episodes: int,
                  env: EnvSetup | None = None, progress: bool = True,
                  planner: PlannerConfig | None = None, rows_file: Path | None = None) -> list[dict]:
    """The policy on the held-out scenes (EvalConfig's scene seed) of each (family, sensor) pair, `env` but
    for its sensor (a planner baseline set up by `planner`); one row of HEADLINE figures per pair, naming its
    scenes, scene seed, sensor and episodes. With `rows_file`, each row is written there as it finishes and a
    row already there for the same policy and evaluation is not driven again: one row can take an hour."""
    done = json.loads(rows_file.read_text()) if rows_file is not None and rows_file.exists() else {}
    policy = policy_identity(checkpoint) if rows_file is not None else None  # hashing reads the whole file
    rows = []
    for family, sensor in pairs:
        config = EvalConfig(scenes=family, episodes=episodes, planner=planner or PlannerConfig(),
                            env=dataclasses.replace(env or EnvSetup(), sensor=sensor))
        # The key names everything the figures depend on: the policy's weights and the whole set-up.
        key = json.dumps({"policy": policy, **dataclasses.asdict(config)}, sort_keys=True, default=str)
        if key not in done:
            done[key] = {"scenes": family, "scene_seed": config.scene_seed, "sensor": sensor, "episodes": episodes,
                         **headline(evaluate(checkpoint, config, progress=progress))}
            if rows_file is not None:
                update_json_locked(rows_file, lambda d, key=key, row=done[key]: d.__setitem__(key, row))
        rows.append(done[key])
    return rows


def policy_identity(policy: str | Path) -> str:
    """A policy file's content hash (the same weights under any path or name), or a baseline's name."""
    import hashlib

    if str(policy) in BASELINES:
        return str(policy)
    path = resolve_policy(policy)
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_summary(summary: dict, path: Path) -> None:
    """Writes an evaluate() summary as JSON, atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, summary)
