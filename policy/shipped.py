"""Shipped policies: evaluation-only weights in assets/policies/, named, each with its model card.

`export_policy` turns a training checkpoint into what a deployment needs and nothing else: the weights its
greedy policy acts with (checkpoint.acting_weights), their means in bfloat16 (no NoisyNet sigmas, target
network or optimiser), its agent config, the ObservationContract (depth range, size, stack, rate, action
table) and where it came from. Such a file is a tenth of the checkpoint's size and loads wherever a
checkpoint does (`load_policy`). Every command that takes a checkpoint also takes a shipped policy's name
(policy.checkpoint.resolve_policy).
"""

from __future__ import annotations

import itertools
import json
import logging
import os
from collections.abc import Sequence
from pathlib import Path

import torch

from policy.checkpoint import EVAL_ONLY_DROPPED, acting_weights, contract_of, read_checkpoint, save_checkpoint
from policy.evaluate import REFERENCE_POLICIES, SENSOR_SHIFT, evaluate_grid
from scenes.atomic import write_text_atomic

log = logging.getLogger(__name__)

EVAL_ONLY_FORMAT = "tracktwin-eval-policy/1"
"""The `format` an evaluation-only policy file carries."""


def lineage(checkpoint: str | Path, state: dict | None = None) -> list[dict]:
    """The trainings that made a checkpoint, oldest first: this one, then what its `init_from` started from,
    and so on while those files exist (a curriculum's stages, or a fine-tune). Each names its scenes, sensor,
    randomisation, episodes and env steps."""
    chain, seen, path = [], set(), Path(checkpoint)
    while path not in seen:
        seen.add(path)
        state = state if state is not None else read_checkpoint(path)
        config = state.get("config") or {}
        env = config.get("env", {})
        chain.append({"checkpoint": str(path), "scenes": config.get("scenes"), "sensor": env.get("sensor"),
                      "randomize": bool(env.get("randomize")), "episodes": state.get("episode"),
                      "env_steps": state.get("env_steps")})
        init_from = config.get("init_from")
        if not init_from or not Path(init_from).is_file():
            break
        path, state = Path(init_from), None
    return chain[::-1]


def export_policy(checkpoint: str | Path, out: Path, provenance: dict | None = None,
                  state: dict | None = None) -> Path:
    """Writes the evaluation-only form of a training checkpoint to `out` (atomically); returns `out`. `state` is
    the checkpoint already read, where the caller has it."""
    state = state if state is not None else read_checkpoint(checkpoint)
    contract = contract_of(state, checkpoint)
    weights = {k: (v.to(torch.bfloat16) if v.is_floating_point() else v).clone()
               for k, v in acting_weights(state["agent"]).items() if k.rsplit(".", 1)[-1] not in EVAL_ONLY_DROPPED}
    save_checkpoint(out, {
        "format": EVAL_ONLY_FORMAT,
        "agent": {"online": weights, "config": state["agent"]["config"]},
        "contract": contract.to_dict(),
        "config": state.get("config"),
        "trained": {"episodes": state.get("episode"), "env_steps": state.get("env_steps"),
                    "source": str(checkpoint), "lineage": lineage(checkpoint, state), **(provenance or {})},
    })
    return out


def _figures(row: dict) -> str:
    return (f"{row['episodes']} | {row['success_rate']:.0%} | {row['collisions_per_100m']:.1f} | "
            f"{row['mean_distance_before_end_m']:.1f} |")


def _episodes(row: dict) -> tuple:
    """What makes two evaluation rows drive the same episodes (the sensor aside)."""
    return row["scenes"], row["scene_seed"], row["episodes"]


def _circles(references: Sequence[dict]) -> dict[tuple, dict]:
    """The blind circle's reference rows, by the episodes they drove."""
    return {_episodes(r): r for r in references if r["policy"] == "circle"}


def circle_verdict(evaluation: Sequence[dict], references: Sequence[dict]) -> str:
    """A line naming every evaluation row whose success does not beat the blind circle's on the same episodes
    (there, success is no sign the policy uses its depth), or '' where every row beats it."""
    circles = _circles(references)
    below = [(row, circles[_episodes(row)]) for row in evaluation
             if _episodes(row) in circles and row["success_rate"] <= circles[_episodes(row)]["success_rate"]]
    if not below:
        return ""
    listed = "; ".join(f"{row['scenes']} under {row['sensor']} ({row['success_rate']:.0%} against "
                       f"{ref['success_rate']:.0%})" for row, ref in below)
    return (f"**Not above the blind circle:** {listed}. The circle reads no depth and holds its tightest turn: "
            f"where the policy does not beat it, its success is no sign that it uses its depth.")


