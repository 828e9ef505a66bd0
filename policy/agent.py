"""One value-based agent for DQN, DDQN, D3QN and LND3QN, switched by config (not four copies).

Per DESIGN.md: MSE to y = r + gamma * Q_target(s', a*) (y = r at termination), with a* = argmax of the
online net (double) or of the target net (plain DQN); Adam at 1e-4; gamma 0.99; a soft target update
with tau 0.001 after every learning step. LND3QN explores through NoisyNet noise, resampled for every
action and every learning batch; the baselines use epsilon-greedy from 0.1 down to 0.001.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch
from torch.nn import functional as F

from policy.networks import NetworkConfig, QNetwork
from policy.replay import Batch

Algo = Literal["dqn", "ddqn", "d3qn", "lnd3qn"]


@dataclass(frozen=True)
class AgentConfig:
    """Learning hyper-parameters; `preset` fills in what distinguishes the four algorithms."""

    algo: Algo = "lnd3qn"
    """Which algorithm."""
    double: bool = True
    """Double-DQN target (online argmax, target evaluation)."""
    epsilon_greedy: bool = False
    """Epsilon-greedy exploration (the baselines); LND3QN relies on its noisy layers."""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """Network architecture."""
    lr: float = 1e-4
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount."""
    tau: float = 0.001
    """Soft target update factor, every learning step."""
    batch_size: int = 32
    """Learning batch size (the paper gives none; Xie et al. used 8)."""
    epsilon_start: float = 0.1
    """Initial epsilon (baselines)."""
    epsilon_end: float = 0.001
    """Final epsilon (baselines)."""
    epsilon_decay_steps: int = 50_000
    """Steps over which epsilon decays linearly."""
    grad_clip: float = 0.0
    """Gradient norm clip; 0 = none, as in the paper."""
    huber_delta: float = 0.0
    """TD loss: Huber with this delta (the Nature DQN's and Stable-Baselines3's, delta 1), quadratic within it
    and linear beyond, so a crash's large TD error does not dominate a batch; 0 = squared error, as in the paper."""
    n_step: int = 1
    """Rewards summed along the episode before bootstrapping (1 = the paper's one-step target)."""
    target_update_every: int = 0
    """Copy the online weights into the target every this many updates instead of the soft update (0 = soft,
    with tau, as in the paper)."""
    reward_scale: float = 1.0
    """The targets see rewards times this (1 = the paper's rewards)."""
    augment_shift: int = 0
    """Random shift of each sampled stack by up to this many pixels (edge padding, then a random crop, the
    same for a state and its next state: DrQ); 0 = none, as in the paper."""
    priority_alpha: float = 0.0
    """Prioritised replay exponent: transitions drawn with probability |TD error|^alpha (0 = uniform, as in
    the paper; 0.6 is Schaul et al.'s)."""
    priority_beta: float = 0.4
    """Importance-weight exponent at the start of prioritised learning, annealed linearly to 1."""
    priority_beta_updates: int = 50_000
    """Updates over which priority_beta reaches 1."""
    average_decay: float = 0.0
    """The greedy (evaluation, validation, shipped) policy acts with an exponential moving average of the
    online weights, decaying by this per update (0.999 averages about the last 1,000 updates): the greedy
    policy of a single update swings. 0 = the online weights themselves, as in the paper. Exploration
    always acts with the online weights."""
    imitation_weight: float = 0.0
    """Weight of the large-margin imitation loss (DQfD, Hester et al. 2018) on states a teacher labelled
    (TrainConfig.teacher): max_a [Q(s, a) + margin (a != a_T)] - Q(s, a_T). 0 = none, as in the paper."""
    td_weight: float = 1.0
    """Weight of the TD loss. 0 learns from a teacher's labels alone (imitation_weight > 0): behaviour cloning
    on the states the learner itself reaches, DAgger (Ross et al. 2011), which shows what the network and its
    input allow when the learning signal is perfect. 1 = the paper's TD learning."""
    imitation_margin: float = 1.0
    """How far (in Q) the teacher's action must lead every other before the imitation loss is 0; about a
    step's reward at full speed."""
    safety_weight: float = 0.0
    """Weight of a safety head's loss: beside the Q-values the network learns, per action, whether the teacher
    (TrainConfig.teacher) finds a safe escape after it, by binary cross-entropy on the teacher's verdicts in
    the states it labelled. 0 = no safety head, as in the paper."""
    safe_rank_weight: float = 0.0
    """Weight of a ranking loss on the teacher's per-action verdicts (TrainConfig.teacher), in states where it
    found some actions safe and others not: every safe action's Q must lead every unsafe one's by
    imitation_margin, max(0, max_unsafe Q + margin - min_safe Q). The imitation label names one of several
    often near-tied actions; this asks that a second choice be safe too. 0 = none, as in the paper."""
    shield: float = 0.0
    """With a safety head: the policy, exploring and greedy, takes only actions whose predicted probability of
    a safe escape is at least this (where none is, the likeliest); 0 = no shield, the head only shapes the
    features that the Q-values share."""

    @property
    def learns_from_verdicts(self) -> bool:
        """Whether a loss uses the teacher's per-action safety verdicts, so the replay must keep them."""
        return self.safety_weight > 0 or self.safe_rank_weight > 0

    def __post_init__(self) -> None:
        checks = {"lr": self.lr > 0, "gamma": 0 <= self.gamma <= 1, "tau": 0 < self.tau <= 1,
                  "batch_size": self.batch_size >= 1, "epsilon_start": 0 <= self.epsilon_start <= 1,
                  "epsilon_end": 0 <= self.epsilon_end <= 1, "epsilon_decay_steps": self.epsilon_decay_steps >= 1,
                  "grad_clip": self.grad_clip >= 0, "huber_delta": self.huber_delta >= 0, "n_step": self.n_step >= 1,
                  "target_update_every": self.target_update_every >= 0, "reward_scale": self.reward_scale > 0,
                  "augment_shift": self.augment_shift >= 0, "priority_alpha": self.priority_alpha >= 0,
                  "priority_beta": 0 <= self.priority_beta <= 1,
                  "priority_beta_updates": self.priority_beta_updates >= 1,
                  "average_decay": 0 <= self.average_decay < 1, "imitation_weight": self.imitation_weight >= 0,
                  "imitation_margin": self.imitation_margin >= 0,
                  "td_weight": self.td_weight >= 0 and (self.td_weight > 0 or self.imitation_weight > 0),
                  "safety_weight": self.safety_weight >= 0, "safe_rank_weight": self.safe_rank_weight >= 0,
                  "shield": 0 <= self.shield < 1 and (self.shield == 0 or self.safety_weight > 0)}
        bad = [name for name, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"AgentConfig.{bad[0]} is out of range: {getattr(self, bad[0])} (lr > 0, gamma and "
                             f"epsilons in [0, 1], tau in (0, 1], batch_size, epsilon_decay_steps and n_step >= 1, "
                             f"grad_clip, target_update_every, augment_shift, priority_alpha and the imitation's "
                             f"weight and margin >= 0, td_weight >= 0 (> 0 without imitation), safety_weight and "
                             f"safe_rank_weight >= 0, "
                             f"shield in [0, 1) and only with "
                             f"safety_weight > 0, reward_scale > 0, priority_beta in [0, 1], "
                             f"priority_beta_updates >= 1, "
                             f"average_decay in [0, 1))")


