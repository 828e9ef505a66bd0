"""Training reports in the paper's form, for any set of run folders: PNG figures, a CSV table and one
self-contained HTML page.

Figures: the four reward panels (per episode, EMA-smoothed with factor 0.99, 10-episode average,
10-episode variance), boxplots of episode reward per algorithm (the IQR the paper's Table I reports),
success rate over training, the learning curves (loss and mean Q of the taken actions, from each run's
learning.csv) and, for runs that validated, validation success over training. Tables: mean and SD reward
(Table II), IQR, success rate; each run's config; and, with an evaluation config, each checkpoint against
the uniform random policy on the same held-out episodes.
"""

from __future__ import annotations

import base64
import csv
import html
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenes.atomic import atomic_path, write_text_atomic


@dataclass
class Run:
    """One run folder's episodes, learning curves and config."""

    name: str
    """The folder's name."""
    algo: str
    """The algorithm, with any setting that differs from its preset."""
    reward: np.ndarray
    """Reward per episode."""
    success: np.ndarray
    """1.0 where the episode succeeded."""
    learning: list[dict] = field(default_factory=list)
    """learning.csv rows (env_steps, loss, q_mean)."""
    validation: list[dict] = field(default_factory=list)
    """validation.csv rows (env_steps, success_rate, reward_mean, best), when the run validated."""
    config: dict = field(default_factory=dict)
    """config.json."""
    path: Path = Path(".")
    """The run folder."""


def load_run(run_dir: Path) -> Run:
    """A run folder written by `twin train`; FileNotFoundError / ValueError name what is missing."""
    from policy.episode_log import read_log

    run_dir = Path(run_dir)
    log = run_dir / "episodes.csv"
    if not log.is_file():
        raise FileNotFoundError(f"{log}: not a training run folder (no episodes.csv)")
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{log}: no episodes logged yet")
    from policy.agent import agent_config_from_dict, variant_label  # torch loads only when a report is drawn

    config = json.loads((run_dir / "config.json").read_text()) if (run_dir / "config.json").exists() else {}
    algo = variant_label(agent_config_from_dict(config["agent"])) if "agent" in config else config.get("algo", "?")
    return Run(name=run_dir.name, algo=algo,
               reward=np.array([float(r["reward"]) for r in rows]),
               success=np.array([int(r["success"]) for r in rows], float),
               learning=read_log(run_dir / "learning.csv"), validation=read_log(run_dir / "validation.csv"),
               config=config, path=run_dir)


CONFIG_COLUMNS = {"scenes": ("scenes",), "budget": ("steps",), "seed": ("seed",), "sensor": ("env", "sensor"),
                  "randomize": ("env", "randomize"), "learning_starts": ("learning_starts",),
                  "train_every": ("train_every",),
                  "updates_per_step": ("updates_per_step",), "lr": ("agent", "lr"), "tau": ("agent", "tau"),
                  "batch": ("agent", "batch_size"), "gamma": ("agent", "gamma"),
                  "crash reward": ("env", "collision_reward"), "clearance penalty": ("env", "clearance_penalty"),
                  "envs": ("envs",),
                  "init_from": ("init_from",)}
"""What the config table shows of each run's config.json."""


def config_rows(runs: list[Run]) -> list[dict]:
    """One row per run: the settings that decide what it learned."""
    rows = []
    for run in runs:
        row = {"run": run.name, "algo": run.algo}
        for column, keys in CONFIG_COLUMNS.items():
            value = run.config
            for k in keys:
                value = value.get(k, "") if isinstance(value, dict) else ""
            row[column] = value
        if run.config.get("episodes"):
            row["budget"] = f"{run.config['episodes']} episodes"
        elif row["budget"] != "":
            row["budget"] = f"{row['budget']} steps"
        rows.append(row)
    return rows


def ema(x: np.ndarray, factor: float = 0.99) -> np.ndarray:
    out, acc = np.empty_like(x), x[0]
    for i, v in enumerate(x):
        acc = factor * acc + (1 - factor) * v
        out[i] = acc
    return out


def rolling(x: np.ndarray, window: int, fn) -> np.ndarray:
    return np.array([fn(x[max(0, i - window + 1): i + 1]) for i in range(len(x))])


def summary_rows(runs: list[Run]) -> list[dict]:
    rows = []
    for run in runs:
        q1, q3 = np.percentile(run.reward, [25, 75])
        rows.append({"run": run.name, "algo": run.algo, "episodes": len(run.reward),
                     "reward_mean": round(float(run.reward.mean()), 3), "reward_sd": round(float(run.reward.std()), 3),
                     "reward_iqr": round(float(q3 - q1), 3), "success_rate": round(float(run.success.mean()), 3)})
    return rows


