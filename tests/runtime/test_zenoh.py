"""The multi-process runtime over Zenoh: the same run as in one process, bit for bit; clean
deaths; loopback only; malformed messages rejected and counted; a node on its own."""

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from flatfloor.cli import main
from flatfloor.config import load_config
from flatfloor.messages.ros import decode
from flatfloor.messages.types import ControlRequest, ThrusterCommand
from flatfloor.running.description import describe
from flatfloor.running.nodes import build_nodes
from flatfloor.running.zenoh_node import describe_remote
from flatfloor.runtime.zenoh_transport import (
    ATTACHMENT_MAGIC,
    NodeHost,
    NodeLost,
    RemoteNode,
    SeqBook,
    TopicReader,
    TopicWriter,
    free_loopback_port,
    loopback_endpoint,
    open_session,
)

ROOT = Path(__file__).resolve().parents[2]
SHORT = ["--set", "scenario.states=6", "--set", "scenario.duration=10"]
WALL_TIME_KEYS = ("wall_time_s", "plan_time_s")


# ----------------------------------------------------------------------------- one process


class Bus:
    """A router on a free loopback port and clients of it."""

    def __init__(self):
        self.endpoint = loopback_endpoint(free_loopback_port())
        self.router = open_session("router", listen=(self.endpoint,))
        self.sessions = []

    def __call__(self):
        s = open_session("client", connect=(self.endpoint,))
        self.sessions.append(s)
        return s

    def close(self):
        for s in self.sessions:
            s.close()
        self.router.close()


@pytest.fixture
def bus():
    b = Bus()
    yield b
    b.close()


def until(cond, timeout=5.0):
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.01)


def test_a_reader_rejects_and_counts_malformed_messages(bus):
    sim, ext = bus(), bus()
    reader = TopicReader(sim, "/cmd/thrusters", ThrusterCommand, n_thrusters=8)
    writer = TopicWriter(ext, "/cmd/thrusters", ThrusterCommand)
    time.sleep(0.3)
    ext.put("cmd/thrusters", b"not CDR at all")
    writer.publish(ThrusterCommand(1, np.zeros(3, dtype=bool)))  # 3 thrusters, not 8
    writer.publish(ThrusterCommand(2, np.ones(8, dtype=bool)))
    until(lambda: reader.poll() >= 0 and reader.stats.received == 3)
    assert reader.stats.rejected == 2
    assert reader.latest is not None and reader.latest.stamp_ns == 2
    assert reader.latest.on.all()


def test_a_malformed_message_on_a_lockstep_topic_is_rejected_counted_and_not_fatal(bus):
    node_side, sim, ext = bus(), bus(), bus()
    # the per-thruster Σ∆: a full-force request opens its valve at once
    setup = describe("circle", load_config(overrides=["modulator.type=sigma_delta"]))
    modulator = build_nodes(setup, only=("modulator",))["modulator"]
    host = NodeHost(node_side, [modulator], lockstep=True, n_thrusters=8)
    host.declare_lockstep()
    errors = []
    server = threading.Thread(
        target=lambda: errors.append(host.serve_lockstep(5.0)), daemon=True
    )
    server.start()

    book = SeqBook()
    desc = describe_remote(sim, "modulator", "", 5.0)
    readers = {p["topic"]: TopicReader(sim, p["topic"], ThrusterCommand if "thr" in p["topic"]
                                       else decode_type(p["type"]), lockstep=True,
                                       n_thrusters=8)
               for p in desc["outputs"].values()}
    remote = RemoteNode(sim, desc, readers, book, timeout_s=5.0)
    request = TopicWriter(sim, "/controller/request", ControlRequest)
    time.sleep(0.3)
    remote.reset(0)
    u = np.zeros(9)
    u[1] = 10.0  # thruster 0 at full force
    book.set("/controller/request", request.publish(ControlRequest(0, u)))
    first = remote.step(0, {})
    assert first["thrusters"].on[0]

    # garbage on the topic: from outside the run, and from the run's own publisher
    ext.put("controller/request", b"\x00\x01\x00\x00garbage")
    request.seq += 1
    sim.put("controller/request", b"junk", attachment=ATTACHMENT_MAGIC + request.seq.to_bytes(8,
            "little"))
    book.set("/controller/request", request.seq)
    second = remote.step(100_000_000, {})  # steps on the last good request
    assert second["thrusters"].on.shape == (8,)
    assert remote.rejected == 2
    report = remote.finish()
    server.join(5.0)
    assert errors == [None]
    assert report["topics"]["/controller/request"]["rejected"] == 2


