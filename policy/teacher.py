"""A teacher for training: a planner that labels every state the agent visits with the action it would take.

The agent acts on its own (the labels steer the robot only where TrainConfig.teacher_drive lets the teacher
drive), so the labelled states are the ones the learner reaches, as in DAgger (Ross et al. 2011); with
AgentConfig.imitation_weight > 0 it learns a large-margin loss towards the labels beside its TD loss (DQfD,
Hester et al. 2018). Each state also carries the planner's verdict on every action, whether it keeps an
escape to the horizon, which a safety head learns with AgentConfig.safety_weight > 0. The trained policy acts
on depth stacks alone: the teacher exists only in training.
`planner` (policy.planner.DepthPlanner) sees what the robot could know on the real machine; `oracle`
(MapPlanner) uses the scene's map, a privileged teacher.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np

from policy.planner import PlannerConfig, planner_for
from policy.replay import NO_LABEL

TEACHING = PlannerConfig(warn_blind=False)
"""The planner's config as a teacher."""

LABEL_KEY = "teacher_action"
"""The info entry that holds the teacher's action in the observation a reset or step returns."""

SAFE_KEY = "teacher_safe"
"""The info entry that holds, per action, whether the teacher found a safe escape after it in that state."""


class TeacherLabels(gym.Wrapper):
    """A MultiSceneEnv whose reset and step infos carry the teacher's action in the state they return, and
    its per-action safety verdicts."""

    def __init__(self, env: gym.Env, teacher: str, memory_frames: int = 0):
        super().__init__(env)
        self.teacher = teacher  # planner_for refuses an unknown name at the first reset
        self.config = dataclasses.replace(TEACHING, memory_frames=memory_frames) if memory_frames else TEACHING
        self._planner = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._planner = planner_for(self.teacher, self.env.unwrapped.current, self.config)  # this episode's scene
        info[LABEL_KEY] = self._planner(obs, info)
        info[SAFE_KEY] = self._planner.safe_actions.copy()
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        # The state after the episode's end is never learnt from: no label, no planning.
        ended = terminated or truncated
        info[LABEL_KEY] = NO_LABEL if ended else self._planner(obs, info)
        info[SAFE_KEY] = np.zeros(self.action_space.n, bool) if ended else self._planner.safe_actions.copy()
        return obs, reward, terminated, truncated, info


class WithTeacher:
    """A picklable wrapper factory for make_vector_env (the envs may be in spawned workers); TrainConfig
    has checked the teacher's name."""

    def __init__(self, teacher: str, memory_frames: int = 0):
        self.teacher = teacher
        self.memory_frames = memory_frames

    def __call__(self, env: gym.Env) -> TeacherLabels:
        return TeacherLabels(env, self.teacher, self.memory_frames)
