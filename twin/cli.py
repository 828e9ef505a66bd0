"""The `twin` command line: each package contributes its subcommands through add_commands()."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import scenes.commands
import twin.commands
from randomization.params import RandomizationConfigError
from scenes.generate import GeneratorError
from scenes.spec import SceneSpecError
from twin.rendering import NoRenderDeviceError

COMMAND_MODULES = (twin.commands, scenes.commands)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="twin",
        description="tracktwin: a SAPIEN digital twin of a tracked robot with a RealSense-style depth camera.",
        epilog="Start with `twin demo`, then `twin scenes list` and `twin drive SCENE`. "
               "`twin COMMAND --help` explains each command.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMAND_MODULES:
        module.add_commands(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SceneSpecError as e:
        print(f"twin: invalid scene: {e}", file=sys.stderr)
        return 2
    except (GeneratorError, RandomizationConfigError) as e:
        print(f"twin: {e}", file=sys.stderr)
        return 2
    except NoRenderDeviceError as e:
        print(f"twin: {e}", file=sys.stderr)
        return 3
    except (ValueError, OSError) as e:
        print(f"twin: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("twin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
