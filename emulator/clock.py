"""Clocks: when the next control cycle may start.

The cell is a discrete-time controller; it never reads the wall clock itself. A clock decides
when cycle ``n`` may begin: ``RealTimeClock`` at wall time ``start + n * period``, ``VirtualClock``
as soon as it has been granted cycles (lockstep, or free-running as fast as the CPU allows).
All three answer ``wait_for_cycle(n, stop)`` and ``elapsed()``. The wall clock they read (``now``,
and ``sleep`` for the real-time one) is a parameter, so a test can drive them on its own time.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable


class RealTimeClock:
    """Cycles on the wall-clock grid. A late cycle runs at once; after a long stall (debugger,
    suspended VM) the grid is re-anchored instead of bursting hundreds of cycles."""

    resync_after = 0.25  # s behind the grid before re-anchoring
    spin = 150e-6  # s before the deadline spent spinning instead of sleeping

    def __init__(self, period: float, now: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.period = period
        self._now = now
        self._sleep = sleep
        self._start: float | None = None
        self.late_cycles = 0  # cycles that started after their deadline
        self.resyncs = 0
        self.lateness: collections.deque[float] = collections.deque(maxlen=100_000)  # s, per cycle

    def wait_for_cycle(self, n: int, stop: threading.Event | None = None) -> bool:
        """Block until cycle ``n`` may start. False if ``stop`` was set meanwhile."""
        now = self._now()
        if self._start is None:
            self._start = now - n * self.period
        deadline = self._start + n * self.period
        late = now - deadline
        if late > self.resync_after:
            self._start = now - n * self.period
            self.resyncs += 1
            return True
        if late > 0:
            self.late_cycles += 1
            self.lateness.append(late)
            return True
        while True:
            now = self._now()
            remaining = deadline - now
            if remaining <= 0:
                self.lateness.append(now - deadline)
                return True
            if stop is not None and stop.is_set():
                return False
            if remaining > self.spin:
                # Sleep in slices so a stop request is noticed; wake a little early, because
                # the kernel's timer slack and scheduling overshoot a sleep by ~50-100 us.
                self._sleep(min(remaining - self.spin, 0.05))

    def elapsed(self) -> float:
        return 0.0 if self._start is None else self._now() - self._start


class VirtualClock:
    """Cycles only when granted: ``grant(k)`` lets k more cycles run. ``free_run`` grants all."""

    def __init__(self, period: float, free_run: bool = False) -> None:
        self.period = period
        self.free_run = free_run
        self._granted = 0
        self._cond = threading.Condition()

    def grant(self, cycles: int) -> None:
        with self._cond:
            self._granted += cycles
            self._cond.notify_all()

    def wait_for_cycle(self, n: int, stop: threading.Event | None = None) -> bool:
        if self.free_run:
            return not (stop is not None and stop.is_set())
        with self._cond:
            while self._granted <= 0:
                if stop is not None and stop.is_set():
                    return False
                self._cond.wait(0.05)
            self._granted -= 1
            return True

    def elapsed(self) -> float:
        return 0.0


class LockstepClock:
    """Virtual time paced by the clients: cycle n+1 starts as soon as every lockstep client has
    answered cycle n's state (``ready()``), pumping the network meanwhile (``pump(timeout)``).
    A client that stays silent for ``stall_timeout`` of wall time is given up on for that cycle
    (counted in ``stalls``), so a crashed controller cannot freeze the cell."""

    stall_timeout = 2.0

    def __init__(self, period: float, ready: Callable[[], bool], pump: Callable[[float], None],
                 now: Callable[[], float] = time.perf_counter) -> None:
        self.period = period
        self.ready = ready
        self.pump = pump
        self._now = now
        self.stalls = 0

    def wait_for_cycle(self, n: int, stop: threading.Event | None = None) -> bool:
        deadline = None
        while not self.ready():
            if stop is not None and stop.is_set():
                return False
            now = self._now()
            if deadline is None:
                deadline = now + self.stall_timeout
            elif now > deadline:
                self.stalls += 1
                return True
            self.pump(0.001)
        return not (stop is not None and stop.is_set())

    def elapsed(self) -> float:
        return 0.0
