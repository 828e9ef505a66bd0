"""Driving the robot through a scene with a simple policy, recording what its depth camera sees."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from scenes.contract import ActionTable, depth_to_mm
from scenes.spec import SceneSpec
from twin.env import EnvConfig, TrackedNavEnv
from twin.recording import VideoWriter, write_png
from twin.snapshot import robot_portrait

Policy = Callable[[np.ndarray, dict], int]


def random_policy(actions: ActionTable, seed: int) -> Policy:
    """Uniformly random actions from a seeded generator."""
    rng = np.random.default_rng(seed)
    return lambda obs, info: int(rng.integers(len(actions)))


def _index_of(actions: ActionTable, component: str, pick: Callable[[list[float]], float]) -> int:
    """The index of the action that sets `component` to the value `pick` chooses among those the table sets."""
    values = [a.value for a in actions.actions if a.component == component]
    if not values:
        raise ValueError(f"the action table sets no {component}; this policy needs one that does")
    target = pick(values)
    return next(i for i, a in enumerate(actions.actions) if a.component == component and a.value == target)


def circle_policy(actions: ActionTable) -> Policy:
    """A blind policy: the slowest speed and the tightest left turn, held, so the robot drives its smallest
    circle. It reads no depth: what it scores is what survival needs no sight for, and a learned policy that
    only matches it has learnt to circle."""
    slow, left = _index_of(actions, "v", min), _index_of(actions, "w", max)
    slowest = actions.actions[slow].value

    def policy(obs: np.ndarray, info: dict) -> int:
        return slow if info["command"][0] > slowest + 1e-6 else left

    return policy


def wander_policy(actions: ActionTable, safe_distance: float = 1.2) -> Policy:
    """A reactive scripted policy: full speed while the way ahead is clear, else turn to the freer side.

    It reads only the newest depth frame, like the learned policy does, and picks from the same table.
    """
    fast, slow = _index_of(actions, "v", max), _index_of(actions, "v", min)
    left, right = _index_of(actions, "w", max), _index_of(actions, "w", min)
    straight = _index_of(actions, "w", lambda vs: min(vs, key=abs))

    def clearance(band: np.ndarray) -> float:
        valid = band[band > 0]
        return float(np.percentile(valid, 5)) if valid.size else 0.0

    def policy(obs: np.ndarray, info: dict) -> int:
        frame = obs[-1]
        h, w = frame.shape
        rows = frame[h // 3: 2 * h // 3]
        ahead = clearance(rows[:, w // 3: 2 * w // 3])
        v, turn = info["command"]
        if ahead < safe_distance:
            if v > actions.initial_v + 1e-6:
                return slow
            free_left, free_right = clearance(rows[:, : w // 3]), clearance(rows[:, 2 * w // 3:])
            return left if free_left >= free_right else right
        if abs(turn) > 1e-6:
            return straight
        return fast

    return policy


POLICIES = ("wander", "random")


@dataclass(frozen=True)
class DriveResult:
    """Summary of one drive."""

    steps: int
    collisions: int
    distance_m: float
    video: str
    frames_dir: str
    sensor: str = "clean"
    """The depth sensor model rendered."""
    sensor_params: dict = field(default_factory=dict)
    """Its parameters that differ from the model's defaults (a calibrated profile's)."""

    def as_dict(self) -> dict:
        return self.__dict__.copy()


def drive(scene: SceneSpec | str, out_dir: Path, steps: int = 100, policy: str = "wander", seed: int = 0,
          video_format: str = "webm", png_every: int = 1, config: EnvConfig | None = None,
          native: bool = False, progress: bool = True) -> DriveResult:
    """Drives for `steps` control steps (resetting after a collision), writes a video and PNG frames.

    out_dir/drive.{webm,mp4,gif}: depth beside the top-down view; out_dir/frames/depth_NNNN.png: uint16 mm
    depth at 128x160; out_dir/frames/view_NNNN.png: the combined picture; out_dir/robot.png: a colour
    picture of the robot at its start; out_dir/summary.json. With `native`, also
    out_dir/frames/depth_native_NNNN.png at the camera's native 848x480.
    """
    if steps < 1:
        raise ValueError("steps must be >= 1")
    if png_every < 0:
        raise ValueError("png_every must be >= 0 (0 = no PNG frames)")
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; use one of {sorted(POLICIES)}")
    config = config or EnvConfig()
    if native:
        config = replace(config, sim=replace(config.sim, native_view=True))
    env = TrackedNavEnv(scene, config, render_mode="rgb_array")
    try:
        table = env.config.actions
        act = random_policy(table, seed) if policy == "random" else wander_policy(table)
        out_dir = Path(out_dir)
        frames = out_dir / "frames"
        frames.mkdir(parents=True, exist_ok=True)
        video = VideoWriter(out_dir / f"drive.{video_format}", fps=env.metadata["render_fps"])
        obs, info = env.reset(seed=seed)
        write_png(out_dir / "robot.png", robot_portrait(env.sim))
        collisions, distance = 0, 0.0
        bar = tqdm(range(steps), desc=f"drive {env.scene_spec.name}", unit="step", disable=not progress)
        try:
            for i in bar:
                obs, _reward, terminated, truncated, info = env.step(act(obs, info))
                distance += info["distance"]
                picture = env.render()
                video.add(picture)
                if png_every and i % png_every == 0:
                    write_png(frames / f"depth_{i:04d}.png", depth_to_mm(obs[-1]))
                    write_png(frames / f"view_{i:04d}.png", picture)
                    if native:
                        write_png(frames / f"depth_native_{i:04d}.png", depth_to_mm(env.sim.depth("native")))
                if terminated:
                    collisions += 1
                bar.set_postfix(collisions=collisions, dist=f"{distance:.1f}m")
                if terminated or truncated:
                    obs, info = env.reset()
        finally:
            path = video.close()  # an interrupted drive still leaves a playable video of what it did
        result = DriveResult(steps=steps, collisions=collisions, distance_m=round(distance, 3), video=str(path),
                             frames_dir=str(frames), sensor=env.config.sensor,
                             sensor_params=dict(env.config.sensor_params))
        (out_dir / "summary.json").write_text(json.dumps(result.as_dict(), indent=2) + "\n")
        return result
    finally:
        env.close()
