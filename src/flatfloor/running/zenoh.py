"""The multi-process runtime: every node of a tracking run in its own process, over Zenoh.

``flatfloor run circle --runtime zenoh`` (``sim.runtime.type: zenoh``) runs
:func:`run_zenoh`, the supervisor:

1. it checks the configuration (the roles' implementations, :mod:`flatfloor.control.roles`)
   as the in-process run does, so a bad input fails before anything starts;
2. it opens a Zenoh router listening on ``tcp/127.0.0.1:<free port>`` only (multicast and
   gossip scouting off) and starts one process per role — planner, observer, controller,
   modulator, simulator (``flatfloor node ROLE --lockstep``, each a Zenoh client of the
   router, listening on nothing);
3. the simulator asks the planner for the trajectory (request/reply), finds the other nodes
   and drives the run in lock-step (:mod:`flatfloor.running.zenoh_node`): the same
   executor, node order and messages as in one process, so the run is the same bit for bit;
4. the supervisor watches the processes: when one dies the run ends with a one-line message
   naming it (exit status 1), the simulator writes what it recorded up to then, and every
   process is stopped; Ctrl-C (or SIGTERM) stops them all the same way (exit status 130, or
   143 for SIGTERM);
5. it reads the simulator's record and returns the run's outcome, as the in-process run
   does; the command writes ``metrics.json``, ``timeseries.csv`` … from it.

Every child holds a pipe from the supervisor on its stdin and stops when it closes, so no
process outlives the run, even if the supervisor is killed.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml
import zenoh

from flatfloor.analysis.result import SimResult
from flatfloor.config import config_to_dict
from flatfloor.control.trajectory import Trajectory
from flatfloor.errors import ConfigError, Terminated
from flatfloor.messages.ros import decode
from flatfloor.messages.types import Message
from flatfloor.running.description import RunDescription
from flatfloor.running.outcome import NodeFailure, RunOutcome, run_outcome
from flatfloor.running.zenoh_node import (
    REMOTE_NODES,
    RESULT_ARRAYS,
    RESULT_INFO,
    ROLES,
    STATUS_KEY,
    TICKS_KEY,
    summarize_deadlines,
)
from flatfloor.runtime.zenoh_transport import (
    TransportError,
    free_loopback_port,
    join_or_host_router,
    loopback_endpoint,
    open_session,
    topic_key,
    unpack_json,
    unpack_tick_record,
)
from flatfloor.sim.plant import ActuatorTotals

if TYPE_CHECKING:
    from flatfloor.running.inproc import TickHook

STOP_GRACE_S = 5.0
"""How long a process may take to stop when asked before it is killed [s]."""


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit status {code}"


def _last_line(path: Path) -> str:
    try:
        lines = [ln.strip() for ln in path.read_text(errors="replace").splitlines()]
    except OSError:
        return ""
    lines = [ln for ln in lines if ln]
    return lines[-1][:300] if lines else ""


def _child_command(role: str, scenario: str, config: Path, endpoint: str, run_dir: Path,
                   stream: bool) -> list[str]:
    cmd = [sys.executable, "-m", "flatfloor.cli", "node", role, "--lockstep",
           "--scenario", scenario, "--config", str(config), "--connect", endpoint,
           "--run-dir", str(run_dir)]
    return [*cmd, "--stream"] if stream and role == "simulator" else cmd


class ExecutorMirror:
    """What an ``on_tick`` hook sees of the simulator's executor in another process: its
    topics (each message object kept until the topic gets a new one) and its clock."""

    def __init__(self, base_period_ns: int) -> None:
        self.topics: dict[str, Message | None] = {}
        self.t_ns = 0
        self.base_period_ns = base_period_ns

    def apply(self, record: bytes) -> int:
        """Take in one tick record; return the time of the tick it holds [ns]."""
        t_ns, clock_ns, topics = unpack_tick_record(record)
        for topic, data in topics.items():
            try:
                self.topics[topic] = decode(topic, data)
            except Exception:  # a topic the log cannot read: leave it out
                continue
        self.t_ns = clock_ns
        return t_ns


class _Children:
    """The run's processes, each in its own session (so a terminal's Ctrl-C reaches only the
    supervisor, which stops them in order)."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[Any] = []

    def start(self, role: str, cmd: list[str]) -> None:
        log = open(self.run_dir / f"{role}.log", "wb")  # noqa: SIM115 - closed in close()
        self._logs.append(log)
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        # BLAS thread pools are left as the supervisor's: their size changes the last bits of
        # LAPACK results (the LQR gains), and the run must be the in-process run bit for bit
        self.procs[role] = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True, env=env,
        )

    def log_line(self, role: str) -> str:
        return _last_line(self.run_dir / f"{role}.log")

    def dead(self) -> tuple[str, int] | None:
        """A node process that ended on its own: any but the simulator, except a control
        node that ended normally (it does once the simulator has said ``finish``)."""
        for role, p in self.procs.items():
            code = p.poll()
            if role == "simulator" or code is None or (code == 0 and role in REMOTE_NODES):
                continue
            return role, code
        return None

    def signal(self, role: str, sig: int) -> None:
        p = self.procs.get(role)
        if p is not None and p.poll() is None:
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                pass

    def wait(self, role: str, timeout_s: float) -> int | None:
        try:
            return self.procs[role].wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def stop_all(self) -> None:
        """SIGTERM to every live process, SIGKILL to those still there after the grace."""
        for role in self.procs:
            self.signal(role, signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for p in self.procs.values():
            try:
                p.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for p in self.procs.values():
            if p.stdin is not None:
                try:
                    p.stdin.close()
                except OSError:
                    pass

    def close(self) -> None:
        for log in self._logs:
            log.close()


def _load_outcome(desc: RunDescription, run_dir: Path, wall0: float
                  ) -> tuple[RunOutcome, dict[str, Any]]:
    info = dict(unpack_json((run_dir / RESULT_INFO).read_bytes()))
    with np.load(run_dir / RESULT_ARRAYS) as a:
        arrays = {k: a[k] for k in a.files}
    result = SimResult(arrays["t"], arrays["x"], arrays["x_ref"], arrays["x_est"], arrays["y"],
                       arrays["u"])
    traj = Trajectory(arrays["traj_t"], arrays["traj_x"], arrays["traj_u"], arrays["traj_dx"])
    outcome = run_outcome(
        desc, result, ActuatorTotals(**info["plant_stats"]),
        wall_time_s=time.perf_counter() - wall0, plan_time_s=float(info["plan_time_s"]),
        trajectory=traj, mocap_dropped=int(info["mocap_dropped"]), events=info["events"],
    )
    outcome.result.meta["runtime"] = {
        "type": "zenoh",
        "realtime": bool(info["realtime"]),
        "ticks": int(info["ticks"]),
        "run_wall_s": float(info["run_wall_s"]),
        "deadlines": info["deadlines"],
        "topics": info["topics"],
        "failure": info["failure"],
    }
    return outcome, info


def run_zenoh(
    desc: RunDescription,
    *,
    on_tick: TickHook | None = None,
    log: Callable[[str], None] | None = None,
) -> RunOutcome:
    """Run a tracking scenario with each node in its own process over Zenoh (see the module
    documentation).

    Parameters
    ----------
    desc : the run (a tracking scenario; ``sim.runtime`` of its config for realtime and
        timeouts)
    on_tick : called as in the in-process run (:data:`flatfloor.running.inproc.TickHook`), with an
        :class:`ExecutorMirror` of the simulator's executor, as its tick records arrive
    log : where progress lines go (default: stderr)

    Raises
    ------
    ConfigError : a bad input, before any process starts
    NodeFailure : a node died, stopped answering or failed, or the run was interrupted; its
        ``outcome`` holds what was recorded up to then
    """
    if not desc.tracking:
        raise ConfigError(
            f"sim.runtime.type: {desc.name} has no control nodes; run it in one process")
    cfg, name = desc.cfg, desc.name
    wall0 = time.perf_counter()
    say = log or (lambda line: print(line, file=sys.stderr, flush=True))
    run_dir = Path(tempfile.mkdtemp(prefix="flatfloor-zenoh-"))
    config_file = run_dir / "config.yaml"
    config_file.write_text(yaml.safe_dump(config_to_dict(cfg), sort_keys=False))

    session, endpoint = None, ""
    ros2 = cfg.sim.runtime.ros2
    if ros2.enabled:  # the ROS 2 graph's router (rmw_zenoh's), or one started here
        endpoint = ros2.router
        try:
            session, hosting = join_or_host_router(endpoint)
        except TransportError:
            shutil.rmtree(run_dir, ignore_errors=True)
            raise
        say(f"zenoh: ROS 2 nodes on the router at {endpoint}" +
            (" (none listened there: started it, 127.0.0.1 only)" if hosting else ""))
    for _attempt in range(0 if ros2.enabled else 5):  # another may take the free port first
        endpoint = loopback_endpoint(free_loopback_port())
        try:
            session = open_session("router", listen=(endpoint,))
            break
        except TransportError:
            continue
    if session is None:
        shutil.rmtree(run_dir, ignore_errors=True)
        raise TransportError("zenoh: cannot listen on any free port of 127.0.0.1")

    status_sub = session.declare_subscriber(topic_key(STATUS_KEY), zenoh.handlers.RingChannel(64))
    # the ring never blocks the router; 2^20 ticks is a day at 10 Hz, drained every 50 ms
    ticks_sub = session.declare_subscriber(topic_key(TICKS_KEY),
                                           zenoh.handlers.RingChannel(1 << 20))
    mirror = ExecutorMirror(desc.plant_period_ns)

    def drain_ticks() -> int:
        n = 0
        for sample in iter(ticks_sub.try_recv, None):
            t = mirror.apply(bytes(sample.payload.to_bytes()))
            if on_tick is not None:
                on_tick(t, mirror)  # type: ignore[arg-type]
            n += 1
        return n

    children = _Children(run_dir)
    failure: str | None = None
    status = 1
    outcome: RunOutcome | None = None
    try:
        for role in ROLES:
            children.start(role, _child_command(role, name, config_file, endpoint, run_dir,
                                                on_tick is not None))
        pids = ", ".join(f"{r} {p.pid}" for r, p in children.procs.items())
        say(f"zenoh: started {pids}; router on {endpoint}")
        running = False
        startup_deadline = time.monotonic() + cfg.sim.runtime.startup_timeout + 10.0
        try:
            while True:
                for sample in iter(status_sub.try_recv, None):
                    st = unpack_json(sample.payload)
                    if st.get("state") == "running" and not running:
                        running = True
                        say(f"zenoh: all nodes up on {endpoint}, running")
                drain_ticks()
                code = children.procs["simulator"].poll()
                if code is not None:
                    if code not in (0, 3, 130):
                        line = children.log_line("simulator")
                        failure = f"simulator died ({_describe_exit(code)})" + (
                            f": {line}" if line else "")
                    break
                lost = children.dead()
                if lost is not None:
                    role, code = lost
                    line = children.log_line(role)
                    failure = f"{role} died ({_describe_exit(code)})" + (
                        f": {line}" if line and code > 0 else "")
                    children.signal("simulator", signal.SIGTERM)
                    children.wait("simulator", STOP_GRACE_S + cfg.sim.runtime.step_timeout)
                    break
                if not running and time.monotonic() > startup_deadline:
                    failure = "the nodes did not come up in time"
                    children.signal("simulator", signal.SIGTERM)
                    children.wait("simulator", STOP_GRACE_S)
                    break
                time.sleep(0.05)
        except Terminated:
            failure, status = "terminated (SIGTERM)", 143
            children.signal("simulator", signal.SIGINT)
            children.wait("simulator", STOP_GRACE_S)
        except KeyboardInterrupt:
            failure, status = "interrupted (Ctrl-C)", 130
            children.signal("simulator", signal.SIGINT)
            children.wait("simulator", STOP_GRACE_S)
        quiet_since = time.monotonic()
        while time.monotonic() - quiet_since < 0.2:  # the last records still in flight
            if drain_ticks():
                quiet_since = time.monotonic()
            time.sleep(0.02)
        children.stop_all()
        if (run_dir / RESULT_INFO).exists():
            outcome, info = _load_outcome(desc, run_dir, wall0)
            if failure is None and info.get("failure"):
                failure = str(info["failure"])
                status = 130 if failure.startswith("interrupted") else 1
            if failure is not None:
                outcome.result.meta["runtime"]["failure"] = failure
        elif failure is None:
            failure = "simulator ended without a result: " + children.log_line("simulator")
    finally:
        children.stop_all()
        children.close()
        status_sub.undeclare()
        ticks_sub.undeclare()
        session.close()
        if os.environ.get("FLATFLOOR_KEEP_RUN_DIR"):  # debugging: the processes' logs
            say(f"zenoh: kept {run_dir}")
        else:
            shutil.rmtree(run_dir, ignore_errors=True)

    if failure is not None:
        t = outcome.result.t[-1] if outcome is not None and len(outcome.result.t) else None
        where = f" (recorded up to t = {t:.1f} s)" if t is not None else ""
        raise NodeFailure(failure + where, outcome, status)
    assert outcome is not None
    rt = outcome.result.meta["runtime"]
    say(f"zenoh: {rt['ticks']} ticks in {rt['run_wall_s']:.2f} s; deadline misses "
        f"{summarize_deadlines(rt['deadlines'])}" if rt["realtime"] else
        f"zenoh: {rt['ticks']} ticks in {rt['run_wall_s']:.2f} s (lock-step)")
    return outcome
