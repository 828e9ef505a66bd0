"""Opening a live ROS 2 transport by name: `dds` (no ROS needed) or `rclpy` (inside a ROS 2 install)."""

from __future__ import annotations

from typing import Literal

from real.transport import Transport

LiveKind = Literal["dds", "rclpy"]


def open_live(kind: LiveKind, domain_id: int, node_name: str = "tracktwin") -> Transport:
    """A live transport on `domain_id` that shows up on the ROS 2 graph as the node `node_name`."""
    if kind == "dds":
        from real.dds import DdsTransport

        return DdsTransport(domain_id, node_name)
    if kind == "rclpy":
        from real.ros import RclpyTransport

        return RclpyTransport(node_name, domain_id)
    raise ValueError(f"transport must be dds or rclpy, got {kind!r}")
