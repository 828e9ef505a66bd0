"""Hand-written planners: the references a learned policy is measured against.

Both roll every action out, followed by escape manoeuvres from the same action table (an action sets only v
or only w, so slowing down and turning hard take two steps), and end a roll-out where the footprint comes
within `margin_m` of an obstacle. An escape that lasts the horizon ends in a closed circle, which the robot
could drive for ever. Among the actions that keep such an escape, they take the one that can be held
longest, weighed with its escape's clearance and a little of the paper's reward; if none keeps one, the one
whose escape lasts longest. They differ in what they know of the obstacles:

- `DepthPlanner` sees what a learned policy sees, the newest depth frame, plus what the robot knows of
  itself: the camera's intrinsics and mount, its footprint and the command in force. It remembers obstacle
  points (depth pixels between `min_height` and `max_height` above the floor) of its last frames by dead
  reckoning. Where it succeeds, the task is solvable from depth alone.
- `MapPlanner` is an oracle: it knows the scene's walls and obstacles, where the persons are now (not
  where they will walk) and the robot's true pose. Its success is what a policy with this robot's actions
  can reach when it knows the map: a floor under what a scene family allows. It is a heuristic, not an
  optimal planner, so a scene it fails is not proven impossible.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from scenes.contract import ActionTable, Intrinsics
from scenes.geometry import ClearanceMap
from twin.env import TrackedNavEnv
from twin.persons import BODY_RADIUS
from twin.robot import default_urdf, read_collision_boxes, read_geometry, urdf_optical_in_base
from twin.track_drive import integrate_planar

log = logging.getLogger(__name__)

CLEARANCE_RANGE_M = 2.0
"""A roll-out's clearance counts up to this (m); a roomier one reads as this: the choice weighs clearance up to
PlannerConfig.clearance_cap_m, and a shield's escapes up to its clearance_m, neither more. So the depth
planner's distance grids reach only this far past the points they hold, not over the whole roll-out reach."""

_ROLLOUTS: dict[tuple, np.ndarray] = {}
"""Roll-out poses by (actions, footprint, control step, config, command): they depend on nothing else."""


