"""Hand-written replacements of maintained libraries, against the libraries, end to end.

Two pieces, each measured on whole commands (``flatfloor.cli.main`` in this process):

- the MCAP writer: flatfloor's own streaming writer (``McapWriter`` under ``McapLog``:
  zstd level 1, chunks compressed and written by a thread) against the ``mcap`` package's
  ``mcap.writer.Writer`` (``McapLog`` now: the same 256 KiB chunks, zstd at the library's
  default level, compressed in the caller);
- the float formatter of ``timeseries.csv``: the compiled Ryū ``repr``
  (``floatrepr.csv_text``, without the GIL in the writing thread) against Python's own
  ``repr`` (``outputs.csv_rows`` now), the same bytes.

The hand-written pieces are those of the commit :data:`HANDWRITTEN_REV` (read with
``git show``, written to a cache folder and imported from there; the compiled formatter's
numba cache stays there); each is swapped in for the product's by rebinding ``McapLog`` or
``csv_rows`` in every flatfloor module that binds it (each log's header says which writer
wrote it, and the benchmark checks it). Every repetition
runs the four combinations (both hand-written, each library alone, both libraries) in a
rotating order; a figure is the best of ``--repeat``. The benchmark checks that the
variants log the same messages (topic, sequence, log and publish time, bytes) and write
byte-identical ``timeseries.csv``.

Ratio = library / hand-written (above 1: the hand-written piece is faster). Component-only
times: every message of the run's log written again through each ``McapLog`` (with
``close``), and the run's timeseries table formatted by each formatter in blocks of 1024
rows (as the run does), best of ``--repeat``.

Usage: ``.venv/bin/python benchmarks/bench_handwritten.py [--repeat N] [--quick]``
(``--quick``: the 200 s circle only)
"""

from __future__ import annotations

import argparse
import atexit
import hashlib
import importlib
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

from machine import describe_machine

HANDWRITTEN_REV = "0dbdd09204d5e77b2626b3bfee875d6f81eed7aa"
"""A commit with both hand-written pieces (the last before the libraries replaced them)."""

ROOT = Path(__file__).resolve().parent.parent

COMMANDS = {
    "circle 200 s": ["circle", "--floor", "default"],
    "circle 5 laps (1000 s)": ["circle", "--floor", "default", "--set", "scenario.laps=5"],
    "coast 2 h": ["coast", "--set", "scenario.duration=7200"],
}

VARIANTS = ("hand-written", "library MCAP", "library CSV", "libraries")
"""Which pieces are the libraries': neither, the MCAP writer, the CSV formatter, both."""


def handwritten_module(path: str, name: str) -> ModuleType:
    """The file ``path`` of :data:`HANDWRITTEN_REV`, imported as module ``name``."""
    cache = Path(tempfile.gettempdir()) / "flatfloor-bench-handwritten" / HANDWRITTEN_REV[:12]
    cache.mkdir(parents=True, exist_ok=True)
    target = cache / f"{name}.py"
    if not target.exists():
        text = subprocess.run(["git", "-C", str(ROOT), "show", f"{HANDWRITTEN_REV}:{path}"],
                              check=True, capture_output=True).stdout
        target.write_bytes(text)
    if str(cache) not in sys.path:
        sys.path.insert(0, str(cache))
    return importlib.import_module(name)


class Pieces:
    """Swaps the hand-written pieces in and out of the product."""

    def __init__(self) -> None:
        import flatfloor.io.mcap_log as mcap_log
        import flatfloor.io.outputs as outputs

        self.mcap_log, self.outputs = mcap_log, outputs
        self.library_log, self.library_csv = mcap_log.McapLog, outputs.csv_rows
        self.handwritten_log = handwritten_module("src/flatfloor/io/mcap_log.py",
                                                  "handwritten_mcap_log").McapLog
        self.handwritten_csv = handwritten_module("src/flatfloor/io/floatrepr.py",
                                                  "handwritten_floatrepr").csv_text

    def use(self, variant: str) -> None:
        lib_log = variant in ("library MCAP", "libraries")
        lib_csv = variant in ("library CSV", "libraries")
        logs, csvs = (self.handwritten_log, self.library_log), (self.handwritten_csv,
                                                                self.library_csv)
        self._bind("McapLog", logs[lib_log], logs[not lib_log])
        self._bind("csv_rows", csvs[lib_csv], csvs[not lib_csv])

    @staticmethod
    def _bind(name: str, new: object, old: object) -> None:
        """``name`` bound to ``new`` in every flatfloor module that binds it to ``old`` (the
        modules that imported it by name, e.g. ``from flatfloor.io.mcap_log import McapLog``,
        as well as its own)."""
        for mod in list(sys.modules.values()):
            if (getattr(mod, "__name__", "").startswith("flatfloor")
                    and getattr(mod, name, None) is old):
                setattr(mod, name, new)