PRESETS = ("recommended", "paper")
"""`paper` is exactly the paper; `recommended` is what the ablations support (RECOMMENDED)."""

RECOMMENDED: dict[str, object] = {"tau": 0.01, "leaky_aggregation": False}
"""The recommended preset's deviations from the paper; each is justified by a row of the ablation table
(README, "Training presets", and bench/results/ablations.json):
- tau 0.01 instead of 0.001: with 0.001 the target trails the online net by about 1,000 updates, and in a
  15,000-step run the agent learnt to drive straight into walls (0 % held-out success; 10-45 % with 0.01).
- plain dueling aggregation (V + A - mean A) instead of LeakyReLU(V + A - mean A): the LeakyReLU squashes
  the negative Q-values that collisions produce (the paper's rewards are mostly negative near obstacles),
  and LND3QN with it reached 10 % against 40 % with the plain aggregation at equal budget (tau 0.001). At
  tau 0.01 it is within the noise: 48 % over 2 seeds (`tau0.01`) against 53 % over 3 (`tau0.01_plain`).
`leaky_aggregation` applies only to the dueling algorithms."""


def teacher_agreement(q: torch.Tensor, labels: np.ndarray | None) -> float:
    """The share of labelled samples whose greedy action is the teacher's (nan when none is labelled)."""
    if labels is None or not (labels >= 0).any():
        return float("nan")
    greedy = q.detach().argmax(dim=1).cpu().numpy()
    return float((greedy == labels)[labels >= 0].mean())


