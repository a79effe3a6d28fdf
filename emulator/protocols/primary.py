"""Primary/secondary interface encoders (30001/30002/30011/30012): robot state and robot messages.

Layouts, sizes and values follow UR's "Client Interface" guide ("Remote Control Via TCP/IP": the
primary and secondary client interfaces, robot state and robot messages; ``models.primary`` holds
its numbering), checked against what ur_client_library and python-urx parse and against a URSim
5.8 capture. Everything is big-endian; every package is ``int32 length | uint8 type | body``.

Robot state (type 16) is built once per 10 Hz tick and sent to every client, so it is one
precompiled ``struct.Struct`` per layout: the sub-packages that never change (kinematics info,
configuration data, calibration data, the e-Series internals) are packed once when the encoder is
made and enter the big struct as ``Ns`` blobs; the rest is one argument tuple per tick.

Sub-package sizes (header included) and order are those of the URSim 5.8 capture:
0 robot mode 47, 1 joints 251, 4 cartesian 101, 5 kinematics 225, 9 calibration 53,
3 masterboard 75, 2 tool 37, 6 configuration 445, 7 force mode 61, 8 additional info 9 (CB3: 7),
then e-Series only 10 safety data 43, 11 tool communication 26, 12 tool mode 8.
"""

from __future__ import annotations

import struct
from itertools import chain

from urhil.emulator.arm.enums import JointMode, MessageSource, ReportLevel, SafetyMode
from urhil.emulator.arm.status import ArmStatus
from urhil.models.params import (
    EQ_RADIUS_DEFAULT,
    JOINT_ACCELERATION_DEFAULT,
    JOINT_SPEED_DEFAULT,
    TOOL_ACCELERATION_DEFAULT,
    TOOL_SPEED_DEFAULT,
    RobotParams,
)
from urhil.models.primary import (
    CB3_ADDITIONAL_INFO,
    MESSAGE_FORMATS,
    PROGRAM_STARTED,
    PROGRAM_STOPPED,
    READ_ONLY_CODE,
    STATE_FORMATS,
    MessageType,
    PackageType,
    StateType,
)
from urhil.models.series import SoftwareVersion

ROBOT_STATE = PackageType.ROBOT_STATE
ROBOT_MESSAGE = PackageType.ROBOT_MESSAGE
MAX_PACKAGE = 2000  # python-urx drops anything longer; URCL drops >= 4092


# -- robot state sub-package payload formats (after the 5-byte header) ----------------------------

_FMT = STATE_FORMATS  # the 46-byte robot mode variant drops the final reserved byte
_CB3_ADDITIONAL_INFO = CB3_ADDITIONAL_INFO  # python-urx reads CB3 3.2+'s this way
_STATIC = frozenset({StateType.KINEMATICS, StateType.CALIBRATION, StateType.CONFIGURATION,
                     StateType.SAFETY_DATA, StateType.TOOL_COMMUNICATION, StateType.TOOL_MODE})
_CB3_ORDER = (0, 1, 4, 5, 9, 3, 2, 6, 7, 8)
_E_ORDER = _CB3_ORDER + (10, 11, 12)

# Configuration data: the motion defaults as URSim 5.8 reports them (joint ones to 4 decimals),
# vJoint, aJoint, vTool, aTool, eqRadius; no client checks them.
CONFIG_DEFAULTS = (round(JOINT_SPEED_DEFAULT, 4), round(JOINT_ACCELERATION_DEFAULT, 4), TOOL_SPEED_DEFAULT,
                   TOOL_ACCELERATION_DEFAULT, EQ_RADIUS_DEFAULT)
MASTERBOARD_VERSION = 6  # URSim 5.8; the CB3 value is [U]
CONTROLLER_BOX_TYPE = 4  # URSim 5.8; [U] for other models
ROBOT_SUB_TYPE_CB3, ROBOT_SUB_TYPE_E = 2, 3  # 3 in the capture; 2 for CB3 per a third-party enum [X]
CHECKSUM_UNSET = 0xFFFFFFFF  # kinematics checksum words as URSim sends them
TOOL_MODE_RUNNING, TOOL_MODE_POWER_OFF = 253, int(JointMode.POWER_OFF)

_M32 = 0xFFFFFFFF
_ZERO6 = (0.0,) * 6


def _sub(kind: int, fmt: str, *values: object) -> bytes:
    s = struct.Struct(">IB" + fmt)
    return s.pack(s.size, kind, *values)


def _kinematics(p: RobotParams) -> bytes:
    return _sub(StateType.KINEMATICS, _FMT[StateType.KINEMATICS], *(CHECKSUM_UNSET,) * 6,
                *p.dh_theta, *p.dh_a, *p.dh_d, *p.dh_alpha_reported, 0)  # calibration_status 0


