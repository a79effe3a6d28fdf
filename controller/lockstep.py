"""Lockstep pacing outside the control loop: recovery on the cell's cycles, not the wall clock.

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

``Pacer.step()`` answers the cycle in hand on every arm and waits for the next cycle end of
every arm whose RTDE link is up; ``until(pred, timeout, what)`` steps until ``pred`` holds;
``advance(seconds)`` steps that long. A lost RTDE link is re-opened by ``relink()`` once per
cycle, with the cell held by the other arm's unanswered cycle (if both are lost the cell runs
freely and nothing here is deterministic: a known limit).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from urhil.controller.hal.base import HalError

WALL_LIMIT = 20.0  # s of wall time one cycle may take before the cell is called dead


class LockstepError(HalError):
    pass


class Pacer:
    def __init__(self, backends: Sequence, sync, error: type[Exception] = LockstepError) -> None:
        self.backends = list(backends)
        self.sync = sync
        self.error = error
        self.period = max(b.period for b in self.backends)
        self.steps = 0  # cycles stepped (controller time / period, for timeouts)
        self._members: list | None = None  # the arms that took part in the last step (None: all)

    # -- the cycle in hand ----------------------------------------------------------------------
    def in_hand(self, among: Sequence | None = None) -> bool:
        """Every linked arm's newest cycle end is unanswered: the cell is held."""
        return all(b.cycles > b.acked for b in (self.backends if among is None else among) if b.state_link)

    def wait_in_hand(self, what: str, among: Sequence | None = None) -> None:
        """Wait for the cycle end of ``among`` (an arm re-linked since the last step has none yet)."""
        end = time.monotonic() + WALL_LIMIT
        updates = self.sync.updates
        while not self.in_hand(among):
            if time.monotonic() > end:
                raise self.error(f"lockstep: no cycle end from every arm within {WALL_LIMIT} s ({what})")
            updates = self.sync.wait(updates, 0.05)

    def settle(self) -> None:
        for b in self.backends:
            b.settle()

    def step(self, what: str = "step") -> None:
        """Answer the cycle in hand, wait for the next one on every linked arm."""
        self.wait_in_hand(what, self._members)
        for b in self.backends:
            if b.state_link:
                b.keepalive(b.cycle_t)
        for b in self.backends:
            b.ack()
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
                raise self.error(f"recovery: {what} not within {timeout} s (controller time)")
            self.step(what)

    def advance(self, seconds: float, what: str = "advance") -> None:
        for _ in range(max(1, round(seconds / self.period))):
            self.step(what)


__all__ = ["Pacer", "LockstepError"]
