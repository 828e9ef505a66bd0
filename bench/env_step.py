"""Benchmark: raw SAPIEN depth render at 128x160 vs. a TrackedNav-v0 step, one env and N envs in processes.

Prints one JSON object. The ratio env_step / raw_render shows how much sits on top of rendering; all
numbers come from this one run on this machine (timings on shared machines are noisy, ratios less so).
Usage: python bench/env_step.py [--steps 500] [--envs 2] [--scene env1_open]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import gymnasium as gym
import numpy as np

import twin  # noqa: F401  (registers TrackedNav-v0)
from scenes.catalog import resolve_scene
from twin.camera import DepthCameraConfig
from twin.sim import SimConfig, TwinSim


def time_render(scene_name: str, n: int, shader: str) -> float:
    """Seconds per update_render + take_picture + depth read, policy view, with `shader`."""
    sim = TwinSim(resolve_scene(scene_name), SimConfig(camera=DepthCameraConfig(shader=shader)))
    for _ in range(20):
        sim.render()
        sim.depth()
    t = time.perf_counter()
    for _ in range(n):
        sim.render()
        sim.depth()
    dt = (time.perf_counter() - t) / n
    sim.close()
    return dt


def time_env(scene_name: str, n: int) -> float:
    env = gym.make("TrackedNav-v0", scene=scene_name)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(20):
        env.step(env.action_space.sample())
    t = time.perf_counter()
    for _ in range(n):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    dt = (time.perf_counter() - t) / n
    env.close()
    return dt


def time_vector(scene_name: str, n_envs: int, n: int) -> float:
    """Env steps per second over all envs of an AsyncVectorEnv (processes, 'spawn')."""
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make("twin:TrackedNav-v0", scene=scene_name)] * n_envs,
                                     context="spawn")
    envs.reset(seed=list(range(n_envs)))
    rng = np.random.default_rng(0)
    for _ in range(10):
        envs.step(rng.integers(0, 7, n_envs))
    t = time.perf_counter()
    for _ in range(n):
        envs.step(rng.integers(0, 7, n_envs))
    sps = n * n_envs / (time.perf_counter() - t)
    envs.close()
    return sps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=500, help="timed iterations per measurement (default 500)")
    p.add_argument("--envs", type=int, default=2, help="parallel envs for the vector measurement (default 2)")
    p.add_argument("--scene", default="env1_open", help="scene (default env1_open)")
    a = p.parse_args()
    render_min = time_render(a.scene, a.steps, "minimal")
    render_def = time_render(a.scene, a.steps, "default")
    step = time_env(a.scene, a.steps)
    vec_sps = time_vector(a.scene, a.envs, max(50, a.steps // 2))
    print(json.dumps({
        "bench": "env_step",
        "cpus": os.cpu_count(),
        "scene": a.scene,
        "raw_render_ms_minimal_shader": round(render_min * 1e3, 3),
        "raw_render_ms_default_shader": round(render_def * 1e3, 3),
        "default_over_minimal_shader": round(render_def / render_min, 2),
        "env_step_ms": round(step * 1e3, 3),
        "env_steps_per_s_1_env": round(1 / step, 1),
        f"env_steps_per_s_{a.envs}_envs_processes": round(vec_sps, 1),
        "vector_speedup": round(vec_sps * step, 2),
        "env_step_over_raw_render": round(step / render_min, 2),
    }, indent=2))


if __name__ == "__main__":
    main()
