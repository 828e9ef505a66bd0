"""What DDS discovery reports on a domain, and the usual reasons why nothing arrives.

Every DDS participant announces itself and its endpoints (topic name, type name, QoS) on the builtin
discovery topics; ROS 2 adds which node owns which endpoint on `ros_discovery_info`. A `GraphWatcher`
keeps that picture for one participant; `diagnose` turns it into findings: a type-name mismatch (the
endpoints never match), a reliable subscriber on a best-effort publisher, a transient-local subscriber on
a volatile publisher, a subscriber with no publisher, the wanted topics on another domain, and receive
buffers too small for large images. `twin ros doctor` prints them; the live transports warn with them.
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from cyclonedds.builtin import (
    BuiltinDataReader,
    BuiltinTopicDcpsParticipant,
    BuiltinTopicDcpsPublication,
    BuiltinTopicDcpsSubscription,
)
from cyclonedds.core import DDSException, InstanceState, Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic as DdsTopic
from cyclonedds.util import duration

from real.messages import TYPESTORE

log = logging.getLogger(__name__)

DISCOVERY_INFO_TOPIC = "ros_discovery_info"
DISCOVERY_INFO_TYPE = "rmw_dds_common/msg/ParticipantEntitiesInfo"
DISCOVERY_INFO_QOS = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                         Policy.History.KeepLast(1), Policy.DataRepresentation(use_cdrv0_representation=True))
"""What rmw_fastrtps and rmw_cyclonedds use for the node-to-endpoint map."""

_ROS_TYPE = re.compile(r"^(\w+)::(msg|srv|action)::dds_::(\w+)_$")
_ROS_PREFIXES = {"rt": "topic", "rq": "service request", "rr": "service reply"}


def ros_topic_name(dds_topic: str) -> str | None:
    """rt/camera/depth -> /camera/depth; None for a DDS topic that is not a ROS 2 topic."""
    prefix, _, rest = dds_topic.partition("/")
    return "/" + rest if prefix == "rt" and rest else None


def ros_type_name(dds_type: str) -> str | None:
    """sensor_msgs::msg::dds_::Image_ -> sensor_msgs/msg/Image; None for a name ROS 2 does not use."""
    m = _ROS_TYPE.match(dds_type)
    return f"{m[1]}/{m[2]}/{m[3]}" if m else None


QOS_POLICY_NAMES = {2: "DURABILITY", 3: "PRESENTATION", 4: "DEADLINE", 5: "LATENCY_BUDGET", 6: "OWNERSHIP",
                    8: "LIVELINESS", 11: "RELIABILITY", 12: "DESTINATION_ORDER", 23: "DATA_REPRESENTATION"}
"""DDS QoS policy ids as incompatible-QoS statuses report them."""


def _qos_names(qos: Qos) -> tuple[str, str, int]:
    reliability = "reliable" if isinstance(qos[Policy.Reliability], Policy.Reliability.Reliable) else "best_effort"
    durability = {Policy.Durability.TransientLocal: "transient_local", Policy.Durability.Transient: "transient",
                  Policy.Durability.Persistent: "persistent"}.get(qos[Policy.Durability], "volatile")
    history = qos[Policy.History]
    depth = int(getattr(history, "depth", 0)) if history is not None else 1
    return reliability, durability, depth


@dataclass(frozen=True)
class Endpoint:
    """One publisher or subscriber as discovery announced it."""

    kind: Literal["publisher", "subscriber"]
    """Which side it is."""
    dds_topic: str
    """The DDS topic name (ROS topics are `rt/<name>`)."""
    type_name: str
    """The DDS type name announced (ROS 2 expects `pkg::msg::dds_::Name_`)."""
    reliability: str
    """reliable or best_effort."""
    durability: str
    """volatile or transient_local (or transient / persistent)."""
    depth: int
    """History depth (keep-last)."""
    key: str
    """The endpoint's GUID."""
    participant: str
    """The owning participant's GUID."""

    @property
    def topic(self) -> str:
        """The ROS name where it is a ROS topic, else the DDS name."""
        return ros_topic_name(self.dds_topic) or self.dds_topic

    @property
    def ros_type(self) -> str | None:
        return ros_type_name(self.type_name)

    def qos_text(self) -> str:
        return f"{self.reliability}, {self.durability}, depth {self.depth}"