def test_a_node_that_stops_answering_or_is_gone_is_named(bus):
    node_side, sim = bus(), bus()
    desc = {"name": "observer", "period_ns": 100_000_000, "inputs": {}, "outputs": {}}
    silent = node_side.declare_queryable("_flatfloor/observer/tick")  # never answered
    time.sleep(0.3)
    remote = RemoteNode(sim, desc, {}, SeqBook(), timeout_s=0.5)
    with pytest.raises(NodeLost, match=r"^observer stopped answering at t = 0\.0 s"):
        remote.step(0, {})
    silent.undeclare()
    time.sleep(0.2)
    t0 = time.monotonic()
    with pytest.raises(NodeLost, match=r"^observer is gone"):
        remote.step(0, {})
    assert time.monotonic() - t0 < 0.4


def decode_type(name):
    from flatfloor.runtime.zenoh_transport import MESSAGE_TYPES

    return MESSAGE_TYPES[name]


# ----------------------------------------------------------------------------- processes


def test_the_circle_over_zenoh_is_the_in_process_run_bit_for_bit(tmp_path, capsys):
    runs = {}
    for runtime in ("inproc", "zenoh"):
        out = tmp_path / runtime
        assert main(["run", "circle", "--runtime", runtime, "--seed", "0", *SHORT,
                     "--out", str(out), "--quiet"]) == 0
        runs[runtime] = out
    err = capsys.readouterr().err
    assert "zenoh: all nodes up on tcp/127.0.0.1:" in err
    a, b = (json.loads((runs[r] / "metrics.json").read_text()) for r in ("inproc", "zenoh"))
    for key in WALL_TIME_KEYS:
        a.pop(key), b.pop(key)
    assert a == b
    assert (runs["inproc"] / "timeseries.csv").read_bytes() == (
        runs["zenoh"] / "timeseries.csv").read_bytes()
    assert (runs["zenoh"] / "log.mcap").stat().st_size > 10_000


def _default_sigint() -> None:
    # Ctrl-C at a terminal reaches a process whose SIGINT is at its default; a test runner
    # started in the background (nohup, `cmd &` in a script) passes SIGINT on ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "flatfloor.cli", *args], cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=_default_sigint,
    )


def _lines_until(proc, pattern, timeout):
    """Read stderr until a line matches; return (match, lines read)."""
    lines = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(pattern, line)
        if m:
            return m, lines
    raise AssertionError(f"no line matching {pattern!r} in {lines}")


@pytest.fixture(scope="module")
def realtime_run(tmp_path_factory):
    """A realtime run of the plug-in example over Zenoh, up and running."""
    out = tmp_path_factory.mktemp("zenoh") / "killed"
    proc = _cli("run", "circle", "--runtime", "zenoh", "--realtime",
                "--config", "examples/plugins.yaml", "--set", "scenario.states=6",
                "--set", "scenario.duration=30", "--out", str(out), "--quiet")
    started, lines = _lines_until(proc, r"zenoh: started (.*); router on tcp/127\.0\.0\.1:(\d+)",
                                  60)
    pids = {role: int(pid) for role, pid in re.findall(r"(\w+) (\d+)", started.group(1))}
    port = int(started.group(2))
    _lines_until(proc, r"all nodes up", 90)
    yield proc, pids, port, out
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def _loopback(addr):
    return addr.ip.startswith("127.") or addr.ip == "::1"


def test_no_socket_listens_or_connects_beyond_loopback(realtime_run):
    proc, pids, port, _ = realtime_run
    listening = []
    for pid in [proc.pid, *pids.values()]:
        for c in psutil.Process(pid).net_connections(kind="inet"):
            assert _loopback(c.laddr), f"pid {pid} has a socket on {c.laddr}"
            if c.raddr:
                assert _loopback(c.raddr), f"pid {pid} talks to {c.raddr}"
            if c.status == psutil.CONN_LISTEN or c.type == socket.SOCK_DGRAM:
                listening.append((pid, c.laddr.port))
    # only the supervisor's router listens, on the port it announced; no UDP (no scouting)
    assert listening == [(proc.pid, port)]


