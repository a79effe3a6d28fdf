"""Robot mode and safety mode of one emulated arm: the one safety state machine.

Theory of operation
-------------------
Two coupled machines, both pure: every input is an ``Event`` plus the controller time ``now``,
every output is a list of ``Notice``s that the arm turns into channel traffic (a safety-mode
message and an error code on the primary interface, the RTDE bits and the dashboard replies all
read the resulting state). Nothing here reads a clock; timed transitions (power-on takes a
moment, brakes take a moment to release) fire from ``tick(now)`` as the machine's own events
``POWERED_UP`` and ``BRAKES_RELEASED``.

Every change of either mode is a row of ``_ROBOT_TABLE`` or ``_SAFETY_TABLE`` and is announced
by a ``RobotModeChanged`` / ``SafetyChanged`` notice naming the event; both modes are read-only
properties, so nothing outside the tables can set them. ``transitions()`` lists every row.

Robot mode (what ``robotmode`` reports)::

    POWER_OFF --power_on--> POWER_ON --(power_on_delay: powered_up)--> IDLE
    IDLE --brake_release--> IDLE (releasing) --(brake_release_delay: brakes_released)--> RUNNING
    POWER_OFF --brake_release--> POWER_ON, then releases: ends in RUNNING
    any powered --power_off, or an event that cuts power--> POWER_OFF

A booted controller starts in POWER_OFF, safety NORMAL. ``--boot running`` (``boot_running``)
is the pendant's power-on and brake release done before the first cycle: the same events and
rows, their delays elapsed during the boot uptime, so the first cycle finds the arm RUNNING.

Safety mode (what ``safetymode`` reports; safety status is the same value here)::

    NORMAL/REDUCED --protective_stop--> PROTECTIVE_STOP   (unlock refused for 5 s)
    PROTECTIVE_STOP --unlock (>= 5 s later)--> NORMAL
    NORMAL/REDUCED --safeguard_stop--> SAFEGUARD_STOP --safeguard_reset--> NORMAL
    any --robot_estop / system_estop--> *_EMERGENCY_STOP, arm power cut (POWER_OFF)
    *_EMERGENCY_STOP --estop_release--> NORMAL, still POWER_OFF: power on again
    any --violation / fault--> VIOLATION / FAULT, power cut; only restart_safety clears them
    any --restart_safety--> NORMAL, POWER_OFF
    any --controller_boot--> NORMAL, POWER_OFF   (a controller restart: as booted)
    NORMAL <--reduced_on / reduced_off--> REDUCED

Power-on is refused while an emergency stop, violation or fault is latched, as on a real arm.
The arm may move only when ``can_move``: RUNNING and NORMAL or REDUCED.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum, auto

from urhil.emulator.arm.enums import ReportLevel, RobotMode, SafetyMode
from urhil.models.safety import PROTECTIVE_STOP_LOCKOUT_S as UNLOCK_LOCKOUT_S


class Event(Enum):
    POWER_ON = auto()
    POWER_OFF = auto()
    BRAKE_RELEASE = auto()
    POWERED_UP = auto()  # timer: power_on_delay after power-on (raised by tick only)
    BRAKES_RELEASED = auto()  # timer: brake_release_delay after release (raised by tick only)
    PROTECTIVE_STOP = auto()
    UNLOCK_PROTECTIVE_STOP = auto()
    SAFEGUARD_STOP = auto()
    SAFEGUARD_RESET = auto()
    ROBOT_ESTOP = auto()
    SYSTEM_ESTOP = auto()
    ESTOP_RELEASE = auto()
    VIOLATION = auto()
    FAULT = auto()
    RESTART_SAFETY = auto()
    CONTROLLER_BOOT = auto()
    REDUCED_ON = auto()
    REDUCED_OFF = auto()


@dataclass(frozen=True)
class SafetyChanged:
    old: SafetyMode
    new: SafetyMode
    event: Event | None = field(default=None, compare=False)  # the table row's event


@dataclass(frozen=True)
class RobotModeChanged:
    old: RobotMode
    new: RobotMode
    event: Event | None = field(default=None, compare=False)  # the table row's event


@dataclass(frozen=True)
class ErrorCode:
    """A controller error code message (the "C<code>A<argument>" of the pendant)."""

    code: int
    argument: int
    level: ReportLevel
    text: str


@dataclass(frozen=True)
class Refused:
    event: Event
    reason: str


Notice = SafetyChanged | RobotModeChanged | ErrorCode | Refused
Mode = RobotMode | SafetyMode

_NORMALISH = (SafetyMode.NORMAL, SafetyMode.REDUCED)
_ESTOPS = (SafetyMode.ROBOT_EMERGENCY_STOP, SafetyMode.SYSTEM_EMERGENCY_STOP)
_LATCHED = _ESTOPS + (SafetyMode.VIOLATION, SafetyMode.FAULT)
_POWERED = (RobotMode.POWER_ON, RobotMode.IDLE, RobotMode.RUNNING)
TIMER_EVENTS = (Event.POWERED_UP, Event.BRAKES_RELEASED)  # raised by tick() only

# Safety transitions: event -> (allowed from, to). ``None`` as "from" means any mode.
_SAFETY_TABLE: dict[Event, tuple[tuple[SafetyMode, ...] | None, SafetyMode]] = {
    Event.PROTECTIVE_STOP: (_NORMALISH, SafetyMode.PROTECTIVE_STOP),
    Event.UNLOCK_PROTECTIVE_STOP: ((SafetyMode.PROTECTIVE_STOP,), SafetyMode.NORMAL),  # after 5 s
    Event.SAFEGUARD_STOP: (_NORMALISH, SafetyMode.SAFEGUARD_STOP),
    Event.SAFEGUARD_RESET: ((SafetyMode.SAFEGUARD_STOP,), SafetyMode.NORMAL),
    Event.ROBOT_ESTOP: (None, SafetyMode.ROBOT_EMERGENCY_STOP),
    Event.SYSTEM_ESTOP: (None, SafetyMode.SYSTEM_EMERGENCY_STOP),
    Event.ESTOP_RELEASE: (_ESTOPS, SafetyMode.NORMAL),
    Event.VIOLATION: (None, SafetyMode.VIOLATION),
    Event.FAULT: (None, SafetyMode.FAULT),
    Event.RESTART_SAFETY: (None, SafetyMode.NORMAL),
    Event.CONTROLLER_BOOT: (None, SafetyMode.NORMAL),
    Event.REDUCED_ON: ((SafetyMode.NORMAL,), SafetyMode.REDUCED),
    Event.REDUCED_OFF: ((SafetyMode.REDUCED,), SafetyMode.NORMAL),
}
# Safety events that cut the arm's power (and cancel a pending power-on or brake release).
_CUTS_POWER = (Event.ROBOT_ESTOP, Event.SYSTEM_ESTOP, Event.VIOLATION, Event.FAULT,
               Event.RESTART_SAFETY, Event.CONTROLLER_BOOT)

# Robot-mode transitions: (event, from) -> to. A pair not listed changes nothing.
_ROBOT_TABLE: dict[tuple[Event, RobotMode], RobotMode] = {
    (Event.POWER_ON, RobotMode.POWER_OFF): RobotMode.POWER_ON,
    (Event.BRAKE_RELEASE, RobotMode.POWER_OFF): RobotMode.POWER_ON,  # powers on first
    (Event.POWERED_UP, RobotMode.POWER_ON): RobotMode.IDLE,
    (Event.BRAKES_RELEASED, RobotMode.IDLE): RobotMode.RUNNING,
    **{(ev, m): RobotMode.POWER_OFF for ev in (Event.POWER_OFF, *_CUTS_POWER) for m in _POWERED},
}

# Error codes that accompany safety events [U: the codes of real pendants; C153/C157 are the
# usual protective-stop codes per UR's stop-recovery guide].
_EVENT_CODES: dict[Event, tuple[int, ReportLevel, str]] = {
    Event.PROTECTIVE_STOP: (153, ReportLevel.WARNING, "Protective stop"),
    Event.ROBOT_ESTOP: (189, ReportLevel.VIOLATION, "Robot emergency stop"),
    Event.SYSTEM_ESTOP: (188, ReportLevel.VIOLATION, "System emergency stop"),
    Event.SAFEGUARD_STOP: (190, ReportLevel.WARNING, "Safeguard stop"),
    Event.VIOLATION: (50, ReportLevel.VIOLATION, "Safety violation"),
    Event.FAULT: (100, ReportLevel.FAULT, "Fault"),
}


def transitions() -> frozenset[tuple[Event, Mode, Mode]]:
    """Every (event, from, to) row of both tables: the only mode changes the machine makes."""
    rows: set[tuple[Event, Mode, Mode]] = {(ev, old, new) for (ev, old), new in _ROBOT_TABLE.items()}
    for ev, (allowed, new) in _SAFETY_TABLE.items():
        rows.update((ev, old, new) for old in (allowed or tuple(SafetyMode)) if old != new)
    return frozenset(rows)


class ModeMachine:
    def __init__(self, power_on_delay: float = 0.3, brake_release_delay: float = 1.0) -> None:
        self._robot = RobotMode.POWER_OFF
        self._safety = SafetyMode.NORMAL
        self.power_on_delay = power_on_delay
        self.brake_release_delay = brake_release_delay
        self.protective_stop_time: float | None = None
        self._power_ready_at: float | None = None  # POWER_ON -> IDLE
        self._release_at: float | None = None  # IDLE -> RUNNING
        self._release_requested = False

    # -- queries ---------------------------------------------------------------------------
    @property
    def robot_mode(self) -> RobotMode:
        return self._robot

    @property
    def safety_mode(self) -> SafetyMode:
        return self._safety

    @property
    def can_move(self) -> bool:
        return self._robot == RobotMode.RUNNING and self._safety in _NORMALISH

    @property
    def powered(self) -> bool:
        return self._robot in _POWERED

    # -- inputs ----------------------------------------------------------------------------
    def handle(self, event: Event, now: float, code: int | None = None, argument: int = 0,
               text: str = "") -> list[Notice]:
        if event in TIMER_EVENTS:
            return [Refused(event, "raised by the machine's own timers only")]
        if event in (Event.POWER_ON, Event.POWER_OFF, Event.BRAKE_RELEASE):
            return self._power_event(event, now)
        allowed, target = _SAFETY_TABLE[event]
        if allowed is not None and self._safety not in allowed:
            return [Refused(event, f"not possible in safety mode {self._safety.name}")]
        if event == Event.UNLOCK_PROTECTIVE_STOP and not self._lockout_over(now):
            return [Refused(event, "within 5 s of the protective stop")]
        notices: list[Notice] = []
        if event in _EVENT_CODES and (event == Event.PROTECTIVE_STOP or self._safety != target):
            c, level, t = _EVENT_CODES[event]
            notices.append(ErrorCode(code if code is not None else c, argument, level, text or t))
        notices += self._safety_step(event)
        if event == Event.PROTECTIVE_STOP:
            self.protective_stop_time = now
        if event in _CUTS_POWER:
            self._cancel_timers()
            notices += self._robot_step(event)
        return notices

    def tick(self, now: float) -> list[Notice]:
        """Fire timed transitions that are due at controller time ``now``."""
        notices: list[Notice] = []
        if self._power_ready_at is not None and now >= self._power_ready_at:
            self._power_ready_at = None
            notices += self._robot_step(Event.POWERED_UP)
            if self._release_requested:
                self._release_at = now + self.brake_release_delay
        if self._release_at is not None and now >= self._release_at:
            self._release_at = None
            self._release_requested = False
            notices += self._robot_step(Event.BRAKES_RELEASED)
        return notices

    def boot_running(self, now: float) -> list[Notice]:
        """``--boot running``: power on and brake release, as the pendant would, with their
        delays elapsed by ``now`` (the boot uptime), so the arm is RUNNING at ``now``."""
        notices = self.handle(Event.POWER_ON, now)
        t = now + self.power_on_delay
        notices += self.tick(t)
        notices += self.handle(Event.BRAKE_RELEASE, t)
        notices += self.tick(t + self.brake_release_delay)
        return notices

    # -- internals -------------------------------------------------------------------------
    def _power_event(self, event: Event, now: float) -> list[Notice]:
        if event == Event.POWER_OFF:
            self._cancel_timers()
            return self._robot_step(event)
        if self._safety in _LATCHED:
            return [Refused(event, f"cannot power on in safety mode {self._safety.name}")]
        notices = self._robot_step(event)
        if notices:  # POWER_OFF -> POWER_ON: powered up after the delay
            self._power_ready_at = now + self.power_on_delay
        if event == Event.BRAKE_RELEASE and self._robot != RobotMode.RUNNING:
            self._release_requested = True
            if self._robot == RobotMode.IDLE and self._release_at is None:
                self._release_at = now + self.brake_release_delay
        return notices

    def _lockout_over(self, now: float) -> bool:
        assert self.protective_stop_time is not None
        return now - self.protective_stop_time >= UNLOCK_LOCKOUT_S - 1e-9

    def _cancel_timers(self) -> None:
        self._power_ready_at = self._release_at = None
        self._release_requested = False

    def _safety_step(self, event: Event) -> list[Notice]:
        """Take ``event``'s safety row (the caller checked that it applies)."""
        target = _SAFETY_TABLE[event][1]
        if target == self._safety:
            return []
        old, self._safety = self._safety, target
        self.protective_stop_time = None
        return [SafetyChanged(old, target, event)]

    def _robot_step(self, event: Event) -> list[Notice]:
        """Take the robot row of (``event``, current mode), if there is one."""
        target = _ROBOT_TABLE.get((event, self._robot))
        if target is None:
            return []
        old, self._robot = self._robot, target
        return [RobotModeChanged(old, target, event)]
