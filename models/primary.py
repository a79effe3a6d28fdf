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


# Controller keywords: lines the primary and secondary ports take as a command, not as URScript.
KEYWORDS = frozenset({"power on", "power off", "set robotmode run", "set unlock protective stop",
                      "stop program"})

# The error code a script sent to a read-only port gets (C210: "primary interface is read-only").
READ_ONLY_CODE = 210

# Key message titles that frame a robot program's run.
PROGRAM_STARTED = "PROGRAM_XXX_STARTED"
PROGRAM_STOPPED = "PROGRAM_XXX_STOPPED"
