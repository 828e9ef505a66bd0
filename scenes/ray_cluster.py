"""Connecting to Ray: a cluster address (`auto`, `ray://host:10001`) or `local` for a Ray on this machine.

Ray is an optional extra (`pip install tracktwin[ray]`); the Ray modules (this one, scenes.ray_generate,
policy.sweep) are the only ones that import it, and only when a command asks for Ray.
"""

from __future__ import annotations


class RayUnavailableError(ImportError):
    """Ray is not installed."""


def connect(address: str, num_cpus: int | None = None):
    """The ray module, initialised once for `address` ('local' starts one here)."""
    try:
        import ray
    except ImportError:
        raise RayUnavailableError("this needs Ray: pip install 'tracktwin[ray]' (the README's set-up installs it)") \
            from None
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, configure_logging=False)
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
    return ray
