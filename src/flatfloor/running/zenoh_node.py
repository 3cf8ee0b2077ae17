"""What each process of the Zenoh runtime runs: one role of a tracking run.

Roles (``flatfloor node ROLE``):

- ``planner`` plans the scenario's mission, then answers requests for the trajectory on the
  service ``/planner/get_trajectory`` (a Zenoh queryable: an empty request, the
  ``flatfloor_msgs/Trajectory`` CDR as the reply, the planning time in its attachment) and
  publishes it once on ``/planner/trajectory``.
- ``observer``, ``controller``, ``modulator`` host their node (:class:`NodeHost`); the
  observer and the controller first ask the planner for the trajectory (the initial estimate;
  the plan to track).
- ``simulator`` is the plant, the motion capture, the wheel encoder and the recorder. In a
  lock-step run (``--lockstep``) it drives time: it runs the same executor as the in-process
  runtime, in the same node order, with the other nodes stepped over Zenoh
  (:class:`RemoteNode`), so the run is the in-process run, bit for bit; with
  ``sim.runtime.realtime`` it paces the ticks to the wall clock and counts each node's
  deadline misses. At the end (or when a node is lost, or on a signal) it writes what it
  recorded into the run folder, where the supervisor (:mod:`flatfloor.running.zenoh`)
  picks it up.

Without ``--lockstep`` every role runs on the wall clock against whatever publishes its input
topics (the real platform's motion capture and thruster driver, a ROS 2 system through a
bridge): see the README, "Running on the platform".
"""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import zenoh

from flatfloor.analysis.recorder import KEEP_SAMPLES, EventRecorder, Recorder, event_topics
from flatfloor.config import config_to_dict
from flatfloor.control.nodes import message_trajectory, trajectory_message
from flatfloor.control.trajectory import Trajectory
from flatfloor.errors import ConfigError
from flatfloor.interrupts import deferred, interrupt
from flatfloor.io.mcap_log import (
    LOG_NAME,
    PARTIAL_LOG_NAME,
    McapLog,
    TopicLogger,
    start_metadata,
)
from flatfloor.io.outputs import TimeseriesWriter, write_json
from flatfloor.messages.ros import (
    PLAN_SERVICE_TYPE,
    decode_plan_request,
    decode_plan_response,
    encode_fields,
    encode_plan_request,
    encode_plan_response,
)
from flatfloor.messages.topics import PLANNER_TRAJECTORY
from flatfloor.messages.types import Message, PlannedTrajectory
from flatfloor.running.description import RunDescription, describe
from flatfloor.running.nodes import build_nodes, node_names, simulator_node_names
from flatfloor.running.outcome import run_events, run_outcome, run_stream
from flatfloor.running.planning import plan_mission
from flatfloor.runtime.node import NS_PER_S, Executor, Node
from flatfloor.runtime.ros2 import (
    Ros2Graph,
    Ros2Options,
    default_distro,
    default_domain_id,
    pack_attachment,
    unpack_attachment,
)
from flatfloor.runtime.zenoh_transport import (
    CONTROL_PREFIX,
    MESSAGE_TYPES,
    Deadlines,
    NodeHost,
    NodeLost,
    RemoteNode,
    SeqBook,
    TickClock,
    TopicReader,
    TopicWriter,
    TransportError,
    control_key,
    decode_message,
    encode_message,
    pack_json,
    pack_tick_record,
    topic_key,
    unpack_json,
    warm_up,
)
from flatfloor.scenarios import registry
from flatfloor.sim.floor import load_floor
from flatfloor.sim.plant import Plant
from flatfloor.sim.sensors import MotionCapture

ROLES = ("planner", "observer", "controller", "modulator", "simulator")
"""The processes of a Zenoh run, in the order they are started."""
REMOTE_NODES = ("observer", "controller", "modulator")
"""The nodes the simulator steps over Zenoh."""
PLANNER_SERVICE = "/planner/get_trajectory"
ROS2_PLANNER_SERVICE = "/planner/plan_trajectory"
"""The planner's ROS 2 service (``flatfloor_msgs/srv/PlanTrajectory``) with ``--ros2``."""
CLOCK_TOPIC = "/clock"
STATUS_KEY = "_flatfloor/status"
TICKS_KEY = "_flatfloor/ticks"
RESULT_ARRAYS = "result.npz"
RESULT_INFO = "result.json"


