"""Benchmark: depth-gap metrics on this machine, beside a baseline measured in the same run.

- paired metrics (every PairMetrics field) per pair at 128x160 and 848x480, against the baseline of one
  plain mean absolute error over the same pair;
- the whole `twin gap` report (paired, unpaired and person logic, figures, HTML, JSON) for 1,000 pairs
  at 128x160.
Prints one JSON object. Usage: python bench/gap.py [--report-frames 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from timing import interleaved

from randomization.depth_models import DepthFrame, RealSenseModel
from real.follow import Pair
from real.gap_html import write_report
from real.gap_metrics import GapAccumulator
from real.gap_report import DEFAULT_THRESHOLDS, assess_pairs
from scenes.contract import D435_DEPTH


def room(h: int, w: int, seed: int) -> np.ndarray:
    v, u = np.mgrid[0:h, 0:w]
    d = (2.0 + 4.0 * (1 - v / h) + 0.5 * np.sin(u / (w / 8) + seed)).astype(np.float32)
    d[h // 3: 2 * h // 3, w // 3 + seed % 7: w // 2 + seed % 7] = 1.5
    return d


def pairs(h: int, w: int, n: int) -> list[Pair]:
    k = D435_DEPTH.scaled(w, h)
    model, rng = RealSenseModel(), np.random.default_rng(0)
    out = []
    for i in range(n):
        twin = room(h, w, i)
        real = model.apply(DepthFrame(twin, k), rng)
        out.append(Pair(i, real, twin, np.eye(4), k))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--report-frames", type=int, default=1000, help="pairs in the report run (default 1000)")
    a = p.parse_args()
    result: dict = {"bench": "gap", "cpus": os.cpu_count()}
    for h, w in ((128, 160), (480, 848)):
        sample = pairs(h, w, 20)
        acc = GapAccumulator()
        it = iter(range(10**9))

        def metrics(acc=acc, sample=sample, it=it):
            q = sample[next(it) % len(sample)]
            acc.add(q.real, q.twin)

        def baseline(sample=sample, it=it):
            q = sample[next(it) % len(sample)]
            float(np.abs(q.real - q.twin).mean())

        t = interleaved({"metrics": metrics, "mae_only": baseline}, rounds=5, n=40 if h == 128 else 10)
        result[f"{w}x{h}"] = {"pairs_per_s": round(1 / t["metrics"], 1), "metrics_ms": round(t["metrics"] * 1e3, 3),
                              "baseline_mae_ms": round(t["mae_only"] * 1e3, 3),
                              "ratio_to_baseline": round(t["metrics"] / t["mae_only"], 1)}
    many = pairs(128, 160, a.report_frames)
    t0 = time.perf_counter()
    res = assess_pairs("bench", many, "dynamic", "synthetic", progress=False)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        write_report([res], DEFAULT_THRESHOLDS, Path(tmp))
    t2 = time.perf_counter()
    result[f"report_{a.report_frames}_frames_128x160"] = {
        "assess_s": round(t1 - t0, 2), "html_json_s": round(t2 - t1, 2), "total_s": round(t2 - t0, 2)}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