@dataclass
class Participant:
    """One DDS participant (a process, or one of its contexts) on the domain."""

    key: str
    """Its GUID."""
    process: str = ""
    """Host and process as it announced them (where it did)."""
    nodes: list[str] = field(default_factory=list)
    """The ROS 2 nodes it holds (from ros_discovery_info)."""
    local: bool = False
    """This process's own participant."""

    def label(self) -> str:
        who = ", ".join(self.nodes) if self.nodes else "no ROS node"
        return f"{who} [{self.process or 'process unknown'}]"


@dataclass
class DomainGraph:
    """What discovery knows about one domain at one moment."""

    domain_id: int
    """The DDS domain (ROS_DOMAIN_ID)."""
    participants: dict[str, Participant] = field(default_factory=dict)
    """By GUID."""
    endpoints: list[Endpoint] = field(default_factory=list)
    """Every user endpoint (builtin discovery endpoints left out)."""
    endpoint_nodes: dict[str, str] = field(default_factory=dict)
    """Endpoint GUID -> ROS node name, where ros_discovery_info told."""

    def ros_topics(self) -> dict[str, list[Endpoint]]:
        """ROS 2 topics (rt/...) by name, each with its endpoints; services and DDS-only topics left out."""
        out: dict[str, list[Endpoint]] = {}
        for e in self.endpoints:
            if ros_topic_name(e.dds_topic) is not None:
                out.setdefault(e.topic, []).append(e)
        return dict(sorted(out.items()))

    def owner(self, e: Endpoint) -> str:
        """Who holds an endpoint: its node, else its participant's process."""
        node = self.endpoint_nodes.get(e.key)
        if node:
            return node
        p = self.participants.get(e.participant)
        return p.label() if p else e.participant

    def remote(self) -> list[Participant]:
        return [p for p in self.participants.values() if not p.local]


def _guid(value) -> str:
    return str(value)


def _gid_text(data: Iterable[int]) -> str:
    """An rmw Gid (the first 16 bytes are the DDS GUID) in the UUID form cyclonedds prints."""
    import uuid

    return str(uuid.UUID(bytes=bytes(bytearray(data))[:16]))


