"""Safety facts both sides read: which safety modes let the arm move, the bits RTDE's
``safety_status_bits`` shows for each safety status, the masks a client tests them with, and the
protective stop's lockout.

Bit meanings: UR's "Real-Time Data Exchange (RTDE) Guide" (``safety_status_bits``); the lockout:
UR's "Dashboard Server" guide (``unlock protective stop`` is refused until 5 s after the stop).
"""

from __future__ import annotations

from urhil.models.ur_enums import SafetyBit, SafetyMode, mask

# A protective stop cannot be unlocked during its first 5 s.
PROTECTIVE_STOP_LOCKOUT_S = 5.0

# The safety modes in which the arm may move.
MOTION_SAFETY_MODES = frozenset({SafetyMode.NORMAL, SafetyMode.REDUCED})
EMERGENCY_STOP_MODES = frozenset({SafetyMode.SYSTEM_EMERGENCY_STOP, SafetyMode.ROBOT_EMERGENCY_STOP})

# The safety *mode* family stops at 11 (UNDEFINED_SAFETY_MODE): a status above it shows, as a mode,
# as the plain stop it is (a three-position-enabling stop is a safeguard stop, ...).
MODE_OF_STATUS: dict[int, SafetyMode] = {
    SafetyMode.AUTOMATIC_MODE_SAFEGUARD_STOP: SafetyMode.SAFEGUARD_STOP,
    SafetyMode.SYSTEM_THREE_POSITION_ENABLING_STOP: SafetyMode.SAFEGUARD_STOP,
    SafetyMode.TP_THREE_POSITION_ENABLING_STOP: SafetyMode.SAFEGUARD_STOP,
    SafetyMode.IMMI_EMERGENCY_STOP: SafetyMode.SYSTEM_EMERGENCY_STOP,
    SafetyMode.IMMI_SAFEGUARD_STOP: SafetyMode.SAFEGUARD_STOP,
    SafetyMode.PROFISAFE_WAITING_FOR_PARAMETERS: SafetyMode.UNDEFINED_SAFETY_MODE,
    SafetyMode.PROFISAFE_AUTOMATIC_MODE_SAFEGUARD_STOP: SafetyMode.SAFEGUARD_STOP,
    SafetyMode.PROFISAFE_SAFEGUARD_STOP: SafetyMode.SAFEGUARD_STOP,
    SafetyMode.PROFISAFE_EMERGENCY_STOP: SafetyMode.SYSTEM_EMERGENCY_STOP,
    SafetyMode.SAFETY_API_SAFEGUARD_STOP: SafetyMode.SAFEGUARD_STOP,
}

# safety_status_bits masks a client tests a state with:
# bit 2 alone: the arm is protective-stopped (unlock through the dashboard after the lockout).
PROTECTIVE_STOP_MASK = mask(SafetyBit.PROTECTIVE_STOPPED)
# bits 5, 6 and 7: an emergency stop of either kind, the system's (an e-stop input of the cell)
# or the robot's (the pendant's button); bit 7 comes with either. It needs its release first.
EMERGENCY_STOP_MASK = mask(SafetyBit.SYSTEM_EMERGENCY_STOPPED, SafetyBit.ROBOT_EMERGENCY_STOPPED,
                           SafetyBit.EMERGENCY_STOPPED)

# The bits of each safety status besides STOPPED_DUE_TO_SAFETY (which every status but NORMAL,
# REDUCED and RECOVERY adds).
_STATUS_BITS: dict[int, tuple[SafetyBit, ...]] = {
    SafetyMode.NORMAL: (SafetyBit.NORMAL,),
    SafetyMode.REDUCED: (SafetyBit.REDUCED,),
    SafetyMode.PROTECTIVE_STOP: (SafetyBit.PROTECTIVE_STOPPED,),
    SafetyMode.RECOVERY: (SafetyBit.RECOVERY,),
    SafetyMode.SAFEGUARD_STOP: (SafetyBit.SAFEGUARD_STOPPED,),
    SafetyMode.AUTOMATIC_MODE_SAFEGUARD_STOP: (SafetyBit.SAFEGUARD_STOPPED,),
    SafetyMode.SYSTEM_EMERGENCY_STOP: (SafetyBit.SYSTEM_EMERGENCY_STOPPED, SafetyBit.EMERGENCY_STOPPED),
    SafetyMode.ROBOT_EMERGENCY_STOP: (SafetyBit.ROBOT_EMERGENCY_STOPPED, SafetyBit.EMERGENCY_STOPPED),
    SafetyMode.VIOLATION: (SafetyBit.VIOLATION,),
    SafetyMode.FAULT: (SafetyBit.FAULT,),
}
_NOT_STOPPED = frozenset({SafetyMode.NORMAL, SafetyMode.REDUCED, SafetyMode.RECOVERY})


def _bits_of(status: int) -> int:
    bits = mask(*_STATUS_BITS.get(status, ()))
    return bits if status in _NOT_STOPPED else bits | mask(SafetyBit.STOPPED_DUE_TO_SAFETY)


_BITS: dict[int, int] = {int(m): _bits_of(m) for m in SafetyMode}


def safety_status_bits(status: int) -> int:
    """RTDE ``safety_status_bits`` of a safety status (``SafetyMode`` value)."""
    bits = _BITS.get(status)
    return bits if bits is not None else _bits_of(status)
