"""Topics over Zenoh: ROS 2 CDR payloads on key expressions, loopback only by default.

A topic ``/cmd/thrusters`` is the Zenoh key ``cmd/thrusters`` (``<namespace>/cmd/thrusters``
with a namespace): the key a ``zenoh-bridge-ros2dds`` gives the ROS 2 topic of the same name.
The payload is the message's ROS 2 type in CDR (:mod:`flatfloor.messages.ros`, the one
mapping, shared with the MCAP log), so a topic maps one to one onto a ROS 2 topic.

Every message flatfloor publishes carries a small attachment (:data:`ATTACHMENT_MAGIC` and a
per-topic sequence number, starting at 1); the lock-step runtime uses it to know that a node
has received exactly the messages of the tick it steps. A message that cannot be decoded, has
the wrong shape or (in lock-step) comes from a publisher that is not part of the run is
rejected and counted by the :class:`TopicReader`, never fatal.

Sessions (:func:`session_config`) have multicast and gossip scouting off and listen or
connect only on the endpoints given: the runtime's router listens on
``tcp/127.0.0.1:<free port>`` and every node connects to it as a client, which listens on
nothing.

The control plane of the lock-step runtime (``_flatfloor/<node>/...`` keys, JSON payloads) is
flatfloor's own and has no ROS 2 counterpart: :class:`NodeHost` answers it in a node's
process, :class:`RemoteNode` calls it from the simulator's executor.
"""

from __future__ import annotations

import copy
import json
import math
import socket
import struct
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import zenoh

from flatfloor.errors import FlatfloorError
from flatfloor.interrupts import deferred
from flatfloor.messages.registry import MESSAGES
from flatfloor.messages.ros import decode, encode, encoder_for, twist_of
from flatfloor.messages.types import Message, MocapPose, NodeEvents
from flatfloor.runtime.node import Node, Port
from flatfloor.runtime.ros2 import (
    Ros2Graph,
    Ros2Node,
    pack_attachment,
    unpack_attachment,
    views_of,
    wire_parts,
)

LOOPBACK = "127.0.0.1"
ATTACHMENT_MAGIC = b"ffq1"
"""First bytes of the attachment of every message flatfloor publishes (then a ``<Q`` seq)."""
_ATTACHMENT = struct.Struct("<4sQ")
CONTROL_PREFIX = "_flatfloor"
"""Key prefix of the lock-step runtime's control plane."""
POLL_S = 50e-6
"""How long a reader sleeps between polls while it waits for a message [s]."""

MESSAGE_TYPES: dict[str, type[Message]] = {s.name: s.cls for s in MESSAGES.values()}
"""Every message class by name, as a port description names it (from the registry)."""


class TransportError(FlatfloorError):
    """The Zenoh transport could not be set up (one line: what and where)."""

    exit_status = 1


class NodeLost(FlatfloorError):  # noqa: N818 - what happened to the node, not an error kind
    """A node of a lock-step run died, stopped answering or failed; names it."""

    exit_status = 1

    def __init__(self, node: str, what: str) -> None:
        self.node = node
        self.what = what
        super().__init__(f"{node} {what}")


# ----------------------------------------------------------------------------- sessions


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def loopback_endpoint(port: int) -> str:
    """``tcp/127.0.0.1:<port>``."""
    return f"tcp/{LOOPBACK}:{port}"


