"""Benchmark: training throughput, env steps per second with learning on at one update per env step, for
today's loop (the twin and the learner take turns in one process) against the overlapped loop (the twin
steps in a worker process while the learner updates) and thread settings, all measured in this run.

Each variant trains LND3QN on open_few for --warmup steps without learning, then --steps more with one
update per step; the rate is taken over the learning part only. Prints one JSON object with each variant's
env steps/s, updates/s and its ratio to today's loop.

Usage: python bench/throughput.py [--steps 300] [--warmup 100]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

VARIANTS = {
    "today": {},
    "today_learner_1_thread": {"learner_threads": 1},
    "overlap": {"overlap": True},
    "overlap_learner_1_thread": {"overlap": True, "learner_threads": 1},
}
"""name -> TrainConfig overrides."""


def measure(name: str, overrides: dict, a: argparse.Namespace, out: Path) -> dict:
    from policy.config import make_config
    from policy.train import Trainer

    class Timed(Trainer):
        started: float | None = None
        start_steps = 0

        def learn(self, updates_done: int, after_update=None) -> int:
            if self.started is None and self.updates_due() > updates_done:
                self.started, self.start_steps = time.perf_counter(), self.env_steps
            return super().learn(updates_done, after_update)

    config = make_config(algo="lnd3qn", scenes="open_few", family_count=4, steps=a.warmup + a.steps,
                         learning_starts=a.warmup, replay_capacity=5000, max_steps=200, checkpoint_every=10**6,
                         seed=0, **overrides)
    trainer = Timed(config, out / name, progress=False)
    trainer.train()
    seconds = time.perf_counter() - trainer.started
    steps = trainer.env_steps - trainer.start_steps
    return {"env_steps_per_s": round(steps / seconds, 2), "updates_per_s": round(len(trainer.losses) / seconds, 2),
            "updates_per_step": round(len(trainer.losses) / max(trainer.env_steps - a.warmup, 1), 3)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=300, help="env steps with learning on, per variant (default 300)")
    p.add_argument("--warmup", type=int, default=100, help="env steps before learning starts (default 100)")
    p.add_argument("--variants", default=",".join(VARIANTS), help="which (default all)")
    a = p.parse_args()
    out = Path(tempfile.mkdtemp(prefix="bench_throughput_"))
    results = {"bench": "throughput", "cpus": os.cpu_count(), "updates_per_env_step": 1}
    for name in a.variants.split(","):
        results[name] = measure(name, VARIANTS[name], a, out)
    base = results["today"]["env_steps_per_s"] if "today" in results else None
    for name in VARIANTS:
        if name in results and base:
            results[name]["vs_today"] = round(results[name]["env_steps_per_s"] / base, 2)
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
