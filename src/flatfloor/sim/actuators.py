"""Thruster valves of the truth plant: opening/closing delay, failed and stuck-open valves."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray


class ValveBank:
    """The n solenoid valves.

    A valve commanded open opens ``delay_open_ns`` later; commanded closed, it closes
    ``delay_close_ns`` later. A failed valve never opens; a stuck-open valve never closes.

    Parameters
    ----------
    n : number of valves
    delay_open_ns, delay_close_ns : valve delays [ns]
    failed, stuck_open : indices of failed and stuck-open valves
    """

    def __init__(
        self,
        n: int,
        delay_open_ns: int = 0,
        delay_close_ns: int = 0,
        failed: Iterable[int] = (),
        stuck_open: Iterable[int] = (),
    ) -> None:
        self.n = n
        self.delay_open_ns = int(delay_open_ns)
        self.delay_close_ns = int(delay_close_ns)
        self._failed0 = np.zeros(n, dtype=bool)
        self._failed0[list(failed)] = True
        self._stuck0 = np.zeros(n, dtype=bool)
        self._stuck0[list(stuck_open)] = True
        self.reset()

    def reset(self) -> None:
        """All valves closed, nothing pending, only the faults given at construction."""
        self.failed = self._failed0.copy()
        self.stuck_open = self._stuck0.copy()
        self._commanded = np.zeros(self.n, dtype=bool)
        self._open = np.zeros(self.n, dtype=bool)
        self._events: list[tuple[int, int, bool]] = []  # (time_ns, valve, open)
        self._commanded_bytes = self._commanded.tobytes()
        # the profile while nothing changes: (its key, the profile); _steady_now is it while
        # no valve has changed state nor a fault been set since it was made
        self._steady: tuple[tuple[int, bytes], NDArray[np.bool_]] | None = None
        self._steady_now: tuple[int, NDArray[np.bool_]] | None = None

    def set_fault(self, valve: int, fault: str) -> None:
        """From now on valve ``valve`` is "failed" (never opens), "stuck_open" (never closes)
        or "recovered" (works again)."""
        self.failed[valve] = fault == "failed"
        self.stuck_open[valve] = fault == "stuck_open"
        self._steady_now = None

    def open_profile(
        self, t_ns: int, command: NDArray[np.bool_], steps: int, dt_ns: int
    ) -> NDArray[np.bool_]:
        """Apply ``command`` at ``t_ns``; return which valves are open in each of the next
        ``steps`` physics steps of ``dt_ns``, shape (steps, n).

        A valve that changes state at time τ is in its new state for every step starting at or
        after τ.
        """
        command = np.asarray(command, dtype=bool)
        if not self._events and command.tobytes() == self._commanded_bytes:
            # nothing changes during the period: the same (cached, read-only) profile
            now = self._steady_now
            if now is not None and now[0] == steps:
                return now[1]
            steady = self._open & ~self.failed | self.stuck_open
            key = (steps, steady.tobytes())
            if self._steady is None or self._steady[0] != key:
                self._steady = (key, np.broadcast_to(steady, (steps, self.n)))
            self._steady_now = (steps, self._steady[1])
            return self._steady[1]
        self._steady_now = None
        changed = np.flatnonzero(command != self._commanded)
        for i in changed:
            on = bool(command[i])
            delay = self.delay_open_ns if on else self.delay_close_ns
            self._events.append((t_ns + delay, int(i), on))
        self._commanded = command.copy()
        self._commanded_bytes = self._commanded.tobytes()
        if changed.size:
            self._events.sort()
        profile = np.empty((steps, self.n), dtype=bool)
        profile[:] = self._open
        end = t_ns + steps * dt_ns
        while self._events and self._events[0][0] < end:
            te, i, on = self._events.pop(0)
            k = max(0, -((t_ns - te) // dt_ns))  # first step starting at or after te
            profile[k:, i] = on
            self._open[i] = on
        profile[:, self.failed] = False
        profile[:, self.stuck_open] = True
        return profile
