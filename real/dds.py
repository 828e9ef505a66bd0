"""Live ROS 2 over DDS without ROS: a pure-DDS peer through the cyclonedds wheel.

ROS 2 (rmw_cyclonedds, rmw_fastrtps) names a topic `/x` on the wire `rt/x`, and the type
`pkg/msg/Name` as `pkg::msg::dds_::Name_`; payloads are plain XCDR1 of final types, which is exactly
the CDR the Jazzy typestore writes. So every sample here carries the typestore's bytes: a cyclonedds
type that mirrors the ROS message (for discovery) is built from the typestore's field definitions,
and its serialiser is replaced by those bytes. That skips cyclonedds' per-element Python encoding
of `sequence<uint8>`, ~15 ms per 640x480 image, for a copy (DESIGN.md).
"""

from __future__ import annotations

import atexit
import logging
import os
import re
import tempfile
import time
from functools import cache
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from cyclonedds.core import (
    DDSException,
    InstanceState,
    Listener,
    Policy,
    Qos,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import Domain
from cyclonedds.idl import IdlStruct, make_idl_struct
from cyclonedds.idl import annotations as idl_annotations
from cyclonedds.idl import types as idl_types
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic as DdsTopic
from cyclonedds.util import duration
from rosbags.typesys.store import Nodetype

from real.config import QosProfile, Topic
from real.discovery import (
    DISCOVERY_INFO_QOS,
    DISCOVERY_INFO_TOPIC,
    DISCOVERY_INFO_TYPE,
    QOS_POLICY_NAMES,
    GraphWatcher,
    join_domain,
    topic_findings,
)
from real.messages import TYPESTORE
from real.transport import Sample, TopicInfo, Transport

log = logging.getLogger(__name__)

CHECK_AFTER_S = 3.0
"""Seconds from a new endpoint on one of our topics (ours or a peer's) to the check for peers that cannot
match it: long enough to hear the peer's node name."""
POLL_EVERY_S = 0.5
"""Seconds between looks at discovery for endpoints that came or went on our topics."""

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


def _fields(ros_type: str) -> dict[str, Any]:
    fields = {name: _field_type(node) for name, node in TYPESTORE.fielddefs[ros_type][1]}
    return fields or {"structure_needs_at_least_one_member": idl_types.uint8}  # empty messages: one dummy byte


@cache
def _mirror(ros_type: str) -> type[IdlStruct]:
    """A final cyclonedds struct with the ROS message's DDS name and fields (what discovery announces)."""
    cls = make_idl_struct(ros_type.replace("/", "_"), dds_type_name(ros_type), _fields(ros_type))
    return idl_annotations.final(cls)


@cache
def raw_sample_type(ros_type: str) -> type[IdlStruct]:
    """The mirror type whose samples are the typestore's CDR bytes, both ways.

    Its own struct, not a subclass of the mirror: cyclonedds turns a Python subclass into an inherited
    DDS struct, and that type would no longer be the ROS message (peers match on name and shape)."""
    cls = idl_annotations.final(make_idl_struct(ros_type.replace("/", "_") + "_raw", dds_type_name(ros_type),
                                                _fields(ros_type)))

    def serialize(self, buffer=None, endianness=None, use_version_2=None) -> bytes:
        return self.cdr

    def deserialize(cls, data: bytes, has_header: bool = True, use_version_2=None):
        sample = cls.__new__(cls)
        sample.cdr = bytes(data)
        return sample

    cls.serialize = serialize
    cls.deserialize = classmethod(deserialize)
    return cls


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


class RejectLog:
    """cyclonedds checks every received sample against its type and drops one whose CDR does not fit,
    saying so only in its log. This sends the domain's log (warnings) to a file and counts the drops by
    ROS topic, so malformed data from a peer is counted, not lost in stderr. One per domain per process;
    none where the user configures cyclonedds (CYCLONEDDS_URI), whose log then keeps the drops."""

    _by_domain: ClassVar[dict[int, RejectLog | None]] = {}
    _DROP = re.compile(r"deserialization (\S+) failed")

    def __init__(self, domain_id: int):
        self.path = Path(tempfile.mkstemp(prefix=f"tracktwin_dds_{domain_id}_", suffix=".log")[1])
        atexit.register(self.path.unlink, missing_ok=True)
        config = (f'<CycloneDDS><Domain id="{domain_id}"><Tracing><Verbosity>warning</Verbosity>'
                  f"<OutputFile>{self.path}</OutputFile></Tracing></Domain></CycloneDDS>")
        self.domain = Domain(domain_id, config=config)
        self._offset = 0
        self.totals: dict[str, int] = {}

    @classmethod
    def for_domain(cls, domain_id: int) -> RejectLog | None:
        """The domain's log reader; None where cyclonedds is the user's to configure or the domain already
        runs in this process without it (then cyclonedds' own stderr keeps the drops)."""
        if domain_id not in cls._by_domain:
            log_reader = None
            if not os.environ.get("CYCLONEDDS_URI"):
                try:
                    log_reader = cls(domain_id)
                except DDSException:  # a participant of this process made the domain first
                    log.info("domain %d: malformed samples are reported by cyclonedds only", domain_id)
            cls._by_domain[domain_id] = log_reader
        return cls._by_domain[domain_id]

    def read(self) -> dict[str, int]:
        """Drops so far by ROS topic (reads what the log gained since the last call)."""
        with open(self.path, "rb") as f:
            f.seek(self._offset)
            text = f.read()
        cut = text.rfind(b"\n") + 1  # a line still being written waits for the next call
        self._offset += cut
        for m in self._DROP.finditer(text[:cut].decode("utf-8", "replace")):
            dds_topic = m[1].rsplit("/", 1)[0]  # rt/cmd_vel/geometry_msgs::msg::dds_::Twist_
            topic = "/" + dds_topic[3:] if dds_topic.startswith("rt/") else dds_topic
            self.totals[topic] = self.totals.get(topic, 0) + 1
        return self.totals


class DdsTransport(Transport):
    """A ROS 2 participant in one DDS domain, with no ROS installed.

    It announces itself as the ROS 2 node `node_name` (on ros_discovery_info, as rmw implementations do),
    so `ros2 node list` and rqt_graph show it, and it warns when a peer on one of its topics offers or
    requests incompatible QoS or announces another type name: a mismatch it can see is never silent."""

    def __init__(self, domain_id: int = 0, node_name: str = "tracktwin"):
        self.domain_id, self.node_name = domain_id, node_name
        self._reject_log = RejectLog.for_domain(domain_id)
        self._rejected_before = dict(self._reject_log.read()) if self._reject_log else {}
        self._next_reject_read = 0.0
        self.participant = join_domain(domain_id)
        self._topics: dict[str, tuple[DdsTopic, str]] = {}
        self._writers: dict[str, DataWriter] = {}
        self._readers: dict[str, DataReader] = {}
        self._data_conditions: list[ReadCondition] = []
        self._waitset = WaitSet(self.participant)
        self._listener = Listener(on_requested_incompatible_qos=self._incompatible,
                                  on_offered_incompatible_qos=self._incompatible)
        self._names: dict[int, str] = {}  # entity handle -> ROS topic, for the listener
        self._watcher = None
        self._warned: set[tuple[str, str]] = set()
        self._next_check = 0.0  # 0: no check due
        self._next_poll = 0.0
        self._endpoints_seen: frozenset[str] = frozenset()  # keys of the endpoints on our topics
        self._info_writer = DataWriter(self.participant, DdsTopic(self.participant, DISCOVERY_INFO_TOPIC,
                                                                  raw_sample_type(DISCOVERY_INFO_TYPE)),
                                       qos=DISCOVERY_INFO_QOS)
        self._announce()

    # --- ROS 2 graph presence ------------------------------------------------------------------------
    def _announce(self) -> None:
        """Publishes which node owns our endpoints (rmw_dds_common/ParticipantEntitiesInfo)."""
        t = TYPESTORE.types

        def gid(entity) -> object:
            return t["rmw_dds_common/msg/Gid"](data=np.frombuffer(entity.guid.bytes, np.uint8).copy())

        node = t["rmw_dds_common/msg/NodeEntitiesInfo"](
            node_namespace="/", node_name=self.node_name,
            reader_gid_seq=[gid(r) for r in self._readers.values()],
            writer_gid_seq=[gid(w) for w in self._writers.values()])
        info = t[DISCOVERY_INFO_TYPE](gid=gid(self.participant), node_entities_info_seq=[node])
        self._info_writer.write(raw_sample(DISCOVERY_INFO_TYPE, bytes(TYPESTORE.serialize_cdr(info,
                                                                                            DISCOVERY_INFO_TYPE))))

    def _incompatible(self, entity, status) -> None:
        if entity is None:  # reported while the endpoint is still being created: the graph check names it
            self._schedule_check(0.0)
            return
        topic = self._names.get(entity._ref, "?")
        side = "subscription" if isinstance(entity, DataReader) else "publisher"
        policy = QOS_POLICY_NAMES.get(status.last_policy_id, f"policy id {status.last_policy_id}")
        self._warn(topic, f"a peer's QoS is incompatible with our {side} ({policy}): they do not match; "
                          f"`twin ros doctor` shows both sides", "incompatible_qos")

    def _warn(self, topic: str, text: str, code: str = "") -> None:
        """Logs once per topic and kind of fault (`code`; the text where none is given)."""
        key = (topic, code or text)
        if key not in self._warned:
            self._warned.add(key)
            log.warning("%s: %s", topic, text)

    def _check_graph(self) -> None:
        """Warns once about a peer on one of our topics that cannot match (type name or QoS)."""
        ours = set(self._readers) | set(self._writers)
        graph = self.discovery().graph()
        for topic, endpoints in graph.ros_topics().items():
            if topic in ours:
                for finding in topic_findings(graph, topic, endpoints):
                    if finding.code != "no_publisher":  # a silent topic is the consumer's to report
                        self._warn(topic, finding.text, finding.code)

    def discovery(self) -> GraphWatcher:
        """This participant's view of the domain (started on first use)."""
        if self._watcher is None:
            self._watcher = GraphWatcher(self.participant, self.domain_id)
        return self._watcher

    def graph(self) -> list[TopicInfo]:
        out = []
        for name, endpoints in self.discovery().graph().ros_topics().items():
            types = tuple(sorted({e.ros_type or e.type_name for e in endpoints}))
            out.append(TopicInfo(name, types, sum(e.kind == "publisher" for e in endpoints),
                                 sum(e.kind == "subscriber" for e in endpoints)))
        return out

    # --- endpoints ---------------------------------------------------------------------------------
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
            writer = DataWriter(self.participant, self._topic(topic.name, ros_type), qos=dds_qos(topic.qos),
                                listener=self._listener)
            self._writers[topic.name] = writer
            self._names[writer._ref] = topic.name
            self._announce()

    def subscribe(self, topic: Topic, ros_type: str) -> None:
        if topic.name not in self._readers:
            reader = DataReader(self.participant, self._topic(topic.name, ros_type), qos=dds_qos(topic.qos),
                                listener=self._listener)
            self._readers[topic.name] = reader
            self._names[reader._ref] = topic.name
            # The wait wakes on samples to take, not on the reader's status: a status such as "matched" stays
            # raised, and waiting on it would return at once, so receive() would spin a core and starve threads.
            condition = ReadCondition(reader, SampleState.Any | ViewState.Any | InstanceState.Any)
            self._data_conditions.append(condition)
            self._waitset.attach(condition)
            self._announce()

    def publish_raw(self, topic: str, data: bytes, time_ns: int) -> None:
        writer = self._writers.get(topic)
        if writer is None:
            raise KeyError(f"{topic}: advertise the topic before publishing")
        writer.write(raw_sample(self._topics[topic][1], data), timestamp=int(time_ns))
        self._maybe_check()

    def rejected(self) -> dict[str, int]:
        """Samples cyclonedds dropped on our subscribed topics because their CDR did not fit the type."""
        if self._reject_log is None:
            return {}
        totals = self._reject_log.read()
        out = {t: n - self._rejected_before.get(t, 0) for t, n in totals.items() if t in self._readers}
        for t, n in out.items():
            if n:
                self._warn(t, "malformed CDR from a peer: its samples do not fit the type and are dropped", "malformed")
        return {t: n for t, n in out.items() if n}

    def matched(self, topic: str) -> int:
        """Subscribers matched to our writer on `topic` (or publishers matched to our reader)."""
        if topic in self._writers:
            return len(self._writers[topic].get_matched_subscriptions())
        if topic in self._readers:
            return len(self._readers[topic].get_matched_publications())
        return 0

    def receive(self, timeout_s: float) -> list[Sample]:
        self._maybe_check()
        if self._reject_log is not None and time.monotonic() >= self._next_reject_read:
            self._next_reject_read = time.monotonic() + 1.0
            self.rejected()  # warns as soon as a peer's malformed samples are dropped
        out = self._take_all()
        if not out and self._readers:
            self._waitset.wait(duration(seconds=max(timeout_s, 0.0)))
            out = self._take_all()
        return out

    def _schedule_check(self, delay_s: float) -> None:
        """A graph check in `delay_s` seconds, unless one is due sooner."""
        due = time.monotonic() + delay_s
        self._next_check = min(self._next_check, due) if self._next_check else due

    def _maybe_check(self, closing: bool = False) -> None:
        """Checks the graph CHECK_AFTER_S after endpoints came or went on our topics, however late a peer
        joins; when `closing`, at once, so a peer seen just before the end is still checked."""
        now = time.monotonic()
        if (closing or now >= self._next_poll) and (self._readers or self._writers):
            self._next_poll = now + POLL_EVERY_S
            ours = set(self._readers) | set(self._writers)
            seen = frozenset(e.key for topic, endpoints in self.discovery().graph().ros_topics().items()
                             if topic in ours for e in endpoints)
            if seen != self._endpoints_seen:
                self._endpoints_seen = seen
                self._schedule_check(CHECK_AFTER_S)
        if self._next_check and (closing or now >= self._next_check):
            self._next_check = 0.0
            self._check_graph()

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
        self._maybe_check(closing=True)
        for condition in self._data_conditions:
            self._waitset.detach(condition)
        self._data_conditions.clear()
        self._readers.clear()
        self._writers.clear()
        self._topics.clear()
        self._watcher = None
        # Deleting the participant deletes its endpoints now, so peers see us leave at once.
        self.participant.__del__()
