"""``log.mcap``: ROS 2 messages that an independent reader decodes, lossless round trips,
metadata, and what a crash leaves."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
import yaml

from flatfloor.cli import main
from flatfloor.io.mcap_log import LogError, McapLog, read_log
from flatfloor.messages import ros as rt
from flatfloor.messages.types import (
    ControlRequest,
    MocapPose,
    PlannedTrajectory,
    PlatformState,
    ReferenceState,
    StateEstimate,
    ThrusterCommand,
    WheelCommand,
    WheelEncoder,
)
from flatfloor.model.se2 import quaternion_multiply, quaternion_yaw, yaw_quaternion
from flatfloor.runtime.node import _same

EXPECTED_TOPICS = {
    "/truth/state": "flatfloor_msgs/PlatformState",
    "/mocap/pose": "flatfloor_msgs/MocapPose",
    "/wheel/encoder": "sensor_msgs/JointState",
    "/observer/estimate": "flatfloor_msgs/StateEstimate",
    "/planner/trajectory": "flatfloor_msgs/Trajectory",
    "/planner/path": "nav_msgs/Path",
    "/controller/reference": "flatfloor_msgs/Reference",
    "/controller/request": "flatfloor_msgs/ControlRequest",
    "/controller/thruster_health": "flatfloor_msgs/ThrusterHealth",
    "/cmd/thrusters": "flatfloor_msgs/ThrusterCommand",
    "/cmd/wheel": "flatfloor_msgs/WheelCommand",
    "/plant/stats": "flatfloor_msgs/PlantStats",
    "/tf": "tf2_msgs/TFMessage",
}


def sample_messages() -> list:
    rng = np.random.default_rng(7)
    a = rng.normal(size=(7, 7))
    q = quaternion_multiply(yaw_quaternion(3.0), yaw_quaternion(0.4))
    return [
        PlatformState(1_500_000_001, np.array([0.3, -1.2, 7.9, 0.01, -0.02, 0.031, 55.0])),
        PlatformState(2, np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, np.nan])),
        StateEstimate(2_000_000_000, rng.normal(size=7), a @ a.T),
        MocapPose(3, rng.normal(size=2), q, quaternion_yaw(q), rng.normal(size=2), -0.2),
        WheelEncoder(4, -12.5),
        ThrusterCommand(5, np.array([1, 0, 0, 1, 0, 0, 0, 1], dtype=bool)),
        ThrusterCommand(5, np.zeros(3, dtype=bool)),
        WheelCommand(6, -0.7),
        ControlRequest(7, rng.normal(size=9)),
        ReferenceState(8, rng.normal(size=7), rng.normal(size=9)),
        PlannedTrajectory(9, np.arange(4.0), rng.normal(size=(4, 7)), rng.normal(size=(4, 9)),
                          rng.normal(size=(4, 7))),
        PlannedTrajectory(9, np.arange(2.0), rng.normal(size=(2, 7)), rng.normal(size=(2, 1)),
                          rng.normal(size=(2, 7))),
        rt.PlantStats(10, 1.5, 2.25, 0.125),
    ]


@pytest.mark.parametrize("msg", sample_messages(), ids=lambda m: type(m).__name__)
def test_encode_decode_is_lossless(msg):
    data = rt.encode(msg)
    assert data[:4] == b"\x00\x01\x00\x00"
    back = rt.decode(type(msg), data)
    assert _same(msg, back)  # bit for bit, NaN included
    assert _same(msg, rt.decode(rt.ros_type(type(msg)), data))


def _as_dict(obj):
    """A message decoded by mcap_ros2 as nested dicts and lists."""
    if hasattr(obj, "__slots__"):
        return {k: _as_dict(getattr(obj, k)) for k in obj.__slots__}
    if isinstance(obj, list | tuple):
        return [_as_dict(v) for v in obj]
    return obj


def _assert_same_dict(got, want, where=""):
    if isinstance(want, dict):
        assert set(got) == set(want), where
        for k in want:
            _assert_same_dict(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_same_dict(g, w, f"{where}[{i}]")
    else:
        assert got == want or (got != got and want != want), (where, got, want)


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert main(["run", "line", "--floor", "default", "--out", str(out), "--quiet",
                 "--set", "scenario.duration=20", "--seed", "3"]) == 0
    return out


def test_an_independent_reader_decodes_every_message(run_log):
    """The ``mcap`` package with mcap_ros2's decoder reads the log: every message decodes
    from its embedded ros2msg schema to the fields to_ros() gives."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(run_log / "log.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count > 1000
        assert {c.topic: summary.schemas[c.schema_id].name
                for c in summary.channels.values()} == EXPECTED_TOPICS
        assert all(c.message_encoding == "cdr" for c in summary.channels.values())
        assert all(s.encoding == "ros2msg" for s in summary.schemas.values())
        assert len(summary.chunk_indexes) >= 2  # chunked
        n = 0
        counts: dict[str, int] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            n += 1
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema.name in rt.DECODABLE_TYPES:
                ours = rt.decode(schema.name, message.data)
                _assert_same_dict(_as_dict(decoded), rt.to_ros(ours), channel.topic)
        assert n == summary.statistics.message_count
        assert counts["/truth/state"] == counts["/tf"] == 202  # 0 … 20.1 s at 10 Hz
        assert counts["/planner/trajectory"] == counts["/planner/path"] == 1
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {"flatfloor", "numpy", "casadi", "python"} <= set(meta["flatfloor"])
    assert meta["flatfloor"]["scenario"] == "line"
    config = yaml.safe_load(meta["config"]["yaml"])
    assert config == json.loads(meta["config"]["json"])
    assert config["seed"] == 3 and config["floor"]["map"] == "default"
    assert meta["flatfloor.run"]["status"] == "complete"