class Stop(Exception):  # noqa: N818 - a request, not an error
    """Raised in the main thread when the process is asked to stop (SIGTERM, parent gone)."""


def install_stop_handlers(watch_parent: bool) -> None:
    """SIGTERM raises :class:`Stop`; with ``watch_parent``, so does the end of stdin (the
    supervisor holds its other end: if the supervisor dies, the node stops)."""

    def on_term(signum: int, frame: object) -> None:
        interrupt(Stop(signal.Signals(signum).name))  # inside deferred(): at its end

    signal.signal(signal.SIGTERM, on_term)
    if watch_parent:

        def watch() -> None:
            try:  # the raw descriptor: no buffer lock held at interpreter shutdown
                while os.read(0, 64):
                    pass
            except OSError:
                pass
            os.kill(os.getpid(), signal.SIGTERM)

        threading.Thread(target=watch, name="parent-watch", daemon=True).start()


# ----------------------------------------------------------------------------- planner


def graph_for(desc: RunDescription, session: Any, namespace: str = "",
              run_token: str = "") -> Ros2Graph | None:
    """This process's ROS 2 graph when the run's ``sim.runtime.ros2`` is enabled, else None.

    ``namespace`` is then the nodes' ROS namespace; ``run_token`` (lock-step runs) what the
    run's GIDs are made from."""
    r = desc.cfg.sim.runtime.ros2
    if not r.enabled:
        return None
    opts = Ros2Options(
        domain_id=r.domain_id if r.domain_id is not None else default_domain_id(),
        router=r.router, distro=r.distro or default_distro(), namespace=namespace,
        run_token=run_token)
    return Ros2Graph(session, opts)


def _run_service(graph: Ros2Graph) -> str:
    """The key a lock-step ``--ros2`` run's nodes get the plan of their own planner on
    (``_flatfloor/<run>/planner/get_trajectory``): a ROS 2 graph may hold other planners on
    ``/planner/plan_trajectory``, and only the run's plan may enter the run."""
    return topic_key(f"{CONTROL_PREFIX}/{graph.options.run_token}{PLANNER_SERVICE}")


def _fetch_ros2(graph: Ros2Graph, client_node: str, timeout_s: float
                ) -> tuple[PlannedTrajectory, float]:
    """The plan, from the ROS 2 service (a get with target ALL_COMPLETE, retrying while the
    planner plans)."""
    client = graph.node(client_node).client(ROS2_PLANNER_SERVICE, PLAN_SERVICE_TYPE)
    deadline = time.monotonic() + timeout_s
    seq = 0
    while True:
        seq += 1
        replies = graph.session.get(
            client.key, payload=encode_plan_request(""), target=zenoh.QueryTarget.ALL_COMPLETE,
            attachment=pack_attachment(seq, client.gid), timeout=min(5.0, timeout_s))
        for reply in replies:
            if reply.ok is None:
                raise TransportError(f"planner: {bytes(reply.err.payload.to_bytes())!r}")
            traj, plan_time, message = decode_plan_response(bytes(reply.ok.payload.to_bytes()))
            if traj is None:
                raise TransportError(f"planner: no plan: {message}")
            return traj, plan_time
        if time.monotonic() > deadline:
            raise NodeLost("planner", f"did not answer {ROS2_PLANNER_SERVICE} in "
                           f"{timeout_s:g} s")
        time.sleep(0.05)