def out_dir(tmp: Path, command: str, variant: str) -> Path:
    return tmp / f"{list(COMMANDS).index(command)}-{variant.replace(' ', '_')}"


def timed_cli(argv: list[str], cpu: list[float] | None = None) -> float:
    """Wall time of ``flatfloor ARGV`` in this process (its CPU time, all threads, appended
    to ``cpu``)."""
    from flatfloor.cli import main

    c0, t0 = time.process_time(), time.perf_counter()
    status = main(argv)
    elapsed = time.perf_counter() - t0
    if cpu is not None:
        cpu.append(time.process_time() - c0)
    if status != 0:
        raise SystemExit(f"flatfloor {' '.join(argv)}: exit status {status}")
    return elapsed


def log_library(path: Path) -> str:
    """The writer named in a log's header."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return make_reader(f).get_header().library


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


def log_messages(path: Path) -> list[tuple[str, str, bytes, int, int]]:
    """Every message of a log as (topic, type, data, log time, publish time), in file order."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.topic, s.name, m.data, m.log_time, m.publish_time)
                for s, c, m in make_reader(f).iter_messages(log_time_order=False)]


def write_log(cls: type, path: Path, msgs: list[tuple[str, str, bytes, int, int]]) -> float:
    """Wall time of writing ``msgs`` through the ``McapLog`` class ``cls``, ``close``
    included."""
    t0 = time.perf_counter()
    log = cls(path)
    adders: dict[str, object] = {}
    for topic, type_name, data, log_time, publish_time in msgs:
        add = adders.get(topic)
        if add is None:
            add = adders[topic] = log.writer(topic, type_name)
        add(data, log_time, publish_time)
    log.close()
    return time.perf_counter() - t0


def timeseries_table(path: Path):
    import numpy as np

    from flatfloor.io.outputs import read_timeseries

    return np.column_stack(list(read_timeseries(path).values()))