def session_config(
    mode: str = "client", listen: tuple[str, ...] = (), connect: tuple[str, ...] = ()
) -> Any:
    """A Zenoh config: ``mode`` ("client", "peer" or "router"), multicast and gossip
    scouting off, listening and connecting on exactly the endpoints given."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("scouting/gossip/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return cfg


def open_session(
    mode: str = "client", listen: tuple[str, ...] = (), connect: tuple[str, ...] = ()
) -> Any:
    """Open a Zenoh session (see :func:`session_config`); a one-line
    :class:`TransportError` if it cannot be opened."""
    try:
        return zenoh.open(session_config(mode, listen, connect))
    except Exception as e:  # zenoh raises ZError with the reason (and where in its source)
        where = ", ".join((*listen, *connect)) or "no endpoint"
        why = str(e).split(" at /")[0].rstrip("!. ")
        raise TransportError(f"zenoh: cannot open a {mode} session on {where}: {why}") from None


def _loopback_port(endpoint: str) -> int | None:
    """The port of ``tcp/127.0.0.1:PORT``; None for any other endpoint."""
    prefix = f"tcp/{LOOPBACK}:"
    if not endpoint.startswith(prefix):
        return None
    port = endpoint[len(prefix):].split("#")[0].split("?")[0]
    return int(port) if port.isdigit() and 0 < int(port) < 65536 else None


def _listening(port: int, timeout_s: float = 0.5) -> bool:
    """Whether something accepts TCP connections on ``127.0.0.1:port``."""
    try:
        with socket.create_connection((LOOPBACK, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def join_or_host_router(endpoint: str, attempts: int = 5) -> tuple[Any, bool]:
    """A client session on the router at ``endpoint``, or, when nothing listens there and it
    is a loopback endpoint ``tcp/127.0.0.1:PORT``, a router session listening on it (on
    127.0.0.1 only, scouting off: :func:`session_config`): this process is then the router
    the other nodes join, until it ends. Two processes starting at once: the one that binds
    the port hosts, the other joins it. Returns the session and whether this process hosts
    the router; a one-line :class:`TransportError` if neither works."""
    port = _loopback_port(endpoint)
    last: TransportError | None = None
    for _ in range(attempts):
        if port is None or _listening(port):
            try:
                return open_session("client", connect=(endpoint,)), False
            except TransportError as e:
                if port is None:
                    raise
                last = e  # the router went away as we joined: try again
        else:
            try:
                return open_session("router", listen=(endpoint,)), True
            except TransportError as e:  # another process bound it first: join that one
                last = e
        time.sleep(0.1)
    assert last is not None
    raise last


def topic_key(topic: str, namespace: str = "") -> str:
    """The Zenoh key of a topic: ``/a/b`` → ``a/b`` (``ns/a/b`` with a namespace)."""
    key = topic.strip("/")
    ns = namespace.strip("/")
    return f"{ns}/{key}" if ns else key


def control_key(node: str, verb: str, namespace: str = "") -> str:
    """The key of a node's control queryable (``_flatfloor/<node>/<verb>``)."""
    return topic_key(f"{CONTROL_PREFIX}/{node}/{verb}", namespace)


def pack_json(data: Any) -> bytes:
    return json.dumps(data, separators=(",", ":")).encode()


def unpack_json(payload: Any) -> Any:
    return json.loads(bytes(payload.to_bytes()) if hasattr(payload, "to_bytes") else payload)


# ----------------------------------------------------------------------------- messages


def encode_message(msg: Message) -> bytes:
    """A message as the CDR bytes of its ROS 2 type (:func:`flatfloor.messages.ros.encode`)."""
    return encode(msg)


ALTERNATE_TYPES: dict[type[Message], tuple[str, ...]] = {
    s.cls: s.alternates for s in MESSAGES.values() if s.alternates
}
"""Standard ROS 2 types also read as a message class (what a real system may publish; each
class's declared alternates)."""


def decode_message(msg_type: type[Message], data: bytes) -> Message:
    """A message of ``msg_type`` from CDR bytes (:func:`flatfloor.messages.ros.decode`): its
    own ROS 2 type, else one of :data:`ALTERNATE_TYPES`."""
    try:
        msg = decode(msg_type, data)
    except Exception:
        for name in ALTERNATE_TYPES.get(msg_type, ()):
            try:
                msg = decode(name, data)
                break
            except Exception:
                continue
        else:
            raise
    if not isinstance(msg, msg_type):
        raise ValueError(f"decoded {type(msg).__name__}, expected {msg_type.__name__}")
    return msg


def message_problem(msg: Message, n_thrusters: int | None) -> str | None:
    """Why ``msg`` does not fit the platform, or None if it does: each field must have the
    shape its class declares (:attr:`~flatfloor.messages.registry.MessageSpec.shapes`), ``n``
    the platform's thrusters (not checked when ``n_thrusters`` is None) and ``N`` the same
    length in every field that has it."""
    spec = MESSAGES.get(type(msg))
    if spec is None:
        return None
    rows: int | None = None
    for name, shape in spec.shapes.items():
        got = np.shape(getattr(msg, name))
        if len(got) != len(shape):
            return f"{name} has shape {got}"
        for dim, want in zip(got, shape, strict=True):
            if want == "N":
                rows = dim if rows is None else rows
                if dim != rows:
                    return f"{name} has shape {got}"
            elif want == "n" or want == "1+n":
                if n_thrusters is not None and dim != n_thrusters + (want == "1+n"):
                    return f"{name} has shape {got}, the platform has {n_thrusters} thrusters"
            elif dim != want:
                return f"{name} has shape {got}"
    return None


def _attachment_seq(sample: Any) -> int | None:
    att = sample.attachment
    if att is None:
        return None
    raw = bytes(att.to_bytes())
    if len(raw) != _ATTACHMENT.size or not raw.startswith(ATTACHMENT_MAGIC):
        return None
    return int(_ATTACHMENT.unpack(raw)[1])