def model_card(name: str, policy_file: Path, evaluation: list[dict], notes: str = "",
               references: Sequence[dict] = ()) -> str:
    """Markdown: what the policy is, how it was trained, what it expects, and how it did on held-out scenes,
    beside the untrained `references` (evaluate_grid rows with a 'policy' key) on the same episodes."""
    state = read_checkpoint(policy_file)
    trained, config, contract = state["trained"], state.get("config") or {}, state["contract"]
    env = config.get("env", {})
    agent = state["agent"]["config"]
    circle = _circles(references)
    extra = " blind circle's success |" if circle else ""
    rows = ["| scenes (held out) | sensor | episodes | success | collisions / 100 m | m per episode |" + extra,
            "|---|---|---|---|---|---|" + ("---|" if circle else "")]
    for e in evaluation:
        ref = circle.get(_episodes(e))
        rows.append(f"| {e['scenes']} (scene seed {e['scene_seed']}) | {e['sensor']} | {_figures(e)}"
                    + ((f" {ref['success_rate']:.0%} |" if ref else " - |") if circle else ""))
    if references:
        rows += ["", "Untrained policies on the same episodes, on clean depth (neither reads it):", "",
                 "| policy | scenes (held out) | episodes | success | collisions / 100 m | m per episode |",
                 "|---|---|---|---|---|---|"]
        rows += [f"| {r['policy']} | {r['scenes']} (scene seed {r['scene_seed']}) | {_figures(r)}" for r in references]
    verdict = circle_verdict(evaluation, references)
    if verdict:
        rows += ["", verdict]
    size_mb = policy_file.stat().st_size / 1e6
    return "\n".join([
        f"# Policy `{name}`",
        "",
        f"Evaluation-only weights ({size_mb:.1f} MB, bfloat16 mean weights, NoisyNet sigmas dropped). Use it by "
        f"name: `twin eval {name}`, `twin drive-policy {name} ...`, `twin demo --trained-policy {name}`.",
        "",
        "## Training",
        f"- algorithm: {config.get('algo')}; scenes: {config.get('scenes')} (scene seed {config.get('seed')}, "
        f"{config.get('family_count')} scenes when a family); {trained.get('episodes')} episodes, "
        f"{trained.get('env_steps')} env steps",
        f"- init from: {config.get('init_from') or 'none'}",
        *([f"- trained in stages: {stages(trained['lineage'])}"] if len(trained.get("lineage", [])) > 1 else []),
        f"- sensor: {env.get('sensor')}; randomisation: {'on' if env.get('randomize') else 'off'}; "
        f"episode limit {env.get('max_steps')} steps",
        f"- agent: {json.dumps({k: v for k, v in agent.items() if k != 'network'})}",
        f"- network: {json.dumps(agent.get('network'))}",
        f"- commit: {trained.get('git_commit') or 'unknown'}; source checkpoint: {trained.get('source')}",
        "",
        "## Observation contract",
        f"- {contract['frames']} stacked depth frames of {contract['size'][0]}x{contract['size'][1]}, clipped to "
        f"{contract['max_depth']} m, at {contract['rate_hz']} Hz",
        f"- actions: {json.dumps(contract['actions'])}",
        "",
        "## Held-out evaluation (deterministic: noise off)",
        *rows,
        "",
        *([notes, ""] if notes else []),
    ])


def stages(chain: list[dict]) -> str:
    """One line for a lineage: each training's scenes, sensor, episodes and env steps, oldest first."""
    return " -> ".join(f"{t['scenes']} ({t['sensor']}{', randomised' if t['randomize'] else ''}; "
                       f"{t['episodes']} episodes, {t['env_steps']} env steps)" for t in chain)


def card_rows_file(checkpoint: Path, name: str) -> Path | None:
    """Where an export keeps its evaluation rows as they finish, so an interrupted export resumes: beside the
    source checkpoint, or nowhere (with a warning) when that folder is read-only."""
    if os.access(checkpoint.parent, os.W_OK):
        return checkpoint.parent / f"{name}.card_rows.json"
    log.warning("%s is read-only: the evaluation rows are not kept, so an interrupted export drives them all "
                "again", checkpoint.parent)
    return None


def ship(checkpoint: str | Path, name: str, out_dir: Path, evaluation: list[dict] | None = None,
         scenes: tuple[str, ...] = ("open_few", "office", "cafe"),
         sensors: tuple[str, ...] = SENSOR_SHIFT, episodes: int = 20,
         notes: str = "", progress: bool = True, pairs: list[tuple[str, str]] | None = None,
         references: list[dict] | None = None) -> tuple[Path, Path]:
    """Exports the checkpoint as out_dir/NAME.pt and writes its model card out_dir/NAME.md; returns both paths.

    The card evaluates the policy under each (scene, sensor) pair: `pairs`, else every scene under every
    sensor. Each REFERENCE_POLICIES baseline is evaluated beside it on each of those scenes, clean. Rows
    given as `evaluation` (and `references`, else none) are used as they are. `checkpoint` can be a shipped
    policy itself: its weights and provenance are kept as they are and only the card is new."""
    if not name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"--name {name!r}: use letters, digits, '_' and '-' only (it becomes a file name)")
    out_dir.mkdir(parents=True, exist_ok=True)
    policy_file = out_dir / f"{name}.pt"
    source = read_checkpoint(checkpoint)
    if source.get("format") == EVAL_ONLY_FORMAT:
        if Path(checkpoint).resolve() != policy_file.resolve():
            save_checkpoint(policy_file, source)
    else:
        versions = Path(checkpoint).parent / "versions.json"
        # The commit the run was trained at (its run folder's versions.json), not the one exporting it.
        commit = json.loads(versions.read_text()).get("git_commit") if versions.exists() else None
        export_policy(checkpoint, policy_file, {"git_commit": commit}, state=source)
    pairs = pairs if pairs is not None else list(itertools.product(scenes, sensors))
    rows_file = None
    if evaluation is None:
        rows_file = card_rows_file(Path(checkpoint), name)
        evaluation = evaluate_grid(policy_file, pairs, episodes, progress=progress, rows_file=rows_file)
        if references is None:
            families = list(dict.fromkeys(family for family, _ in pairs))
            references = [{"policy": baseline, **row} for baseline in REFERENCE_POLICIES
                          for row in evaluate_grid(baseline, [(f, "clean") for f in families], episodes,
                                                   progress=progress, rows_file=rows_file)]
    card = out_dir / f"{name}.md"
    write_text_atomic(card, model_card(name, policy_file, evaluation, notes, references or []))
    if rows_file is not None:
        for done in (rows_file, rows_file.with_name(rows_file.name + ".lock")):
            done.unlink(missing_ok=True)  # they served an interrupted export; a new export measures anew
    return policy_file, card
