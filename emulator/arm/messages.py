"""Events an arm reports on its primary interface (robot messages, type 20).

The arm queues these as plain data; the primary service encodes them for every connected
primary client (never for secondary ones), stamped with the controller time they happened at.
"""

from __future__ import annotations

from dataclasses import dataclass

from urhil.emulator.arm.enums import ReportLevel, SafetyMode


@dataclass(frozen=True)
class TextMessage:
    text: str


@dataclass(frozen=True)
class KeyMessage:
    title: str  # e.g. PROGRAM_XXX_STARTED
    text: str  # e.g. the program name
    code: int = 0
    argument: int = 0


@dataclass(frozen=True)
class ErrorCodeMessage:
    code: int
    argument: int
    level: ReportLevel
    text: str


@dataclass(frozen=True)
class SafetyModeMessage:
    mode: SafetyMode
    code: int = 0
    argument: int = 0
    level: ReportLevel = ReportLevel.INFO


@dataclass(frozen=True)
class RuntimeExceptionMessage:
    line: int
    column: int
    text: str


@dataclass(frozen=True)
class PopupMessage:
    title: str
    text: str
    warning: bool = False
    error: bool = False
    blocking: bool = False


RobotMessage = (TextMessage | KeyMessage | ErrorCodeMessage | SafetyModeMessage
                | RuntimeExceptionMessage | PopupMessage)


@dataclass(frozen=True)
class Stamped:
    """A robot message with the controller time (s) it was raised at."""

    time: float
    message: RobotMessage
