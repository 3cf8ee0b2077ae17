"""flatfloor's nodes as ROS 2 nodes over rmw_zenoh (``--ros2``).

ROS 2's Zenoh middleware, rmw_zenoh, lays its graph out on Zenoh as documented in its design
document (ros2/rmw_zenoh, ``docs/design.md``); with ``--ros2`` flatfloor speaks that layout,
so ``ros2 node list``, ``ros2 topic echo`` and any rmw_zenoh node see flatfloor's nodes and
talk to them:

- a topic or service is the key ``<domain_id>/<fully qualified name>/<DDS type name>/<type
  hash>`` (:func:`topic_keyexpr`), e.g.
  ``0/mocap/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_…``; the hash is REP-2011's
  (:mod:`flatfloor.messages.type_hash`), or ``TypeHashNotSupported`` under Humble;
- every node, publisher, subscription, service server and client declares a liveliness
  token ``@ros2_lv/<domain>/<session id>/<node id>/<entity id>/<NN|MP|MS|SS|SC>/<enclave>/
  <namespace>/<node name>[/<topic>/<type>/<hash>/<qos>]`` (:class:`Ros2Node`), names
  mangled (``/`` → ``%``, empty → ``%``);
- every sample, request and reply carries the attachment: int64 sequence number, int64
  source timestamp [ns since the epoch], one byte 16, the 16-byte GID, little-endian
  (:func:`pack_attachment`);
- a service is a complete queryable; a client gets with target ``ALL_COMPLETE``.

What goes on which topic (:func:`wire_parts`, :func:`views_of`): each flatfloor message is
published as its ROS 2 type (standard where one holds it: ``sensor_msgs/JointState`` for the
wheel encoder, ``flatfloor_msgs`` otherwise), except the motion capture, which is published
as a motion-capture system does, ``geometry_msgs/PoseStamped`` on ``/mocap/pose`` and
``geometry_msgs/TwistStamped`` on ``/mocap/twist``; a reader of the motion capture takes a
pose with the twist of the same stamp, or a pose alone (velocity unknown, NaN). The standard
views go beside: ``/tf`` (``tf2_msgs/TFMessage``) of the truth, ``/observer/odom``
(``nav_msgs/Odometry``) of the estimate, ``/planner/path`` (``nav_msgs/Path``) of the plan.

The Zenoh release goes with the ROS 2 distribution (:data:`ZENOH_OF_DISTRO`); the design
document of the project (``docs/ros2.md``) tells how to install the matching one.
"""

from __future__ import annotations

import hashlib
import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from flatfloor.errors import ConfigError
from flatfloor.messages import topics
from flatfloor.messages.ros import (
    PATH_TYPE,
    TF_TYPE,
    encoder_for,
    mocap_parts,
    odometry_message,
    path_message,
    ros_type,
    tf_message,
)
from flatfloor.messages.type_hash import dds_type_name, service_type_hash, type_hash
from flatfloor.messages.types import (
    Message,
    MocapPose,
    PlannedTrajectory,
    PlatformState,
    StateEstimate,
)

ADMIN_SPACE = "@ros2_lv"
"""The liveliness tokens' prefix (a Zenoh verbatim chunk)."""
DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
"""rmw_zenoh's router endpoint (``ros2 run rmw_zenoh_cpp rmw_zenohd``) on this computer."""
HASH_NOT_SUPPORTED = "TypeHashNotSupported"
"""What Humble's rmw_zenoh writes where later distributions write the type hash."""
DISTROS = ("humble", "jazzy", "kilted", "rolling")
"""The ROS 2 distributions with an rmw_zenoh."""
ZENOH_OF_DISTRO = {"humble": "1.6.2", "jazzy": "1.6.2", "kilted": "1.6.2", "rolling": "1.10"}
"""The Zenoh release each distribution's rmw_zenoh is built on (the ``eclipse-zenoh`` to
install beside it: the extras ``flatfloor[ros2-humble]`` …)."""
GLOBAL_NAMES = frozenset({"/clock"})
"""Names a node's namespace does not go in front of (the one clock of the graph)."""
DEFAULT_DEPTH = 10
"""The history depth of rmw's default QoS profile."""
GID_SIZE = 16
_ATTACHMENT = struct.Struct("<qqB16s")
ATTACHMENT_SIZE = _ATTACHMENT.size
"""33 bytes: int64 sequence number, int64 timestamp, the GID's length (16) and the GID."""


