"""Primary / secondary interface facts read by both sides: package, sub-package and message types.

As UR's "Client Interface" guide ("Remote Control Via TCP/IP", the primary and secondary client
interfaces) numbers them. Every package is ``int32 length (header included) | uint8 type | body``,
big-endian. A robot state (type 16) is a row of sub-packages ``uint32 length | uint8 type | body``;
a robot message (type 20) starts ``uint64 timestamp | int8 source | uint8 message type``.
"""

from __future__ import annotations

import struct
from enum import IntEnum

HEADER = struct.Struct(">iB")  # length, package type
SUB_HEADER = struct.Struct(">IB")  # length, sub-package type (robot state)
MESSAGE_HEADER = struct.Struct(">QbB")  # timestamp, source, message type (robot message)


class PackageType(IntEnum):
    DISCONNECT = -1
    MODBUS_INFO = 5
    ROBOT_STATE = 16
    ROBOT_MESSAGE = 20
    HMC_MESSAGE = 22
    SAFETY_SETUP_BROADCAST = 23
    SAFETY_COMPLIANCE_TOLERANCES = 24
    PROGRAM_STATE_MESSAGE = 25


class StateType(IntEnum):
    """Sub-packages of a robot state."""

    ROBOT_MODE = 0
    JOINT = 1
    TOOL = 2
    MASTERBOARD = 3
    CARTESIAN = 4
    KINEMATICS = 5
    CONFIGURATION = 6
    FORCE_MODE = 7
    ADDITIONAL_INFO = 8
    CALIBRATION = 9
    SAFETY_DATA = 10
    TOOL_COMMUNICATION = 11
    TOOL_MODE = 12
    SINGULARITY = 13  # newest e-Series only


class MessageType(IntEnum):
    """Robot messages (the sub-type byte of a type-20 package)."""

    TEXT = 0
    PROGRAM_LABEL = 1
    POPUP = 2
    VERSION = 3
    SAFETY_MODE = 5
    ERROR_CODE = 6
    KEY = 7
    VAR = 8
    REQUEST_VALUE = 9
    RUNTIME_EXCEPTION = 10


# Sub-package bodies (after the 5-byte header) as the newest software sends them; a client reads
# the fields it knows and skips the rest by the length.
STATE_FORMATS: dict[int, str] = {
    # timestamp, 7 flags (connected, enabled, power on, e-stopped, protective stopped, program
    # running, paused), robot mode, control mode, speed fraction, speed scaling, fraction limit, reserved
    StateType.ROBOT_MODE: "Q???????bBdddB",
    # per joint: q actual, q target, qd actual, current, voltage, motor temperature, T micro, mode
    StateType.JOINT: "dddffffB" * 6,
    StateType.CARTESIAN: "12d",  # TCP pose, TCP offset
    StateType.KINEMATICS: "6I24dI",  # checksums, DH theta / a / d / alpha, calibration status
    StateType.CALIBRATION: "6d",
    StateType.MASTERBOARD: "IIBBddbbddffffBBBIBBB",
    StateType.TOOL: "BBddfBffB",
    # joint limits, max speed / acceleration, 5 defaults, DH a / d / alpha / theta, masterboard
    # version, controller box type, robot type, robot sub-type
    StateType.CONFIGURATION: "12d12d5d24d4i",
    StateType.FORCE_MODE: "7d",
    StateType.ADDITIONAL_INFO: "B??B",  # e-Series; CB3 3.2+ sends CB3_ADDITIONAL_INFO
    StateType.SAFETY_DATA: "IBB4d",
    StateType.TOOL_COMMUNICATION: "?IIIff",
    StateType.TOOL_MODE: "BBB",
}
CB3_ADDITIONAL_INFO = "??"
ROBOT_TYPE_OFFSET = struct.calcsize(">12d12d5d24dii")  # of the robot type in configuration data

# Robot message bodies after the 13-byte header, up to their texts.
MESSAGE_FORMATS: dict[int, str] = {
    MessageType.VERSION: "BBii",  # after the project name: major, minor, bugfix, build
    MessageType.KEY: "iiB",  # code, argument, title length
    MessageType.ERROR_CODE: "iiiII",  # code, argument, report level, data type, data
    MessageType.RUNTIME_EXCEPTION: "ii",  # line, column
    MessageType.SAFETY_MODE: "iiBI",  # code, argument, safety mode, report data type
}

# Controller keywords: lines the primary and secondary ports take as a command, not as URScript.
KEYWORDS = frozenset({"power on", "power off", "set robotmode run", "set unlock protective stop",
                      "stop program"})

# The error code a script sent to a read-only port gets (C210: "primary interface is read-only").
READ_ONLY_CODE = 210

# Key message titles that frame a robot program's run.
PROGRAM_STARTED = "PROGRAM_XXX_STARTED"
PROGRAM_STOPPED = "PROGRAM_XXX_STOPPED"
