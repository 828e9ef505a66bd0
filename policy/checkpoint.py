"""Checkpoints: written atomically, read with clear errors, and loaded as a policy with its observation contract.

A checkpoint holds the agent (networks, optimiser, counters), the training config and the
ObservationContract the policy was trained with. `load_policy` gives the acting network together with
that contract, so evaluation, drive-policy, the gap report and Ray actors all feed the policy exactly
the observation training made (depth range, size, stack, rate, action table).
"""

from __future__ import annotations

import dataclasses
import logging
import pickle
import zipfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import torch

from policy.agent import Agent, agent_config_from_dict
from policy.networks import QEnsemble
from scenes.atomic import atomic_path
from scenes.contract import ObservationContract

log = logging.getLogger(__name__)


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: names the file and what is wrong with it."""


def save_checkpoint(path: Path, state: dict) -> None:
    """torch.save, atomically: a crash never leaves half a checkpoint."""
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """The checkpoint's dictionary; CheckpointError (one line, no torch traceback) when the file is missing,
    truncated or not a tracktwin checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint not found")
    try:
        state = torch.load(path, map_location=map_location, weights_only=False)
    except (RuntimeError, EOFError, OSError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError) as e:
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or not written by torch.save: "
                              f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})") from None
    if not isinstance(state, dict) or "agent" not in state or not {"online", "config"} <= set(state["agent"]):
        raise CheckpointError(f"{path}: not a tracktwin checkpoint (no agent with online weights and config)")
    return state


def contract_of(state: dict, path: str | Path = "checkpoint") -> ObservationContract:
    """The observation contract a checkpoint was trained with (the paper's defaults for checkpoints written
    before contracts were stored)."""
    if "contract" not in state:
        log.info("%s has no observation contract (an older checkpoint): assuming the defaults", path)
        return ObservationContract()
    try:
        return ObservationContract.from_dict(state["contract"])
    except (TypeError, KeyError, ValueError) as e:
        raise CheckpointError(f"{path}: its observation contract does not read ({e})") from None


@dataclass
class TrainedPolicy:
    """A checkpoint's acting network and the observation it expects."""

    agent: Agent
    """The agent, its online network holding the acting weights (acting_weights), in eval mode (noise off)."""
    contract: ObservationContract
    """What training fed it."""
    path: Path
    """Where it came from (an ensemble's first member)."""
    members: tuple[Path, ...] = ()
    """The checkpoints an ensemble averages (load_ensemble); empty for one checkpoint."""


def policies_dir() -> Path:
    """assets/policies, where the shipped policies live."""
    return Path(str(resources.files("assets.policies")))


def shipped_names() -> list[str]:
    """Names of the shipped policies."""
    return sorted(p.stem for p in policies_dir().glob("*.pt"))


def resolve_policy(arg: str | Path) -> Path:
    """A checkpoint path, or the name of a shipped policy; CheckpointError lists the names otherwise."""
    path = Path(arg)
    if path.is_file():
        return path
    shipped = policies_dir() / f"{arg}.pt"
    if shipped.is_file():
        return shipped
    names = ", ".join(shipped_names()) or "none"
    if path.suffix or len(path.parts) > 1:  # it names a file
        raise CheckpointError(f"{path}: checkpoint not found (or give a shipped policy's name: {names})")
    raise CheckpointError(f"{arg}: neither a checkpoint file nor a shipped policy (shipped: {names})")


