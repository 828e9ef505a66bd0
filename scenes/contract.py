"""What every layer agrees on about the robot's camera and its policy, at the bottom of the dependency order.

The twin renders with these intrinsics, the sensor models add noise at them, the policy reads observations
of this shape through this one preprocessing and turns its actions into commands with this table, and the
ROS 2 side encodes depth in these millimetres. Training writes the `ObservationContract` into its
checkpoint and every consumer (evaluation, drive-policy, the gap report, Ray actors) reads it back, so a
policy is always deployed with the observation it was trained on. Pure numpy and OpenCV: no SAPIEN, torch
or gymnasium, so a ROS 2 node on the robot can import it.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Literal

import cv2
import numpy as np

D435_MAX_DEPTH_M = 10.0
"""The far end of a RealSense D435's valid depth (DESIGN.md: about 0.2-10 m)."""
D435_MIN_DEPTH_M = 0.2
"""The near end."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels (OpenCV / ROS CameraInfo convention)."""

    width: int
    """Image width (px)."""
    height: int
    """Image height (px)."""
    fx: float
    """Focal length along x (px)."""
    fy: float
    """Focal length along y (px)."""
    cx: float
    """Principal point x (px)."""
    cy: float
    """Principal point y (px)."""

    def scaled(self, width: int, height: int) -> Intrinsics:
        """The same field of view at another resolution (what resizing the image does)."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)

    @property
    def fov_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view (degrees)."""
        return (float(np.degrees(2 * np.arctan(self.width / 2 / self.fx))),
                float(np.degrees(2 * np.arctan(self.height / 2 / self.fy))))


D435_DEPTH = Intrinsics(width=848, height=480, fx=430.0, fy=430.0, cx=424.0, cy=240.0)
"""The RealSense D435 depth stream at 848x480 (about 89 x 58 degrees)."""
POLICY_SIZE = (128, 160)
"""(H, W) of the policy's depth input (the paper's)."""


# --- actions -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Action:
    """One discrete action."""

    component: Literal["v", "w"]
    """Which part of the command it sets: linear v (m/s) or angular w (rad/s)."""
    value: float
    """The value it sets."""

    def label(self) -> str:
        """What it does, for people: 'v 0.4 m/s' or 'turn +30 deg/s'."""
        if self.component == "v":
            return f"v {self.value:.1f} m/s"
        return f"turn {math.degrees(self.value):+.0f} deg/s"


PAPER_ACTIONS: tuple[Action, ...] = (
    Action("v", 0.4), Action("v", 1.2),
    Action("w", math.pi / 6), Action("w", math.pi / 12), Action("w", 0.0),
    Action("w", -math.pi / 12), Action("w", -math.pi / 6),
)
"""DESIGN.md's seven actions: two set v, five set w, each keeping the other component."""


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

    def reachable_commands(self) -> list[tuple[float, float]]:
        """Every (v, w) the table can put in force: the initial one, then each v it sets with each w it sets."""
        vs = sorted({a.value for a in self.actions if a.component == "v"}) or [self.initial_v]
        ws = sorted({a.value for a in self.actions if a.component == "w"}) or [self.initial_w]
        initial = (self.initial_v, self.initial_w)
        return [initial, *((v, w) for v in vs for w in ws if (v, w) != initial)]

    def apply(self, index: int, v: float, w: float) -> tuple[float, float]:
        """The new (v, w) after taking action `index` in command (v, w)."""
        a = self.actions[index]
        return (a.value, w) if a.component == "v" else (v, a.value)


# --- the observation -----------------------------------------------------------------------------
@dataclass(frozen=True)
class ObservationContract:
    """What a policy sees and does, as training made it; stored in every checkpoint."""

    size: tuple[int, int] = POLICY_SIZE
    """(H, W) of each depth frame."""
    max_depth: float = D435_MAX_DEPTH_M
    """Depth is clipped to this (m); 0 stays invalid."""
    frames: int = 4
    """Consecutive frames in an observation (oldest first)."""
    rate_hz: float = 5.0
    """Decisions per second (the control rate)."""
    actions: ActionTable = field(default_factory=ActionTable)
    """How an action index becomes a (v, w) command."""
    sensor: str = "clean"
    """The depth sensor model trained with (clean, realsense, kinect, stereo)."""
    sensor_params: dict[str, float] = field(default_factory=dict)
    """Its parameter values where they differ from the model's defaults (a calibrated profile)."""
    command: bool = False
    """The policy also sees the command in force (v, w), as `command_vector` scales it. An action sets one of
    the two and keeps the other, so depth alone does not tell what an action will do (the paper's policy
    does not see it)."""

    @property
    def command_inputs(self) -> int:
        """Numbers the policy's network takes besides depth: the 2 of `command_vector`, or 0 without `command`."""
        return 2 if self.command else 0

    def command_vector(self, v: float, w: float) -> np.ndarray:
        """(2,) float32: the command in force as the policy sees it, v and w over the largest |v| and |w| the
        action table sets (1 where it sets none)."""
        def largest(component: str) -> float:
            return max((abs(a.value) for a in self.actions.actions if a.component == component), default=0.0) or 1.0

        return np.array([v / largest("v"), w / largest("w")], np.float32)

    def to_dict(self) -> dict:
        """Plain types, for a checkpoint or JSON."""
        d = asdict(self)
        d["size"] = list(self.size)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ObservationContract:
        """The inverse of to_dict (missing fields keep their defaults)."""
        d = dict(d)
        if "size" in d:
            d["size"] = tuple(int(x) for x in d["size"])
        if "actions" in d:
            a = dict(d["actions"])
            a["actions"] = tuple(Action(x["component"], float(x["value"])) for x in a.get("actions", PAPER_ACTIONS))
            d["actions"] = ActionTable(**a)
        if "sensor_params" in d:
            d["sensor_params"] = dict(d["sensor_params"])
        return cls(**d)

    def preprocess(self, depth: np.ndarray) -> np.ndarray:
        """One frame of this contract from metric depth of any size."""
        return preprocess_depth(depth, self.max_depth, self.size)


def preprocess_depth(depth: np.ndarray, max_depth: float = D435_MAX_DEPTH_M,
                     size: tuple[int, int] = POLICY_SIZE) -> np.ndarray:
    """(H, W) depth in metres -> (size) float32 metres in [0, max_depth], 0 = invalid.

    One function for the twin and the real robot, so both see the same input: invalid pixels (0, NaN,
    inf, negative) become 0, a frame of another size is resized with nearest-neighbour (holes never blend
    with their neighbours), valid depth is clipped to max_depth."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"depth must be a 2-D image, got shape {d.shape}")
    d = np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0)
    d[d < 0] = 0.0
    if d.shape != tuple(size):
        d = cv2.resize(d, (size[1], size[0]), interpolation=cv2.INTER_NEAREST)
    np.minimum(d, max_depth, out=d)
    return d


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metres (0 = invalid) to uint16 millimetres, the RealSense / REP 118 16UC1 convention."""
    return np.clip(np.round(depth_m * 1000.0), 0, 65535).astype(np.uint16)
