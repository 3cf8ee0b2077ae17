"""flatfloor on a ROS 2 graph (``--ros2``) against flatfloor's own Zenoh keys, same run.

Three figures, each against its peer measured in the same run:

1. the lock-step 200 s circle (default map) with ``--ros2``: wall time against the same run
   with flatfloor's own keys (``--runtime zenoh``), and whether the two, and the in-process
   run, write the same ``timeseries.csv`` (bit for bit);
2. a ``--realtime`` semicircle on ``configs/paper_hardware.yaml`` with ``--ros2``: the
   deadline misses of each node against the same run without ``--ros2``;
3. the planner service's round trip (``flatfloor_msgs/srv/PlanTrajectory`` for the cached
   plan) against flatfloor's own trajectory request, median over 50 calls each.

Run: ``.venv/bin/python benchmarks/bench_ros2.py`` (about 5 minutes on 2 cores)
"""

from __future__ import annotations

import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from flatfloor.messages.ros import encode_plan_request  # noqa: E402
from flatfloor.messages.type_hash import service_type_hash  # noqa: E402
from flatfloor.runtime.ros2 import pack_attachment  # noqa: E402
from flatfloor.runtime.zenoh_transport import (  # noqa: E402
    free_loopback_port,
    loopback_endpoint,
    open_session,
)

CLI = [sys.executable, "-m", "flatfloor.cli"]


def timed(args: list[str]) -> tuple[float, str]:
    t0 = time.perf_counter()
    proc = subprocess.run([*CLI, *args], capture_output=True, text=True)
    if proc.returncode:
        raise SystemExit(f"flatfloor {' '.join(args)} failed:\n{proc.stderr[-2000:]}")
    return time.perf_counter() - t0, proc.stderr


def router() -> str:
    return loopback_endpoint(free_loopback_port())


def lockstep(tmp: Path) -> None:
    print("## 1. lock-step circle, 200 s, default map\n")
    print("| run | wall time [s] | timeseries.csv |")
    print("|---|---|---|")
    inproc_s, _ = timed(["run", "circle", "--quiet", "--out", str(tmp / "inproc")])
    ref = (tmp / "inproc" / "timeseries.csv").read_bytes()
    rows = [("in-process", inproc_s, "reference")]
    walls: dict[str, list[float]] = {"zenoh": [], "ros2": []}
    for k in range(2):
        for mode, extra in (("zenoh", []), ("ros2", ["--ros2", "--router", router()])):
            out = tmp / f"{mode}{k}"
            wall, _ = timed(["run", "circle", "--quiet", "--runtime", "zenoh", *extra,
                             "--out", str(out)])
            walls[mode].append(wall)
            same = (out / "timeseries.csv").read_bytes() == ref
            rows.append((f"--runtime zenoh{' --ros2' if mode == 'ros2' else ''} #{k + 1}",
                         wall, "same bytes" if same else "DIFFERENT"))
    for name, wall, same in rows:
        print(f"| {name} | {wall:.2f} | {same} |")
    ratio = min(walls["ros2"]) / min(walls["zenoh"])
    print(f"\n--ros2 / own keys, best of 2 each: {ratio:.2f}x the wall time\n")


def realtime(tmp: Path) -> None:
    print("## 2. --realtime semicircle, paper_hardware, 60 s\n")
    print("| run | deadline misses (misses/ticks, longest step) |")
    print("|---|---|")
    for mode, extra in (("own keys", []), ("--ros2", ["--ros2", "--router", router()])):
        _, err = timed(["run", "semicircle", "--config", "configs/paper_hardware.yaml",
                        "--quiet", "--runtime", "zenoh", "--realtime", *extra, "--set",
                        "scenario.duration=60", "--out", str(tmp / f"rt-{mode}")])
        m = re.search(r"deadline misses (.*)", err)
        print(f"| {mode} | {m.group(1) if m else '?'} |")
    print()


def service_round_trip(tmp: Path) -> None:
    print("## 3. the plan on request, round trip (50 calls, cached plan)\n")
    ep = router()
    hub = open_session("router", listen=(ep,))
    client = open_session("client", connect=(ep,))
    ros2 = subprocess.Popen([*CLI, "node", "planner", "--ros2", "--router", ep, "--duration",
                             "120"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    own = subprocess.Popen([*CLI, "node", "planner", "--connect", ep, "--namespace", "own",
                            "--duration", "120"], stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    h = service_type_hash("flatfloor_msgs/srv/PlanTrajectory")
    ros2_key = f"0/planner/plan_trajectory/flatfloor_msgs::srv::dds_::PlanTrajectory_/{h}"
    own_key = "own/planner/get_trajectory"
    gid = bytes(16)

    def call(key: str, seq: int) -> float:
        t0 = time.perf_counter()
        kw = {"payload": encode_plan_request(""), "attachment": pack_attachment(seq, gid)} \
            if key == ros2_key else {}
        got = [r for r in client.get(key, timeout=5.0, **kw) if r.ok is not None]
        return time.perf_counter() - t0 if got else float("nan")

    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (call(ros2_key, 0) < 10 and call(own_key, 0)
                                                   < 10):
            time.sleep(0.5)
        times = {"ros2": [call(ros2_key, k + 1) for k in range(50)],
                 "own": [call(own_key, k + 1) for k in range(50)]}
    finally:
        for p in (ros2, own):
            p.terminate()
            p.wait()
        client.close()
        hub.close()
    med = {k: statistics.median(v) * 1e3 for k, v in times.items()}
    print("| service | median [ms] | p90 [ms] |")
    print("|---|---|---|")
    for k, label in (("ros2", "/planner/plan_trajectory (ROS 2)"),
                     ("own", "planner/get_trajectory (own keys)")):
        p90 = sorted(times[k])[int(0.9 * len(times[k]))] * 1e3
        print(f"| {label} | {med[k]:.1f} | {p90:.1f} |")
    print(f"\nROS 2 service / own request: {med['ros2'] / med['own']:.2f}x\n")


def main() -> None:
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        lockstep(tmp)
        realtime(tmp)
        service_round_trip(tmp)


if __name__ == "__main__":
    main()