def _configuration(p: RobotParams, e_series: bool) -> bytes:
    limits = chain.from_iterable(zip(p.q_min, p.q_max, strict=True))
    speeds = chain.from_iterable(zip(p.qd_max, p.qdd_max, strict=True))
    sub_type = ROBOT_SUB_TYPE_E if e_series else ROBOT_SUB_TYPE_CB3
    return _sub(StateType.CONFIGURATION, _FMT[StateType.CONFIGURATION], *limits, *speeds, *CONFIG_DEFAULTS,
                *p.dh_a, *p.dh_d, *p.dh_alpha_reported, *p.dh_theta,
                MASTERBOARD_VERSION, CONTROLLER_BOX_TYPE, int(p.robot_type), sub_type)


def _static_packages(p: RobotParams, e_series: bool) -> dict[int, bytes]:
    return {
        StateType.KINEMATICS: _kinematics(p),
        StateType.CALIBRATION: _sub(StateType.CALIBRATION, "6d", *_ZERO6),
        StateType.CONFIGURATION: _configuration(p, e_series),
        StateType.SAFETY_DATA: _sub(StateType.SAFETY_DATA, "IBB4d", 0, 0, 0, 0.0, 0.0, 0.0, 0.0),
        # URSim 5.8: disabled, 115200 baud, no parity, 1 stop bit, idle 1.5 / 3.5 chars
        StateType.TOOL_COMMUNICATION: _sub(StateType.TOOL_COMMUNICATION, "?IIIff", False, 115200, 0, 1, 1.5, 3.5),
        StateType.TOOL_MODE: _sub(StateType.TOOL_MODE, "BBB", 0, 1, 1),
    }


class RobotStateEncoder:
    """Robot-state package (type 16) for one software series and one robot model.

    ``robot_mode_size=46`` leaves out the reserved byte of robot mode data: python-urx 0.11.0
    (PyPI) recognises its protocol only by that length and treats 47 as an unknown firmware
    (it needs exactly 46); URCL reads the byte as an optional remainder, so 46 is safe for it.
    """

    def __init__(self, version: SoftwareVersion, params: RobotParams, *, robot_mode_size: int = 47) -> None:
        if robot_mode_size not in (46, 47):
            raise ValueError("robot mode data is 47 bytes (3.5+, 5.x) or 46 (python-urx 0.11 compatibility)")
        self.e_series = version.is_e_series
        self.params = params
        order = _E_ORDER if self.e_series else _CB3_ORDER
        static = _static_packages(params, self.e_series)
        fmt = [">iB"]
        self._headers: dict[int, tuple[int, int]] = {}
        blobs: list[bytes] = []  # consecutive static packages become one blob
        self._blobs: list[bytes] = []
        for kind in (*order, -1):
            if kind in _STATIC:
                blobs.append(static[kind])
                continue
            if blobs:
                blob = b"".join(blobs)
                fmt.append(f"{len(blob)}s")
                self._blobs.append(blob)
                blobs = []
            if kind < 0:
                break
            body = _FMT[kind]
            if kind == StateType.ROBOT_MODE and robot_mode_size == 46:
                body = body[:-1]
            elif kind == StateType.ADDITIONAL_INFO and not self.e_series:
                body = _CB3_ADDITIONAL_INFO
            fmt.append("IB" + body)
            self._headers[kind] = (struct.calcsize(">IB" + body), kind)
        self._struct = struct.Struct("".join(fmt))
        self.size = self._struct.size
        self._rm_tail: tuple[int, ...] = (0,) if robot_mode_size == 47 else ()

    @property
    def order(self) -> tuple[int, ...]:
        return _E_ORDER if self.e_series else _CB3_ORDER

    def encode(self, s: ArmStatus) -> bytes:
        io, h, blobs = s.io, self._headers, self._blobs
        types, tool_types = io.analog_io_types, io.tool_analog_input_types
        additional = ((int(s.teach_button_pressed), True, False, 1) if self.e_series
                      else (s.teach_button_pressed, True))
        return self._struct.pack(
            self.size, ROBOT_STATE,
            # 0 robot mode data; timestamp in ns of controller time (unit [U], nobody reads it)
            *h[0], controller_timestamp(s), s.is_robot_connected, s.is_real_robot_enabled, s.is_power_on,
            s.is_emergency_stopped, s.is_protective_stopped, s.is_program_running, s.is_program_paused,
            s.robot_mode, s.control_mode, s.speed_slider, s.speed_scaling, s.speed_fraction_limit,
            *self._rm_tail,
            # 1 joint data, interleaved per joint; T_micro is deprecated (0)
            *h[1], *chain.from_iterable(zip(s.q_actual, s.q_target, s.qd_actual, s.current_actual,
                                            s.joint_voltage, s.joint_temperatures, _ZERO6, s.joint_modes, strict=True)),
            # 4 cartesian info
            *h[4], *s.tcp_pose_actual, *s.tcp_offset,
            blobs[0],  # 5 kinematics, 9 calibration
            # 3 masterboard data (no Euromap67)
            *h[3], io.digital_in & _M32, io.digital_out & _M32, types & 1, types >> 1 & 1,
            io.analog_in[0], io.analog_in[1], types >> 2 & 1, types >> 3 & 1, io.analog_out[0], io.analog_out[1],
            s.masterboard_temperature, s.robot_voltage, s.robot_current, io.io_current,
            s.safety_mode, s.safety_mode == SafetyMode.REDUCED, 0, 0, 0, 0, 0,
            # 2 tool data
            *h[2], tool_types & 1, tool_types >> 1 & 1, io.tool_analog_in[0], io.tool_analog_in[1],
            s.robot_voltage, io.tool_output_voltage, io.tool_output_current, io.tool_temperature,
            TOOL_MODE_RUNNING if s.is_power_on else TOOL_MODE_POWER_OFF,
            blobs[1],  # 6 configuration
            # 7 force mode data (wrench, dexterity)
            *h[7], *s.tcp_force_actual, 0.0,
            # 8 additional info: teach button pressed, freedrive button enabled, ...
            *h[8], *additional,
            *blobs[2:],  # e-Series: 10 safety data, 11 tool communication, 12 tool mode
        )


