"""The discrete action table (DESIGN.md): each action sets v or w and keeps the other component."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class Action:
    """One discrete action."""

    component: Literal["v", "w"]
    """Which part of the command it sets: linear v (m/s) or angular w (rad/s)."""
    value: float
    """The value it sets."""


PAPER_ACTIONS: tuple[Action, ...] = (
    Action("v", 0.4), Action("v", 1.2),
    Action("w", math.pi / 6), Action("w", math.pi / 12), Action("w", 0.0),
    Action("w", -math.pi / 12), Action("w", -math.pi / 6),
)


@dataclass(frozen=True)
class ActionTable:
    """The actions and the command an episode starts with."""

    actions: tuple[Action, ...] = PAPER_ACTIONS
    """The table; index = discrete action."""
    initial_v: float = 0.4
    """Linear velocity at the start of an episode (m/s)."""
    initial_w: float = 0.0
    """Angular velocity at the start of an episode (rad/s)."""

    def __len__(self) -> int:
        return len(self.actions)

    def apply(self, index: int, v: float, w: float) -> tuple[float, float]:
        """The new (v, w) after taking action `index` in command (v, w)."""
        a = self.actions[index]
        return (a.value, w) if a.component == "v" else (v, a.value)
