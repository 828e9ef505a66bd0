"""`twin gap`: how far the twin's depth is from reality, where, and whether it matters to the policy.

Each recording is either paired (the output of `twin follow`: real and twin frames at the same poses)
or unpaired (real frames only: a bag's depth or a TUM folder), and belongs to a scenario:
- static: every pixel counts;
- dynamic (a walking person): the person region comes from the twin's person mask when the twin has a
  person there, else from a robust discrepancy mask (connected blobs where the real surface is well in
  front of the twin's); it is left out of the static-background metrics and reported on its own, so a
  person the twin does not model shows up as a localised gap, not a global one.
Thresholds give pass / fail per metric; `--fail-above` makes a failing one a non-zero exit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np

from real.follow import Pair
from real.gap_metrics import GapAccumulator, fit_quadratic_noise, unpaired_statistics, wasserstein
from real.recordings import RecordingError

Scenario = Literal["static", "dynamic"]

# metric -> (direction, limit): "max" passes when value <= limit, "min" when value >= limit.
DEFAULT_THRESHOLDS: dict[str, tuple[str, float]] = {
    "abs_rel": ("max", 0.05), "rmse": ("max", 0.25), "delta1": ("min", 0.90),
    "invalid_iou": ("min", 0.30), "abs_valid_ratio_diff": ("max", 0.10), "flying_rate": ("max", 0.20),
}
PERSON_MIN_JUMP_M = 0.25
"""A real surface this much (or 10 %) in front of the twin's is a discrepancy candidate."""
PERSON_MIN_AREA = 0.004
"""A discrepancy blob smaller than this fraction of the frame is noise, not a person."""


class GapInputError(RecordingError):
    """A recording that cannot be assessed; names it and what is wrong."""


def discrepancy_mask(real: np.ndarray, twin: np.ndarray, min_jump_m: float = PERSON_MIN_JUMP_M,
                     min_area: float = PERSON_MIN_AREA) -> np.ndarray:
    """Where something the twin lacks stands in front of it: connected regions of real depth well
    nearer than the twin's (or valid where the twin sees nothing), opened to drop speckle."""
    valid = real > 0
    nearer = valid & ((twin <= 0) | (twin - real > np.maximum(min_jump_m, 0.1 * twin)))
    m = cv2.morphologyEx(nearer.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
    keep = np.zeros(real.shape, bool)
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] >= min_area * real.size:
            keep |= labels == i
    return keep


def person_region(pair: Pair) -> np.ndarray:
    """The dynamic scenario's person pixels: the twin's person mask where the twin has a person there,
    else where the real surface stands well in front of the twin's (a person the twin lacks)."""
    mask = getattr(pair, "twin_person", None)
    return mask if mask is not None and mask.any() else discrepancy_mask(pair.real, pair.twin)


@dataclass
class RecordingResult:
    """Everything measured on one recording."""

    label: str
    """Name in the report."""
    scenario: Scenario
    """static or dynamic."""
    source: str
    """Where it came from."""
    paired: bool
    """Paired (real + twin) or real only."""
    static: GapAccumulator = field(default_factory=GapAccumulator)
    """Paired metrics on the static background (the person region left out in a dynamic scenario)."""
    person: dict = field(default_factory=dict)
    """Dynamic scenario: coverage and depth error on the person region."""
    unpaired_real: dict = field(default_factory=dict)
    """Unpaired statistics of the real frames."""
    unpaired_twin: dict = field(default_factory=dict)
    """... of the twin frames (paired recordings)."""
    policy: dict = field(default_factory=dict)
    """Policy agreement on real against twin stacks."""
    shown: list[dict] = field(default_factory=list)
    """Chosen frames for the pictures: index, real, twin, person mask."""

    def summary(self) -> dict:
        s = self.static.summary()
        if not self.paired and self.unpaired_real:
            s["frames"] = self.unpaired_real["frames"]  # no pairs: the frames are the real ones assessed
        if "valid_ratio_diff" in s:
            s["abs_valid_ratio_diff"] = abs(s["valid_ratio_diff"])
        if self.unpaired_twin and self.unpaired_real:
            s["histogram_wasserstein_m"] = wasserstein(np.array(self.unpaired_real["histogram"]),
                                                       np.array(self.unpaired_twin["histogram"]))
        for side, stats in (("real", self.unpaired_real), ("twin", self.unpaired_twin)):
            if stats:
                s[f"{side}_noise_b"] = fit_quadratic_noise(stats["sigma_by_range"])[1]
                s[f"{side}_hole_rate"] = stats["holes"]["hole_rate"]
        for k, v in self.person.items():
            s[f"person_{k}"] = v
        for k, v in self.policy.items():
            s[f"policy_{k}"] = v
        return s