class GraphWatcher:
    """Discovery readers on a participant; `graph()` returns what they have seen so far."""

    def __init__(self, participant: DomainParticipant, domain_id: int):
        from real.dds import raw_sample_type

        self.participant, self.domain_id = participant, domain_id
        self._own = _guid(participant.guid)
        self._readers = {kind: BuiltinDataReader(participant, topic) for kind, topic in (
            ("participant", BuiltinTopicDcpsParticipant), ("publisher", BuiltinTopicDcpsPublication),
            ("subscriber", BuiltinTopicDcpsSubscription))}
        info_topic = DdsTopic(participant, DISCOVERY_INFO_TOPIC, raw_sample_type(DISCOVERY_INFO_TYPE))
        qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.TransientLocal,
                  Policy.History.KeepLast(256), Policy.DataRepresentation(use_cdrv0_representation=True))
        self._info_reader = DataReader(participant, info_topic, qos=qos)
        self._participants: dict[str, Participant] = {}
        self._endpoints: dict[str, Endpoint] = {}
        self._nodes: dict[str, list[str]] = {}  # participant GUID -> node names
        self._endpoint_nodes: dict[str, str] = {}

    def _take(self) -> None:
        alive = InstanceState.Alive
        for s in self._readers["participant"].take(N=1024):
            key = _guid(s.key)
            if s.sample_info.instance_state != alive:
                self._participants.pop(key, None)
                continue
            props = {p.key: p.value for p in s.qos if isinstance(p, Policy.Property)}
            host = props.get("__Hostname") or props.get("fastdds.physical_data.host", "").split(":")[0]
            pid = props.get("__Pid") or props.get("fastdds.physical_data.process", "")
            name = props.get("__ProcessName", "")
            process = " ".join(x for x in (name, f"pid {pid}" if pid else "", f"on {host}" if host else "") if x)
            self._participants[key] = Participant(key, process, local=key == self._own)
        for kind in ("publisher", "subscriber"):
            for s in self._readers[kind].take(N=4096):
                key = _guid(s.key)
                if s.sample_info.instance_state != alive:
                    self._endpoints.pop(key, None)
                    continue
                if s.topic_name.startswith("DCPS"):
                    continue  # cyclonedds' own builtin endpoints
                reliability, durability, depth = _qos_names(s.qos)
                self._endpoints[key] = Endpoint(kind, s.topic_name, s.type_name, reliability, durability, depth, key,
                                                _guid(s.participant_key))
        for s in self._info_reader.take(N=256):
            cdr = getattr(s, "cdr", None)
            if cdr is None:
                continue
            try:
                info = TYPESTORE.deserialize_cdr(cdr, DISCOVERY_INFO_TYPE)
            except Exception:
                continue
            owner = _gid_text(info.gid.data)
            names = []
            for node in info.node_entities_info_seq:
                name = (node.node_namespace.rstrip("/") + "/" + node.node_name)
                names.append(name)
                for gid in [*node.reader_gid_seq, *node.writer_gid_seq]:
                    self._endpoint_nodes[_gid_text(gid.data)] = name
            self._nodes[owner] = names

    def graph(self) -> DomainGraph:
        self._take()
        participants = {}
        for key, p in self._participants.items():
            participants[key] = Participant(p.key, p.process, list(self._nodes.get(key, [])), p.local)
        endpoints = sorted(self._endpoints.values(), key=lambda e: (e.topic, e.kind))
        return DomainGraph(self.domain_id, participants, endpoints,
                           dict(self._endpoint_nodes))

    def close(self) -> None:
        self._readers.clear()


DISCOVERY_WAIT_S = 4.0
"""Long enough to hear node names: Fast DDS sends its transient-local history after its first heartbeat (3 s)."""


SAFE_DOMAIN_MAX = 101
"""The highest domain id ROS 2 calls safe on Linux: its well-known ports lie below the kernel's default
ephemeral range (32768-60999)."""


def domain_ports(domain_id: int) -> tuple[int, int]:
    """The UDP ports every cyclonedds participant on a domain binds, shared: discovery and user-data multicast
    (the DDSI-RTPS port mapping; its unicast ports are the kernel's pick)."""
    base = 7400 + 250 * domain_id
    return base, base + 1


def ephemeral_ports(path: Path = Path("/proc/sys/net/ipv4/ip_local_port_range")) -> tuple[int, int] | None:
    """The kernel's range for outgoing sockets' ports (None where it cannot be read)."""
    try:
        low, high = path.read_text().split()
        return int(low), int(high)
    except (OSError, ValueError):
        return None


def join_domain(domain_id: int) -> DomainParticipant:
    """A cyclonedds participant on `domain_id`, or an OSError that names the domain and its ports."""
    try:
        return DomainParticipant(domain_id)
    except DDSException as e:
        ports = domain_ports(domain_id)
        hint = (f"another program may hold UDP port {ports[0]} or {ports[1]} without sharing it (cyclonedds then "
                f"prints 'address in use')")
        ephemeral = ephemeral_ports()
        if ephemeral and ephemeral[0] <= ports[1] and ports[0] <= ephemeral[1]:
            hint += (f"; they lie in the kernel's ephemeral range {ephemeral[0]}-{ephemeral[1]}, where any "
                     f"program's outgoing socket can take them: use a domain id of {SAFE_DOMAIN_MAX} or below, as "
                     f"ROS 2 advises, or try again")
        raise OSError(f"DDS domain {domain_id}: cyclonedds could not create a participant ({e}); {hint}") from None


