"""Live view: stream a run to Foxglove through foxglove-sdk's WebSocket server.

``flatfloor run SCENARIO --live`` serves the run's topics (the same CDR messages and
``ros2msg`` schemas as ``log.mcap``) on ``ws://127.0.0.1:PORT``, paced to run at
``speed`` × real time, and broadcasts the simulation time. In Foxglove: *Open connection* →
*Foxglove WebSocket* → ``ws://127.0.0.1:8765``, then *Import layout*
``configs/foxglove_layout.json``.

The server binds the loopback address only. It needs the optional extra ``live``
(``pip install 'flatfloor[live]'``, the ``foxglove-sdk`` package).
"""

from __future__ import annotations

import time
from typing import Any

from flatfloor.errors import FlatfloorError
from flatfloor.messages import ros as rt
from flatfloor.messages.registry import MESSAGES

LOOPBACK = "127.0.0.1"
DEFAULT_PORT = 8765


class LiveViewError(FlatfloorError):
    """The live view cannot start (extra not installed, port taken)."""


def foxglove_available() -> bool:
    """True if the ``live`` extra (foxglove-sdk) is installed."""
    try:
        import foxglove  # noqa: F401 - the optional extra 'live', looked for only
    except ImportError:
        return False
    return True


class LiveView:
    """A Foxglove WebSocket server on 127.0.0.1 that the run's messages are streamed to.

    A :class:`~flatfloor.io.mcap_log.Sink`: :meth:`write` takes the encoded messages;
    :meth:`pace` holds the run to ``speed`` × real time and broadcasts the time.

    Parameters
    ----------
    port : TCP port on 127.0.0.1 (0: any free port; see :attr:`port`)
    speed : simulated seconds per wall-clock second (0 or less: as fast as possible)
    name : the server name Foxglove shows
    """

    def __init__(self, port: int = DEFAULT_PORT, speed: float = 1.0,
                 name: str = "flatfloor") -> None:
        try:
            import foxglove  # the optional extra 'live': only when a live view starts
            from foxglove import Capability  # the same optional extra
        except ImportError:
            raise LiveViewError(
                "--live needs the optional extra 'live': pip install 'flatfloor[live]'"
            ) from None
        self._foxglove = foxglove
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=name, host=LOOPBACK, port=port, capabilities=[Capability.Time],
                context=self.context,
            )
        except Exception as e:  # the SDK raises its own error types
            raise LiveViewError(f"--live: cannot serve on {LOOPBACK}:{port} ({e})") from None
        self.speed = float(speed)
        self._channels: dict[str, Any] = {}
        self._wall0: float | None = None
        self._t0 = 0

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self.server.port)

    @property
    def url(self) -> str:
        return f"ws://{LOOPBACK}:{self.port}"

    def advertise(self, topic: str, type_name: str) -> None:
        """Offer a topic to clients before its first message (idempotent)."""
        if topic not in self._channels:
            fg = self._foxglove
            schema = fg.Schema(name=type_name, encoding=rt.SCHEMA_ENCODING,
                               data=rt.schema_text(type_name).encode())
            self._channels[topic] = fg.Channel(
                topic, schema=schema, message_encoding=rt.MESSAGE_ENCODING,
                context=self.context)

    def advertise_all(self) -> None:
        """Offer every topic a run logs (each message's default topic, and the views ``/tf``
        and ``/planner/path``), so that a client sees them all from the start."""
        for spec in MESSAGES.values():
            self.advertise(spec.topic, spec.ros_type)
        for topic, type_name in rt.VIEWS.items():
            self.advertise(topic, type_name)

    def write(self, topic: str, type_name: str, data: bytes, log_time_ns: int,
              publish_time_ns: int) -> None:
        """Send one encoded message to the connected clients (a channel per topic)."""
        ch = self._channels.get(topic)
        if ch is None:
            self.advertise(topic, type_name)
            ch = self._channels[topic]
        ch.log(data, log_time=log_time_ns)

    def pace(self, t_ns: int) -> None:
        """Broadcast the time ``t_ns`` and wait until it is due at ``speed`` × real time."""
        self.server.broadcast_time(int(t_ns))
        if self.speed <= 0:
            return
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0, self._t0 = now, t_ns
            return
        due = self._wall0 + (t_ns - self._t0) / 1e9 / self.speed
        if due > now:
            time.sleep(due - now)

    def close(self) -> None:
        """Stop the server."""
        for ch in self._channels.values():
            ch.close()
        self._channels.clear()
        self.server.stop()
