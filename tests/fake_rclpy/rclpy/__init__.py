"""FAKE rclpy for the tests (see ../README.md): an in-process bus, not ROS 2."""

from __future__ import annotations

import collections

FAKE = True
_ok = False
_bus: dict[str, list] = collections.defaultdict(list)  # topic -> subscriptions
_init_args: dict = {}


def ok() -> bool:
    return _ok


def init(domain_id=None, **kwargs) -> None:
    global _ok
    _ok = True
    _init_args["domain_id"] = domain_id


def create_node(name: str):
    return _Node(name)


def spin_once(node, timeout_sec: float = 0.0) -> None:
    node._deliver()


class _Publisher:
    def __init__(self, topic: str, msg_type, qos):
        self.topic, self.msg_type, self.qos = topic, msg_type, qos

    def publish(self, msg) -> None:
        if not isinstance(msg, (bytes, bytearray, memoryview)):
            raise TypeError("this fake only carries serialized messages, as the adapter sends")
        for sub in _bus[self.topic]:
            sub.inbox.append(bytes(msg))


class _Subscription:
    def __init__(self, node, topic: str, msg_type, callback, qos, raw: bool):
        if not raw:
            raise ValueError("the adapter must subscribe with raw=True")
        self.node, self.topic, self.msg_type, self.callback, self.qos = node, topic, msg_type, callback, qos
        self.inbox: list[bytes] = []


class _Node:
    def __init__(self, name: str):
        self.name = name
        self.subscriptions: list[_Subscription] = []
        self.destroyed = False

    def create_publisher(self, msg_type, topic: str, qos):
        return _Publisher(topic, msg_type, qos)

    def create_subscription(self, msg_type, topic: str, callback, qos, raw: bool = False):
        sub = _Subscription(self, topic, msg_type, callback, qos, raw)
        self.subscriptions.append(sub)
        _bus[topic].append(sub)
        return sub

    def _deliver(self) -> None:
        for sub in self.subscriptions:
            while sub.inbox:
                sub.callback(sub.inbox.pop(0))

    def destroy_node(self) -> None:
        for sub in self.subscriptions:
            _bus[sub.topic].remove(sub)
        self.destroyed = True