def fetch_trajectory(
    session: Any, namespace: str, timeout_s: float, graph: Ros2Graph | None = None,
    client_node: str = "",
) -> tuple[PlannedTrajectory, float]:
    """Ask the planner for the trajectory (retrying while it plans); return it and the
    planning time [s]. With ``graph``, over the ROS 2 service, as the ROS 2 node
    ``client_node``."""
    if graph is not None and not graph.options.run_token:
        return _fetch_ros2(graph, client_node, timeout_s)
    key = topic_key(PLANNER_SERVICE, namespace) if graph is None else _run_service(graph)
    deadline = time.monotonic() + timeout_s
    while True:
        for reply in session.get(key, timeout=min(5.0, timeout_s)):
            if reply.ok is None:
                raise TransportError(f"planner: {bytes(reply.err.payload.to_bytes())!r}")
            msg = decode_message(PlannedTrajectory, bytes(reply.ok.payload.to_bytes()))
            att = reply.ok.attachment
            meta = unpack_json(att) if att is not None else {}
            assert isinstance(msg, PlannedTrajectory)
            return msg, float(meta.get("plan_time_s", 0.0))
        if time.monotonic() > deadline:
            raise NodeLost("planner", f"did not answer {PLANNER_SERVICE} in {timeout_s:g} s")
        time.sleep(0.05)


PLANNER_POLL_S = 0.01
"""How often the planner looks for trajectory requests [s] (it answers each at the next)."""


def plan_scenario(desc: RunDescription, scenario: str) -> tuple[PlannedTrajectory, float]:
    """The plan of another tracking scenario with the run's platform, floor and weights (a
    ``PlanTrajectory`` request naming it); a :class:`ConfigError` names a bad one."""
    if scenario not in registry.names():
        raise ConfigError(f"scenario {scenario!r}: not one of {', '.join(registry.names())}")
    other = describe(scenario, desc.cfg, check_roles=False)
    if other.mission is None:
        raise ConfigError(f"scenario {scenario!r}: has no mission to plan")
    traj, plan_time = plan_mission(other)
    return trajectory_message(0, traj), plan_time


def _answer_ros2(desc: RunDescription, query: Any, own: bytes) -> None:
    """Answer one ``PlanTrajectory`` request: the reply carries the request's sequence
    number and client GID (a fresh timestamp), as rmw_zenoh's service replies do."""
    att = query.attachment
    got = unpack_attachment(bytes(att.to_bytes())) if att is not None else None
    try:
        scenario = decode_plan_request(bytes(query.payload.to_bytes())) if query.payload else ""
        if scenario:
            msg, plan_time = plan_scenario(desc, scenario)
            payload = encode_plan_response(msg, plan_time)
        else:
            payload = own
    except Exception as e:  # a bad request: answered, never fatal
        payload = encode_plan_response(None, 0.0, str(e).splitlines()[0] if str(e) else
                                       type(e).__name__)
    reply_att = pack_attachment(got[0], got[2]) if got is not None else None
    query.reply(query.key_expr, payload, attachment=reply_att)


def serve_planner(desc: RunDescription, session: Any, namespace: str,
                  duration_s: float | None = None, graph: Ros2Graph | None = None
                  ) -> dict[str, Any]:
    """Plan the mission, then answer trajectory requests for ``duration_s`` after planning
    (None: until stopped, by :class:`Stop` or Ctrl-C); return its report: the planning
    time, the plan's knots and span, and the requests answered.

    With ``graph`` the planner is the ROS 2 node ``planner``: the requests are those of its
    service ``/planner/plan_trajectory`` (``flatfloor_msgs/srv/PlanTrajectory``, a complete
    queryable), and ``/planner/trajectory`` (with ``/planner/path``) is published once."""
    traj, plan_time = plan_mission(desc)
    msg = trajectory_message(0, traj)
    payload = encode_message(msg)
    meta = pack_json({"plan_time_s": plan_time})
    service = ros2_service = None
    if graph is not None:
        node = graph.node("planner")
        entity = node.service(ROS2_PLANNER_SERVICE, PLAN_SERVICE_TYPE)
        ros2_service = session.declare_queryable(entity.key, complete=True)
        own = encode_plan_response(msg, plan_time)
        writer = TopicWriter(session, PLANNER_TRAJECTORY, PlannedTrajectory, ros2=node)
        if graph.options.run_token:  # the run's own nodes ask here (see _run_service)
            service = session.declare_queryable(_run_service(graph))
    else:
        service = session.declare_queryable(topic_key(PLANNER_SERVICE, namespace))
        writer = TopicWriter(session, PLANNER_TRAJECTORY, PlannedTrajectory,
                             namespace=namespace)
    writer.publish(msg)
    served = 0
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while end is None or time.monotonic() < end:
            query = service.try_recv() if service is not None else None
            if query is not None:
                query.reply(query.key_expr, payload, attachment=meta)
            elif ros2_service is not None and (query := ros2_service.try_recv()) is not None:
                _answer_ros2(desc, query, own)
            else:
                time.sleep(PLANNER_POLL_S)
                continue
            query.drop()
            served += 1
    except (Stop, KeyboardInterrupt):
        pass
    finally:
        for q in (service, ros2_service):
            if q is not None:
                q.undeclare()
        writer.close()
        if graph is not None:
            graph.close()
    return {"role": "planner", "plan_time_s": plan_time, "knots": len(msg.t),
            "plan_span_s": float(msg.t[-1] - msg.t[0]) if len(msg.t) else 0.0,
            "requests_answered": served, "deadlines": {}, "topics": {}}


