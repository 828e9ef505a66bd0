"""TrackedNav over a set of scenes: every episode starts in a scene drawn from the set.

Training and evaluation draw scenes per episode; a vector env of these gives parallel twins with
autoreset. Each scene's twin is built on first use and kept (building one costs far more than a reset).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from scenes.spec import SceneSpec
from twin.env import EnvConfig, TrackedNavEnv


class MultiSceneEnv(gym.Env):
    """A TrackedNavEnv whose scene is drawn (seeded) at every reset; info["scene"] names it."""

    metadata: ClassVar[dict[str, Any]] = TrackedNavEnv.metadata

    def __init__(self, scenes: Sequence[SceneSpec], config: EnvConfig | None = None):
        if not scenes:
            raise ValueError("MultiSceneEnv needs at least one scene")
        self.scenes, self.config = list(scenes), config or EnvConfig()
        self._envs: dict[int, TrackedNavEnv] = {}
        self.current = self._env(0)
        self.observation_space, self.action_space = self.current.observation_space, self.current.action_space

    def _env(self, index: int) -> TrackedNavEnv:
        if index not in self._envs:
            self._envs[index] = TrackedNavEnv(self.scenes[index], self.config)
        return self._envs[index]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Resets into a scene drawn from the env's seeded generator."""
        super().reset(seed=seed)
        self.current = self._env(int(self.np_random.integers(len(self.scenes))))
        obs, info = self.current.reset(seed=int(self.np_random.integers(2**31)), options=options)
        info["scene"] = self.current.scene_spec.name
        return obs, info

    def step(self, action):
        """Steps the current scene's env."""
        obs, reward, terminated, truncated, info = self.current.step(action)
        info["scene"] = self.current.scene_spec.name
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        """Closes every scene's env."""
        for env in self._envs.values():
            env.close()
        self._envs.clear()


def make_vector_env(scenes: Sequence[SceneSpec], config: EnvConfig, n: int, in_workers: bool = False,
                    render_threads: int = 0, wrapper: Callable[[gym.Env], gym.Env] | None = None
                    ) -> gym.vector.VectorEnv:
    """n MultiSceneEnvs with next-step autoreset: in this process for n = 1 (unless `in_workers`), else one
    process each (spawned: SAPIEN and Vulkan must not be forked); `render_threads` > 0 caps each worker's
    lavapipe threads, so workers and a learner beside them do not oversubscribe the cores. `wrapper` (picklable)
    wraps each MultiSceneEnv, in its worker."""
    if n < 1:
        raise ValueError(f"the number of envs must be >= 1, got {n}")
    fns = [_Factory(scenes, config, render_threads, wrapper) for _ in range(n)]
    if n == 1 and not in_workers:
        return gym.vector.SyncVectorEnv(fns)
    return gym.vector.AsyncVectorEnv(fns, context="spawn")


class _Factory:
    """A picklable env constructor for spawned workers."""

    def __init__(self, scenes: Sequence[SceneSpec], config: EnvConfig, render_threads: int = 0,
                 wrapper: Callable[[gym.Env], gym.Env] | None = None):
        self.scenes, self.config, self.render_threads, self.wrapper = list(scenes), config, render_threads, wrapper

    def __call__(self) -> gym.Env:
        if self.render_threads:  # before the worker's Vulkan device exists
            os.environ["LP_NUM_THREADS"] = str(self.render_threads)
        env = MultiSceneEnv(self.scenes, self.config)
        return self.wrapper(env) if self.wrapper else env


def seeds_for(base: int, n: int) -> list[int]:
    """Distinct reset seeds for n parallel envs from one base seed."""
    return [int(s) for s in np.random.default_rng([base, 7]).integers(0, 2**31, n)]
