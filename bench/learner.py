"""Benchmark: LND3QN learner speed on this machine, against a naive baseline measured in the same run.

- update: one learning step at batch 32 (factorised noisy layers, fused Adam, bfloat16 mixed precision);
- naive update: the same step with the noisy weight matrices built explicitly, plain (for-loop) Adam and
  float32 throughout (no bfloat16);
  the two take turns over several rounds and each reports its median (the machine is noisy);
- replay sampling of a batch of 32 stacks from a 5,000-frame buffer;
- act: one forward pass at batch 1.
Prints one JSON object. Usage: python bench/learner.py [--iters 10] [--rounds 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

import numpy as np
import torch
from timing import interleaved, per_call
from torch.nn import functional as F

from policy.agent import Agent, preset
from policy.networks import NoisyLinear
from policy.replay import FrameReplay

N_ACTIONS = 7


class NaiveNoisyLinear(NoisyLinear):
    """The textbook formulation at every batch size: the noise matrix eps_out eps_in^T is built
    explicitly (as its own tensor), then W, then one product."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training:
            return F.linear(x, self.weight_mu, self.bias_mu)
        noise = self.eps_out[:, None] * self.eps_in[None, :]
        w = self.weight_mu + self.weight_sigma * noise
        return F.linear(x, w, self.bias_mu + self.bias_sigma * self.eps_out)


def naive_agent(seed: int) -> Agent:
    """Naive noisy layers, plain (for-loop) Adam, float32 throughout; otherwise the real agent."""
    config = preset("lnd3qn")
    config = dataclasses.replace(config, network=dataclasses.replace(config.network, bfloat16=False))
    agent = Agent(config, N_ACTIONS, seed=seed, device=torch.device("cpu"))
    for net in (agent.online, agent.target):
        for layer in net.noisy_layers():
            layer.__class__ = NaiveNoisyLinear
    agent.optimizer = torch.optim.Adam(agent.online.parameters(), lr=1e-4, foreach=False, fused=False)
    return agent


def filled_replay(frames: int = 5000) -> FrameReplay:
    rng = np.random.default_rng(0)
    replay = FrameReplay(capacity=frames)
    replay.add_first(rng.uniform(0, 10, (128, 160)).astype(np.float32))
    for i in range(frames - 1):
        replay.add(int(rng.integers(N_ACTIONS)), 0.1, i % 300 == 299, rng.uniform(0, 10, (128, 160)))
    return replay


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iters", type=int, default=10, help="timed updates per variant and round (default 10)")
    p.add_argument("--rounds", type=int, default=5, help="rounds, the variants taking turns (default 5)")
    a = p.parse_args()
    replay = filled_replay()
    rng = np.random.default_rng(1)
    t_sample = per_call(lambda: replay.sample(32, rng), 200)
    batch = replay.sample(32, rng)
    fast = Agent(preset("lnd3qn"), N_ACTIONS, seed=0, device=torch.device("cpu"))
    naive = naive_agent(0)
    t = interleaved({"fast": lambda: fast.update(batch), "naive": lambda: naive.update(batch)}, a.rounds, a.iters)
    t_fast, t_naive = t["fast"], t["naive"]
    obs = batch.states[0].astype(np.float32) / 1000.0
    t_act = per_call(lambda: fast.act(obs), 200)
    print(json.dumps({
        "bench": "learner",
        "cpus": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "update_ms_batch32": round(t_fast * 1e3, 2),
        "naive_update_ms_batch32": round(t_naive * 1e3, 2),
        "speedup_over_naive": round(t_naive / t_fast, 2),
        "replay_sample_ms_batch32": round(t_sample * 1e3, 3),
        "act_ms_batch1": round(t_act * 1e3, 3),
    }, indent=2))


if __name__ == "__main__":
    main()