# ----------------------------------------------------------------------------- control nodes


def _start_state(args_state: list[float] | None, traj: PlannedTrajectory | None) -> Any:
    if args_state is not None:  # a stand-in holding the state: only its x[0] is used
        x = np.tile(np.asarray(args_state, dtype=float).reshape(1, 7), (2, 1))
        return Trajectory(np.array([0.0, 1.0]), x, np.zeros((2, 1)), np.zeros((2, 7)))
    assert traj is not None
    return message_trajectory(traj)


def build_role_node(
    role: str,
    desc: RunDescription,
    session: Any,
    namespace: str,
    initial_state: list[float] | None = None,
    graph: Ros2Graph | None = None,
) -> tuple[Node, dict[str, Message]]:
    """The node of ``observer``, ``controller`` or ``modulator`` and the inputs it is given
    rather than reading a topic (the controller's trajectory)."""
    timeout = desc.cfg.sim.runtime.startup_timeout
    given: dict[str, Message] = {}
    traj = None
    if role == "controller" or (role == "observer" and initial_state is None):
        traj_msg, _ = fetch_trajectory(session, namespace, timeout, graph, role)
        traj = _start_state(None, traj_msg)
        if role == "controller":
            given["trajectory"] = traj_msg
    elif role == "observer":
        traj = _start_state(initial_state, None)
    node = build_nodes(desc, trajectory=traj, only=(role,))[role]
    return node, given


def serve_role(
    role: str,
    desc: RunDescription,
    session: Any,
    *,
    namespace: str = "",
    lockstep: bool,
    initial_state: list[float] | None = None,
    duration_s: float | None = None,
    stamp_offset_ns: int = 0,
    run_token: str = "",
) -> dict[str, Any]:
    """Run the node of ``role`` (observer, controller, modulator) until the run's end
    (lock-step) or ``duration_s`` / a signal (wall clock); return its report. With the
    run's ``sim.runtime.ros2`` it is a ROS 2 node (``namespace``: its ROS namespace)."""
    graph = graph_for(desc, session, namespace, run_token)
    node, given = build_role_node(role, desc, session, namespace, initial_state, graph)
    host = NodeHost(
        session, [node], namespace="" if graph is not None else namespace,
        lockstep=lockstep, n_thrusters=desc.model.n_thrusters, given=given,
        stamp_offset_ns=stamp_offset_ns, ros2=graph,
    )
    host.warm_up()
    try:
        if lockstep:
            host.declare_lockstep()
            host.serve_lockstep(desc.cfg.sim.runtime.step_timeout)
        else:
            try:
                host.serve_wallclock(duration_s)
            except (Stop, KeyboardInterrupt):
                pass
        return host.report()
    finally:
        host.close()
        if graph is not None:
            graph.close()


# ----------------------------------------------------------------------------- simulator