def assess_pairs(label: str, pairs: list[Pair], scenario: Scenario, source: str, policy=None,
                 shown: int = 3, progress: bool = True) -> RecordingResult:
    """Paired and unpaired metrics of one paired recording."""
    from tqdm import tqdm

    if not pairs:
        raise GapInputError(f"{source}: an empty recording (no pairs)")
    shape = pairs[0].real.shape
    result = RecordingResult(label, scenario, source, paired=True)
    coverage, person_err, person_frames = [], [], 0
    picks = set(np.linspace(0, len(pairs) - 1, min(shown, len(pairs))).round().astype(int).tolist())
    for i, p in enumerate(tqdm(pairs, desc=f"gap {label}", unit="pair", disable=not progress)):
        if p.real.shape != shape or p.twin.shape != p.real.shape:
            raise GapInputError(f"{source}: frame {i} is {p.real.shape[1]}x{p.real.shape[0]} (twin "
                                f"{p.twin.shape[1]}x{p.twin.shape[0]}), the recording started at "
                                f"{shape[1]}x{shape[0]}: mismatched resolutions")
        person = None
        if scenario == "dynamic":
            person = person_region(p)
            coverage.append(float(person.mean()))
            both = person & (p.real > 0) & (p.twin > 0)
            if both.any():
                person_err.append(float(np.abs(p.real[both] - p.twin[both]).mean()))
                person_frames += 1
        result.static.add(p.real, p.twin, person)
        if i in picks:
            result.shown.append({"index": i, "real": p.real, "twin": p.twin, "person": person})
    if scenario == "dynamic":
        result.person = {"coverage_mean": float(np.mean(coverage)), "coverage_max": float(np.max(coverage)),
                         "frames_with_person": int(sum(c > 0 for c in coverage)),
                         "mae_m": float(np.mean(person_err)) if person_err else float("nan")}
    result.unpaired_real = unpaired_statistics([p.real for p in pairs])
    result.unpaired_twin = unpaired_statistics([p.twin for p in pairs])
    if policy is not None:
        result.policy = policy_agreement(policy, [p.real for p in pairs], [p.twin for p in pairs])
    return result