def format_blocks(fmt, table, block: int = 1024) -> float:
    t0 = time.perf_counter()
    for a in range(0, len(table), block):
        fmt(table[a:a + block])
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="the 200 s circle only")
    args = ap.parse_args()
    commands = dict(list(COMMANDS.items())[:1]) if args.quick else COMMANDS

    import mcap

    pieces = Pieces()
    tmp = Path(tempfile.mkdtemp(prefix="bench_handwritten_"))
    atexit.register(shutil.rmtree, tmp, True)  # the runs' outputs: ~0.3 GB
    load_start = os.getloadavg()
    for variant in VARIANTS:  # warm up: numba caches (the hand-written formatter's too), CasADi
        pieces.use(variant)
        timed_cli(["run", *COMMANDS["circle 200 s"], "--quiet", "--out", str(tmp / "warm")])

    times: dict[tuple[str, str], list[float]] = {}
    cpu: dict[tuple[str, str], list[float]] = {}
    for name, cmd in commands.items():
        for rep in range(args.repeat):
            order = VARIANTS[rep % 4:] + VARIANTS[:rep % 4]
            for variant in order:
                pieces.use(variant)
                out = out_dir(tmp, name, variant)
                t = timed_cli(["run", *cmd, "--quiet", "--out", str(out)],
                              cpu.setdefault((name, variant), []))
                library = "mcap-python" in log_library(out / "log.mcap")
                if library != (variant in ("library MCAP", "libraries")):
                    raise SystemExit(f"{name}, {variant}: the log was written by the other "
                                     "writer")
                times.setdefault((name, variant), []).append(t)
                print(f"  {name}, {variant}: {t:.3f} s", file=sys.stderr, flush=True)

    # the same output whatever the pieces
    identity: dict[str, str] = {}
    for name in commands:
        outs = {v: out_dir(tmp, name, v) for v in VARIANTS}
        csvs = {(outs[v] / "timeseries.csv").read_bytes() for v in VARIANTS}
        digests = {messages_digest(outs[v] / "log.mcap") for v in VARIANTS}
        if len(csvs) != 1 or len(digests) != 1:
            raise SystemExit(f"{name}: the variants' outputs differ")
        sizes = {v: (outs[v] / "log.mcap").stat().st_size / 1e6 for v in VARIANTS}
        (n_msgs, _), = digests
        identity[name] = (f"{n_msgs} messages identical, timeseries.csv identical "
                          f"({len(next(iter(csvs))) / 1e6:.1f} MB); log.mcap "
                          f"{sizes['hand-written']:.2f} MB hand-written, "
                          f"{sizes['library MCAP']:.2f} MB library")

    # flatfloor report of the 200 s circle's log written by each MCAP writer (the report
    # writes no timeseries.csv: the formatter does not take part)
    circle = next(iter(commands))
    report_logs = {v: out_dir(tmp, circle, v) / "log.mcap"
                   for v in ("hand-written", "library MCAP")}
    report_times: dict[str, list[float]] = {}
    pieces.use("libraries")
    for rep in range(args.repeat):
        for v in (("hand-written", "library MCAP") if rep % 2 == 0
                  else ("library MCAP", "hand-written")):
            report_times.setdefault(v, []).append(timed_cli(
                ["report", str(report_logs[v]), "--quiet", "--out", str(tmp / f"report-{rep}")]))

    # component-only
    components = {}
    for name in commands:
        out = out_dir(tmp, name, "hand-written")
        msgs = log_messages(out / "log.mcap")
        table = timeseries_table(out / "timeseries.csv")
        best = {"hw log": float("inf"), "lib log": float("inf"),
                "hw csv": float("inf"), "lib csv": float("inf")}
        for _ in range(args.repeat):
            best["hw log"] = min(best["hw log"], write_log(pieces.handwritten_log,
                                                           tmp / "c.mcap", msgs))
            best["lib log"] = min(best["lib log"], write_log(pieces.library_log,
                                                             tmp / "c.mcap", msgs))
            best["hw csv"] = min(best["hw csv"], format_blocks(pieces.handwritten_csv, table))
            best["lib csv"] = min(best["lib csv"], format_blocks(pieces.library_csv, table))
        components[name] = (len(msgs), table.size, best)
        del msgs, table

    print(f"machine: {describe_machine(f'mcap {mcap.__version__}')}; load average "
          f"{load_start[0]:.2f} at the start, {os.getloadavg()[0]:.2f} at the end")
    print(f"hand-written pieces: commit {HANDWRITTEN_REV[:7]}; best of {args.repeat}")
    print()
    print("| command | hand-written [s] | library MCAP writer [s] | ratio | "
          "library CSV formatter [s] | ratio | both libraries [s] | ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for name, cmd in commands.items():
        best = {v: min(times[name, v]) for v in VARIANTS}
        hw = best["hand-written"]
        cells = [f"`flatfloor run {' '.join(cmd)}` ({name})", f"{hw:.2f}"]
        for v in VARIANTS[1:]:
            cells += [f"{best[v]:.2f}", f"{best[v] / hw:.2f}×"]
        print("| " + " | ".join(cells) + " |")
    r_hw, r_lib = min(report_times["hand-written"]), min(report_times["library MCAP"])
    print(f"| `flatfloor report` of the {circle} log | {r_hw:.2f} (its log) | {r_lib:.2f} "
          f"(its log) | {r_lib / r_hw:.2f}× | — (no CSV written) | | | |")
    print()
    print("CPU time of this process (all threads; the figures' process not counted), best [s]:")
    for name in commands:
        hw = min(cpu[name, "hand-written"])
        print(f"- {name}: hand-written {hw:.2f}; " + "; ".join(
            f"{v} {min(cpu[name, v]):.2f} ({min(cpu[name, v]) / hw:.2f}×)" for v in VARIANTS[1:]))
    print()
    print("each repetition [s]:")
    for name in commands:
        print(f"- {name}: " + "; ".join(
            f"{v} " + ", ".join(f"{t:.2f}" for t in times[name, v]) for v in VARIANTS))
    print()
    for name, text in identity.items():
        print(f"- {name}: {text}")
    print()
    print("| component only | hand-written [s] | library [s] | ratio |")
    print("|---|---|---|---|")
    for name, (n_msgs, n_values, best) in components.items():
        print(f"| {name}: write its {n_msgs} messages again (McapLog, close included) | "
              f"{best['hw log']:.3f} ({best['hw log'] / n_msgs * 1e6:.1f} µs/message) | "
              f"{best['lib log']:.3f} ({best['lib log'] / n_msgs * 1e6:.1f} µs/message) | "
              f"{best['lib log'] / best['hw log']:.1f}× |")
        print(f"| {name}: format its timeseries table ({n_values} values, 1024-row blocks) | "
              f"{best['hw csv']:.3f} ({best['hw csv'] / n_values * 1e9:.0f} ns/value) | "
              f"{best['lib csv']:.3f} ({best['lib csv'] / n_values * 1e9:.0f} ns/value) | "
              f"{best['lib csv'] / best['hw csv']:.1f}× |")


if __name__ == "__main__":
    main()
