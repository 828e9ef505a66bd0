"""Live ROS 2 over DDS without ROS: a pure-DDS peer through the cyclonedds wheel.

ROS 2 (rmw_cyclonedds, rmw_fastrtps) names a topic `/x` on the wire `rt/x`, and the type
`pkg/msg/Name` as `pkg::msg::dds_::Name_`; payloads are plain XCDR1 of final types, which is exactly
the CDR the Jazzy typestore writes. So every sample here carries the typestore's bytes: a cyclonedds
type that mirrors the ROS message (for discovery) is built from the typestore's field definitions,
and its serialiser is replaced by those bytes. That skips cyclonedds' per-element Python encoding
of `sequence<uint8>`, ~15 ms per 640x480 image, for a copy (DESIGN.md).
"""

from __future__ import annotations

from functools import cache
from typing import Any

from cyclonedds.core import Policy, Qos, WaitSet
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct, make_idl_struct
from cyclonedds.idl import annotations as idl_annotations
from cyclonedds.idl import types as idl_types
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic as DdsTopic
from cyclonedds.util import duration
from rosbags.typesys.store import Nodetype

from real.config import QosProfile, Topic
from real.messages import TYPESTORE
from real.transport import Sample, Transport

_BASE = {"bool": bool, "byte": idl_types.byte, "octet": idl_types.byte, "char": idl_types.uint8,
         "int8": idl_types.int8, "uint8": idl_types.uint8, "int16": idl_types.int16, "uint16": idl_types.uint16,
         "int32": idl_types.int32, "uint32": idl_types.uint32, "int64": idl_types.int64,
         "uint64": idl_types.uint64, "float32": idl_types.float32, "float64": idl_types.float64}


def dds_topic_name(ros_topic: str) -> str:
    """/camera/depth/image_rect_raw -> rt/camera/depth/image_rect_raw"""
    return "rt/" + ros_topic.lstrip("/")


def dds_type_name(ros_type: str) -> str:
    """sensor_msgs/msg/Image -> sensor_msgs::msg::dds_::Image_"""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def _field_type(node: tuple) -> Any:
    kind, spec = node
    if kind == Nodetype.BASE:
        name, bound = spec
        if name == "string":
            return idl_types.bounded_str[bound] if bound else str
        return _BASE[name]
    if kind == Nodetype.NAME:
        return _mirror(spec)
    sub, size = spec
    if kind == Nodetype.ARRAY:
        return idl_types.array[_field_type(sub), size]
    return idl_types.sequence[_field_type(sub), size] if size else idl_types.sequence[_field_type(sub)]


@cache
def _mirror(ros_type: str) -> type[IdlStruct]:
    """A final cyclonedds struct with the ROS message's DDS name and fields (what discovery announces)."""
    fields = {name: _field_type(node) for name, node in TYPESTORE.fielddefs[ros_type][1]}
    if not fields:  # empty ROS messages carry one dummy byte on the wire
        fields = {"structure_needs_at_least_one_member": idl_types.uint8}
    cls = make_idl_struct(ros_type.replace("/", "_"), dds_type_name(ros_type), fields)
    return idl_annotations.final(cls)


@cache
def raw_sample_type(ros_type: str) -> type[IdlStruct]:
    """The mirror type whose samples are the typestore's CDR bytes, both ways."""
    base = _mirror(ros_type)

    def serialize(self, buffer=None, endianness=None, use_version_2=None) -> bytes:
        return self.cdr

    @classmethod
    def deserialize(cls, data: bytes, has_header: bool = True, use_version_2=None):
        sample = cls.__new__(cls)
        sample.cdr = bytes(data)
        return sample

    return type(base.__name__ + "Raw", (base,), {"serialize": serialize, "deserialize": deserialize,
                                                 "__module__": __name__})


def raw_sample(ros_type: str, cdr: bytes) -> IdlStruct:
    sample = raw_sample_type(ros_type).__new__(raw_sample_type(ros_type))
    sample.cdr = cdr
    return sample


def dds_qos(profile: QosProfile) -> Qos:
    reliability = (Policy.Reliability.Reliable(duration(seconds=1)) if profile.reliability == "reliable"
                   else Policy.Reliability.BestEffort)
    durability = (Policy.Durability.TransientLocal if profile.durability == "transient_local"
                  else Policy.Durability.Volatile)
    return Qos(reliability, durability, Policy.History.KeepLast(profile.depth),
               Policy.DataRepresentation(use_cdrv0_representation=True))


class DdsTransport(Transport):
    """A ROS 2 participant in one DDS domain, with no ROS installed."""

    def __init__(self, domain_id: int = 0):
        self.participant = DomainParticipant(domain_id)
        self._topics: dict[str, tuple[DdsTopic, str]] = {}
        self._writers: dict[str, DataWriter] = {}
        self._readers: dict[str, DataReader] = {}
        self._waitset = WaitSet(self.participant)

    def _topic(self, name: str, ros_type: str) -> DdsTopic:
        known = self._topics.get(name)
        if known is not None:
            if known[1] != ros_type:
                raise ValueError(f"{name}: already used with {known[1]}, not {ros_type}")
            return known[0]
        topic = DdsTopic(self.participant, dds_topic_name(name), raw_sample_type(ros_type))
        self._topics[name] = (topic, ros_type)
        return topic

    def advertise(self, topic: Topic, ros_type: str) -> None:
        if topic.name not in self._writers:
            self._writers[topic.name] = DataWriter(self.participant, self._topic(topic.name, ros_type),
                                                   qos=dds_qos(topic.qos))

    def subscribe(self, topic: Topic, ros_type: str) -> None:
        if topic.name not in self._readers:
            reader = DataReader(self.participant, self._topic(topic.name, ros_type), qos=dds_qos(topic.qos))
            self._readers[topic.name] = reader
            self._waitset.attach(reader)

    def publish_raw(self, topic: str, data: bytes, time_ns: int) -> None:
        writer = self._writers.get(topic)
        if writer is None:
            raise KeyError(f"{topic}: advertise the topic before publishing")
        writer.write(raw_sample(self._topics[topic][1], data), timestamp=int(time_ns))

    def matched(self, topic: str) -> int:
        """Subscribers matched to our writer on `topic` (or publishers matched to our reader)."""
        if topic in self._writers:
            return len(self._writers[topic].get_matched_subscriptions())
        if topic in self._readers:
            return len(self._readers[topic].get_matched_publications())
        return 0

    def receive(self, timeout_s: float) -> list[Sample]:
        out = self._take_all()
        if not out and self._readers:
            self._waitset.wait(duration(seconds=max(timeout_s, 0.0)))
            out = self._take_all()
        return out

    def _take_all(self) -> list[Sample]:
        out = []
        for name, reader in self._readers.items():
            ros_type = self._topics[name][1]
            for sample in reader.take(N=256):
                if getattr(sample, "cdr", None) is None:  # an invalid sample (a disposal notice)
                    continue
                out.append(Sample(name, ros_type, sample.cdr, int(sample.sample_info.source_timestamp)))
        out.sort(key=lambda r: r.time_ns)
        return out

    def close(self) -> None:
        for reader in self._readers.values():
            self._waitset.detach(reader)
        self._readers.clear()
        self._writers.clear()
        self._topics.clear()
