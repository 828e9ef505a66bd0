"""Frame replay: each depth frame is stored once (uint16 millimetres) and 4-frame stacks are rebuilt
when sampling, as in the DQN Nature code and Stable-Baselines3's memory-optimised buffer.

An episode is written as add_first(frame0), then add(action, reward, terminated, frame) per step.
Entry k holds frame k and the transition that left it; a stack never reaches back across its
episode's first frame (the frame is repeated instead, exactly as the env fills its stack at reset).
Gymnasium's autoreset step is never a transition: the trainer calls add_first with the reset frame.
Truncation is not termination: a truncated transition still bootstraps from its next state.

With n-step returns a sample sums up to n discounted rewards along its episode and bootstraps from the
state after the last of them: fewer than n where the episode terminated (no bootstrap), was truncated, or
has not been written further yet. Each sample's discount (gamma^m, 0 after a termination) and the offset of
its next state come with the batch.

Prioritised replay (Schaul et al. 2016, proportional; the paper's own future work) is on with alpha > 0:
a transition is drawn with probability p^alpha / sum p^alpha, p = |TD error| + eps of its last update
(new ones get the largest p seen), and the batch carries the importance weights (N P(i))^-beta / max
that undo the bias. Sampling is a cumulative sum over the buffer: it adds about 0.2 ms per batch at 50,000
entries (0.73 against 0.55 ms uniform, measured on 2 busy cores), against about 60 ms for the update, so no
sum tree is needed.

With a teacher (TrainConfig.teacher), each frame also stores the teacher's action in the state that frame
ends, and batches carry it as `labels` (the agent's imitation loss); a replay made with `safe_actions` also
stores the teacher's per-action safety verdicts there, as `safe` (the agent's safety head and safe-rank
loss).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from scenes.atomic import atomic_path
from scenes.contract import depth_to_mm

NO_LABEL = -1
"""A state no teacher labelled."""


class ReplayMemoryError(MemoryError):
    """The requested capacity does not fit in the available RAM."""


def available_ram_bytes() -> int:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 1 << 62  # unknown: do not refuse


def check_fits_in_ram(capacity: int, frame_shape: tuple[int, int], ram_fraction: float = 0.8) -> None:
    """Raises ReplayMemoryError unless `capacity` frames fit in `ram_fraction` of the available RAM."""
    need = capacity * (frame_shape[0] * frame_shape[1] * 2 + 16)
    available = available_ram_bytes()
    if need > ram_fraction * available:
        raise ReplayMemoryError(
            f"replay capacity {capacity} needs {need / 2**30:.1f} GiB but only {available / 2**30:.1f} GiB "
            f"of RAM is available; lower the capacity (e.g. --replay-capacity "
            f"{int(ram_fraction * available / (need / capacity))})")


@dataclass
class Batch:
    """A sampled batch. A state and its next state share all but n frames, so each sample's frames are
    gathered once, as a window of frames + n, and the two stacks are views of it."""

    window: np.ndarray
    """(B, frames + n, H, W) uint16 mm, oldest first (convert on the device)."""
    actions: np.ndarray
    """(B,) int64."""
    rewards: np.ndarray
    """(B,) float32: the (discounted sum of the n-step) reward."""
    terminals: np.ndarray
    """(B,) float32: 1 where the episode terminated within the return (no bootstrap); truncation stays 0."""
    discounts: np.ndarray | None = None
    """(B,) float32: what the bootstrap is multiplied by, gamma^m (0 after a termination); None = one step."""
    next_offset: np.ndarray | None = None
    """(B,) int64: where the next state starts in the window (m, the steps the return used); None = 1."""
    frames: int = 0
    """Frames per stack (0: the window is frames + 1 long)."""
    weights: np.ndarray | None = None
    """(B,) float32 importance weights of a prioritised batch (None: uniform, all 1)."""
    probs: np.ndarray | None = None
    """(B,) float64 probability each sample had of being drawn (prioritised replay)."""
    slots: np.ndarray | None = None
    """(B,) int64 where each sample sits in its lane, for the priority update."""
    lanes: np.ndarray | None = None
    """(B,) int64 which lane each sample came from."""
    labels: np.ndarray | None = None
    """(B,) int64 the teacher's action in each sample's state (-1 where it gave none); None without a teacher."""
    commands: np.ndarray | None = None
    """(B, 2) float32 the command in force in each sample's state (ObservationContract.command_vector); None
    where the replay stores none."""
    next_commands: np.ndarray | None = None
    """(B, 2) float32 the command in force in the state the return bootstraps from."""
    safe: np.ndarray | None = None
    """(B, actions) bool: per action, whether the teacher found a safe escape after it in each sample's state
    (meaningful where `labels` >= 0); None where the replay stores no verdicts."""

    @property
    def stack(self) -> int:
        return self.frames or self.window.shape[1] - 1

    @property
    def states(self) -> np.ndarray:
        """(B, frames, H, W): the stacks the actions were taken from."""
        return self.window[:, : self.stack]

    @property
    def next_states(self) -> np.ndarray:
        """(B, frames, H, W): the stacks the return bootstraps from."""
        if self.next_offset is None:
            return self.window[:, 1: 1 + self.stack]
        idx = self.next_offset[:, None] + np.arange(self.stack)[None, :]
        return self.window[np.arange(len(idx))[:, None], idx]


class FrameReplay:
    """Circular, frame-deduplicated replay buffer."""

    def __init__(self, capacity: int = 50_000, frame_shape: tuple[int, int] = (128, 160), frames: int = 4,
                 ram_fraction: float = 0.8, alpha: float = 0.0, commands: bool = False, safe_actions: int = 0):
        check_fits_in_ram(capacity, frame_shape, ram_fraction)
        if alpha < 0:
            raise ValueError(f"priority alpha must be >= 0, got {alpha}")
        self.alpha = alpha
        # p^alpha per entry; 0 where no transition starts (not drawable).
        self._priority = np.zeros(capacity, np.float64) if alpha > 0 else None
        self._max_priority = 1.0
        self.capacity, self.frames = capacity, frames
        self._frame = np.zeros((capacity, *frame_shape), np.uint16)
        self._action = np.zeros(capacity, np.int64)
        self._reward = np.zeros(capacity, np.float32)
        self._terminal = np.zeros(capacity, bool)
        self._has_next = np.zeros(capacity, bool)  # entry k starts a stored transition (k+1 is its next)
        self._episode_start = np.zeros(capacity, np.int64)  # absolute index of the episode's first frame
        self._label = np.full(capacity, NO_LABEL, np.int64)  # the teacher's action in the state ending at frame k
        self._command = np.zeros((capacity, 2), np.float32) if commands else None  # in force in that state
        self._safe = np.zeros((capacity, safe_actions), bool) if safe_actions else None  # the teacher's verdicts there
        self._labelled = False
        self.total = 0  # absolute index of the next entry
        self._current_start = -1

    def __len__(self) -> int:
        """Transitions that can be sampled now."""
        return int(self._has_next[: min(self.total, self.capacity)].sum())

    @staticmethod
    def to_mm(frame_m: np.ndarray) -> np.ndarray:
        return depth_to_mm(np.asarray(frame_m))

    def _write(self, frame_m: np.ndarray, label: int, command: np.ndarray | None, safe: np.ndarray | None) -> int:
        k = self.total % self.capacity
        if self._command is not None:
            if command is None:
                raise ValueError("this replay stores the command in force with each frame; none was given")
            self._command[k] = command
        if self._safe is not None:
            # A state without a label has no verdicts either (none is learnt from it).
            self._safe[k] = False if safe is None or label == NO_LABEL else safe
        self._label[k] = label
        self._labelled |= label != NO_LABEL
        # uint16 frames are millimetres already (sent compact by the Ray actors); floats are metres.
        self._frame[k] = frame_m if frame_m.dtype == np.uint16 else self.to_mm(frame_m)
        self._has_next[k] = False
        if self._priority is not None:
            self._priority[k] = 0.0
        self._episode_start[k] = self._current_start
        self.total += 1
        return k

    def add_first(self, frame_m: np.ndarray, label: int = NO_LABEL, command: np.ndarray | None = None,
                  safe: np.ndarray | None = None) -> None:
        """The first frame of an episode (after reset or autoreset); `label` is a teacher's action in the
        state it ends (NO_LABEL: none), `command` the command in force there (a replay made with commands),
        `safe` the teacher's per-action verdicts there (a replay made with safe_actions)."""
        self._current_start = self.total
        self._write(frame_m, label, command, safe)

    def add(self, action: int, reward: float, terminated: bool, next_frame_m: np.ndarray,
            label: int = NO_LABEL, command: np.ndarray | None = None, safe: np.ndarray | None = None) -> None:
        """One step from the last written frame, `label` the teacher's action, `command` the command in
        force and `safe` the teacher's per-action verdicts in the state it leads to. A truncated step is added
        like any other (it bootstraps); only `terminated` stops the bootstrap."""
        if self._current_start < 0:
            raise RuntimeError("FrameReplay.add before add_first: start each episode with its first frame")
        prev = (self.total - 1) % self.capacity
        self._action[prev], self._reward[prev], self._terminal[prev] = action, reward, terminated
        self._write(next_frame_m, label, command, safe)
        self._has_next[prev] = True
        if self._priority is not None:
            self._priority[prev] = self._max_priority ** self.alpha

    _ARRAYS = ("_frame", "_action", "_reward", "_terminal", "_has_next", "_episode_start", "_label", "_command",
               "_safe", "_priority")
    _SCALARS = ("total", "_current_start", "_max_priority", "_labelled")

    def state(self) -> dict[str, np.ndarray]:
        """Everything the lane holds, as arrays, for load_state (saved beside an interrupted run's checkpoint)."""
        arrays = {name: getattr(self, name) for name in self._ARRAYS if getattr(self, name) is not None}
        return {**arrays, **{name: np.asarray(getattr(self, name)) for name in self._SCALARS}}

    def check_state(self, state: dict[str, np.ndarray]) -> None:
        """ValueError unless load_state can take `state`: the same capacity, frame size, commands, safety
        verdicts and priorities as this lane."""
        for name in self._ARRAYS:
            mine = getattr(self, name)
            theirs = state.get(name)
            if (mine is None) != (theirs is None) or (mine is not None and
                                                       (mine.shape, mine.dtype) != (theirs.shape, theirs.dtype)):
                raise ValueError(f"replay field {name.lstrip('_')}: saved "
                                 f"{None if theirs is None else (theirs.shape, str(theirs.dtype))}, this run's "
                                 f"{None if mine is None else (mine.shape, str(mine.dtype))}")

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        """Takes back what state() gave (check_state first)."""
        self.check_state(state)
        for name in self._ARRAYS:
            if getattr(self, name) is not None:
                getattr(self, name)[...] = state[name]
        self.total, self._current_start = int(state["total"]), int(state["_current_start"])
        self._max_priority, self._labelled = float(state["_max_priority"]), bool(state["_labelled"])

    @property
    def priority_mass(self) -> float:
        """Sum of p^alpha (prioritised), else the number of transitions."""
        return float(self._priority.sum()) if self._priority is not None else float(len(self))

    def sample(self, batch_size: int, rng: np.random.Generator, n_step: int = 1, gamma: float = 0.99) -> Batch:
        """A batch of `n_step`-step transitions (discounted by `gamma` within the return): uniform, or by
        priority with alpha > 0 (the batch then carries each sample's probability)."""
        if self._priority is not None:
            cdf = np.cumsum(self._priority[: min(self.total, self.capacity)])
            if cdf.size == 0 or cdf[-1] <= 0:
                raise ValueError("replay is empty")
            slots = np.minimum(np.searchsorted(cdf, rng.uniform(0.0, cdf[-1], batch_size), side="right"),
                               cdf.size - 1)
            batch = self._gather(slots, n_step, gamma)
            batch.probs, batch.slots = self._priority[slots] / cdf[-1], slots
            return batch
        valid = np.flatnonzero(self._has_next[: min(self.total, self.capacity)])
        if valid.size == 0:
            raise ValueError("replay is empty")
        slots = valid[rng.integers(0, valid.size, batch_size)]
        batch = self._gather(slots, n_step, gamma)
        batch.slots = slots
        return batch

    def update_priorities(self, slots: np.ndarray, td_errors: np.ndarray, eps: float = 1e-3) -> None:
        """After an update: each sampled transition's priority becomes |TD error| + eps."""
        if self._priority is None:
            return
        p = np.abs(np.asarray(td_errors, np.float64)) + eps
        self._max_priority = max(self._max_priority, float(p.max()))
        live = self._has_next[slots]  # still the transition that was drawn
        self._priority[slots[live]] = p[live] ** self.alpha

    def _gather(self, slots: np.ndarray, n_step: int, gamma: float) -> Batch:
        # Absolute index of each slot: the most recent write that landed there.
        base = (self.total - 1) // self.capacity * self.capacity
        absolute = base + slots
        absolute[absolute >= self.total] -= self.capacity
        # Stacks must not reach back into frames that were overwritten.
        oldest = max(0, self.total - self.capacity)
        starts = np.maximum(self._episode_start[slots], oldest)
        # Frames absolute-3 .. absolute+n, each clamped to its episode's first frame: the state stack is
        # the first four, the next-state stack the four from the return's end (the same clamp applies).
        offsets = np.arange(-(self.frames - 1), 1 + n_step)
        idx = np.maximum(absolute[:, None] + offsets[None, :], starts[:, None])
        window = self._frame[idx % self.capacity]
        labels = self._label[slots] if self._labelled else None
        safe = self._safe[slots] if self._safe is not None and self._labelled else None
        # The commands in force at each window frame; a state's is its newest frame's.
        commands = None if self._command is None else self._command[idx % self.capacity]
        if n_step == 1:
            return Batch(window=window, actions=self._action[slots], rewards=self._reward[slots],
                         terminals=self._terminal[slots].astype(np.float32), labels=labels, safe=safe,
                         **self._commands_of(commands, np.ones(len(slots), np.int64)))
        # Transition k of the return exists while its entry still holds this episode's next step; it stops
        # after a termination.
        entry = absolute[:, None] + np.arange(n_step)[None, :]
        k_slot = entry % self.capacity
        same = (self._episode_start[k_slot] == self._episode_start[slots][:, None]) & (entry < self.total) & \
            (entry >= oldest) & self._has_next[k_slot]
        same[:, 0] = True
        alive = np.cumprod(same, axis=1).astype(bool)
        term = self._terminal[k_slot] & alive
        use = alive & (np.cumsum(term, axis=1) - term == 0)  # up to and including the first termination
        steps = use.sum(axis=1)
        terminal = (term & use).any(axis=1)
        powers = gamma ** np.arange(n_step, dtype=np.float64)
        rewards = (self._reward[k_slot] * powers[None, :] * use).sum(axis=1).astype(np.float32)
        discounts = np.where(terminal, 0.0, gamma ** steps).astype(np.float32)
        return Batch(window=window, actions=self._action[slots], rewards=rewards,
                     terminals=terminal.astype(np.float32), discounts=discounts, next_offset=steps.astype(np.int64),
                     frames=self.frames, labels=labels, safe=safe, **self._commands_of(commands, steps))

    def _commands_of(self, window_commands: np.ndarray | None, next_offset: np.ndarray) -> dict:
        """Batch's commands and next_commands from the (B, frames + n, 2) commands of the window's frames."""
        if window_commands is None:
            return {}
        rows = np.arange(len(window_commands))
        return {"commands": window_commands[:, self.frames - 1],
                "next_commands": window_commands[rows, next_offset + self.frames - 1]}


