"""`twin train --actors N`: Ape-X style experience collection on Ray.

Each Ray actor owns a twin (a MultiSceneEnv over its own subset of the scenes, its own seed stream) and an
acting copy of the agent, and returns chunks of experience as compact single frames (uint16 mm) with
their transitions. The learner stores each actor's frames in its own replay lane, learns one step per
`train_every` env steps as locally, and broadcasts its weights every `weights_every` updates. LND3QN
explores with its noisy layers; the epsilon-greedy baselines get per-actor epsilons from 0.1 down to
0.001 (Ape-X's spread). An actor that dies is restarted by Ray; the chunk it was collecting is lost,
counted and reported (`lost_transitions`, an upper bound), and the run goes on. Checkpoint and resume
work as for the local trainer (a resumed run's actors start again from their first seeds). actors.json in
the run folder holds the throughput figures.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from policy.agent import Agent
from policy.replay import FrameReplay
from policy.train import Trainer
from twin import interrupts


def actor_epsilon(index: int, actors: int, high: float = 0.1, low: float = 0.001) -> float:
    """Ape-X's per-actor exploration: epsilons spread geometrically from `high` to `low`."""
    if actors == 1:
        return high
    return float(high * (low / high) ** (index / (actors - 1)))


class Collector:
    """One Ray actor's twin and acting agent."""

    def __init__(self, index: int, scenes, env_config, agent_config, seed: int):
        import torch

        from twin.multi_scene import MultiSceneEnv

        torch.set_num_threads(1)  # one core per actor; the learner has its own
        self.index, self.seed = index, seed
        self.env = MultiSceneEnv(scenes, env_config)
        self.agent = Agent(agent_config, int(self.env.action_space.n), seed=seed, device=torch.device("cpu"),
                           frames=self.env.observation_space.shape[0],
                           image_hw=self.env.observation_space.shape[1:])
        self.obs = None
        self._episode: dict = {}

    def spaces(self) -> tuple[tuple[int, ...], int]:
        return self.env.observation_space.shape, int(self.env.action_space.n)

    def set_weights(self, online_state: dict) -> None:
        self.agent.online.load_state_dict(online_state)

    def _reset(self, seed: int | None) -> list:
        self.obs, info = self.env.reset(seed=seed)
        self._episode = {"scene": info["scene"], "reward": 0.0, "length": 0, "distance": 0.0,
                         "t0": time.perf_counter()}
        return ["first", FrameReplay.to_mm(self.obs[-1])]

    def collect(self, steps: int) -> dict:
        """`steps` env steps: events ('first', frame) and ('step', action, reward, terminated, frame), and
        the episodes that ended."""
        t0 = time.perf_counter()
        events, episodes = [], []
        if self.obs is None:
            events.append(self._reset(self.seed))
        for _ in range(steps):
            action = self.agent.act(self.obs)
            self.obs, reward, terminated, truncated, info = self.env.step(action)
            events.append(["step", action, float(reward), bool(terminated), FrameReplay.to_mm(self.obs[-1])])
            e = self._episode
            e["reward"] += float(reward)
            e["length"] += 1
            e["distance"] += float(info["distance"])
            if terminated or truncated:
                episodes.append({"scene": e["scene"], "reward": round(e["reward"], 4), "length": e["length"],
                                 "collision": int(terminated), "success": int(truncated and not terminated),
                                 "distance_m": round(e["distance"], 3),
                                 "seconds": round(time.perf_counter() - e["t0"], 3), "actor": self.index})
                events.append(self._reset(None))
        return {"events": events, "episodes": episodes, "steps": steps, "seconds": time.perf_counter() - t0}


