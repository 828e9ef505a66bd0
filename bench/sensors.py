"""Benchmark: depth sensor models and scene generation, against the render time measured in the same run.

Prints one JSON object: parametric (RealSense) noise per 128x160 and 848x480 frame as a ratio to the
raw render at that size; the env step with and without it at 128x160 (the target: noise adds at most
50%); active-stereo frames per second at 424x240 and 848x480; scenes generated per second.
Usage: python bench/sensors.py [--frames 200]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np
from timing import per_call

from randomization.depth_models import DepthFrame, make_model
from scenes.catalog import resolve_scene
from scenes.generate import FAMILIES, generate_one
from twin.env import EnvConfig, TrackedNavEnv
from twin.sim import SimConfig, TwinSim
from twin.stereo import StereoSensor


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=200, help="timed iterations per measurement (default 200)")
    p.add_argument("--scene", default="env1_open", help="scene for render and env timings (default env1_open)")
    a = p.parse_args()
    n = a.frames
    out: dict = {"bench": "sensors", "cpus": os.cpu_count(), "scene": a.scene}

    sim = TwinSim(resolve_scene(a.scene), SimConfig(native_view=True))
    model, rng = make_model("realsense"), np.random.default_rng(0)
    for view in ("policy", "native"):
        cam = sim.cameras[view]
        k = cam.intrinsics

        def render(cam=cam):
            sim.world.scene.update_render()
            cam.render()
            return cam.depth()

        depth = render()
        frame = DepthFrame(depth, k)
        t_render = per_call(render, n if view == "policy" else n // 4)
        t_noise = per_call(lambda frame=frame: model.apply(frame, rng), n if view == "policy" else n // 4)
        size = f"{k.height}x{k.width}"
        out[f"render_ms_{size}"] = round(t_render * 1e3, 3)
        out[f"realsense_noise_ms_{size}"] = round(t_noise * 1e3, 3)
        out[f"noise_over_render_{size}"] = round(t_noise / t_render, 2)

    for sensor in ("clean", "realsense"):
        env = TrackedNavEnv(a.scene, EnvConfig(sensor=sensor))
        env.reset(seed=0)
        actions = iter(np.random.default_rng(0).integers(0, 7, 100000))

        def step(env=env, actions=actions):
            *_, terminated, truncated, _ = env.step(int(next(actions)))
            if terminated or truncated:
                env.reset()

        out[f"env_step_ms_{sensor}"] = round(per_call(step, n) * 1e3, 3)
        env.close()
    out["realsense_adds_to_env_step"] = round(out["env_step_ms_realsense"] / out["env_step_ms_clean"] - 1, 3)

    sim.close()
    for w, h in ((424, 240), (848, 480)):
        sim = TwinSim(resolve_scene(a.scene))  # one projector (textured light) per scene
        stereo = StereoSensor({"width": w, "height": h}, sim)
        sim.render()
        fps = 1.0 / per_call(lambda stereo=stereo: stereo.measure({}, rng), max(5, n // 20))
        out[f"stereo_fps_{h}x{w}"] = round(fps, 2)
        sim.close()

    t = time.perf_counter()
    count = 0
    for family in sorted(FAMILIES):
        for i in range(10):
            generate_one(family, 0, i)
            count += 1
    out["scenes_per_s_all_families"] = round(count / (time.perf_counter() - t), 1)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