def test_log_holds_the_truth_and_commands_of_the_timeseries(run_log):
    from flatfloor.io.outputs import read_timeseries

    log = read_log(run_log / "log.mcap")
    ts = read_timeseries(run_log / "timeseries.csv")
    truth = {m.stamp_ns: m.x for m in log.topics["/truth/state"].messages}
    for k in (0, 57, len(ts["t"]) - 1):
        t_ns = round(ts["t"][k] * 1e9)
        assert truth[t_ns][0] == ts["x"][k] and truth[t_ns][2] == ts["theta"][k]
    assert log.complete


def test_standard_types_from_other_writers_are_read(tmp_path):
    """A recording made by another tool: nav_msgs/Odometry, geometry_msgs/PoseStamped and
    sensor_msgs/JointState written by mcap_ros2's writer."""
    from mcap_ros2.writer import Writer

    path = tmp_path / "rec.mcap"
    th = 2.5
    stamp = {"sec": 12, "nanosec": 345}
    with open(path, "wb") as f:
        w = Writer(f)
        odom = w.register_msgdef("nav_msgs/Odometry", rt.schema_text("nav_msgs/Odometry"))
        pose = w.register_msgdef("geometry_msgs/PoseStamped",
                                 rt.schema_text("geometry_msgs/PoseStamped"))
        joint = w.register_msgdef("sensor_msgs/JointState",
                                  rt.schema_text("sensor_msgs/JointState"))
        q = {"x": 0.0, "y": 0.0, "z": math.sin(th / 2), "w": math.cos(th / 2)}
        w.write_message("/odom", odom, {
            "header": {"stamp": stamp, "frame_id": "odom_frame"}, "child_frame_id": "robot",
            "pose": {"pose": {"position": {"x": 1.0, "y": 2.0, "z": 0.0}, "orientation": q},
                     "covariance": [0.0] * 36},
            "twist": {"twist": {"linear": {"x": 0.1, "y": 0.0, "z": 0.0},
                                "angular": {"x": 0.0, "y": 0.0, "z": 0.05}},
                      "covariance": [0.0] * 36}}, 1, 1)
        w.write_message("/mocap/pose", pose, {
            "header": {"stamp": stamp, "frame_id": "mocap"},
            "pose": {"position": {"x": 1.5, "y": -0.5, "z": 0.1}, "orientation": q}}, 2, 2)
        w.write_message("/joints", joint, {
            "header": {"stamp": stamp, "frame_id": ""}, "name": ["x", "reaction_wheel"],
            "position": [], "velocity": [1.0, 30.0], "effort": []}, 3, 3)
        w.finish()
    log = read_log(path)
    odom_msg = log.topics["/odom"].messages[0]
    assert isinstance(odom_msg, PlatformState) and odom_msg.stamp_ns == 12_000_000_345
    np.testing.assert_allclose(odom_msg.x[:6], [1.0, 2.0, th, 0.1 * math.cos(th),
                                                0.1 * math.sin(th), 0.05], atol=1e-12)
    assert math.isnan(odom_msg.x[6])
    mocap = log.topics["/mocap/pose"].messages[0]
    assert isinstance(mocap, MocapPose) and mocap.theta == pytest.approx(th)
    assert np.isnan(mocap.velocity).all()
    assert log.topics["/joints"].messages[0].speed == 30.0