class DistributedTrainer(Trainer):
    """The learner: Ray actors instead of local envs; everything else (logs, checkpoints) as Trainer."""

    def _open_envs(self) -> tuple[tuple[int, ...], int, int]:
        from scenes.ray_cluster import connect

        c = self.config
        self.ray = ray = connect(c.ray_address)
        remote = ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=0)(Collector)
        self.actors = []
        for i in range(c.actors):
            subset = self.scenes[i::c.actors] or self.scenes  # each actor its own share of the scenes
            agent_cfg = self.agent_config
            if agent_cfg.epsilon_greedy:
                eps = actor_epsilon(i, c.actors)
                agent_cfg = dataclasses.replace(agent_cfg, epsilon_start=eps, epsilon_end=eps)
            seed = int(np.random.default_rng([c.seed, 17, i]).integers(2**31))  # per actor, reproducible
            self.actors.append(remote.remote(i, subset, self.env_config, agent_cfg, seed))
        obs_shape, n_actions = ray.get(self.actors[0].spaces.remote())
        self.lost_transitions = 0
        self.restarts = 0
        self.actor_steps = [0] * c.actors  # after each actor's first chunk
        self.actor_seconds = [1e-9] * c.actors
        self.actor_chunks = [0] * c.actors
        self.ingest_marks: list[tuple[float, int]] = []  # (time, env steps) as chunks arrive
        self.updates_per_s = 0.0
        return obs_shape, n_actions, c.actors

    def _close_envs(self) -> None:
        for actor in self.actors:
            self.ray.kill(actor, no_restart=True)
        self.actors = []

    def progress_fields(self) -> dict:
        total = sum(self.actor_steps)
        ratio = len(self.losses) * self.config.agent.batch_size / max(total, 1)
        per_actor = "/".join(f"{s / t:.0f}" for s, t in zip(self.actor_steps, self.actor_seconds, strict=True))
        return {"actor_sps": per_actor, "upd_s": f"{self.updates_per_s:.1f}", "replay_ratio": f"{ratio:.1f}",
                "lost": self.lost_transitions}

    @property
    def _actor_lost(self) -> tuple[type, ...]:
        e = self.ray.exceptions
        return e.RayActorError, e.ActorDiedError, e.ActorUnavailableError

    def _rearm(self, i: int, timeout_s: float = 120.0) -> None:
        """Gives a restarted actor the current weights, waiting while Ray brings it back."""
        end = time.monotonic() + timeout_s
        while True:
            try:
                self.ray.get(self.actors[i].set_weights.remote(self._weights()))
                return
            except self._actor_lost:
                if time.monotonic() > end:
                    raise
                time.sleep(0.5)

    def _broadcast_every_k(self, updates_done: int) -> None:
        """After a learning step: every `weights_every` updates the actors get the new weights."""
        if updates_done % self.config.weights_every == 0:
            weights = self._weights()
            for a in self.actors:
                a.set_weights.remote(weights)

    def _weights(self):
        state = {k: v.detach().cpu() for k, v in self.agent.online.state_dict().items()}
        return self.ray.put(state)

    def episodes(self):
        c, ray = self.config, self.ray
        weights = self._weights()
        ray.get([a.set_weights.remote(weights) for a in self.actors])
        inflight = {a.collect.remote(c.collect_chunk): i for i, a in enumerate(self.actors)}
        updates_done = self.start_schedule()
        t_learn, n_learn = 0.0, 0
        try:
            while not self.done():
                interrupts.check()
                (ref,), _ = ray.wait(list(inflight), num_returns=1)
                i = inflight.pop(ref)
                try:
                    out = ray.get(ref)
                except self._actor_lost:
                    # Ray restarts the actor (a fresh twin, a new episode); its chunk is gone.
                    self.lost_transitions += c.collect_chunk
                    self.restarts += 1
                    self._rearm(i)
                    inflight[self.actors[i].collect.remote(c.collect_chunk)] = i
                    continue
                lane = self.replay.lanes[i]
                for ev in out["events"]:
                    if ev[0] == "first":
                        lane.add_first(ev[1])
                    else:
                        lane.add(ev[1], ev[2], ev[3], ev[4])
                        self.env_steps += 1
                if self.actor_chunks[i]:  # the first chunk includes the twin's first render: warm-up, not rate
                    self.actor_steps[i] += out["steps"]
                    self.actor_seconds[i] += out["seconds"]
                self.actor_chunks[i] += 1
                self.ingest_marks.append((time.perf_counter(), self.env_steps))
                inflight[self.actors[i].collect.remote(c.collect_chunk)] = i
                for row in out["episodes"]:
                    self.episode += 1
                    yield {"episode": self.episode, "env_steps": self.env_steps, **{k: v for k, v in row.items()
                                                                                     if k != "actor"}}
                    if self.done():
                        return
                t, before = time.perf_counter(), updates_done
                updates_done = self.learn(updates_done, self._broadcast_every_k)
                n_learn += updates_done - before
                t_learn += time.perf_counter() - t
                self.updates_per_s = n_learn / max(t_learn, 1e-9)
        finally:
            for ref in inflight:
                ray.cancel(ref, force=False)
            self.write_distributed_stats()

    def write_distributed_stats(self) -> None:
        from scenes.atomic import write_json_atomic

        marks = self.ingest_marks[len(self.actors):]  # past every actor's warm-up chunk
        total = (marks[-1][1] - marks[0][1]) / max(marks[-1][0] - marks[0][0], 1e-9) if len(marks) > 1 else 0.0
        write_json_atomic(self.run_dir / "actors.json", {
            "actors": self.config.actors, "env_steps_per_actor": self.actor_steps,
            "env_steps_per_s_total": total, "chunks_per_actor": self.actor_chunks,
            "env_steps_per_s_per_actor": [s / t for s, t in zip(self.actor_steps, self.actor_seconds, strict=True)],
            "learner_updates": len(self.losses), "learner_updates_per_s": self.updates_per_s,
            "actor_restarts": self.restarts, "lost_transitions": self.lost_transitions,
            "lost_transitions_note": "an upper bound: the chunk a dead actor was collecting"})
