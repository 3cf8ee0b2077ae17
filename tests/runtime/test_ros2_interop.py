"""flatfloor's nodes on a ROS 2 graph, checked against a ROS 2 client that is not ours.

The other ROS 2 node is zenoh-ros2-sdk (PyPI), an independent pure-Python rmw_zenoh client:
its own key expressions, liveliness tokens, attachments and type hashes, and rosbags' CDR.
Its message definitions come from rosbags' ROS 2 Jazzy typestore (the standard types) and
from our ``.msg`` files (``flatfloor_msgs``), never from flatfloor's Python code. Every test
talks only to a Zenoh router on 127.0.0.1 that this module opens (multicast scouting off);
the SDK's sessions join it as peers listening on loopback only.

- hardware in the loop: flatfloor's planner, observer, controller and modulator on the wall
  clock; the SDK discovers the nodes and topics, calls the planner service, publishes a
  pose-only motion capture the observer follows and decodes the valve commands;
- the simulator alone as the platform: the SDK drives its valves and reads its motion
  capture;
- a lock-step ``--ros2`` run: the same metrics and time series as the in-process run, with
  ``/clock`` and ``/mocap/pose`` seen by the SDK while it runs.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh_ros2_sdk as zs
from rosbags.typesys import Stores, get_typestore  # the SDK's own dependency
from zenoh_ros2_sdk import message_registry

from flatfloor.config import load_config
from flatfloor.running.description import describe
from flatfloor.runtime.ros2 import ADMIN_SPACE
from flatfloor.runtime.zenoh_transport import (
    free_loopback_port,
    loopback_endpoint,
    open_session,
)

RULE = "=" * 80
START = (2.0, 2.0, 0.3, 0.0, 0.0, 0.0, 0.0)


def _write_definitions(root: Path) -> None:
    """``<root>/<pkg>/msg/<Type>.msg`` for every type of rosbags' ROS 2 Jazzy store and for
    our own package (and its service), as the SDK's message registry reads them."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for name in store.types:
        pkg, kind, type_ = name.split("/")
        if kind != "msg":
            continue
        text = store.generate_msgdef(name, ros_version=2)[0].split(RULE)[0]
        (root / pkg / "msg").mkdir(parents=True, exist_ok=True)
        (root / pkg / "msg" / f"{type_}.msg").write_text(text)
    own = resources.files("flatfloor").joinpath("msg")
    (root / "flatfloor_msgs" / "msg").mkdir(parents=True)
    (root / "flatfloor_msgs" / "srv").mkdir(parents=True)
    for p in own.iterdir():
        if p.name.endswith(".msg"):
            (root / "flatfloor_msgs" / "msg" / p.name).write_text(p.read_text())
    for p in own.joinpath("srv").iterdir():
        if p.name.endswith(".srv"):
            (root / "flatfloor_msgs" / "srv" / p.name).write_text(p.read_text())


@pytest.fixture(scope="module")
def graph(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """A router on a free loopback port, and the SDK set up to use it."""
    root = tmp_path_factory.mktemp("ros2_msgs")
    _write_definitions(root)
    # the SDK keeps one registry and one session per process: point them at ours
    message_registry._registry = message_registry.MessageRegistry(str(root))
    port = free_loopback_port()
    router = open_session("router", listen=(loopback_endpoint(port),))
    os.environ["ZENOH_CONFIG_OVERRIDE"] = (
        'listen/endpoints=["tcp/127.0.0.1:0"];scouting/multicast/enabled=false')
    session = zs.ZenohSession.get_instance("127.0.0.1", port)
    try:
        yield {"port": port, "router": loopback_endpoint(port), "session": session}
    finally:
        session.close()
        router.close()
        os.environ.pop("ZENOH_CONFIG_OVERRIDE", None)
        message_registry._registry = None


def _flatfloor(*args: str, log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "flatfloor.cli", *args],
                            stdout=log.open("wb"), stderr=subprocess.STDOUT)


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _until(what: str, ok: Any, timeout_s: float = 30.0, logs: Path | None = None) -> None:
    deadline = time.monotonic() + timeout_s
    while not ok():
        if time.monotonic() > deadline:
            tail = ""
            if logs is not None:
                tail = "\n".join(f"{p.name}: {p.read_text(errors='replace')[-400:]}"
                                 for p in sorted(logs.glob("*.log")))
            pytest.fail(f"{what} within {timeout_s:g} s\n{tail}")
        time.sleep(0.1)