def test_a_crash_keeps_the_chunks_written_so_far(tmp_path):
    """The log is written unbuffered, chunk by chunk: a process that dies without closing it
    leaves every finished chunk readable."""
    path = tmp_path / "crash.mcap"
    log = McapLog(path, chunk_size=4096)
    for k in range(2000):
        log.write_message("/cmd/wheel", WheelCommand(k * 1000, float(k)))
    # the process dies here: nothing closes the writer, nothing flushes (file is unbuffered)
    data = path.read_bytes()
    copy = tmp_path / "copy.mcap"
    copy.write_bytes(data)
    got = read_log(copy)
    assert not got.complete
    msgs = got.topics["/cmd/wheel"].messages
    assert 1500 < len(msgs) < 2000 and [m.torque for m in msgs] == list(range(len(msgs)))
    log.close()


def test_a_due_flush_writes_the_chunk_in_progress(tmp_path, monkeypatch):
    """A log being written is readable up to its last flush (``maybe_flush`` writes the
    chunk in progress once :data:`FLUSH_INTERVAL_S` has passed), and logging goes on."""
    import flatfloor.io.mcap_log as mcap_log

    path = tmp_path / "live.mcap"
    copy = tmp_path / "copy.mcap"
    log = McapLog(path)
    for k in range(10):
        log.write_message("/cmd/wheel", WheelCommand(k * 1000, float(k)))
    log.maybe_flush()  # not due: the messages stay in the chunk
    copy.write_bytes(path.read_bytes())
    with pytest.raises(LogError):
        read_log(copy)
    monkeypatch.setattr(mcap_log, "FLUSH_INTERVAL_S", 0.0)
    log.maybe_flush()
    copy.write_bytes(path.read_bytes())
    got = read_log(copy)
    assert not got.complete
    assert [m.torque for m in got.topics["/cmd/wheel"].messages] == list(range(10))
    log.write_message("/cmd/wheel", WheelCommand(10_000, 10.0))
    log.close()
    got = read_log(path)
    assert got.complete and len(got.topics["/cmd/wheel"].messages) == 11
    assert log.counts() == {"/cmd/wheel": ("flatfloor_msgs/WheelCommand", 11)}


def test_writer_functions_and_write_make_the_same_log(tmp_path):
    """A topic's ``writer()`` (the run's per-message path) and ``write()`` number, index and
    count the messages alike, across chunks: the independent reader sees the same records
    and its summary (statistics, chunk and message indexes) agrees."""
    from mcap.reader import make_reader

    msgs = [(f"/t{k % 3}", k * 1000 + (k % 5) * 7, bytes([k % 251]) * (20 + k % 90))
            for k in range(3000)]
    paths = {}
    for way in ("write", "writer"):
        path = paths[way] = tmp_path / f"{way}.mcap"
        log = McapLog(path, chunk_size=5000)
        for topic, t, data in msgs:
            if way == "write":
                log.write(topic, "flatfloor_msgs/WheelCommand", data, t, t + 1)
            else:
                log.writer(topic, "flatfloor_msgs/WheelCommand")(data, t, t + 1)
        assert log.counts() == {f"/t{i}": ("flatfloor_msgs/WheelCommand", 1000) for i in range(3)}
        log.close()
    records = {}
    for way, path in paths.items():
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            assert summary.statistics.message_count == 3000
            assert sorted(summary.statistics.channel_message_counts.values()) == [1000] * 3
            assert len(summary.chunk_indexes) > 10
            assert summary.statistics.message_start_time == 0
            assert summary.statistics.message_end_time == msgs[-1][1]
            records[way] = [(c.topic, m.sequence, m.log_time, m.publish_time, m.data)
                            for _, c, m in reader.iter_messages(log_time_order=False)]
            by_index = [(c.topic, m.sequence, m.log_time)
                        for _, c, m in reader.iter_messages(log_time_order=True)]
        assert len(by_index) == 3000 and [r[2] for r in by_index] == sorted(r[2] for r in by_index)
    assert records["write"] == records["writer"]
    assert [r[1] for r in records["writer"] if r[0] == "/t1"] == list(range(1000))


def test_read_log_errors_name_the_file(tmp_path):
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\x01" + (1000).to_bytes(8, "little") + b"abc")
    with pytest.raises(LogError, match="x.mcap: truncated"):
        read_log(bad)
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "missing.mcap")


def test_schemas_are_complete_and_documented():
    """Every type's schema carries all its dependencies; our .msg files are documented."""
    for msg_type, name in rt.ROS_TYPES.items():
        schema_name, text = rt.ros_schema(msg_type)
        assert schema_name == name
        deps = {line[5:] for line in text.splitlines() if line.startswith("MSG: ")}
        assert "std_msgs/Header" in deps or name in ("sensor_msgs/JointState",) or (
            "nav_msgs/Odometry" in deps or "geometry_msgs/PoseStamped" in deps)
        if name.startswith("flatfloor_msgs/"):
            own = rt.msg_definition(name)
            assert own.lstrip().startswith("#"), name  # a comment says what it is


