"""``flatfloor node ROLE``: run one node of the tracker on its own, over Zenoh.

Against external topics (the real platform's motion capture and thruster driver, or a ROS 2
system through ``zenoh-bridge-ros2dds``) the node runs on the wall clock at its rate: each
period it steps with the latest message of each input topic and publishes its outputs
(stamps: wall-clock epoch, node time 0 at --start-time). It joins the Zenoh router at
--connect (default tcp/127.0.0.1:7447); if nothing listens there, the node starts the router
itself, on 127.0.0.1 only, and the nodes started after it join it (it goes when that node
stops). The simulator with --out DIR records the run there: log.mcap, timeseries.csv,
metrics.json, events.json.

``flatfloor run --runtime zenoh`` starts its processes with the hidden options ``--lockstep``
(the node steps when the simulator says so), ``--run-dir`` and ``--stream``; they are not
for use by hand, and neither the usage nor the help lists them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import sys
from pathlib import Path
from typing import Any

from flatfloor.commands import add_overwrite
from flatfloor.errors import ConfigError
from flatfloor.scenarios import registry

ROLES = ("simulator", "planner", "observer", "controller", "modulator")
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def add_runtime_options(p: argparse.ArgumentParser) -> None:
    """``flatfloor run``'s ``--runtime`` and ``--realtime``."""
    p.add_argument("--runtime", choices=("inproc", "zenoh"),
                   help="inproc: one process, lock-step (default); zenoh: one process per "
                   "node over Zenoh on 127.0.0.1 (sets sim.runtime.type)")
    p.add_argument("--realtime", action="store_true",
                   help="with --runtime zenoh: pace to the wall clock and count deadline "
                   "misses per node (sets sim.runtime.realtime)")
    add_ros2_options(p)


def add_ros2_options(p: argparse.ArgumentParser) -> None:
    """``--ros2``, ``--domain-id``, ``--router`` and ``--ros-distro`` (``flatfloor run`` and
    ``flatfloor node``)."""
    p.add_argument("--ros2", action="store_true",
                   help="with --runtime zenoh (run) or for a node: be ROS 2 nodes over "
                   "rmw_zenoh, seen by ros2 node list / topic echo (sets "
                   "sim.runtime.ros2.enabled)")
    p.add_argument("--domain-id", metavar="N",
                   help="with --ros2: ROS_DOMAIN_ID 0-232 (default $ROS_DOMAIN_ID or 0)")
    p.add_argument("--router", metavar="ENDPOINT",
                   help="with --ros2: the Zenoh router to join (default "
                   f"{DEFAULT_CONNECT}, rmw_zenoh's; if none listens on that loopback "
                   "endpoint, flatfloor starts one)")
    p.add_argument("--ros-distro", choices=("humble", "jazzy", "kilted", "rolling"),
                   help="with --ros2: the other nodes' ROS 2 distribution (default "
                   "$ROS_DISTRO or jazzy; humble has no type hashes)")


def ros2_overrides(args: argparse.Namespace) -> list[str]:
    """The ``--set`` overrides of ``--ros2`` and its options; a one-line ConfigError for an
    option without ``--ros2`` or a bad value."""
    given = [f"--{o.replace('_', '-')}" for o in ("domain_id", "router", "ros_distro")
             if getattr(args, o, None) is not None]
    if not getattr(args, "ros2", False):
        if given:
            raise ConfigError(f"{given[0]}: only with --ros2")
        return []
    from flatfloor.runtime.ros2 import check_domain_id, default_domain_id

    out = ["sim.runtime.ros2.enabled=true"]
    if args.domain_id is not None:
        out.append(f"sim.runtime.ros2.domain_id={check_domain_id(args.domain_id)}")
    else:
        default_domain_id()  # a bad $ROS_DOMAIN_ID: said now, before any node starts
    if args.router is not None:
        out.append(f"sim.runtime.ros2.router={check_endpoint(args.router, '--router')}")
    if args.ros_distro is not None:
        out.append(f"sim.runtime.ros2.distro={args.ros_distro}")
    return out


