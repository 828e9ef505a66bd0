"""What a run was made with: library versions and the git commit (versions.json in every run folder)."""

from __future__ import annotations

import contextlib
import platform
import subprocess
from pathlib import Path


def library_versions() -> dict:
    """Python, torch, numpy, SAPIEN and Gymnasium versions and the repository's commit."""
    import gymnasium
    import numpy as np
    import sapien
    import torch

    commit = ""
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                                cwd=Path(__file__).resolve().parent.parent).stdout.strip()
    return {"python": platform.python_version(), "torch": torch.__version__, "numpy": np.__version__,
            "sapien": sapien.__version__, "gymnasium": gymnasium.__version__, "git_commit": commit}