def load_policy(checkpoint: str | Path, device: torch.device | None = None,
                shield: float | None = None) -> TrainedPolicy:
    """The policy of a checkpoint (or a shipped policy's name), built for its contract (frames, size, actions),
    ready to act; `shield` replaces the shield it was trained with (AgentConfig.shield; None keeps it)."""
    path = resolve_policy(checkpoint)
    state = read_checkpoint(path)
    contract = contract_of(state, path)
    online = acting_weights(state["agent"])
    heads = _n_actions(online, path)
    if heads != len(contract.actions):
        raise CheckpointError(f"{path}: the network has {heads} actions but its contract's table has "
                              f"{len(contract.actions)}")
    # The acting weights go into `online`, so the loaded agent needs no average of its own.
    config = dataclasses.replace(agent_config_from_dict(state["agent"]["config"]), average_decay=0.0)
    if shield is not None:
        if shield > 0 and config.safety_weight == 0:
            raise CheckpointError(f"{path}: a shield needs a safety head, and this policy was trained without "
                                  f"one (twin train --teacher planner --safety-weight W)")
        config = dataclasses.replace(config, shield=shield)
    agent = Agent(config, heads, device=device, frames=contract.frames, image_hw=tuple(contract.size),
                  command_inputs=contract.command_inputs)
    try:
        load_online_weights(agent.online, online)
    except RuntimeError as e:
        raise CheckpointError(f"{path}: its weights do not fit a {contract.frames}-frame "
                              f"{contract.size[0]}x{contract.size[1]} network"
                              f"{' that sees the command' if contract.command else ''} "
                              f"({str(e).splitlines()[0]})") from None
    agent.online.eval()
    return TrainedPolicy(agent, contract, path)


def load_ensemble(checkpoints: list[str | Path], device: torch.device | None = None,
                  shield: float | None = None) -> TrainedPolicy:
    """One policy acting on the mean Q-values of several checkpoints (QEnsemble), e.g. one variant trained
    on several seeds; a single checkpoint is load_policy's. The members must share the observation contract
    and the shield; CheckpointError names the member that does not."""
    policies = [load_policy(c, device, shield) for c in checkpoints]
    if len(policies) == 1:
        return policies[0]
    first = policies[0]
    expected = first.contract.to_dict()
    for p in policies[1:]:
        given = p.contract.to_dict()
        differs = [k for k in expected if given.get(k) != expected[k]]
        if differs:
            raise CheckpointError(f"{p.path}: its observation contract differs from {first.path}'s in "
                                  f"{', '.join(differs)}; an ensemble's members must see the same observation")
        if p.agent.config.shield != first.agent.config.shield:
            raise CheckpointError(f"{p.path}: acts with shield {p.agent.config.shield:g}, {first.path} with "
                                  f"{first.agent.config.shield:g}; give one shield for all (twin eval --shield)")
    agent = first.agent  # its config (shield) and device serve all; only its network is replaced
    agent.online = QEnsemble([p.agent.online for p in policies]).eval()
    return TrainedPolicy(agent, first.contract, first.path, tuple(p.path for p in policies))


def acting_weights(agent_state: dict) -> dict:
    """The weights a checkpoint's greedy policy acts with: the averaged ones where training kept an average
    (AgentConfig.average_decay), else the online ones."""
    return agent_state.get("averaged") or agent_state["online"]


EVAL_ONLY_DROPPED = ("weight_sigma", "bias_sigma", "eps_in", "eps_out")
"""NoisyNet tensors an evaluation-only policy leaves out: acting uses the mean weights (noise off)."""


def load_online_weights(network: torch.nn.Module, weights: dict) -> None:
    """Loads a training checkpoint's online weights, or an evaluation-only file's (cast to the network's
    dtype; the NoisyNet sigmas it left out become zero, so even training mode acts on the mean weights)."""
    own = network.state_dict()
    missing = [k for k in own if k not in weights]
    if any(k.rsplit(".", 1)[-1] not in EVAL_ONLY_DROPPED for k in missing) or set(weights) - set(own):
        network.load_state_dict(weights)  # raises, naming the keys that do not fit
    full = {k: weights[k].to(own[k].dtype) if k in weights else torch.zeros_like(own[k]) for k in own}
    network.load_state_dict(full)


def _n_actions(online_state: dict, path: Path) -> int:
    """The output width of the network's last layer (advantage stream or plain head)."""
    for prefix in ("advantage.2", "q.2"):
        for suffix in ("bias_mu", "bias"):
            key = f"{prefix}.{suffix}"
            if key in online_state:
                return int(online_state[key].shape[0])
    raise CheckpointError(f"{path}: the checkpoint's network has no recognisable Q head")