# ----------------------------------------------------------------------------- live view


def test_live_view_streams_the_run_to_a_websocket_client_on_loopback(tmp_path):
    """A Foxglove WebSocket client on 127.0.0.1 subscribes to what the run advertises and
    receives CDR messages that decode to flatfloor messages."""
    pytest.importorskip("foxglove")
    ws_client = pytest.importorskip("websockets.sync.client")
    import struct
    import threading

    from flatfloor.config import load_config
    from flatfloor.io.live import LiveView
    from flatfloor.io.mcap_log import TopicLogger
    from flatfloor.running.execute import run_scenario
    from flatfloor.runtime.node import period_from_rate

    live = LiveView(port=0, speed=10.0)  # 10 s of coast in about a second
    live.advertise_all()
    assert live.url.startswith("ws://127.0.0.1:")
    got: dict[str, list] = {}
    wanted = ("/truth/state", "/tf", "/mocap/pose", "/wheel/encoder")
    errors: list[BaseException] = []
    subscribed = threading.Event()

    def client() -> None:
        try:
            with ws_client.connect(live.url, subprotocols=["foxglove.sdk.v1",
                                                           "foxglove.websocket.v1"],
                                   open_timeout=10, close_timeout=1) as ws:
                channels: dict[int, dict] = {}
                deadline = time.monotonic() + 20
                while time.monotonic() < deadline and min(
                        len(got.get(t, ())) for t in wanted) < 5:
                    try:
                        frame = ws.recv(timeout=2)
                    except TimeoutError:
                        continue
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg.get("op") == "advertise":
                            for ch in msg["channels"]:
                                channels[ch["id"]] = ch
                            ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": ch["id"], "channelId": ch["id"]}
                                for ch in msg["channels"]]}))
                            if set(wanted) <= {c["topic"] for c in channels.values()}:
                                subscribed.set()
                    elif frame[0] == 1:  # message data: sub id, log time, payload
                        sub, _ = struct.unpack_from("<IQ", frame, 1)
                        ch = channels[sub]
                        got.setdefault(ch["topic"], []).append(
                            rt.decode(ch["schemaName"], frame[13:])
                            if ch["schemaName"] in rt.DECODABLE_TYPES else frame[13:])
        except BaseException as e:  # reported in the main thread
            errors.append(e)
            subscribed.set()

    thread = threading.Thread(target=client, daemon=True)
    thread.start()
    assert subscribed.wait(15)
    time.sleep(0.3)  # the server handles the subscriptions
    cfg = load_config([], ["scenario.duration=10", "floor.map=flat",
                           "scenario.initial_state=[0.5, 1.5, 0, 0.01, 0, 0, 0]"])
    logger = TopicLogger([live], period_from_rate(cfg.controller.rate),
                         on_sample=live.pace)
    try:
        run_scenario("coast", cfg, on_tick=logger)
        thread.join(20)
    finally:
        live.close()
    assert not errors, errors
    counts = {k: len(v) for k, v in got.items()}
    assert set(wanted) <= set(got), counts
    assert isinstance(got["/truth/state"][-1], PlatformState)
    assert isinstance(got["/mocap/pose"][-1], MocapPose)
    assert isinstance(got["/wheel/encoder"][-1], WheelEncoder)


def test_run_with_live_writes_its_outputs_too(tmp_path):
    pytest.importorskip("foxglove")
    out = tmp_path / "live"
    assert main(["run", "coast", "--live", "--live-port", "0", "--live-speed", "0", "--quiet",
                 "--out", str(out), "--set", "scenario.duration=5"]) == 0
    assert (out / "log.mcap").is_file() and (out / "report.html").is_file()


def test_foxglove_layout_plots_fields_that_exist():
    """Every message path of configs/foxglove_layout.json names a logged topic and a field
    of its schema."""
    from pathlib import Path

    layout = json.loads((Path(__file__).resolve().parents[2] / "configs" /
                         "foxglove_layout.json").read_text())
    types = {t: rt.ros_type(m) for t, m in rt.TOPICS.items()}
    paths = [p["value"] for c in layout["configById"].values() for p in c.get("paths", [])]
    paths += [c["topicPath"] for c in layout["configById"].values() if "topicPath" in c]
    assert len(paths) > 10
    for path in paths:
        topic, _, fields = path.partition(".")
        assert topic in types, path
        type_name = types[topic]
        for field in fields.split("."):
            name = field.split("[", 1)[0]
            decl = {line.split()[1]: line.split()[0].split("[", 1)[0]
                    for line in rt.msg_definition(type_name).splitlines()
                    if line.strip() and not line.lstrip().startswith("#")}
            assert name in decl, (path, name, type_name)
            type_name = decl[name] if "/" in decl[name] else type_name
