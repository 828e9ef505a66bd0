"""How far the planner shield's dead reckoning strays from the twin's true motion, per control step.

In `twin eval` the depth planner moves its remembered points by the command in force over one control step
(policy.planner.DepthPlanner._observe). This drives a shielded policy through held-out scenes and compares
that motion with the pose change the twin reports, so a boxed-in planner can be told from a drifting one.
With --odometry the memory moves by the true motion instead, as on a robot with good odometry.

    python bench/dead_reckoning.py --scenes office --episodes 3
    python bench/dead_reckoning.py --scenes open_few --episodes 20 --randomize [--odometry]
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from policy.checkpoint import load_policy
from policy.env_setup import EnvSetup
from policy.evaluate import EvalConfig, agent_values, evaluate_policy
from policy.planner_shield import PlannerShield, ShieldConfig
from real.frames import planar_matrix, planar_pose
from twin.track_drive import integrate_planar


def drift(policy: str, scenes: str, episodes: int, sensor: str, randomize: bool, odometry: bool = False,
          ahead_m: float = 2.0) -> tuple[np.ndarray, np.ndarray, dict]:
    """Driving a shielded policy: per control step (position error m, yaw error rad) of the planner's dead
    reckoning against the true motion; per step past the shield's memory, how far (m) the dead reckoning has
    moved a point seen `ahead_m` ahead when its oldest frame was taken from where that point really is now; and
    the evaluation's summary. With `odometry` the shield's memory moves by the true motion instead (a perfect
    odometry, as drive-policy's /odom gives where it is good)."""
    trained = load_policy(policy)
    config = EvalConfig(scenes=scenes, episodes=episodes, env=EnvSetup(sensor=sensor, randomize=randomize),
                        planner_shield=ShieldConfig())
    shield = PlannerShield(config.planner_shield, config.planner)
    memory, dt = config.planner_shield.memory_frames, 1.0 / trained.contract.rate_hz
    steps: list[tuple[float, float]] = []
    oldest: list[float] = []

    def policy_for(env):
        guarded = shield.guard(agent_values(trained.agent, trained.contract), env)
        true: list[np.ndarray] = []  # world <- base, as the twin has it
        reckoned: list[np.ndarray] = []  # the same, integrated from the commands as the planner does

        def act(obs, info):
            pose = planar_matrix(*info["pose"])
            if info.get("step", 0) == 0:
                true.clear()
                reckoned.clear()
            else:
                moved = integrate_planar(0.0, 0.0, 0.0, *info["command"], dt)
                truly = planar_pose(np.linalg.inv(true[-1]) @ pose)
                if odometry:
                    info = {**info, "motion": truly}
                steps.append((math.hypot(truly[0] - moved[0], truly[1] - moved[1]), abs(truly[2] - moved[2])))
                reckoned.append(reckoned[-1] @ planar_matrix(*moved))
            if not reckoned:
                reckoned.append(pose)
            true.append(pose)
            if len(true) > memory:
                point = np.array([ahead_m, 0.0, 0.0, 1.0])  # in the base frame of the oldest remembered step
                really = np.linalg.inv(true[-1]) @ true[-1 - memory] @ point
                placed = np.linalg.inv(reckoned[-1]) @ reckoned[-1 - memory] @ point
                oldest.append(float(np.hypot(*(really - placed)[:2])))
            return guarded(obs, info)
        return act

    summary = evaluate_policy(policy_for, trained.contract, config, progress=True)
    return np.array(steps), np.array(oldest), {**summary, "planner_shield": shield.summary()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", default="lnd3qn_curriculum_randomised", help="checkpoint or shipped policy")
    p.add_argument("--scenes", default="office", help="scene family (held-out scene seed 1000)")
    p.add_argument("--episodes", type=int, default=3, help="episodes, one scene each (default 3)")
    p.add_argument("--sensor", default="realsense", choices=("clean", "realsense", "stereo", "kinect"),
                   help="depth sensor model (default realsense)")
    p.add_argument("--randomize", action="store_true", help="randomised scenes: track slip the planner does not know")
    p.add_argument("--odometry", action="store_true",
                   help="move the shield's memory by the true motion (a perfect odometry) instead of the commands")
    a = p.parse_args()
    if a.episodes < 1:
        p.error(f"--episodes must be >= 1, got {a.episodes}")
    errors, oldest, summary = drift(a.policy, a.scenes, a.episodes, a.sensor, a.randomize, a.odometry)
    shield = summary["planner_shield"]
    if not len(errors):
        sys.exit("dead_reckoning: no steps were driven")
    pos, yaw = errors.T
    print(f"{a.scenes}, {a.sensor}{', randomised' if a.randomize else ''}, {len(errors)} steps: position error "
          f"per step mean {pos.mean() * 1000:.2f} mm, 95th percentile {np.percentile(pos, 95) * 1000:.2f} mm; yaw "
          f"error mean {np.degrees(yaw.mean()):.3f} deg. A point 2 m ahead when the oldest of "
          f"{shield['memory_frames']} remembered frames was taken is misplaced by "
          + (f"{np.mean(oldest):.3f} m on average (95th percentile {np.percentile(oldest, 95):.3f} m, "
             f"{len(oldest)} steps)" if len(oldest) else "- (no episode outlasted the memory)")
          + f". The shield, its memory moved by {'the true motion' if a.odometry else 'the commands'}, saw no escape "
          f"in {shield['no_safe_action_share']:.0%} of its steps; success {summary['success_rate']:.2f}, "
          f"{summary['collisions_per_100m']:.2f} collisions per 100 m over {summary['episodes']} episodes.")


if __name__ == "__main__":
    main()