class _Publishing(Node):
    """A local node whose outputs are also published on the bus (numbered in the book)."""

    def __init__(self, inner: Node, writers: Mapping[str, TopicWriter], book: SeqBook) -> None:
        self.inner = inner
        self.name = inner.name
        self.period_ns = inner.period_ns
        self.inputs = inner.inputs
        self.outputs = inner.outputs
        self.writers = writers
        self.book = book

    def _out(self, out: dict[str, Message]) -> dict[str, Message]:
        for port, msg in out.items():
            topic = self.outputs[port].topic
            self.book.set(topic, self.writers[topic].publish(msg))
        return out

    def reset(self, t_ns: int) -> dict[str, Message]:
        return self._out(self.inner.reset(t_ns))

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        return self._out(self.inner.step(t_ns, inputs))


def describe_remote(session: Any, name: str, namespace: str, timeout_s: float,
                    alive: Callable[[], None] = lambda: None) -> dict[str, Any]:
    """Wait until the node ``name`` answers ``describe``; return its description."""
    key = control_key(name, "describe", namespace)
    deadline = time.monotonic() + timeout_s
    while True:
        for reply in session.get(key, timeout=2.0):
            if reply.ok is not None:
                return dict(unpack_json(reply.ok.payload))
        if time.monotonic() > deadline:
            raise NodeLost(name, f"did not come up in {timeout_s:g} s")
        alive()
        time.sleep(0.05)


def _status(session: Any, namespace: str, **data: Any) -> None:
    session.put(topic_key(STATUS_KEY, namespace), pack_json(data))


def write_result(run_dir: Path, arrays: Mapping[str, np.ndarray], info: Mapping[str, Any]) -> None:
    """The simulator's record of the run, written whole or not at all."""
    tmp = run_dir / (RESULT_ARRAYS + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, run_dir / RESULT_ARRAYS)
    tmp_info = run_dir / (RESULT_INFO + ".tmp")
    tmp_info.write_text(json.dumps(info, allow_nan=True))
    os.replace(tmp_info, run_dir / RESULT_INFO)


