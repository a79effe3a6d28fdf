"""The controller enumerations (one definition for both sides of the wire: ``models.ur_enums``)."""

from urhil.models.ur_enums import (  # noqa: F401
    ControlMode,
    JointMode,
    MessageSource,
    ReportLevel,
    RobotMode,
    RobotStatusBit,
    RuntimeState,
    SafetyBit,
    SafetyMode,
)
