"""Training reports in the paper's form, for any set of run folders: PNG figures, a CSV table and one
self-contained HTML page.

Figures: the four reward panels (per episode, EMA-smoothed with factor 0.99, 10-episode average,
10-episode variance), boxplots of episode reward per algorithm (the IQR the paper's Table I reports),
and success rate over training. Table: mean and SD reward (Table II), IQR, success rate.
"""

from __future__ import annotations

import base64
import csv
import html
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenes.atomic import atomic_path, write_text_atomic


@dataclass
class Run:
    """One run folder's episodes."""

    name: str
    algo: str
    reward: np.ndarray
    success: np.ndarray


def load_run(run_dir: Path) -> Run:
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
               success=np.array([int(r["success"]) for r in rows], float))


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
    """An HTML table of rows of dicts (the keys of the first row are the header)."""
    if not rows:
        return ""
    head = "".join(f"<th>{html.escape(str(k))}</th>" for k in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in r.values()) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def write_page(path: Path, title: str, body: str) -> Path:
    """One self-contained HTML page, written atomically."""
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>body{{font-family:sans-serif;margin:2em}}td,th{{padding:4px 10px;border-bottom:1px solid #ccc}}"
            f".pass{{color:#070}}.fail{{color:#b00;font-weight:bold}}</style></head><body><h1>{html.escape(title)}</h1>"
            f"{body}</body></html>")
    write_text_atomic(path, page)
    return path


def report(run_dirs: list[Path], out: Path) -> Path:
    """Writes rewards.png, boxplot.png, success.png, summary.csv and report.html into `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = [load_run(d) for d in run_dirs]
    out.mkdir(parents=True, exist_ok=True)
    images: dict[str, bytes] = {}

    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    panels = [("Reward per episode", lambda r: r), ("EMA-smoothed reward (0.99)", ema),
              ("10-episode average", lambda r: rolling(r, 10, np.mean)),
              ("10-episode variance", lambda r: rolling(r, 10, np.var))]
    for ax, (title, fn) in zip(axes.ravel(), panels, strict=True):
        for run in runs:
            ax.plot(np.arange(1, len(run.reward) + 1), fn(run.reward), label=f"{run.algo} ({run.name})", lw=1)
        ax.set_title(title)
        ax.set_xlabel("episode")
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

    rows = summary_rows(runs)
    with atomic_path(out / "summary.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    pictures = "".join(f"<h2>{html.escape(name[:-4])}</h2>{embedded_png(data, name)}" for name, data in images.items())
    return write_page(out / "report.html", "Training report", html_table(rows) + pictures)