def add_node_parser(sub: Any, common: Any) -> None:
    """The ``node`` subcommand (``sub``: the CLI's subparsers; ``common``: adds --config,
    --set, --debug)."""
    p = sub.add_parser(
        "node",
        help="run one node (simulator, planner, observer, controller, modulator) over Zenoh",
        description=__doc__.split("\n\n")[1] if __doc__ else None,
    )
    p.add_argument("role", choices=ROLES, metavar="ROLE", help="one of: " + ", ".join(ROLES))
    p.add_argument("--scenario", default="circle", choices=registry.names(),
                   metavar="SCENARIO",
                   help="the mission the planner plans, a tracking scenario (default circle)")
    p.add_argument("--floor", metavar="flat|default|PATH.png", help="sets floor.map")
    p.add_argument("--seed", type=int, help="sets seed")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"Zenoh endpoint to connect to (repeatable; default {DEFAULT_CONNECT}"
                   " unless --listen is given)")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7448 (makes the node "
                   "a peer)")
    p.add_argument("--namespace", default="", metavar="NS",
                   help="prefix of every key (topic /cmd/wheel → NS/cmd/wheel)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.add_argument("--initial-state", metavar="S",
                   help="observer, simulator: start here (7 comma-separated numbers) instead "
                   "of the planner's first state")
    p.add_argument("--start-time", type=float, metavar="EPOCH_S",
                   help="wall-clock time of node time 0 [s since the epoch] (default: now); "
                   "give the controller and the planner the same to share the plan's clock")
    p.add_argument("--report", metavar="FILE.json",
                   help="write what the node saw (rejected messages, deadline misses; the "
                   "planner: its planning time and the requests it answered) here")
    p.add_argument("--out", metavar="DIR",
                   help="simulator: record the run into DIR (log.mcap, timeseries.csv, "
                   "metrics.json, events.json), built whole when the node stops")
    add_overwrite(p, "with --out: replace an earlier result in DIR")
    add_ros2_options(p)
    p.add_argument("--lockstep", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--run-dir", help=argparse.SUPPRESS)
    p.add_argument("--stream", action="store_true", help=argparse.SUPPRESS)
    common(p)


def _state(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 7:
        raise ConfigError(f"--initial-state {text!r}: expected 7 comma-separated numbers")
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"--initial-state {text!r}: every number must be finite")
    return values


_ENDPOINT = re.compile(r"(?P<proto>[a-z0-9-]+)/(?P<address>[^?#\s]+)(?:[?#]\S*)?")
_HOST_PORT = re.compile(r"(?:\[[0-9a-fA-F:.]+\]|[A-Za-z0-9.-]+):(?P<port>[0-9]{1,5})")
_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "serial")


def check_endpoint(text: str, option: str) -> str:
    """A Zenoh endpoint ``<protocol>/<address>``, e.g. ``tcp/127.0.0.1:7447``; a one-line
    ConfigError naming ``option`` if it is not one."""
    m = _ENDPOINT.fullmatch(text)
    if m is None or m["proto"] not in _PROTOCOLS:
        raise ConfigError(f"{option} {text!r}: not a Zenoh endpoint <protocol>/<address>, "
                          f"e.g. {DEFAULT_CONNECT} (protocols: {', '.join(_PROTOCOLS)})")
    if m["proto"] in ("tcp", "udp", "tls", "quic", "ws"):
        hp = _HOST_PORT.fullmatch(m["address"])
        if hp is None or not 0 < int(hp["port"]) < 65536:
            raise ConfigError(f"{option} {text!r}: expected {m['proto']}/HOST:PORT with a "
                              "port 1…65535")
    return text