def figure_png(fig, path: Path) -> bytes:
    """Saves a matplotlib figure as PNG atomically; returns its bytes (for embedding)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    return path.read_bytes()


def embedded_png(data: bytes, alt: str = "") -> str:
    """An <img> tag carrying PNG bytes inline (a page with no side files)."""
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(data).decode()}" ' \
           f'style="max-width:100%">'


def html_table(rows: list[dict]) -> str:
    """An HTML table of rows of dicts: every key any row has is a column (in order of first appearance), and a
    row without one shows '-' there, so cells never slide under another header."""
    if not rows:
        return ""
    columns = list(dict.fromkeys(k for r in rows for k in r))
    head = "".join(f"<th>{html.escape(str(k))}</th>" for k in columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(r.get(k, '-')))}</td>" for k in columns) + "</tr>"
                   for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def write_page(path: Path, title: str, body: str) -> Path:
    """One self-contained HTML page, written atomically."""
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>body{{font-family:sans-serif;margin:2em}}td,th{{padding:4px 10px;border-bottom:1px solid #ccc}}"
            f".pass{{color:#070}}.fail{{color:#b00;font-weight:bold}}</style></head><body><h1>{html.escape(title)}</h1>"
            f"{body}</body></html>")
    write_text_atomic(path, page)
    return path


def report(run_dirs: list[Path], out: Path, evaluation=None) -> Path:
    """Writes rewards.png, boxplot.png, success.png, learning.png (validation.png for runs that validated),
    summary.csv and report.html into `out`; with `evaluation` (a policy.evaluate.EvalConfig) each run's
    checkpoint (and best.pt) and the random policy are evaluated on the same episodes (evaluation.json,
    evaluation.png, driving.png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [load_run(d) for d in run_dirs]
    out.mkdir(parents=True, exist_ok=True)
    images: dict[str, bytes] = {}

    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    panels = [("Reward per episode", "reward", lambda r: r), ("EMA-smoothed reward (0.99)", "reward (EMA)", ema),
              ("10-episode average", "mean reward", lambda r: rolling(r, 10, np.mean)),
              ("10-episode variance", "reward variance", lambda r: rolling(r, 10, np.var))]
    for ax, (title, ylabel, fn) in zip(axes.ravel(), panels, strict=True):
        for run in runs:
            ax.plot(np.arange(1, len(run.reward) + 1), fn(run.reward), label=f"{run.algo} ({run.name})", lw=1)
        ax.set_title(title)
        ax.set_xlabel("episode")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    images["rewards.png"] = figure_png(fig, out / "rewards.png")
    plt.close(fig)

    algos = sorted({r.algo for r in runs})
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.boxplot([np.concatenate([r.reward for r in runs if r.algo == a]) for a in algos],
               tick_labels=[a.replace(" (", "\n(") for a in algos])  # an ablation's settings on a line of their own
    ax.set_ylabel("episode reward")
    ax.set_title("Reward dispersion per algorithm (box = IQR)")
    ax.grid(alpha=0.3)
    images["boxplot.png"] = figure_png(fig, out / "boxplot.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for run in runs:
        ax.plot(np.arange(1, len(run.success) + 1), rolling(run.success, 20, np.mean), label=f"{run.algo} ({run.name})")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("episode")
    ax.set_ylabel("success rate (last 20 episodes)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    images["success.png"] = figure_png(fig, out / "success.png")
    plt.close(fig)

    taught = any(r.get("teacher_agreement") for run in runs for r in run.learning)
    fig, axes = plt.subplots(1, 3 if taught else 2, figsize=(16 if taught else 11, 3.8))
    for run in runs:
        if run.learning:
            steps = [int(r["env_steps"]) for r in run.learning]
            axes[0].plot(steps, [float(r["loss"]) for r in run.learning], label=f"{run.algo} ({run.name})", lw=1)
            axes[1].plot(steps, [float(r["q_mean"]) for r in run.learning], lw=1)
            if taught:
                line, = axes[2].plot(steps, [float(r.get("teacher_agreement") or "nan") for r in run.learning], lw=1)
                axes[2].plot(steps, [float(r.get("safety_accuracy") or "nan") for r in run.learning], lw=1, ls="--",
                             color=line.get_color())
    panels = [(axes[0], "loss (TD, plus imitation with a teacher)", "loss"),
              (axes[1], "Q of the actions taken", "mean Q")]
    if taught:
        axes[2].set_ylim(-0.02, 1.02)
        panels.append((axes[2], "agreement with the teacher: greedy action (solid),\nsafety verdicts (dashed)",
                       "share of labelled samples"))
    for ax, title, ylabel in panels:
        ax.set_title(title)
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    if any(r.learning for r in runs):
        axes[0].set_yscale("log")
        axes[0].legend(fontsize=8)
    else:
        axes[0].text(0.5, 0.5, "no learning updates logged", ha="center", transform=axes[0].transAxes)
    fig.tight_layout()
    images["learning.png"] = figure_png(fig, out / "learning.png")
    plt.close(fig)

    if any(r.validation for r in runs):
        images["validation.png"] = validation_figure(runs, out / "validation.png", plt)

    rows = summary_rows(runs)
    with atomic_path(out / "summary.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    body = html_table(rows)
    if evaluation is not None:
        body += evaluation_section(runs, evaluation, out, images, plt)
    else:
        body += ("<h2>Against the random policy and a blind circle</h2><p>Not evaluated: <code>twin report RUNS "
                 "--eval-episodes N</code> evaluates each checkpoint, the uniform random policy and the blind circle "
                 "on the same held-out episodes."
                 "</p>")
    body += "<h2>Config</h2>" + html_table(config_rows(runs))
    pictures = "".join(f"<h2>{html.escape(name[:-4])}</h2>{embedded_png(data, name)}" for name, data in images.items())
    return write_page(out / "report.html", "Training report", body + pictures)


def validation_figure(runs: list[Run], path: Path, plt) -> bytes:
    """Validation success over training, the checkpoints kept as best.pt ringed."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for run in runs:
        if not run.validation:
            continue
        steps = np.array([int(r["env_steps"]) for r in run.validation])
        success = np.array([float(r["success_rate"]) for r in run.validation])
        best = np.array([int(r["best"]) for r in run.validation], bool)
        (line,) = ax.plot(steps, success, marker=".", label=f"{run.algo} ({run.name})")
        ax.scatter(steps[best], success[best], s=80, facecolors="none", edgecolors=line.get_color())
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("env steps")
    ax.set_ylabel("validation success rate")
    ax.set_title("Greedy policy on validation scenes (ringed: a new best.pt)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    data = figure_png(fig, path)
    plt.close(fig)
    return data


def evaluation_section(runs: list[Run], evaluation, out: Path, images: dict, plt) -> str:
    """Each checkpoint, the random policy and the blind circle on the same episodes: a table, evaluation.json
    and a chart. A policy that does not beat the circle has learnt no more than to circle where it starts."""
    from policy.evaluate import REFERENCE_POLICIES, evaluate, headline, write_summary

    results = {name: evaluate(name, evaluation, progress=False) for name in REFERENCE_POLICIES}
    for run in runs:
        for label, ckpt in (("", run.path / "checkpoint.pt"), (" best.pt", run.path / "best.pt")):
            if ckpt.exists():
                results[f"{run.algo} ({run.name}){label}"] = evaluate(ckpt, evaluation, progress=False)
    write_summary({name: {**headline(r), "episodes": r["episodes"]} for name, r in results.items()},
                  out / "evaluation.json")
    rows = [{"policy": name, **{k: round(v, 3) for k, v in headline(r).items()},
             "turn reversals / 100 steps": round(r["turn_reversals_per_100_steps"], 1)} for name, r in results.items()]
    fig, ax = plt.subplots(figsize=(max(5, 1.6 * len(rows)), 3.6))
    ax.bar([r["policy"].replace(" (", "\n(") for r in rows], [r["success_rate"] for r in rows],
           color=["#999"] * len(REFERENCE_POLICIES) + ["#3a7"] * (len(rows) - len(REFERENCE_POLICIES)))
    ax.set_ylim(0, 1)
    ax.set_ylabel("success rate")
    ax.set_title(f"Held-out evaluation: {evaluation.episodes} episodes on {evaluation.scenes}")
    ax.grid(alpha=0.3, axis="y")
    images["evaluation.png"] = figure_png(fig, out / "evaluation.png")
    plt.close(fig)
    images["driving.png"] = driving_figure(results, out / "driving.png", plt)
    scenes = html.escape(evaluation.scenes)
    return (f"<h2>Against the random policy and a blind circle</h2><p>{evaluation.episodes} episodes each on "
            f"{scenes} (scene seed {evaluation.scene_seed}), deterministic policy. <code>circle</code> reads no "
            f"depth and holds its tightest circle: success that does not beat it is no sign of sight. A turn "
            f"reversal is the command in force swapping from a left to a right turn or back: a policy that dithers "
            f"drives straight at what it turns from.</p>" + html_table(rows))


def driving_figure(results: dict[str, dict], path: Path, plt) -> bytes:
    """How each evaluated policy drives: the share of its steps on each action of its table."""
    from scenes.contract import ActionTable, ObservationContract

    tables = [ObservationContract.from_dict(r["contract"]).actions.actions if r["contract"] else ActionTable().actions
              for r in results.values()]
    n = max(len(t) for t in tables)
    # Policies of other action tables share only the index axis; naming one table's actions would mislabel.
    same = all(t == tables[0] for t in tables)
    labels = [a.label() for a in tables[0]] if same else [f"action {i}" for i in range(n)]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    width = 0.8 / len(results)
    for k, (name, r) in enumerate(results.items()):
        x = np.arange(len(r["action_share"])) + (k - (len(results) - 1) / 2) * width
        ax.bar(x, r["action_share"], width, label=name)
    ax.set_xticks(np.arange(n), labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("share of steps")
    ax.set_title("Which actions each policy takes (held-out evaluation)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    data = figure_png(fig, path)
    plt.close(fig)
    return data