def _node_names(port: int) -> set[str]:
    """The nodes of domain 0, from their NN liveliness tokens (as ``ros2 node list``)."""
    session = zs.ZenohSession.get_instance("127.0.0.1", port).session
    names = set()
    for reply in session.liveliness().get(f"{ADMIN_SPACE}/0/**", timeout=2.0):
        if reply.ok is not None:
            parts = str(reply.ok.key_expr).split("/")
            if parts[5] == "NN":
                names.add(parts[8])
    return names


def _stamp(ns: int) -> Any:
    time_cls = zs.get_message_class("builtin_interfaces/msg/Time")
    return time_cls(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(ns: int, frame: str) -> Any:
    return zs.get_message_class("std_msgs/msg/Header")(stamp=_stamp(ns), frame_id=frame)


# ----------------------------------------------------------------------------- in the loop


@pytest.fixture(scope="module")
def control_nodes(graph: dict[str, Any], tmp_path_factory: pytest.TempPathFactory
                  ) -> Iterator[Path]:
    """flatfloor's planner, observer, controller and modulator, ROS 2 nodes on the wall
    clock (the stack that drives a real platform)."""
    logs = tmp_path_factory.mktemp("ros2_hil")
    common = ["--ros2", "--router", graph["router"], "--scenario", "line", "--floor", "flat"]
    procs = [_flatfloor("node", role, *common, log=logs / f"{role}.log")
             for role in ("planner", "observer", "controller", "modulator")]
    try:
        _until("the four nodes on the graph",
               lambda: {"planner", "observer", "controller", "modulator"} <= _node_names(
                   graph["port"]), 90.0, logs)
        wanted = {"/cmd/thrusters", "/cmd/wheel", "/observer/estimate", "/observer/odom",
                  "/planner/path", "/controller/reference"}
        _until("their topics", lambda: wanted <= {t for t, _ in zs.get_topic_names_and_types(
            router_port=graph["port"], timeout=1.0)}, 60.0, logs)
        yield logs
    finally:
        _stop(procs)


def test_the_client_discovers_flatfloors_nodes_topics_and_service(
        graph: dict[str, Any], control_nodes: Path) -> None:
    port = graph["port"]
    topics = dict(zs.get_topic_names_and_types(router_port=port, timeout=2.0))
    assert topics["/cmd/thrusters"] == ["flatfloor_msgs/msg/ThrusterCommand"]
    assert topics["/observer/estimate"] == ["flatfloor_msgs/msg/StateEstimate"]
    assert topics["/observer/odom"] == ["nav_msgs/msg/Odometry"]
    assert topics["/planner/path"] == ["nav_msgs/msg/Path"]
    # the observer subscribes to the motion capture as a ROS 2 motion capture publishes it
    assert topics["/mocap/pose"] == ["geometry_msgs/msg/PoseStamped"]
    assert topics["/wheel/encoder"] == ["sensor_msgs/msg/JointState"]
    info = zs.get_topic_info("/cmd/thrusters", router_port=port, timeout=2.0, verbose=True)
    assert [p.node_name for p in info.publishers] == ["modulator"]
    services = dict(zs.get_service_names_and_types(router_port=port, timeout=2.0))
    assert services["/planner/plan_trajectory"] == ["flatfloor_msgs/srv/PlanTrajectory"]


def test_the_client_calls_the_planner_service(graph: dict[str, Any],
                                              control_nodes: Path) -> None:
    client = zs.ROS2ServiceClient("/planner/plan_trajectory",
                                  "flatfloor_msgs/srv/PlanTrajectory",
                                  router_port=graph["port"], timeout=60.0)
    own = client.call(scenario="")
    assert own is not None and own.success and own.message == ""
    knots = own.trajectory.knots
    assert len(knots) > 10
    assert all(b.t > a.t for a, b in itertools.pairwise(knots))
    other = client.call(scenario="semicircle")  # planned on request, with its time
    assert other is not None and other.success and other.plan_time_s > 0
    assert len(other.trajectory.knots) > 10
    assert other.trajectory.knots[-1].t != knots[-1].t
    bad = client.call(scenario="no-such-mission")
    assert bad is not None and not bad.success and "no-such-mission" in bad.message
    assert len(bad.trajectory.knots) == 0


def test_the_client_decodes_the_valve_commands(graph: dict[str, Any],
                                              control_nodes: Path) -> None:
    commands: list[Any] = []
    sub = zs.ROS2Subscriber("/cmd/thrusters", "flatfloor_msgs/msg/ThrusterCommand",
                            commands.append, router_port=graph["port"])
    try:
        _until("valve commands", lambda: len(commands) >= 10, 20.0, control_nodes)
    finally:
        sub.close()
    n = describe("line", load_config([], []), check_roles=False).model.n_thrusters
    assert all(len(c.on) == n and c.header.frame_id == "base_link" for c in commands)
    stamps = [c.header.stamp.sec + 1e-9 * c.header.stamp.nanosec for c in commands]
    assert stamps == sorted(stamps) and abs(stamps[-1] - time.time()) < 5.0  # wall clock


def test_a_pose_only_motion_capture_drives_the_observer(graph: dict[str, Any],
                                                        tmp_path: Path) -> None:
    """A motion capture that publishes PoseStamped only (no velocity, no wheel encoder): the
    observer (in its own ROS namespace, no controller there) follows it."""
    port = graph["port"]
    proc = _flatfloor("node", "observer", "--ros2", "--router", graph["router"],
                      "--namespace", "probe", "--initial-state", ",".join(map(str, START)),
                      "--duration", "60", log=tmp_path / "observer.log")
    estimates: list[Any] = []
    x, y, th = START[0] + 0.03, START[1] - 0.02, START[2] + 0.05  # where it is, still
    try:
        _until("the observer's estimate in /probe", lambda: "/probe/observer/estimate" in {
            t for t, _ in zs.get_topic_names_and_types(router_port=port, timeout=1.0)},
            60.0, tmp_path)
        est_sub = zs.ROS2Subscriber("/probe/observer/estimate",
                                    "flatfloor_msgs/msg/StateEstimate", estimates.append,
                                    router_port=port)
        pose_pub = zs.ROS2Publisher("/probe/mocap/pose", "geometry_msgs/msg/PoseStamped",
                                    router_port=port)
        pose = zs.get_message_class("geometry_msgs/msg/Pose")(
            position=zs.get_message_class("geometry_msgs/msg/Point")(x=x, y=y, z=0.0),
            orientation=zs.get_message_class("geometry_msgs/msg/Quaternion")(
                x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)))
        t0 = time.monotonic()
        while time.monotonic() - t0 < 5.0:  # a motion capture at 20 Hz
            pose_pub.publish(header=_header(time.time_ns(), "world"), pose=pose)
            time.sleep(0.05)
        time.sleep(0.3)
        est_sub.close()
        pose_pub.close()
    finally:
        _stop([proc])
    assert estimates
    last = estimates[-1].state
    assert abs(last.x - x) < 2e-3 and abs(last.y - y) < 2e-3
    assert abs(math.remainder(last.theta - th, math.tau)) < 5e-3
    # a still platform: the velocity estimated from poses alone goes to zero
    assert math.hypot(last.vx, last.vy) < 5e-3 and abs(last.omega) < 0.01
    assert "rejected messages none" in (tmp_path / "observer.log").read_text()