def check_report_file(text: str) -> Path:
    """``--report FILE.json``: a file that can be written, checked before the node runs."""
    from flatfloor.io.folder import check_path

    path = check_path(text, "--report")
    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise ConfigError(f"--report {text}: is a folder, expected a file name")
    if not folder.is_dir():
        raise ConfigError(f"--report {text}: folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ConfigError(f"--report {text}: cannot write there")
    return path


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _open(args: argparse.Namespace, role: str, router: str = DEFAULT_CONNECT) -> Any:
    """The node's Zenoh session: a client of the router at its one ``--connect`` endpoint
    (default ``router``: :data:`DEFAULT_CONNECT`, or ``--router`` with ``--ros2``), that
    router started here if none listens on that loopback endpoint; a peer with
    ``--listen``; the supervisor's client with ``--lockstep``."""
    from flatfloor.runtime.zenoh_transport import join_or_host_router, open_session

    connect = tuple(args.connect) or (() if args.listen else (router,))
    if args.lockstep or args.listen or len(connect) != 1:
        mode = "client" if args.lockstep or not args.listen else "peer"
        return open_session(mode, listen=tuple(args.listen), connect=connect)
    session, hosting = join_or_host_router(connect[0])
    if hosting:
        _say(f"{role}: no router on {connect[0]}; started one there (127.0.0.1 only, "
             "scouting off); it stops with this node")
    return session


def _summary(role: str, report: dict[str, Any]) -> str:
    from flatfloor.running import zenoh_node as pn

    if role == "planner":
        return (f"planner: planned {report['knots']} knots over {report['plan_span_s']:.1f} s "
                f"in {report['plan_time_s']:.2f} s; answered {report['requests_answered']} "
                "trajectory requests")
    deadlines = pn.summarize_deadlines(report["deadlines"])
    rejected = {t: s["rejected"] for t, s in report["topics"].items() if s["rejected"]}
    return (f"{role}: deadline misses {deadlines}; rejected messages "
            f"{json.dumps(rejected) if rejected else 'none'}")


def run_node(args: argparse.Namespace) -> int:
    """``flatfloor node ROLE``: check every option, then run the node (see the module)."""
    from flatfloor.running.description import describe

    overrides = list(args.set or [])
    if args.floor is not None:
        overrides.append(f"floor.map={args.floor}")
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    ros2 = ros2_overrides(args)
    if ros2:  # a node is always a process over Zenoh
        overrides += ["sim.runtime.type=zenoh", *ros2]
    from flatfloor.config import load_config

    cfg = load_config(args.config or [], overrides)
    initial = _state(args.initial_state) if args.initial_state else None
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigError(f"--duration {args.duration}: must be a positive number of seconds")
    if args.start_time is not None and not (
            math.isfinite(args.start_time) and 0 <= args.start_time < 1e11):
        raise ConfigError(f"--start-time {args.start_time}: must be a time in seconds since "
                          "the epoch")
    for option in ("connect", "listen"):
        for endpoint in getattr(args, option):
            check_endpoint(endpoint, f"--{option}")
    report_file = check_report_file(args.report) if args.report else None
    if args.lockstep and not (args.connect and args.run_dir):
        raise ConfigError("--lockstep: needs --connect and --run-dir (it is started by "
                          "flatfloor run --runtime zenoh)")
    if args.out is not None and (args.role != "simulator" or args.lockstep):
        raise ConfigError(f"--out: only the simulator records a run (it holds the truth and "
                          f"logs every topic it sees), not the {args.role}")
    if args.overwrite and args.out is None:
        raise ConfigError("--overwrite: only with --out DIR")
    setup = describe(args.scenario, cfg, check_roles=False, config_files=args.config or ())
    if args.role in ("observer", "controller", "modulator"):
        assert setup.roles is not None
        setup.roles.cls(args.role)  # its implementation only: a one-line error if it is bad
    if args.out is not None:
        from flatfloor.io.folder import OutputFolder

        with OutputFolder(args.out, "node simulator", overwrite=args.overwrite) as folder:
            status = _serve(args, setup, initial, report_file, folder.building)
            folder.commit()
        _say(f"simulator: recorded the run in {args.out}/ (log.mcap, timeseries.csv, "
             "metrics.json, events.json)")
        return status
    return _serve(args, setup, initial, report_file, None)


def _serve(args: argparse.Namespace, setup: Any, initial: list[float] | None,
           report_file: Path | None, record_dir: Path | None) -> int:
    """Run the node of ``args.role`` until its end; print and write its report."""
    from flatfloor.running import zenoh_node as pn

    pn.install_stop_handlers(watch_parent=args.lockstep)
    ros2 = setup.cfg.sim.runtime.ros2
    session = _open(args, args.role, ros2.router if ros2.enabled else DEFAULT_CONNECT)
    ns = args.namespace
    run_token = Path(args.run_dir).name if args.lockstep and args.run_dir else ""
    report: dict[str, Any] | None = None
    status = 0
    try:
        if args.role == "planner":
            try:
                report = pn.serve_planner(setup, session, ns,
                                          duration_s=None if args.lockstep else args.duration,
                                          graph=pn.graph_for(setup, session, ns, run_token))
            except (pn.Stop, KeyboardInterrupt):  # stopped while planning
                pass
        elif args.role == "simulator":
            if args.lockstep:
                status = pn.run_simulator_lockstep(setup, session, Path(args.run_dir),
                                                   namespace=ns, stream=args.stream)
            else:
                report = pn.run_simulator_wallclock(
                    setup, session, namespace=ns, initial_state=initial,
                    duration_s=args.duration, stamp_offset_ns=pn.epoch_offset(args.start_time),
                    record_dir=record_dir,
                )
        else:
            try:
                report = pn.serve_role(
                    args.role, setup, session, namespace=ns, lockstep=args.lockstep,
                    initial_state=initial, duration_s=args.duration,
                    stamp_offset_ns=pn.epoch_offset(args.start_time), run_token=run_token,
                )
            except pn.Stop:
                pass
    finally:
        session.close()
    if report is not None and not args.lockstep:
        _say(_summary(args.role, report))
        if report_file is not None:
            from flatfloor.atomic import atomic_write_text

            atomic_write_text(report_file, json.dumps(report, indent=2, default=str) + "\n")
    return status
