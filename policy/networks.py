"""The LND3QN network and its baselines' networks, after Ejaz et al. (2021) as summarised in DESIGN.md.

Input: (B, 4, 128, 160) depth in metres, normalised by `normalise` (a parameter-free LayerNorm, or a
division by max_depth without one). Trunk: conv1 32@10x14/8 -> 16x20, [LN] ReLU,
conv2 64@4x4/2 -> 8x10, [LN] ReLU, conv3 64@3x3/1 -> 8x10, ReLU, flatten 5120. Gradients flowing back
into the trunk are scaled by `conv_grad_scale` (1/2). Head: dueling (value 512 -> 1, advantage 512 -> N,
Q = V + A - mean A, through a LeakyReLU for LND3QN) or a plain 512 -> N head; fully connected layers
are NoisyLinear (factorised Gaussian) for LND3QN. With `safety_outputs`, a plain head (SAFETY_HIDDEN -> N)
on the same features gives, per action, the logit of a teacher finding a safe escape after it (the shield's
head, AgentConfig.safety_weight); its gradients shape the shared trunk too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F

from scenes.contract import D435_MAX_DEPTH_M

SAFETY_HIDDEN = 128
"""Width of the safety head's hidden layer: it learns one verdict per action, not values."""


@dataclass(frozen=True)
class NetworkConfig:
    """What distinguishes the four networks; the algorithm presets live in policy.agent."""

    dueling: bool = True
    """Separate value and advantage streams."""
    noisy: bool = True
    """NoisyLinear fully connected layers (exploration without epsilon)."""
    layer_norm: bool = True
    """Layer normalisation on the input and after conv1 and conv2."""
    leaky_aggregation: bool = True
    """Q = LeakyReLU(V + A - mean A) rather than the plain sum."""
    hidden: int = 512
    """Width of the fully connected layers."""
    sigma0: float = 0.4
    """NoisyLinear initial sigma = sigma0 / sqrt(fan_in)."""
    conv_grad_scale: float = 0.5
    """Factor on the gradients entering the convolutional trunk."""
    max_depth: float = D435_MAX_DEPTH_M
    """Input depths are divided by this (metres to [0, 1]); training sets it to its contract's range."""
    bfloat16: bool = True
    """Mixed precision for batches of two or more where the device has native bfloat16 arithmetic
    (AVX512-BF16, AMX, CUDA): the convolutions and the wide hidden layers compute in bfloat16;
    weights, gradients, the output layers (so the Q-values) and the loss stay float32. About 1.7x
    faster updates on this CPU."""


def _scale_noise(size: int, generator: torch.Generator | None, device) -> torch.Tensor:
    x = torch.randn(size, generator=generator, device=device)
    return x.sign() * x.abs().sqrt()


class NoisyLinear(nn.Module):
    """Factorised Gaussian NoisyNet layer (Fortunato et al. 2018).

    W = mu_W + sigma_W * (f(eps_out) f(eps_in)^T), b = mu_b + sigma_b * f(eps_out), f(x) = sgn(x) sqrt|x|.
    The noise lives in buffers, not parameters. W is never built: y = x mu_W^T + ((x * eps_in) sigma_W^T)
    * eps_out + b. Building W costs three passes over a 5120 x 512 matrix forward and more backward,
    which on these memory-bound CPUs is slower than the extra matrix product (bench/learner.py).
    Noise is on in training mode, off in eval mode.
    """

    def __init__(self, in_features: int, out_features: int, sigma0: float = 0.4):
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        bound = 1.0 / math.sqrt(in_features)
        self.weight_mu = nn.Parameter(torch.empty(out_features, in_features).uniform_(-bound, bound))
        self.weight_sigma = nn.Parameter(torch.full((out_features, in_features), sigma0 * bound))
        self.bias_mu = nn.Parameter(torch.empty(out_features).uniform_(-bound, bound))
        self.bias_sigma = nn.Parameter(torch.full((out_features,), sigma0 * bound))
        self.register_buffer("eps_in", torch.zeros(in_features))
        self.register_buffer("eps_out", torch.zeros(out_features))
        self.reset_noise()

    def reset_noise(self, generator: torch.Generator | None = None) -> None:
        self.eps_in.copy_(_scale_noise(self.in_features, generator, self.eps_in.device))
        self.eps_out.copy_(_scale_noise(self.out_features, generator, self.eps_out.device))

    def weight_noise(self) -> torch.Tensor:
        """The current weight perturbation sigma_W * eps_out eps_in^T (rank one by construction)."""
        return self.weight_sigma * torch.outer(self.eps_out, self.eps_in)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training:
            return F.linear(x, self.weight_mu, self.bias_mu)
        bias = self.bias_mu + self.bias_sigma * self.eps_out
        return F.linear(x, self.weight_mu, bias) + F.linear(x * self.eps_in, self.weight_sigma) * self.eps_out


