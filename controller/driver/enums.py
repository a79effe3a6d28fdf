"""Controller enumerations: the wire ones come from ``models`` (shared facts of the UR interfaces)."""

from __future__ import annotations

from urhil.models.dashboard import ProgramState  # noqa: F401
from urhil.models.ur_enums import RobotMode, RuntimeState, SafetyMode  # noqa: F401