@dataclass
class TopicStats:
    """What a reader saw on its topic."""

    received: int = 0
    rejected: int = 0
    last_problem: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {"received": self.received, "rejected": self.rejected,
                "last_problem": self.last_problem}


class TopicReader:
    """The latest valid message on one topic.

    Samples queue in a ring buffer (never blocking Zenoh) and are decoded by :meth:`poll` in
    the caller's thread. A sample that cannot be decoded or does not fit the platform is
    rejected and counted in :attr:`stats`; the previous message stays the latest.

    Parameters
    ----------
    session : the Zenoh session
    topic : the topic (``/mocap/pose``)
    msg_type : the message class it carries
    namespace : key prefix
    lockstep : accept only messages of the run (with flatfloor's attachment); their sequence
        numbers are what :meth:`wait_for` waits for. Otherwise any publisher's message is
        taken and numbered on arrival.
    n_thrusters : the platform's, to check array shapes (None: not checked)
    stamp_offset_ns : subtracted from each message's stamp (a wall-clock epoch → node time)
    ros2 : a subscription of this ROS 2 node (:mod:`flatfloor.runtime.ros2`: rmw_zenoh's
        keys and attachments; the motion capture as a pose and a twist); in lock-step only
        the run's publisher (its GID) is taken
    """

    def __init__(
        self,
        session: Any,
        topic: str,
        msg_type: type[Message],
        *,
        namespace: str = "",
        lockstep: bool = False,
        n_thrusters: int | None = None,
        stamp_offset_ns: int = 0,
        capacity: int = 256,
        ros2: Ros2Node | None = None,
    ) -> None:
        self.topic = topic
        self.key = topic_key(topic, namespace)
        self.type = msg_type
        self.lockstep = lockstep
        self.n_thrusters = n_thrusters
        self.offset = stamp_offset_ns
        self.latest: Message | None = None
        self.latest_payload: bytes | None = None
        """The CDR bytes of :attr:`latest` (its flatfloor type)."""
        self.seq = 0
        """Highest sequence number seen (valid or rejected)."""
        self.stats = TopicStats()
        self.ros2 = ros2
        self._twists: dict[int, tuple[Any, float]] = {}  # a ROS 2 motion capture's velocity
        self._twist_sub: Any = None
        if ros2 is None:
            self._sub = session.declare_subscriber(self.key, zenoh.handlers.RingChannel(capacity))
            return
        # a ROS 2 subscription of each part (the motion capture: twist, then pose)
        parts = wire_parts(topic, msg_type)
        subs = []
        for part in parts:
            entity = ros2.subscription(part.topic, part.ros_type)
            subs.append(session.declare_subscriber(entity.key,
                                                   zenoh.handlers.RingChannel(capacity)))
        self.key = entity.key
        self._sub = subs[-1]
        self._twist_sub = subs[0] if len(subs) > 1 else None
        self._gid = ros2.expected_gid(topic) if lockstep else None
        self._twist_gid = ros2.expected_gid(parts[0].topic) if lockstep else None

    def _reject(self, why: str) -> None:
        self.stats.rejected += 1
        self.stats.last_problem = why

    def poll(self) -> int:
        """Take in every sample that arrived; return how many."""
        n = 0
        self._poll_twists()
        while True:
            sample = self._sub.try_recv()
            if sample is None:
                return n
            n += 1
            self.stats.received += 1
            self._take(sample)

    def _poll_twists(self) -> None:
        """A ROS 2 motion capture's twists, by stamp (the last 64)."""
        if self._twist_sub is None:
            return
        for sample in iter(self._twist_sub.try_recv, None):
            if self._twist_gid is not None:  # lock-step: the run's motion capture only
                att = sample.attachment
                got = unpack_attachment(bytes(att.to_bytes())) if att is not None else None
                if got is None or got[2] != self._twist_gid:
                    continue
            try:
                stamp, v, w = twist_of(bytes(sample.payload.to_bytes()))
            except Exception:  # a bad twist: the pose is taken without velocity
                continue
            self._twists[stamp] = (v, w)
            if len(self._twists) > 64:
                del self._twists[next(iter(self._twists))]

    def _ros2_seq(self, sample: Any) -> int | None:
        """The sequence number of a ROS 2 sample in a lock-step run (None: not the run's)."""
        att = sample.attachment
        got = unpack_attachment(bytes(att.to_bytes())) if att is not None else None
        if got is None or (self._gid is not None and got[2] != self._gid):
            return None
        return got[0]

    def _take(self, sample: Any) -> None:
        seq = self._ros2_seq(sample) if self.ros2 is not None else _attachment_seq(sample)
        if self.lockstep:
            if seq is None:
                self._reject("a message from outside the run (no sequence number)")
                return
            self.seq = max(self.seq, seq)
        else:
            self.seq += 1
        payload = bytes(sample.payload.to_bytes())
        try:
            if self.ros2 is not None and self.type is MocapPose:
                msg = self._mocap(payload)
                payload = encode(msg)
            else:
                msg = decode_message(self.type, payload)
        except Exception as e:  # any bad bytes: counted, never fatal
            self._reject(f"cannot decode: {e}")
            return
        problem = message_problem(msg, self.n_thrusters)
        if problem is not None:
            self._reject(problem)
            return
        if self.offset:
            msg = replace(msg, stamp_ns=msg.stamp_ns - self.offset)  # type: ignore[type-var]
        self.latest = msg
        self.latest_payload = payload

    def _mocap(self, payload: bytes) -> Message:
        """A ROS 2 motion capture's pose with the twist of its stamp (published before it),
        or alone (velocity NaN)."""
        pose = decode("geometry_msgs/PoseStamped", payload)
        assert isinstance(pose, MocapPose)
        twist = self._twists.get(pose.stamp_ns)
        if twist is None:
            self._poll_twists()
            twist = self._twists.get(pose.stamp_ns)
        if twist is None:
            return pose
        return replace(pose, velocity=twist[0], angular_velocity=twist[1])

    def wait_for(self, seq: int, timeout_s: float) -> bool:
        """Poll until the message numbered ``seq`` (or a later one) has arrived; False after
        ``timeout_s``."""
        self.poll()
        if self.seq >= seq:
            return True
        deadline = time.monotonic() + timeout_s
        while self.seq < seq:
            if time.monotonic() > deadline:
                return False
            time.sleep(POLL_S)
            self.poll()
        return True

    def close(self) -> None:
        self._sub.undeclare()
        if self._twist_sub is not None:
            self._twist_sub.undeclare()