def run_simulator_lockstep(
    desc: RunDescription,
    session: Any,
    run_dir: Path,
    *,
    namespace: str = "",
    stream: bool = False,
) -> int:
    """Drive a lock-step run from this process; write the result into ``run_dir``.

    With ``stream``, every tick's new messages go to the supervisor as a tick record
    (:func:`~flatfloor.runtime.zenoh_transport.pack_tick_record`, key ``_flatfloor/ticks``)
    for its log and live view.

    Returns 0 when the run completed, 3 when a node was lost (the result holds the part
    that ran and the reason), 130 when interrupted.
    """
    rt = desc.cfg.sim.runtime
    floor = load_floor(desc.cfg.floor)
    graph = graph_for(desc, session, run_token=run_dir.name)
    ros_node = graph.node("simulator") if graph is not None else None
    traj_msg, plan_time = fetch_trajectory(session, namespace, rt.startup_timeout, graph,
                                           "simulator")
    traj = _start_state(None, traj_msg)
    local = build_nodes(desc, trajectory=traj, floor=floor, only=simulator_node_names(desc))
    plant, mocap, recorder = local["plant"], local["mocap"], local["recorder"]
    assert isinstance(plant, Plant) and isinstance(mocap, MotionCapture)
    assert isinstance(recorder, Recorder)

    book = SeqBook()
    clock = TickClock()
    n = desc.model.n_thrusters
    descriptions = {
        name: describe_remote(session, name, namespace, rt.startup_timeout)
        for name in REMOTE_NODES
    }
    readers: dict[str, TopicReader] = {}
    for d in descriptions.values():
        for port in d["outputs"].values():
            readers[port["topic"]] = TopicReader(
                session, port["topic"], MESSAGE_TYPES[port["type"]], namespace=namespace,
                lockstep=True, n_thrusters=n, ros2=ros_node,
            )
    remote = {
        name: RemoteNode(session, d, readers, book, namespace=namespace,
                         timeout_s=rt.step_timeout, clock=clock)
        for name, d in descriptions.items()
    }
    writers = {
        p.topic: TopicWriter(session, p.topic, p.type, namespace=namespace, ros2=ros_node)
        for node in local.values() for p in node.outputs.values()
    }
    clock_pub = _ClockPublisher(session, ros_node) if ros_node is not None else None
    warm_up(list(local.values()))
    ex = Executor()
    for name in node_names(desc):
        if name in local:
            ex.add(_Publishing(local[name], writers, book) if local[name].outputs else local[name])
        elif name in remote:
            ex.add(remote[name])
    # the events the nodes report on their ports, local and remote, collected every tick
    events = EventRecorder(event_topics(ex.nodes), math.gcd(*(n.period_ns for n in ex.nodes)))
    ex.add(events)

    failure: str | None = None
    status = 0
    own = Deadlines()  # the simulator's own part of each tick: plant, sensors, recorder
    sent: dict[str, Message] = {}
    ticks_pub = session.declare_publisher(
        topic_key(TICKS_KEY, namespace), congestion_control=zenoh.CongestionControl.BLOCK
    ) if stream else None

    def send(t_ns: int, extra: Mapping[str, bytes] | None = None) -> None:
        if ticks_pub is None:
            return
        changed: dict[str, bytes] = dict(extra or {})
        for topic, msg in ex.topics.items():
            if msg is None or sent.get(topic) is msg:
                continue
            sent[topic] = msg
            src = writers.get(topic)
            data = src.last_payload if src is not None else readers[topic].latest_payload
            changed[topic] = data if data is not None else encode_message(msg)
        ticks_pub.put(pack_tick_record(t_ns, ex.t_ns, changed))
    _status(session, namespace, state="running", pid=os.getpid())
    wall0 = time.monotonic()
    try:
        ex.reset(0)
        send(0, {"/planner/trajectory": encode_message(traj_msg)})
        until = desc.duration_ns + 1
        base = ex.base_period_ns
        wall0 = time.monotonic()
        last_report = wall0
        while ex.t_ns < until:
            if rt.realtime:
                wait = wall0 + ex.t_ns / NS_PER_S - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                clock.deadline = wall0 + (ex.t_ns + base) / NS_PER_S
            t_tick = time.monotonic()
            clock.remote_s = 0.0
            if clock_pub is not None:  # use_sim_time nodes: the time of the tick now run
                clock_pub.publish(ex.t_ns)
            with deferred():  # a signal stops the run between two ticks: a tick cut in
                ex.step()     # two would tear the recorder's rows (and lose the record)
                send(ex.t_ns - base)
            now = time.monotonic()
            own.record(now - t_tick - clock.remote_s,
                       now - clock.deadline if clock.deadline is not None else 0.0)
            if plant.left_floor:
                break
            now = time.monotonic()
            if now - last_report > 1.0:
                _status(session, namespace, state="progress", t=ex.t_ns / NS_PER_S)
                last_report = now
    except NodeLost as e:
        failure, status = str(e), 3
    except (Stop, KeyboardInterrupt) as e:
        failure, status = f"interrupted ({e or 'SIGINT'})", 130
    wall_run = time.monotonic() - wall0
    # what ran is written whatever comes next: a second signal must not cut that short
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    reports: dict[str, Any] = {}
    for name, node in remote.items():
        try:
            reports[name] = node.finish(timeout_s=0.5 if failure else 5.0)
        except NodeLost:
            reports[name] = None
    result = recorder.result()
    deadlines = {name: node.deadlines.as_dict() for name, node in remote.items()}
    deadlines["simulator"] = own.as_dict()
    info = {
        "failure": failure,
        "t_reached_s": ex.t_ns / NS_PER_S,
        "ticks": own.steps,
        "run_wall_s": wall_run,
        "realtime": rt.realtime,
        "plan_time_s": plan_time,
        "plant_stats": vars(plant.stats),
        "mocap_dropped": mocap.dropped,
        "events": run_events(events.entries),
        "deadlines": deadlines,
        "topics": {name: (r or {}).get("topics", {}) for name, r in reports.items()},
    }
    arrays = {
        "t": result.t, "x": result.x, "x_ref": result.x_ref, "x_est": result.x_est,
        "y": result.y, "u": result.u, "traj_t": traj_msg.t, "traj_x": traj_msg.x,
        "traj_u": traj_msg.u, "traj_dx": traj_msg.dx,
    }
    write_result(run_dir, arrays, info)
    _status(session, namespace, state="done", failure=failure)
    if graph is not None:
        graph.close()
    return status


