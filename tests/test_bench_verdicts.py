"""The verdicts bench/learning.py and bench/ablations.py print under their tables (the benchmarks themselves take
hours and are not tests)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "bench"))
from learning import paper_ordering


def test_the_papers_ordering_reproduces_only_when_each_algorithm_strictly_beats_the_next():
    assert paper_ordering({"dqn": 0.1, "ddqn": 0.3, "d3qn": 0.4, "lnd3qn": 0.5}) == (
        "Ordering by mean success: lnd3qn (50%) > d3qn (40%) > ddqn (30%) > dqn (10%); "
        "the paper's (LND3QN > D3QN > DDQN > DQN) reproduces here.")
    tie = paper_ordering({"lnd3qn": 0.5, "d3qn": 0.5, "dqn": 0.1})
    assert "lnd3qn (50%) = d3qn (50%) > dqn (10%)" in tie and tie.endswith("does not reproduce here.")
    assert paper_ordering({"lnd3qn": 0.2, "d3qn": 0.35}).startswith("Ordering by mean success: d3qn (35%) > lnd3qn")
    assert "does not reproduce" in paper_ordering({"lnd3qn": 0.9})  # one algorithm orders nothing
