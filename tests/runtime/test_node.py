"""The lock-step executor and the node contract."""

from collections.abc import Mapping

import numpy as np
import pytest

from flatfloor.errors import Terminated
from flatfloor.interrupts import interrupt_in
from flatfloor.messages.types import Message, PlatformState, WheelCommand
from flatfloor.runtime.node import (
    Executor,
    Node,
    NodeCheckError,
    NodeError,
    Port,
    WiringError,
    check_node,
    period_from_rate,
)


class Counter(Node):
    """Publishes how many times it stepped, and records the time it saw each input."""

    outputs = {"out": Port("/count", WheelCommand)}

    def __init__(self, name: str, period_ns: int, topic_in: str | None = None):
        self.name = name
        self.period_ns = period_ns
        self.inputs = {"inp": Port(topic_in, WheelCommand)} if topic_in else {}
        self.outputs = {"out": Port(f"/{name}", WheelCommand)}
        self.seen: list[tuple[int, float | None]] = []

    def reset(self, t_ns):
        self.n = 0
        self.seen.clear()
        return {}

    def step(self, t_ns, inputs: Mapping[str, Message | None]):
        m = inputs.get("inp")
        self.seen.append((t_ns, None if m is None else m.torque))
        self.n += 1
        return {"out": WheelCommand(t_ns, float(self.n))}


def test_multi_rate_lock_step_on_integer_clock():
    fast = Counter("fast", period_from_rate(100.0))
    slow = Counter("slow", period_from_rate(25.0), topic_in="/fast")
    ex = Executor()
    ex.add(fast)
    ex.add(slow)
    ex.reset()
    assert ex.base_period_ns == 10_000_000
    ex.run(1_000_000_000)
    assert fast.n == 100
    assert slow.n == 25
    # slow sees, at its tick t, the count fast published at the same tick (added before it)
    for t, v in slow.seen[1:]:
        assert v == pytest.approx(t // fast.period_ns + 1)


def test_periods_without_a_common_tick_are_refused():
    ex = Executor()
    ex.add(Counter("a", 1_000_003))
    ex.add(Counter("b", 1_000_000))
    with pytest.raises(WiringError, match="share no tick"):
        ex.reset()


def test_wiring_errors():
    ex = Executor()
    ex.add(Counter("a", 10_000, topic_in="/nobody"))
    with pytest.raises(WiringError, match="a.inp: nobody publishes /nobody"):
        ex.reset()
    ex = Executor()
    ex.add(Counter("a", 10))
    with pytest.raises(WiringError, match="two nodes"):
        ex.add(Counter("a", 10))

    class StateIn(Node):
        name = "s"
        inputs = {"x": Port("/a", PlatformState)}

    with pytest.raises(WiringError, match="carries WheelCommand"):
        ex.add(StateIn())


def test_remap_connects_ports_to_other_topics():
    ex = Executor()
    src = ex.add(Counter("src", 5000))
    dst = ex.add(Counter("dst", 5000, topic_in="/elsewhere"), remap={"inp": "/src"})
    ex.reset()
    ex.run(20000)
    assert src.n == 4 and dst.seen[-1][1] == 4.0


def test_check_node_accepts_a_good_node_and_rejects_bad_ones():
    check_node(Counter("ok", 10))

    class Undeclared(Counter):
        def step(self, t_ns, inputs):
            return {"other": WheelCommand(t_ns, 0.0)}

    with pytest.raises(NodeCheckError, match="undeclared port"):
        check_node(Undeclared("u", 10))

    class WrongType(Counter):
        def step(self, t_ns, inputs):
            return {"out": PlatformState(t_ns, np.zeros(7))}

    with pytest.raises(NodeCheckError, match="declared WheelCommand"):
        check_node(WrongType("w", 10))

    class NotDeterministic(Counter):
        calls = 0

        def step(self, t_ns, inputs):
            NotDeterministic.calls += 1
            return {"out": WheelCommand(t_ns, float(NotDeterministic.calls))}

    with pytest.raises(NodeCheckError, match="not deterministic"):
        check_node(NotDeterministic("n", 10))

    with pytest.raises(NodeCheckError, match="period_ns"):
        check_node(Counter("p", 0))


class Interrupted(Counter):
    """Steps once, then fails as a compiled function does when a signal's handler raised
    while it ran: a SystemError whose cause is the handler's exception."""

    def __init__(self, name, period_ns, interrupt):
        super().__init__(name, period_ns)
        self.interrupt = interrupt

    def step(self, t_ns, inputs):
        if self.n:
            try:
                raise self.interrupt
            except BaseException as e:
                raise SystemError("<compiled> returned a result with an exception set") from e
        return super().step(t_ns, inputs)


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt(), Terminated()])
def test_a_signal_met_inside_compiled_code_is_the_signal_not_a_node_fault(interrupt):
    ex = Executor()
    ex.add(Interrupted("n", period_from_rate(10.0), interrupt))
    ex.reset()
    ex.step()
    with pytest.raises(type(interrupt)):
        ex.step()
    # any other failure of a step is the node's fault, named
    assert interrupt_in(ValueError("x")) is None
    with pytest.raises(NodeError, match="n"):
        bad = Executor()
        bad.add(Interrupted("n", period_from_rate(10.0), ValueError("not a signal")))
        bad.reset()
        bad.step()
        bad.step()