class _ClockPublisher:
    """``/clock`` (``rosgraph_msgs/Clock``) of a lock-step run, for ``use_sim_time`` nodes:
    the time of each tick as it starts."""

    TYPE = "rosgraph_msgs/Clock"

    def __init__(self, session: Any, node: Any) -> None:
        self.entity = node.publisher(CLOCK_TOPIC, self.TYPE)
        self.pub = session.declare_publisher(
            self.entity.key, congestion_control=zenoh.CongestionControl.BLOCK, express=True)
        self.seq = 0

    def publish(self, t_ns: int) -> None:
        sec, nsec = divmod(int(t_ns), NS_PER_S)
        self.seq += 1
        self.pub.put(encode_fields(self.TYPE, {"clock": {"sec": sec, "nanosec": nsec}}),
                     attachment=pack_attachment(self.seq, self.entity.gid))


WALLCLOCK_MAX_SAMPLES = 10**9
"""Samples a recording wall-clock simulator takes at most without ``--duration`` (at 10 Hz
three years; the samples kept for the report are thinned, the CSV streams)."""


class _TopicView:
    """What :class:`~flatfloor.io.mcap_log.TopicLogger` reads of an executor: the latest
    message of every topic (here a wall-clock host's)."""

    def __init__(self) -> None:
        self.topics: dict[str, Message | None] = {}


