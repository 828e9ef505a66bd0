"""The shared Transport interface, one specification run on every transport: a bag written then read,
live DDS between two participants, and the rclpy adapter on a FAKE rclpy (tests/fake_rclpy: rclpy
cannot be installed here)."""

from __future__ import annotations

import importlib
import sys
import time
from pathlib import Path

import pytest
from test_dds import domain
from test_messages import STAMP, every_kind

from real.config import RELIABLE, SENSOR_DATA, QosProfile, Topic
from real.relay import canonical
from real.transport import Transport

FAKE_RCLPY = Path(__file__).parent / "fake_rclpy"
MESSAGES = every_kind()


def _drain(rx: Transport, n: int, timeout_s: float = 15.0) -> list:
    got, end = [], time.time() + timeout_s
    while len(got) < n and time.time() < end:
        batch = rx.receive(0.1)
        if batch is None:
            break
        got += batch
    return got


class BagPair:
    """Publishing writes the bag; receiving reads it back once it is closed."""

    def __init__(self, tmp_path: Path):
        from real.bag import BagTransport

        self.path, self._bag_transport = tmp_path / "bag", BagTransport
        self.tx = BagTransport(write=self.path)
        self.rx = None

    def ready(self, topics) -> Transport:
        self.tx.close()
        self.rx = self._bag_transport(read=self.path)
        for topic, kind in topics:
            self.rx.subscribe(topic, kind)
        return self.rx

    def close(self):
        for t in (self.tx, self.rx):
            if t is not None:
                t.close()


class LivePair:
    def __init__(self, make):
        self.tx, self.rx, self._subscribed = make(), make(), False

    def ready(self, topics) -> Transport:
        return self.rx

    def close(self):
        self.tx.close()
        self.rx.close()


def fake_ros(monkeypatch):
    """real.ros imported against the FAKE rclpy."""
    monkeypatch.syspath_prepend(str(FAKE_RCLPY))
    for name in [m for m in sys.modules if m.split(".")[0] in ("rclpy", "rosidl_runtime_py") or m == "real.ros"]:
        monkeypatch.delitem(sys.modules, name)
    ros = importlib.import_module("real.ros")
    assert importlib.import_module("rclpy").FAKE
    return ros


@pytest.fixture(params=["bag", "dds", "rclpy"])
def pair(request, tmp_path, monkeypatch):
    if request.param == "bag":
        p = BagPair(tmp_path)
    elif request.param == "dds":
        from real.dds import DdsTransport

        d = domain()
        p = LivePair(lambda: DdsTransport(d))
    else:
        ros = fake_ros(monkeypatch)
        p = LivePair(lambda: ros.RclpyTransport("test", domain_id=7))
    p.kind = request.param
    yield p
    p.close()


def topic_of(i: int, msg) -> Topic:
    return Topic(f"/spec/{type(msg).__name__.lower()}_{i}", SENSOR_DATA if i % 2 else RELIABLE)


def test_every_message_kind_goes_through_every_transport_unchanged(pair):
    topics = [(topic_of(i, m), m.ROS_TYPE) for i, m in enumerate(MESSAGES)]
    if pair.kind != "bag":
        for topic, kind in topics:
            pair.rx.subscribe(topic, kind)
        for topic, kind in topics:
            pair.tx.advertise(topic, kind)
        if pair.kind == "dds":
            end = time.time() + 15
            while any(pair.tx.matched(t.name) == 0 for t, _ in topics) and time.time() < end:
                time.sleep(0.05)
    for i, msg in enumerate(MESSAGES):
        pair.tx.publish(topic_of(i, msg), msg, STAMP + i)
    rx = pair.ready(topics)
    got = {s.topic: s for s in _drain(rx, len(MESSAGES))}
    assert len(got) == len(MESSAGES)
    from real.messages import serialize

    for i, msg in enumerate(MESSAGES):
        s = got[topic_of(i, msg).name]
        assert s.ros_type == msg.ROS_TYPE
        assert canonical(s.data, s.ros_type, s.topic) == serialize(msg)


def test_publishing_an_unadvertised_topic_is_an_error(pair):
    with pytest.raises(KeyError, match="advertise"):
        pair.tx.publish_raw("/never/advertised", b"\x00\x01\x00\x00", STAMP)


def test_the_rclpy_adapter_maps_qos_and_subscribes_raw(monkeypatch):
    ros = fake_ros(monkeypatch)
    import rclpy.qos as q

    pair = LivePair(lambda: ros.RclpyTransport("test", domain_id=7))
    pair.tx.advertise(Topic("/a", QosProfile("best_effort", "transient_local", 3)), "sensor_msgs/msg/Image")
    qos = pair.tx._publishers["/a"].qos
    assert (qos.depth, qos.reliability, qos.durability) == (3, q.ReliabilityPolicy.BEST_EFFORT,
                                                            q.DurabilityPolicy.TRANSIENT_LOCAL)
    pair.rx.subscribe(Topic("/a"), "sensor_msgs/msg/Image")
    assert pair.rx.node.subscriptions[0].qos.reliability == q.ReliabilityPolicy.RELIABLE
    pair.close()


def test_without_ros_the_rclpy_transport_says_what_to_do(monkeypatch):
    monkeypatch.setitem(sys.modules, "rclpy", None)  # as on a machine without ROS 2
    monkeypatch.delitem(sys.modules, "real.ros", raising=False)
    ros = importlib.import_module("real.ros")
    with pytest.raises(ros.RclpyUnavailableError, match=r"source /opt/ros/jazzy/setup\.bash"):
        ros.RclpyTransport()
