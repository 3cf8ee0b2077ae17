"""rmw_zenoh's graph layout as flatfloor writes it: the examples of rmw_zenoh's design
document reproduced byte for byte, and what flatfloor's publishers, subscriptions and
service put on the wire, read back by a plain Zenoh session and by zenoh-ros2-sdk's parsers.
"""

from __future__ import annotations

import struct
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest
import zenoh
from hypothesis import given
from hypothesis import strategies as st
from zenoh_ros2_sdk.attachment import Attachment
from zenoh_ros2_sdk.qos import QosProfile

from flatfloor.messages.ros import encode_plan_request
from flatfloor.messages.type_hash import dds_type_name, type_hash
from flatfloor.messages.types import MocapPose, ThrusterCommand
from flatfloor.runtime.ros2 import (
    ATTACHMENT_SIZE,
    HASH_NOT_SUPPORTED,
    Ros2Graph,
    Ros2Options,
    entity_token,
    fully_qualified,
    mangle,
    node_token,
    pack_attachment,
    qos_keyexpr,
    topic_keyexpr,
    unpack_attachment,
)
from flatfloor.runtime.zenoh_transport import (
    TopicReader,
    TopicWriter,
    free_loopback_port,
    loopback_endpoint,
    open_session,
)

STRING = "std_msgs::msg::dds_::String_"
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ADD = "example_interfaces::srv::dds_::AddTwoInts_"
ADD_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"


# ----------------------------------------------------------------------------- documented


def test_the_design_documents_key_expressions() -> None:
    assert dds_type_name("std_msgs/String") == STRING
    assert topic_keyexpr(0, fully_qualified("chatter"), STRING, type_hash("std_msgs/String")) \
        == f"0/chatter/{STRING}/{STRING_HASH}"
    assert topic_keyexpr(0, fully_qualified("chatter", "/robot1"), STRING, STRING_HASH) == (
        f"0/robot1/chatter/{STRING}/{STRING_HASH}")
    assert topic_keyexpr(2, fully_qualified("add_two_ints"), ADD, ADD_HASH) == (
        f"2/add_two_ints/{ADD}/{ADD_HASH}")


def test_the_design_documents_liveliness_tokens() -> None:
    assert node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "", "listener") == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener")
    examples = [
        ("aac3178e146ba6f1fc6e6a4085e77f21", "MS", "listener", "chatter", STRING, STRING_HASH,
         10),
        ("8b20917502ee955ac4476e0266340d5c", "MP", "talker", "chatter", STRING, STRING_HASH, 7),
        ("f9980ee0495eaafb3e38f0d19e2eae12", "SS", "add_two_ints_server", "add_two_ints", ADD,
         ADD_HASH, 10),
        ("e1dc8d1b45ae8717fce78689cc655685", "SC", "add_two_ints_client", "add_two_ints", ADD,
         ADD_HASH, 10),
    ]
    for zid, kind, node, name, dds, h, depth in examples:
        got = entity_token(2, zid, 0, 10, kind, "", node, fully_qualified(name), dds, h,
                           qos_keyexpr(depth=depth))
        assert got == (f"@ros2_lv/2/{zid}/0/10/{kind}/%/%/{node}/%{name}/{dds}/{h}/"
                       f"::,{depth}:,:,:,,")
    with pytest.raises(ValueError, match="entity kind"):
        entity_token(0, "z", 0, 1, "XX", "", "n", "/t", STRING, STRING_HASH, qos_keyexpr())


def test_names_are_mangled_and_namespaces_qualify() -> None:
    assert mangle("") == mangle("/") == "%"
    assert mangle("/robot1/cmd/thrusters") == "%robot1%cmd%thrusters"
    assert fully_qualified("/abs/name", "/robot1") == "/abs/name"
    assert fully_qualified("cmd/wheel", "robot1/") == "/robot1/cmd/wheel"
    token = node_token(0, "z", 3, "/robot1/arm", "observer")
    assert token == "@ros2_lv/0/z/3/3/NN/%/%robot1%arm/observer"


def test_qos_strings_are_the_sdks_encoding() -> None:
    """The compact QoS of a token, against zenoh-ros2-sdk's own encoder and decoder."""
    assert qos_keyexpr() == QosProfile().encode() == "::,10:,:,:,,"
    for kwargs in ({"depth": 7}, {"reliable": False}, {"transient_local": True, "depth": 1},
                   {"keep_all": True}):
        text = qos_keyexpr(**kwargs)
        back = QosProfile.decode(text)
        assert back.encode() == text
        assert (back.reliability.name == "RELIABLE") == kwargs.get("reliable", True)
        assert (back.durability.name == "TRANSIENT_LOCAL") == kwargs.get("transient_local",
                                                                        False)


@given(seq=st.integers(0, 2**63 - 1), ts=st.integers(0, 2**63 - 1),
       gid=st.binary(min_size=16, max_size=16))
