"""The controller's two clocks behind one interface (controller.clock, controller.lockstep), on fake
arms whose cell runs one cycle per answer."""

from __future__ import annotations

from collections.abc import Callable

import pytest
from urhil.controller.clock import ClockTimeout, RealTimeClock
from urhil.controller.dual import make_clock
from urhil.controller.hal.base import HalError
from urhil.controller.lockstep import PAUSES_PER_CYCLE, LockstepClock
from urhil.controller.state import StateSync

PERIOD = 0.002


class CellArm:
    """A lockstep arm of a fake cell: answering its cycle end lets the cell run the next one."""

    kind = "fake"

    def __init__(self, name: str, linked: bool = True) -> None:
        self.name, self.period = name, PERIOD
        self.cycles, self._acked = 1, 0  # the first cycle end is in hand
        self.cycle_t = 0.0
        self.state_link = linked
        self.auto_ack, self.ack_until = True, float("inf")
        self.cycle_listener: Callable[[str, float], None] | None = None
        self.settled = self.keepalives = 0

    @property
    def acked(self) -> int:
        return self._acked

    def ack(self) -> None:
        if self.cycles > self._acked:
            self._acked = self.cycles
            if self.state_link:  # the cell runs the next cycle and ends it
                self.cycles += 1
                self.cycle_t += PERIOD

    def settle(self) -> None:
        self.settled += 1

    def keepalive(self, now: float) -> None:
        self.keepalives += 1

    def relink(self) -> bool:
        return self.state_link

    # the rest of ArmBackend: not used by the clocks
    def connect(self) -> None: ...
    def close(self) -> None: ...
    def power_up(self, timeout: float = 30.0) -> None: ...
    def start_control(self, timeout: float = 10.0) -> None: ...
    def stop_control(self) -> None: ...
    def read(self) -> None: ...
    def write(self, q: object) -> None: ...
    def hold(self) -> None: ...
    def status(self) -> None: ...
    def unlock_protective_stop(self) -> None: ...
    def set_listener(self, fn: object, link: object = None) -> None: ...
    control_link = True


def lockstep(*arms: CellArm) -> LockstepClock:
    sync = StateSync([a.name for a in arms], [PERIOD] * len(arms), lockstep=True)
    return LockstepClock(list(arms), sync)


def test_lockstep_time_is_counted_in_cycles_each_answered_once() -> None:
    left, right = CellArm("left"), CellArm("right")
    clock = lockstep(left, right)
    assert left.cycle_listener is not None  # the pair hears every cycle end
    clock.advance(0.1)
    assert clock.steps == 50
    assert left.acked == right.acked == 50 and left.cycles == right.cycles == 51
    assert left.keepalives == 50  # the idle robot programs kept alive on controller time
    deadline = clock.deadline(0.01)  # 5 cycles
    for _ in range(5):
        clock.step()
        assert not deadline.passed
    clock.step()
    assert deadline.passed


def test_lockstep_until_times_out_in_controller_time() -> None:
    clock = lockstep(CellArm("left"), CellArm("right"))
    with pytest.raises(ClockTimeout, match="controller time"):
        clock.until(lambda: False, 0.01, "never")
    assert clock.steps == 5
    seen = []
    clock.until(lambda: seen.append(clock.steps) or len(seen) == 3, 1.0, "the third look")
    assert seen == [5, 6, 7]


def test_lockstep_planning_steps_the_held_cell_and_gives_the_pause_back() -> None:
    clock = lockstep(CellArm("left"), CellArm("right"))

    class Planner:
        def __init__(self) -> None:
            self.pause = self.own

        def own(self) -> None:
            pass

    p = Planner()
    with clock.planning(p):
        for _ in range(2 * PAUSES_PER_CYCLE + 5):
            p.pause()
    assert clock.steps == 2
    assert p.pause == p.own


def test_lockstep_cycle_waits_for_linked_arms_only_and_loop_answers_it() -> None:
    left, right = CellArm("left"), CellArm("right", linked=False)
    right.cycles = right.acked  # a lost link ends no cycle
    clock = lockstep(left, right)
    clock.hold()  # the cell held: the state in hand answered, the next one in hand
    assert left.auto_ack is False and left.acked == 1 and left.cycles == 2
    updates = clock.next_cycle(0)
    assert isinstance(updates, int) and left.settled == right.settled == 1
    clock.end_cycle([7, 3])
    assert left.acked == 2 and clock.run_start() == [7, 3]
    clock.skip_cycle()  # no command this cycle: answered all the same
    assert left.acked == 3
    clock.release()
    assert left.auto_ack is True


def test_real_time_until_is_wall_time_and_the_hold_is_a_no_op() -> None:
    arms = [CellArm("left"), CellArm("right")]
    sync = StateSync(["left", "right"], [PERIOD, PERIOD])
    clock = RealTimeClock(arms, sync)
    clock.hold()
    clock.plan_start()
    clock.end_cycle([1, 1])
    assert arms[0].acked == 0 and clock.run_start() == [0, 0]  # the cell runs by itself
    clock.until(lambda: True, 0.0, "at once")
    with pytest.raises(ClockTimeout, match="not within 0.0 s"):
        clock.until(lambda: False, 0.0, "never")


def test_the_controller_picks_its_clock_and_refuses_lockstep_without_cycle_answers() -> None:
    sync = StateSync(["left", "right"], [PERIOD, PERIOD], lockstep=True)
    assert make_clock(True, [CellArm("left"), CellArm("right")], sync).lockstep
    assert not make_clock(False, [CellArm("left"), CellArm("right")], sync).lockstep

    class Plain:  # a backend that cannot answer the cell's cycles (as ur_rtde's)
        name, period, kind = "right", PERIOD, "plain"

    with pytest.raises(HalError, match="right"):
        make_clock(True, [CellArm("left"), Plain()], sync)  # type: ignore[list-item]
