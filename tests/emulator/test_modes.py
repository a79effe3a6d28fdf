"""The robot-mode / safety-mode machine, through its public events only."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st
from urhil.emulator.arm.enums import RobotMode, SafetyMode
from urhil.emulator.arm.modes import (
    ErrorCode,
    Event,
    ModeMachine,
    Refused,
    RobotModeChanged,
    SafetyChanged,
    transitions,
)


def powered_up(now: float = 0.0) -> ModeMachine:
    m = ModeMachine(power_on_delay=0.5, brake_release_delay=1.0)
    m.handle(Event.BRAKE_RELEASE, now)
    m.tick(now + 0.5)
    m.tick(now + 1.5)
    assert m.robot_mode == RobotMode.RUNNING
    return m


def test_power_on_then_brake_release_takes_the_configured_delays():
    m = ModeMachine(power_on_delay=0.5, brake_release_delay=1.0)
    m.handle(Event.POWER_ON, 10.0)
    assert m.robot_mode == RobotMode.POWER_ON
    m.tick(10.49)
    assert m.robot_mode == RobotMode.POWER_ON
    m.tick(10.5)
    assert m.robot_mode == RobotMode.IDLE
    m.handle(Event.BRAKE_RELEASE, 11.0)
    m.tick(11.99)
    assert m.robot_mode == RobotMode.IDLE
    m.tick(12.0)
    assert m.robot_mode == RobotMode.RUNNING and m.can_move


def test_brake_release_from_power_off_powers_on_first():
    m = ModeMachine(power_on_delay=0.5, brake_release_delay=1.0)
    m.handle(Event.BRAKE_RELEASE, 0.0)
    m.tick(0.5)
    assert m.robot_mode == RobotMode.IDLE
    m.tick(1.5)
    assert m.robot_mode == RobotMode.RUNNING


def test_protective_stop_unlock_is_refused_for_five_seconds():
    m = powered_up()
    notices = m.handle(Event.PROTECTIVE_STOP, 20.0, code=153)
    assert SafetyChanged(SafetyMode.NORMAL, SafetyMode.PROTECTIVE_STOP) in notices
    assert any(isinstance(n, ErrorCode) and n.code == 153 for n in notices)
    assert not m.can_move
    assert isinstance(m.handle(Event.UNLOCK_PROTECTIVE_STOP, 24.99)[0], Refused)
    assert m.safety_mode == SafetyMode.PROTECTIVE_STOP
    assert m.handle(Event.UNLOCK_PROTECTIVE_STOP, 25.0) == [
        SafetyChanged(SafetyMode.PROTECTIVE_STOP, SafetyMode.NORMAL)]
    assert m.can_move and m.robot_mode == RobotMode.RUNNING


def test_emergency_stop_cuts_power_and_needs_release_before_power_on():
    m = powered_up()
    m.handle(Event.ROBOT_ESTOP, 5.0)
    assert m.safety_mode == SafetyMode.ROBOT_EMERGENCY_STOP
    assert m.robot_mode == RobotMode.POWER_OFF
    assert isinstance(m.handle(Event.POWER_ON, 6.0)[0], Refused)
    assert m.robot_mode == RobotMode.POWER_OFF
    m.handle(Event.ESTOP_RELEASE, 7.0)
    assert m.safety_mode == SafetyMode.NORMAL and m.robot_mode == RobotMode.POWER_OFF
    m.handle(Event.POWER_ON, 8.0)
    m.tick(9.0)
    assert m.robot_mode == RobotMode.IDLE


@pytest.mark.parametrize("event,mode", [(Event.VIOLATION, SafetyMode.VIOLATION), (Event.FAULT, SafetyMode.FAULT)])
def test_violation_and_fault_need_restart_safety(event, mode):
    m = powered_up()
    m.handle(event, 1.0)
    assert m.safety_mode == mode and m.robot_mode == RobotMode.POWER_OFF
    assert isinstance(m.handle(Event.ESTOP_RELEASE, 2.0)[0], Refused)
    assert isinstance(m.handle(Event.POWER_ON, 2.0)[0], Refused)
    m.handle(Event.RESTART_SAFETY, 3.0)
    assert m.safety_mode == SafetyMode.NORMAL and m.robot_mode == RobotMode.POWER_OFF


@given(st.lists(st.tuples(st.sampled_from(list(Event)), st.floats(0, 3)), max_size=40))
def test_any_event_sequence_keeps_the_invariants(seq):
    m = ModeMachine()
    now = 0.0
    for ev, dt in seq:
        now += dt
        m.handle(ev, now)
        m.tick(now)
        # Moving needs power, brakes released and a normal safety mode.
        if m.can_move:
            assert m.robot_mode == RobotMode.RUNNING
            assert m.safety_mode in (SafetyMode.NORMAL, SafetyMode.REDUCED)
        # A latched stop never coexists with power.
        if m.safety_mode in (SafetyMode.ROBOT_EMERGENCY_STOP, SafetyMode.SYSTEM_EMERGENCY_STOP,
                             SafetyMode.VIOLATION, SafetyMode.FAULT):
            assert not m.powered
        assert (m.protective_stop_time is not None) == (m.safety_mode == SafetyMode.PROTECTIVE_STOP)


@given(st.lists(st.tuples(st.sampled_from(list(Event)), st.floats(0, 3)), max_size=40),
       st.booleans())
def test_every_mode_change_is_a_row_of_the_tables(seq, boot_running):
    m = ModeMachine()
    rows = transitions()
    robot, safety = m.robot_mode, m.safety_mode
    now = 0.0
    notices = m.boot_running(now) if boot_running else []
    for ev, dt in seq:
        now += dt
        notices += m.handle(ev, now) + m.tick(now)
    for n in notices:
        if isinstance(n, RobotModeChanged):
            assert (n.event, n.old, n.new) in rows and n.old == robot
            robot = n.new
        elif isinstance(n, SafetyChanged):
            assert (n.event, n.old, n.new) in rows and n.old == safety
            safety = n.new
    # The notices account for every change: replaying them ends where the machine is.
    assert (robot, safety) == (m.robot_mode, m.safety_mode)


def test_the_modes_cannot_be_assigned():
    m = ModeMachine()
    with pytest.raises(AttributeError):
        m.robot_mode = RobotMode.RUNNING  # type: ignore[misc]
    with pytest.raises(AttributeError):
        m.safety_mode = SafetyMode.NORMAL  # type: ignore[misc]


@pytest.mark.parametrize("event", [Event.POWERED_UP, Event.BRAKES_RELEASED])
def test_timer_events_come_from_the_timers_only(event):
    m = ModeMachine()
    m.handle(Event.POWER_ON, 0.0)
    assert isinstance(m.handle(event, 0.0)[0], Refused)
    assert m.robot_mode == RobotMode.POWER_ON


def test_boot_running_goes_through_power_on_and_brake_release():
    class Recorder(ModeMachine):
        def handle(self, event, now, **kw):
            self.events.append(event)
            return super().handle(event, now, **kw)

    m = Recorder(power_on_delay=0.5, brake_release_delay=1.0)
    m.events = []
    notices = m.boot_running(60.0)
    assert m.events == [Event.POWER_ON, Event.BRAKE_RELEASE]
    assert [(n.event, n.old, n.new) for n in notices] == [
        (Event.POWER_ON, RobotMode.POWER_OFF, RobotMode.POWER_ON),
        (Event.POWERED_UP, RobotMode.POWER_ON, RobotMode.IDLE),
        (Event.BRAKES_RELEASED, RobotMode.IDLE, RobotMode.RUNNING)]
    assert m.can_move and m.safety_mode == SafetyMode.NORMAL