def controller_timestamp(s: ArmStatus) -> int:
    """Controller time in ns, as the robot-mode timestamp of the URSim capture suggests."""
    return max(0, round(s.time * 1e9))


_encoders: dict[tuple[bool, int], tuple[RobotParams, RobotStateEncoder]] = {}


def encode_robot_state(status: ArmStatus, params: RobotParams) -> bytes:
    """One robot-state package; the encoder for (series, params) is built on first use."""
    key = (status.version.is_e_series, id(params))
    hit = _encoders.get(key)
    if hit is None or hit[0] is not params:
        if len(_encoders) > 16:
            _encoders.clear()
        hit = (params, RobotStateEncoder(status.version, params))
        _encoders[key] = hit
    return hit[1].encode(status)


# -- robot messages (type 20) -------------------------------------------------------------------

_MSG_HEAD = struct.Struct(">iBQbB")  # length, 20, timestamp, source, message type
PROJECT_NAME = b"URControl"
BUILD_DATE = b"01-01-2024, 00:00:00"  # DD-MM-YYYY, hh:mm:ss; no client reads it
_VERSION_BODY = struct.Struct(">" + MESSAGE_FORMATS[MessageType.VERSION])
_SAFETY_MODE = struct.Struct(">" + MESSAGE_FORMATS[MessageType.SAFETY_MODE])
_ERROR_CODE = struct.Struct(">" + MESSAGE_FORMATS[MessageType.ERROR_CODE])
_I32 = struct.Struct(">i")
_TWO_INTS = struct.Struct(">" + MESSAGE_FORMATS[MessageType.RUNTIME_EXCEPTION])
_TWO_UINTS = struct.Struct(">II")
_POPUP = struct.Struct(">II???B")
_KEY = struct.Struct(">" + MESSAGE_FORMATS[MessageType.KEY])
_REPORT_DATA = {2: struct.Struct(">i"), 3: struct.Struct(">f")}
_REPORT_DATA_DEFAULT = struct.Struct(">I")


def _message(kind: int, body: bytes, text: str | bytes, timestamp: int, source: int) -> bytes:
    raw = text.encode("utf-8", "replace") if isinstance(text, str) else text
    room = MAX_PACKAGE - _MSG_HEAD.size - len(body)
    if len(raw) > room:  # keep every package parseable by every client
        raw = raw[:max(0, room)]
    size = _MSG_HEAD.size + len(body) + len(raw)
    return _MSG_HEAD.pack(size, ROBOT_MESSAGE, timestamp, source, kind) + body + raw


def _i32(v: int) -> int:
    """Wrap to a signed 32-bit value (the caller's number, as the wire can carry it)."""
    v = int(v) & _M32
    return v - (1 << 32) if v & 0x80000000 else v


def _title(title: str) -> bytes:
    return title.encode("utf-8", "replace")[:255]  # uint8 length field