class TopicWriter:
    """Publishes one topic's messages (CDR payload, reliable, no batching), numbered.

    Parameters
    ----------
    stamp_offset_ns : added to each message's stamp (node time → a wall-clock epoch)
    ros2 : a publisher of this ROS 2 node (:mod:`flatfloor.runtime.ros2`), with the
        standard views of the message beside it
    """

    def __init__(
        self,
        session: Any,
        topic: str,
        msg_type: type[Message],
        *,
        namespace: str = "",
        stamp_offset_ns: int = 0,
        ros2: Ros2Node | None = None,
    ) -> None:
        self.topic = topic
        self.key = topic_key(topic, namespace)
        self.type = msg_type
        self.offset = stamp_offset_ns
        self.seq = 0
        self.last_payload: bytes | None = None
        """The CDR bytes last published (the message's flatfloor type)."""
        self._encode = encoder_for(msg_type)
        self.ros2 = ros2
        # ROS 2: (encode, or None for the message's own bytes; the publisher; its GID)
        self._parts: list[tuple[Callable[[Any], bytes] | None, Any, bytes]] = []
        if ros2 is None:
            self._pub = session.declare_publisher(
                self.key, congestion_control=zenoh.CongestionControl.BLOCK, express=True
            )
            return
        own = encoder_for(msg_type)
        for part in [*wire_parts(topic, msg_type), *views_of(topic, msg_type)]:
            entity = ros2.publisher(part.topic, part.ros_type)
            pub = session.declare_publisher(
                entity.key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            self._parts.append((None if part.encode is own else part.encode, pub, entity.gid))
            if part.topic == topic and part.encode is own:
                self.key = entity.key

    def publish(self, msg: Message) -> int:
        """Publish ``msg``; return its sequence number."""
        if self.offset:
            msg = replace(msg, stamp_ns=msg.stamp_ns + self.offset)  # type: ignore[type-var]
        self.seq += 1
        self.last_payload = self._encode(msg)
        if self.ros2 is None:
            self._pub.put(self.last_payload,
                          attachment=_ATTACHMENT.pack(ATTACHMENT_MAGIC, self.seq))
            return self.seq
        now = time.time_ns()
        for enc, pub, gid in self._parts:
            data = self.last_payload if enc is None else enc(msg)
            pub.put(data, attachment=pack_attachment(self.seq, gid, now))
        return self.seq

    def close(self) -> None:
        if self.ros2 is None:
            self._pub.undeclare()
        for _, pub, _ in self._parts:
            pub.undeclare()


# ----------------------------------------------------------------------------- tick records

_RECORD_HEAD = struct.Struct("<qqH")
_LEN16 = struct.Struct("<H")
_LEN32 = struct.Struct("<I")


def pack_tick_record(t_ns: int, clock_ns: int, topics: Mapping[str, bytes]) -> bytes:
    """One tick of a run for an observer elsewhere (the supervisor's log): the tick's time,
    the executor's clock after it and the CDR bytes of every topic whose message changed."""
    parts = [_RECORD_HEAD.pack(t_ns, clock_ns, len(topics))]
    for topic, data in topics.items():
        name = topic.encode()
        parts += [_LEN16.pack(len(name)), name, _LEN32.pack(len(data)), data]
    return b"".join(parts)


def unpack_tick_record(data: bytes) -> tuple[int, int, dict[str, bytes]]:
    """The inverse of :func:`pack_tick_record`."""
    t_ns, clock_ns, n = _RECORD_HEAD.unpack_from(data, 0)
    pos = _RECORD_HEAD.size
    topics: dict[str, bytes] = {}
    for _ in range(n):
        (k,) = _LEN16.unpack_from(data, pos)
        pos += _LEN16.size
        name = data[pos : pos + k].decode()
        pos += k
        (m,) = _LEN32.unpack_from(data, pos)
        pos += _LEN32.size
        topics[name] = data[pos : pos + m]
        pos += m
    return t_ns, clock_ns, topics


# ----------------------------------------------------------------------------- node hosting


def describe_ports(ports: Mapping[str, Port]) -> dict[str, dict[str, Any]]:
    return {
        name: {"topic": p.topic, "type": p.type.__name__, "optional": p.optional}
        for name, p in ports.items()
    }


def ports_from(desc: Mapping[str, Mapping[str, Any]]) -> dict[str, Port]:
    """Ports from a node description (:meth:`NodeHost.describe`)."""
    out: dict[str, Port] = {}
    for name, d in desc.items():
        cls = MESSAGE_TYPES.get(str(d["type"]))
        if cls is None:
            raise TransportError(f"port {name}: unknown message type {d['type']!r}")
        out[name] = Port(str(d["topic"]), cls, bool(d.get("optional", False)))
    return out


@dataclass
class Deadlines:
    """Deadline bookkeeping of a node running against the wall clock."""

    steps: int = 0
    misses: int = 0
    worst_late_s: float = 0.0
    worst_step_s: float = 0.0
    total_step_s: float = 0.0

    def record(self, step_s: float, late_s: float) -> None:
        self.steps += 1
        self.total_step_s += step_s
        self.worst_step_s = max(self.worst_step_s, step_s)
        if late_s > 0:
            self.misses += 1
            self.worst_late_s = max(self.worst_late_s, late_s)

    def as_dict(self) -> dict[str, Any]:
        mean = self.total_step_s / self.steps if self.steps else 0.0
        return {"steps": self.steps, "misses": self.misses, "worst_late_s": self.worst_late_s,
                "worst_step_s": self.worst_step_s, "mean_step_s": mean}


def warm_up(nodes: list[Node], given: Mapping[str, Message] | None = None) -> None:
    """Prepare each node for its first step, so that what it compiles or loads on first use
    (numba kernels) or builds from what is known before the run (the controller of the
    trajectory) is ready before a real-time run's clock starts: the node's own
    ``warm_up(inputs)`` if it has one, else a step of a copy of it with no inputs. The nodes'
    behaviour is unchanged."""
    inputs = dict(given or {})
    for node in nodes:
        try:
            own = getattr(node, "warm_up", None)
            if callable(own):
                own({p: inputs.get(p) for p in node.inputs})
                continue
            twin = copy.deepcopy(node)
            twin.reset(0)
            twin.step(0, {p: inputs.get(p) for p in twin.inputs})
        except Exception:  # a warm-up only: the run reports real errors
            continue


class NodeHost:
    """Runs one node (or, on the wall clock, a group of nodes) in this process, its ports
    wired to Zenoh topics.

    Parameters
    ----------
    session : the Zenoh session
    nodes : the node (lock-step: exactly one), in step order
    namespace : key prefix (not with ``ros2``: the graph's options hold the ROS namespace)
    lockstep : the node steps when the run's simulator says so (:meth:`serve_lockstep`);
        otherwise it runs on the wall clock (:meth:`serve_wallclock`)
    n_thrusters : the platform's (message shapes are checked against it)
    given : messages for input ports that are not read from a topic (port → message, e.g. the
        controller's trajectory, asked of the planner)
    stamp_offset_ns : wall clock only: the epoch of node time 0 [ns] (stamps on the wire are
        node time plus this)
    ros2 : each node a ROS 2 node of this graph, its ports ROS 2 topics
        (:mod:`flatfloor.runtime.ros2`); None: flatfloor's own keys
    ros2_name : the one ROS 2 node all the nodes are (None: each its own, by its name)
    """

    def __init__(
        self,
        session: Any,
        nodes: list[Node],
        *,
        namespace: str = "",
        lockstep: bool,
        n_thrusters: int | None = None,
        given: Mapping[str, Message] | None = None,
        stamp_offset_ns: int = 0,
        ros2: Ros2Graph | None = None,
        ros2_name: str | None = None,
    ) -> None:
        if lockstep and len(nodes) != 1:
            raise ValueError("a lock-step host runs exactly one node")
        self.session = session
        self.nodes = list(nodes)
        self._events: list[dict[str, object]] = []  # what the nodes published on ``events``
        self.namespace = namespace
        self.lockstep = lockstep
        self.given = dict(given or {})
        published = {p.topic for n in nodes for p in n.outputs.values()}
        self.readers: dict[str, TopicReader] = {}
        self.writers: dict[str, TopicWriter] = {}
        offset = 0 if lockstep else stamp_offset_ns
        self.offset = offset
        for node in nodes:
            ros_node = ros2.node(ros2_name or node.name) if ros2 is not None else None
            for port_name, port in node.inputs.items():
                if port_name in self.given or port.topic in published:
                    continue
                if port.topic not in self.readers:
                    self.readers[port.topic] = TopicReader(
                        session, port.topic, port.type, namespace=namespace,
                        lockstep=lockstep, n_thrusters=n_thrusters, stamp_offset_ns=offset,
                        ros2=ros_node,
                    )
            for port in node.outputs.values():
                self.writers[port.topic] = TopicWriter(
                    session, port.topic, port.type, namespace=namespace,
                    stamp_offset_ns=offset, ros2=ros_node,
                )
        self.deadlines = {n.name: Deadlines() for n in nodes}
        self._queryables: list[Any] = []
        self.topics: dict[str, Message | None] = {}
        """Wall clock: the latest message of every topic (:meth:`serve_wallclock`)."""

    # ------------------------------------------------------------------ shared

    @property
    def node(self) -> Node:
        return self.nodes[0]

    def warm_up(self) -> None:
        """Prepare the nodes for their first step (:func:`warm_up`)."""
        warm_up(self.nodes, self.given)

    def describe(self) -> dict[str, Any]:
        """The node's name, period and ports (what a :class:`RemoteNode` is built from)."""
        n = self.node
        return {"name": n.name, "period_ns": n.period_ns,
                "inputs": describe_ports({p: v for p, v in n.inputs.items()
                                          if p not in self.given}),
                "outputs": describe_ports(n.outputs)}

    def report(self) -> dict[str, Any]:
        """What the host saw: rejected messages per topic, deadlines, the nodes' events."""
        return {
            "topics": {t: r.stats.as_dict() for t, r in self.readers.items()},
            "deadlines": {k: d.as_dict() for k, d in self.deadlines.items()},
            "events": list(self._events),
        }

    def _publish(self, out: Mapping[str, Message], node: Node) -> dict[str, int]:
        seqs: dict[str, int] = {}
        for port, msg in out.items():
            seqs[port] = self.writers[node.outputs[port].topic].publish(msg)
            if isinstance(msg, NodeEvents):
                self._events.extend(msg.entries())
        return seqs

    def close(self) -> None:
        for q in self._queryables:
            q.undeclare()
        for r in self.readers.values():
            r.close()
        for w in self.writers.values():
            w.close()

    # ------------------------------------------------------------------ lock-step

    def declare_lockstep(self) -> None:
        """Declare the node's control queryables, ``_flatfloor/<node>/describe`` (answered at
        once, from Zenoh's thread) and ``_flatfloor/<node>/tick`` (answered by
        :meth:`serve_lockstep`): from now on the simulator can find the node."""
        name = self.node.name
        description = pack_json(self.describe())

        def describe(query: Any) -> None:
            query.reply(query.key_expr, description)
            query.drop()

        self._control = self.session.declare_queryable(control_key(name, "tick", self.namespace))
        self._queryables.append(self._control)
        self._queryables.append(self.session.declare_queryable(
            control_key(name, "describe", self.namespace), zenoh.handlers.Callback(describe)
        ))

    def _inputs(self, manifest: Mapping[str, int], timeout_s: float) -> dict[str, Message | None]:
        node = self.node
        inputs: dict[str, Message | None] = {}
        for port_name, port in node.inputs.items():
            if port_name in self.given:
                inputs[port_name] = self.given[port_name]
                continue
            reader = self.readers[port.topic]
            seq = int(manifest.get(port_name, 0))
            if seq and not reader.wait_for(seq, timeout_s):
                raise TimeoutError(
                    f"message {seq} on {port.topic} did not arrive within {timeout_s:g} s"
                )
            inputs[port_name] = reader.latest
        return inputs

    def handle(self, request: Mapping[str, Any], timeout_s: float) -> dict[str, Any]:
        """Carry out one control request of the simulator; return the reply."""
        op = request.get("op")
        node = self.node
        if op == "reset":
            out = node.reset(int(request["t"]))
            return {"outputs": self._publish(out, node)}
        if op == "step":
            t = int(request["t"])
            inputs = self._inputs(request.get("inputs", {}), timeout_s)
            t0 = time.perf_counter()
            out = node.step(t, inputs)
            compute = time.perf_counter() - t0
            seqs = self._publish(out, node)
            rejected = sum(r.stats.rejected for r in self.readers.values())
            return {"outputs": seqs, "compute_s": compute, "rejected": rejected}
        if op == "finish":
            return self.report()
        raise ValueError(f"unknown request {op!r}")

    def serve_lockstep(self, timeout_s: float) -> None:
        """Answer the simulator's requests until it says ``finish``.

        Blocks between requests (a signal still interrupts it). A request that fails is
        answered with the error, then the error is raised here too."""
        if not self._queryables:
            self.declare_lockstep()
        while True:
            query = self._control.recv()
            try:
                request = unpack_json(query.payload) if query.payload is not None else {}
                reply = self.handle(request, timeout_s)
            except Exception as e:  # reported to the simulator, which ends the run
                query.reply_err(pack_json({"error": f"{type(e).__name__}: {e}"}))
                query.drop()
                raise
            query.reply(query.key_expr, pack_json(reply), express=True)
            query.drop()
            if request.get("op") == "finish":
                return

    # ------------------------------------------------------------------ wall clock

    def serve_wallclock(
        self,
        duration_s: float | None = None,
        should_stop: Callable[[], bool] = lambda: False,
        on_tick: Callable[[int], None] | None = None,
    ) -> None:
        """Run the nodes on the wall clock: every period, each node steps with the latest
        message of each input; a step that ends after the next tick is a deadline miss.

        Parameters
        ----------
        duration_s : stop after this long (None: until ``should_stop()``)
        on_tick : called with the node time [ns] after the nodes' reset and after each tick
            (:attr:`topics` then holds the latest message of every topic, read or published)
        """
        base = math.gcd(*(n.period_ns for n in self.nodes))
        # node time is the wall clock less the epoch of node time 0 (the stamp offset): nodes
        # started apart share one clock; a node started late joins at the next tick
        epoch_s = self.offset * 1e-9
        now = time.time() - epoch_s
        t_ns = max(0, math.ceil(now * 1e9 / base) * base)
        topics: dict[str, Message | None] = {t: None for t in self.readers}
        self.topics = topics  # the latest message of every topic, for ``on_tick`` (a log)
        for node in self.nodes:
            out = node.reset(t_ns)
            self._publish(out, node)
            for port, msg in out.items():
                topics[node.outputs[port].topic] = msg
        if on_tick is not None:
            on_tick(t_ns)
        end_ns = None if duration_s is None else t_ns + int(round(duration_s * 1e9))
        while not should_stop() and (end_ns is None or t_ns < end_ns):
            wait = epoch_s + t_ns * 1e-9 - time.time()
            if wait > 0:
                time.sleep(wait)
            deadline = epoch_s + (t_ns + base) * 1e-9
            with deferred():  # a signal stops the loop between two ticks, not inside one
                self._tick(t_ns, topics, deadline)
                if on_tick is not None:
                    on_tick(t_ns)
            t_ns += base

    def _tick(self, t_ns: int, topics: dict[str, Message | None], deadline: float) -> None:
        """One wall-clock tick: the latest input messages, then each node due at ``t_ns``."""
        for topic, reader in self.readers.items():
            reader.poll()
            topics[topic] = reader.latest
        for node in self.nodes:
            if t_ns % node.period_ns:
                continue
            t0 = time.time()
            inputs = {
                p: self.given[p] if p in self.given else topics.get(port.topic)
                for p, port in node.inputs.items()
            }
            out = node.step(t_ns, inputs)
            self._publish(out, node)
            for port, msg in out.items():
                topics[node.outputs[port].topic] = msg
            now = time.time()
            self.deadlines[node.name].record(now - t0, now - deadline)


# ----------------------------------------------------------------------------- remote nodes


@dataclass
class TickClock:
    """The tick in progress: its wall-clock deadline (monotonic seconds; None when the run
    goes as fast as it can) and the time spent waiting for remote nodes in it [s]."""

    deadline: float | None = None
    remote_s: float = 0.0


@dataclass
class SeqBook:
    """The latest sequence number on each topic, as the simulator knows it."""

    seqs: dict[str, int] = field(default_factory=dict)

    def get(self, topic: str) -> int:
        return self.seqs.get(topic, 0)

    def set(self, topic: str, seq: int) -> None:
        self.seqs[topic] = seq


class RemoteNode(Node):
    """A node in another process, stepped from this process's lock-step executor.

    ``step(t, inputs)`` asks the node (over its ``tick`` queryable) to step at ``t`` with the
    messages numbered as the simulator last saw them on each of its input topics; the node
    waits for those, steps, publishes and answers with the numbers of what it published;
    the messages themselves arrive on this process's :class:`TopicReader`\\ s.

    Parameters
    ----------
    session : the Zenoh session
    description : the node's :meth:`NodeHost.describe`
    readers : this process's readers, by topic (one for each of the node's outputs)
    book : the sequence numbers of the run
    timeout_s : a node that has not answered in this long has stopped answering
    clock : the wall-clock deadline of the current tick (counts deadline misses)
    """

    def __init__(
        self,
        session: Any,
        description: Mapping[str, Any],
        readers: Mapping[str, TopicReader],
        book: SeqBook,
        *,
        namespace: str = "",
        timeout_s: float = 10.0,
        clock: TickClock | None = None,
    ) -> None:
        self.session = session
        self.name = str(description["name"])
        self.period_ns = int(description["period_ns"])
        self.inputs = ports_from(description["inputs"])
        self.outputs = ports_from(description["outputs"])
        self.readers = readers
        self.book = book
        self.timeout_s = timeout_s
        self.clock = clock or TickClock()
        self.key = control_key(self.name, "tick", namespace)
        self.deadlines = Deadlines()
        self.rejected = 0
        self.t_ns = 0

    def call(self, request: Mapping[str, Any], timeout_s: float | None = None) -> dict[str, Any]:
        """One request/reply with the node; :class:`NodeLost` if it fails or does not
        answer."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        t0 = time.monotonic()
        replies = self.session.get(self.key, payload=pack_json(request), timeout=timeout,
                                   express=True)
        got: dict[str, Any] | None = None
        error: str | None = None
        for reply in replies:
            if reply.ok is not None:
                got = unpack_json(reply.ok.payload)
                continue
            raw = bytes(reply.err.payload.to_bytes())
            try:  # the node's own error report
                error = str(json.loads(raw)["error"])
            except (ValueError, KeyError, TypeError):  # Zenoh's (a timeout)
                error = None
        at = f" at t = {self.t_ns / 1e9:.1f} s"
        if error is not None:
            raise NodeLost(self.name, f"failed{at}: {error}")
        if got is None:
            if time.monotonic() - t0 >= timeout - 0.05:
                raise NodeLost(self.name, f"stopped answering{at} (no reply in {timeout:g} s)")
            raise NodeLost(self.name, f"is gone{at} (its process no longer answers)")
        return got

    def _collect(self, seqs: Mapping[str, int]) -> dict[str, Message]:
        out: dict[str, Message] = {}
        for port, seq in seqs.items():
            topic = self.outputs[port].topic
            reader = self.readers[topic]
            if not reader.wait_for(int(seq), self.timeout_s):
                raise NodeLost(self.name, f"published {topic} but it did not arrive")
            if reader.latest is None:
                raise NodeLost(self.name, f"published a message on {topic} that was rejected "
                               f"({reader.stats.last_problem})")
            self.book.set(topic, int(seq))
            out[port] = reader.latest
        return out

    def reset(self, t_ns: int) -> dict[str, Message]:
        self.t_ns = t_ns
        return self._collect(self.call({"op": "reset", "t": t_ns})["outputs"])

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        self.t_ns = t_ns
        manifest = {p: self.book.get(port.topic) for p, port in self.inputs.items()}
        t0 = time.monotonic()
        reply = self.call({"op": "step", "t": t_ns, "inputs": manifest})
        out = self._collect(reply["outputs"])
        self.rejected = int(reply.get("rejected", 0))
        now = time.monotonic()
        late = now - self.clock.deadline if self.clock.deadline is not None else 0.0
        self.deadlines.record(now - t0, late)
        self.clock.remote_s += now - t0
        return out

    def finish(self, timeout_s: float = 2.0) -> dict[str, Any]:
        """Tell the node the run is over; return its report (rejected messages, events)."""
        return self.call({"op": "finish"}, timeout_s)
