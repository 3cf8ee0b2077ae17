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
``flatfloor/msg/``). Messages go into zstd-compressed chunks of ``chunk_size`` bytes, and each
finished chunk is written straight to the file (unbuffered; compressed and written by a thread
while the run goes on, at most two chunks behind), so a run that crashes leaves a log that
holds everything up to its last chunks.

Timestamps: a message's log time is when it was published on the executor's clock (a
motion-capture sample: when it was delivered; its ``header.stamp`` is when it was taken);
publish time is the message's own stamp.
"""

from __future__ import annotations

import json
import platform as _platform
import queue
import struct
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from flatfloor.errors import FlatfloorError
from flatfloor.messages import ros as rt
from flatfloor.messages.types import Message, PlatformState, ReferenceState

if TYPE_CHECKING:
    from flatfloor.analysis.result import SimResult
    from flatfloor.runtime.node import Executor

PROFILE = "ros2"
TF_TOPIC = "/tf"
PATH_TOPIC = "/planner/path"
STATS_TOPIC = "/plant/stats"
DEFAULT_CHUNK_SIZE = 256 * 1024
ZSTD_LEVEL = 1
"""zstd level of the chunks."""
FLUSH_INTERVAL_S = 1.0
"""A chunk in progress is also written out after this much wall time (slow, live runs)."""


class LogError(FlatfloorError):
    """A log file that cannot be read or written."""


def versions() -> dict[str, str]:
    """Versions of what made a run: flatfloor, python, numpy, scipy, casadi, mcap."""
    from importlib import metadata

    import flatfloor

    out = {"flatfloor": flatfloor.__version__, "python": _platform.python_version()}
    for dist in ("numpy", "scipy", "casadi", "mcap"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


class Sink(Protocol):
    """Where encoded messages go (the MCAP file, the live view). A sink may also have
    ``writer(topic, type_name)`` returning ``add(data, log_time_ns, publish_time_ns)`` for one
    topic (as :meth:`McapLog.writer`), which :class:`TopicLogger` then uses."""

    def write(self, topic: str, type_name: str, data: bytes, log_time_ns: int,
              publish_time_ns: int) -> None: ...


_MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_CHUNK_INDEX = 0x06, 0x07, 0x08
_OP_STATISTICS, _OP_METADATA, _OP_METADATA_INDEX = 0x0B, 0x0C, 0x0D
_OP_SUMMARY_OFFSET, _OP_DATA_END = 0x0E, 0x0F
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish


def _s(text: str | bytes) -> bytes:
    """An MCAP string (uint32 length prefix, UTF-8)."""
    b = text.encode() if isinstance(text, str) else text
    return struct.pack("<I", len(b)) + b


def _map(items: Mapping[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in items.items())
    return struct.pack("<I", len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


class McapWriter:
    """A lean, streaming MCAP writer (the MCAP format, version 0; our own code).

    Messages go into chunks (zstd or uncompressed) with their message indexes; schema and
    channel records go into the chunk where they are first used and are repeated in the
    summary, with statistics, chunk and metadata indexes and summary offsets, as the
    ``mcap`` library's writer does, at about a fifth of its cost per message (so that logging
    does not slow a run). Each finished chunk is written with one ``write`` call.

    Parameters
    ----------
    file : a binary file opened for writing (positioned at 0)
    chunk_size : uncompressed bytes per chunk
    compression : "zstd" or "" (none)
    profile, library : the header's fields
    background : compress and write finished chunks in a thread (zstd and the CRC release
        the GIL: a run's loop goes on meanwhile); at most one chunk waits while another is
        written, and metadata, :meth:`drain` and :meth:`finish` wait for both
    """

    def __init__(self, file: Any, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "zstd", profile: str = PROFILE, library: str = "",
                 background: bool = False) -> None:
        self._f = file
        self.background = background
        self._jobs: queue.Queue[tuple[bytes, int, int, list[tuple[int, list[int]]]] | None]
        self._jobs = queue.Queue(maxsize=1)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.chunk_size = int(chunk_size)
        self.compression = compression
        if compression == "zstd":
            import zstandard

            # level 1: twice as fast as the default 3 on a run's chunks, and as small
            self._compress: Callable[[bytes], bytes] | None = zstandard.ZstdCompressor(
                level=ZSTD_LEVEL).compress
        elif compression == "":
            self._compress = None
        else:
            raise ValueError(f"unsupported MCAP compression {compression!r}")
        self._pos = 0
        self._schemas: dict[int, bytes] = {}
        self._channels: dict[int, bytes] = {}
        self._pending: list[bytes] = []  # schema/channel records for the next chunk
        # The chunk in progress and each channel's message index in it ([log time, offset,
        # …]): kept and emptied in place by flush(), so that a channel's adder holds them.
        self._chunk = bytearray()
        self._index: dict[int, list[int]] = {}
        self._in_chunk: list[int] = []  # channels with messages in the chunk, first use order
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time: int | None = None
        self._end_time = 0
        self._write(_MAGIC + _record(_OP_HEADER, _s(profile) + _s(library)))

    def _write(self, data: bytes | bytearray) -> None:
        view = memoryview(data)
        while view:
            n = self._f.write(view)
            view = view[n:]
        self._pos += len(data)

    def register_schema(self, schema_id: int, name: str, encoding: str, data: bytes) -> None:
        rec = _record(_OP_SCHEMA, struct.pack("<H", schema_id) + _s(name) + _s(encoding)
                      + struct.pack("<I", len(data)) + data)
        self._schemas[schema_id] = rec
        self._pending.append(rec)

    def register_channel(self, channel_id: int, schema_id: int, topic: str,
                         message_encoding: str, metadata: Mapping[str, str] | None = None
                         ) -> None:
        rec = _record(_OP_CHANNEL, struct.pack("<HH", channel_id, schema_id) + _s(topic)
                      + _s(message_encoding) + _map(metadata or {}))
        self._channels[channel_id] = rec
        self._pending.append(rec)
        self._counts[channel_id] = 0
        self._index[channel_id] = []

    def _take_pending(self) -> None:
        """Put the schema and channel records registered since into the chunk."""
        for rec in self._pending:
            self._chunk += rec
        self._pending.clear()

    def add_message(self, channel_id: int, sequence: int, log_time: int, publish_time: int,
                    data: bytes) -> None:
        """Add one message of a registered channel to the chunk in progress."""
        if self._pending:
            self._take_pending()
        chunk = self._chunk
        idx = self._index[channel_id]
        if not idx:
            self._in_chunk.append(channel_id)
        idx += (log_time, len(chunk))
        chunk += _MESSAGE_HEAD.pack(_OP_MESSAGE, 22 + len(data), channel_id, sequence,
                                    log_time, publish_time)
        chunk += data
        if len(chunk) >= self.chunk_size:
            self.flush()

    def channel_adder(self, channel_id: int, first_sequence: int = 0
                      ) -> Callable[[bytes, int, int], None]:
        """``add(data, log_time, publish_time)``: :meth:`add_message` for one registered
        channel, numbering its messages from ``first_sequence`` (the per-message path of a
        run's log: the channel's index, the chunk and the header's struct are bound once)."""
        chunk = self._chunk
        idx = self._index[channel_id]
        in_chunk = self._in_chunk
        pending = self._pending
        take_pending = self._take_pending
        head = _MESSAGE_HEAD.pack
        chunk_size = self.chunk_size
        flush = self.flush
        seq = first_sequence

        def add(data: bytes, log_time: int, publish_time: int) -> None:
            nonlocal seq, chunk, idx
            if pending:
                take_pending()
            if not idx:
                in_chunk.append(channel_id)
            idx += (log_time, len(chunk))
            chunk += head(_OP_MESSAGE, 22 + len(data), channel_id, seq, log_time,
                          publish_time)
            chunk += data
            seq += 1
            if len(chunk) >= chunk_size:
                flush()

        return add

    def message_counts(self) -> dict[int, int]:
        """Messages added so far per channel (written or in the chunk in progress)."""
        return {cid: n + len(self._index[cid]) // 2 for cid, n in self._counts.items()}

    def flush(self) -> None:
        """Write out the chunk in progress (if it holds a message); with ``background``,
        hand it to the writing thread."""
        if not self._in_chunk:
            return
        raw = bytes(self._chunk)
        self._chunk.clear()
        lists = []
        messages = 0
        for cid in self._in_chunk:
            entries = self._index[cid]
            lists.append((cid, entries.copy()))
            self._counts[cid] += len(entries) // 2
            messages += len(entries) // 2
            entries.clear()
        self._in_chunk.clear()
        start = min(min(entries[0::2]) for _, entries in lists)
        end = max(max(entries[0::2]) for _, entries in lists)
        if self._start_time is None or start < self._start_time:
            self._start_time = start
        self._end_time = max(self._end_time, end)
        self._message_count += messages
        if not self.background:
            self._write_chunk(raw, start, end, lists)
            return
        self._raise_error()
        if self._thread is None:
            self._thread = threading.Thread(target=self._writing, name="mcap-chunks",
                                            daemon=True)
            self._thread.start()
        self._jobs.put((raw, start, end, lists))

    def _write_chunk(self, raw: bytes, start: int, end: int,
                     lists: list[tuple[int, list[int]]]) -> None:
        """Compress one chunk and write it with its message indexes (one write)."""
        body = raw if self._compress is None else self._compress(raw)
        chunk_rec = _record(_OP_CHUNK, struct.pack(
            "<QQQI", start, end, len(raw), zlib.crc32(raw))
            + _s(self.compression) + struct.pack("<Q", len(body)) + body)
        chunk_offset = self._pos
        out = bytearray(chunk_rec)
        index_offsets = []
        for cid, entries in lists:
            index_offsets.append((cid, chunk_offset + len(out)))
            n = len(entries)
            out += _record(_OP_MESSAGE_INDEX, struct.pack(f"<HI{n}Q", cid, n * 8, *entries))
        offsets = b"".join(struct.pack("<HQ", c, o) for c, o in index_offsets)
        self._chunk_indexes.append(_record(_OP_CHUNK_INDEX, struct.pack(
            "<QQQQ", start, end, chunk_offset, len(chunk_rec))
            + struct.pack("<I", len(offsets)) + offsets
            + struct.pack("<Q", len(out) - len(chunk_rec)) + _s(self.compression)
            + struct.pack("<QQ", len(body), len(raw))))
        self._write(out)

    def _writing(self) -> None:
        """The writing thread: chunks in order until the ``None`` that ends it."""
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                if self._error is None:
                    self._write_chunk(*job)
            except BaseException as e:  # noqa: BLE001 - raised in the caller's thread
                self._error = e
            finally:
                self._jobs.task_done()

    def _raise_error(self) -> None:
        """Raise what went wrong in the writing thread (again at every later call: the
        chunks after it are not written)."""
        if self._error is not None:
            raise self._error

    def drain(self) -> None:
        """Wait until every chunk handed to the writing thread is written (and raise what
        went wrong there, if anything)."""
        if self._thread is not None:
            self._jobs.join()
        self._raise_error()

    def stop(self) -> None:
        """Write what is queued and end the writing thread (idempotent)."""
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join()
            self._thread = None
        self._raise_error()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record, written at once (outside the chunks)."""
        self.drain()
        rec = _record(_OP_METADATA, _s(name) + _map(data))
        self._metadata_indexes.append(_record(_OP_METADATA_INDEX, struct.pack(
            "<QQ", self._pos, len(rec)) + _s(name)))
        self._write(rec)

    def finish(self) -> None:
        """Write the last chunk, the data end, the summary and the footer."""
        try:
            self.flush()
        finally:
            self.stop()
        if self._pending:  # registered but never used: still in the data section
            for rec in self._pending:
                self._write(rec)
            self._pending.clear()
        self._write(_record(_OP_DATA_END, struct.pack("<I", 0)))
        summary_start = self._pos
        groups: list[tuple[int, bytes]] = [
            (_OP_SCHEMA, b"".join(self._schemas.values())),
            (_OP_CHANNEL, b"".join(self._channels.values())),
            (_OP_STATISTICS, self._statistics()),
            (_OP_CHUNK_INDEX, b"".join(self._chunk_indexes)),
            (_OP_METADATA_INDEX, b"".join(self._metadata_indexes)),
        ]
        summary = bytearray()
        offsets = bytearray()
        for op, data in groups:
            if data:
                offsets += _record(_OP_SUMMARY_OFFSET, struct.pack(
                    "<BQQ", op, summary_start + len(summary), len(data)))
                summary += data
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        footer_head = struct.pack("<BQQQ", _OP_FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write(summary + footer_head + struct.pack("<I", crc) + _MAGIC)

    def _statistics(self) -> bytes:
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in self._counts.items())
        return _record(_OP_STATISTICS, struct.pack(
            "<QHIIIIQQ", self._message_count, len(self._schemas), len(self._channels), 0,
            len(self._metadata_indexes), len(self._chunk_indexes), self._start_time or 0,
            self._end_time) + struct.pack("<I", len(counts)) + counts)


class McapLog:
    """An MCAP log being written: channels and schemas are registered on first use.

    Parameters
    ----------
    path : the file (created or replaced)
    chunk_size : uncompressed bytes per chunk
    compression : "zstd" or "none"
    background : finished chunks are compressed and written by a thread (see
        :class:`McapWriter`); :meth:`close` waits for them
    """

    def __init__(self, path: str | Path, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "zstd", background: bool = True) -> None:
        import flatfloor

        self.path = Path(path)
        try:
            # unbuffered: each finished chunk reaches the OS at once
            self._file = open(self.path, "wb", buffering=0)  # noqa: SIM115
        except OSError as e:
            raise LogError(f"{self.path}: cannot write the log ({e.strerror or e})") from None
        self._writer = McapWriter(self._file, chunk_size,
                                  "" if compression == "none" else compression,
                                  PROFILE, f"flatfloor {flatfloor.__version__}",
                                  background=background)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._channel_schema: dict[int, int] = {}
        self._adders: dict[str, Callable[[bytes, int, int], None]] = {}
        self._last_flush = time.monotonic()
        self.closed = False

    def channel(self, topic: str, type_name: str) -> int:
        """The channel id of a topic (registered, with its schema, on first use)."""
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(type_name)
            if sid is None:
                sid = len(self._schemas) + 1
                self._writer.register_schema(sid, type_name, rt.SCHEMA_ENCODING,
                                             rt.schema_text(type_name).encode())
                self._schemas[type_name] = sid
            cid = len(self._channels) + 1
            self._writer.register_channel(cid, sid, topic, rt.MESSAGE_ENCODING)
            self._channels[topic] = cid
            self._channel_schema[cid] = sid
            self._adders[topic] = self._writer.channel_adder(cid)
        return cid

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
        counts = self._writer.message_counts()
        out = {}
        for topic, cid in sorted(self._channels.items()):
            out[topic] = (types[self._channel_schema[cid]], counts[cid])
        return out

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
    stamp falls on the sampling period (the controller's), every motion-capture sample, the
    truth's ``/tf``, the planned path once, and the plant's actuator statistics
    (``/plant/stats``, from a node named ``plant`` that has ``stats``) at every sample.

    A sink that has ``writer(topic, type_name)`` (an :class:`McapLog`) is written through
    the function it returns for each topic, without the look-ups of ``write`` per message.

    Parameters
    ----------
    sinks : where the encoded messages go (an :class:`McapLog`, a live view)
    sample_period_ns : the sampling period [ns] (the controller's)
    every_sample : topics logged at every new message, whatever its stamp
    on_sample : called with the sample time [ns] after each sample is logged (pacing,
        progress)
    """

    def __init__(
        self,
        sinks: Iterable[Sink],
        sample_period_ns: int,
        every_sample: Iterable[str] = ("/mocap/pose",),
        on_sample: Callable[[int], None] | None = None,
    ) -> None:
        self.sinks = list(sinks)
        self.period = int(sample_period_ns)
        self.every_sample = frozenset(every_sample)
        self.on_sample = on_sample
        self._flushes = [f for f in (getattr(s, "maybe_flush", None) for s in self.sinks) if f]
        self._handlers: dict[str, _Handler] = {}
        self._emits: dict[str, Emit] = {}
        self._stats_node: Any = None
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
        try:
            h = _Handler(rt.ros_type(type(msg)), rt.encoder_for(type(msg)),
                         topic in self.every_sample)
        except KeyError:
            h = _Handler("", None, False)
            self.skipped_topics.add(topic)
        if topic == "/truth/state" and isinstance(msg, PlatformState):
            h.view = self._tf_view()
        elif topic == "/planner/trajectory":
            h.view = lambda m, lt: self._emit(PATH_TOPIC, "nav_msgs/Path",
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
                emit = self._emitter(TF_TOPIC, "tf2_msgs/TFMessage")
            emit(tf_message(m), m.stamp_ns, m.stamp_ns)

        return view

    def __call__(self, t_ns: int, executor: Executor) -> None:
        if self._executor is None:
            self._executor = executor
            for node in executor.nodes:
                if node.name == "plant" and hasattr(node, "stats"):
                    self._stats_node = node
        period = self.period
        handlers = self._handlers
        for topic, msg in executor.topics.items():
            if msg is None:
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
            self._log_stats(executor.t_ns)
        if sample:
            if self.on_sample is not None:
                self.on_sample(t_ns)
            for flush in self._flushes:
                flush()

    def _log_stats(self, stamp: int) -> None:
        node = self._stats_node
        if node is None:
            return
        st = node.stats
        if (st.impulse_Ns, st.valve_open_s, st.wheel_saturated_s) == self._last_stats:
            return  # (every sample: compared before the floats are made)
        values = (float(st.impulse_Ns), float(st.valve_open_s), float(st.wheel_saturated_s))
        if values == self._last_stats:
            return
        self._last_stats = values
        msg = rt.PlantStats(stamp, *values)
        self._emit(STATS_TOPIC, "flatfloor_msgs/PlantStats", rt.encode(msg), stamp, stamp)

    def finish(self) -> None:
        """Log the plant's final statistics (after the last tick)."""
        if self._executor is not None:
            self._log_stats(self._executor.t_ns)

    def log_reference(self, result: SimResult, topic: str = "/controller/reference") -> None:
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
    import yaml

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
        return json.loads(text) if text else None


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
    from mcap.exceptions import McapError
    from mcap.records import Channel, Footer, Metadata, Schema
    from mcap.records import Message as McapMessage
    from mcap.stream_reader import StreamReader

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
                    type_name = rt._normalise_type(schemas.get(rec.schema_id, ""))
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
    import struct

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