def encode_version_message(status: ArmStatus, *, timestamp: int = 0) -> bytes:
    """Version message (sub-type 3), the first package on every primary/secondary connection."""
    v = status.version
    body = (bytes((len(PROJECT_NAME),)) + PROJECT_NAME
            + _VERSION_BODY.pack(v.major & 0xFF, v.minor & 0xFF, v.bugfix, v.build))
    return _message(MessageType.VERSION, body, BUILD_DATE, timestamp, MessageSource.ROBOTINTERFACE)


def encode_text_message(text: str, *, timestamp: int = 0, source: int = MessageSource.RTMACHINE) -> bytes:
    """``textmsg()`` output (sub-type 0)."""
    return _message(MessageType.TEXT, b"", text, timestamp, source)


def encode_program_label(label_id: int, text: str, *, timestamp: int = 0,
                         source: int = MessageSource.RTMACHINE) -> bytes:
    return _message(MessageType.PROGRAM_LABEL, _I32.pack(_i32(label_id)), text, timestamp, source)


def encode_popup(title: str, text: str, *, request_id: int = 0, requested_type: int = 8, warning: bool = False,
                 error: bool = False, blocking: bool = False, timestamp: int = 0,
                 source: int = MessageSource.RTMACHINE) -> bytes:
    """Popup (sub-type 2); requested_type 8 = plain popup."""
    t = _title(title)
    body = _POPUP.pack(request_id & _M32, requested_type & _M32, warning, error, blocking, len(t)) + t
    return _message(MessageType.POPUP, body, text, timestamp, source)


def encode_safety_mode_message(mode: int, *, code: int = 0, argument: int = 0, report_data_type: int = 0,
                               report_data: int | float = 0, timestamp: int = 0,
                               source: int = MessageSource.RTMACHINE) -> bytes:
    """Safety-mode change (sub-type 5); send one with NORMAL when a stop clears."""
    if report_data_type == 3:
        data: int | float = float(report_data)
    else:
        data = _i32(int(report_data)) if report_data_type == 2 else int(report_data) & _M32
    packer = _REPORT_DATA.get(report_data_type, _REPORT_DATA_DEFAULT)
    body = _SAFETY_MODE.pack(_i32(code), _i32(argument), mode & 0xFF, report_data_type & _M32) + packer.pack(data)
    return _message(MessageType.SAFETY_MODE, body, b"", timestamp, source)


def encode_error_code(code: int, argument: int, level: int, text: str = "", *, data_type: int = 0,
                      data: int = 0, timestamp: int = 0, source: int = MessageSource.CONTROLLER) -> bytes:
    """Error code message (sub-type 6): the C<code>A<argument> reports."""
    body = _ERROR_CODE.pack(_i32(code), _i32(argument), _i32(level), data_type & _M32, data & _M32)
    return _message(MessageType.ERROR_CODE, body, text, timestamp, source)




def encode_read_only_error(*, timestamp: int = 0) -> bytes:
    """C210 for script sent to a read-only port or in local control (level VIOLATION as URCL's fake server)."""
    return encode_error_code(READ_ONLY_CODE, 0, ReportLevel.VIOLATION,
                             "C210A0: Interface is read-only; script not accepted", timestamp=timestamp)


def encode_key_message(title: str, text: str, *, code: int = 0, argument: int = 0, timestamp: int = 0,
                       source: int = MessageSource.ROBOTINTERFACE) -> bytes:
    """Key message (sub-type 7), e.g. ``PROGRAM_XXX_STARTED`` / the program name."""
    t = _title(title)
    return _message(MessageType.KEY, _KEY.pack(_i32(code), _i32(argument), len(t)) + t, text, timestamp, source)


def encode_program_started(name: str, *, timestamp: int = 0) -> bytes:
    return encode_key_message(PROGRAM_STARTED, name, timestamp=timestamp)


def encode_program_stopped(name: str, *, timestamp: int = 0) -> bytes:
    return encode_key_message(PROGRAM_STOPPED, name, timestamp=timestamp)


def encode_request_value(request_id: int, requested_type: int, text: str, *, timestamp: int = 0,
                         source: int = MessageSource.RTMACHINE) -> bytes:
    """Request value (sub-type 9), from ``request_*_from_primary_client``."""
    return _message(MessageType.REQUEST_VALUE, _TWO_UINTS.pack(request_id & _M32, requested_type & _M32),
                    text, timestamp, source)


def encode_runtime_exception(line: int, column: int, text: str, *, timestamp: int = 0,
                             source: int = MessageSource.RTMACHINE) -> bytes:
    """Runtime exception (sub-type 10): 1-based line/column in the sent text, e.g.
    ``compile_error_name_not_found:calldoesntexist:``."""
    return _message(MessageType.RUNTIME_EXCEPTION, _TWO_INTS.pack(_i32(line), _i32(column)), text, timestamp, source)