def discover(domain_id: int, wait_s: float = DISCOVERY_WAIT_S) -> DomainGraph:
    """A fresh participant on `domain_id`, listening for `wait_s` seconds: what is on that domain."""
    participant = join_domain(domain_id)
    watcher = GraphWatcher(participant, domain_id)
    time.sleep(max(wait_s, 0.0))
    graph = watcher.graph()
    watcher.close()
    return graph


def scan_domains(domains: Iterable[int], wait_s: float = DISCOVERY_WAIT_S) -> dict[int, DomainGraph]:
    """One listening participant per domain, all at once (each costs a few milliseconds). The first domain
    must be joined; another that cannot be is left out with a warning."""
    watchers = {}
    for i, d in enumerate(dict.fromkeys(domains)):
        try:
            watchers[d] = GraphWatcher(join_domain(d), d)
        except OSError as e:
            if i == 0:
                raise
            log.warning("not scanned: %s", e)
    time.sleep(max(wait_s, 0.0))
    return {d: w.graph() for d, w in watchers.items()}


# --- diagnosis -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Finding:
    """One thing the doctor noticed."""

    level: Literal["error", "warning", "info"]
    """error: no data can flow as things stand; warning: some will not; info: worth knowing."""
    code: str
    """What kind of fault: type_mismatch, not_ros_type, reliability, durability, no_publisher, wrong_domain,
    no_peers or buffers."""
    topic: str
    """The ROS topic it is about ('' for the domain)."""
    text: str
    """What is wrong, and the fix."""

    def __str__(self) -> str:
        return f"{self.level.upper():7s} {self.topic + ': ' if self.topic else ''}{self.text}"


def topic_findings(graph: DomainGraph, topic: str, endpoints: list[Endpoint]) -> list[Finding]:
    """Why endpoints on one topic may not match: type names, QoS, a missing publisher."""
    out = []
    pubs = [e for e in endpoints if e.kind == "publisher"]
    subs = [e for e in endpoints if e.kind == "subscriber"]
    types = sorted({e.type_name for e in endpoints})
    if len(types) > 1:
        sides = "; ".join(f"{t} by " + ", ".join(sorted({f"{e.kind} {graph.owner(e)}" for e in endpoints
                                                         if e.type_name == t})) for t in types)
        out.append(Finding("error", "type_mismatch", topic,
                           f"type-name mismatch: {sides}. Endpoints with different type names never match; "
                           f"every side must announce the ROS name (pkg::msg::dds_::Name_)"))
    for t in types:
        if ros_type_name(t) is None:
            out.append(Finding("error", "not_ros_type", topic,
                               f"type name {t!r} is not a ROS 2 type name (pkg::msg::dds_::Name_): ROS 2 nodes "
                               f"will not match it"))
    for s in subs:
        for p in pubs:
            if s.type_name != p.type_name:
                continue
            if s.reliability == "reliable" and p.reliability == "best_effort":
                out.append(Finding("warning", "reliability", topic,
                                   f"reliable subscriber {graph.owner(s)} cannot match best-effort publisher "
                                   f"{graph.owner(p)}: subscribe best effort (qos_profile_sensor_data) or "
                                   f"publish reliable"))
            if s.durability == "transient_local" and p.durability == "volatile":
                out.append(Finding("warning", "durability", topic,
                                   f"transient-local subscriber {graph.owner(s)} cannot match volatile publisher "
                                   f"{graph.owner(p)}"))
    if subs and not pubs:
        who = ", ".join(sorted({graph.owner(s) for s in subs}))
        out.append(Finding("warning", "no_publisher", topic,
                           f"subscribed to ({who}) but nobody publishes it on domain {graph.domain_id}"))
    return out


