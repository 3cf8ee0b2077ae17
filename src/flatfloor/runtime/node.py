"""Nodes, the lock-step executor and the node conformance check.

A :class:`Node` declares its period (integer nanoseconds), its typed input and output ports,
and implements ``reset`` and ``step``. It never reads a global or another node: the executor
wires each port to a named topic (``Executor.add(node, remap=...)``) and hands the node the
latest message on each of its input topics.

The :class:`Executor` runs all nodes in lock-step on an integer-nanosecond clock. At each tick
``t`` every node whose period divides ``t`` steps, in the order the nodes were added; a node
sees what nodes added before it published in the same tick, and the previous value otherwise.
The plant is added last: its ``step(t)`` advances the truth from ``t`` to ``t + period`` with
the commands of tick ``t`` and publishes the state at ``t + period``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from flatfloor.errors import FlatfloorError
from flatfloor.interrupts import interrupt_in
from flatfloor.messages import topics
from flatfloor.messages.types import Message, NodeEvents

NS_PER_S = 1_000_000_000
MIN_TICK_NS = 1_000
"""The executor refuses periods whose common tick is finer than this [ns]."""


def seconds_to_ns(seconds: float) -> int:
    """Seconds to integer nanoseconds (rounded to the nearest)."""
    return int(round(seconds * NS_PER_S))


def period_from_rate(rate_hz: float) -> int:
    """Period [ns] of a rate [Hz]; the rate must give a whole number of nanoseconds."""
    period = seconds_to_ns(1.0 / rate_hz)
    if period <= 0:
        raise ValueError(f"rate {rate_hz} Hz is too high")
    return period


@dataclass(frozen=True)
class Port:
    """A typed port; ``topic`` is the default topic the executor wires it to. An
    ``optional`` input may have no publisher (the node then always sees None)."""

    topic: str
    type: type[Message]
    optional: bool = False


class Node:
    """Base of every node.

    Subclasses set ``name``, ``period_ns``, ``inputs`` and ``outputs`` (port name → Port) and
    implement :meth:`reset` and :meth:`step`.
    """

    name: str = "node"
    period_ns: int = NS_PER_S
    inputs: Mapping[str, Port] = {}
    outputs: Mapping[str, Port] = {}

    def reset(self, t_ns: int) -> dict[str, Message]:
        """Return to the initial state at time ``t_ns``; return the initial outputs (may be
        empty)."""
        return {}

    def step(self, t_ns: int, inputs: Mapping[str, Message | None]) -> dict[str, Message]:
        """Advance one period at time ``t_ns`` given the latest message on each input port
        (None if nothing was published yet); return the messages to publish by port name."""
        raise NotImplementedError


class EventSource:
    """A mix-in for a node that reports what happened (a fault, a saturation, a rejected
    measurement): :meth:`report` it during a step and merge :meth:`take_events` into the
    step's outputs; the node then publishes a :class:`NodeEvents` on its ``events`` port
    (``/NAME/events``, see :meth:`events_port`) at each step that had any. ``events`` keeps
    every entry since the last :meth:`reset_events`."""

    name: str

    @staticmethod
    def events_port(name: str) -> Port:
        """The ``events`` output port of a node called ``name``."""
        return Port(topics.events_of(name), NodeEvents)

    def reset_events(self) -> None:
        """Forget every event (call it from the node's ``reset``)."""
        self.events: list[dict[str, object]] = []
        self._pending: list[dict[str, object]] = []

    def report(self, t_ns: int, what: str) -> None:
        """Report that ``what`` happened at ``t_ns`` [ns] (one line)."""
        entry: dict[str, object] = {"t": t_ns / NS_PER_S, "source": self.name, "event": what}
        self.events.append(entry)
        self._pending.append(entry)

    def take_events(self, t_ns: int) -> dict[str, Message]:
        """The ``events`` output of a step at ``t_ns``: the events reported since the last
        one, or nothing."""
        if not self._pending:
            return {}
        pending, self._pending = self._pending, []
        return {"events": NodeEvents(t_ns, self.name, tuple(float(e["t"]) for e in pending),  # type: ignore[arg-type]
                                     tuple(str(e["event"]) for e in pending))}


class WiringError(ValueError):
    """Nodes whose ports do not fit together."""


class Executor:
    """Lock-step, multi-rate, single-process executor on an integer-nanosecond clock."""

    def __init__(self) -> None:
        self._nodes: list[Node] = []
        self._in: list[list[tuple[str, str]]] = []  # per node: (port, topic)
        self._out: list[dict[str, str]] = []  # per node: port -> topic
        self.topics: dict[str, Message | None] = {}
        self._types: dict[str, type[Message]] = {}
        self.t_ns = 0
        self.base_period_ns = 0
        # per node, fixed at reset: (step, period, inputs as (port, topic), port → topic, name)
        self._plan: list[tuple[Callable[..., Mapping[str, Message]], int,
                               tuple[tuple[str, str], ...], dict[str, str], str]] = []

    @property
    def nodes(self) -> list[Node]:
        return list(self._nodes)

    def add(self, node: Node, remap: Mapping[str, str] | None = None) -> Node:
        """Add a node; ``remap`` maps its port names to topics other than their defaults."""
        remap = dict(remap or {})
        unknown = set(remap) - set(node.inputs) - set(node.outputs)
        if unknown:
            raise WiringError(f"{node.name}: no port named {sorted(unknown)[0]!r}")
        if any(n.name == node.name for n in self._nodes):
            raise WiringError(f"two nodes are named {node.name!r}")
        ins = [(p, remap.get(p, port.topic)) for p, port in node.inputs.items()]
        outs = {p: remap.get(p, port.topic) for p, port in node.outputs.items()}
        for p, topic in [*ins, *outs.items()]:
            port = node.inputs.get(p) or node.outputs[p]
            known = self._types.get(topic)
            if known is not None and known is not port.type:
                raise WiringError(
                    f"{node.name}.{p}: topic {topic} carries {known.__name__}, "
                    f"the port expects {port.type.__name__}"
                )
            self._types[topic] = port.type
        for topic in outs.values():
            if any(topic in o.values() for o in self._out):
                raise WiringError(f"{node.name}: topic {topic} already has a publisher")
        self._nodes.append(node)
        self._in.append(ins)
        self._out.append(outs)
        return node

    def reset(self, t0_ns: int = 0) -> None:
        """Check that every input has a publisher, then reset every node at ``t0_ns``."""
        published = {t for o in self._out for t in o.values()}
        for node, ins in zip(self._nodes, self._in, strict=True):
            for port, topic in ins:
                if topic not in published and not node.inputs[port].optional:
                    raise WiringError(f"{node.name}.{port}: nobody publishes {topic}")
            if not isinstance(node.period_ns, int) or node.period_ns <= 0:
                raise WiringError(f"{node.name}: period_ns must be a positive integer")
        self.base_period_ns = math.gcd(*(n.period_ns for n in self._nodes))
        if self.base_period_ns < MIN_TICK_NS:
            periods = ", ".join(f"{n.name} {n.period_ns} ns" for n in self._nodes)
            raise WiringError(f"the node periods ({periods}) share no tick of 1 µs or more")
        self.topics = {t: None for t in self._types}
        self.t_ns = t0_ns
        self._plan = [(node.step, node.period_ns, tuple(ins), outs, node.name)
                      for node, ins, outs in zip(self._nodes, self._in, self._out, strict=True)]
        for node, outs in zip(self._nodes, self._out, strict=True):
            self._publish(outs, node.reset(t0_ns))

    def _publish(self, outs: dict[str, str], msgs: Mapping[str, Message]) -> None:
        for port, msg in msgs.items():
            self.topics[outs[port]] = msg

    def step(self) -> None:
        """Run one base tick at the current time, then advance the clock.

        The nodes' ``step`` methods and periods are those they had at :meth:`reset`.

        Raises
        ------
        NodeError : a node's ``step`` raised (other than a :class:`FlatfloorError`, a bad
            input, which passes as it is); the clock stays at the tick that failed."""
        t = self.t_ns
        topics = self.topics
        for step, period, ins, outs, name in self._plan:
            if t % period:
                continue
            inputs: dict[str, Message | None] = {}
            for port, topic in ins:
                inputs[port] = topics[topic]
            try:
                msgs = step(t, inputs)
            except FlatfloorError:
                raise
            except Exception as e:
                interrupt = interrupt_in(e)
                if interrupt is not None:  # Ctrl-C or SIGTERM met inside compiled code
                    raise interrupt from None
                raise NodeError(name, t, e) from e
            if msgs:
                for port, msg in msgs.items():
                    topics[outs[port]] = msg
        self.t_ns = t + self.base_period_ns

    def run(
        self,
        until_ns: int,
        on_tick: Callable[[int], None] | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> None:
        """Step until the clock reaches ``until_ns`` (exclusive), or until ``stop()`` is true
        after a tick."""
        step = self.step
        while self.t_ns < until_ns:
            step()
            if on_tick is not None:
                on_tick(self.t_ns)
            if stop is not None and stop():
                break


# ----------------------------------------------------------------------------- check_node


class NodeError(RuntimeError):
    """A node's ``step`` raised at a tick: ``node`` (its name), ``t_ns`` [ns] and the
    exception, in one line."""

    def __init__(self, node: str, t_ns: int, error: BaseException) -> None:
        why = " ".join(str(error).split()) or type(error).__name__
        super().__init__(f"{node} failed at t = {t_ns / 1e9:.3f} s: {why}")
        self.node = node
        self.t_ns = t_ns


class NodeCheckError(AssertionError):
    """A node that does not follow the node contract."""


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, Message) and isinstance(b, Message):
        if type(a) is not type(b):
            return False
        return all(
            _same(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__  # type: ignore[attr-defined]
        )
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return bool(np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def check_node(
    node: Node, inputs: Mapping[str, Message | None] | None = None, steps: int = 3
) -> None:
    """Check that ``node`` follows the node contract; raise :class:`NodeCheckError` if not.

    Checks: a name; a positive integer period; ports that are :class:`Port` with a
    :class:`Message` type; ``reset`` and ``step`` publish only declared ports with messages of
    the declared type; ``step`` accepts missing inputs (None) when ``inputs`` is None; and the
    node is deterministic: after a second ``reset`` the same inputs give the same outputs.
    """

    def fail(why: str) -> None:
        raise NodeCheckError(f"{type(node).__name__} {getattr(node, 'name', '?')!r}: {why}")

    if not isinstance(getattr(node, "name", None), str) or not node.name:
        fail("has no name")
    if not isinstance(node.period_ns, int) or isinstance(node.period_ns, bool) or (
        node.period_ns <= 0
    ):
        fail(f"period_ns must be a positive int, got {node.period_ns!r}")
    for kind, ports in (("input", node.inputs), ("output", node.outputs)):
        for name, port in ports.items():
            if not isinstance(port, Port) or not (
                isinstance(port.type, type) and issubclass(port.type, Message)
            ):
                fail(f"{kind} {name!r} is not a Port of a Message type")
    given = dict(inputs) if inputs is not None else {}
    extra = set(given) - set(node.inputs)
    if extra:
        fail(f"test inputs name unknown ports {sorted(extra)}")
    feed: dict[str, Message | None] = {p: given.get(p) for p in node.inputs}

    def check_out(msgs: Any, where: str) -> dict[str, Message]:
        if not isinstance(msgs, dict):
            fail(f"{where} must return a dict of port name → message, got {type(msgs).__name__}")
        for port, msg in msgs.items():
            if port not in node.outputs:
                fail(f"{where} published on undeclared port {port!r}")
            if not isinstance(msg, node.outputs[port].type):
                fail(
                    f"{where} published {type(msg).__name__} on {port!r}, "
                    f"declared {node.outputs[port].type.__name__}"
                )
        return msgs

    def rollout() -> list[dict[str, Message]]:
        seq = [check_out(node.reset(0), "reset")]
        for k in range(steps):
            t = k * node.period_ns
            seq.append(check_out(node.step(t, feed), f"step(t={t})"))
        return seq

    first = rollout()
    second = rollout()
    for k, (a, b) in enumerate(zip(first, second, strict=True)):
        if a.keys() != b.keys() or not all(_same(a[p], b[p]) for p in a):
            fail(f"not deterministic: output {k} differs after reset")