class _GradScale(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: torch.Tensor, scale: float) -> torch.Tensor:
        ctx.scale = scale
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        return grad * ctx.scale, None


def grad_scale(x: torch.Tensor, scale: float) -> torch.Tensor:
    """Identity forward; multiplies the gradient by `scale` backward."""
    return _GradScale.apply(x, scale)


def native_bfloat16(device: torch.device) -> bool:
    """Whether `device` computes bfloat16 natively (emulated bfloat16 would be slower than float32)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return (device.type == "cpu" and torch.backends.mkldnn.is_available()
            and torch.ops.mkldnn._is_mkldnn_bf16_supported())


def _same_padding(size: tuple[int, int], kernel: tuple[int, int], stride: int) -> tuple[int, int]:
    """(rows, cols) padding per side so that out = ceil(in / stride), as TensorFlow's 'same'. The
    paper's sizes need the same padding on both sides, so the convolution pads by itself (no copy)."""
    pads = []
    for n, k in zip(size, kernel, strict=True):
        total = max((math.ceil(n / stride) - 1) * stride + k - n, 0)
        if total % 2:
            raise ValueError(f"input size {size} needs asymmetric 'same' padding for kernel {kernel}, "
                             f"stride {stride}; use an even image size")
        pads.append(total // 2)
    return pads[0], pads[1]


class QNetwork(nn.Module):
    """Depth stack (and, with `command_inputs`, the command in force) in, one Q-value per action out (and,
    with `safety_outputs`, one safety logit per action)."""

    def __init__(self, n_actions: int, config: NetworkConfig | None = None, frames: int = 4,
                 image_hw: tuple[int, int] = (128, 160), command_inputs: int = 0, safety_outputs: bool = False):
        super().__init__()
        self.config = cfg = config or NetworkConfig()
        h, w = image_hw
        h1, w1 = math.ceil(h / 8), math.ceil(w / 8)
        h2, w2 = math.ceil(h1 / 2), math.ceil(w1 / 2)
        self.conv1 = nn.Conv2d(frames, 32, (10, 14), stride=8, padding=_same_padding((h, w), (10, 14), 8))
        self.conv2 = nn.Conv2d(32, 64, 4, stride=2, padding=_same_padding((h1, w1), (4, 4), 2))
        self.conv3 = nn.Conv2d(64, 64, 3, stride=1, padding=1)
        # The input normalisation has no learned affine: nothing upstream of conv1 learns, so backward never
        # computes conv1's input gradient, and the online and target nets can share one normalised input.
        # LayerNorm is scale-invariant, LN(x / d; eps) = LN(x; eps d^2), which spares the division.
        self.ln_in = (nn.LayerNorm([frames, h, w], eps=1e-5 * cfg.max_depth ** 2, elementwise_affine=False)
                      if cfg.layer_norm else None)
        # After conv1 and conv2: LayerNorm with a learned affine that starts as the identity.
        self.ln1 = nn.LayerNorm([32, h1, w1]) if cfg.layer_norm else nn.Identity()
        self.ln2 = nn.LayerNorm([64, h2, w2]) if cfg.layer_norm else nn.Identity()
        self.features = 64 * h2 * w2
        self.command_inputs = command_inputs  # joined to the depth features, before each head's hidden layer
        joined = self.features + command_inputs

        def linear(i: int, o: int) -> nn.Module:
            return NoisyLinear(i, o, cfg.sigma0) if cfg.noisy else nn.Linear(i, o)

        if cfg.dueling:
            self.value = nn.Sequential(linear(joined, cfg.hidden), nn.ReLU(), linear(cfg.hidden, 1))
            self.advantage = nn.Sequential(linear(joined, cfg.hidden), nn.ReLU(), linear(cfg.hidden, n_actions))
        else:
            self.q = nn.Sequential(linear(joined, cfg.hidden), nn.ReLU(), linear(cfg.hidden, n_actions))
        # Not noisy: the shield must give the same verdict whenever it sees the same state.
        self.safety = (nn.Sequential(nn.Linear(joined, SAFETY_HIDDEN), nn.ReLU(), nn.Linear(SAFETY_HIDDEN, n_actions))
                       if safety_outputs else None)
        self.n_actions = n_actions

    def normalise(self, depth: torch.Tensor) -> torch.Tensor:
        """Depth stacks in metres to the trunk's input. Parameter-free, so any two networks of one config
        agree on it."""
        return self.ln_in(depth) if self.ln_in is not None else depth / self.config.max_depth

    def mixed_precision(self, device: torch.device, rows: int) -> torch.autocast:
        """The bfloat16 region of `forward_normalised` for batches of `rows`. Opening it around several
        passes makes autocast cast each weight once for all of them; the first pass to use a weight must
        be the one that needs its gradient, since the cached cast carries the autograd history of that
        pass. Off for a single row: casting the wide layers' weights then costs more than bfloat16
        saves (2.8 against 2.3 ms per pass here; from 2 rows on bfloat16 is ahead)."""
        return torch.autocast(device.type, torch.bfloat16,
                              enabled=self.config.bfloat16 and native_bfloat16(device) and rows > 1)

    def trunk(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised input to the 5120 features."""
        x = F.relu(self.ln1(self.conv1(x)))
        x = F.relu(self.ln2(self.conv2(x)))
        x = F.relu(self.conv3(x))
        return x.flatten(1)

    def forward(self, depth: torch.Tensor, command: torch.Tensor | None = None,
                with_safety: bool = False) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Q-values of depth stacks in metres ((N, command_inputs) commands too, when the network takes them);
        with `with_safety`, (Q-values, safety logits)."""
        return self.forward_normalised(self.normalise(depth), command, with_safety)

    def forward_normalised(self, x: torch.Tensor, command: torch.Tensor | None = None,
                           with_safety: bool = False) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """Q-values (and, with `with_safety`, safety logits) of an input that `normalise` made."""
        if (command is None) != (self.command_inputs == 0):
            raise ValueError(f"this Q-network takes {self.command_inputs} command inputs, "
                             f"given {'none' if command is None else command.shape[-1]}")
        if with_safety and self.safety is None:
            raise ValueError("this Q-network has no safety head")
        streams = [self.value, self.advantage] if self.config.dueling else [self.q]
        if with_safety:
            streams = [*streams, self.safety]
        with self.mixed_precision(x.device, len(x)):
            features = grad_scale(self.trunk(x), self.config.conv_grad_scale)
            if command is not None:
                features = torch.cat([features, command.to(features.dtype)], dim=1)
            hidden = [stream[:-1](features) for stream in streams]
        # Output layers in float32: Q-values near 100 need finer steps than bfloat16's 0.4 %.
        with torch.autocast(x.device.type, enabled=False):
            outputs = [stream[-1](h.float()) for stream, h in zip(streams, hidden, strict=True)]
        safety = outputs.pop() if with_safety else None
        if not self.config.dueling:
            q = outputs[0]
        else:
            v, a = outputs
            q = v + a - a.mean(dim=1, keepdim=True)
            q = F.leaky_relu(q) if self.config.leaky_aggregation else q
        return (q, safety) if with_safety else q

    def noisy_layers(self) -> list[NoisyLinear]:
        return [m for m in self.modules() if isinstance(m, NoisyLinear)]

    def reset_noise(self, generator: torch.Generator | None = None) -> None:
        for layer in self.noisy_layers():
            layer.reset_noise(generator)


class QEnsemble(nn.Module):
    """Acts with the mean of several trained Q-networks' outputs (Q-values and, where they have one, safety
    logits): members trained on other seeds err on different unseen states, and the mean keeps what they
    agree on. Acting only; nothing here learns. The members must share frames, size, actions and inputs."""

    def __init__(self, members: list[QNetwork]):
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one Q-network")
        self.members = nn.ModuleList(members)
        first = members[0]
        self.config, self.command_inputs, self.n_actions = first.config, first.command_inputs, first.n_actions

    def forward(self, depth: torch.Tensor, command: torch.Tensor | None = None,
                with_safety: bool = False) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        outputs = [member(depth, command, with_safety) for member in self.members]
        if not with_safety:
            return torch.stack(outputs).mean(dim=0)
        return (torch.stack([q for q, _ in outputs]).mean(dim=0),
                torch.stack([s for _, s in outputs]).mean(dim=0))

    def reset_noise(self, generator: torch.Generator | None = None) -> None:
        for member in self.members:
            member.reset_noise(generator)
