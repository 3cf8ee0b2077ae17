"""MCAP logs with ROS 2 message encoding: write a run's topics as it runs, read logs back.

A log holds every topic of a run as CDR messages with ``ros2msg`` schemas (the types of
:mod:`flatfloor.messages.ros`), the standard views ``/tf`` (``tf2_msgs/TFMessage``,
``world`` → ``base_link`` of the truth, or of the motion capture in a recording) and
``/planner/path`` (``nav_msgs/Path``), and metadata records:

``flatfloor``
    versions (flatfloor, python, numpy, scipy, casadi, mcap), the scenario, the command line.
``config``
    the configuration used, as ``yaml`` and ``json``.
``flatfloor.run`` (written at the end)
    ``duration_s`` (the metrics' planned duration), ``wall_time_s``, ``plan_time_s``, ``status``.

The file opens in Foxglove, PlotJuggler and ``ros2 bag`` (``flatfloor_msgs`` from
``flatfloor/msg/``). The file is written by the ``mcap`` package's writer: messages go into
zstd-compressed chunks of ``chunk_size`` bytes, and each finished chunk is written straight to
the file (unbuffered; the chunk in progress too, after :data:`FLUSH_INTERVAL_S` of wall time),
so a run that crashes leaves a log that holds everything up to its last chunk.

Timestamps: a message's log time is when it was published on the executor's clock (a
motion-capture sample: when it was delivered; its ``header.stamp`` is when it was taken);
publish time is the message's own stamp.
"""

from __future__ import annotations

import importlib.metadata
import json
import platform as _platform
import struct
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from flatfloor._version import __version__
from flatfloor.errors import FlatfloorError
from flatfloor.interrupts import checkpoint, deferred
from flatfloor.messages import ros as rt
from flatfloor.messages.registry import MESSAGES
from flatfloor.messages.schemas import normalise_type
from flatfloor.messages.topics import (
    CONTROLLER_REFERENCE,
    PLANNER_PATH,
    PLANNER_TRAJECTORY,
    PLANT_STATS,
    TF,
    TRUTH_STATE,
)
from flatfloor.messages.types import (
    Message,
    NodeEvents,
    PlantStats,
    PlatformState,
    ReferenceState,
)

if TYPE_CHECKING:
    from flatfloor.analysis.result import SimResult
    from flatfloor.runtime.node import Executor

PROFILE = "ros2"
DEFAULT_CHUNK_SIZE = 256 * 1024
FLUSH_INTERVAL_S = 1.0
"""A chunk in progress is also written out after this much wall time (slow, live runs)."""


class LogError(FlatfloorError):
    """A log file that cannot be read or written."""


def versions() -> dict[str, str]:
    """Versions of what made a run: flatfloor, python, numpy, scipy, casadi, mcap."""
    out = {"flatfloor": __version__, "python": _platform.python_version()}
    for dist in ("numpy", "scipy", "casadi", "mcap"):
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


class Sink(Protocol):
    """Where encoded messages go (the MCAP file, the live view). A sink may also have
    ``writer(topic, type_name)`` returning ``add(data, log_time_ns, publish_time_ns)`` for one
    topic (as :meth:`McapLog.writer`), which :class:`TopicLogger` then uses."""

    def write(self, topic: str, type_name: str, data: bytes, log_time_ns: int,
              publish_time_ns: int) -> None: ...


LOG_NAME = "log.mcap"
"""A run's complete log, in its output folder."""

PARTIAL_LOG_NAME = "log.partial.mcap"
"""A run's log while it is written (and what is left of a run that did not finish)."""

_WHOLE_RECORD = deferred(until_checkpoint=True)
"""A write to the log is never cut in two by Ctrl-C or SIGTERM: they wait for the next
:func:`~flatfloor.interrupts.checkpoint` (the end of a logged sample, or of the log)."""


class _Unbuffered:
    """The log file as the ``mcap`` writer's output: every write reaches the OS at once (the
    writer puts a buffer in front of a raw file, which would hold back small chunks)."""

    def __init__(self, file: Any) -> None:
        self._f = file
        self._pos = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        with _WHOLE_RECORD:  # one record (or chunk) at a time: Ctrl-C waits for its end
            while view:
                view = view[self._f.write(view):]
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass


class McapLog:
    """An MCAP log being written (by ``mcap.writer.Writer``): channels and schemas are
    registered on first use, each topic's messages numbered from 0.

    Parameters
    ----------
    path : the file (created or replaced)
    chunk_size : uncompressed bytes per chunk
    compression : "zstd" or "none"
    """

    def __init__(self, path: str | Path, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "zstd") -> None:
        kinds = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
        if compression not in kinds:
            raise ValueError(f"unsupported MCAP compression {compression!r}")
        self.path = Path(path)
        try:
            # unbuffered: each finished chunk reaches the OS at once
            self._file = open(self.path, "wb", buffering=0)  # noqa: SIM115
        except OSError as e:
            raise LogError(f"{self.path}: cannot write the log ({e.strerror or e})") from None
        self._writer = Writer(_Unbuffered(self._file), chunk_size=int(chunk_size),
                              compression=kinds[compression])
        self._writer.start(PROFILE, f"flatfloor {__version__}; {LIBRARY_IDENTIFIER}")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._channel_schema: dict[int, int] = {}
        self._counts: dict[int, int] = {}
        self._adders: dict[str, Callable[[bytes, int, int], None]] = {}
        self._last_flush = time.monotonic()
        self.closed = False

    def channel(self, topic: str, type_name: str) -> int:
        """The channel id of a topic (registered, with its schema, on first use)."""
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(type_name)
            if sid is None:
                sid = self._writer.register_schema(type_name, rt.SCHEMA_ENCODING,
                                                   rt.schema_text(type_name).encode())
                self._schemas[type_name] = sid
            cid = self._writer.register_channel(topic, rt.MESSAGE_ENCODING, sid)
            self._channels[topic] = cid
            self._channel_schema[cid] = sid
            self._adders[topic] = self._adder(cid)
        return cid

    def _adder(self, channel_id: int) -> Callable[[bytes, int, int], None]:
        """``add(data, log_time, publish_time)`` of one channel, its messages numbered (the
        per-message path of a run's log: the look-ups are bound once)."""
        add_message = self._writer.add_message
        counts = self._counts
        counts[channel_id] = 0

        def add(data: bytes, log_time: int, publish_time: int) -> None:
            sequence = counts[channel_id]
            counts[channel_id] = sequence + 1
            add_message(channel_id, log_time, data, publish_time, sequence)

        return add

    def writer(self, topic: str, type_name: str) -> Callable[[bytes, int, int], None]:
        """``add(data, log_time_ns, publish_time_ns)``: :meth:`write` for one topic (its
        channel registered now if new), without the per-message look-ups."""
        add = self._adders.get(topic)
        if add is None:
            self.channel(topic, type_name)
            add = self._adders[topic]
        return add

    def write(self, topic: str, type_name: str, data: bytes, log_time_ns: int,
              publish_time_ns: int) -> None:
        """Add one encoded message."""
        add = self._adders.get(topic)
        if add is None:
            add = self.writer(topic, type_name)
        add(data, log_time_ns, publish_time_ns)

    def write_message(self, topic: str, msg: Message, log_time_ns: int | None = None) -> None:
        """Encode and add one flatfloor message (log time defaults to its stamp)."""
        stamp = msg.stamp_ns
        self.write(topic, rt.ros_type(type(msg)), rt.encode(msg),
                   stamp if log_time_ns is None else log_time_ns, stamp)

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record (string keys and values)."""
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def counts(self) -> dict[str, tuple[str, int]]:
        """What was logged: topic → (ROS 2 type, messages)."""
        types = {sid: name for name, sid in self._schemas.items()}
        return {topic: (types[self._channel_schema[cid]], self._counts[cid])
                for topic, cid in sorted(self._channels.items())}

    def maybe_flush(self) -> None:
        """Write out the chunk in progress if the last flush is older than
        :data:`FLUSH_INTERVAL_S` of wall time."""
        now = time.monotonic()
        if now - self._last_flush >= FLUSH_INTERVAL_S:
            self._writer.flush()
            self._last_flush = now

    def close(self) -> None:
        """Write the summary and footer and close the file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()
        checkpoint()


# ----------------------------------------------------------------------------- run logging


Emit = Callable[[bytes, int, int], None]
"""``emit(data, log_time_ns, publish_time_ns)``: one encoded message of one topic to every
sink."""


@dataclass(slots=True)
class _Handler:
    """How one topic is logged: its ROS 2 type, encoder (None: not logged), whether every new
    message is logged, a standard view to log with it, where its messages go (set at the
    first one, which registers the topic with the sinks) and the last message logged."""

    type_name: str
    encode: Callable[[Message], bytes] | None
    every: bool
    view: Callable[[Any, int], None] | None = None
    emit: Emit | None = None
    last: Message | None = None


