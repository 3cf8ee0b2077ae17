"""The CDR encoders: the hand-written fast path against mcap_ros2's dynamic serializer, end to end.

Two encoders doing the same job, the CDR bytes of every message a run logs:

- fast path: the product's encoding now — ``flatfloor.messages.cdr_fast`` (a ``struct``
  layout per ROS 2 type, the layouts of commit 80e8a07) for the messages a run logs every
  tick, ``/tf`` and the block of references; the library for the rest;
- library: mcap_ros2's ``serialize_dynamic`` built from the ``ros2msg`` schemas of the
  ``.msg`` files, fed the fields of ``flatfloor.messages.ros.to_ros``, for every message
  (``flatfloor.messages.ros._library_encoder_for``, ``_library_tf_message``,
  ``_library_encode_references``).

The library is swapped in by monkeypatching ``encode``, ``encoder_for``, ``tf_message`` and
``encode_references`` of ``flatfloor.messages.ros``. Decoding is the library's in both.
End to end: the whole commands ``flatfloor run circle --floor default`` (200 s) and
``flatfloor run coast --set scenario.duration=7200`` (2 h), each through
``flatfloor.cli.main`` in this process, after a warm-up run of each variant (numba caches,
CasADi); the variants alternate, a figure is the best of ``--repeat``. The benchmark checks
that both variants log the same messages (topic, sequence, log and publish time, bytes).

Encoder only: every message of the 200 s run's log (and the ``/tf`` view of its truth)
encoded by each, per ROS 2 type, best of ``--repeat``; every message's bytes compared too.

Ratio = library / fast path (above 1: the fast path is faster).

Usage: ``.venv/bin/python benchmarks/bench_codec.py [--repeat N] [--skip-long]``
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from machine import describe_machine

COMMANDS: dict[str, list[str]] = {
    "circle 200 s": ["circle", "--floor", "default"],
    "coast 2 h": ["coast", "--set", "scenario.duration=7200"],
}
VARIANTS = ("fast path", "library")
ENCODE_FUNCTIONS = ("encode", "encoder_for", "tf_message", "encode_references")


class Encoders:
    """Swaps the library-only encoders in and out of ``flatfloor.messages.ros``."""

    def __init__(self) -> None:
        import flatfloor.messages.ros as rt

        self.rt = rt
        self.fast = {n: getattr(rt, n) for n in ENCODE_FUNCTIONS}
        lib_for = rt._library_encoder_for
        self.library: dict[str, Callable[..., Any]] = {
            "encode": lambda msg: lib_for(type(msg))(msg),
            "encoder_for": lib_for,
            "tf_message": rt._library_tf_message,
            "encode_references": rt._library_encode_references,
        }

    def use(self, variant: str) -> None:
        chosen = self.fast if variant == "fast path" else self.library
        for name in ENCODE_FUNCTIONS:
            setattr(self.rt, name, chosen[name])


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


def encoders_only(enc: Encoders, log: Path, repeat: int
                  ) -> list[tuple[str, int, float, float, int]]:
    """Per ROS 2 type: (type, messages, best time of the fast path, of the library, over all
    of them [s], messages whose bytes differ from the log's)."""
    from flatfloor.messages.types import PlatformState

    rt = enc.rt
    fast, lib = enc.fast, enc.library
    rows = []
    payloads = log_payloads(log)
    truth: list[Any] = []
    for type_name, datas in payloads.items():
        if type_name not in rt.DECODABLE_TYPES:
            continue
        msgs = [rt.decode(type_name, d) for d in datas]
        truth += [m for m in msgs if isinstance(m, PlatformState)]
        differ = sum(fast["encode"](m) != d or lib["encode"](m) != d
                     for m, d in zip(msgs, datas, strict=True))
        rows.append((type_name, len(msgs), best_time(fast["encode"], msgs, repeat),
                     best_time(lib["encode"], msgs, repeat), differ))
    datas = payloads.get("tf2_msgs/TFMessage", [])
    differ = sum(fast["tf_message"](m) != d or lib["tf_message"](m) != d
                 for m, d in zip(truth, datas, strict=True))
    rows.append(("tf2_msgs/TFMessage", len(truth), best_time(fast["tf_message"], truth, repeat),
                 best_time(lib["tf_message"], truth, repeat), differ))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-long", action="store_true", help="only the 200 s circle")
    args = ap.parse_args()

    import mcap_ros2

    commands = {k: v for k, v in COMMANDS.items() if not (args.skip_long and k == "coast 2 h")}
    enc = Encoders()
    tmp = Path(tempfile.mkdtemp(prefix="bench_codec_"))
    load_start = os.getloadavg()
    for variant in VARIANTS:  # warm up: numba caches, CasADi, the encoders' first use
        enc.use(variant)
        timed_cli(["run", *COMMANDS["circle 200 s"], "--quiet", "--out", str(tmp / "warm")])

    runs: dict[tuple[str, str], list[float]] = {}
    digests: dict[tuple[str, str], tuple[int, str]] = {}
    for label, command in commands.items():
        for rep in range(args.repeat):
            for variant in VARIANTS if rep % 2 == 0 else VARIANTS[::-1]:
                enc.use(variant)
                out = tmp / f"{label.replace(' ', '-')}-{variant.replace(' ', '-')}"
                t = timed_cli(["run", *command, "--quiet", "--out", str(out)])
                runs.setdefault((label, variant), []).append(t)
                print(f"  {label}, {variant}: {t:.3f} s", file=sys.stderr, flush=True)
            if rep == 0:
                for variant in VARIANTS:
                    out = tmp / f"{label.replace(' ', '-')}-{variant.replace(' ', '-')}"
                    digests[label, variant] = messages_digest(out / "log.mcap")
                if digests[label, VARIANTS[0]] != digests[label, VARIANTS[1]]:
                    raise SystemExit(f"{label}: the logs of the two encoders differ")
    enc.use("fast path")

    rows = encoders_only(enc, tmp / "circle-200-s-fast-path" / "log.mcap", args.repeat)
    load_end = os.getloadavg()

    print(f"machine: {describe_machine(f'mcap-ros2-support {mcap_ros2.__version__}')}; "
          f"load average {load_start[0]:.2f} at the start, {load_end[0]:.2f} at the end")
    print(f"best of {args.repeat}, the variants alternating")
    print()
    print("| end to end | fast path [s] | library [s] | ratio | messages (identical) |")
    print("|---|---|---|---|---|")
    for label, command in commands.items():
        fast, lib = min(runs[label, "fast path"]), min(runs[label, "library"])
        print(f"| `flatfloor run {' '.join(command)}` ({label}) | {fast:.2f} | {lib:.2f} | "
              f"**{lib / fast:.2f}×** | {digests[label, 'library'][0]} |")
    print()
    print("each repetition [s]: " + "; ".join(
        f"{label} {v} " + ", ".join(f"{t:.2f}" for t in runs[label, v])
        for label in commands for v in VARIANTS))
    print()
    print("| ROS 2 type | messages in the 200 s run | fast path [µs] | library [µs] | ratio "
          "| bytes differ |")
    print("|---|---|---|---|---|---|")
    for type_name, n, t_fast, t_lib, differ in rows:
        print(f"| `{type_name}` | {n} | {t_fast / n * 1e6:.1f} | {t_lib / n * 1e6:.1f} | "
              f"{t_lib / t_fast:.1f}× | {differ} |")
    tf, tl = sum(r[2] for r in rows), sum(r[3] for r in rows)
    print(f"| all of them | {sum(r[1] for r in rows)} | {tf:.3f} s | {tl:.3f} s | "
          f"{tl / tf:.1f}× | {sum(r[4] for r in rows)} |")


if __name__ == "__main__":
    main()