@dataclass(frozen=True)
class PlannerConfig:
    """How a planner looks ahead and, for the depth planner, sees."""

    horizon_s: float = 16.0
    """How long each manoeuvre is rolled out (s): the longest delay (3 s), slowing and turning (0.4 s) and
    a full circle at the slow speed and the hardest turn (12 s). A circle closed without a collision can be
    driven for ever among static obstacles, so a manoeuvre that ends in one is safe beyond the horizon."""
    rollout_dt: float = 0.2
    """Time step of the roll-outs (s)."""
    hold_s: float = 3.0
    """Among safe actions, being able to hold one for longer than this (s) counts no more."""
    reward_weight: float = 0.1
    """Weight of the paper's step reward (at most 4.2, at full speed) against those seconds."""
    clearance_weight: float = 4.0
    """Weight of the best manoeuvre's smallest distance to an obstacle (m) against those seconds: a plan
    that grazes a wall fails as soon as a closer look moves the wall a few centimetres."""
    clearance_cap_m: float = 0.5
    """That distance counts up to this (m)."""
    delay_steps: tuple[int, ...] = tuple(range(1, 16))
    """Control steps an escape may keep the first action's command before it slows down and turns hard.
    With every count from 1, the rest of last step's escape is among this step's: an escape once found
    stays found."""
    margin_m: float = 0.1
    """A roll-out ends where a point of the footprint's outline comes this close to an obstacle (m)."""
    min_height: float = 0.04
    """Depth points lower than this above the floor are floor (m)."""
    max_height: float = 0.6
    """Depth points higher than this pass over the robot (m)."""
    memory_frames: int = 60
    """Frames whose obstacle points the depth planner remembers, the newest included."""
    see_through_m: float = 0.0
    """A remembered point is forgotten once the newest frame sees more than this far (m) past it, through
    where it was. Sensor noise (a RealSense's flying pixels at silhouettes) puts points in free space, and 60
    frames of them box a robot in; what the camera no longer sees (an obstacle beside the robot) is kept,
    and a walking person's old places are dropped as the camera sees past them. 0 = every point is kept for
    the whole memory (the planner baseline's and teacher's figures)."""
    pass_under_m: float = 0.0
    """The robot's height (m; the twin's top is its camera, at 0.26 m). An obstacle point higher than this is
    dropped (newest frame) or forgotten (remembered) where the newest frame sees more than see_through_m past
    the space under it, at any cell_m step from min_height up: it does not stand on the floor, so the robot
    passes under it (a chair's seat, a table's top); what stands under it in the robot's way shows points of
    its own. Active stereo's mismatches float at 0.3-0.6 m over open floor; a floor-standing obstacle hides
    the space under it. Points lower than this are never dropped. 0 = off; needs see_through_m > 0."""
    by_part: bool = False
    """With pass_under_m: a point lower than pass_under_m with open floor seen under it is an obstacle only to
    the robot's parts that reach higher than it (its URDF's collision boxes, head at rest: the twin's tracks
    top out at 0.12 m, its chassis at 0.18 m, its pan base at 0.23 m, its camera at 0.26 m), not to the whole
    footprint; once seen floating, a point stays so. Active stereo's lowest mismatches float at the camera's
    own height, 0.2-0.25 m from it, where they block every manoeuvre of the footprint but few of the camera's.
    While the head is away from rest (set_mount), the whole footprint counts again."""
    confirm_floating: bool = False
    """With by_part: a newly seen point floating between the lowest part top and pass_under_m counts only once
    the next frame sees one too in its cell or a neighbouring one (or one is remembered there), one step late.
    Active stereo's mismatches at the camera's height come and go from frame to frame; what is really there is
    seen again. It holds while the head is away from rest too: it judges the sighting, not the parts."""
    confirm_all: bool = False
    """As confirm_floating, for every newly seen obstacle point, floating or not, one step late. Active stereo
    also mismatches where no floor shows under the point (close to the lens, below the view's bottom edge):
    seen for one frame, such points stayed in the memory, and three about 0.25 m off the front corner blocked
    every manoeuvre (held-out open_many, scene 4 of seed 1000: the shield then drove blind into an obstacle).
    What it did to a shielded policy's success: ShieldConfig.confirm_all."""
    cell_m: float = 0.05
    """The depth planner's obstacle points fall into cells of this size (m)."""
    pixel_stride: int = 2
    """Every n-th pixel row and column is read."""
    warn_blind: bool = True
    """The depth planner warns, once per episode, when every manoeuvre is blocked at once; a teacher
    labelling a learner's states turns it off (the learner drives into walls, so it is no news there)."""

    def __post_init__(self) -> None:
        if not 0 < self.rollout_dt <= self.horizon_s:
            raise ValueError(f"PlannerConfig needs 0 < rollout_dt <= horizon_s, got {self.rollout_dt}, "
                             f"{self.horizon_s}")
        if min(self.memory_frames, self.pixel_stride) < 1 or self.cell_m <= 0 or self.see_through_m < 0:
            raise ValueError("PlannerConfig.memory_frames and pixel_stride must be >= 1, cell_m > 0, "
                             "see_through_m >= 0")
        if self.pass_under_m < 0 or (self.pass_under_m and not self.see_through_m > 0):
            raise ValueError(f"PlannerConfig.pass_under_m needs see_through_m > 0 (it sees past the space under a "
                             f"point) and must be >= 0, got {self.pass_under_m} with see_through_m "
                             f"{self.see_through_m}")
        if not 0 <= self.clearance_cap_m <= CLEARANCE_RANGE_M:
            raise ValueError(f"PlannerConfig.clearance_cap_m must be in [0, {CLEARANCE_RANGE_M}] m (distances count up "
                             f"to CLEARANCE_RANGE_M), got {self.clearance_cap_m}")
        if self.by_part and not self.pass_under_m > 0:
            raise ValueError("PlannerConfig.by_part needs pass_under_m > 0 (it judges the points that float lower "
                             "than it)")
        if self.confirm_floating and not self.by_part:
            raise ValueError("PlannerConfig.confirm_floating needs by_part (it confirms the points by_part lets "
                             "float)")


REPEAT = -1
"""In a manoeuvre: take the first action again."""