class TopicLogger:
    """Logs a running executor's topics into sinks: the ``on_tick`` hook of a scenario run.

    Call it with ``(t_ns, executor)`` after the executor's reset (``t_ns`` = the start) and
    after every tick (``t_ns`` = the tick that ran). It logs each topic's new messages whose
    stamp falls on the sampling period (the controller's), every new message of a measurement
    (a message class registered with ``every_sample``: the motion capture's, an IMU's), the
    truth's ``/tf``, the planned path once, and the plant's actuator statistics
    (``/plant/stats``, the plant's ``stats`` port) at every sample where they changed.

    A sink that has ``writer(topic, type_name)`` (an :class:`McapLog`) is written through
    the function it returns for each topic, without the look-ups of ``write`` per message.

    Parameters
    ----------
    sinks : where the encoded messages go (an :class:`McapLog`, a live view)
    sample_period_ns : the sampling period [ns] (the controller's)
    every_sample : topics logged at every new message, whatever its stamp (default: the
        topics of the message classes registered with ``every_sample``)
    on_sample : called with the sample time [ns] after each sample is logged (pacing,
        progress)
    """

    def __init__(
        self,
        sinks: Iterable[Sink],
        sample_period_ns: int,
        every_sample: Iterable[str] | None = None,
        on_sample: Callable[[int], None] | None = None,
    ) -> None:
        self.sinks = list(sinks)
        self.period = int(sample_period_ns)
        self.every_sample = frozenset(
            every_sample if every_sample is not None
            else (s.topic for s in MESSAGES.values() if s.every_sample))
        self.on_sample = on_sample
        self._flushes = [f for f in (getattr(s, "maybe_flush", None) for s in self.sinks) if f]
        self._handlers: dict[str, _Handler] = {}
        self._emits: dict[str, Emit] = {}
        self._last_stats: tuple[float, float, float] | None = None
        self._executor: Executor | None = None
        self.skipped_topics: set[str] = set()
        """Topics whose message type has no ROS 2 mapping (not logged)."""

    def _emitter(self, topic: str, type_name: str) -> Emit:
        """The emit function of a topic (its channel registered with every sink now)."""
        emit = self._emits.get(topic)
        if emit is not None:
            return emit
        adds: list[Emit] = []
        for sink in self.sinks:
            writer = getattr(sink, "writer", None)
            if writer is not None:
                adds.append(writer(topic, type_name))
            else:
                adds.append(lambda data, lt, st, w=sink.write: w(topic, type_name, data, lt, st))
        if len(adds) == 1:
            emit = adds[0]
        else:
            def emit(data: bytes, log_time: int, stamp: int) -> None:
                for add in adds:
                    add(data, log_time, stamp)
        self._emits[topic] = emit
        return emit

    def _emit(self, topic: str, type_name: str, data: bytes, log_time: int, stamp: int) -> None:
        emit = self._emits.get(topic)
        if emit is None:
            emit = self._emitter(topic, type_name)
        emit(data, log_time, stamp)

    def _handler(self, topic: str, msg: Message) -> _Handler:
        if isinstance(msg, NodeEvents):  # the run's events go into its metadata, once
            h = _Handler("", None, False)
            self._handlers[topic] = h
            return h
        try:
            h = _Handler(rt.ros_type(type(msg)), rt.encoder_for(type(msg)),
                         topic in self.every_sample)
        except KeyError:
            h = _Handler("", None, False)
            self.skipped_topics.add(topic)
        if topic == TRUTH_STATE and isinstance(msg, PlatformState):
            h.view = self._tf_view()
        elif topic == PLANNER_TRAJECTORY:
            h.view = lambda m, lt: self._emit(PLANNER_PATH, rt.VIEWS[PLANNER_PATH],
                                              rt.path_message(m), lt, m.stamp_ns)
        self._handlers[topic] = h
        return h

    def _tf_view(self) -> Callable[[Any, int], None]:
        """Logs ``/tf`` of a truth state (its channel registered at the first)."""
        tf_message = rt.tf_message
        emit: Emit | None = None

        def view(m: PlatformState, log_time: int) -> None:
            nonlocal emit
            if emit is None:
                emit = self._emitter(TF, rt.VIEWS[TF])
            emit(tf_message(m), m.stamp_ns, m.stamp_ns)

        return view

    def __call__(self, t_ns: int, executor: Executor) -> None:
        if self._executor is None:
            self._executor = executor
        period = self.period
        handlers = self._handlers
        for topic, msg in executor.topics.items():
            if msg is None or topic == PLANT_STATS:  # logged when it changes, below
                continue
            h = handlers.get(topic)
            if h is None:
                h = self._handler(topic, msg)
            elif h.last is msg:
                continue
            stamp = msg.stamp_ns
            if stamp % period and not h.every:
                continue
            h.last = msg
            if h.encode is None:
                continue
            emit = h.emit
            if emit is None:
                emit = h.emit = self._emitter(topic, h.type_name)
            log_time = stamp if stamp > t_ns else t_ns
            emit(h.encode(msg), log_time, stamp)
            if h.view is not None:
                h.view(msg, log_time)
        sample = t_ns % period == 0
        if sample and t_ns > 0 or self._last_stats is None:
            self._log_stats(executor.topics.get(PLANT_STATS))
        if sample:
            if self.on_sample is not None:
                self.on_sample(t_ns)
            for flush in self._flushes:
                flush()
            checkpoint()  # a Ctrl-C that came while a record was written

    def _log_stats(self, msg: Message | None) -> None:
        if not isinstance(msg, PlantStats):
            return
        values = (msg.impulse_Ns, msg.valve_open_s, msg.wheel_saturated_s, msg.gas_used_kg,
                  msg.gas_usable_kg)
        if values == self._last_stats:
            return
        self._last_stats = values
        stamp = msg.stamp_ns
        self._emit(PLANT_STATS, rt.ros_type(PlantStats), rt.encode(msg), stamp, stamp)

    def finish(self) -> None:
        """Log the plant's final statistics (after the last tick)."""
        if self._executor is not None:
            self._log_stats(self._executor.topics.get(PLANT_STATS))

    def log_reference(self, result: SimResult, topic: str = CONTROLLER_REFERENCE) -> None:
        """Log the result's reference on ``topic`` if the run published none there (``coast``
        computes its reference after the run)."""
        h = self._handlers.get(topic)
        if h is not None and h.last is not None or not np.isfinite(result.x_ref[:, 0]).any():
            return
        name = rt.ros_type(ReferenceState)
        stamps = [int(round(t * 1e9)) for t in result.t.tolist()]
        encoded = rt.encode_references(stamps, result.x_ref, np.zeros(result.u.shape[1]))
        for stamp, data in zip(stamps, encoded, strict=True):
            self._emit(topic, name, data, stamp, stamp)


