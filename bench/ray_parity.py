"""Benchmark: does training with Ray actors match single-process training in distribution?

The same algorithm and config (bench/learning.py's: open_few, tau 0.01, one update per env step) trained
for the same env steps locally and with 2 Ray actors; both evaluated on 20 held-out scenes; the report
(OUT/report) draws both curves. One seed each, so read the numbers as a sanity check, not a test.
Prints one JSON object. Usage: python bench/ray_parity.py [--steps 8000] [--out out/bench_parity]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from policy.config import make_config
from policy.evaluate import EvalConfig, evaluate, headline, write_summary
from policy.report import report
from policy.run import train


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=8000, help="env steps per run (default 8000)")
    p.add_argument("--out", type=Path, default=Path("out/bench_parity"), help="output folder")
    a = p.parse_args()
    results: dict = {"bench": "ray_parity", "steps": a.steps}
    evaluation = EvalConfig(scenes="open_few", scene_seed=1000, episodes=20)
    for name, actors in (("local", 0), ("ray_2_actors", 2)):
        t = time.perf_counter()
        config = make_config(algo="lnd3qn", scenes="open_few", steps=a.steps, seed=0, learning_starts=2000,
                             train_every=1, replay_capacity=30_000, checkpoint_every=50, actors=actors,
                             agent_overrides={"tau": 0.01})
        ckpt = train(config, a.out / name)
        summary = evaluate(ckpt, evaluation)
        write_summary(summary, a.out / name / "eval.json")
        results[name] = {"train_minutes": round((time.perf_counter() - t) / 60, 1), **headline(summary)}
    report([a.out / "local", a.out / "ray_2_actors"], a.out / "report")
    write_summary(results, a.out / "parity.json")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
