"""The CDR codec: the hand-written ``struct`` codec against mcap_ros2's dynamic one, end to end.

Two codecs doing the same job, the CDR bytes of every message a run logs:

- hand-written: ``flatfloor.messages.ros`` of the commit :data:`HANDWRITTEN_REV` — a
  ``struct`` layout per ROS 2 type, written by hand beside the ``.msg`` files, and a small CDR
  reader (read with ``git show``, written to a cache folder and imported from there);
- library: the product's codec now — mcap_ros2's ``serialize_dynamic`` and
  ``generate_dynamic`` (mcap-ros2-support) built from the ``ros2msg`` schemas of the same
  ``.msg`` files, fed the fields of ``flatfloor.messages.ros.to_ros``.

The hand-written codec is swapped in by monkeypatching the encode functions of
``flatfloor.messages.ros`` (``encode``, ``encoder_for``, ``tf_message``, ``path_message``,
``encode_references``) and, for the report, ``decode``. End to end: the whole command
``flatfloor run circle --floor default`` (``flatfloor.cli.main`` in this process, after a
warm-up run of each variant: numba caches, CasADi), and ``flatfloor report`` of its log; the
variants alternate, a figure is the best of ``--repeat``. The benchmark checks that both
variants log the same messages (topic, sequence, log and publish time, bytes) and that the
report's ``metrics.json`` is the same.

Codec only: every message of the run's log (and the ``/tf`` and ``/planner/path`` views of
its truth and plan) encoded, and decoded, by each codec, per ROS 2 type, best of
``--repeat``; every message's bytes are compared too.

Ratio = library / hand-written (above 1: the hand-written codec is faster).

Usage: ``.venv/bin/python benchmarks/bench_codec.py [--repeat N]``
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

from machine import describe_machine

HANDWRITTEN_REV = "80e8a079024f53c6868bb6b10ccd26662f4017ca"
"""The last commit with the hand-written codec."""

ROOT = Path(__file__).resolve().parent.parent
COMMAND = ["circle", "--floor", "default"]
VARIANTS = ("hand-written", "library")
ENCODE_FUNCTIONS = ("encode", "encoder_for", "tf_message", "path_message", "encode_references")


def handwritten_codec() -> ModuleType:
    """``flatfloor/messages/ros.py`` of :data:`HANDWRITTEN_REV`, imported as
    ``handwritten_ros`` (it encodes the message classes of today's ``flatfloor.messages``)."""
    cache = Path(tempfile.gettempdir()) / "flatfloor-bench-codec" / HANDWRITTEN_REV[:12]
    cache.mkdir(parents=True, exist_ok=True)
    target = cache / "handwritten_ros.py"
    if not target.exists():
        text = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{HANDWRITTEN_REV}:src/flatfloor/messages/ros.py"],
            check=True, capture_output=True).stdout
        target.write_bytes(text)
    if str(cache) not in sys.path:
        sys.path.insert(0, str(cache))
    hw = importlib.import_module("handwritten_ros")
    # PlantStats was a class of that module; today it is one of flatfloor.messages.types
    from flatfloor.messages.types import PlantStats

    hw._ENCODERS[PlantStats] = hw._enc_stats
    return hw


class Codecs:
    """Swaps the hand-written codec in and out of ``flatfloor.messages.ros``."""

    def __init__(self) -> None:
        import flatfloor.messages.ros as rt

        self.rt = rt
        self.hw = handwritten_codec()
        names = (*ENCODE_FUNCTIONS, "decode")
        self.library = {n: getattr(rt, n) for n in names}
        self.handwritten = {n: getattr(self.hw, n) for n in names}

    def use(self, variant: str, decode: bool = False) -> None:
        """The variant's encode functions (and its decode, with ``decode``) in the product."""
        chosen = self.handwritten if variant == "hand-written" else self.library
        for name in ENCODE_FUNCTIONS:
            setattr(self.rt, name, chosen[name])
        self.rt.decode = chosen["decode"] if decode else self.library["decode"]


