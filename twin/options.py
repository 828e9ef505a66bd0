"""Command-line pieces every `twin` command shares: the help text of an option that sets a config field is
that field's own docstring (one source of truth), and arguments are checked where they are parsed, so bad
input is one line and exit 2 everywhere."""

from __future__ import annotations

import argparse
import ast
import importlib.util
import itertools
from functools import cache
from pathlib import Path

from randomization.depth_models import MODELS

SENSORS = (*sorted(MODELS), "stereo")
"""The depth sensor models a command can pick (randomization.depth_models' and the rendered stereo)."""


@cache
def _fields(module: str, cls: str) -> dict[str, tuple[str, object]]:
    """{field: (docstring, default)} of a dataclass, read from its source without importing its module
    (so `twin --help` loads no torch): the docstring written under `name: type = default`."""
    spec = importlib.util.find_spec(module)
    tree = ast.parse(Path(spec.origin).read_text())
    body = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls).body
    out = {}
    for node, after in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            try:
                default = ast.literal_eval(node.value) if node.value is not None else None
            except ValueError:  # a name or a call: the caller says what to show
                default = None
            out[node.target.id] = (" ".join(after.value.value.split()), default)
    return out


def field_help(module: str, cls: str, name: str, default: object = None) -> str:
    """The help text of an option that sets `cls.name`: the field's docstring and its default (given, or the
    literal written in the source). A docstring's '%' is escaped: argparse formats help strings with %."""
    doc, written = _fields(module, cls)[name]
    shown = written if default is None else default
    if isinstance(shown, bool):
        shown = "on" if shown else "off"
    return f"{doc.rstrip('.')} (default {shown})".replace("%", "%%")


def number(kind: type, low: float | None = None, high: float | None = None, strict_low: bool = False,
           strict_high: bool = False):
    """An argparse type: `kind` within [low, high] (either end open with strict_low / strict_high); a clear
    message if not."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got "
                                             f"{text!r}") from None
        if low is not None and (value <= low if strict_low else value < low):
            raise argparse.ArgumentTypeError(f"must be {'>' if strict_low else '>='} {low:g}, got {text}")
        if high is not None and (value >= high if strict_high else value > high):
            raise argparse.ArgumentTypeError(f"must be {'<' if strict_high else '<='} {high:g}, got {text}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


def numbers(counts: tuple[int, ...], positive: bool = False, what: str = "numbers"):
    """An argparse type: comma-separated numbers, as many as one of `counts` (all > 0 with `positive`)."""
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(x) for x in text.split(","))
        except ValueError:
            values = ()
        if len(values) not in counts or (positive and not all(v > 0 for v in values)):
            many = " or ".join(str(c) for c in counts)
            raise argparse.ArgumentTypeError(f"expected {many} comma-separated {'positive ' if positive else ''}"
                                             f"numbers{' ' + what if what != 'numbers' else ''}, got {text!r}")
        return values

    parse.__name__ = "numbers"
    return parse


POSITIVE = number(float, 0, strict_low=True)
"""A number > 0."""
NONNEGATIVE = number(float, 0)
"""A number >= 0."""
COUNT = number(int, 1)
"""An integer >= 1."""
NONNEGATIVE_INT = number(int, 0)
"""An integer >= 0."""