def assess_unpaired(label: str, frames: list[np.ndarray], source: str) -> RecordingResult:
    if not frames:
        raise GapInputError(f"{source}: an empty recording (no depth frames)")
    result = RecordingResult(label, "static", source, paired=False)
    result.unpaired_real = unpaired_statistics(frames)
    result.shown = [{"index": i, "real": frames[i], "twin": None, "person": None}
                    for i in sorted({0, len(frames) // 2, len(frames) - 1})]
    return result


def policy_agreement(policy, real: list[np.ndarray], twin: list[np.ndarray], batch: int = 32) -> dict:
    """How often the policy (a policy.checkpoint.TrainedPolicy) picks the same action on the real and on
    the twin frame stack (a shielded policy's actions, shield included), and the gap in the network's own
    Q-values, over every window of its contract's consecutive frames,
    each frame preprocessed as in training. A policy that sees the command in force is asked under every
    command its action table can put in force (the same one on both sides), since depth decides only
    together with it."""
    contract, agent = policy.contract, policy.agent
    frames = contract.frames
    if len(real) < frames:
        return {}
    r = np.stack([contract.preprocess(d) for d in real])
    t = np.stack([contract.preprocess(d) for d in twin])
    windows = np.arange(len(real) - frames + 1)
    commands = ([contract.command_vector(v, w) for v, w in contract.actions.reachable_commands()]
                if contract.command else [None])
    # The Q gaps compare the network's own Q-values; the agreement compares the actions the policy takes, which
    # a shield (AgentConfig.shield) may choose otherwise than the Q-values' argmax.
    q_real, q_twin, act_real, act_twin = [], [], [], []
    for command in commands:
        for start in range(0, len(windows), batch):
            w = windows[start:start + batch]
            given = None if command is None else np.repeat(command[None], len(w), axis=0)
            for stacks, q, acted in ((np.stack([r[i:i + frames] for i in w]), q_real, act_real),
                                     (np.stack([t[i:i + frames] for i in w]), q_twin, act_twin)):
                actions, values = agent.greedy_decisions(stacks, commands=given)
                q.append(values)
                acted.append(actions)
    qr, qt = np.concatenate(q_real), np.concatenate(q_twin)
    return {"windows": len(windows), "commands": len(commands),
            "action_agreement": float((np.concatenate(act_real) == np.concatenate(act_twin)).mean()),
            "q_gap_mean_abs": float(np.abs(qr - qt).mean()),
            "max_q_gap_mean_abs": float(np.abs(qr.max(1) - qt.max(1)).mean())}


def check_thresholds(summary: dict, thresholds: dict[str, tuple[str, float]]) -> dict[str, dict]:
    """metric -> {value, limit, direction, passed} for the metrics present."""
    out = {}
    for name, (direction, limit) in thresholds.items():
        value = summary.get(name)
        if value is None or not np.isfinite(value):
            continue
        passed = value <= limit if direction == "max" else value >= limit
        out[name] = {"value": float(value), "limit": limit, "direction": direction, "passed": bool(passed)}
    return out


def known_metrics() -> tuple[str, ...]:
    """Every name a recording's summary can hold, so that a threshold on a misspelt one is refused instead
    of never failing."""
    from real.gap_metrics import PairMetrics

    person = ("coverage_mean", "coverage_max", "frames_with_person", "mae_m")
    policy = ("windows", "action_agreement", "q_gap_mean_abs", "max_q_gap_mean_abs")
    return (*PairMetrics.__dataclass_fields__, "frames", "abs_valid_ratio_diff", "histogram_wasserstein_m",
            "real_noise_b", "twin_noise_b", "real_hole_rate", "twin_hole_rate",
            *(f"person_{k}" for k in person), *(f"policy_{k}" for k in policy))


def parse_thresholds(fail_above: list[str], fail_below: list[str] = ()) -> dict[str, tuple[str, float]]:
    """--fail-above and --fail-below 'metric=value' items -> thresholds ('max' fails above the value, 'min'
    below it). An unknown metric or a malformed item is a GapInputError naming it."""
    known = known_metrics()
    out = {}
    for flag, direction, items in (("--fail-above", "max", fail_above), ("--fail-below", "min", fail_below)):
        for item in items:
            name, _, value = (x.strip() for x in item.partition("="))
            try:
                limit = float(value)
            except ValueError:
                raise GapInputError(f"{flag} {item!r}: expected METRIC=NUMBER, e.g. abs_rel=0.05") from None
            if name not in known:
                close = [k for k in known if k.replace("_", "") == name.replace("_", "").lower()]
                hint = f"; did you mean {close[0]}?" if close else ""
                raise GapInputError(f"{flag} {item!r}: unknown metric {name!r}{hint} (known: {', '.join(known)})")
            out[name] = (direction, limit)
    return out
