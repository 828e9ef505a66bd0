"""Benchmark: experience collection on Ray against the single-process trainer, in one run.

Total env steps/s (between the first and the last finished episode, so start-up is left out) with
learning off (so collection alone is timed) for: the local trainer with one env,
1 Ray actor, and 2 Ray actors; and the Ray path's overhead per transition (a chunk's time in the learner
beyond the actor's own stepping: transfer, deserialisation, replay ingest). On 2 cores the 2-actor run
shares the cores with the learner process, so it shows the ceiling of this machine, not of the method.
Prints one JSON object. Usage: python bench/scale.py [--steps 1500]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from policy.config import make_config
from policy.run import trainer_for


def run(steps: int, actors: int, tmp: Path) -> dict:
    config = make_config(algo="d3qn", scenes="arena", family_count=4, steps=steps, learning_starts=10**9,
                         replay_capacity=4000, max_steps=100, checkpoint_every=10**6, actors=actors, collect_chunk=50)
    trainer = trainer_for(config, tmp / f"a{actors}", progress=False)
    marks: list[tuple[float, int]] = []  # (time, env steps) at each finished episode: start-up excluded
    episodes = trainer.episodes

    def timed():
        for row in episodes():
            marks.append((time.perf_counter(), trainer.env_steps))
            yield row

    trainer.episodes = timed
    t = time.perf_counter()
    trainer.train()
    wall = time.perf_counter() - t
    (t0, s0), (t1, s1) = marks[0], marks[-1]
    out = {"env_steps": trainer.env_steps, "wall_s_with_start_up": round(wall, 2),
           "env_steps_per_s": round((s1 - s0) / max(t1 - t0, 1e-9), 1)}
    if actors:  # the learner's view: chunks as they arrive, past each actor's warm-up
        stats = json.loads((tmp / f"a{actors}" / "actors.json").read_text())
        out["env_steps_per_s"] = round(stats["env_steps_per_s_total"], 1)
        out["per_actor_env_steps_per_s"] = [round(x, 1) for x in stats["env_steps_per_s_per_actor"]]
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=1500, help="env steps per configuration (default 1500)")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        local = run(a.steps, 0, tmp)
        one = run(a.steps, 1, tmp)
        two = run(a.steps, 2, tmp)
    actor_rate = one["per_actor_env_steps_per_s"][0]
    overhead_ms = max(0.0, 1e3 / one["env_steps_per_s"] - 1e3 / actor_rate)
    base = local["env_steps_per_s"]
    print(json.dumps({"bench": "scale", "cpus": os.cpu_count(), "local_1_env": local, "ray_1_actor": one,
                      "ray_2_actors": two, "ray_1_actor_vs_local": round(one["env_steps_per_s"] / base, 2),
                      "ray_2_actors_vs_local": round(two["env_steps_per_s"] / base, 2),
                      "ray_overhead_ms_per_transition": round(overhead_ms, 3)}, indent=2))


if __name__ == "__main__":
    main()