# ----------------------------------------------------------------------------- the platform


def test_the_simulator_alone_is_a_platform_an_outside_controller_drives(
        graph: dict[str, Any], tmp_path: Path) -> None:
    """The simulator node as a stand-in for the platform (in the ROS namespace /platform):
    the client opens a set of valves and sees, on its /mocap/pose and /mocap/twist, the
    platform accelerate as the thrusters push it."""
    port = graph["port"]
    model = describe("line", load_config([], []), check_roles=False).model
    # (3, n): F_x, F_y, τ of each thruster at full force (the wrench map's column 0 is the
    # wheel torque's; its others are per newton of each thruster)
    w = np.asarray(model.wrench_matrix)[:, 1:] * np.asarray(model.forces)
    best = max((s for k in range(1, model.n_thrusters + 1)
                for s in itertools.combinations(range(model.n_thrusters), k)),
               key=lambda s: w[0, list(s)].sum() - 10 * abs(w[2, list(s)].sum())
               - 10 * abs(w[1, list(s)].sum()))
    on = np.zeros(model.n_thrusters, dtype=bool)
    on[list(best)] = True
    force = w[:2, on].sum(axis=1)
    state = (2.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # θ = 0: body frame = world frame
    # its own namespace: the control nodes of the other tests command /cmd/thrusters
    proc = _flatfloor("node", "simulator", "--ros2", "--router", graph["router"], "--floor",
                      "flat", "--namespace", "platform", "--initial-state",
                      ",".join(map(str, state)), "--duration", "40",
                      log=tmp_path / "simulator.log")
    poses: list[Any] = []
    twists: list[Any] = []
    try:
        _until("the simulator on the graph", lambda: "simulator" in _node_names(port), 60.0,
               tmp_path)
        pose_sub = zs.ROS2Subscriber("/platform/mocap/pose", "geometry_msgs/msg/PoseStamped",
                                     poses.append, router_port=port)
        twist_sub = zs.ROS2Subscriber("/platform/mocap/twist", "geometry_msgs/msg/TwistStamped",
                                      twists.append, router_port=port)
        valves = zs.ROS2Publisher("/platform/cmd/thrusters",
                                  "flatfloor_msgs/msg/ThrusterCommand", router_port=port)
        wheel = zs.ROS2Publisher("/platform/cmd/wheel", "flatfloor_msgs/msg/WheelCommand",
                                 router_port=port)
        _until("motion capture samples", lambda: len(poses) > 5, 20.0, tmp_path)
        still = (poses[-1].pose.position.x, poses[-1].pose.position.y)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.0:
            now = time.time_ns()
            valves.publish(header=_header(now, "base_link"), on=on)
            wheel.publish(header=_header(now, "base_link"), torque=0.0)
            time.sleep(0.05)
        fired_s = time.monotonic() - t0
        closed = np.zeros(model.n_thrusters, dtype=bool)
        for _ in range(5):
            valves.publish(header=_header(time.time_ns(), "base_link"), on=closed)
            time.sleep(0.05)
        time.sleep(1.0)
        for entity in (pose_sub, twist_sub, valves, wheel):
            entity.close()
    finally:
        _stop([proc])
    v = np.array([twists[-1].twist.linear.x, twists[-1].twist.linear.y])
    moved = np.array([poses[-1].pose.position.x - still[0],
                      poses[-1].pose.position.y - still[1]])
    expected = force / model.mass * fired_s  # the velocity the impulse gives [m/s]
    cos = float(v @ force) / (np.linalg.norm(v) * np.linalg.norm(force))
    assert cos > math.cos(math.radians(10))
    assert 0.6 < np.linalg.norm(v) / np.linalg.norm(expected) < 1.4
    assert float(moved @ force) > 0
    # the twist carries the pose's stamp: the two halves of one motion-capture sample
    assert {(t.header.stamp.sec, t.header.stamp.nanosec) for t in twists} & {
        (p.header.stamp.sec, p.header.stamp.nanosec) for p in poses}


# ----------------------------------------------------------------------------- lock-step


def test_a_lockstep_ros2_run_is_the_in_process_run(graph: dict[str, Any],
                                                   tmp_path: Path) -> None:
    """``flatfloor run --runtime zenoh --ros2`` on the client's graph: the metrics and time
    series of the in-process run, bit for bit, while the client sees /clock tick with the
    run and decodes its motion capture; and that with the other tests' wall-clock control
    nodes (another planner, observer, controller, modulator) still on the same graph."""
    port = graph["port"]
    clocks: list[Any] = []
    poses: list[Any] = []
    clock_sub = zs.ROS2Subscriber("/clock", "rosgraph_msgs/msg/Clock", clocks.append,
                                  router_port=port)
    pose_sub = zs.ROS2Subscriber("/mocap/pose", "geometry_msgs/msg/PoseStamped",
                                 poses.append, router_port=port)
    args = ["circle", "--set", "scenario.duration=8", "--seed", "3"]
    ros2 = subprocess.run(
        [sys.executable, "-m", "flatfloor.cli", "run", *args, "--runtime", "zenoh", "--ros2",
         "--router", graph["router"], "--out", str(tmp_path / "ros2")],
        capture_output=True, text=True, timeout=300)
    assert ros2.returncode == 0, ros2.stderr[-2000:]
    inproc = subprocess.run(
        [sys.executable, "-m", "flatfloor.cli", "run", *args, "--out",
         str(tmp_path / "inproc")], capture_output=True, text=True, timeout=300)
    assert inproc.returncode == 0, inproc.stderr[-2000:]
    time.sleep(0.5)
    clock_sub.close()
    pose_sub.close()
    assert (tmp_path / "ros2" / "timeseries.csv").read_bytes() == (
        tmp_path / "inproc" / "timeseries.csv").read_bytes()
    a = json.loads((tmp_path / "ros2" / "metrics.json").read_text())
    b = json.loads((tmp_path / "inproc" / "metrics.json").read_text())
    timing = {"wall_time_s", "plan_time_s"}
    assert {k: v for k, v in a.items() if k not in timing} == {
        k: v for k, v in b.items() if k not in timing}
    # /clock: the time of every tick of the executor, in order, from 0 to the end
    ticks = np.array([c.clock.sec * 1_000_000_000 + c.clock.nanosec for c in clocks])
    base = describe("circle", load_config([], []), check_roles=False).plant_period_ns
    assert ticks[0] == 0 and ticks[-1] == 8_000_000_000
    assert np.all(np.diff(ticks) == base)
    # the motion capture at its rate, stamped on the run's clock
    stamps = np.array([p.header.stamp.sec * 1_000_000_000 + p.header.stamp.nanosec
                       for p in poses])
    assert len(stamps) >= 70 and np.all(np.diff(stamps) > 0) and stamps[-1] <= ticks[-1]
