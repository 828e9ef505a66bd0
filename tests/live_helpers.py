"""Helpers for the live tests: private DDS domains, processes of `twin` and of the stock rclpy peer."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from real.discovery import SAFE_DOMAIN_MAX

TESTS = Path(__file__).parent
PEER = TESTS / "peers" / "rclpy_peer.py"


def domain() -> int:
    """A DDS domain of this test alone, 1 to 101: the ports of a higher one lie in the kernel's ephemeral
    range, where any outgoing socket can take them first. Tests run one at a time in a process; under
    pytest-xdist each worker draws from its own residue class, so two workers never share a domain."""
    domain.n = getattr(domain, "n", 0) + 1
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    workers = max(int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")), worker + 1)
    return 1 + worker + workers * ((os.getpid() * 7 + domain.n) % (SAFE_DOMAIN_MAX // workers))


def wait_until(predicate, timeout_s: float = 15.0, step_s: float = 0.05) -> bool:
    end = time.time() + timeout_s
    while time.time() < end:
        if predicate():
            return True
        time.sleep(step_s)
    return False


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]),
            "PYTHONUNBUFFERED": "1"}


def twin(*args) -> subprocess.Popen:
    """`twin ARGS` in its own process (stdout and stderr captured)."""
    return subprocess.Popen([sys.executable, "-m", "twin.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env())


def finish(proc: subprocess.Popen, timeout_s: float = 180) -> tuple[int, str, str]:
    """(returncode, stdout, stderr) once it ends (killed after timeout_s)."""
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return proc.returncode, out, err


class Peer:
    """The stock rclpy node (tests/peers/rclpy_peer.py) in its own process; .result() is what it saw."""

    def __init__(self, mode: str, domain_id: int, out: Path, *args):
        self.out = out
        self.proc = subprocess.Popen([sys.executable, str(PEER), mode, "--domain", str(domain_id), "--out", str(out),
                                      *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=_env())
        line = self.proc.stdout.readline()
        if line.strip() != "ready":
            raise RuntimeError(f"the rclpy peer did not start: {line}{self.proc.stderr.read()}")

    def result(self, timeout_s: float = 120) -> dict:
        code, _, err = finish(self.proc, timeout_s)
        assert code == 0, f"rclpy peer failed ({code}): {err}"
        return json.loads(self.out.read_text())

    def stop(self) -> None:
        """End it now, for a peer that only has to be there (what it saw is not read)."""
        self.proc.terminate()
        finish(self.proc, 30)