def timed_cli(argv: list[str]) -> float:
    from flatfloor.cli import main

    t0 = time.perf_counter()
    status = main(argv)
    elapsed = time.perf_counter() - t0
    if status != 0:
        raise SystemExit(f"flatfloor {' '.join(argv)}: exit status {status}")
    return elapsed


def messages_digest(path: Path) -> tuple[int, str]:
    """Messages of a log and a digest of (topic, sequence, log time, publish time, bytes)
    of each, in file order."""
    from mcap.reader import make_reader

    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=False):
            h.update(f"{channel.topic}\0{m.sequence}\0{m.log_time}\0{m.publish_time}\0"
                     f"{len(m.data)}\0".encode())
            h.update(m.data)
            n += 1
    return n, h.hexdigest()


def log_payloads(path: Path) -> dict[str, list[bytes]]:
    """ROS 2 type → the CDR bytes of its messages in a log."""
    from mcap.reader import make_reader

    out: dict[str, list[bytes]] = {}
    with open(path, "rb") as f:
        for schema, _, m in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(schema.name, []).append(m.data)
    return out


def best_time(fn: Callable[[Any], Any], items: list[Any], repeat: int) -> float:
    """Best of ``repeat`` wall times of ``fn`` over all ``items`` [s]."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for item in items:
            fn(item)
        best = min(best, time.perf_counter() - t0)
    return best


def codec_only(codecs: Codecs, log: Path, repeat: int) -> list[tuple[str, int, dict[str, float],
                                                                    int]]:
    """Per ROS 2 type: (type, messages, best times {hw enc, lib enc, hw dec, lib dec} over
    all of them [s], messages whose bytes differ between the codecs)."""
    from flatfloor.messages.types import PlannedTrajectory, PlatformState

    rt, hw = codecs.rt, codecs.hw
    lib = codecs.library
    rows = []
    payloads = log_payloads(log)
    truth: list[Any] = []
    plans: list[Any] = []
    for type_name, datas in payloads.items():
        if type_name not in rt.DECODABLE_TYPES:
            continue
        msgs = [lib["decode"](type_name, d) for d in datas]
        truth += [m for m in msgs if isinstance(m, PlatformState)]
        plans += [m for m in msgs if isinstance(m, PlannedTrajectory)]
        differ = sum(hw.encode(m) != d or lib["encode"](m) != d for m, d in zip(msgs, datas,
                                                                               strict=True))
        t = {"hw enc": best_time(hw.encode, msgs, repeat),
             "lib enc": best_time(lib["encode"], msgs, repeat),
             "hw dec": best_time(lambda d, n=type_name: hw.decode(n, d), datas, repeat),
             "lib dec": best_time(lambda d, n=type_name: lib["decode"](n, d), datas, repeat)}
        rows.append((type_name, len(msgs), t, differ))
    for type_name, fn, items in (("tf2_msgs/TFMessage", "tf_message", truth),
                                 ("nav_msgs/Path", "path_message", plans)):
        datas = payloads.get(type_name, [])
        differ = sum(getattr(hw, fn)(m) != d or lib[fn](m) != d
                     for m, d in zip(items, datas, strict=True))
        t = {"hw enc": best_time(getattr(hw, fn), items, repeat),
             "lib enc": best_time(lib[fn], items, repeat)}
        rows.append((type_name, len(items), t, differ))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    import mcap_ros2

    codecs = Codecs()
    tmp = Path(tempfile.mkdtemp(prefix="bench_codec_"))
    load_start = os.getloadavg()
    for variant in VARIANTS:  # warm up: numba caches, CasADi, the codecs' first use
        codecs.use(variant)
        timed_cli(["run", *COMMAND, "--quiet", "--out", str(tmp / "warm")])

    runs: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for rep in range(args.repeat):
        for variant in VARIANTS if rep % 2 == 0 else VARIANTS[::-1]:
            codecs.use(variant)
            out = tmp / f"run-{variant}"
            runs[variant].append(timed_cli(["run", *COMMAND, "--quiet", "--out", str(out)]))
            print(f"  run, {variant}: {runs[variant][-1]:.3f} s", file=sys.stderr, flush=True)
    digests = {v: messages_digest(tmp / f"run-{v}" / "log.mcap") for v in VARIANTS}
    if len(set(digests.values())) != 1:
        raise SystemExit("the codecs' logs differ")
    log = tmp / "run-library" / "log.mcap"

    reports: dict[str, list[float]] = {v: [] for v in VARIANTS}
    for rep in range(args.repeat):
        for variant in VARIANTS if rep % 2 == 0 else VARIANTS[::-1]:
            codecs.use(variant, decode=True)
            out = tmp / f"report-{variant}"
            reports[variant].append(timed_cli(["report", str(log), "--quiet", "--out",
                                               str(out)]))
            print(f"  report, {variant}: {reports[variant][-1]:.3f} s", file=sys.stderr,
                  flush=True)
    metrics = {(tmp / f"report-{v}" / "metrics.json").read_bytes() for v in VARIANTS}
    if len(metrics) != 1:
        raise SystemExit("the reports' metrics differ")
    codecs.use("library")

    rows = codec_only(codecs, log, args.repeat)
    load_end = os.getloadavg()

    print(f"machine: {describe_machine(f'mcap-ros2-support {mcap_ros2.__version__}')}; "
          f"load average {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end")
    print(f"hand-written codec: commit {HANDWRITTEN_REV[:7]}; best of {args.repeat}")
    print()
    print("| end to end | hand-written [s] | library [s] | ratio |")
    print("|---|---|---|---|")
    hw_run, lib_run = min(runs["hand-written"]), min(runs["library"])
    print(f"| `flatfloor run {' '.join(COMMAND)}` | {hw_run:.2f} | {lib_run:.2f} | "
          f"{lib_run / hw_run:.2f}× |")
    hw_rep, lib_rep = min(reports["hand-written"]), min(reports["library"])
    print(f"| `flatfloor report` of its log (decode swapped too) | {hw_rep:.2f} | "
          f"{lib_rep:.2f} | {lib_rep / hw_rep:.2f}× |")
    print()
    print("each repetition [s]: " + "; ".join(
        f"run {v} " + ", ".join(f"{t:.2f}" for t in runs[v]) for v in VARIANTS) + "; " +
        "; ".join(f"report {v} " + ", ".join(f"{t:.2f}" for t in reports[v])
                  for v in VARIANTS))
    n_msgs, _ = digests["library"]
    print(f"logs: {n_msgs} messages, identical for both codecs; report metrics.json identical")
    print()
    print("| ROS 2 type | messages in the run | encode hand-written [µs] | encode library [µs] "
          "| ratio | decode hand-written [µs] | decode library [µs] | ratio | bytes differ |")
    print("|---|---|---|---|---|---|---|---|---|")
    total = {"hw enc": 0.0, "lib enc": 0.0, "hw dec": 0.0, "lib dec": 0.0}
    for type_name, n, t, differ in rows:
        cells = [f"`{type_name}`", str(n), f"{t['hw enc'] / n * 1e6:.1f}",
                 f"{t['lib enc'] / n * 1e6:.1f}", f"{t['lib enc'] / t['hw enc']:.1f}×"]
        if "hw dec" in t:
            cells += [f"{t['hw dec'] / n * 1e6:.1f}", f"{t['lib dec'] / n * 1e6:.1f}",
                      f"{t['lib dec'] / t['hw dec']:.1f}×"]
        else:
            cells += ["—", "—", ""]
        print("| " + " | ".join([*cells, str(differ)]) + " |")
        for k in total:
            total[k] += t.get(k, 0.0)
    print(f"| all messages of the run | {sum(r[1] for r in rows)} | "
          f"{total['hw enc']:.3f} s | {total['lib enc']:.3f} s | "
          f"{total['lib enc'] / total['hw enc']:.1f}× | {total['hw dec']:.3f} s | "
          f"{total['lib dec']:.3f} s | {total['lib dec'] / total['hw dec']:.1f}× | "
          f"{sum(r[3] for r in rows)} |")


if __name__ == "__main__":
    main()