def receive_buffer_findings(proc: Path = Path("/proc/sys/net/core")) -> list[Finding]:
    """Kernel UDP receive buffers: stock Fast DDS subscribers get rmem_default, and a large image sent over
    UDP (848x480 16UC1 is 814 KB) overflows a small one in a burst, so its fragments are dropped."""
    try:
        default = int((proc / "rmem_default").read_text())
        maximum = int((proc / "rmem_max").read_text())
    except (OSError, ValueError):
        return []
    if default >= 4 * 1024 * 1024:
        return []
    return [Finding("warning", "buffers", "",
                    f"net.core.rmem_default is {default // 1024} KiB (rmem_max {maximum // 1024} KiB): ROS 2 "
                    f"subscribers on this machine that use Fast DDS over UDP (any peer not in their own DDS "
                    f"vendor's shared memory) drop most images larger than that. Raise it as the ROS 2 DDS tuning "
                    f"guide says: sudo sysctl -w net.core.rmem_max=16777216 net.core.rmem_default=16777216")]


def diagnose(graph: DomainGraph, wanted: Iterable[str] = (), others: dict[int, DomainGraph] | None = None,
             check_buffers: bool = True) -> list[Finding]:
    """Everything the doctor flags on `graph`; `wanted` topics should have a publisher, `others` are
    other domains scanned (to tell a wrong ROS_DOMAIN_ID)."""
    out: list[Finding] = []
    topics = graph.ros_topics()
    for topic, endpoints in topics.items():
        out += topic_findings(graph, topic, endpoints)
    wanted = list(wanted)
    missing = [t for t in wanted if not any(e.kind == "publisher" for e in topics.get(t, []))]
    for t in missing:
        if not any(f.topic == t for f in out):
            out.append(Finding("warning", "no_publisher", t, f"no publisher on domain {graph.domain_id}"))
    if others:
        elsewhere = {d: g for d, g in others.items() if d != graph.domain_id and g.remote()}
        if elsewhere and (not graph.remote() or missing):
            for d, g in sorted(elsewhere.items()):
                has = sorted(t for t, eps in g.ros_topics().items() if t in (missing or wanted) and
                             any(e.kind == "publisher" for e in eps))
                what = (f"publishes {', '.join(has)}" if has else
                        "has " + (", ".join(sorted(g.ros_topics())[:6]) or "no topics"))
                level = "error" if has else "warning" if not graph.remote() else "info"
                out.append(Finding(level, "wrong_domain", "",
                                   f"domain {d} has {len(g.remote())} participant(s) and {what}: wrong domain? "
                                   f"use --domain-id {d} (or export ROS_DOMAIN_ID={d})"))
    if not graph.remote():
        out.append(Finding("info", "no_peers", "",
                           f"no other participant on domain {graph.domain_id} (is the peer running, on this domain, "
                           f"and reachable by multicast?)"))
    if check_buffers:
        out += receive_buffer_findings()
    return out


def format_graph(graph: DomainGraph) -> str:
    """Participants, then every ROS topic with its types, publishers and subscribers and their QoS."""
    lines = [f"domain {graph.domain_id}: {len(graph.remote())} participant(s) besides this one"]
    for p in sorted(graph.remote(), key=lambda p: p.label()):
        lines.append(f"  participant {p.key}: {p.label()}")
    topics = graph.ros_topics()
    lines.append(f"{len(topics)} ROS topic(s)")
    for topic, endpoints in topics.items():
        types = sorted({e.ros_type or e.type_name for e in endpoints})
        lines.append(f"  {topic}  [{', '.join(types)}]")
        for e in sorted(endpoints, key=lambda e: (e.kind, graph.owner(e))):
            lines.append(f"    {e.kind:10s} {graph.owner(e)}: {e.qos_text()}"
                         + (f"  (type {e.type_name})" if len(types) > 1 else ""))
    services = {e.dds_topic for e in graph.endpoints if e.dds_topic.split("/")[0] in ("rq", "rr")}
    if services:
        lines.append(f"(and {len(services)} service endpoints)")
    return "\n".join(lines)
