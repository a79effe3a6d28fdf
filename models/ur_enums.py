"""UR controller enumerations, as the real controller numbers them on every channel.

Facts of the UR interfaces, shared by both sides of the wire: the emulator reports them and the
controller's driver reads them (neither imports the other; both read ``models/``). Values are
the wire values of RTDE, the primary and real-time interfaces; names are what the dashboard
prints (``RobotMode.RUNNING.name == "RUNNING"``).
"""

from enum import IntEnum


class RobotMode(IntEnum):
    NO_CONTROLLER = -1
    DISCONNECTED = 0
    CONFIRM_SAFETY = 1
    BOOTING = 2
    POWER_OFF = 3
    POWER_ON = 4
    IDLE = 5
    BACKDRIVE = 6
    RUNNING = 7
    UPDATING_FIRMWARE = 8


class SafetyMode(IntEnum):
    """Safety mode (1-11) and safety status (adds 12+), one family.

    The mode stops at 11: a status above shows, as a mode, as the plain stop it is
    (``models.safety.MODE_OF_STATUS``). 17-22 are the newest e-Series' PROFIsafe and safety-API
    stops, which the dashboard's ``safetystatus`` prints.
    """

    NORMAL = 1
    REDUCED = 2
    PROTECTIVE_STOP = 3
    RECOVERY = 4
    SAFEGUARD_STOP = 5
    SYSTEM_EMERGENCY_STOP = 6
    ROBOT_EMERGENCY_STOP = 7
    VIOLATION = 8
    FAULT = 9
    VALIDATE_JOINT_ID = 10
    UNDEFINED_SAFETY_MODE = 11
    AUTOMATIC_MODE_SAFEGUARD_STOP = 12
    SYSTEM_THREE_POSITION_ENABLING_STOP = 13
    TP_THREE_POSITION_ENABLING_STOP = 14
    IMMI_EMERGENCY_STOP = 15
    IMMI_SAFEGUARD_STOP = 16
    PROFISAFE_WAITING_FOR_PARAMETERS = 17
    PROFISAFE_AUTOMATIC_MODE_SAFEGUARD_STOP = 18
    PROFISAFE_SAFEGUARD_STOP = 19
    PROFISAFE_EMERGENCY_STOP = 20
    SAFETY_API_SAFEGUARD_STOP = 22


class RuntimeState(IntEnum):
    """RTDE ``runtime_state`` (also the real-time "program state")."""

    STOPPING = 0
    STOPPED = 1
    PLAYING = 2
    PAUSING = 3
    PAUSED = 4
    RESUMING = 5


class JointMode(IntEnum):
    RESET = 235
    SHUTTING_DOWN = 236
    PART_D_CALIBRATION = 237
    BACKDRIVE = 238
    POWER_OFF = 239
    READY_FOR_POWER_OFF = 240
    NOT_RESPONDING = 245
    MOTOR_INITIALISATION = 246
    BOOTING = 247
    PART_D_CALIBRATION_ERROR = 248
    BOOTLOADER = 249
    CALIBRATION = 250
    VIOLATION = 251
    FAULT = 252
    RUNNING = 253
    IDLE = 255


class ControlMode(IntEnum):
    POSITION = 0
    TEACH = 1
    FORCE = 2
    TORQUE = 3


class ReportLevel(IntEnum):
    DEBUG = 0
    INFO = 1
    WARNING = 2
    VIOLATION = 3
    FAULT = 4
    CRITICAL_FAULT = 5


class MessageSource(IntEnum):
    """``source`` byte of primary-interface robot messages (type 20)."""

    ROBOTINTERFACE = -2
    RTMACHINE = -3
    SIMULATED_ROBOT = -4
    GUI = -5
    CONTROLLER = 7
    RTDE = 8
    SAFETY_PROCESSOR_UA = 20
    SAFETY_PROCESSOR_UB = 30


class SafetyBit(IntEnum):
    """Bit numbers of RTDE ``safety_status_bits`` (``models.safety`` says which are set when)."""

    NORMAL = 0
    REDUCED = 1
    PROTECTIVE_STOPPED = 2
    RECOVERY = 3
    SAFEGUARD_STOPPED = 4
    SYSTEM_EMERGENCY_STOPPED = 5
    ROBOT_EMERGENCY_STOPPED = 6
    EMERGENCY_STOPPED = 7
    VIOLATION = 8
    FAULT = 9
    STOPPED_DUE_TO_SAFETY = 10


class RobotStatusBit(IntEnum):
    """Bit numbers of RTDE ``robot_status_bits``."""

    POWER_ON = 0
    PROGRAM_RUNNING = 1
    TEACH_BUTTON_PRESSED = 2
    POWER_BUTTON_PRESSED = 3


def mask(*bits: int) -> int:
    """The word with these bit numbers set: ``mask(SafetyBit.NORMAL) == 1``."""
    word = 0
    for b in bits:
        word |= 1 << int(b)
    return word


_POWER_ON = mask(RobotStatusBit.POWER_ON)
_PROGRAM_RUNNING = mask(RobotStatusBit.PROGRAM_RUNNING)
_TEACH_BUTTON = mask(RobotStatusBit.TEACH_BUTTON_PRESSED)
_POWER_BUTTON = mask(RobotStatusBit.POWER_BUTTON_PRESSED)


def robot_status_bits(power_on: bool, program_running: bool, teach_button: bool, power_button: bool) -> int:
    """RTDE ``robot_status_bits`` from the four states it reports."""
    return ((_POWER_ON if power_on else 0) | (_PROGRAM_RUNNING if program_running else 0)
            | (_TEACH_BUTTON if teach_button else 0) | (_POWER_BUTTON if power_button else 0))
