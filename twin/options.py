"""Command-line pieces every `twin` command shares: the help text of an option that sets a config field is
that field's own docstring (one source of truth), and arguments are checked where they are parsed, so bad
input is one line and exit 2 everywhere."""

from __future__ import annotations

import argparse
import ast
import inspect
import itertools
import textwrap
from functools import cache

SENSORS = ("clean", "kinect", "realsense", "stereo")
"""The depth sensor models a command can pick (randomization.depth_models' three and the rendered stereo)."""


@cache
def field_docs(cls: type) -> dict[str, str]:
    """The docstrings written under a dataclass's fields (`name: type = default` then `\"\"\"doc\"\"\"`)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    out = {}
    for node, after in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            out[node.target.id] = " ".join(after.value.value.split())
    return out


def field_help(cls: type, name: str, default: object = None) -> str:
    """The field's docstring, with the default appended (argparse's own %(default)s would need every other
    help text to follow suit)."""
    doc = field_docs(cls)[name].rstrip(".")
    if default is None:
        default = cls.__dataclass_fields__[name].default
    shown = {True: "on", False: "off"}.get(default, default) if isinstance(default, bool) else default
    return f"{doc} (default {shown})"


def number(kind: type, low: float | None = None, high: float | None = None, strict_low: bool = False):
    """An argparse type: `kind` within [low, high] (or (low, high] with strict_low); a clear message if not."""
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, got "
                                             f"{text!r}") from None
        if low is not None and (value <= low if strict_low else value < low):
            raise argparse.ArgumentTypeError(f"must be {'>' if strict_low else '>='} {low:g}, got {text}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"must be <= {high:g}, got {text}")
        return value

    parse.__name__ = kind.__name__  # argparse names the type in its messages
    return parse


POSITIVE = number(float, 0, strict_low=True)
"""A number > 0."""
NONNEGATIVE = number(float, 0)
"""A number >= 0."""
COUNT = number(int, 1)
"""An integer >= 1."""
NONNEGATIVE_INT = number(int, 0)
"""An integer >= 0."""

