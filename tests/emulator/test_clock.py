"""The cell's clocks behind their one interface: real-time pacing on a time source of the test's
own, virtual cycles granted one by one, lockstep advancing one cycle per answer."""

from __future__ import annotations

import threading

import pytest
from urhil.emulator.clock import LockstepClock, RealTimeClock, VirtualClock

PERIOD = 0.002
WAIT = 10.0  # s: a deadline for a thread to get somewhere, never a measured duration


class FakeTime:
    """A wall clock that moves only when read (``tick`` a read: a spinning loop advances) or slept."""

    def __init__(self, t: float = 100.0, tick: float = 1e-6) -> None:
        self.t = t
        self.tick = tick
        self.sleeps: list[float] = []

    def now(self) -> float:
        self.t += self.tick
        return self.t

    def sleep(self, seconds: float) -> None:
        assert seconds > 0
        self.sleeps.append(seconds)
        self.t += seconds


@pytest.fixture
def ft() -> FakeTime:
    return FakeTime()


def test_real_time_cycles_start_on_the_grid_of_the_first(ft):
    c = RealTimeClock(PERIOD, now=ft.now, sleep=ft.sleep)
    assert c.elapsed() == 0.0
    anchor = ft.t + ft.tick  # the clock's first reading
    assert c.wait_for_cycle(10) and not ft.sleeps  # the first cycle anchors the grid: at once
    start = anchor - 10 * PERIOD
    for n in range(11, 16):
        assert c.wait_for_cycle(n)
        assert start + n * PERIOD <= ft.t < start + n * PERIOD + 1e-4  # on its deadline, spun the rest
    assert all(s <= PERIOD - c.spin for s in ft.sleeps)  # sleeps end early, the spin ends on time
    assert c.late_cycles == 0 and c.resyncs == 0 and len(c.lateness) == 6
    assert c.elapsed() == pytest.approx(15 * PERIOD, abs=1e-4)


def test_a_long_wait_sleeps_in_slices_so_a_stop_is_seen(ft):
    c = RealTimeClock(1.0, now=ft.now, sleep=ft.sleep)
    c.wait_for_cycle(0)
    assert c.wait_for_cycle(1)
    assert max(ft.sleeps) <= 0.05 and len(ft.sleeps) >= 19
    stop = threading.Event()
    stop.set()
    before = ft.t
    assert c.wait_for_cycle(2, stop) is False and ft.t - before < 0.01  # no sleep towards the deadline


def test_a_late_cycle_runs_at_once_and_is_counted(ft):
    c = RealTimeClock(PERIOD, now=ft.now, sleep=ft.sleep)
    c.wait_for_cycle(0)
    ft.t += 3.5 * PERIOD  # the cycle's work overran
    assert c.wait_for_cycle(1) and not ft.sleeps
    assert c.late_cycles == 1 and c.lateness[-1] == pytest.approx(2.5 * PERIOD, abs=1e-5)
    assert c.wait_for_cycle(2) and c.wait_for_cycle(3)  # 2 and 3 are late too; the grid is kept
    assert c.late_cycles == 3 and c.wait_for_cycle(4) and c.late_cycles == 3 and ft.sleeps


def test_after_a_long_stall_the_grid_is_anchored_again_instead_of_bursting(ft):
    c = RealTimeClock(PERIOD, now=ft.now, sleep=ft.sleep)
    c.wait_for_cycle(0)
    ft.t += 1.0  # a debugger, a suspended VM
    assert c.wait_for_cycle(1) and c.resyncs == 1 and c.late_cycles == 0
    resumed = ft.t
    assert c.wait_for_cycle(2) and ft.t >= resumed + PERIOD - 1e-5  # waits a whole period again


def test_virtual_cycles_run_only_when_granted():
    c = VirtualClock(PERIOD)
    started: list[int] = []
    progress = threading.Condition()
    stop = threading.Event()

    def loop() -> None:
        n = 0
        while c.wait_for_cycle(n, stop):
            with progress:
                started.append(n)
                progress.notify_all()
            n += 1

    t = threading.Thread(target=loop)
    t.start()
    try:
        c.grant(3)
        with progress:
            assert progress.wait_for(lambda: len(started) >= 3, WAIT)
        c.grant(2)
        with progress:
            assert progress.wait_for(lambda: len(started) >= 5, WAIT)
    finally:
        stop.set()
        t.join(WAIT)
    assert not t.is_alive() and started == [0, 1, 2, 3, 4]  # none beyond the grants; a stop ends the wait
    assert c.elapsed() == 0.0


def test_a_free_running_virtual_clock_never_waits():
    c = VirtualClock(PERIOD, free_run=True)
    assert all(c.wait_for_cycle(n) for n in range(1000))
    stop = threading.Event()
    stop.set()
    assert c.wait_for_cycle(0, stop) is False


def test_lockstep_starts_the_next_cycle_once_the_client_answered(ft):
    pumped: list[float] = []
    pending = {"pumps": 0}  # network pumps until the client's answer to this cycle arrives

    def pump(timeout: float) -> None:
        pumped.append(timeout)
        pending["pumps"] -= 1

    c = LockstepClock(PERIOD, lambda: pending["pumps"] <= 0, pump, now=ft.now)
    for n, pumps in enumerate([3, 1, 0, 5]):  # 0: the answer was already in
        pending["pumps"] = pumps
        pumped.clear()
        assert c.wait_for_cycle(n)
        assert len(pumped) == pumps and set(pumped) <= {0.001}
    assert c.stalls == 0 and c.elapsed() == 0.0


def test_lockstep_gives_up_on_a_silent_client_after_its_stall_timeout(ft):
    c = LockstepClock(PERIOD, lambda: False, lambda timeout: ft.sleep(timeout), now=ft.now)
    start = ft.t
    assert c.wait_for_cycle(0)
    assert c.stalls == 1 and c.stall_timeout <= ft.t - start < c.stall_timeout + 0.01
    stop = threading.Event()
    stop.set()
    assert c.wait_for_cycle(1, stop) is False and c.stalls == 1
