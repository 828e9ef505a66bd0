"""What the policy would do on the real robot: its decisions, frame by frame, on recorded real depth.

A recording (a rosbag2 of the robot, `twin follow` pairs, or a TUM-style folder of depth PNGs, such as the
bundled TUM RGB-D frames) is fed to the policy as `twin drive-policy` would feed it live: the frames are taken
at the contract's decision rate by their stamps, preprocessed as in training, stacked (the first frame
repeated at the start) and turned into an action, its Q-values and the running (v, w) command. A frame with
too little valid depth is a stop, as on the robot. Out come decisions.jsonl, summary.json and strip.png: the
frames as the policy sees them, each with the action chosen and its Q-values.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from real.gap_metrics import spread_indices
from real.policy_node import PolicyNodeConfig, StackedPolicy
from scenes.atomic import write_json_atomic, write_text_atomic
from scenes.contract import Action

BUNDLED = "tum-sample"
"""The recording name of the bundled real Kinect frames (TUM RGB-D)."""


@dataclass
class FrameDecision:
    """The policy on one recorded frame."""

    index: int
    """Position in the recording (0 = first depth frame)."""
    stamp_s: float
    """The frame's stamp (s); for a folder without stamps, its index."""
    valid_fraction: float
    """Share of pixels with depth."""
    action: int | None
    """Chosen action; None when the frame was a stop (too little valid depth)."""
    q_values: list[float] | None
    """The network's Q-values."""
    v: float
    """The command after the action (m/s)."""
    w: float
    """(rad/s)."""
    reason: str
    """policy, or why the robot would stop."""


def recorded_depth(path: str | Path, depth_topic: str | None = None,
                   reading=None) -> Iterator[tuple[float, np.ndarray]]:
    """(stamp s, metres) of every depth frame of a recording (real.recordings; a folder read with `reading`,
    a real.tum.DepthReading), in order; `bundled` is the TUM sample."""
    from real.recordings import read_recording
    from real.tum import bundled_sample

    recording = read_recording(bundled_sample() if str(path) == BUNDLED else path, reading, depth_topic)
    yield from zip(recording.stamps_s, recording.real, strict=True)


def replay(policy, frames: Iterator[tuple[float, np.ndarray]], every_frame: bool = False,
           min_valid_fraction: float = PolicyNodeConfig.min_valid_fraction) -> tuple[list[FrameDecision],
                                                                                    list[np.ndarray]]:
    """The policy's decisions at its contract's rate, a frame taken when a decision period has passed since
    the last one taken; with `every_frame` (stills), one decision per frame, each on a fresh stack. Returns
    them and the preprocessed frames the policy saw."""
    stacked = StackedPolicy(policy)
    period = 1.0 / policy.contract.rate_hz
    decisions, seen = [], []
    last_taken: float | None = None
    for index, (stamp, metres) in enumerate(frames):
        if every_frame:
            stacked.reset()  # a still is decided as if the robot had just started in front of it
        elif last_taken is not None and stamp - last_taken < period - 1e-6:
            continue
        last_taken = stamp
        valid = float((metres > 0).mean())
        frame = policy.contract.preprocess(metres)
        seen.append(frame)
        if valid < min_valid_fraction:
            stacked.reset()
            decisions.append(FrameDecision(index, stamp, valid, None, None, 0.0, 0.0, "invalid depth"))
            continue
        action, q = stacked.decide(frame)
        decisions.append(FrameDecision(index, stamp, valid, action, [round(float(x), 4) for x in q],
                                       stacked.v, stacked.w, "policy"))
    return decisions, seen


