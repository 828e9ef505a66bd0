"""`twin drive-policy`: the trained policy as a ROS 2 node, on the real robot or on the twin.

Depth goes through the same preprocessing as in training (scenes.contract), one frame per decision at
5 Hz builds the 4-frame stack (the first frame repeated after a start or a stop, as the env does at
reset), the network picks an action, and the action table turns it into /cmd_vel, keeping the other
component exactly as in the twin. A watchdog sends zero velocity while depth is stale or invalid.
Every decision is logged as one JSON line: stamp, Q-values, action, command and why.

With a planner shield (`--planner-shield FRAMES`, policy.planner_shield) a depth planner plans on the same
frames, through the camera's own CameraInfo scaled to the policy's frame size, and vetoes an action it sees
no escape after where another has one. The robot is held still until the first CameraInfo: a planner on
guessed intrinsics would misplace every obstacle. The camera's pose on the base is chained from /tf and
/tf_static (base -> pan -> tilt -> optical: robot_state_publisher sends the moving joints on the first, the
fixed ones on the second) once they hold that chain, so a moving head moves what the planner sees; until
then, the URDF's mount with the head at rest. The planner's memory moves by /odom between decisions, where
the robot sends it (a slipping track makes the commands' dead reckoning drift), else by the commands.
"""

from __future__ import annotations

import json
import logging
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from policy.planner import DepthPlanner
from policy.planner_shield import PlannerShield, ShieldConfig
from real.config import BridgeConfig
from real.frames import TransformTree, planar_matrix, planar_pose
from real.messages import CameraInfo, Decoder, DepthImage, Odometry, TFMessage, Twist, TwistStamped
from real.transport import Sample, Transport, silence_report
from twin.robot import urdf_optical_in_base

log = logging.getLogger(__name__)


BLIND_AFTER_DECISIONS = 25
"""Shielded decisions (5 s at 5 Hz) before the node first asks whether its shield has been blind
(PlannerShield.blind_warning), so that a start in a tight spot alone does not set it off."""


@dataclass(frozen=True)
class PolicyNodeConfig:
    """The node's watchdog and topics. The observation (depth range, size, stack, decision rate, actions)
    is not configured here: it is the checkpoint's, as training made it."""

    depth_timeout_s: float = 0.5
    """Depth older than this is stale: the robot is stopped."""
    silence_report_s: float = 5.0
    """While depth is missing or stale, say every this many seconds what the graph shows instead."""
    min_valid_fraction: float = 0.05
    """A frame with fewer valid pixels than this is invalid: the robot is stopped."""
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    """Topics and QoS."""
    planner_shield: ShieldConfig | None = None
    """A depth planner vetoes the policy's action where it sees no escape after it but one after another
    (policy.planner_shield); None = none."""


@dataclass
class Decision:
    """One tick of the node."""

    stamp_ns: int
    """When it was taken (wall clock)."""
    depth_stamp_ns: int | None
    """Stamp of the newest depth frame used."""
    action: int | None
    """Chosen action, None when stopped."""
    q_values: list[float] | None
    """The network's own Q-values (a shield, if any, does not shift them; `action` is the shielded choice)."""
    v: float
    """Commanded linear velocity (m/s)."""
    w: float
    """Commanded angular velocity (rad/s)."""
    reason: str
    """policy, or why the robot was stopped."""
    vetoed: bool | None = None
    """With a planner shield: whether it replaced the policy's own choice (None: no shield, or stopped)."""


class StackedPolicy:
    """A policy's decisions on consecutive preprocessed depth frames, fed as the env feeds it: the stack is
    filled with the first frame after a start, each decision pushes one frame, and the action changes one
    component of the running (v, w) command. The live node and the replay of a recording share it."""

    def __init__(self, policy):
        self.agent, self.contract, self.actions = policy.agent, policy.contract, policy.contract.actions
        self.stack: deque[np.ndarray] = deque(maxlen=self.contract.frames)
        self.shield: tuple[PlannerShield, DepthPlanner] | None = None
        """A planner shield and the planner it plans with (set_shield); None = the policy alone."""
        self.vetoed: bool | None = None
        """Whether the planner shield replaced the last decision's action (None without one)."""
        self.reset()

    def set_shield(self, shield: PlannerShield, planner: DepthPlanner) -> None:
        """From the next decision on, `shield` vets each action with `planner` (its memory starts afresh)."""
        self.shield, self.steps = (shield, planner), 0

    def reset(self) -> None:
        """A new start: the stack is rebuilt from the next frame, the command is the table's initial one, a
        shield's planner forgets what it saw."""
        self.stack.clear()
        self.v, self.w = self.actions.initial_v, self.actions.initial_w
        self.steps = 0

    def decide(self, frame: np.ndarray, motion: tuple[float, float, float] | None = None) -> tuple[int, np.ndarray]:
        """(action, the network's own Q-values) for the newest preprocessed frame; updates (v, w). The action is
        the policy's, its shields included, so it need not be the Q-values' argmax. `motion` (x, y, yaw of the
        base now in the base at the last decision, from odometry) moves a shield's memory; None = the command's
        dead reckoning."""
        if not self.stack:
            self.stack.extend([frame] * self.contract.frames)
        else:
            self.stack.append(frame)
        stack = np.stack(self.stack)
        # A policy that sees the command in force gets the one its last decision left (the running command).
        command = self.contract.command_vector(self.v, self.w)[None] if self.contract.command else None
        ranking, q = self.agent.ranked_values(stack[None], commands=command)
        action = int(ranking[0].argmax())
        if self.shield is not None:
            shield, planner = self.shield
            info = {"command": (self.v, self.w), "step": self.steps, "motion": motion}
            chosen = shield.choose(ranking[0], planner, stack, info)
            action, self.vetoed = chosen, chosen != action
        self.steps += 1
        self.v, self.w = self.actions.apply(action, self.v, self.w)
        return action, q[0]


