"""The lockstep clock: the controller paces the cell, cycle by cycle, in the loop and between runs.

Theory of operation
-------------------
On the emulator's lockstep clock the cell runs cycle n+1 only once every lockstep client has
answered cycle n (a state, or a tick when a fault held the state: controller.hal.own). Between
the two the cell does nothing but read its sockets and answer requests. So a run is
deterministic if the controller obeys three rules:

1. *Act only while the cell is held.* Every request (dashboard, primary, reverse-socket
   command, an RTDE reconnect) is made while every arm's cycle end is in hand and unanswered;
   the answers to request/response protocols (dashboard, the RTDE handshake) come during the
   wait, so they act before the next cycle. Fire-and-forget bytes (a program sent on the
   primary port, a reverse-socket command) are sent before the answer that lets the cell run
   (``ack``) and reach the kernel first: the cell reads all of them before it steps.
2. *Decide only on what the cycle end shows.* Conditions read the RTDE state of the cycle and
   the reverse server after ``settle()`` (every connect and close the robot program made during
   the cycle is in the kernel before the cycle's state was sent).
3. *Count time in cycles.* Timeouts and waits (the 5 s lockout, a program's start) are cycles of
   controller time; wall-clock timeouts only guard against a dead peer.

Setup runs the cell freely: each backend answers its own cycles (``auto_ack``), up to the
controller time ``start`` if one is given (the first run then starts at that very cycle, so runs
repeat bit for bit). From the first plan on the cell is *held*: only this clock answers. In the
loop (controller.stream) a cycle is every linked arm's cycle end in hand (``next_cycle``), the
loop commands it and ``end_cycle`` answers it; ``run_start`` gives the next run the states the
last one consumed, so it starts from the cycle in hand. Between runs ``step()`` answers the cycle
in hand on every arm and waits for the next cycle end of every arm whose RTDE link is up;
``until(pred, timeout, what)`` steps until ``pred`` holds; ``advance(seconds)`` steps that long;
``planning`` steps the cell every PAUSES_PER_CYCLE pauses of a long search. A lost RTDE link is
re-opened by ``relink()`` once per cycle, with the cell held by the other arm's unanswered cycle
(if both are lost the cell runs freely and nothing here is deterministic: a known limit).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Protocol, runtime_checkable

from urhil.controller.clock import ClockTimeout, Deadline, Pausable, wall_wait
from urhil.controller.hal.base import ArmBackend, HalError
from urhil.controller.state import StateSync

WALL_LIMIT = 20.0  # s of wall time one cycle may take before the cell is called dead
PAUSES_PER_CYCLE = 10  # planner pauses (configurations, candidates) per cell cycle between runs
WAKE = 0.05  # s of wall time between looks at the cycle ends (a state or tick wakes it sooner)


@runtime_checkable
class LockstepArm(ArmBackend, Protocol):
    """What the lockstep clock uses of a backend beyond ArmBackend (controller.hal.own)."""

    cycles: int  # cycle ends seen (states and ticks)
    cycle_t: float  # controller time of the newest
    auto_ack: bool  # the backend answers each cycle itself (setup)
    ack_until: float  # ... up to this controller time
    cycle_listener: Callable[[str, float], None] | None

    @property
    def acked(self) -> int: ...

    def keepalive(self, now: float) -> None: ...
    def settle(self) -> None: ...
    def relink(self) -> bool: ...


class StepDeadline:
    """A timeout in cycles of the held cell: passed once the clock has stepped beyond ``limit``."""

    def __init__(self, clock: LockstepClock, limit: int) -> None:
        self.clock, self.limit = clock, limit

    @property
    def passed(self) -> bool:
        return self.clock.steps > self.limit


class LockstepClock:
    lockstep = True

    def __init__(self, backends: Sequence[LockstepArm], sync: StateSync, start: float | None = None) -> None:
        self.backends = list(backends)
        self.sync = sync
        self.start = start  # controller time of the first run (None: wherever the cell is then)
        self.steps = 0  # cycles stepped (controller time / period, for timeouts)
        self._members: list[LockstepArm] | None = None  # the arms that took part in the last step (None: all)
        self._holding = False
        self._seen = [0] * len(self.backends)  # state seq per arm the loop has consumed
        for b in self.backends:
            b.cycle_listener = sync.on_cycle

    @property
    def period(self) -> float:
        return max(b.period for b in self.backends)

    def now(self) -> float:
        return self.sync.now()

    def stopwatch_ns(self) -> int:
        return time.perf_counter_ns()

    def wait_for(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        wall_wait(pred, timeout, what)

    # -- holding the cell ----------------------------------------------------------------------------

    def plan_start(self) -> None:
        if self.start is not None and not self._holding:
            self._hold_at(self.start)
        self.hold()
        self.wait_in_hand("a plan's start state")

    def _hold_at(self, t_start: float) -> None:
        """Let the cell run until controller time t_start, then hold it there."""
        for i, b in enumerate(self.backends):
            st = self.sync.latest(i)
            if st is not None and st.t_ctrl > t_start:
                raise HalError(f"lockstep start {t_start} s already passed ({st.t_ctrl} s)")
            b.ack_until = t_start
        n = len(self.backends)
        wall_wait(lambda: all((s := self.sync.latest(i)) is not None and s.t_ctrl >= t_start - 1e-9
                              for i in range(n)), 600.0, "lockstep start time")
        self._holding = True
        for b in self.backends:
            b.auto_ack = False
            b.ack_until = float("inf")
        self._seen = [s.seq - 1 if (s := self.sync.latest(i)) else 0 for i in range(n)]

    def hold(self) -> None:
        self._hold(True)

    def release(self) -> None:
        self._hold(False)

    def _hold(self, hold: bool) -> None:
        """Hold the cell's clock (only the controller answers states) or let it run freely.
        Held between runs, so the time spent planning does not change what the arms do."""
        if hold == self._holding:
            return
        self._holding = hold
        for b in self.backends:
            b.auto_ack = not hold
            b.ack()  # the state in hand: answered now (release) or by the loop's next cycle (hold)
        if hold:  # answered just now: the loop starts from the next, unanswered state
            self._seen = [s.seq if (s := self.sync.latest(i)) else 0 for i in range(len(self.backends))]

    # -- the cycle in hand -----------------------------------------------------------------------------

    def in_hand(self, among: Sequence[LockstepArm] | None = None) -> bool:
        """Every linked arm's newest cycle end is unanswered: the cell is held."""
        return all(b.cycles > b.acked for b in (self.backends if among is None else among) if b.state_link)

    def wait_in_hand(self, what: str, among: Sequence[LockstepArm] | None = None) -> None:
        """Wait for the cycle end of ``among`` (an arm re-linked since the last step has none yet)."""
        deadline = Deadline(WALL_LIMIT)
        updates = self.sync.updates
        while not self.in_hand(among):
            if deadline.passed:
                raise ClockTimeout(f"lockstep: no cycle end from every arm within {WALL_LIMIT} s ({what})")
            updates = self.sync.wait(updates, WAKE)

    def settle(self) -> None:
        for b in self.backends:
            b.settle()

    def _answer(self) -> None:
        for b in self.backends:
            b.ack()

    # -- the loop ------------------------------------------------------------------------------------

    def run_start(self) -> list[int]:
        return list(self._seen)

    def next_cycle(self, updates: int) -> int:
        """Decide at cycle ends only, on what the robot programs' sockets hold."""
        updates = self.sync.wait(updates, WAKE)
        while not self.in_hand():
            updates = self.sync.wait(updates, WAKE)
        self.settle()
        return updates

    def first_cycle(self) -> None:
        self.sync.align_lockstep()  # both states unanswered: the same cycle

    def skip_cycle(self) -> None:
        self._answer()  # the reference arm without a new state (a fault held or lost it): no command

    def end_cycle(self, seen: Sequence[int]) -> None:
        self._answer()
        self._seen = list(seen)

    # -- between runs --------------------------------------------------------------------------------

    def step(self, what: str = "step") -> None:
        """Answer the cycle in hand, wait for the next one on every linked arm."""
        self.wait_in_hand(what, self._members)
        for b in self.backends:
            if b.state_link:
                b.keepalive(b.cycle_t)
        self._answer()
        self.steps += 1
        self.wait_in_hand(what)
        self._members = [b for b in self.backends if b.state_link]
        self.settle()

    def relink(self) -> None:
        for b in self.backends:
            if not b.state_link:
                b.relink()

    def until(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        """Step until ``pred()`` holds at a cycle end; ``timeout`` in controller seconds."""
        self._members = None
        self.wait_in_hand(what)
        self.settle()
        limit = self.steps + round(timeout / self.period)
        while True:
            self.relink()
            if pred():
                return
            if self.steps >= limit:
                raise ClockTimeout(f"recovery: {what} not within {timeout} s (controller time)")
            self.step(what)

    def advance(self, seconds: float, what: str = "advance") -> None:
        for _ in range(max(1, round(seconds / self.period))):
            self.step(what)

    def deadline(self, seconds: float) -> StepDeadline:
        return StepDeadline(self, self.steps + round(seconds / self.period))

    @contextmanager
    def planning(self, planner: Pausable) -> Iterator[None]:
        """A long search from rest steps the held cell one cycle every PAUSES_PER_CYCLE pauses, so
        it never holds the cell past the emulator's stall limit and still replays (the pauses
        come at fixed points of the search)."""
        n = [0]

        def pause() -> None:
            n[0] += 1
            if n[0] % PAUSES_PER_CYCLE == 0:
                self.step("planning from rest")

        saved, planner.pause = planner.pause, pause
        try:
            yield
        finally:
            planner.pause = saved


__all__ = ["LockstepClock", "LockstepArm", "PAUSES_PER_CYCLE"]
