"""Controller enumerations: the wire ones come from ``models.ur_enums`` (shared facts of the UR
interfaces); ``ProgramState`` is the driver's own reading of the dashboard's ``programState``."""

from __future__ import annotations

from enum import IntEnum

from urhil.models.ur_enums import RobotMode, RuntimeState, SafetyMode  # noqa: F401


class ProgramState(IntEnum):
    """Dashboard ``programState`` words (values are arbitrary)."""

    STOPPED = 0
    PLAYING = 1
    PAUSED = 2
