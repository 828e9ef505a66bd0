"""`twin sim-robot`: the twin as if it were the real robot on a ROS 2 graph.

It publishes depth (through a sensor model), camera_info, odom and tf at the real sensor's rates on
any transport, obeys /cmd_vel, and stops when commands go stale. tf is split as robot_state_publisher
splits it: odom -> base and the head's pan and tilt joints on /tf, the camera's fixed links latched once
on /tf_static. Odometry starts at the origin like a real base's (the scene pose of the start is the odom
frame's origin). A move that would end in contact is undone, so the robot stops at an obstacle instead of
entering it; a collision is counted and logged."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from real.config import BridgeConfig
from real.frames import rotation_quaternion
from real.messages import (
    CameraInfo,
    Decoder,
    DepthImage,
    Odometry,
    TFMessage,
    Transform,
    Twist,
    TwistStamped,
)
from real.transport import Transport, add_counts
from scenes.contract import D435_DEPTH
from scenes.spec import Pose2D, SceneSpec
from twin import interrupts
from twin.camera import DepthCameraConfig
from twin.robot import OPTICAL_FRAME
from twin.sensors import make_sensor
from twin.sim import SimConfig, TwinSim

log = logging.getLogger(__name__)

RATE_WARN_FRACTION = 0.9
"""A realtime run that publishes depth at less than this fraction of depth_hz says so."""
RATE_WARN_AFTER_S = 3.0
"""Wall seconds before the achieved rate is judged (discovery and the first renders are slow)."""


@dataclass(frozen=True)
class SimRobotConfig:
    """How the twin plays the real robot."""

    depth_hz: float = 30.0
    """Depth and camera_info rate (the D435's default 30 fps)."""
    odom_hz: float = 50.0
    """Odometry and tf rate."""
    physics_hz: float = 100.0
    """Physics step rate; commands are applied at this rate."""
    command_timeout_s: float = 0.5
    """With no /cmd_vel for this long the robot stops (the watchdog)."""
    sensor: str = "realsense"
    """Depth model: clean, realsense, kinect or stereo."""
    encoding: str = "16UC1"
    """Published depth encoding: 16UC1 (mm, what realsense2_camera sends) or 32FC1 (m)."""
    width: int = 848
    """Depth image width (the D435's 848x480 scaled; the field of view stays)."""
    height: int = 480
    """Depth image height."""
    realtime: bool = True
    """Pace the simulation to the wall clock (off: as fast as it runs, stamps in sim time)."""
    seed: int = 0
    """Sensor noise seed."""
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    """Topics, frames and QoS."""


@dataclass
class SimRobotStats:
    """What a run did."""

    sim_s: float = 0.0
    """Simulated seconds."""
    wall_s: float = 0.0
    """Wall-clock seconds."""
    depth_frames: int = 0
    """Depth images published."""
    odom_msgs: int = 0
    """Odometry messages published."""
    commands: int = 0
    """Velocity commands received."""
    watchdog_stops: int = 0
    """Times the watchdog stopped the robot for stale commands."""
    collisions: int = 0
    """Times the robot ran into something (its moves into contact are undone)."""
    depth_dropped: int = 0
    """Depth ticks not rendered because a realtime run was behind the wall clock (the twin renders too slowly)."""
    malformed: dict[str, int] = field(default_factory=dict)
    """Messages that did not decode, by topic."""
    distance_m: float = 0.0
    """Distance driven."""

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall second."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def depth_rate_hz(self) -> float:
        """Depth frames published per wall second."""
        return self.depth_frames / self.wall_s if self.wall_s > 0 else 0.0

    def summary(self, depth_hz: float) -> str:
        """One line with the real rates."""
        line = (f"{self.sim_s:.1f} s simulated in {self.wall_s:.1f} s wall ({self.realtime_factor:.2f}x real time); "
                f"depth {self.depth_rate_hz:.1f} Hz of {depth_hz:g} requested ({self.depth_frames} frames, "
                f"{self.depth_dropped} ticks dropped), {self.odom_msgs} odom, {self.commands} commands, "
                f"{self.watchdog_stops} watchdog stops, {self.collisions} collisions, {self.distance_m:.2f} m driven")
        if self.malformed:
            line += "; malformed: " + ", ".join(f"{t} {n}" for t, n in sorted(self.malformed.items()))
        return line


class SimRobot:
    """One twin publishing and obeying on `transport`; call step() or run()."""

    def __init__(self, scene: SceneSpec, transport: Transport, config: SimRobotConfig | None = None):
        self.config = c = config or SimRobotConfig()
        if c.encoding not in ("16UC1", "32FC1"):
            raise ValueError(f"encoding must be 16UC1 or 32FC1, got {c.encoding!r}")
        for name in ("depth_hz", "odom_hz", "physics_hz", "command_timeout_s"):
            if getattr(c, name) <= 0:
                raise ValueError(f"SimRobotConfig.{name} must be > 0, got {getattr(c, name)}")
        camera = DepthCameraConfig(native=D435_DEPTH.scaled(c.width, c.height))
        # The stereo model renders its own infrared pair, so it needs no depth camera of the sim's.
        self.sim = TwinSim(scene, SimConfig(physics_hz=c.physics_hz, control_hz=c.physics_hz, policy_view=False,
                                            native_view=c.sensor != "stereo", camera=camera))
        self.sensor = make_sensor(c.sensor, {}, self.sim, view="native")
        self.intrinsics = camera.native
        self.transport = transport
        b = c.bridge
        self.cmd_type = TwistStamped.ROS_TYPE if b.cmd_vel_stamped else Twist.ROS_TYPE
        transport.advertise(b.depth, DepthImage.ROS_TYPE)
        transport.advertise(b.camera_info, CameraInfo.ROS_TYPE)
        transport.advertise(b.odom, Odometry.ROS_TYPE)
        transport.advertise(b.tf, TFMessage.ROS_TYPE)
        transport.advertise(b.tf_static, TFMessage.ROS_TYPE)
        transport.subscribe(b.cmd_vel, self.cmd_type)
        self.rng = np.random.default_rng(c.seed)
        self.sim.render()  # the first picture builds the renderer's pipelines (seconds): not on the live clock
        self.sensor.measure({}, np.random.default_rng(c.seed))
        self.origin = self.sim.robot.pose()  # the odom frame
        self.stats = SimRobotStats()
        self.step_index = 0
        self.command = (0.0, 0.0)
        self.last_command_s = -math.inf
        self.stopped_by_watchdog = True
        self.in_contact = False
        self.t0_ns = time.time_ns()
        self._next_depth = self._next_odom = 0.0
        self.behind_s = 0.0  # how far a realtime run trails the wall clock (set by run())
        self.decoder = Decoder(self.stats.malformed)
        self._publish_fixed_links()

    @property
    def sim_time_s(self) -> float:
        return self.step_index / self.config.physics_hz

    def stamp_ns(self) -> int:
        return self.t0_ns + round(self.sim_time_s * 1e9)

    def odom_pose(self) -> Pose2D:
        """The robot's pose in the odom frame (its start is the origin)."""
        p, o = self.sim.robot.pose(), self.origin
        dx, dy = p.x - o.x, p.y - o.y
        c, s = math.cos(-o.yaw), math.sin(-o.yaw)
        return Pose2D(c * dx - s * dy, s * dx + c * dy, (p.yaw - o.yaw + math.pi) % (2 * math.pi) - math.pi)


    # --- one physics step -------------------------------------------------------------------------
    def _poll_commands(self) -> None:
        for s in self.transport.receive(0.0) or []:
            msg = self.decoder.decode(s)
            if msg is not None:
                twist = msg.twist if isinstance(msg, TwistStamped) else msg
                self.obey(twist.v, twist.w)

    def obey(self, v: float, w: float) -> None:
        """A velocity command, as if it had arrived on cmd_vel now."""
        self.command = (v, w)
        self.last_command_s = self.sim_time_s
        self.stats.commands += 1
        self.stopped_by_watchdog = False

    def step(self) -> None:
        c = self.config
        self._poll_commands()
        if not self.stopped_by_watchdog and self.sim_time_s - self.last_command_s > c.command_timeout_s:
            self.command = (0.0, 0.0)
            self.stopped_by_watchdog = True
            self.stats.watchdog_stops += 1
            log.info("cmd_vel stale for %.2f s: stopping", self.sim_time_s - self.last_command_s)
        before = self.sim.robot.pose()
        outcome = self.sim.step(*self.command)
        if outcome.collided:
            self.sim.robot.set_pose(before)  # stop at the obstacle, never inside it
            if not self.in_contact:
                self.stats.collisions += 1
                log.warning("collision with %s at t=%.2f s", outcome.collided_with, self.sim_time_s)
        else:
            self.stats.distance_m += outcome.distance
        self.in_contact = outcome.collided
        self.step_index += 1
        t = self.sim_time_s
        if t + 1e-9 >= self._next_odom:
            self._publish_odometry()
            self._next_odom += 1.0 / c.odom_hz
        if t + 1e-9 >= self._next_depth:
            if self.behind_s > 1.0 / c.depth_hz:
                self.stats.depth_dropped += 1  # catching up with the wall clock: this frame is skipped
            else:
                self._publish_depth()
            self._next_depth += 1.0 / c.depth_hz
        self.stats.sim_s = t

    def _publish_odometry(self) -> None:
        b, stamp = self.config.bridge, self.stamp_ns()
        pose = self.odom_pose()
        v, w = self.sim.robot.twist
        odom = Odometry.planar(stamp, pose.x, pose.y, pose.yaw, v, w, b.frames.odom, b.frames.base)
        self.transport.publish(b.odom, odom, stamp)
        tf = TFMessage([Transform(stamp, b.frames.odom, b.frames.base, odom.position, odom.orientation),
                        *self._camera_links(stamp, moving=True)])
        self.transport.publish(b.tf, tf, stamp)
        self.stats.odom_msgs += 1

    def _camera_links(self, stamp: int, moving: bool) -> list[Transform]:
        """The camera chain's moving (or fixed) joints, its ends named by the bridge's frames."""
        f = self.config.bridge.frames
        ends = {"base_link": f.base, OPTICAL_FRAME: f.depth_optical}
        return [Transform(stamp, ends.get(link.parent, link.parent), ends.get(link.child, link.child),
                          link.transform[:3, 3], rotation_quaternion(link.transform[:3, :3]))
                for link in self.sim.robot.camera_chain() if link.moving == moving]

    def _publish_fixed_links(self) -> None:
        # Once, as robot_state_publisher does: transient local durability hands it to late joiners.
        stamp = self.stamp_ns()
        self.transport.publish(self.config.bridge.tf_static, TFMessage(self._camera_links(stamp, moving=False)), stamp)

    def _publish_depth(self) -> None:
        b, stamp = self.config.bridge, self.stamp_ns()
        self.sim.render()
        depth = self.sensor.measure({}, self.rng)
        frame = b.frames.depth_optical
        self.transport.publish(b.camera_info, CameraInfo.from_intrinsics(self.intrinsics, stamp, frame), stamp)
        self.transport.publish(b.depth, DepthImage.from_metres(depth, stamp, frame, self.config.encoding), stamp)
        self.stats.depth_frames += 1

    # --- loop -------------------------------------------------------------------------------------
    def run(self, duration_s: float = 0.0, progress: bool = True) -> SimRobotStats:
        """Steps until `duration_s` of sim time (0 = until Ctrl-C), paced to the wall clock if realtime.

        A realtime run keeps sim time on the wall clock: when it falls behind by more than a depth period
        it keeps stepping physics and odometry but drops the depth frames due meanwhile, and it reports the
        depth rate it really achieved, the real-time factor and the dropped ticks."""
        from tqdm import tqdm

        c = self.config
        start = time.perf_counter()
        self.t0_ns = time.time_ns() - round(self.sim_time_s * 1e9)  # stamps follow the wall clock from here
        bar = tqdm(total=duration_s or None, unit="s", desc="sim-robot", disable=not progress,
                   bar_format="{desc}: {n:.1f}/{total_fmt} s sim [{elapsed}] {postfix}")
        warned = False
        try:
            while not duration_s or self.sim_time_s < duration_s - 1e-9:
                interrupts.check()
                if c.realtime:
                    self.behind_s = (time.perf_counter() - start) - self.sim_time_s
                    if self.behind_s < 0:
                        time.sleep(-self.behind_s)
                self.step()
                if self.step_index % int(c.physics_hz) == 0:
                    self.stats.wall_s = time.perf_counter() - start
                    st = self.stats
                    bar.n = self.sim_time_s
                    bar.set_postfix(rt=f"{st.realtime_factor:.2f}x", depth=f"{st.depth_rate_hz:.1f}/{c.depth_hz:g} Hz",
                                    dropped=st.depth_dropped, cmds=st.commands, stopped=self.stopped_by_watchdog)
                    if (c.realtime and not warned and st.wall_s > RATE_WARN_AFTER_S
                            and st.depth_rate_hz < RATE_WARN_FRACTION * c.depth_hz):
                        warned = True
                        log.warning("the twin publishes depth at %.1f Hz, not the %g Hz requested (%dx%d, %s sensor; "
                                    "%d ticks dropped so far, %.2fx real time): lower --resolution or --depth-hz, or "
                                    "use --sensor clean", st.depth_rate_hz, c.depth_hz, c.width, c.height, c.sensor,
                                    st.depth_dropped, st.realtime_factor)
        except KeyboardInterrupt:
            log.info("interrupted")
        finally:
            bar.close()
            self.stats.wall_s = time.perf_counter() - start
            add_counts(self.stats.malformed, self.transport.rejected())
        return self.stats

    def close(self) -> None:
        self.sim.close()

