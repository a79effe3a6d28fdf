"""The controller's clock: when the next control cycle is, how the cell waits, how long anything took.

The control loop (controller.stream) and everything between its runs (planning, recovery, waiting
for a blocked path) keep time through one object with one interface, ``ControlClock``; the
controller's construction picks the implementation, as the emulator's cell picks its own clock:

- ``RealTimeClock`` (here): the cell runs on the wall clock by itself. A cycle is the next state
  of any arm (or a link change), waited for at most one period; holding the cell and answering
  its cycles are no-ops; waits and timeouts are wall time.
- ``LockstepClock`` (controller.lockstep): the cell runs a cycle only when every arm's cycle end
  has been answered. A cycle is every linked arm's cycle end in hand; the loop answers it after
  writing that cycle's commands; between runs the cell is held and stepped, and waits and
  timeouts count cycles of controller time, so a run replays bit for bit.

``now()`` is the state pair's host time (controller.state: the wall clock in real time, the newest
common controller instant in lockstep). ``stopwatch_ns()`` measures what the loop costs: wall
time on both clocks, a figure for bench/ that decides nothing.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from typing import Protocol

from urhil.controller.hal.base import ArmBackend, HalError
from urhil.controller.state import StateSync

SETUP_POLL = 0.01  # s between looks at a setup condition (the cell runs freely then)
RECOVERY_POLL = 0.02  # s between looks at a recovery condition (real time)


class ClockTimeout(HalError):
    """A condition did not hold within its time (wall time, or controller time in lockstep)."""


class Expiry(Protocol):
    """A timeout running on a clock: ``passed`` once its time is up."""

    @property
    def passed(self) -> bool: ...


class Pausable(Protocol):
    """What ``ControlClock.planning`` needs of a planner: a hook it calls at fixed points."""

    pause: Callable[[], None]


class ControlClock(Protocol):
    lockstep: bool  # the controller paces the cell: per-cycle work runs in the loop, at defined cycles

    @property
    def period(self) -> float: ...

    def now(self) -> float: ...
    def stopwatch_ns(self) -> int: ...

    # setup and between runs
    def wait_for(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        """Setup: wait (wall time, the cell running freely) until ``pred()`` holds."""
    def hold(self) -> None:
        """Hold the cell between runs: only the controller lets it go on."""
    def plan_start(self) -> None:
        """Before a plan reads the state it starts from: that state is the cycle in hand."""
    def release(self) -> None:
        """Let the cell run freely again (closing)."""
    def step(self, what: str = "step") -> None:
        """One cycle of the held cell."""
    def advance(self, seconds: float, what: str = "advance") -> None:
        """Let ``seconds`` of cell time pass."""
    def until(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        """Until ``pred()`` holds (ClockTimeout after ``timeout`` s of this clock's time)."""
    def deadline(self, seconds: float) -> Expiry:
        """A timeout of ``seconds`` of this clock's time from now."""
    def planning(self, planner: Pausable) -> AbstractContextManager[None]:
        """A long search between runs, with the arms at rest."""

    # the loop
    def run_start(self) -> list[int]:
        """The state sequence numbers a run has seen already, per arm."""
    def next_cycle(self, updates: int) -> int:
        """Wait for the next cycle; the state pair's new update count."""
    def first_cycle(self) -> None:
        """A run's first commanded cycle: the pair's time base for the run."""
    def skip_cycle(self) -> None:
        """A cycle the loop does not command (the reference arm has no new state)."""
    def end_cycle(self, seen: Sequence[int]) -> None:
        """The cycle's commands are out: let the cell run it."""


class RealTimeClock:
    """The wall clock: the cell runs by itself (see the module doc)."""

    lockstep = False

    def __init__(self, backends: Sequence[ArmBackend], sync: StateSync) -> None:
        self.backends = list(backends)
        self.sync = sync

    @property
    def period(self) -> float:
        return max(b.period for b in self.backends)

    def now(self) -> float:
        return self.sync.now()

    def stopwatch_ns(self) -> int:
        return time.perf_counter_ns()

    def wait_for(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        wall_wait(pred, timeout, what)

    def hold(self) -> None:
        pass

    def plan_start(self) -> None:
        pass

    def release(self) -> None:
        pass

    def step(self, what: str = "step") -> None:
        self.sync.wait(self.sync.updates, self.period)

    def advance(self, seconds: float, what: str = "advance") -> None:
        time.sleep(seconds)

    def until(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise ClockTimeout(f"recovery: {what} not within {timeout} s")
            time.sleep(RECOVERY_POLL)

    def deadline(self, seconds: float) -> Expiry:
        return Deadline(seconds)

    @contextmanager
    def planning(self, planner: Pausable) -> Iterator[None]:
        yield  # the cell runs on meanwhile: the planner keeps its own pause

    def run_start(self) -> list[int]:
        return [0] * len(self.backends)

    def next_cycle(self, updates: int) -> int:
        return self.sync.wait(updates, self.period)

    def first_cycle(self) -> None:
        pass

    def skip_cycle(self) -> None:
        pass

    def end_cycle(self, seen: Sequence[int]) -> None:
        pass


class Deadline:
    """Wall time left of a bound that only guards against a dead peer (never a verdict)."""

    def __init__(self, seconds: float) -> None:
        self.end = time.monotonic() + seconds

    def left(self) -> float:
        return max(0.0, self.end - time.monotonic())

    @property
    def passed(self) -> bool:
        return time.monotonic() > self.end


def wall_wait(pred: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``pred`` until it holds; HalError after ``timeout`` s of wall time (setup only)."""
    deadline = Deadline(timeout)
    while not pred():
        if deadline.passed:
            raise HalError(f"{what} not within {timeout} s")
        time.sleep(SETUP_POLL)


__all__ = ["ControlClock", "RealTimeClock", "ClockTimeout", "Deadline", "Expiry", "Pausable", "wall_wait"]