def default_domain_id() -> int:
    """``$ROS_DOMAIN_ID``, or 0; a :class:`ConfigError` if it is set but not 0–232."""
    raw = os.environ.get("ROS_DOMAIN_ID", "").strip()
    return 0 if not raw else check_domain_id(raw, "ROS_DOMAIN_ID")


def check_domain_id(value: str | int, where: str = "--domain-id") -> int:
    """A ROS 2 domain id (0–232); a one-line :class:`ConfigError` naming ``where``."""
    try:
        d = int(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {value!r} is not a domain id (an integer 0-232)") from None
    if not 0 <= d <= 232:
        raise ConfigError(f"{where}: {d} is out of range (ROS 2 domain ids are 0-232)")
    return d


def default_distro() -> str:
    """``$ROS_DISTRO`` when it is one of :data:`DISTROS`, else ``jazzy``."""
    d = os.environ.get("ROS_DISTRO", "").strip().lower()
    return d if d in DISTROS else "jazzy"


# ----------------------------------------------------------------------------- names


def mangle(name: str) -> str:
    """A name in a liveliness token: every ``/`` → ``%``; an empty name (or ``/``) → ``%``."""
    return "%" if name in ("", "/") else name.replace("/", "%")


def fully_qualified(name: str, namespace: str = "") -> str:
    """The fully qualified name of a topic or service: ``/ns/name`` (an absolute name is
    kept)."""
    if name.startswith("/"):
        return name
    ns = namespace.strip("/")
    return f"/{ns}/{name}" if ns else f"/{name}"


def topic_keyexpr(domain_id: int, fq_name: str, dds_name: str, type_hash_: str) -> str:
    """``<domain_id>/<fully qualified name, no leading />/<DDS type name>/<type hash>``."""
    return f"{domain_id}/{fq_name.strip('/')}/{dds_name}/{type_hash_}"


def node_token(domain_id: int, session_id: str, node_id: int, namespace: str, node: str,
               enclave: str = "") -> str:
    """A node's liveliness token: ``@ros2_lv/<domain>/<session id>/<node id>/<node id>/NN/
    <enclave>/<namespace>/<node name>`` (enclave and namespace mangled)."""
    return (f"{ADMIN_SPACE}/{domain_id}/{session_id}/{node_id}/{node_id}/NN/"
            f"{mangle(enclave)}/{mangle(namespace)}/{node}")


def entity_token(domain_id: int, session_id: str, node_id: int, entity_id: int, kind: str,
                 namespace: str, node: str, fq_name: str, dds_name: str, type_hash_: str,
                 qos: str, enclave: str = "") -> str:
    """A publisher's (``MP``), subscription's (``MS``), service server's (``SS``) or
    client's (``SC``) liveliness token: the node's fields, then ``<mangled qualified name>/
    <type name>/<type hash>/<qos>``."""
    if kind not in ("MP", "MS", "SS", "SC"):
        raise ValueError(f"entity kind {kind!r}: one of MP, MS, SS, SC")
    return (f"{ADMIN_SPACE}/{domain_id}/{session_id}/{node_id}/{entity_id}/{kind}/"
            f"{mangle(enclave)}/{mangle(namespace)}/{node}/{mangle(fq_name)}/{dds_name}/"
            f"{type_hash_}/{qos}")


def qos_keyexpr(*, reliable: bool = True, transient_local: bool = False,
                keep_all: bool = False, depth: int = DEFAULT_DEPTH) -> str:
    """A QoS profile in a token's compact form: ``reliability:durability:history,depth:
    deadline:lifespan:liveliness``, each field empty where it is rmw's default (reliable,
    volatile, keep last, infinite deadline and lifespan, automatic liveliness); the default
    profile is ``::,10:,:,:,,``."""
    reliability = "" if reliable else "2"
    durability = "1" if transient_local else ""
    history = "2," if keep_all else f",{depth}"
    return f"{reliability}:{durability}:{history}:,:,:,,"


def pack_attachment(seq: int, gid: bytes, timestamp_ns: int | None = None) -> bytes:
    """The attachment of a sample, request or reply (:data:`ATTACHMENT_SIZE` bytes)."""
    if len(gid) != GID_SIZE:
        raise ValueError(f"a GID has {GID_SIZE} bytes, not {len(gid)}")
    ts = time.time_ns() if timestamp_ns is None else timestamp_ns
    return _ATTACHMENT.pack(seq, ts, GID_SIZE, gid)


def unpack_attachment(raw: bytes) -> tuple[int, int, bytes] | None:
    """(sequence number, timestamp [ns], GID) of an attachment; None if it is not one."""
    if len(raw) != ATTACHMENT_SIZE or raw[16] != GID_SIZE:
        return None
    seq, ts, _, gid = _ATTACHMENT.unpack(raw)
    return int(seq), int(ts), bytes(gid)


# ----------------------------------------------------------------------------- types


def srv_type_name(name: str) -> str:
    """``pkg/srv/Name`` of a service type given as ``pkg/Name`` or ``pkg/srv/Name``."""
    parts = name.split("/")
    return f"{parts[0]}/srv/{parts[-1]}"


@dataclass(frozen=True)
class WirePart:
    """One ROS 2 topic a message goes out on.

    topic : the topic name (relative names are put in the node's namespace)
    ros_type : its ROS 2 type, ``pkg/Type``
    encode : message → the CDR bytes of that type
    """

    topic: str
    ros_type: str
    encode: Callable[[Any], bytes]


def twist_topic(pose_topic: str) -> str:
    """The topic of the motion capture's velocity beside its pose: ``/mocap/pose`` →
    ``/mocap/twist`` (any other name: ``<name>_twist``)."""
    head, _, last = pose_topic.rpartition("/")
    return f"{head}/twist" if last == "pose" else f"{pose_topic}_twist"


def wire_parts(topic: str, msg_type: type[Message]) -> list[WirePart]:
    """What a message of ``msg_type`` published on ``topic`` is on a ROS 2 graph, in the
    order published: its own ROS 2 type on the topic, except the motion capture
    (``geometry_msgs/TwistStamped`` on :func:`twist_topic`, then ``geometry_msgs/
    PoseStamped`` on the topic: a reader holding the pose has its twist)."""
    if msg_type is MocapPose:
        return [WirePart(twist_topic(topic), "geometry_msgs/TwistStamped",
                         lambda m: mocap_parts(m)[1]),
                WirePart(topic, "geometry_msgs/PoseStamped", lambda m: mocap_parts(m)[0])]
    return [WirePart(topic, ros_type(msg_type), encoder_for(msg_type))]


def views_of(topic: str, msg_type: type[Message]) -> list[WirePart]:
    """The standard views published beside a message: ``/tf`` of the truth, ``…/odom``
    (``nav_msgs/Odometry``) of the estimate, ``/planner/path`` of the plan."""
    if msg_type is PlatformState and topic == topics.TRUTH_STATE:
        return [WirePart(topics.TF, TF_TYPE, tf_message)]
    if msg_type is StateEstimate:
        head = topic.rpartition("/")[0]
        return [WirePart(f"{head}/odom", "nav_msgs/Odometry", odometry_message)]
    if msg_type is PlannedTrajectory:
        return [WirePart(topics.PLANNER_PATH, PATH_TYPE, path_message)]
    return []


# ----------------------------------------------------------------------------- the graph


@dataclass(frozen=True)
class Ros2Options:
    """How flatfloor joins a ROS 2 graph.

    domain_id : ``ROS_DOMAIN_ID`` (0–232)
    router : the Zenoh router's endpoint (rmw_zenoh's: :data:`DEFAULT_ROUTER`)
    distro : the ROS 2 distribution of the other nodes (Humble: no type hashes)
    namespace : the ROS namespace of flatfloor's nodes ("" or "/": none)
    run_token : in a lock-step run, what the run's GIDs are made from (so that a message
        from a publisher outside the run is told apart); "" otherwise
    """

    domain_id: int = 0
    router: str = DEFAULT_ROUTER
    distro: str = "jazzy"
    namespace: str = ""
    run_token: str = ""

    def hash_of(self, ros_type_: str) -> str:
        """The type hash of a message type in keys and tokens (Humble: not supported)."""
        return HASH_NOT_SUPPORTED if self.distro == "humble" else type_hash(ros_type_)

    def service_hash_of(self, srv: str) -> str:
        """The type hash of a service type in keys and tokens."""
        return HASH_NOT_SUPPORTED if self.distro == "humble" else service_type_hash(srv)


@dataclass
class Entity:
    """One declared ROS 2 entity: its data key, its liveliness token's key and its GID."""

    key: str
    token_key: str
    gid: bytes
    _token: Any = field(default=None, repr=False)


class Ros2Graph:
    """This process's part of the ROS 2 graph: its Zenoh session and the ids of its nodes
    and entities (one counter for both, as rmw_zenoh's context has).

    Parameters
    ----------
    session : the Zenoh session (one per process, as one rmw context)
    options : domain, distribution, namespace
    """

    def __init__(self, session: Any, options: Ros2Options) -> None:
        self.session = session
        self.options = options
        self.session_id = str(session.zid())
        self._next_id = 0
        self.nodes: list[Ros2Node] = []

    def next_id(self) -> int:
        n = self._next_id
        self._next_id += 1
        return n

    def node(self, name: str) -> Ros2Node:
        """A ROS 2 node of this process (its ``NN`` token declared now); the same object
        for the same name."""
        for n in self.nodes:
            if n.name == name:
                return n
        node = Ros2Node(self, name)
        self.nodes.append(node)
        return node

    def close(self) -> None:
        for n in self.nodes:
            n.close()
        self.nodes.clear()


class Ros2Node:
    """One ROS 2 node: its ``NN`` liveliness token and those of its entities."""

    def __init__(self, graph: Ros2Graph, name: str) -> None:
        self.graph = graph
        self.name = name
        self.node_id = graph.next_id()
        opts = graph.options
        self.namespace = "/" + opts.namespace.strip("/") if opts.namespace.strip("/") else ""
        self.token_key = node_token(opts.domain_id, graph.session_id, self.node_id,
                                    self.namespace, name)
        self._tokens = [graph.session.liveliness().declare_token(self.token_key)]
        self.entities: list[Entity] = []

    def qualify(self, name: str) -> str:
        """The fully qualified name of one of flatfloor's topics or services: the node's
        namespace, then the name (flatfloor's names, ``/cmd/thrusters``, are relative to
        it), except :data:`GLOBAL_NAMES`."""
        return name if name in GLOBAL_NAMES else fully_qualified(name.lstrip("/"),
                                                                 self.namespace)

    def _entity(self, kind: str, name: str, type_dds: str, hash_: str, qos: str,
                gid_seed: str | None = None) -> Entity:
        opts = self.graph.options
        fq = self.qualify(name)
        token_key = entity_token(opts.domain_id, self.graph.session_id, self.node_id,
                                 self.graph.next_id(), kind, self.namespace, self.name, fq,
                                 type_dds, hash_, qos)
        seed = gid_seed if gid_seed is not None else token_key
        gid = hashlib.sha256(seed.encode()).digest()[:GID_SIZE]
        e = Entity(topic_keyexpr(opts.domain_id, fq, type_dds, hash_), token_key, gid)
        e._token = self.graph.session.liveliness().declare_token(token_key)
        self.entities.append(e)
        return e

    def run_gid_seed(self, kind: str, name: str) -> str | None:
        """In a lock-step run, what a publisher's GID is made from (the run and the topic):
        every process of the run knows it; None outside one."""
        token = self.graph.options.run_token
        return f"flatfloor-run/{token}/{kind}/{name}" if token else None

    def publisher(self, topic: str, ros_type_: str, *, depth: int = DEFAULT_DEPTH,
                  transient_local: bool = False) -> Entity:
        """Declare a publisher (``MP``) of ``ros_type_`` on ``topic``."""
        return self._entity("MP", topic, dds_type_name(ros_type_),
                            self.graph.options.hash_of(ros_type_),
                            qos_keyexpr(depth=depth, transient_local=transient_local),
                            self.run_gid_seed("MP", self.qualify(topic)))

    def subscription(self, topic: str, ros_type_: str, *, depth: int = DEFAULT_DEPTH) -> Entity:
        """Declare a subscription (``MS``) of ``ros_type_`` on ``topic``."""
        return self._entity("MS", topic, dds_type_name(ros_type_),
                            self.graph.options.hash_of(ros_type_), qos_keyexpr(depth=depth))

    def service(self, name: str, srv_type: str) -> Entity:
        """Declare a service server (``SS``) of ``srv_type`` (``pkg/srv/Name``)."""
        srv = srv_type_name(srv_type)
        return self._entity("SS", name, dds_type_name(srv),
                            self.graph.options.service_hash_of(srv), qos_keyexpr())

    def client(self, name: str, srv_type: str) -> Entity:
        """Declare a service client (``SC``) of ``srv_type``."""
        srv = srv_type_name(srv_type)
        return self._entity("SC", name, dds_type_name(srv),
                            self.graph.options.service_hash_of(srv), qos_keyexpr())

    def expected_gid(self, topic: str) -> bytes | None:
        """In a lock-step run, the GID the run's publisher on ``topic`` has."""
        seed = self.run_gid_seed("MP", self.qualify(topic))
        return None if seed is None else hashlib.sha256(seed.encode()).digest()[:GID_SIZE]

    def close(self) -> None:
        for e in self.entities:
            if e._token is not None:
                e._token.undeclare()
                e._token = None
        for t in self._tokens:
            t.undeclare()
        self._tokens.clear()
