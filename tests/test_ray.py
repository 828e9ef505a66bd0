"""Ray (marked `ray`; select with -m ray): a local cluster shards scene generation byte-identically, and a
2x2 sweep completes, resumes without redoing trials, and produces its report."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

pytestmark = pytest.mark.ray
ray = pytest.importorskip("ray")  # the README's set-up installs it; without it these are skipped, said so


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    from scenes.ray_cluster import connect

    connect("local", num_cpus=2)
    yield
    ray.shutdown()


def test_sharded_scene_generation_equals_single_process_generation(tmp_path):
    single = subprocess.run([sys.executable, "-m", "twin.cli", "scenes", "generate", "--family", "cafe", "--count",
                             "7", "--seed", "4", "--out", str(tmp_path / "one")], capture_output=True, timeout=300)
    assert single.returncode == 0
    from scenes.generate import GeneratorConfig
    from scenes.ray_generate import generate_sharded
    from scenes.spec import dump_spec

    specs = generate_sharded("cafe", 4, 7, GeneratorConfig(), "local", shards=3)
    for spec in specs:
        assert dump_spec(spec) == (tmp_path / "one" / f"{spec.name}.yaml").read_text()


def test_a_2x2_sweep_completes_resumes_and_reports(tmp_path):
    from policy.sweep import load_sweep, run_sweep

    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(f"""
algos: [dqn, d3qn]
scenes: [real_a_two_boxes_wall]
seeds: [0, 1]
steps: 60
out: {tmp_path / 'runs'}
train: {{learning_starts: 30, replay_capacity: 500, max_steps: 30, checkpoint_every: 1}}
""")
    page = run_sweep(load_sweep(cfg), "local", progress=False)
    runs = sorted(p.name for p in (tmp_path / "runs").iterdir() if (p / "done.json").exists())
    assert runs == ["d3qn_real_a_two_boxes_wall_s0", "d3qn_real_a_two_boxes_wall_s1",
                    "dqn_real_a_two_boxes_wall_s0", "dqn_real_a_two_boxes_wall_s1"]
    assert page.exists() and (tmp_path / "runs" / "report" / "summary.csv").read_text().count("\n") == 5
    stamps = {r: (tmp_path / "runs" / r / "done.json").stat().st_mtime_ns for r in runs}
    run_sweep(load_sweep(cfg), "local", progress=False)  # everything finished: nothing reruns
    assert stamps == {r: (tmp_path / "runs" / r / "done.json").stat().st_mtime_ns for r in runs}


def test_a_bad_sweep_file_names_the_field(tmp_path):
    from policy.sweep import SweepConfigError, load_sweep

    cfg = tmp_path / "s.yaml"
    cfg.write_text("algos: [dqn]\ntrain: {no_such: 1}\n")
    with pytest.raises(SweepConfigError, match=r"s\.yaml: train\.no_such: not a TrainConfig field"):
        load_sweep(cfg)


SMALL = dict(scenes="arena", family_count=4, learning_starts=40, replay_capacity=1000, checkpoint_every=2,
             max_steps=30, collect_chunk=20, weights_every=10)


def test_two_actors_and_a_learner_train_a_few_hundred_steps(tmp_path):
    import json

    import torch

    from policy.config import make_config
    from policy.run import train

    ckpt = train(make_config(algo="d3qn", steps=240, actors=2, **SMALL), tmp_path, progress=False)
    stats = json.loads((tmp_path / "actors.json").read_text())
    assert torch.load(ckpt, weights_only=False)["env_steps"] >= 240
    assert all(s > 0 for s in stats["env_steps_per_actor"]) and stats["learner_updates"] >= 150
    assert stats["lost_transitions"] == 0 and (tmp_path / "episodes.csv").read_text().count("\n") > 5


def test_a_killed_actor_is_restarted_and_its_lost_transitions_reported(tmp_path):
    import json

    from policy.config import make_config
    from policy.distributed import DistributedTrainer

    class KillOnce(DistributedTrainer):
        # The step budget alone can end before a slow restart (a fresh twin on a loaded 2-core machine) has
        # delivered, while the other actor races on; so the run also waits, at most 240 s, for its next chunk.
        deadline = time.monotonic() + 240.0
        chunks_at_restart: int | None = None

        def _rearm(self, i, timeout_s=120.0):
            super()._rearm(i, timeout_s)
            self.chunks_at_restart = self.actor_chunks[i]

        def done(self):
            waiting = self.chunks_at_restart is not None and self.actor_chunks[0] <= self.chunks_at_restart
            return super().done() and (not waiting or time.monotonic() > self.deadline)

        def episodes(self):
            killed = False
            for row in super().episodes():
                if not killed:
                    ray.kill(self.actors[0], no_restart=False)  # as if its node went down
                    killed = True
                yield row

    trainer = KillOnce(make_config(algo="lnd3qn", steps=600, actors=2, **SMALL), tmp_path, progress=False)
    trainer.train()
    stats = json.loads((tmp_path / "actors.json").read_text())
    assert stats["actor_restarts"] >= 1 and stats["lost_transitions"] >= 20
    assert trainer.env_steps >= 600
    assert trainer.chunks_at_restart is not None
    assert stats["chunks_per_actor"][0] > trainer.chunks_at_restart  # the restarted actor delivered again
