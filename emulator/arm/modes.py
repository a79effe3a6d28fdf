"""Robot mode and safety mode of one emulated arm: the one safety state machine.

Theory of operation
-------------------
Two coupled machines, both pure: every input is an ``Event`` plus the controller time ``now``,
every output is a list of ``Notice``s that the arm turns into channel traffic (a safety-mode
message and an error code on the primary interface, the RTDE bits and the dashboard replies all
read the resulting state). Nothing here reads a clock; timed transitions (power-on takes a
moment, brakes take a moment to release) fire from ``tick(now)``.

Robot mode (what ``robotmode`` reports)::

    POWER_OFF --power_on--> POWER_ON --(power_on_delay)--> IDLE
    IDLE --brake_release--> IDLE (releasing) --(brake_release_delay)--> RUNNING
    POWER_OFF --brake_release--> powers on first, then releases: ends in RUNNING
    any --power_off--> POWER_OFF

Safety mode (what ``safetymode`` reports; safety status is the same value here)::

    NORMAL/REDUCED --protective_stop--> PROTECTIVE_STOP   (unlock refused for 5 s)
    PROTECTIVE_STOP --unlock (>= 5 s later)--> NORMAL
    NORMAL/REDUCED --safeguard_stop--> SAFEGUARD_STOP --safeguard_reset--> NORMAL
    any --robot_estop / system_estop--> *_EMERGENCY_STOP, arm power cut (POWER_OFF)
    *_EMERGENCY_STOP --estop_release--> NORMAL, still POWER_OFF: power on again
    any --violation / fault--> VIOLATION / FAULT, power cut; only restart_safety clears them
    any --restart_safety--> NORMAL, POWER_OFF
    NORMAL <--reduced_on / reduced_off--> REDUCED

Power-on is refused while an emergency stop, violation or fault is latched, as on a real arm.
The arm may move only when ``can_move``: RUNNING and NORMAL or REDUCED.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, auto

from urhil.emulator.arm.enums import ReportLevel, RobotMode, SafetyMode
from urhil.models.safety import PROTECTIVE_STOP_LOCKOUT_S as UNLOCK_LOCKOUT_S


class Event(Enum):
    POWER_ON = auto()
    POWER_OFF = auto()
    BRAKE_RELEASE = auto()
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
    REDUCED_ON = auto()
    REDUCED_OFF = auto()


@dataclass(frozen=True)
class SafetyChanged:
    old: SafetyMode
    new: SafetyMode


@dataclass(frozen=True)
class RobotModeChanged:
    old: RobotMode
    new: RobotMode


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

_NORMALISH = (SafetyMode.NORMAL, SafetyMode.REDUCED)
_ESTOPS = (SafetyMode.ROBOT_EMERGENCY_STOP, SafetyMode.SYSTEM_EMERGENCY_STOP)
_LATCHED = _ESTOPS + (SafetyMode.VIOLATION, SafetyMode.FAULT)

# Safety transitions: (event, allowed from) -> to. ``None`` as "from" means any mode.
# Events with side effects on power are listed in _CUTS_POWER.
_SAFETY_TABLE: dict[Event, tuple[tuple[SafetyMode, ...] | None, SafetyMode]] = {
    Event.PROTECTIVE_STOP: (_NORMALISH, SafetyMode.PROTECTIVE_STOP),
    Event.SAFEGUARD_STOP: (_NORMALISH, SafetyMode.SAFEGUARD_STOP),
    Event.SAFEGUARD_RESET: ((SafetyMode.SAFEGUARD_STOP,), SafetyMode.NORMAL),
    Event.ROBOT_ESTOP: (None, SafetyMode.ROBOT_EMERGENCY_STOP),
    Event.SYSTEM_ESTOP: (None, SafetyMode.SYSTEM_EMERGENCY_STOP),
    Event.ESTOP_RELEASE: (_ESTOPS, SafetyMode.NORMAL),
    Event.VIOLATION: (None, SafetyMode.VIOLATION),
    Event.FAULT: (None, SafetyMode.FAULT),
    Event.RESTART_SAFETY: (None, SafetyMode.NORMAL),
    Event.REDUCED_ON: ((SafetyMode.NORMAL,), SafetyMode.REDUCED),
    Event.REDUCED_OFF: ((SafetyMode.REDUCED,), SafetyMode.NORMAL),
}
_CUTS_POWER = {Event.ROBOT_ESTOP, Event.SYSTEM_ESTOP, Event.VIOLATION, Event.FAULT,
               Event.RESTART_SAFETY}

# Error codes that accompany safety events [U: the codes of real pendants; C153/C157 are the
# usual protective-stop codes per UR's stop-recovery guide].
_EVENT_CODES: dict[Event, tuple[int, ReportLevel, str]] = {
    Event.ROBOT_ESTOP: (189, ReportLevel.VIOLATION, "Robot emergency stop"),
    Event.SYSTEM_ESTOP: (188, ReportLevel.VIOLATION, "System emergency stop"),
    Event.SAFEGUARD_STOP: (190, ReportLevel.WARNING, "Safeguard stop"),
    Event.VIOLATION: (50, ReportLevel.VIOLATION, "Safety violation"),
    Event.FAULT: (100, ReportLevel.FAULT, "Fault"),
}


class ModeMachine:
    def __init__(self, robot_mode: RobotMode = RobotMode.POWER_OFF,
                 power_on_delay: float = 0.3, brake_release_delay: float = 1.0) -> None:
        self.robot_mode = robot_mode
        self.safety_mode = SafetyMode.NORMAL
        self.power_on_delay = power_on_delay
        self.brake_release_delay = brake_release_delay
        self.protective_stop_time: float | None = None
        self._power_ready_at: float | None = None  # POWER_ON -> IDLE
        self._release_at: float | None = None  # IDLE -> RUNNING
        self._release_requested = False

    # -- queries ---------------------------------------------------------------------------
    @property
    def can_move(self) -> bool:
        return self.robot_mode == RobotMode.RUNNING and self.safety_mode in _NORMALISH

    @property
    def powered(self) -> bool:
        return self.robot_mode in (RobotMode.POWER_ON, RobotMode.IDLE, RobotMode.RUNNING)

    # -- inputs ----------------------------------------------------------------------------
    def handle(self, event: Event, now: float, code: int | None = None, argument: int = 0,
               text: str = "") -> list[Notice]:
        if event in (Event.POWER_ON, Event.POWER_OFF, Event.BRAKE_RELEASE):
            return self._power_event(event, now)
        if event == Event.UNLOCK_PROTECTIVE_STOP:
            return self._unlock(now)
        allowed, target = _SAFETY_TABLE[event]
        if allowed is not None and self.safety_mode not in allowed:
            return [Refused(event, f"not possible in safety mode {self.safety_mode.name}")]
        notices: list[Notice] = []
        if event == Event.PROTECTIVE_STOP:
            self.protective_stop_time = now
            notices.append(ErrorCode(code if code is not None else 153, argument, ReportLevel.WARNING,
                                     text or "Protective stop"))
        elif event in _EVENT_CODES and self.safety_mode != target:
            c, level, t = _EVENT_CODES[event]
            notices.append(ErrorCode(code if code is not None else c, argument, level, text or t))
        notices += self._set_safety(target)
        if event in _CUTS_POWER:
            notices += self._set_robot(RobotMode.POWER_OFF)
            self._power_ready_at = self._release_at = None
            self._release_requested = False
        return notices

    def tick(self, now: float) -> list[Notice]:
        """Fire timed transitions that are due at controller time ``now``."""
        notices: list[Notice] = []
        if self._power_ready_at is not None and now >= self._power_ready_at:
            self._power_ready_at = None
            notices += self._set_robot(RobotMode.IDLE)
            if self._release_requested:
                self._release_at = now + self.brake_release_delay
        if self._release_at is not None and now >= self._release_at:
            self._release_at = None
            self._release_requested = False
            notices += self._set_robot(RobotMode.RUNNING)
        return notices

    # -- internals -------------------------------------------------------------------------
    def _power_event(self, event: Event, now: float) -> list[Notice]:
        if event == Event.POWER_OFF:
            self._power_ready_at = self._release_at = None
            self._release_requested = False
            return self._set_robot(RobotMode.POWER_OFF)
        if self.safety_mode in _LATCHED:
            return [Refused(event, f"cannot power on in safety mode {self.safety_mode.name}")]
        notices: list[Notice] = []
        if self.robot_mode == RobotMode.POWER_OFF:
            notices += self._set_robot(RobotMode.POWER_ON)
            self._power_ready_at = now + self.power_on_delay
        if event == Event.BRAKE_RELEASE and self.robot_mode != RobotMode.RUNNING:
            self._release_requested = True
            if self.robot_mode == RobotMode.IDLE and self._release_at is None:
                self._release_at = now + self.brake_release_delay
        return notices

    def _unlock(self, now: float) -> list[Notice]:
        if self.safety_mode != SafetyMode.PROTECTIVE_STOP:
            return [Refused(Event.UNLOCK_PROTECTIVE_STOP, "no protective stop to unlock")]
        assert self.protective_stop_time is not None
        if now - self.protective_stop_time < UNLOCK_LOCKOUT_S - 1e-9:
            return [Refused(Event.UNLOCK_PROTECTIVE_STOP, "within 5 s of the protective stop")]
        self.protective_stop_time = None
        return self._set_safety(SafetyMode.NORMAL)

    def _set_safety(self, mode: SafetyMode) -> list[Notice]:
        if mode == self.safety_mode:
            return []
        old, self.safety_mode = self.safety_mode, mode
        if mode != SafetyMode.PROTECTIVE_STOP:
            self.protective_stop_time = None
        return [SafetyChanged(old, mode)]

    def _set_robot(self, mode: RobotMode) -> list[Notice]:
        if mode == self.robot_mode:
            return []
        old, self.robot_mode = self.robot_mode, mode
        return [RobotModeChanged(old, mode)]