def safety_accuracy(safety_logits: torch.Tensor, batch: Batch) -> float:
    """The share of the teacher's per-action verdicts in a batch's labelled states that the safety head gets
    right at even odds (nan when none is labelled)."""
    labelled = batch.labels >= 0
    if not labelled.any():
        return float("nan")
    predicted = (safety_logits.detach() >= 0).cpu().numpy()
    return float((predicted == batch.safe)[labelled].mean())


def shielded(q: np.ndarray, safe_probability: np.ndarray, threshold: float) -> np.ndarray:
    """(N, actions) Q-values whose argmax is the shield's choice: every action with a predicted probability
    of a safe escape below `threshold` (where all are, every one but the likeliest) is moved below the row's
    smallest Q-value, keeping their order among themselves."""
    allowed = safe_probability >= threshold
    none = ~allowed.any(axis=1)
    allowed[none] = safe_probability[none] == safe_probability[none].max(axis=1, keepdims=True)
    spread = q.max(axis=1, keepdims=True) - q.min(axis=1, keepdims=True) + 1.0
    return np.where(allowed, q, q - spread)


def preset(algo: Algo, name: str = "paper", **overrides) -> AgentConfig:
    """The algorithm as the paper has it (what each baseline drops from LND3QN), or with the recommended
    preset's deviations (RECOMMENDED); `overrides` come on top."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    table = {
        "dqn": dict(double=False, epsilon_greedy=True, dueling=False, noisy=False, layer_norm=False),
        "ddqn": dict(double=True, epsilon_greedy=True, dueling=False, noisy=False, layer_norm=False),
        "d3qn": dict(double=True, epsilon_greedy=True, dueling=True, noisy=False, layer_norm=False),
        "lnd3qn": dict(double=True, epsilon_greedy=False, dueling=True, noisy=True, layer_norm=True),
    }
    if algo not in table:
        raise ValueError(f"unknown algorithm {algo!r}; choose one of {sorted(table)}")
    spec = table[algo]
    network = NetworkConfig(dueling=spec["dueling"], noisy=spec["noisy"], layer_norm=spec["layer_norm"],
                            leaky_aggregation=algo == "lnd3qn")
    base = AgentConfig(algo=algo, double=spec["double"], epsilon_greedy=spec["epsilon_greedy"], network=network)
    if name == "recommended":
        base = dataclasses.replace(base, tau=RECOMMENDED["tau"])
        if network.dueling:
            base = dataclasses.replace(base, network=dataclasses.replace(
                network, leaky_aggregation=RECOMMENDED["leaky_aggregation"]))
    return dataclasses.replace(base, **overrides)


def aggregation_network(algo: Algo, aggregation: str) -> NetworkConfig:
    """The algorithm's network with the dueling aggregation `aggregation` ('leaky' or 'plain'), for
    ablations (`twin train --aggregation`)."""
    network = preset(algo).network
    if not network.dueling:
        raise ValueError(f"--aggregation applies to the dueling algorithms (d3qn, lnd3qn), not {algo}")
    return dataclasses.replace(network, leaky_aggregation=aggregation == "leaky")


def variant_label(config: AgentConfig) -> str:
    """The algorithm's name, plus the network settings that differ from its preset (an ablation), e.g.
    'lnd3qn (leaky_aggregation=False)'."""
    paper = preset(config.algo).network
    changed = [f"{f.name}={getattr(config.network, f.name)}" for f in dataclasses.fields(NetworkConfig)
               if getattr(config.network, f.name) != getattr(paper, f.name)]
    return f"{config.algo} ({', '.join(changed)})" if changed else config.algo


def agent_config_from_dict(d: dict) -> AgentConfig:
    """The inverse of dataclasses.asdict for AgentConfig (as stored in checkpoints and config.json)."""
    return AgentConfig(**{**d, "network": NetworkConfig(**d["network"])})


def default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def keep_freed_memory_in_process() -> None:
    """Asks glibc to reuse freed blocks up to 32 MiB instead of returning them to the kernel.

    A learning step allocates tens of 10 MB tensors; by default each comes from a fresh mmap, and the
    page faults that zero it cost more than the arithmetic on these VMs (bench/learner.py). Process-wide;
    a no-op where glibc is absent."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    if not name:
        return
    try:
        libc = ctypes.CDLL(name)
        libc.mallopt(-3, 32 << 20)  # M_MMAP_THRESHOLD: the largest value glibc accepts
        libc.mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD: keep up to 1 GiB of freed heap
    except (OSError, AttributeError):
        pass