def start_metadata(config: Mapping[str, Any], scenario: str, argv: list[str] | None = None
                   ) -> dict[str, dict[str, str]]:
    """The metadata records a run's log starts with (``flatfloor`` and ``config``)."""
    info = versions()
    info.update(scenario=scenario, command=" ".join(argv if argv is not None else sys.argv),
                created_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    return {
        "flatfloor": info,
        "config": {"yaml": yaml.safe_dump(dict(config), sort_keys=False),
                   "json": json.dumps(config, allow_nan=False)},
    }


# ----------------------------------------------------------------------------- reading


@dataclass
class TopicData:
    """One topic of a log: its ROS 2 type, the decoded messages and their log times [ns]
    (sorted by log time, stable)."""

    topic: str
    type_name: str
    messages: list[Message]
    log_times: np.ndarray


@dataclass
class LogData:
    """A log read back: the topics flatfloor can decode, the metadata records, and what it
    could not read."""

    path: Path
    topics: dict[str, TopicData]
    metadata: dict[str, dict[str, str]]
    complete: bool
    other_topics: dict[str, str] = field(default_factory=dict)
    """Topics of types flatfloor does not read: topic → type."""

    def first_of(self, *types: type[Message], preferred: str | None = None) -> TopicData | None:
        """The topic named ``preferred`` if it carries one of ``types``, else the only topic
        that does (None if there is none or more than one)."""
        if preferred is not None and preferred in self.topics:
            td = self.topics[preferred]
            if td.messages and isinstance(td.messages[0], types):
                return td
        cands = [td for td in self.topics.values()
                 if td.messages and isinstance(td.messages[0], types)]
        return cands[0] if len(cands) == 1 else None

    def config(self) -> dict[str, Any] | None:
        """The configuration of the run (None for a log without one)."""
        text = self.metadata.get("config", {}).get("json")
        if not text:
            return None
        try:
            config = json.loads(text)
        except ValueError:
            raise LogError(f"{self.path}: its metadata 'config' is not JSON") from None
        if not isinstance(config, dict):
            raise LogError(f"{self.path}: its metadata 'config' is not a mapping of sections")
        return config


def read_log(path: str | Path, topics: Iterable[str] | None = None) -> LogData:
    """Read an MCAP log with ROS 2 (CDR) messages.

    Every channel whose schema :mod:`~flatfloor.messages.ros` decodes is read (or only
    ``topics``). A log that ends at a record boundary without its summary (the run that
    wrote it stopped early) is read as far as it goes, with ``complete=False``.

    Raises
    ------
    LogError : not a file, not MCAP, cut off inside a record, or a message that does not
        decode as its schema says
    """
    path = Path(path)
    if path.is_dir():
        hint = f" (did you mean {path / 'log.mcap'}?)" if (path / "log.mcap").is_file() else ""
        raise LogError(f"{path}: a folder, not an MCAP log{hint}")
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    wanted = set(topics) if topics is not None else None
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    msgs: dict[int, list[Message]] = {}
    times: dict[int, list[int]] = {}
    metadata: dict[str, dict[str, str]] = {}
    other: dict[str, str] = {}
    complete = False
    try:
        with open(path, "rb") as f:
            for rec in StreamReader(f, record_size_limit=1 << 31).records:
                if isinstance(rec, McapMessage):
                    lst = msgs.get(rec.channel_id)
                    if lst is None:
                        continue
                    try:
                        lst.append(rt.decode(channels[rec.channel_id][1], rec.data))
                    except rt.RosDecodeError as e:
                        raise LogError(
                            f"{path}: topic {channels[rec.channel_id][0]}: {e}"
                        ) from None
                    times[rec.channel_id].append(rec.log_time)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec.name if rec.encoding == rt.SCHEMA_ENCODING else ""
                elif isinstance(rec, Channel):
                    type_name = normalise_type(schemas.get(rec.schema_id, ""))
                    if rec.id in channels:
                        continue
                    channels[rec.id] = (rec.topic, type_name)
                    ok = (rec.message_encoding == rt.MESSAGE_ENCODING
                          and type_name in rt.DECODABLE_TYPES
                          and (wanted is None or rec.topic in wanted))
                    if ok:
                        msgs[rec.id] = []
                        times[rec.id] = []
                    else:
                        other[rec.topic] = type_name or rec.message_encoding
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Footer):
                    complete = True
    except McapError as e:
        kind = type(e).__name__
        if kind == "InvalidMagic":
            raise LogError(f"{path}: not an MCAP file") from None
        if kind == "EndOfFile":
            if not channels and not metadata:
                raise LogError(f"{path}: not an MCAP log (it ends before any record)") from None
        else:
            raise LogError(f"{path}: unreadable MCAP ({kind}: {e})") from None
    except (EOFError, ValueError, OSError) as e:
        raise LogError(f"{path}: unreadable MCAP ({e})") from None
    except Exception as e:  # decompression errors of a cut-off chunk, struct errors, …
        if isinstance(e, FlatfloorError):
            raise
        raise LogError(f"{path}: truncated or corrupt MCAP ({type(e).__name__})") from None
    if not complete and _ends_inside_a_record(path):
        raise LogError(f"{path}: truncated (the file ends inside a record)")
    out: dict[str, TopicData] = {}
    for cid, lst in msgs.items():
        topic, type_name = channels[cid]
        t = np.asarray(times[cid], dtype=np.int64)
        order = np.argsort(t, kind="stable")
        if np.any(order != np.arange(len(order))):
            lst = [lst[i] for i in order]
            t = t[order]
        if topic in out:  # two channels on one topic: merge
            prev = out[topic]
            lst = prev.messages + lst
            t = np.concatenate([prev.log_times, t])
            order = np.argsort(t, kind="stable")
            lst = [lst[i] for i in order]
            t = t[order]
        out[topic] = TopicData(topic, type_name, lst, t)
    return LogData(path, out, metadata, complete, other)


def _ends_inside_a_record(path: Path) -> bool:
    """True if the last record of an MCAP without footer is cut off."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        f.seek(8)
        pos = 8
        while pos < size:
            head = f.read(9)
            if len(head) < 9:
                return True
            _, length = struct.unpack("<BQ", head)
            pos += 9 + length
            if pos > size:
                return True
            f.seek(pos)
    return False

