"""Waiting on a condition instead of sleeping for a guess.

``until(pred, timeout, what)`` polls ``pred`` until it returns something truthy and returns
that; past the deadline it raises, naming what was awaited and the last value seen. The
deadline is a hang detector, not a performance bound: make it generous (a loaded 2-core host
runs the cell several times slower than an idle one), and never let a verdict depend on how
soon the condition came true.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

POLL = 0.01  # s between two looks: short beside any deadline, long enough to leave the CPU to others


class Timeout(AssertionError):
    """The awaited condition did not come true in time."""


def until(pred: Callable[[], T], timeout: float = 30.0, what: str = "the condition",
          poll: float = POLL) -> T:
    """The first truthy value of ``pred()``; raises ``Timeout`` naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        got = pred()
        if got:
            return got
        if time.monotonic() > deadline:
            raise Timeout(f"waited {timeout:g} s for {what}; last seen: {got!r}")
        time.sleep(poll)


def until_equal(fn: Callable[[], T], want: T, timeout: float = 30.0, what: str | None = None,
                poll: float = POLL) -> T:
    """Poll ``fn()`` until it equals ``want``; returns it, or raises naming the last value."""
    seen: list[T] = []

    def check() -> bool:
        seen[:] = [fn()]
        return seen[0] == want

    try:
        until(check, timeout, what or f"{getattr(fn, '__name__', 'value')} == {want!r}", poll)
    except Timeout as e:
        raise Timeout(f"{e.args[0].split('; last seen')[0]}; last seen: {seen[0]!r}") from None
    return seen[0]


# -- controller time (the cell's own clock, in s) of an emulator process ----------------------

def controller_time(emu, arm: str = "arm0") -> float:
    """The arm's controller time now (its status over the control endpoint)."""
    return emu.control.status()["arms"][arm]["time"]


def until_controller_time(emu, t: float, arm: str = "arm0", timeout: float = 120.0) -> None:
    """Wait until the arm's controller time has passed ``t``: a duration of the cell's clock,
    which a loaded host stretches in wall time but never shortens."""
    until(lambda: controller_time(emu, arm) > t, timeout, f"{arm}'s controller time past {t:.3f} s")


def sees_data_younger_than(emu, receive, age: float, arm: str = "arm0") -> None:
    """A ur_rtde receive interface holds a package younger than ``age`` s of controller time.
    The cell's time is read first, so a slow read can only hide such a package, never invent one."""
    def young() -> bool:
        t = controller_time(emu, arm)
        return receive.getTimestamp() > t - age
    until(young, 60, f"ur_rtde data younger than {age} s")
