"""The SAPIEN render device: headless set-up, the exact-depth shader, and a clear error when there is no Vulkan."""

from __future__ import annotations

import os
import tempfile

INSTALL_HINT = (
    "tracktwin renders with SAPIEN through Vulkan and found no usable Vulkan device.\n"
    "On a machine without a GPU it needs Mesa's lavapipe from Mesa 24.3 or newer:\n"
    "  Debian 13:  apt-get install mesa-vulkan-drivers libvulkan1\n"
    "  Debian 12:  echo 'deb http://deb.debian.org/debian bookworm-backports main' \\\n"
    "                > /etc/apt/sources.list.d/bookworm-backports.list\n"
    "              apt-get update && apt-get install -t bookworm-backports mesa-vulkan-drivers libvulkan1\n"
    "  or simply:  bash scripts/setup.sh   (does all of the above)\n"
    "With an NVIDIA GPU, install its driver with Vulkan support (libnvidia-gl)."
)

# 'minimal' is the fastest camera shader; its G-buffer depth linearises to exact metric depth.
DEPTH_SHADER = "minimal"
COLOR_SHADER = "default"


class NoRenderDeviceError(RuntimeError):
    """No Vulkan device SAPIEN can render with; the message says what to install."""

    def __init__(self) -> None:
        super().__init__(INSTALL_HINT)


def prepare_headless() -> None:
    """Vulkan loaders want XDG_RUNTIME_DIR; headless machines often lack it."""
    if not os.environ.get("XDG_RUNTIME_DIR"):
        path = os.path.join(tempfile.gettempdir(), f"tracktwin-xdg-{os.getuid()}")
        os.makedirs(path, mode=0o700, exist_ok=True)
        os.environ["XDG_RUNTIME_DIR"] = path


def new_scene(timestep: float):
    """A fresh sapien.Scene; raises NoRenderDeviceError instead of SAPIEN's bare RuntimeError."""
    prepare_headless()
    import sapien

    sapien.render.set_log_level("off")
    try:
        scene = sapien.Scene()
    except RuntimeError as e:
        if "render" in str(e).lower() or "vulkan" in str(e).lower():
            raise NoRenderDeviceError() from None
        raise
    scene.set_timestep(timestep)
    return scene


def check_render_device() -> str:
    """Creates a throwaway scene to prove rendering works; returns SAPIEN's device summary."""
    new_scene(0.01)
    import sapien

    return sapien.render.get_device_summary()