class Agent:
    """Online and target networks, the optimiser, acting and learning."""

    def __init__(self, config: AgentConfig, n_actions: int, seed: int = 0, device: torch.device | None = None,
                 frames: int = 4, image_hw: tuple[int, int] = (128, 160), command_inputs: int = 0):
        self.config, self.n_actions = config, n_actions
        self.device = device or default_device()
        torch.manual_seed(seed)
        self.noise_gen = torch.Generator(device=self.device).manual_seed(seed + 1)
        self.rng = np.random.default_rng(seed + 2)
        # Channels-last helps cuDNN; on the CPU it was slower here (4 input channels, LayerNorm copies).
        self.memory_format = torch.channels_last if self.device.type == "cuda" else torch.contiguous_format
        if self.device.type == "cpu":
            keep_freed_memory_in_process()
        def network() -> QNetwork:
            return (QNetwork(n_actions, config.network, frames, image_hw, command_inputs,
                             safety_outputs=config.safety_weight > 0)
                    .to(self.device, memory_format=self.memory_format))

        self.online, self.target = network(), network()
        self.target.train()  # its noise is resampled for each batch too (NoisyNet DQN)
        self.averaged: QNetwork | None = None
        if config.average_decay:
            self.averaged = network()
            self.averaged.eval()
        self.copy_online_weights()
        # Fused Adam (one kernel for all parameters) on CPU and CUDA alike; half the naive update's time
        # was Adam's per-parameter loop.
        self.optimizer = torch.optim.Adam(self.online.parameters(), lr=config.lr, fused=True)
        self.steps = 0  # environment steps taken (for epsilon)
        self.updates = 0
        self.last_q_mean = float("nan")
        self.last_teacher_agreement = float("nan")  # share of a batch's labelled states where argmax Q is the label
        self.last_safety_accuracy = float("nan")  # share of a batch's verdicts the safety head got right
        self.last_td_errors: np.ndarray | None = None

    # --- acting -----------------------------------------------------------------------------------
    def priority_beta(self) -> float:
        """The importance-weight exponent now: priority_beta annealed linearly to 1."""
        b0 = self.config.priority_beta
        return min(1.0, b0 + (1.0 - b0) * self.updates / self.config.priority_beta_updates)

    def epsilon(self) -> float:
        if not self.config.epsilon_greedy:
            return 0.0
        c = self.config
        frac = min(1.0, self.steps / max(1, c.epsilon_decay_steps))
        return c.epsilon_start + frac * (c.epsilon_end - c.epsilon_start)

    def _to_tensor(self, states: np.ndarray) -> torch.Tensor:
        """uint16 mm (replay) or float metres (env) -> float32 metres on the device."""
        t = torch.from_numpy(np.ascontiguousarray(states)).to(self.device)
        t = t.float().mul_(1e-3) if t.dtype != torch.float32 else t
        return t.contiguous(memory_format=self.memory_format)

    def _commands(self, commands: np.ndarray | None) -> torch.Tensor | None:
        """(N, 2) commands in force (ObservationContract.command_vector) on the device; None if not given."""
        return None if commands is None else torch.from_numpy(np.asarray(commands, np.float32)).to(self.device)

    def q_values(self, obs: np.ndarray, explore: bool = False, commands: np.ndarray | None = None) -> np.ndarray:
        """(N, actions) Q-values of (N, frames, H, W) observations (and their (N, 2) commands in force, for a
        policy that sees them); noise only when exploring. With a shield (AgentConfig.shield), the actions it
        refuses are moved below the others (`shielded`), so the argmax is always the policy's action
        (`greedy_decisions` gives the network's own Q-values beside it)."""
        q, safe = self._forward(obs, explore, commands)
        return q if safe is None else shielded(q, safe, self.config.shield)

    def greedy_decisions(self, obs: np.ndarray, commands: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(actions (N,), Q-values (N, actions)) of the deterministic policy from one forward pass: the actions
        it takes (its shield included) beside the network's own Q-values, which a shield does not shift."""
        ranking, q = self.ranked_values(obs, commands)
        return ranking.argmax(axis=1), q

    def ranked_values(self, obs: np.ndarray, commands: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(the deterministic policy's ranking: its Q-values with its shield applied, the network's own Q-values),
        both (N, actions), from one forward pass; another filter (a planner shield) ranks by the first."""
        q, safe = self._forward(obs, False, commands)
        return (q if safe is None else shielded(q, safe, self.config.shield)), q

    @torch.no_grad()
    def _forward(self, obs: np.ndarray, explore: bool,
                 commands: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """The network's Q-values and, where a shield is on, its safety head's probabilities."""
        noisy = explore and self.config.network.noisy
        net = self.online if explore or self.averaged is None else self.averaged
        net.train(noisy)
        if noisy:
            net.reset_noise(self.noise_gen)
        if not self.config.shield:
            return net(self._to_tensor(obs), self._commands(commands)).float().cpu().numpy(), None
        q, safety = net(self._to_tensor(obs), self._commands(commands), with_safety=True)
        return q.float().cpu().numpy(), torch.sigmoid(safety).float().cpu().numpy()

    def act_batch(self, obs: np.ndarray, explore: bool = True, commands: np.ndarray | None = None) -> np.ndarray:
        """Actions for (N, frames, H, W) observations, one per parallel env; explore=False is the
        deterministic evaluation policy. One noise sample serves the whole batch (a step of all envs)."""
        actions = self.q_values(obs, explore, commands).argmax(axis=1)
        if explore:
            self.steps += len(actions)
            if self.config.epsilon_greedy:
                explore_now = self.rng.random(len(actions)) < self.epsilon()
                actions[explore_now] = self.rng.integers(0, self.n_actions, int(explore_now.sum()))
        return actions

    def act(self, obs: np.ndarray, explore: bool = True, command: np.ndarray | None = None) -> int:
        """Action for one (frames, H, W) observation (and its (2,) command in force, for a policy that sees it)."""
        return int(self.act_batch(obs[None], explore, None if command is None else np.asarray(command)[None])[0])

    # --- learning ---------------------------------------------------------------------------------
    def targets(self, batch: Batch, window: torch.Tensor | None = None) -> torch.Tensor:
        """y = r + gamma (1 - terminal) Q_target(s', a*) (n-step: the batch's summed reward and discount);
        `window` is batch.window already on the device."""
        c = self.config
        window = self._to_tensor(batch.window) if window is None else window
        frames = batch.stack
        if batch.next_offset is None:
            next_window = window[:, 1: 1 + frames]
        else:
            offset = torch.from_numpy(batch.next_offset).to(self.device)
            idx = offset[:, None] + torch.arange(frames, device=self.device)[None, :]
            next_window = window[torch.arange(len(idx), device=self.device)[:, None], idx]
        with torch.no_grad():
            next_states = self.online.normalise(next_window)  # parameter-free: serves both networks
            next_commands = self._commands(batch.next_commands)
            q_next_target = self.target.forward_normalised(next_states, next_commands)
            if c.double:
                a_star = self.online.forward_normalised(next_states, next_commands).argmax(dim=1, keepdim=True)
            else:
                a_star = q_next_target.argmax(dim=1, keepdim=True)
            bootstrap = q_next_target.gather(1, a_star).squeeze(1)
        rewards = torch.from_numpy(batch.rewards).to(self.device) * c.reward_scale
        if batch.discounts is None:
            discounts = c.gamma * (1.0 - torch.from_numpy(batch.terminals).to(self.device))
        else:
            discounts = torch.from_numpy(batch.discounts).to(self.device)
        return rewards + discounts * bootstrap

    def td_loss(self, q_taken: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Per-sample TD loss: squared error, or Huber with AgentConfig.huber_delta."""
        if self.config.huber_delta > 0:
            return F.huber_loss(q_taken, y, reduction="none", delta=self.config.huber_delta)
        return (q_taken - y) ** 2

    def update(self, batch: Batch) -> float:
        """One learning step on `batch`; returns the loss."""
        self.online.train()
        if self.config.network.noisy:
            self.online.reset_noise(self.noise_gen)
            self.target.reset_noise(self.noise_gen)
        window = self._to_tensor(batch.window)
        if self.config.augment_shift:
            window = self.shifted(window)
        # One bfloat16 region for all three passes, so each online weight is cast once. The pass that
        # needs gradients goes first: the casts it caches carry them (see QNetwork.mixed_precision).
        learns_safety = self.config.safety_weight > 0 and batch.safe is not None
        with self.online.mixed_precision(self.device, len(batch.actions)):
            q = self.online(window[:, : batch.stack], self._commands(batch.commands), with_safety=learns_safety)
            q, safety_logits = q if learns_safety else (q, None)
            y = self.targets(batch, window)
        q_taken = q.gather(1, torch.from_numpy(batch.actions).to(self.device)[:, None]).squeeze(1)
        loss = self.config.td_weight * self.td_loss(q_taken, y)
        if batch.weights is None:
            loss = loss.mean()
            self.last_td_errors = None
        else:  # prioritised: importance weights undo the sampling bias
            loss = (torch.from_numpy(batch.weights).to(self.device) * loss).mean()
            self.last_td_errors = (y - q_taken).detach().float().cpu().numpy()  # the priorities' new values
        self.last_teacher_agreement = teacher_agreement(q, batch.labels)
        if self.config.imitation_weight > 0 and batch.labels is not None:
            loss = loss + self.config.imitation_weight * self.imitation_loss(q, batch.labels)
        if self.config.safe_rank_weight > 0 and batch.safe is not None:
            loss = loss + self.config.safe_rank_weight * self.safe_rank_loss(q, batch.safe)
        self.last_safety_accuracy = float("nan")
        if safety_logits is not None:
            loss = loss + self.config.safety_weight * self.safety_loss(safety_logits, batch)
            self.last_safety_accuracy = safety_accuracy(safety_logits, batch)
        self.last_q_mean = float(q_taken.detach().mean())  # for the learning curves
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.online.parameters(), self.config.grad_clip, foreach=True)
        self.optimizer.step()
        self.updates += 1
        if self.config.target_update_every:
            if self.updates % self.config.target_update_every == 0:
                self.target.load_state_dict(self.online.state_dict())
        else:
            self.soft_update()
        if self.averaged is not None:
            self._move_towards_online(self.averaged, 1.0 - self.config.average_decay)
        return float(loss.item())

    def imitation_loss(self, q: torch.Tensor, labels: np.ndarray) -> torch.Tensor:
        """DQfD's large-margin loss, averaged over the whole batch (unlabelled samples count 0):
        max_a [Q(s, a) + margin (a != label)] - Q(s, label)."""
        labelled = torch.from_numpy(labels >= 0).to(self.device)
        if not bool(labelled.any()):
            return q.new_zeros(())
        target = torch.from_numpy(np.maximum(labels, 0)).to(self.device)
        margins = torch.full_like(q, self.config.imitation_margin)
        margins.scatter_(1, target[:, None], 0.0)
        gap = (q + margins).max(dim=1).values - q.gather(1, target[:, None]).squeeze(1)
        return (gap * labelled).mean()

    def safe_rank_loss(self, q: torch.Tensor, safe: np.ndarray) -> torch.Tensor:
        """max(0, max_unsafe Q + margin - min_safe Q), averaged over the whole batch; states whose actions the
        teacher found all safe, all unsafe or did not judge count 0."""
        safe_t = torch.from_numpy(safe).to(self.device)
        mixed = safe_t.any(dim=1) & ~safe_t.all(dim=1)
        if not bool(mixed.any()):
            return q.new_zeros(())
        best_unsafe = q.masked_fill(safe_t, float("-inf")).max(dim=1).values
        worst_safe = q.masked_fill(~safe_t, float("inf")).min(dim=1).values
        gap = torch.where(mixed, best_unsafe + self.config.imitation_margin - worst_safe, 0.0)
        return gap.clamp(min=0.0).mean()

    def safety_loss(self, safety_logits: torch.Tensor, batch: Batch) -> torch.Tensor:
        """Binary cross-entropy of the safety head against the teacher's verdicts, averaged over actions and
        the whole batch (unlabelled samples count 0, as in imitation_loss)."""
        labelled = torch.from_numpy(batch.labels >= 0).to(self.device)
        target = torch.from_numpy(batch.safe).to(self.device, torch.float32)
        per_sample = F.binary_cross_entropy_with_logits(safety_logits, target, reduction="none").mean(dim=1)
        return (per_sample * labelled).mean()

    def shifted(self, window: torch.Tensor) -> torch.Tensor:
        """Each sample's frames moved by one random (dy, dx) within +-augment_shift pixels, edges repeated."""
        pad = self.config.augment_shift
        b, f, h, w = window.shape
        padded = F.pad(window, (pad, pad, pad, pad), mode="replicate")
        shifts = torch.randint(0, 2 * pad + 1, (b, 2), generator=self.noise_gen, device=self.device)
        rows = (shifts[:, 0, None] + torch.arange(h, device=self.device)[None, :])  # (B, H)
        cols = (shifts[:, 1, None] + torch.arange(w, device=self.device)[None, :])  # (B, W)
        bi = torch.arange(b, device=self.device)[:, None, None, None]
        fi = torch.arange(f, device=self.device)[None, :, None, None]
        return padded[bi, fi, rows[:, None, :, None], cols[:, None, None, :]]

    @torch.no_grad()
    def soft_update(self) -> None:
        self._move_towards_online(self.target, self.config.tau)

    @torch.no_grad()
    def _move_towards_online(self, net: QNetwork, fraction: float) -> None:
        """net's parameters moved `fraction` of the way to the online ones (the soft target, the average)."""
        torch._foreach_lerp_(list(net.parameters()), list(self.online.parameters()), fraction)

    # --- checkpoints ------------------------------------------------------------------------------
    def copy_online_weights(self) -> None:
        """Target (and averaged) weights set to the online ones, as at the start of training."""
        for copy in (self.target, self.averaged):
            if copy is not None:
                copy.load_state_dict(self.online.state_dict())

    def state_dict(self) -> dict:
        state = {"online": self.online.state_dict(), "target": self.target.state_dict(),
                 "optimizer": self.optimizer.state_dict(), "steps": self.steps, "updates": self.updates,
                 "noise_gen": self.noise_gen.get_state(), "rng": self.rng.bit_generator.state,
                 "config": dataclasses.asdict(self.config)}
        if self.averaged is not None:
            state["averaged"] = self.averaged.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        if self.averaged is not None:
            self.averaged.load_state_dict(state.get("averaged", state["online"]))
        self.optimizer.load_state_dict(state["optimizer"])
        self.steps, self.updates = int(state["steps"]), int(state["updates"])
        self.noise_gen.set_state(state["noise_gen"])
        self.rng.bit_generator.state = state["rng"]
