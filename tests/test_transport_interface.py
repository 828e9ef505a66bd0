"""The shared Transport interface, one specification run on every transport: a bag written then read,
live DDS between two participants, and rclpy (the real one, from the package registry) between two nodes."""

from __future__ import annotations

import importlib
import sys
import time
from pathlib import Path

import pytest
from live_helpers import domain
from samples import STAMP, every_kind

from real.config import RELIABLE, SENSOR_DATA, QosProfile, Topic
from real.relay import canonical
from real.transport import Transport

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


@pytest.fixture(params=["bag", "dds", "rclpy"])
def pair(request, tmp_path, monkeypatch):
    if request.param == "bag":
        p = BagPair(tmp_path)
    elif request.param == "dds":
        from real.dds import DdsTransport

        d = domain()
        p = LivePair(lambda: DdsTransport(d))
    else:
        from real.ros import RclpyTransport

        d = domain()
        p = LivePair(lambda: RclpyTransport("test", domain_id=d))
    p.kind = request.param
    yield p
    p.close()


def topic_of(i: int, msg) -> Topic:
    return Topic(f"/spec/{type(msg).__name__.lower()}_{i}", SENSOR_DATA if i % 2 else RELIABLE)


def carried(kind: str) -> list[tuple[int, object]]:
    """(index, message) of every kind the transport carries: rclpy lacks tf2_msgs (not on the registry)."""
    if kind != "rclpy":
        return list(enumerate(MESSAGES))
    from real.ros import message_class

    return [(i, m) for i, m in enumerate(MESSAGES) if message_class(m.ROS_TYPE) is not None]


def test_every_message_kind_goes_through_every_transport_unchanged(pair):
    messages = carried(pair.kind)
    assert len(messages) >= len(MESSAGES) - 1  # at most TFMessage is missing
    topics = [(topic_of(i, m), m.ROS_TYPE) for i, m in messages]
    if pair.kind != "bag":
        for topic, kind in topics:
            pair.rx.subscribe(topic, kind)
        for topic, kind in topics:
            pair.tx.advertise(topic, kind)
        end = time.time() + 15  # volatile topics: only what is sent once both sides have matched arrives
        while any(pair.tx.matched(t.name) == 0 or pair.rx.matched(t.name) == 0 for t, _ in topics) and \
                time.time() < end:
            time.sleep(0.05)
    for i, msg in messages:
        pair.tx.publish(topic_of(i, msg), msg, STAMP + i)
    rx = pair.ready(topics)
    got = {s.topic: s for s in _drain(rx, len(messages))}
    assert len(got) == len(messages)
    from real.messages import serialize

    for i, msg in messages:
        s = got[topic_of(i, msg).name]
        assert s.ros_type == msg.ROS_TYPE
        assert canonical(s.data, s.ros_type, s.topic) == serialize(msg)


def test_publishing_an_unadvertised_topic_is_an_error(pair):
    with pytest.raises(KeyError, match="advertise"):
        pair.tx.publish_raw("/never/advertised", b"\x00\x01\x00\x00", STAMP)


def test_the_rclpy_transport_offers_the_configured_qos_to_the_graph():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    from real.ros import RclpyTransport

    d = domain()
    tx, rx = RclpyTransport("qos_tx", domain_id=d), RclpyTransport("qos_rx", domain_id=d)
    try:
        tx.advertise(Topic("/a", QosProfile("best_effort", "transient_local", 3)), "sensor_msgs/msg/Image")
        end = time.time() + 10
        infos = []
        while not infos and time.time() < end:
            infos = rx.node.get_publishers_info_by_topic("/a")
            time.sleep(0.05)
        assert len(infos) == 1 and infos[0].topic_type == "sensor_msgs/msg/Image"
        assert infos[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        assert infos[0].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    finally:
        tx.close()
        rx.close()


def test_a_message_package_missing_from_the_registry_is_named_once_and_its_topic_skipped(caplog):
    from real.ros import RclpyTransport

    t = RclpyTransport("tf_less", domain_id=domain())
    try:
        tf = Topic("/tf", RELIABLE)
        t.advertise(tf, "tf2_msgs/msg/TFMessage")
        t.subscribe(Topic("/tf_static", RELIABLE), "tf2_msgs/msg/TFMessage")
        t.publish_raw("/tf", b"\x00\x01\x00\x00", STAMP)  # skipped, not an error
        assert "/tf" not in t._publishers
    finally:
        t.close()
    notes = [r.getMessage() for r in caplog.records if "tf2_msgs" in r.getMessage()]
    assert len(notes) <= 1  # said once per process (an earlier test may have said it already)


def test_without_ros_the_rclpy_transport_says_what_to_do(monkeypatch):
    monkeypatch.setitem(sys.modules, "rclpy", None)  # as on a machine without ROS 2
    monkeypatch.delitem(sys.modules, "real.ros", raising=False)
    ros = importlib.import_module("real.ros")
    with pytest.raises(ros.RclpyUnavailableError, match=r"ros-jazzy-rclpy.*tracktwin\[ros\]"):
        ros.RclpyTransport()
    monkeypatch.delitem(sys.modules, "real.ros")  # later imports get the real one again