def test_a_killed_node_ends_the_run_naming_it_and_leaves_no_process(realtime_run):
    proc, pids, port, out = realtime_run
    children = [psutil.Process(pid) for pid in pids.values()]
    time.sleep(5.0)  # 50 ticks at 10 Hz (some of them late on a loaded machine)
    os.kill(pids["controller"], signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    last = err.strip().splitlines()[-1]
    assert last.startswith("flatfloor: error: controller died (killed by SIGKILL)"), err
    for child in children:  # every process of the run is gone
        assert not child.is_running() or child.status() == psutil.STATUS_ZOMBIE
    with socket.socket() as s:  # nothing listens on the router's port any more
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # closed links in TIME_WAIT
        s.bind(("127.0.0.1", port))
        s.listen()
    # what ran is kept, beside the folder (which a complete run alone creates)
    assert not out.exists()
    out = out.with_name(out.name + ".partial")
    assert (out / "metrics.json").exists(), err
    m = json.loads((out / "metrics.json").read_text())
    rows = (out / "timeseries.csv").read_text().splitlines()
    assert 10 < len(rows) < 302 and m["e_xy_m"] is not None
    assert (out / "log.partial.mcap").exists()


def test_a_nodes_sigterm_inside_a_tick_waits_for_the_tick_to_end():
    # the simulator's tick (plant, sensors, recorder) runs in a deferred section: a SIGTERM
    # that lands half-way must not tear the recorder's rows (the run's record would be lost)
    from flatfloor.interrupts import deferred
    from flatfloor.running.zenoh_node import Stop, install_stop_handlers

    old = signal.getsignal(signal.SIGTERM)
    try:
        install_stop_handlers(watch_parent=False)
        rows = []
        with pytest.raises(Stop, match="SIGTERM"), deferred():
            rows.append("t")
            os.kill(os.getpid(), signal.SIGTERM)  # handled here, between two bytecodes
            time.sleep(0.01)
            rows.append("u")
        assert rows == ["t", "u"]  # the tick was whole
        with pytest.raises(Stop):  # outside a tick it stops at once
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
    finally:
        signal.signal(signal.SIGTERM, old)


def test_ctrl_c_stops_every_process_and_keeps_what_ran(tmp_path):
    out = tmp_path / "interrupted"
    # a minute of real time: the signal comes long before the end, even on a loaded machine
    proc = _cli("run", "circle", "--runtime", "zenoh", "--realtime", "--set", "scenario.states=6",
                "--set", "scenario.duration=60", "--out", str(out), "--quiet")
    started, _ = _lines_until(proc, r"zenoh: started (.*); router", 60)
    pids = [int(p) for p in re.findall(r"\d+", started.group(1))]
    _lines_until(proc, r"all nodes up", 90)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert err.strip().splitlines()[-1].startswith("flatfloor: error: interrupted (Ctrl-C)")
    alive = [p for p in pids if psutil.pid_exists(p)
             and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
    assert alive == []
    kept = out.with_name(out.name + ".partial")
    assert not out.exists()
    assert len((kept / "timeseries.csv").read_text().splitlines()) > 2


def test_a_node_runs_on_its_own_against_external_topics(bus, tmp_path):
    platform = bus()  # the test plays the rest of the system: requests in, commands out
    got = []
    commands = platform.declare_subscriber("cmd/thrusters", got.append)
    report = tmp_path / "modulator.json"
    proc = _cli("node", "modulator", "--connect", bus.endpoint, "--duration", "3",
                "--report", str(report))
    request = TopicWriter(platform, "/controller/request", ControlRequest)
    u = np.zeros(9)
    u[3] = 10.0  # thruster 2 at full force
    end = time.monotonic() + 30
    while proc.poll() is None and time.monotonic() < end:
        request.publish(ControlRequest(time.time_ns(), u))
        platform.put("controller/request", b"garbage")
        time.sleep(0.05)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    msgs = [decode(ThrusterCommand, bytes(s.payload.to_bytes())) for s in list(got)]
    assert any(m.on[2] for m in msgs)
    seen = json.loads(report.read_text())
    assert seen["topics"]["/controller/request"]["rejected"] > 0
    assert seen["deadlines"]["modulator"]["steps"] > 5
    assert "modulator: deadline misses" in err
    commands.undeclare()
