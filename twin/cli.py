"""The `twin` command line: each package contributes its subcommands through add_commands()."""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import io
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

import policy.commands
import real.commands
import real.validation_commands
import scenes.commands
import twin.commands
from scenes.spec import SceneSpecError
from twin import interrupts
from twin.rendering import NoRenderDeviceError

# The CLI sits on top of every package (DESIGN.md's "and the CLI on top"); it lives in twin/ only
# because the console script is called twin.
COMMAND_MODULES = (twin.commands, scenes.commands, policy.commands, real.commands, real.validation_commands)


class Parser(argparse.ArgumentParser):
    """argparse that reports bad input in one line naming the command, exit 2 (subcommands inherit it)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (`{self.prog} --help` explains)\n")


def build_parser() -> argparse.ArgumentParser:
    """The `twin` parser with every package's commands."""
    parser = Parser(
        prog="twin",
        description="tracktwin: a SAPIEN digital twin of a tracked robot with a RealSense-style depth camera.",
        epilog="Start with `twin demo`, then `twin scenes list` and `twin drive SCENE`. "
               "`twin COMMAND --help` explains each command.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    groups: dict[str, argparse._SubParsersAction] = {}
    for module in COMMAND_MODULES:
        groups |= module.add_commands(sub) or {}
    # Commands of a higher package that belong in a lower package's group (real's `scenes from-scan`).
    real.validation_commands.add_scene_commands(groups["scenes"])
    real.validation_commands.add_recording_options(sub.choices["eval"])  # `twin eval --recording`
    return parser


DASHED_VALUE_OPTIONS = ("--world-up", "--initial-pose", "--clock-offset")
"""Options whose values may start with '-' (-y, -3,0,0, -0.02): argparse would take such a value for an
option, so `--world-up -y` is read as `--world-up=-y`."""


def join_dashed_values(argv: Sequence[str]) -> list[str]:
    out: list[str] = []
    tokens = list(argv)
    i = 0
    while i < len(tokens):
        if tokens[i] in DASHED_VALUE_OPTIONS and i + 1 < len(tokens) and tokens[i + 1].startswith("-") \
                and not tokens[i + 1].startswith("--"):
            out.append(f"{tokens[i]}={tokens[i + 1]}")
            i += 2
        else:
            out.append(tokens[i])
            i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    # A crash inside SAPIEN, lavapipe, OpenCV or torch then prints the Python stack that led to it.
    with contextlib.suppress(io.UnsupportedOperation, ValueError, AttributeError):  # stderr without a file
        faulthandler.enable()
    interrupts.install()
    args = build_parser().parse_args(join_dashed_values(sys.argv[1:] if argv is None else argv))
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        leave_interrupted()
    except Exception as e:
        # A Ctrl-C that landed inside native start-up code comes out as another exception (`import sapien`
        # turns it into "ImportError: initialization failed"): it is still the user's interrupt.
        if interrupts.requested():
            leave_interrupted()
        if isinstance(e, NoRenderDeviceError):
            print(f"twin: {e}", file=sys.stderr)
            sys.stdout.flush()
            sys.stderr.flush()
            # SAPIEN's half-initialised renderer can segfault in its exit-time destructors; nothing is left
            # to clean up here, so leave without running them.
            os._exit(3)
        if isinstance(e, (ValueError, OSError)):
            # Bad input of every kind (SceneSpecError, GeneratorError, RandomizationConfigError, ... are
            # ValueErrors): one line naming the file and field, exit 2, no traceback.
            kind = "invalid scene: " if isinstance(e, SceneSpecError) else ""
            print(f"twin: {kind}{e}", file=sys.stderr)
            return 2
        raise
    return 130  # not reached: leave_interrupted exits


def leave_interrupted() -> NoReturn:
    interrupts.leave("twin: interrupted")


if __name__ == "__main__":
    sys.exit(main())