class ParallelReplay:
    """One FrameReplay lane per parallel env, so that their episodes never interleave in a lane; a batch
    draws from the lanes in proportion to the transitions (or, prioritised, the priority mass) they hold.
    Capacity is shared equally."""

    def __init__(self, capacity: int, lanes: int, frame_shape: tuple[int, int] = (128, 160), frames: int = 4,
                 alpha: float = 0.0, commands: bool = False, safe_actions: int = 0):
        check_fits_in_ram(capacity, frame_shape)
        self.lanes = [FrameReplay(capacity // lanes, frame_shape, frames, alpha=alpha, commands=commands,
                                  safe_actions=safe_actions) for _ in range(lanes)]
        self.prioritised = alpha > 0

    def __len__(self) -> int:
        return sum(len(lane) for lane in self.lanes)

    def save(self, path: Path, env_steps: int) -> None:
        """Writes every lane to `path` (.npz, atomically), tagged with the run's env step count; it takes a few
        seconds and about 41 kB per stored 128x160 frame."""
        arrays = {f"{i}/{name}": value for i, lane in enumerate(self.lanes) for name, value in lane.state().items()}
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, env_steps=np.asarray(env_steps), lanes=np.asarray(len(self.lanes)), **arrays)

    def load(self, path: Path, env_steps: int) -> None:
        """Takes back what save() wrote at `env_steps`; ValueError (nothing changed) where the file was written
        at another step count, with other lanes or for another replay shape."""
        with np.load(path) as data:
            saved_at, lanes = int(data["env_steps"]), int(data["lanes"])
            if saved_at != env_steps:
                raise ValueError(f"written at env step {saved_at}, the checkpoint is at {env_steps}")
            if lanes != len(self.lanes):
                raise ValueError(f"{lanes} replay lanes saved, this run has {len(self.lanes)}")
            states = [{name.split("/", 1)[1]: data[name] for name in data.files if name.startswith(f"{i}/")}
                      for i in range(lanes)]
        for lane, state in zip(self.lanes, states, strict=True):  # every lane fits before any changes
            lane.check_state(state)
        for lane, state in zip(self.lanes, states, strict=True):
            lane.load_state(state)

    def sample(self, batch_size: int, rng: np.random.Generator, n_step: int = 1, gamma: float = 0.99,
               beta: float = 0.4) -> Batch:
        """A batch drawn from the lanes in proportion to their transitions or priority mass; prioritised, it
        carries importance weights with exponent `beta`."""
        mass = np.array([lane.priority_mass for lane in self.lanes], float)
        if mass.sum() <= 0:
            raise ValueError("replay is empty")
        counts = rng.multinomial(batch_size, mass / mass.sum()) if len(self.lanes) > 1 else [batch_size]
        parts, lane_ids = [], []
        for i, (lane, c) in enumerate(zip(self.lanes, counts, strict=True)):
            if c:
                parts.append(lane.sample(int(c), rng, n_step, gamma))
                lane_ids.append(np.full(int(c), i, np.int64))
        batch = concatenate(parts) if len(parts) > 1 else parts[0]
        batch.lanes = np.concatenate(lane_ids)
        if self.prioritised:
            share = mass[batch.lanes] / mass.sum()  # a sample's probability overall: its lane's share x in-lane
            batch.probs = batch.probs * share
            weights = (len(self) * batch.probs) ** -beta
            batch.weights = (weights / weights.max()).astype(np.float32)
        return batch

    def update_priorities(self, batch: Batch, td_errors: np.ndarray) -> None:
        """Feeds a prioritised batch's TD errors back to the lanes it came from."""
        if not self.prioritised:
            return
        for i, lane in enumerate(self.lanes):
            mine = batch.lanes == i
            if mine.any():
                lane.update_priorities(batch.slots[mine], td_errors[mine])


def concatenate(parts: list[Batch]) -> Batch:
    """One batch of several (from replay lanes): every array field joined."""
    def cat(name: str):
        values = [getattr(b, name) for b in parts]
        if name in _UNLABELLED and any(v is not None for v in values):  # a lane without labels yet has none
            with_shape = next(v for v in values if v is not None)
            values = [np.full((len(b.actions), *with_shape.shape[1:]), _UNLABELLED[name], with_shape.dtype)
                      if v is None else v for b, v in zip(parts, values, strict=True)]
        return None if values[0] is None else np.concatenate(values)

    return Batch(frames=parts[0].frames, **{f.name: cat(f.name) for f in fields(Batch) if f.name != "frames"})


_UNLABELLED = {"labels": NO_LABEL, "safe": False}
"""What a lane that holds no teacher's labels yet contributes to those fields of a joined batch."""