def test_attachments_are_the_documented_33_bytes(seq: int, ts: int, gid: bytes) -> None:
    raw = pack_attachment(seq, gid, ts)
    assert len(raw) == ATTACHMENT_SIZE == 33
    assert raw == struct.pack("<q", seq) + struct.pack("<q", ts) + bytes([16]) + gid
    assert unpack_attachment(raw) == (seq, ts, gid)
    other = Attachment.from_bytes(raw)  # the SDK's reading of it
    assert (other.sequence_id, other.timestamp_ns, other.gid) == (seq, ts, gid)
    assert Attachment(seq, ts, gid).to_bytes() == raw


def test_a_malformed_attachment_is_not_read() -> None:
    good = pack_attachment(1, bytes(16), 5)
    assert unpack_attachment(good[:-1]) is None
    assert unpack_attachment(good[:16] + bytes([8]) + good[17:]) is None
    with pytest.raises(ValueError):
        pack_attachment(1, bytes(8))


# ----------------------------------------------------------------------------- on the wire


@pytest.fixture
def sessions() -> Any:
    ep = loopback_endpoint(free_loopback_port())
    router = open_session("router", listen=(ep,))
    ours = open_session("client", connect=(ep,))
    spy = open_session("client", connect=(ep,))
    yield ours, spy
    for s in (spy, ours, router):
        s.close()


def _liveliness(spy: Any, domain: int) -> list[str]:
    return sorted(str(r.ok.key_expr) for r in spy.liveliness().get(f"@ros2_lv/{domain}/**",
                                                                    timeout=2.0)
                  if r.ok is not None)


def test_what_a_publisher_puts_on_the_wire(sessions: Any) -> None:
    ours, spy = sessions
    graph = Ros2Graph(ours, Ros2Options(domain_id=7, namespace="robot1"))
    node = graph.node("modulator")
    h = type_hash("flatfloor_msgs/ThrusterCommand")
    key = f"7/robot1/cmd/thrusters/flatfloor_msgs::msg::dds_::ThrusterCommand_/{h}"
    got: list[Any] = []
    sub = spy.declare_subscriber(key, zenoh.handlers.Callback(got.append))
    writer = TopicWriter(ours, "/cmd/thrusters", ThrusterCommand, ros2=node)
    assert writer.key == key
    time.sleep(0.3)
    t0 = time.time_ns()
    for k in range(3):
        writer.publish(ThrusterCommand(k, np.full(8, k % 2 == 0)))
    deadline = time.monotonic() + 5
    while len(got) < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    sub.undeclare()
    atts = [unpack_attachment(bytes(s.attachment.to_bytes())) for s in got]
    assert [a[0] for a in atts] == [1, 2, 3]  # the publisher's sequence numbers
    assert all(t0 - 1e9 < a[1] < time.time_ns() + 1e9 for a in atts)  # source time, epoch
    assert len({a[2] for a in atts}) == 1  # one GID per publisher
    assert bytes(got[0].payload.to_bytes())[:4] == b"\x00\x01\x00\x00"  # CDR, little endian
    tokens = _liveliness(spy, 7)
    zid = str(ours.zid())
    assert f"@ros2_lv/7/{zid}/0/0/NN/%/%robot1/modulator" in tokens
    assert (f"@ros2_lv/7/{zid}/0/1/MP/%/%robot1/modulator/%robot1%cmd%thrusters/"
            f"flatfloor_msgs::msg::dds_::ThrusterCommand_/{h}/::,10:,:,:,,") in tokens
    writer.close()
    graph.close()
    time.sleep(0.3)
    assert _liveliness(spy, 7) == []  # gone with the node


def test_the_motion_capture_is_a_pose_and_a_twist(sessions: Any) -> None:


    ours, spy = sessions
    graph = Ros2Graph(ours, Ros2Options())
    sim = graph.node("simulator")
    reader_graph = Ros2Graph(spy, Ros2Options())
    reader = TopicReader(spy, "/mocap/pose", MocapPose, ros2=reader_graph.node("observer"))
    writer = TopicWriter(ours, "/mocap/pose", MocapPose, ros2=sim)
    time.sleep(0.3)
    q = np.array([np.cos(0.15), 0.0, 0.0, np.sin(0.15)])
    sent = MocapPose(123_000_000, np.array([1.0, 2.0]), q, 0.3, np.array([0.1, -0.2]), 0.05)
    writer.publish(sent)
    assert reader.wait_for(1, 5.0)
    got = reader.latest
    assert isinstance(got, MocapPose) and got.stamp_ns == sent.stamp_ns
    np.testing.assert_allclose(got.position, sent.position)
    np.testing.assert_allclose(got.velocity, sent.velocity)
    assert got.angular_velocity == pytest.approx(0.05)
    names = {t.split("/")[9] for t in _liveliness(spy, 0) if "/MP/" in t}
    assert names == {"%mocap%pose", "%mocap%twist"}
    for x in (writer, reader):
        x.close()
    graph.close()
    reader_graph.close()


