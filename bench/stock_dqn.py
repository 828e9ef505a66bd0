"""Is it tracktwin's learner that limits learning? A stock DQN on the same task, budget and held-out scenes.

Stable-Baselines3's DQN (its own network, NatureCNN, its own replay buffer, loss and update; none of
tracktwin's policy code) trains through the Gymnasium interface on the scenes an ablation trial trains on
(the family at scene seed = the trial's seed, 20 scenes), for the same env steps, with the hyper-parameters of
tracktwin's `dqn_tau0.01` trial where SB3 has them: Adam 1e-4, gamma 0.99, soft target update tau 0.01 every
step, batch 32, learning from step 2,000, one update per env step, epsilon 0.1 falling linearly to 0.001 over
50,000 steps. SB3 keeps its own Huber loss and gradient clip (10). It sees the same 4 stacked depth frames, as
an image: depth / max_depth in 255 steps (4 cm at the 10 m range), which is how SB3's CnnPolicy takes images.
The trained model is then driven, greedy, by tracktwin's evaluation on the held-out scenes (scene seed 1000),
the episodes every ablation trial is judged on.

`--table` sets each seed beside tracktwin's own DQN (`dqn_tau0.01`) and the recommended preset
(`tau0.01_plain`) on the same seed, from bench/results/ablations.json. If the stock DQN does as well as
tracktwin's, the limit near 50 % is not a defect of tracktwin's learner; if it does much better, it is.

A trial is the unit of resumption: finished seeds are skipped, an interrupted one starts again (SB3's replay
buffer is not checkpointed here).

Usage: python bench/stock_dqn.py [--seeds 0,1,2] [--steps 15000] [--threads 1] [--quiet]
       python bench/stock_dqn.py --table
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from importlib.metadata import version
from pathlib import Path

import gymnasium as gym
import numpy as np
from ablations import LEARNING_STARTS, add_trial_arguments, held_out, load_results, trial_key  # beside this
from ablations import RESULTS as ABLATIONS
from learning import mean_sd

from scenes.atomic import update_json_locked
from scenes.generate import generator_version, on_current_scenes

RESULTS = Path(__file__).parent / "results" / "stock_dqn.json"
NAME = "sb3_dqn"
"""The trials' name in the results file's keys (as bench/ablations.py's: NAME/sSEED/STEPS/FAMILY)."""
COMPARED = {"tracktwin DQN": "dqn_tau0.01", "recommended preset": "tau0.01_plain"}
"""The ablation trials each stock trial is set beside, on the same seed, steps and family."""


class DepthImage(gym.ObservationWrapper):
    """The env's stacked depth (metres) as an 8-bit image in [0, 255] over [0, max_depth]: SB3's image input."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.max_depth = float(env.observation_space.high.max())
        self.observation_space = gym.spaces.Box(0, 255, env.observation_space.shape, np.uint8)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return to_image(observation, self.max_depth)


def to_image(depth: np.ndarray, max_depth: float) -> np.ndarray:
    """Depth in metres -> uint8, 0 stays 0 (invalid)."""
    return np.rint(np.clip(depth / max_depth, 0.0, 1.0) * 255.0).astype(np.uint8)


def training_env(family: str, seed: int, count: int = 20, max_steps: int = 500) -> gym.Env:
    """The training scenes and env of an ablation trial (bench/ablations.py) at `seed`, as SB3 sees them."""
    from policy.env_setup import EnvSetup, load_scenes
    from twin.multi_scene import MultiSceneEnv

    return DepthImage(MultiSceneEnv(load_scenes(family, seed, count), EnvSetup(max_steps=max_steps).env_config()))


def sb3_arguments(steps: int, **overrides) -> dict:
    """SB3 DQN's arguments for a `steps` budget, taken from the config of tracktwin's `dqn_tau0.01` wherever
    SB3 has the setting (one update per env step, the target's soft update every step, replay for the whole
    budget), with `overrides` on top."""
    from policy.agent import preset

    c = preset("dqn", tau=0.01)
    return {"learning_rate": c.lr, "gamma": c.gamma, "tau": c.tau, "target_update_interval": 1,
            "batch_size": c.batch_size, "train_freq": 1, "gradient_steps": 1, "learning_starts": LEARNING_STARTS,
            "exploration_initial_eps": c.epsilon_start, "exploration_final_eps": c.epsilon_end,
            # SB3 states the decay as a fraction of the budget
            "exploration_fraction": c.epsilon_decay_steps / steps, "buffer_size": steps, **overrides}


class Progress:
    """Counts SB3's training episodes and successes (ended by the time limit, not a collision); a tqdm bar."""

    def __init__(self, total: int, show: bool):
        from stable_baselines3.common.callbacks import BaseCallback
        from tqdm import tqdm

        from twin import interrupts

        bar = tqdm(total=total, desc="sb3 dqn", unit="step", disable=not show)
        counts = self.counts = {"episodes": 0, "successes": 0}

        class _Callback(BaseCallback):
            def _on_step(self) -> bool:
                interrupts.check()
                bar.update(1)
                for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                    if done:
                        counts["episodes"] += 1
                        counts["successes"] += int(bool(info.get("TimeLimit.truncated")))
                return True

            def _on_training_end(self) -> None:
                bar.close()

        self.callback = _Callback()


def train(env: gym.Env, steps: int, seed: int, progress: bool = False, **overrides):
    """SB3's DQN trained `steps` env steps on `env` with sb3_arguments(steps, **overrides); (model, counts)."""
    from stable_baselines3 import DQN

    model = DQN("CnnPolicy", env, seed=seed, device="cpu", verbose=0, **sb3_arguments(steps, **overrides))
    counter = Progress(steps, progress)
    model.learn(total_timesteps=steps, callback=counter.callback)
    return model, counter.counts


def greedy_policy(model, max_depth: float):
    """A tracktwin Policy factory for evaluation: the SB3 model acting greedily on the depth image."""
    def policy_for(env):
        return lambda obs, info: int(model.predict(to_image(obs, max_depth), deterministic=True)[0])

    return policy_for


def evaluate_held_out(model, family: str, episodes: int, progress: bool) -> dict:
    """The model driven by tracktwin's evaluation on the held-out scenes the ablation trials are judged on."""
    from policy.env_setup import EnvSetup
    from policy.evaluate import evaluate_policy

    return evaluate_policy(greedy_policy(model, EnvSetup().max_depth), None, held_out(family, episodes), progress)


def run_trial(seed: int, a: argparse.Namespace) -> dict:
    """Trains and evaluates one seed; the results row."""
    from policy.evaluate import headline

    env = training_env(a.family, seed)
    start = time.monotonic()
    try:
        model, counts = train(env, a.steps, seed, a.progress)
    finally:
        env.close()
    minutes = (time.monotonic() - start) / 60
    summary = evaluate_held_out(model, a.family, a.eval_episodes, a.progress)
    return {"library": f"stable-baselines3 {version('stable-baselines3')}", "torch": version("torch"),
            "seed": seed, "steps": a.steps, "family": a.family, "eval_episodes": a.eval_episodes,
            "command": f"python bench/stock_dqn.py --seeds {seed} --steps {a.steps} --family {a.family} "
                       f"--eval-episodes {a.eval_episodes}",
            "sb3_dqn": {**sb3_arguments(a.steps), "policy": "CnnPolicy (NatureCNN)", "loss": "Huber (SB3's)",
                        "max_grad_norm": model.max_grad_norm},
            "updates": int(model._n_updates), "train_minutes": round(minutes, 1),
            "training_episodes": counts["episodes"], "training_successes": counts["successes"],
            **headline(summary), "scene_generator": generator_version(a.family)}


def over_seeds(values: list[float]) -> str:
    """Mean ± SD and how many seeds gave them."""
    return f"{mean_sd(values, '.2f')} ({len(values)} seed{'s' * (len(values) > 1)})"


def table(stock: dict, ablations: dict) -> str:
    """Markdown: each stock seed's held-out success and collisions beside the COMPARED trials on the same seed,
    means over the seeds each has, and the paired difference on the seeds both ran."""
    rows = sorted((t for t in stock["trials"].values() if on_current_scenes(t["family"], t.get("scene_generator"))),
                  key=lambda t: (t["family"], t["steps"], t["seed"]))
    if not rows:
        return "no finished stock trials on today's scenes yet"
    out = ["| seed | steps | scenes | SB3 DQN: success | collisions / 100 m | "
           + " | ".join(f"{label}: success" for label in COMPARED) + " | SB3 train min |",
           "|---|---|---|---|---|" + "---|" * len(COMPARED) + "---|"]
    ours: dict[str, list[tuple[float, float]]] = {label: [] for label in COMPARED}
    for t in rows:
        cells = []
        for label, variant in COMPARED.items():
            other = ablations["trials"].get(trial_key(variant, t["seed"], t["steps"], t["family"]))
            if other and on_current_scenes(other["family"], other.get("scene_generator")):
                cells.append(f"{other['success_rate']:.2f}")
                ours[label].append((t["success_rate"], other["success_rate"]))
            else:
                cells.append("–")
        out.append(f"| {t['seed']} | {t['steps']} | {t['family']} | {t['success_rate']:.2f} | "
                   f"{t['collisions_per_100m']:.1f} | " + " | ".join(cells) + f" | {t['train_minutes']} |")
    out.append("")
    out.append(f"SB3 DQN: {over_seeds([t['success_rate'] for t in rows])}.")
    for label, pairs in ours.items():
        if pairs:
            diff = statistics.mean(s - o for s, o in pairs)
            out.append(f"{label}: {over_seeds([o for _, o in pairs])} on the same seeds; SB3 minus it: {diff:+.2f}.")
    return "\n".join(out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_trial_arguments(p)
    p.add_argument("--results", type=Path, default=RESULTS, help=f"results file (default {RESULTS})")
    p.add_argument("--table", action="store_true", help="print the results table and stop")
    a = p.parse_args()
    if a.table:
        print(table(load_results(a.results), load_results(ABLATIONS)))
        return
    seeds = a.seeds
    if a.steps <= LEARNING_STARTS:
        raise SystemExit(f"--steps must exceed the {LEARNING_STARTS} steps before learning starts, got {a.steps}")
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)
    from twin.interrupts import leave_on_interrupt

    a.results.parent.mkdir(parents=True, exist_ok=True)
    with leave_on_interrupt("stock_dqn.py", "the same command runs the unfinished seeds again"):
        for seed in seeds:
            key = trial_key(NAME, seed, a.steps, a.family)
            if key in load_results(a.results)["trials"]:
                continue
            row = run_trial(seed, a)
            update_json_locked(a.results, lambda r, key=key, row=row: r["trials"].__setitem__(key, row),
                               empty=lambda: {"trials": {}})
            print(json.dumps(row), flush=True)
    print(table(load_results(a.results), load_results(ABLATIONS)))


if __name__ == "__main__":
    os.environ.setdefault("LP_NUM_THREADS", "1")  # lavapipe's render threads: one core for the env
    main()
