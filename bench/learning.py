"""Proof of learning: train LND3QN and D3QN on a simple scene family, then evaluate both and a random
policy on 20 held-out scenes of that family. A benchmark (about 30 minutes on 2 cores), not a test.

Both use the paper's hyper-parameters except the soft target update: tau = 0.01 instead of 0.001.
With tau = 0.001 the target net trails the online net by about 1,000 updates, so in a 15,000-step run
the bootstrapped values see only a few steps ahead: the agent learnt to drive straight at full speed
and crash (success 0, 3.2 m per episode, no better than random). The paper's 1,500 episodes give it a
hundred times more updates; tau x updates is what matters, so a short run needs a larger tau.

Prints one JSON object (and writes it to OUT/learning.json) with each policy's success rate, mean
distance driven per episode, collisions per 100 m and mean reward; `twin report OUT/lnd3qn OUT/d3qn`
draws the curves. --ablate-aggregation adds LND3QN with the plain dueling aggregation (V + A - mean A,
no LeakyReLU). Usage: python bench/learning.py [--steps 15000] [--out out/bench_learning]
[--ablate-aggregation]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from policy.agent import aggregation_network
from policy.config import make_config
from policy.evaluate import EvalConfig, evaluate, headline, write_summary
from policy.report import report
from policy.run import train


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--family", default="open_few", help="scene family (default open_few)")
    p.add_argument("--steps", type=int, default=15000, help="env steps per algorithm (default 15000)")
    p.add_argument("--train-every", type=int, default=1, help="env steps per learning step (default 1)")
    p.add_argument("--tau", type=float, default=0.01, help="soft target update factor (default 0.01)")
    p.add_argument("--eval-episodes", type=int, default=20, help="held-out evaluation episodes (default 20)")
    p.add_argument("--out", type=Path, default=Path("out/bench_learning"), help="output folder")
    p.add_argument("--ablate-aggregation", action="store_true",
                   help="also train LND3QN with the plain dueling aggregation (run lnd3qn_plain)")
    a = p.parse_args()
    results: dict = {"bench": "learning", "family": a.family, "steps": a.steps, "train_every": a.train_every,
                     "tau": a.tau}
    evaluation = EvalConfig(scenes=a.family, scene_seed=1000, episodes=a.eval_episodes)
    runs = {"lnd3qn": ("lnd3qn", {}), "d3qn": ("d3qn", {})}
    if a.ablate_aggregation:
        runs["lnd3qn_plain"] = ("lnd3qn", {"network": aggregation_network("lnd3qn", "plain")})
    for name, (algo, overrides) in runs.items():
        t = time.perf_counter()
        config = make_config(algo=algo, scenes=a.family, steps=a.steps, seed=0, learning_starts=2000,
                             train_every=a.train_every, replay_capacity=30_000, checkpoint_every=50,
                             agent_overrides={"tau": a.tau, **overrides})
        ckpt = train(config, a.out / name)
        results[f"{name}_train_minutes"] = round((time.perf_counter() - t) / 60, 1)
        summary = evaluate(ckpt, evaluation)
        write_summary(summary, a.out / name / "eval.json")
        results[name] = headline(summary)
    results["random"] = headline(evaluate(None, evaluation))
    report([a.out / name for name in runs], a.out / "report")
    write_summary(results, a.out / "learning.json")
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