def run_simulator_wallclock(
    desc: RunDescription,
    session: Any,
    *,
    namespace: str = "",
    initial_state: list[float] | None = None,
    duration_s: float | None = None,
    stamp_offset_ns: int = 0,
    record_dir: Path | None = None,
    argv: list[str] | None = None,
) -> dict[str, Any]:
    """The plant and its sensors on the wall clock, against whatever publishes the commands
    (a digital twin of the platform for a stack under test); return the host's report.

    With ``record_dir`` (an existing, empty folder) it also records the run there as
    :func:`flatfloor.running.record.record` does: ``log.mcap`` (every message of every topic
    it sees, each as it arrives: the truth, the sensors, the plan, the estimate, the
    reference, the commands and the plant's statistics; ``log.partial.mcap`` until the node
    stops), ``timeseries.csv``, ``metrics.json`` and ``events.json`` (the simulator's own
    nodes' events), the samples taken at the controller's rate from the latest message of
    each topic. ``argv``: the command line the log records (default ``sys.argv``)."""
    traj_msg: PlannedTrajectory | None = None
    plan_time = 0.0
    graph = graph_for(desc, session, namespace)
    if initial_state is None:
        traj_msg, plan_time = fetch_trajectory(session, namespace,
                                               desc.cfg.sim.runtime.startup_timeout, graph,
                                               "simulator")
        traj = _start_state(None, traj_msg)
    else:
        traj = _start_state(initial_state, None)
    floor = load_floor(desc.cfg.floor)
    recording = record_dir is not None
    names = tuple(n for n in simulator_node_names(desc) if recording or n != "recorder")
    stream = None
    if record_dir is not None:
        csv = record_dir / "timeseries.csv"
        stream = run_stream(desc, floor, keep=KEEP_SAMPLES,
                            timeseries=lambda n: TimeseriesWriter(csv, n))
    local = build_nodes(desc, trajectory=traj, floor=floor, only=names, stream=stream)
    recorder = local.get("recorder")
    if isinstance(recorder, Recorder):  # the whole wall-clock run, not the scenario's span
        period_s = desc.period_ns / NS_PER_S
        recorder.n_samples = (math.ceil(duration_s / period_s) + 2 if duration_s is not None
                              else WALLCLOCK_MAX_SAMPLES)
    nodes = list(local.values())  # in stepping order: the plant last
    events = None
    if recording:
        events = EventRecorder(event_topics(nodes), math.gcd(*(n.period_ns for n in nodes)))
        nodes.insert(len(nodes) - 1, events)
    host = NodeHost(session, nodes, namespace="" if graph is not None else namespace,
                    lockstep=False, n_thrusters=desc.model.n_thrusters,
                    stamp_offset_ns=stamp_offset_ns, ros2=graph, ros2_name="simulator")
    host.warm_up()
    log = logger = None
    view = _TopicView()
    if record_dir is not None:
        log = McapLog(record_dir / PARTIAL_LOG_NAME)
        for name, data in start_metadata(config_to_dict(desc.cfg), desc.name, argv).items():
            log.add_metadata(name, data)
        # on the wall clock the nodes' stamps need not fall on one grid: every message is logged
        logger = TopicLogger([log], desc.period_ns,
                             every_sample={*host.readers, *host.writers, PLANNER_TRAJECTORY})

    first = [True]

    def on_tick(t_ns: int) -> None:
        assert logger is not None
        if first[0] and traj_msg is not None:  # the plan, once, at the start
            view.topics = {**host.topics, PLANNER_TRAJECTORY: traj_msg}
        else:
            view.topics = host.topics
        first[0] = False
        logger(t_ns, view)  # type: ignore[arg-type]

    wall0 = time.perf_counter()
    status = "complete"
    try:
        try:
            host.serve_wallclock(duration_s, on_tick=on_tick if logger is not None else None)
        except (Stop, KeyboardInterrupt) as e:
            status = "complete" if duration_s is None else f"interrupted ({e or 'SIGINT'})"
        report = host.report()
    except BaseException as e:  # a fault: the log says so, the folder is kept as DIR.partial
        if log is not None and stream is not None:
            log.add_metadata("flatfloor.run", {"status": f"stopped ({type(e).__name__})"})
            log.close()
            stream.abort()
        raise
    finally:
        host.close()
        if graph is not None:
            graph.close()
    if record_dir is not None and log is not None and logger is not None:
        # what ran is written whatever comes next: a second signal must not cut that short
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        plant = local["plant"]
        recorder = local["recorder"]
        assert isinstance(plant, Plant) and isinstance(recorder, Recorder)
        assert stream is not None and events is not None
        logger.finish()
        outcome = run_outcome(
            desc, recorder.result(), plant.stats, wall_time_s=time.perf_counter() - wall0,
            plan_time_s=plan_time,
            trajectory=message_trajectory(traj_msg) if traj_msg is not None else None,
            accumulated=stream.metrics, events=run_events(events.entries),
        )
        stream.close()
        m = outcome.metrics
        log.add_metadata("flatfloor.run", {
            "status": status, "scenario": desc.name, "clock": "wall",
            "duration_s": repr(m["duration_s"]), "wall_time_s": repr(m["wall_time_s"]),
            "plan_time_s": repr(m["plan_time_s"]), "sample_period_s": repr(desc.period_s),
        })
        log.add_metadata("flatfloor.events",
                         {"json": json.dumps(outcome.result.meta.get("events", []))})
        n_logged = sum(c for _, c in log.counts().values())
        log.close()
        (record_dir / PARTIAL_LOG_NAME).replace(record_dir / LOG_NAME)
        write_json(record_dir / "metrics.json", outcome.metrics)
        write_json(record_dir / "events.json", outcome.result.meta.get("events", []))
        report["recorded"] = {"samples": len(outcome.result.t), "log_messages": n_logged}
    return report


def summarize_deadlines(deadlines: Mapping[str, Mapping[str, Any]]) -> str:
    """``observer 0/600 (longest 2.1 ms), …``: misses / steps, and the longest step."""
    parts = []
    for name, d in deadlines.items():
        worst = d.get("worst_step_s")
        longest = f" (longest {1e3 * worst:.1f} ms)" if worst else ""
        parts.append(f"{name} {d.get('misses', 0)}/{d.get('steps', 0)}{longest}")
    return ", ".join(parts)


def epoch_offset(start_time: float | None) -> int:
    """Node time 0 as a wall-clock epoch [ns]: ``start_time`` [s since the epoch] or now."""
    return int(round(start_time * 1e9)) if start_time is not None else time.time_ns()
