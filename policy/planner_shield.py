"""A depth planner's veto on a learned policy's actions (`twin eval --planner-shield FRAMES`).

In every state a depth planner (policy.planner.DepthPlanner) sees the same frames and the command in force,
and rolls each action out. The policy's action stands unless the planner found no escape after it while it
found one after another action; then the policy takes its best-valued action among those with an escape.
Where the planner finds none at all (boxed in, or blinded: active stereo's phantom points block every
manoeuvre), the policy's own action stands, so the shield falls back to the policy and never to a guess.
This is shielding as in safe RL (a safety filter at deployment); the learned weights are unchanged, so the
same checkpoint is measured with and without it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from policy.agent import shielded
from policy.planner import PlannerConfig, planner_for
from twin.drive import Policy
from twin.env import TrackedNavEnv

ActionValues = Callable[[np.ndarray, dict], np.ndarray]
"""(observation, info) -> one value per action (a learned policy's Q-values): the shield's ranking."""


class PlannerShield:
    """Guards one episode at a time and tallies, over all, the steps it vetoed and those with no escape."""

    def __init__(self, planner: PlannerConfig):
        self.planner = planner
        self.steps = self.vetoed = self.none_safe = 0

    def guard(self, values: ActionValues, env: TrackedNavEnv) -> Policy:
        """The policy that takes the argmax of `values` unless the shield vetoes it, with a fresh planner for
        `env`'s episode."""
        planner = planner_for("planner", env, self.planner)

        def act(obs: np.ndarray, info: dict) -> int:
            q = np.asarray(values(obs, info), dtype=np.float64)[None]
            planner(obs, info)
            safe = planner.safe_actions
            # where nothing is safe, every action is equally so and the policy's own argmax stands
            action = int(shielded(q, safe[None].astype(np.float64), 0.5).argmax(axis=1)[0])
            self.steps += 1
            self.vetoed += int(action != int(q.argmax()))
            self.none_safe += int(not safe.any())
            return action

        return act

    def summary(self) -> dict:
        """The planner's memory, and the shares of the steps where it vetoed the policy's action and where it
        saw no escape after any action (the policy's own action stood)."""
        steps = max(self.steps, 1)
        return {"memory_frames": self.planner.memory_frames, "steps": self.steps,
                "vetoed_share": round(self.vetoed / steps, 4), "no_safe_action_share": round(self.none_safe / steps, 4)}
