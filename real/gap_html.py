"""The gap report's pictures and page: a summary table with pass / fail, real | twin | error images
for chosen frames, error versus range, sigma(z) of real against twin, depth histograms, metrics over
time, the policy-agreement section; one self-contained HTML page, plus report.json with every number."""

from __future__ import annotations

import html
import json
import math
from pathlib import Path

import numpy as np

from policy.report import embedded_png, figure_png, html_table, write_page
from real.gap_metrics import HIST_EDGES, RANGE_EDGES
from real.gap_report import RecordingResult, check_thresholds
from scenes.atomic import write_text_atomic


def _clean(x):
    """JSON-safe: NaN and inf as null, numpy as Python."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def report_json(results: list[RecordingResult], thresholds: dict) -> dict:
    out = {"recordings": []}
    for r in results:
        summary = r.summary()
        out["recordings"].append({
            "label": r.label, "scenario": r.scenario, "source": r.source, "paired": r.paired,
            "summary": summary, "checks": check_thresholds(summary, thresholds),
            "per_frame": [f.__dict__ for f in r.static.frames], "error_by_range": r.static.error_by_range(),
            "person": r.person, "policy": r.policy, "unpaired_real": r.unpaired_real,
            "unpaired_twin": r.unpaired_twin})
    return _clean(out)


def write_report(results: list[RecordingResult], thresholds: dict, out: Path, extra_sections: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    data = report_json(results, thresholds)
    write_text_atomic(out / "report.json", json.dumps(data, indent=2) + "\n")

    body = [f"<p>{len(results)} recording(s). Paired metrics take the real frame as the reference; "
            "AbsRel = mean |twin - real| / real over pixels valid in both.</p>"]
    for scenario in ("static", "dynamic"):
        group = [r for r in results if r.scenario == scenario]
        if not group:
            continue
        body.append(f"<h2>{scenario.capitalize()} scenario{'s' if len(group) > 1 else ''}</h2>")
        rows = []
        for r, rec in zip(group, [d for d in data["recordings"] if d["scenario"] == scenario], strict=True):
            row = {"recording": r.label, "paired": "yes" if r.paired else "no (real only)"}
            for name, check in rec["checks"].items():
                mark = "pass" if check["passed"] else "FAIL"
                sign = "<=" if check["direction"] == "max" else ">="
                row[name] = f"{check['value']:.4g} ({mark}, {sign} {check['limit']:g})"
            if scenario == "dynamic" and r.person:
                row["person coverage"] = f"{r.person['coverage_mean']:.1%}"
                row["person MAE m"] = f"{r.person['mae_m']:.3f}" if r.person["mae_m"] == r.person["mae_m"] else "-"
            if r.policy:
                row["policy agreement"] = f"{r.policy['action_agreement']:.1%}"
            summary = rec["summary"]
            for side in ("real", "twin"):
                if summary.get(f"{side}_noise_b") is not None:
                    row[f"{side} noise b (sigma = a + b z^2)"] = f"{summary[f'{side}_noise_b']:.4g}"
                    row[f"{side} hole rate"] = f"{summary[f'{side}_hole_rate']:.1%}"
            rows.append(row)
        table = html_table(rows).replace("(pass", "(<span class='pass'>pass</span>").replace(
            "(FAIL", "(<span class='fail'>FAIL</span>")
        body.append(table)
        for r in group:
            body.append(f"<h3>{html.escape(r.label)}</h3><p>{html.escape(r.source)}</p>")
            body.append(embedded_png(_frames_figure(plt, r, out), "frames"))
            body.append(embedded_png(_plots_figure(plt, r, out), "plots"))
            if r.policy:
                body.append(f"<p>Policy: the same action on {r.policy['action_agreement']:.1%} of "
                            f"{r.policy['windows']} real / twin 4-frame stacks; mean |Q gap| "
                            f"{r.policy['q_gap_mean_abs']:.3f}, mean |max-Q gap| {r.policy['max_q_gap_mean_abs']:.3f}."
                            "</p>")
    body.append(extra_sections)
    return write_page(out / "report.html", "Real vs twin depth gap", "".join(body))


def _slug(label: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in label)


def _frames_figure(plt, r: RecordingResult, out: Path) -> bytes:
    cols = 3 if r.paired else 1
    fig, axes = plt.subplots(len(r.shown), cols, figsize=(4 * cols, 2.6 * len(r.shown)), squeeze=False)
    for row, shot in zip(axes, r.shown, strict=True):
        vmax = float(np.percentile(shot["real"][shot["real"] > 0], 99)) if (shot["real"] > 0).any() else 10.0
        depth_image = row[0].imshow(np.where(shot["real"] > 0, shot["real"], np.nan), cmap="turbo", vmin=0,
                                    vmax=vmax)
        row[0].set_title(f"real, frame {shot['index']} (white: no depth)")
        fig.colorbar(depth_image, ax=row[0], fraction=0.046, label="depth (m)")
        if r.paired:
            row[1].imshow(np.where(shot["twin"] > 0, shot["twin"], np.nan), cmap="turbo", vmin=0, vmax=vmax)
            row[1].set_title("twin (same colour scale)")
            both = (shot["real"] > 0) & (shot["twin"] > 0)
            err = np.where(both, shot["twin"] - shot["real"], np.nan)
            im = row[2].imshow(err, cmap="coolwarm", vmin=-0.3, vmax=0.3)
            if shot["person"] is not None and shot["person"].any():
                row[2].contour(shot["person"], levels=[0.5], colors="k", linewidths=0.8)
            row[2].set_title("twin - real (m)" + (", person outlined" if shot["person"] is not None else ""))
            fig.colorbar(im, ax=row[2], fraction=0.046)
        for ax in row:
            ax.axis("off")
    fig.tight_layout()
    data = figure_png(fig, out / f"frames_{_slug(r.label)}.png")
    plt.close(fig)
    return data


def _plots_figure(plt, r: RecordingResult, out: Path) -> bytes:
    fig, axes = plt.subplots(1, 4, figsize=(18, 3.6))
    by_range = r.static.error_by_range()
    if by_range:
        mid = np.array([(b["from_m"] + b["to_m"]) / 2 for b in by_range])
        pixels = np.array([b["pixels"] for b in by_range])
        # A bin of a handful of pixels says nothing: drawn hollow, with every bin's pixel count behind.
        enough = pixels >= max(100, 0.001 * pixels.sum())
        for key, style, label in (("mae_m", "o", "MAE"), ("bias_m", "s", "bias (twin - real)")):
            values = np.array([b[key] for b in by_range])
            line, = axes[0].plot(mid[enough], values[enough], style + "-", label=label)
            axes[0].plot(mid[~enough], values[~enough], style, mfc="none", color=line.get_color())
        counts = axes[0].twinx()
        counts.bar(mid, pixels, width=0.8 * float(np.min(np.diff(RANGE_EDGES))), color="grey", alpha=0.2)
        counts.set_yscale("log")
        counts.set_ylabel("pixels per bin (grey)")
        axes[0].set_zorder(counts.get_zorder() + 1)
        axes[0].patch.set_visible(False)
        axes[0].legend(fontsize=8)
        axes[0].set(title="error vs range (hollow: < 0.1 % of pixels)", xlabel="real depth (m)", ylabel="m")
    elif r.unpaired_real:  # real frames only: where paired errors would be, the holes
        sizes = r.unpaired_real["holes"]["size_histogram"]
        axes[0].bar(list(sizes), list(sizes.values()))
        axes[0].set(title="hole sizes (px)", ylabel="holes")
        axes[0].tick_params(axis="x", labelrotation=45)
    for stats, name in ((r.unpaired_real, "real"), (r.unpaired_twin, "twin")):
        bins = stats.get("sigma_by_range", []) if stats else []
        if bins:
            axes[1].plot([b["z_m"] for b in bins], [b["sigma_m"] for b in bins], "o-", label=name)
        if stats:
            centres = (HIST_EDGES[:-1] + HIST_EDGES[1:]) / 2
            axes[2].plot(centres, stats["histogram"], label=name)
    axes[1].set(title="noise sigma(z), plane fits", xlabel="z (m)", ylabel="sigma (m)")
    axes[2].set(title="depth histogram", xlabel="depth (m)")
    for ax in axes[1:3]:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    if r.static.frames:
        axes[3].plot([f.abs_rel for f in r.static.frames], label="AbsRel")
        axes[3].plot([f.rmse for f in r.static.frames], label="RMSE (m)")
        axes[3].plot([f.valid_ratio_diff for f in r.static.frames], label="valid twin - real")
        axes[3].legend(fontsize=8)
        axes[3].set(title="metrics over time", xlabel="frame")
    else:
        temporal = r.unpaired_real.get("temporal_noise", []) if r.unpaired_real else []
        if temporal:
            axes[3].plot([(b["from_m"] + b["to_m"]) / 2 for b in temporal], [b["sigma_m"] for b in temporal], "o-")
        else:
            axes[3].text(0.5, 0.5, "no still camera between frames:\nno temporal noise", ha="center", va="center",
                         transform=axes[3].transAxes)
        axes[3].set(title="temporal noise", xlabel="z (m)", ylabel="sigma (m)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    data = figure_png(fig, out / f"plots_{_slug(r.label)}.png")
    plt.close(fig)
    return data
