"""A trial's clock: nanoseconds since the epoch, never going backwards.

Before and after execution, events take the wall time. During execution the
simulator runs slower or faster than real time, so robot states and filmed
frames take the execution's start plus the simulated time, which is when they
would have happened on a real robot. Every reading is at least the last one,
so a recording's messages are always in log-time order.
"""

from __future__ import annotations

import time


class TrialClock:
    def __init__(self) -> None:
        self._last = time.time_ns()
        self._execution_start_ns = self._last
        self._sim_start_ns = 0

    def now(self) -> int:
        """Wall time, or the last reading if that is later."""
        self._last = max(self._last, time.time_ns())
        return self._last

    def start_execution(self, sim_time_ns: int) -> None:
        """Execution starts now, at the simulator's `sim_time_ns`."""
        self._execution_start_ns, self._sim_start_ns = self.now(), sim_time_ns

    def at_sim(self, sim_time_ns: int) -> int:
        """The trial time of simulator time `sim_time_ns` (after `start_execution`)."""
        t = self._execution_start_ns + sim_time_ns - self._sim_start_ns
        self._last = max(self._last, t)
        return self._last