def test_humble_keys_carry_no_type_hash(sessions: Any) -> None:
    ours, spy = sessions
    graph = Ros2Graph(ours, Ros2Options(distro="humble"))
    writer = TopicWriter(ours, "/cmd/thrusters", ThrusterCommand, ros2=graph.node("m"))
    assert writer.key == (
        f"0/cmd/thrusters/flatfloor_msgs::msg::dds_::ThrusterCommand_/{HASH_NOT_SUPPORTED}")
    assert all(HASH_NOT_SUPPORTED in t for t in _liveliness(spy, 0) if "/MP/" in t)
    writer.close()
    graph.close()


def test_the_planner_service_replies_with_the_requests_sequence_and_gid(
        tmp_path: Any) -> None:
    """``flatfloor node planner --ros2``: a complete queryable whose reply carries the
    request's sequence number and client GID (a fresh timestamp)."""
    port = free_loopback_port()
    ep = loopback_endpoint(port)
    router = open_session("router", listen=(ep,))
    client = open_session("client", connect=(ep,))
    proc = subprocess.Popen(
        [sys.executable, "-m", "flatfloor.cli", "node", "planner", "--ros2", "--router", ep,
         "--domain-id", "5", "--scenario", "line", "--duration", "60"],
        stdout=(tmp_path / "planner.log").open("wb"), stderr=subprocess.STDOUT)
    try:
        from flatfloor.messages.ros import decode_plan_response
        from flatfloor.messages.type_hash import service_type_hash

        h = service_type_hash("flatfloor_msgs/srv/PlanTrajectory")
        key = f"5/planner/plan_trajectory/flatfloor_msgs::srv::dds_::PlanTrajectory_/{h}"
        gid = bytes(range(16))
        replies: list[Any] = []
        deadline = time.monotonic() + 60
        while not replies and time.monotonic() < deadline:
            replies = [r for r in client.get(
                key, payload=encode_plan_request(""), attachment=pack_attachment(42, gid, 1),
                target=zenoh.QueryTarget.ALL_COMPLETE, timeout=2.0) if r.ok is not None]
            time.sleep(0.2)
        assert replies, (tmp_path / "planner.log").read_text()[-500:]
        seq, ts, back = unpack_attachment(bytes(replies[0].ok.attachment.to_bytes()))
        assert (seq, back) == (42, gid) and ts > 1
        traj, _, message = decode_plan_response(bytes(replies[0].ok.payload.to_bytes()))
        assert traj is not None and message == "" and len(traj.t) > 10
        tokens = _liveliness(client, 5)
        assert any("/SS/%/%/planner/%planner%plan_trajectory/"
                   f"flatfloor_msgs::srv::dds_::PlanTrajectory_/{h}/" in t for t in tokens)
    finally:
        proc.terminate()
        proc.wait(10)
        client.close()
        router.close()


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("argv, fragment", [
    (["node", "planner", "--domain-id", "3"], "--domain-id: only with --ros2"),
    (["node", "planner", "--router", "tcp/127.0.0.1:7447"], "--router: only with --ros2"),
    (["node", "planner", "--ros2", "--domain-id", "300"], "--domain-id: 300 is out of range"),
    (["node", "planner", "--ros2", "--domain-id", "x"], "--domain-id: 'x' is not a domain id"),
    (["node", "planner", "--ros2", "--router", "localhost"], "--router 'localhost': not a"),
    (["run", "circle", "--ros2"], "ros2 needs type: zenoh (--runtime zenoh --ros2)"),
])
def test_bad_ros2_options_are_one_line_errors(tmp_path: Any, capsys: Any, argv: list[str],
                                              fragment: str) -> None:
    from flatfloor.cli import main

    status = main([*argv, *(["--out", str(tmp_path / "o")] if argv[0] == "run" else [])])
    err = capsys.readouterr().err
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flatfloor: error: ") and fragment in err
    assert list(tmp_path.iterdir()) == []


def test_ros_domain_id_from_the_environment(monkeypatch: Any) -> None:
    from flatfloor.errors import ConfigError
    from flatfloor.runtime.ros2 import default_distro, default_domain_id

    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    monkeypatch.setenv("ROS_DISTRO", "humble")
    assert default_domain_id() == 42 and default_distro() == "humble"
    monkeypatch.setenv("ROS_DOMAIN_ID", "")
    monkeypatch.setenv("ROS_DISTRO", "melodic")
    assert default_domain_id() == 0 and default_distro() == "jazzy"
    monkeypatch.setenv("ROS_DOMAIN_ID", "999")
    with pytest.raises(ConfigError, match="ROS_DOMAIN_ID: 999 is out of range"):
        default_domain_id()
