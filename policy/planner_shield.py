"""A depth planner's veto on a learned policy's actions (`twin eval` and `twin drive-policy --planner-shield`).

In every state a depth planner (policy.planner.DepthPlanner) sees the same frames and the command in force,
and rolls each action out. The policy's action stands unless the planner found no escape after it while it
found one after another action; then the policy takes its best-valued action among those with an escape.
With a clearance, an escape must keep the footprint that far from every obstacle to count, where some action
has such a roomy one; otherwise the planner's own choice stands until a roomy escape is back (`recover`, the
default), or any escape counts. The planner's own margin (0.1 m) lets a policy pick the action that grazes
a wall, and the next frame, a few centimetres closer, can leave it no escape at all. A point higher than the
robot with open floor seen under it is no obstacle (`pass_under_m`): active stereo's mismatches float there.
Where the planner finds none at all, the policy takes its best-valued action among those whose manoeuvres
last longest; where every manoeuvre is blocked at once (boxed in, or blinded: active stereo's phantom points),
they all tie and the policy's own action stands, so a blinded shield falls back to the policy, not a guess.
This is shielding as in safe RL (a safety filter at deployment); the learned weights are unchanged, so the
same checkpoint is measured with and without it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from policy.agent import shielded
from policy.planner import CLEARANCE_RANGE_M, DepthPlanner, PlannerConfig, planner_for
from twin.drive import Policy
from twin.env import TrackedNavEnv

ActionValues = Callable[[np.ndarray, dict], np.ndarray]
"""(observation, info) -> one value per action (a learned policy's Q-values): the shield's ranking."""


@dataclass(frozen=True)
class ShieldConfig:
    """A planner shield: what its depth planner remembers, and what counts as an escape."""

    memory_frames: int = 60
    """Depth frames the planner remembers, the newest included (60: the planner baseline's)."""
    clearance_m: float = 0.3
    """An escape counts only if it keeps the footprint this far from obstacles (m), where some action has one
    that roomy; 0 = any escape beyond the planner's 0.1 m margin. 0.3 did best on validation scenes (scene seed
    500, no see-through; bench/results/planner_shield.json): 0.85 clean and 0.75 RealSense, against 0.75 and 0.70
    at 0."""
    see_through_m: float = 0.2
    """A remembered point is forgotten once the newest frame sees this far (m) past it (PlannerConfig.
    see_through_m; 0 = never): sensor noise would otherwise box the robot in, and the policy's own action would
    stand unvetted."""
    pass_under_m: float = 0.0
    """A remembered or new obstacle point higher than this (m) goes where the newest frame sees past the space
    under it (PlannerConfig.pass_under_m; 0 = off). The twin's robot is 0.26 m high (its camera's top). Use
    0.26 with active stereo, whose mismatches float over open floor: held out, the shielded policy went from
    0.35 to 0.60 there, and seeds 1-2 reached 0.80 (bench/results/planner_shield.json, 'pass_under'). Off by
    default: in held-out cafes under RealSense it reached 0.60 with it and 0.75 without."""
    by_part: bool = False
    """With pass_under_m (--shield-pass-under): a lower point with open floor seen under it is an obstacle only
    to the robot's parts that reach higher than it (PlannerConfig.by_part; the URDF's collision boxes), so
    active stereo's mismatches at the camera's own height, beside its head, stop blocking the whole footprint.
    Held out under active stereo the shielded policy went from 0.60 to 0.95; clean, RealSense and Kinect kept
    1.00 / 1.00 / 0.95 (bench/results/planner_shield.json, 'by_part'). It costs 1.7x the planner's time per step
    (bench/results/planner_step.json). Off by default, like pass_under_m."""
    confirm_floating: bool = False
    """With by_part (--shield-by-part): a newly seen point floating lower than pass_under_m counts only once the
    next frame sees it again (PlannerConfig.confirm_floating). Held out under active stereo the shielded policy
    went from 0.95 to 1.00 (no collisions); clean, RealSense and Kinect kept 1.00 / 1.00 / 0.95, offices 0.30 ->
    0.35, cafes 0.75 -> 0.70 by a different path, not a hidden obstacle (bench/results/planner_shield.json,
    'confirm_floating'). No added planner time. Over three seeds with all three: 1.00 / 0.95 / 0.85 under active
    stereo (93 % of clean), cafes 0.65 and offices 0.27 against the default shield's 0.68 and 0.27
    ('by_part_confirm_seeds'). Off by default: use the three with an active-stereo camera (SHIELD_PRESETS
    'stereo', `--shield-preset stereo`; `twin eval --sensor stereo` takes it by itself)."""
    confirm_all: bool = False
    """Every newly seen point, floating or not, counts only once the next frame sees it again
    (PlannerConfig.confirm_all): a single frame's mismatch close to the lens, with no floor seen under it, would
    otherwise stay in the memory and can box the robot in. Off, and not in the stereo preset: on validation
    open_many under active stereo its verdicts matched exact depth's in 99 % of the steps against 87 %, yet the
    shielded policy, vetoed less, did worse (bench/results/planner_shield.json, 'confirm_all_validation')."""
    recover: bool = True
    """Where some action keeps an escape but none as roomy as the clearance, the planner's own choice (it weighs
    clearance) stands instead of the policy's best-valued escape, until a roomy one is back. Without it the
    policy kept taking the narrowest escape on offer into a room's corner until none was left. On validation
    scenes (scene seed 500, open_few; bench/results/planner_shield.json 'recovery') it lifted the shipped
    policy from 0.90 / 0.95 / 0.70 to 1.00 under clean / RealSense / Kinect depth."""

    def __post_init__(self) -> None:
        if self.memory_frames < 1 or min(self.clearance_m, self.see_through_m, self.pass_under_m) < 0:
            raise ValueError(f"ShieldConfig needs memory_frames >= 1 and clearance_m, see_through_m and "
                             f"pass_under_m >= 0, got {self.memory_frames}, {self.clearance_m}, "
                             f"{self.see_through_m}, {self.pass_under_m}")
        if self.clearance_m > CLEARANCE_RANGE_M:
            raise ValueError(f"ShieldConfig.clearance_m must be at most {CLEARANCE_RANGE_M} m (the planner's "
                             f"distances count up to that), got {self.clearance_m}")
        self.planner()  # the planner config checks what its fields need of each other

    def planner(self, base: PlannerConfig | None = None) -> PlannerConfig:
        """`base` (default PlannerConfig()) with this memory and forgetting, and no boxed-in warning (a policy
        that drives into walls makes that no news)."""
        return dataclasses.replace(base or PlannerConfig(), memory_frames=self.memory_frames,
                                   see_through_m=self.see_through_m, pass_under_m=self.pass_under_m,
                                   by_part=self.by_part, confirm_floating=self.confirm_floating,
                                   confirm_all=self.confirm_all,
                                   warn_blind=False)


SHIELD_PRESETS: dict[str, dict[str, object]] = {
    "plain": {},
    "stereo": {"pass_under_m": 0.26, "by_part": True, "confirm_floating": True},
}
"""ShieldConfig settings for a kind of depth camera. 'stereo', for active stereo (its mismatches float over open
floor at the camera's height): held out on the three kept seeds, 0.93 of clean success under the rendered
active stereo against 0.35 / 0.00 / 0.00 plain, with cafes and offices unchanged (0.65 and 0.27 against 0.68
and 0.27; bench/results/planner_shield.json, 'by_part_confirm_seeds'). It costs 1.7x the planner's time."""

BLIND_SHARE = 0.5
"""A shield that found no escape after any action in more than this share of its steps was blind there (its
planner boxed in by what it saw) and left the policy unvetted; the summary says so. Plain under active stereo
it was 0.96-0.99 held out; with the default shield in held-out offices, where the robot often is boxed in, at
most 0.34; in open scenes under clean, RealSense and Kinect depth under 0.01 (planner_shield.json)."""


class PlannerShield:
    """Guards one episode at a time and tallies, over all, the steps it vetoed and those with no escape."""

    def __init__(self, config: ShieldConfig, planner: PlannerConfig | None = None):
        self.config, self.planner = config, config.planner(planner)
        self.steps = self.vetoed = self.none_safe = self.none_roomy = 0

    def guard(self, values: ActionValues, env: TrackedNavEnv) -> Policy:
        """The policy that takes the argmax of `values` unless the shield vetoes it, with a fresh planner for
        `env`'s episode."""
        planner = planner_for("planner", env, self.planner)
        return lambda obs, info: self.choose(values(obs, info), planner, obs, info)

    def choose(self, values: np.ndarray, planner: DepthPlanner, obs: np.ndarray, info: dict) -> int:
        """The action for one state: `planner` (one episode's, or a live node's) plans on `obs` and the
        command in force (info: "command", and "step", 0 at a start), and `values` (one per action) rank what
        it allows."""
        q = np.asarray(values, dtype=np.float64)[None]
        planners_choice = planner(obs, info)
        safe = planner.safe_actions
        roomy = safe & (planner.escape_clearance >= self.config.clearance_m)
        # where nothing is safe, the actions whose manoeuvres last longest; boxed in, those are all of them
        longest = planner.escape_seconds >= planner.escape_seconds.max() - 1e-9
        tight = safe.any() and not roomy.any()  # escapes, but none roomy
        if roomy.any():
            allowed = roomy
        elif tight:
            allowed = np.arange(len(safe)) == planners_choice if self.config.recover else safe
        else:
            allowed = longest
        action = int(shielded(q, allowed[None].astype(np.float64), 0.5).argmax(axis=1)[0])
        self.steps += 1
        self.vetoed += int(action != int(q.argmax()))
        self.none_safe += int(not safe.any())
        self.none_roomy += int(tight)
        return action

    def summary(self) -> dict:
        """The shield's config, and the shares of the steps where it vetoed the policy's action, where it saw no
        escape after any action (the longest-lasting ones were allowed) and where it saw escapes but none as
        roomy as the clearance (any escape counted); `blind`: blind_warning's text, or None."""
        steps = max(self.steps, 1)
        return {**dataclasses.asdict(self.config), "steps": self.steps,
                "vetoed_share": round(self.vetoed / steps, 4), "no_safe_action_share": round(self.none_safe / steps, 4),
                "no_roomy_escape_share": round(self.none_roomy / steps, 4), "blind": self.blind_warning()}

    def blind_warning(self) -> str | None:
        """What to tell the user where the shield found no escape in more than BLIND_SHARE of its steps, else
        None."""
        if not self.steps or self.none_safe / self.steps <= BLIND_SHARE:
            return None
        hint = ("" if self.config.by_part else
                "; with an active-stereo camera (a RealSense D400 is one) use --shield-preset stereo")
        return (f"the planner shield found no escape after any action in {100 * self.none_safe / self.steps:.0f} % "
                f"of its {self.steps} steps, so the policy drove unvetted there: the planner saw itself boxed in "
                f"by its depth{hint}")