class PolicyNode:
    """Subscribes to depth, publishes /cmd_vel at the contract's rate; `policy` is a
    policy.checkpoint.TrainedPolicy (an agent and the ObservationContract it was trained with)."""

    def __init__(self, policy, transport: Transport, config: PolicyNodeConfig | None = None,
                 decision_log: Path | None = None):
        self.policy, self.contract, self.transport = StackedPolicy(policy), policy.contract, transport
        self.config = c = config or PolicyNodeConfig()
        b = c.bridge
        transport.subscribe(b.depth, DepthImage.ROS_TYPE)
        self.shield = None
        if c.planner_shield:
            self.shield = PlannerShield(c.planner_shield)
            transport.subscribe(b.camera_info, CameraInfo.ROS_TYPE)
            transport.subscribe(b.tf, TFMessage.ROS_TYPE)
            transport.subscribe(b.tf_static, TFMessage.ROS_TYPE)
            transport.subscribe(b.odom, Odometry.ROS_TYPE)
        self.camera: CameraInfo | None = None
        """The newest CameraInfo, which the shield's planner sees through."""
        self.mount: np.ndarray | None = None
        """The optical frame in base_link chained from tf, which the shield's planner sees from; None until the
        chain is complete (the planner keeps the URDF's mount, head at rest)."""
        self._tf = TransformTree()
        self.odom: tuple[float, np.ndarray] | None = None
        """The newest odometry: (time.monotonic() it came, odom <- base as a 4x4)."""
        self._odom_at_decision: tuple[float, np.ndarray] | None = None  # what the last shielded decision used
        self.odom_moves = 0
        """Shielded decisions whose planner memory moved by odometry (the others: by the command)."""
        # Read before the clock starts: the URDF reader's first import takes seconds, a stale-depth stop.
        self._mount_at_rest = urdf_optical_in_base() if c.planner_shield else None
        transport.advertise(b.cmd_vel, TwistStamped.ROS_TYPE if b.cmd_vel_stamped else Twist.ROS_TYPE)
        self.latest: np.ndarray | None = None
        self.latest_stamp: int | None = None
        self.latest_received = -np.inf  # time.monotonic() of the newest frame, valid or not
        self.latest_invalid = False
        self.decisions: list[Decision] = []
        self.decoder = Decoder()
        self._started = time.monotonic()
        self._next_report = self._started + c.silence_report_s
        self._said_blind = False  # the shield's blind warning is given once
        self._log = open(decision_log, "a") if decision_log else None  # noqa: SIM115 (closed in close())

    # --- input ------------------------------------------------------------------------------------
    def on_depth(self, sample) -> None:
        img = self.decoder.decode(sample)
        if img is None:
            return
        topic = sample.topic
        metres = img.metres()
        valid = float((metres > 0).mean())
        self.latest_received = time.monotonic()
        self.latest_invalid = valid < self.config.min_valid_fraction
        if self.latest_invalid:
            log.warning("%s at %s: only %.1f%% valid depth", topic, img.stamp_ns, 100 * valid)
            return
        self.latest = self.contract.preprocess(metres)
        self.latest_stamp = img.stamp_ns

    def on_camera_info(self, sample) -> None:
        """A shield's planner is (re)built when the intrinsics first arrive or change."""
        info = self.decoder.decode(sample)
        if info is None or self.shield is None:
            return
        if self.camera is None or info.intrinsics() != self.camera.intrinsics():
            height, width = self.contract.size
            intrinsics = info.intrinsics().scaled(width, height)
            mount = self._mount_at_rest if self.mount is None else self.mount
            self.policy.set_shield(self.shield, DepthPlanner.for_robot(
                self.contract.actions, intrinsics, 1.0 / self.contract.rate_hz, self.shield.planner,
                optical_in_base=mount))
        self.camera = info

    def on_tf(self, sample: Sample) -> None:
        """A shield's planner sees from the camera pose the tf chain base -> optical gives, once it is whole."""
        msg = self.decoder.decode(sample)
        if msg is None or self.shield is None:
            return
        for t in msg.transforms:
            self._tf.add(t.parent, t.child, t.translation, t.rotation)
        frames = self.config.bridge.frames
        mount = self._tf.chain(frames.base, frames.depth_optical)
        if mount is not None and (self.mount is None or not np.allclose(mount, self.mount, atol=1e-6)):
            self.mount = mount
            if self.policy.shield is not None:
                self.policy.shield[1].set_mount(mount)

    def on_odom(self, sample: Sample) -> None:
        """A shield's planner moves its memory by the odometry between decisions, where it has some."""
        msg = self.decoder.decode(sample)
        if msg is not None:
            self.odom = (time.monotonic(), planar_matrix(float(msg.position[0]), float(msg.position[1]), msg.yaw))

    def _odometry_motion(self) -> tuple[float, float, float] | None:
        """The base's motion by odometry since the last shielded decision (x, y, yaw in the base then), where
        odometry came within the depth timeout now and then; else None (the command's dead reckoning). Odometry
        that arrives in bursts moves the memory late but in full: each step moves it from the pose the last
        one reached."""
        now, before = self.odom, self._odom_at_decision
        recent = now is not None and time.monotonic() - now[0] <= self.config.depth_timeout_s
        self._odom_at_decision = now if recent else None
        if not recent or before is None:
            return None
        self.odom_moves += 1
        return planar_pose(np.linalg.inv(before[1]) @ now[1])

    def poll(self, timeout_s: float) -> None:
        self.dispatch(self.transport.receive(timeout_s) or [])

    def dispatch(self, samples: Iterable[Sample]) -> None:
        """Hands each received sample to what reads its topic."""
        b = self.config.bridge
        for s in samples:
            if s.topic == b.depth.name:
                self.on_depth(s)
            elif s.topic == b.camera_info.name:
                self.on_camera_info(s)
            elif s.topic in (b.tf.name, b.tf_static.name):
                self.on_tf(s)
            elif s.topic == b.odom.name:
                self.on_odom(s)

    # --- decisions --------------------------------------------------------------------------------
    def tick(self) -> Decision:
        """One decision from the newest frame, or a stop; publishes it and logs it."""
        now = time.monotonic()
        if self.latest_received == -np.inf:
            decision = self._stop("no depth")
        elif now - self.latest_received > self.config.depth_timeout_s:
            decision = self._stop("stale depth")
        elif self.latest_invalid or self.latest is None:
            decision = self._stop("invalid depth")
        elif self.shield is not None and self.camera is None:
            decision = self._stop("no camera_info")
        else:
            motion = self._odometry_motion() if self.shield is not None else None
            action, q = self.policy.decide(self.latest, motion)
            decision = Decision(time.time_ns(), self.latest_stamp, action, [round(float(x), 4) for x in q],
                                self.policy.v, self.policy.w, "policy", self.policy.vetoed)
            if self.shield is not None and not self._said_blind and self.shield.steps >= BLIND_AFTER_DECISIONS:
                warning = self.shield.blind_warning()
                if warning:
                    log.warning("after %d shielded decisions: %s", self.shield.steps, warning)
                    self._said_blind = True
        self._send(decision)
        return decision

    def _stop(self, reason: str) -> Decision:
        now = time.monotonic()
        b = self.config.bridge
        if reason in ("no depth", "stale depth", "no camera_info") and now >= self._next_report:
            self._next_report = now + self.config.silence_report_s
            topic, ros_type = ((b.camera_info.name, CameraInfo.ROS_TYPE) if reason == "no camera_info"
                               else (b.depth.name, DepthImage.ROS_TYPE))
            since = now - (self.latest_received if reason != "no camera_info" and self.latest_received > -np.inf
                           else self._started)
            what = "no CameraInfo (the planner shield needs the intrinsics)" if reason == "no camera_info" \
                else "no depth"
            log.warning("%s: %s for %.0f s, the robot is held still. %s", topic, what, since,
                        silence_report(topic, ros_type, self.transport.graph(), b.domain_id))
        self.policy.reset()  # a new start rebuilds the stack
        return Decision(time.time_ns(), self.latest_stamp, None, None, 0.0, 0.0, reason)

    def _send(self, d: Decision) -> None:
        b = self.config.bridge
        twist = Twist.planar(d.v, d.w)
        msg = TwistStamped(d.stamp_ns, b.frames.base, twist) if b.cmd_vel_stamped else twist
        self.transport.publish(b.cmd_vel, msg, d.stamp_ns)
        self.decisions.append(d)
        if self._log is not None:
            self._log.write(json.dumps(d.__dict__) + "\n")
            self._log.flush()

    def run(self, duration_s: float = 0.0) -> list[Decision]:
        """Decides at the contract's rate until `duration_s` (0 = until Ctrl-C); returns the decisions."""
        period, start = 1.0 / self.contract.rate_hz, time.monotonic()
        next_tick = start
        try:
            while not duration_s or time.monotonic() - start < duration_s:
                while (wait := next_tick - time.monotonic()) > 0:
                    self.poll(wait)
                self.tick()
                next_tick = max(next_tick + period, time.monotonic())  # after a stall, no burst of late ticks
        except KeyboardInterrupt:
            log.info("interrupted")
        finally:
            self._send(Decision(time.time_ns(), self.latest_stamp, None, None, 0.0, 0.0, "shutdown"))
        return self.decisions

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