def draw_strip(decisions: list[FrameDecision], seen: list[np.ndarray], actions: tuple[Action, ...], path: Path,
               max_depth: float, most: int = 12, stills: bool = False) -> Path:
    """A row per frame shown: the depth as the policy sees it, and the Q-values with the chosen action."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = spread_indices(len(decisions), most)
    fig, axes = plt.subplots(2, len(shown), figsize=(2.2 * len(shown), 4.4), squeeze=False,
                             gridspec_kw={"height_ratios": [1.1, 1]})
    labels = [a.label() for a in actions]
    for col, i in enumerate(shown):
        d = decisions[i]
        img, bars = axes[0, col], axes[1, col]
        img.imshow(np.where(seen[i] > 0, seen[i], np.nan), cmap="turbo", vmin=0, vmax=max_depth)
        when = f"frame {d.index}" if stills else f"t = {d.stamp_s - decisions[0].stamp_s:.2f} s"
        img.set_title(when + "\n" + (labels[d.action] if d.action is not None else "STOP"), fontsize=8)
        img.axis("off")
        if d.q_values is not None:
            colours = ["tab:orange" if a == d.action else "tab:gray" for a in range(len(actions))]
            bars.barh(range(len(actions)), d.q_values, color=colours)
            lo, hi = min(d.q_values), max(d.q_values)
            bars.set_xlim(lo - 0.1 * (hi - lo + 1e-6), hi + 0.1 * (hi - lo + 1e-6))
        else:
            bars.text(0.5, 0.5, d.reason, ha="center", va="center", transform=bars.transAxes, fontsize=8)
        bars.set_yticks(range(len(actions)))
        bars.set_yticklabels(labels if col == 0 else [], fontsize=7)
        bars.invert_yaxis()
        bars.tick_params(axis="x", labelsize=6)
        bars.set_xlabel("Q", fontsize=7)
    fig.suptitle(f"policy decisions on recorded depth (as the policy sees it: 0 to {max_depth:g} m, blue near; "
                 f"orange: the chosen action)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def evaluate_recording(checkpoint: str | Path | list[str | Path], recording: str | Path, out: Path,
                       depth_topic: str | None = None, every_frame: bool | None = None, strip_frames: int = 12,
                       reading=None, shield: float | None = None) -> dict:
    """Replays the recording through the policy (with `shield` instead of its own, if given; a list of
    checkpoints acts on their mean Q-values); writes OUT/decisions.jsonl, OUT/summary.json, OUT/strip.png
    and returns the summary."""
    from policy.checkpoint import load_ensemble

    policy = load_ensemble(checkpoint if isinstance(checkpoint, list) else [checkpoint], shield=shield)
    frames = list(recorded_depth(recording, depth_topic, reading))
    if not frames:
        raise ValueError(f"{recording}: holds no depth frames")
    stills = every_frame if every_frame is not None else _are_stills(frames)
    decisions, seen = replay(policy, iter(frames), every_frame=stills)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "decisions.jsonl", "".join(json.dumps(asdict(d)) + "\n" for d in decisions))
    acted = [d.action for d in decisions if d.action is not None]
    labels = [a.label() for a in policy.contract.actions.actions]
    summary = {
        "checkpoint": [str(p) for p in policy.members] if policy.members else str(policy.path),
        "recording": str(recording), "frames_in_recording": len(frames),
        "decisions": len(decisions), "stops": len(decisions) - len(acted),
        "every_frame": stills, "rate_hz": policy.contract.rate_hz,
        "actions": {labels[a]: acted.count(a) for a in range(len(labels)) if acted.count(a)},
        "strip": str(draw_strip(decisions, seen, policy.contract.actions.actions, out / "strip.png",
                                policy.contract.max_depth, strip_frames, stills)),
    }
    write_json_atomic(out / "summary.json", summary)
    return summary


def _are_stills(frames: list[tuple[float, np.ndarray]]) -> bool:
    """Frames whose stamps are indices (a folder without stamps) or farther apart than a few decisions are
    stills: each gets a decision, rather than being thinned to the decision rate."""
    stamps = np.array([s for s, _ in frames])
    return len(stamps) < 2 or bool(np.all(np.diff(stamps) == 1.0)) or float(np.median(np.diff(stamps))) > 1.0