class _RolloutPlanner:
    """What both planners share: the manoeuvres, their roll-outs and the choice; `_nearest` is what differs."""

    def __init__(self, actions: ActionTable, footprint: tuple[float, float], control_dt: float,
                 config: PlannerConfig | None):
        self.actions, self.control_dt = actions, control_dt
        self.config = cfg = config or PlannerConfig()
        self._half = np.array(footprint) / 2
        self._body = _outline(self._half, spacing=0.1)
        self._times = np.arange(1, round(cfg.horizon_s / cfg.rollout_dt) + 1) * cfg.rollout_dt
        self._plans = self._manoeuvres()
        self._rollout_key = (actions, tuple(footprint), control_dt, cfg)
        self.safe_actions = np.zeros(len(actions), bool)
        """After a call: which actions kept an escape to the horizon (a teacher's per-action verdict)."""
        self.escape_clearance = np.zeros(len(actions))
        """After a call: per action, the footprint's smallest distance to an obstacle (m, at most
        CLEARANCE_RANGE_M) along its roomiest escape to the horizon; 0 where it kept none."""
        self.escape_seconds = np.zeros(len(actions))
        """After a call: per action, how long its longest manoeuvre lasts (s; the horizon where it escapes)."""

    def __call__(self, observation: np.ndarray, info: dict) -> int:
        v, w = info["command"]
        self._observe(observation, info)
        poses = self._rollouts(v, w)  # (actions, manoeuvres, times, 3) in the robot's frame
        # The few short manoeuvres first; the delayed ones only for actions still without an escape.
        short = len(self._plans) - 2 * len(self.config.delay_steps)
        survival, clearance = np.zeros(poses.shape[:2]), np.zeros(poses.shape[:2])
        survival[:, :short], clearance[:, :short] = self._survival(poses[:, :short])
        horizon = len(self._times) * self.config.rollout_dt
        stuck = survival.max(axis=1) < horizon - 1e-9
        if stuck.any():
            survival[stuck, short:], clearance[stuck, short:] = self._survival(poses[stuck, short:])
        if not survival.any():
            self._boxed_in(info)
        cfg, best, best_key = self.config, 0, None
        self.safe_actions = np.zeros(len(self.actions), bool)
        self.escape_clearance = np.zeros(len(self.actions))
        self.escape_seconds = np.zeros(len(self.actions))
        for index in range(len(self.actions)):
            # An action is as good as its best manoeuvre: the longest, then the one farthest from obstacles.
            escape = max(zip(survival[index], clearance[index], strict=True))
            first_v, first_w = self.actions.apply(index, v, w)
            reward = first_v**2 * np.cos(3.0 * first_v * first_w)
            # Manoeuvre 0 holds the action itself.
            key = (escape[0] >= horizon - 1e-9, escape[0], min(survival[index, 0], cfg.hold_s)
                   + cfg.reward_weight * reward + cfg.clearance_weight * min(escape[1], cfg.clearance_cap_m))
            self.safe_actions[index] = key[0]
            self.escape_clearance[index] = escape[1] if key[0] else 0.0
            self.escape_seconds[index] = escape[0]
            if best_key is None or key > best_key:
                best, best_key = index, key
        return best

    def _survival(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(seconds each (..., times, 3) roll-out lasts before the footprint comes within the margin of an
        obstacle, the footprint's smallest distance to one until then, at most CLEARANCE_RANGE_M)."""
        nearest = self._nearest(poses.reshape(-1, 3)).reshape(poses.shape[:-1])
        blocked = nearest < self.config.margin_m
        steps = np.where(blocked.any(axis=-1), blocked.argmax(axis=-1), len(self._times))
        before = np.where(np.arange(len(self._times)) < steps[..., None], nearest, np.inf)
        return steps * self.config.rollout_dt, np.minimum(before.min(axis=-1), CLEARANCE_RANGE_M)

    def _observe(self, observation: np.ndarray, info: dict) -> None:
        """Takes in what this step shows."""

    def _nearest(self, poses: np.ndarray) -> np.ndarray:
        """Per (n, 3) pose, the footprint's smallest distance (m) to an obstacle the planner knows of."""
        return self._distance(_place(self._body, poses)).min(axis=1)

    def _boxed_in(self, info: dict) -> None:
        """Every manoeuvre is blocked from its first step: the choice left is blind."""

    def _distance(self, samples: np.ndarray) -> np.ndarray:
        """Distance (m) from each (..., 2) robot-frame point to the nearest obstacle the planner knows of."""
        raise NotImplementedError

    def _manoeuvres(self) -> list[tuple[int, ...]]:
        """The continuations tried after a first action (as offsets into the action table; -1 repeats the
        first action, which keeps its command): hold it; or turn hard and slow down, at once or after each
        of `delay_steps`. A hard turn is then held to the horizon."""
        table = self.actions.actions
        slow = min((i for i, a in enumerate(table) if a.component == "v"), key=lambda i: table[i].value)
        turns = [i for i, a in enumerate(table) if a.component == "w"]
        hard = [max(turns, key=lambda i: table[i].value), min(turns, key=lambda i: table[i].value)]
        plans: list[tuple[int, ...]] = [(), *((t,) for t in hard), *((t, slow) for t in hard),
                                         *((slow, t) for t in hard)]
        return plans + [(*(REPEAT,) * k, slow, t) for t in hard for k in self.config.delay_steps]

    def _rollouts(self, v: float, w: float) -> np.ndarray:
        """The roll-out poses from command (v, w), cached per command for every planner of the same robot,
        action table and config (a planner lives one episode; the poses cost about 0.1 s per command)."""
        key = (*self._rollout_key, round(v, 6), round(w, 6))
        if key not in _ROLLOUTS:
            _ROLLOUTS[key] = np.array([[self._rollout(v, w, (first, *(first if a == REPEAT else a for a in m)))
                                          for m in self._plans] for first in range(len(self.actions))])
        return _ROLLOUTS[key]

    def _rollout(self, v: float, w: float, plan: tuple[int, ...]) -> np.ndarray:
        """(times, 3) poses when `plan`'s actions are taken one per control step, the last one held."""
        poses = np.empty((len(self._times), 3))
        x = y = yaw = elapsed = 0.0
        taken = 0
        for i, t in enumerate(self._times):
            step = int(np.ceil(t / self.control_dt - 1e-9)) - 1  # the control step that (t - dt, t] is in
            while taken < len(plan) and taken <= step:
                v, w = self.actions.apply(plan[taken], v, w)
                taken += 1
            x, y, yaw = integrate_planar(x, y, yaw, v, w, t - elapsed)
            elapsed = t
            poses[i] = x, y, yaw
        return poses


class DepthPlanner(_RolloutPlanner):
    """A policy `(observation, info) -> action` that plans on the obstacles its depth frames showed."""

    def __init__(self, actions: ActionTable, intrinsics: Intrinsics, optical_in_base: np.ndarray,
                 footprint: tuple[float, float], control_dt: float, config: PlannerConfig | None = None,
                 parts: tuple[tuple[float, ...], ...] = (), parts_mount: np.ndarray | None = None):
        """`parts`: the robot's collision boxes in base_link (twin.robot.read_collision_boxes), which
        PlannerConfig.by_part needs; they hold while the camera is at `parts_mount` (the head at rest; default
        `optical_in_base`)."""
        super().__init__(actions, footprint, control_dt, config)
        cfg = self.config
        if cfg.by_part and not parts:
            raise ValueError("PlannerConfig.by_part needs the robot's parts (its collision boxes)")
        boxes = np.array(parts, float).reshape(-1, 6)
        # Floating points fall in levels by the part tops they rise above; level 0 is the whole footprint.
        self._tops = np.unique(boxes[:, 5]) if cfg.by_part else np.array([np.inf])
        self._part_outlines = [self._body] + [_parts_outline(boxes[boxes[:, 5] >= top]) for top in self._tops[1:]]
        self._rows = np.arange(0, intrinsics.height, cfg.pixel_stride)
        self._cols = np.arange(0, intrinsics.width, cfg.pixel_stride)
        u, v = np.meshgrid(self._cols, self._rows)
        # Rays in the optical frame (x right, y down, z forward) per metre of depth.
        self._optical_rays = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                                       np.ones(u.shape)], axis=-1).reshape(-1, 3)
        self._intrinsics = intrinsics
        self._rest_mount = np.array(optical_in_base if parts_mount is None else parts_mount, float)
        self.set_mount(optical_in_base)
        fastest = max(abs(a.value) for a in actions.actions if a.component == "v")
        self._reach = fastest * cfg.horizon_s + float(np.hypot(*self._half)) + cfg.margin_m + cfg.cell_m
        self._size = int(np.ceil(2 * self._reach / cfg.cell_m))  # cells across the square the roll-outs reach
        self._memory: list[np.ndarray] = []
        self._pending = np.zeros((0, 4))  # the last frame's floating points awaiting a second sighting
        self._episode, self._warned_in_episode = 0, -1

    def set_mount(self, optical_in_base: np.ndarray) -> None:
        """Sees the next frames from this camera pose in base_link (a pan-tilt head moved). The remembered
        points stay: they are in base_link already."""
        self.optical_in_base = np.array(optical_in_base, float)
        self._rays = self._optical_rays @ self.optical_in_base[:3, :3].T
        self._camera, self._rotation = self.optical_in_base[:3, 3], self.optical_in_base[:3, :3]
        # the parts were read with the head at rest; moved, it may sweep anywhere over the footprint
        self._head_at_rest = bool(np.allclose(self.optical_in_base, self._rest_mount, atol=1e-4))

    @classmethod
    def for_env(cls, env: TrackedNavEnv, config: PlannerConfig | None = None) -> DepthPlanner:
        """The planner for the robot and camera of `env` (base_link's origin is on the floor)."""
        robot, sim = env.sim.robot, env.config.sim
        return cls(env.config.actions, sim.camera.policy_intrinsics(), robot.optical_in_base(),
                   (robot.geometry.length, robot.geometry.width), 1.0 / sim.control_hz, config,
                   read_collision_boxes(str(robot.urdf)), urdf_optical_in_base(robot.urdf))

    @classmethod
    def for_robot(cls, actions: ActionTable, intrinsics: Intrinsics, control_dt: float,
                  config: PlannerConfig | None = None, urdf: Path | None = None,
                  optical_in_base: np.ndarray | None = None) -> DepthPlanner:
        """The planner for the robot of `urdf` (default the twin's), seeing through `intrinsics` (a live
        camera's, at the policy's frame size) from `optical_in_base` (default the URDF's mount, head at rest):
        a live node's, with no twin built."""
        geometry, at_rest = read_geometry(str(urdf or default_urdf())), urdf_optical_in_base(urdf)
        mount = at_rest if optical_in_base is None else optical_in_base
        return cls(actions, intrinsics, mount, (geometry.length, geometry.width), control_dt, config,
                   read_collision_boxes(str(urdf or default_urdf())), at_rest)

    @property
    def obstacle_points(self) -> np.ndarray:
        """(N, 2) the remembered obstacle points in the robot's frame (x forward, y left, metres)."""
        return self._thin(np.concatenate(self._memory))[:, :2] if self._memory else np.zeros((0, 2))

    def _observe(self, observation: np.ndarray, info: dict) -> None:
        """Moves the remembered points by the last step's motion, forgets those the newest frame sees through
        (see_through_m) or, higher than the robot, sees past the space under (pass_under_m), and adds the
        newest frame's but those it sees past the space under; with by_part, lower points it sees past the
        space under are marked floating. The motion is info["motion"] where given (x, y, yaw of this step's
        base in the last step's: a live robot's odometry), else the command's dead reckoning, which a
        slipping track makes drift."""
        if info.get("step", 0) == 0:
            self._memory.clear()
            self._pending = np.zeros((0, 4))
            self._episode += 1
        elif self._memory:
            moved = info.get("motion")
            if moved is None:
                moved = integrate_planar(0.0, 0.0, 0.0, *info["command"], self.control_dt)
            *self._memory, self._pending = [np.concatenate([_place_inverse(p[:, :2], moved), p[:, 2:]], axis=1)
                                            for p in (*self._memory, self._pending)]
            if self.config.see_through_m > 0:
                self._memory = [self._judge_floating(p[~self._seen_through(p, observation[-1])], observation[-1])
                                for p in self._memory]
        points = self._thin(self._judge_floating(self._obstacle_points(observation[-1]), observation[-1]))
        if self.config.confirm_floating or self.config.confirm_all:
            points, self._pending = self._confirmed(points)
        self._memory.append(points)
        del self._memory[:-self.config.memory_frames]
        known = self._thin(np.concatenate(self._memory))
        self._grids = [self._occupancy(known[known[:, 3] == level, :2]) for level in range(len(self._tops))]

    def _judge_floating(self, points: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """(N, 4) points without those higher than pass_under_m that `frame` sees past the space under, and
        with the level (column 3) of the lower ones it does set by their height (by_part)."""
        floating = self._seen_under(points, frame)
        gone = floating & (points[:, 2] > self.config.pass_under_m)
        points = points.copy()
        points[floating, 3] = self._level(points[floating, 2])
        return points[~gone]

    def _confirmed(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(`points` without the floating ones (level >= 1; confirm_all: any) seen for the first time, those): a
        point is seen again where the last frame's pending ones or the remembered ones (floating ones, for a
        floating point) hold its cell or a neighbouring one (confirm_floating, confirm_all)."""
        everything = self.config.confirm_all
        fresh = np.ones(len(points), bool) if everything else points[:, 3] > 0
        known = np.concatenate([self._pending] + [p if everything else p[p[:, 3] > 0] for p in self._memory])
        near = (self._cells(known)[:, None, :] + np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1]), axis=-1)
                .reshape(1, 9, 2)).reshape(-1, 2)
        unconfirmed = fresh.copy()
        unconfirmed[fresh] = ~np.isin(_cell_keys(self._cells(points[fresh])), _cell_keys(near))
        return points[~unconfirmed], points[unconfirmed]

    def _level(self, heights: np.ndarray) -> np.ndarray:
        """The level of floating points at `heights`: how many part tops they rise above (at most the last)."""
        return np.minimum(np.searchsorted(self._tops, heights, side="left"), len(self._tops) - 1)

    def _seen_through(self, points: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """Which (N, 4) base-frame points `frame` shows valid depth more than see_through_m beyond."""
        return self._seen_past((points[:, :3] - self._camera) @ self._rotation, frame)

    def _seen_past(self, local: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """Which (..., 3) optical-frame points `frame` shows valid depth more than see_through_m beyond."""
        k, z = self._intrinsics, local[..., 2]
        ahead = z > 1e-3
        safe_z = np.where(ahead, z, 1.0)
        u = np.where(ahead, np.round(k.fx * local[..., 0] / safe_z + k.cx), -1).astype(int)
        v = np.where(ahead, np.round(k.fy * local[..., 1] / safe_z + k.cy), -1).astype(int)
        inside = ahead & (u >= 0) & (u < frame.shape[1]) & (v >= 0) & (v < frame.shape[0])
        seen = np.where(inside, frame[np.where(inside, v, 0), np.where(inside, u, 0)], 0.0)
        return inside & (seen > 0) & (seen > z + self.config.see_through_m)

    def _seen_under(self, points: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """Which (N, 4) base-frame points not yet floating, higher than pass_under_m (by_part: than the lowest
        part top), `frame` sees past the space under, at any cell_m step from min_height up to the point."""
        cfg = self.config
        under = np.zeros(len(points), bool)
        lowest = min(cfg.pass_under_m, self._tops[0])
        high = np.flatnonzero((points[:, 2] > lowest) & (points[:, 3] == 0)) if cfg.pass_under_m > 0 else []
        if not len(high):
            return under
        heights = np.arange(cfg.min_height, cfg.max_height, cfg.cell_m)
        floor = points[high, :3].copy()
        floor[:, 2] = 0.0
        # (points, heights, 3) in the optical frame: a step up in base z is a step along the rotation's z row
        local = ((floor - self._camera) @ self._rotation)[:, None] + heights[None, :, None] * self._rotation[2]
        below = heights[None] < points[high, 2, None] - cfg.cell_m / 2
        under[high] = (self._seen_past(local, frame) & below).any(axis=1)
        return under

    def _boxed_in(self, info: dict) -> None:
        # Once per episode: with clear ground around, this means phantom points near the robot (active
        # stereo's mismatches floating ahead do it; see pass_under_m), and the planner then drives blind.
        if self.config.warn_blind and self._warned_in_episode != self._episode:
            self._warned_in_episode = self._episode
            log.warning("depth planner: at step %d every manoeuvre is blocked at once (obstacle points within "
                        "%.2f m of the footprint); if the robot is not against an obstacle, the depth holds "
                        "phantom points near it and the planner is driving blind", info.get("step", 0),
                        self.config.margin_m)

    def _obstacle_points(self, frame: np.ndarray) -> np.ndarray:
        """(N, 4) base-frame (x forward, y left, z up) points of the obstacles `frame` shows, and their level
        (0: an obstacle to the whole footprint; see by_part)."""
        cfg = self.config
        depth = frame[np.ix_(self._rows, self._cols)].reshape(-1)
        valid = depth > 0
        points = self._camera + self._rays[valid] * depth[valid, None]
        points = points[(points[:, 2] > cfg.min_height) & (points[:, 2] < cfg.max_height)]
        return np.concatenate([points, np.zeros((len(points), 1))], axis=1)

    def _thin(self, points: np.ndarray) -> np.ndarray:
        """One (x, y, z, level) point per occupied floor cell, at the cell's centre, with the height and level
        of the lowest-level one it holds (a level blocks all a higher one does)."""
        cell = self.config.cell_m
        points = points[np.argsort(points[:, 3], kind="stable")]
        cells, first = np.unique(self._cells(points), axis=0, return_index=True)
        return np.concatenate([(cells + 0.5) * cell, points[first, 2:]], axis=1)

    def _cells(self, points: np.ndarray) -> np.ndarray:
        """(n, 2) int64: the floor cell of each point."""
        return np.floor(points[:, :2] / self.config.cell_m).astype(np.int64)

    def _square_cells(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) int: each point's cell in the square around the robot (in it where 0 <= index < _size)."""
        return np.floor((xy + self._reach) / self.config.cell_m).astype(int)

    def _occupancy(self, points: np.ndarray) -> np.ndarray | None:
        """Distance (m) from each cell of the square around the robot to the nearest of `points`, true up to
        CLEARANCE_RANGE_M (a cell farther may read inf); None without points in the square."""
        cell = self.config.cell_m
        index = self._square_cells(points)
        index = index[((index >= 0) & (index < self._size)).all(axis=1)]
        if not len(index):
            return None
        # Only a crop around the points is transformed: every cell nearer than the range to a point is in it,
        # with the distance the whole square gives it (to float32 rounding): the chamfer path to its nearest
        # point stays in their bounding box.
        pad = int(np.ceil(CLEARANCE_RANGE_M / cell)) + 1
        low, high = np.maximum(index.min(axis=0) - pad, 0), np.minimum(index.max(axis=0) + pad + 1, self._size)
        free = np.ones(tuple(high - low), np.uint8)
        free[index[:, 0] - low[0], index[:, 1] - low[1]] = 0
        grid = np.full((self._size, self._size), np.inf, np.float32)
        grid[low[0]:high[0], low[1]:high[1]] = cv2.distanceTransform(free, cv2.DIST_L2, 5) * cell
        return grid

    def _nearest(self, poses: np.ndarray) -> np.ndarray:
        # each level's points against the outline of the parts they can hit, all outlines placed at once
        levels = [level for level, grid in enumerate(self._grids) if grid is not None]
        if not levels:
            return np.full(len(poses), np.inf)
        outlines = [self._part_outlines[level] if self._head_at_rest else self._body for level in levels]
        index = self._square_cells(_place(np.concatenate(outlines), poses))
        size = self._size
        # min / max first: nearly always all inside, and that costs a fortieth of the full mask
        inside = np.ones(index.shape[:-1], bool) if index.min() >= 0 and index.max() < size else (
            ((index >= 0) & (index < size)).all(axis=-1))
        index = np.clip(index, 0, size - 1)
        found = np.empty(index.shape[:-1])
        start = 0
        for level, outline in zip(levels, outlines, strict=True):
            cut = slice(start, start + len(outline))
            found[:, cut] = self._grids[level][index[:, cut, 0], index[:, cut, 1]]
            start += len(outline)
        # Cell centre to cell centre: up to a cell longer than the true distance.
        return np.where(inside, found - self.config.cell_m, np.inf).min(axis=1)


class MapPlanner(_RolloutPlanner):
    """The oracle: plans on the scene's true walls and obstacles from the robot's true pose (`info["pose"]`)."""

    def __init__(self, clearance: ClearanceMap, actions: ActionTable, footprint: tuple[float, float],
                 control_dt: float, config: PlannerConfig | None = None,
                 persons: Callable[[], list[tuple[float, float]]] = list):
        super().__init__(actions, footprint, control_dt, config)
        self._clearance, self._persons = clearance, persons
        self._pose, self._people = np.zeros(3), np.zeros((0, 2))

    @classmethod
    def for_env(cls, env: TrackedNavEnv, config: PlannerConfig | None = None) -> MapPlanner:
        """The oracle for the scene, persons and robot of `env`."""
        robot, sim = env.sim.robot, env.sim
        return cls(sim.clearance, env.config.actions, (robot.geometry.length, robot.geometry.width),
                   1.0 / env.config.sim.control_hz, config, lambda: [p.position for p in sim.persons])

    def _observe(self, observation: np.ndarray, info: dict) -> None:
        self._pose = np.asarray(info["pose"], float)
        self._people = np.array(self._persons(), float).reshape(-1, 2)

    def _distance(self, samples: np.ndarray) -> np.ndarray:
        world = _place(samples.reshape(-1, 2), self._pose[None]).reshape(samples.shape)
        distance = self._clearance.points_distance(world) - ClearanceMap.GRID_M  # the grid's error, to be safe
        for x, y in self._people:
            distance = np.minimum(distance, np.hypot(world[..., 0] - x, world[..., 1] - y) - BODY_RADIUS)
        return distance


def _outline(half: np.ndarray, spacing: float) -> np.ndarray:
    """(k, 2) points around a rectangle of half sizes `half` and along its long axis, at most `spacing`
    apart: an obstacle cannot come inside the rectangle between roll-out steps without nearing one."""
    xs = np.linspace(-half[0], half[0], int(np.ceil(2 * half[0] / spacing)) + 1)
    ys = np.linspace(-half[1], half[1], int(np.ceil(2 * half[1] / spacing)) + 1)[1:-1]
    return np.concatenate([np.stack([xs, np.full_like(xs, y)], 1) for y in (-half[1], 0.0, half[1])]
                          + [np.stack([np.full_like(ys, x), ys], 1) for x in (-half[0], half[0])])


def _parts_outline(boxes: np.ndarray) -> np.ndarray:
    """(k, 2) `_outline` points of the floor rectangles of (n, 6) boxes (x, y, z lowest, then highest), but
    those inside another's: nothing reaches an inner one without nearing the outer one's outline first."""
    low, high = boxes[:, :2], boxes[:, 3:5]
    within = (low[:, None] >= low[None]).all(-1) & (high[:, None] <= high[None]).all(-1)  # [i, j]: i in j
    np.fill_diagonal(within, False)
    # of two equal rectangles, the first is kept
    outer = [i for i in range(len(boxes)) if not any(within[i, j] and not (within[j, i] and j > i)
                                                     for j in range(len(boxes)))]
    return np.concatenate([_outline((high[i] - low[i]) / 2, spacing=0.1) + (high[i] + low[i]) / 2 for i in outer])


def _cell_keys(cells: np.ndarray) -> np.ndarray:
    """One int64 per (n, 2) integer cell, for set operations."""
    return cells[:, 0] * (1 << 32) + cells[:, 1]


def _place(points: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(poses, k, 2) the (k, 2) robot-frame `points` placed at each (x, y, yaw) of `poses`."""
    c, s = np.cos(poses[:, 2, None]), np.sin(poses[:, 2, None])
    return np.stack([poses[:, 0, None] + c * points[:, 0] - s * points[:, 1],
                     poses[:, 1, None] + s * points[:, 0] + c * points[:, 1]], axis=-1)


def _place_inverse(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """`points` expressed in the frame of `pose`."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    dx, dy = points[..., 0] - pose[0], points[..., 1] - pose[1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


PLANNERS = ("planner", "oracle")
"""The planners by name: `planner` is DepthPlanner, `oracle` is MapPlanner."""


def planner_for(name: str, env: TrackedNavEnv, config: PlannerConfig | None = None) -> _RolloutPlanner:
    """The PLANNERS planner `name` for one episode in `env`."""
    if name == "planner":
        return DepthPlanner.for_env(env, config)
    if name == "oracle":
        return MapPlanner.for_env(env, config)
    raise ValueError(f"unknown planner {name!r}; use one of {', '.join(PLANNERS)}")
