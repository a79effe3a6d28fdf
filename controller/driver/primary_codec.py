"""Primary interface (port 30001) client codec, sans-IO.

Theory of operation
-------------------
The controller sends packages ``int32 length (incl. itself), uint8 type, body``: first a version
message, then a robot state (type 16) every 100 ms and robot messages (type 20) when something
happens. The client sends URScript text (programs and a few keywords), no framing.

``PrimarySession.receive_data`` re-frames the stream and yields events. Robot state is split
into sub-packages (``uint32 length, uint8 type``); robot mode data, joint data, cartesian info,
masterboard and configuration data are decoded, every other sub-package is kept raw and skipped
by its length. A sub-package shorter than its layout is kept raw too (never read past it).
Robot messages (type 20: ``uint64 timestamp, int8 source, uint8 sub-type``) become
Version / Text / Key / ErrorCode / RuntimeException / SafetyMode messages, others ``RobotMessage``.
The only fatal input is a length field outside ``5..MAX_PACKAGE``: framing is lost, close.

There is one state only (STREAMING, or CLOSED after a fatal error): the client never waits for
a reply at this layer; waiting for PROGRAM_XXX_STARTED is the IO layer's business.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass, field
from enum import Enum

from urhil.models.primary import HEADER as _HDR
from urhil.models.primary import (
    KEYWORDS,
    MESSAGE_FORMATS,
    ROBOT_TYPE_OFFSET,
    STATE_FORMATS,
    MessageType,
    PackageType,
    StateType,
)
from urhil.models.primary import MESSAGE_HEADER as _MSG
from urhil.models.primary import SUB_HEADER as _SUB

MAX_PACKAGE = 1 << 20
ROBOT_STATE, ROBOT_MESSAGE = PackageType.ROBOT_STATE, PackageType.ROBOT_MESSAGE

_I32 = struct.Struct(">i")
# The leading fields of each layout the client reads (every version has them).
_MODE = struct.Struct(">" + STATE_FORMATS[StateType.ROBOT_MODE][:12])  # up to speed scaling
_JOINT = struct.Struct(">" + STATE_FORMATS[StateType.JOINT][:8])  # one joint
_POSE = struct.Struct(">6d")  # TCP pose
_POSE2 = struct.Struct(">" + STATE_FORMATS[StateType.CARTESIAN])  # TCP pose and offset
_MASTER = struct.Struct(">" + STATE_FORMATS[StateType.MASTERBOARD][:16])  # up to in_reduced_mode
_VERSION_TAIL = struct.Struct(">" + MESSAGE_FORMATS[MessageType.VERSION])
_KEY = struct.Struct(">" + MESSAGE_FORMATS[MessageType.KEY])
_ERR = struct.Struct(">" + MESSAGE_FORMATS[MessageType.ERROR_CODE])
_RTE = struct.Struct(">" + MESSAGE_FORMATS[MessageType.RUNTIME_EXCEPTION])
_SAFETY = struct.Struct(">" + MESSAGE_FORMATS[MessageType.SAFETY_MODE])


class State(Enum):
    STREAMING = "STREAMING"
    CLOSED = "CLOSED"


TRANSITIONS: dict[tuple[State, str], State] = {
    (State.STREAMING, "package"): State.STREAMING,
    (State.STREAMING, "bad_length"): State.CLOSED,
}


# ------------------------------------------------------------------------------------- sub-packages


@dataclass(slots=True)
class RobotModeData:
    timestamp: int
    real_robot_connected: bool
    real_robot_enabled: bool
    power_on: bool
    emergency_stopped: bool
    protective_stopped: bool
    program_running: bool
    program_paused: bool
    robot_mode: int
    control_mode: int
    target_speed_fraction: float
    speed_scaling: float


@dataclass(slots=True)
class JointData:
    q_actual: tuple[float, ...]
    q_target: tuple[float, ...]
    qd_actual: tuple[float, ...]
    current: tuple[float, ...]
    voltage: tuple[float, ...]
    motor_temperature: tuple[float, ...]
    joint_mode: tuple[int, ...]


@dataclass(slots=True)
class CartesianInfo:
    tcp_pose: tuple[float, ...]
    tcp_offset: tuple[float, ...] | None


@dataclass(slots=True)
class MasterboardData:
    digital_input_bits: int
    digital_output_bits: int
    safety_mode: int
    in_reduced_mode: bool


@dataclass(slots=True)
class RobotState:
    robot_mode: RobotModeData | None = None
    joints: JointData | None = None
    cartesian: CartesianInfo | None = None
    masterboard: MasterboardData | None = None
    robot_type: int | None = None  # from configuration data
    raw: dict[int, bytes] = field(default_factory=dict)  # sub-packages not decoded (by type)


def _robot_mode(p: bytes) -> RobotModeData | None:
    return RobotModeData(*_MODE.unpack_from(p)) if len(p) >= _MODE.size else None


def _joints(p: bytes) -> JointData | None:
    if len(p) < 6 * _JOINT.size:
        return None
    rows = [_JOINT.unpack_from(p, j * _JOINT.size) for j in range(6)]
    cols = list(zip(*rows, strict=True))
    return JointData(cols[0], cols[1], cols[2], cols[3], cols[4], cols[5], tuple(int(x) for x in cols[7]))


def _cartesian(p: bytes) -> CartesianInfo | None:
    if len(p) >= _POSE2.size:
        v = _POSE2.unpack_from(p)
        return CartesianInfo(v[:6], v[6:])
    return CartesianInfo(_POSE.unpack_from(p), None) if len(p) >= _POSE.size else None


def _masterboard(p: bytes) -> MasterboardData | None:
    if len(p) < _MASTER.size:
        return None
    v = _MASTER.unpack_from(p)
    return MasterboardData(v[0], v[1], v[14], bool(v[15]))


def decode_robot_state(body: bytes) -> RobotState:
    st = RobotState()
    pos, end = 0, len(body)
    while end - pos >= 5:
        size, sub = _SUB.unpack_from(body, pos)
        if size < 5 or pos + size > end:
            st.raw[-1] = bytes(body[pos:])  # truncated tail: keep it, read nothing from it
            break
        p = bytes(body[pos + 5:pos + size])
        pos += size
        if sub == StateType.ROBOT_MODE and (m := _robot_mode(p)) is not None:
            st.robot_mode = m
        elif sub == StateType.JOINT and (j := _joints(p)) is not None:
            st.joints = j
        elif sub == StateType.CARTESIAN and (c := _cartesian(p)) is not None:
            st.cartesian = c
        elif sub == StateType.MASTERBOARD and (mb := _masterboard(p)) is not None:
            st.masterboard = mb
        elif sub == StateType.CONFIGURATION and len(p) >= ROBOT_TYPE_OFFSET + _I32.size:
            st.robot_type = _I32.unpack_from(p, ROBOT_TYPE_OFFSET)[0]
        else:
            st.raw[sub] = p
    return st


# ------------------------------------------------------------------------------------ robot messages


@dataclass(slots=True)
class VersionMessage:
    timestamp: int
    source: int
    project: str
    major: int
    minor: int
    bugfix: int
    build: int
    build_date: str


@dataclass(slots=True)
class TextMessage:
    timestamp: int
    source: int
    text: str


@dataclass(slots=True)
class KeyMessage:
    timestamp: int
    source: int
    code: int
    argument: int
    title: str
    text: str


@dataclass(slots=True)
class ErrorCode:
    timestamp: int
    source: int
    code: int
    argument: int
    level: int
    data_type: int
    data: int
    text: str


@dataclass(slots=True)
class RuntimeException:
    timestamp: int
    source: int
    line: int
    column: int
    text: str


@dataclass(slots=True)
class SafetyModeMessage:
    timestamp: int
    source: int
    code: int
    argument: int
    mode: int
    data_type: int


@dataclass(slots=True)
class RobotMessage:
    """A robot message of a sub-type not decoded here (or too short for its layout)."""

    timestamp: int
    source: int
    subtype: int
    body: bytes


@dataclass(slots=True)
class OtherPackage:
    ptype: int
    body: bytes


@dataclass(slots=True)
class ProtocolError:
    reason: str
    fatal: bool = True


Message = VersionMessage | TextMessage | KeyMessage | ErrorCode | RuntimeException | SafetyModeMessage | RobotMessage
Event = RobotState | Message | OtherPackage | ProtocolError


def _s(b: bytes) -> str:
    return b.decode("latin-1")


def decode_robot_message(body: bytes) -> Message:
    ts, src, sub = _MSG.unpack_from(body)
    p = body[_MSG.size:]
    try:
        if sub == MessageType.VERSION:
            n = p[0]
            if n > 127:  # int8 name length
                raise IndexError
            major, minor, bugfix, build = _VERSION_TAIL.unpack_from(p, 1 + n)
            return VersionMessage(ts, src, _s(p[1:1 + n]), major, minor, bugfix, build, _s(p[1 + n + 10:]))
        if sub == MessageType.TEXT:
            return TextMessage(ts, src, _s(p))
        if sub == MessageType.KEY:
            code, arg, n = _KEY.unpack_from(p)
            if len(p) < _KEY.size + n:
                raise IndexError
            return KeyMessage(ts, src, code, arg, _s(p[9:9 + n]), _s(p[9 + n:]))
        if sub == MessageType.ERROR_CODE:
            code, arg, level, dtype, data = _ERR.unpack_from(p)
            return ErrorCode(ts, src, code, arg, level, dtype, data, _s(p[_ERR.size:]))
        if sub == MessageType.RUNTIME_EXCEPTION:
            line, col = _RTE.unpack_from(p)
            return RuntimeException(ts, src, line, col, _s(p[_RTE.size:]))
        if sub == MessageType.SAFETY_MODE:
            code, arg, mode, dtype = _SAFETY.unpack_from(p)
            return SafetyModeMessage(ts, src, code, arg, mode, dtype)
    except (struct.error, IndexError):
        pass
    return RobotMessage(ts, src, sub, bytes(p))


@dataclass
class PrimarySession:
    state: State = State.STREAMING
    _buf: bytearray = field(default_factory=bytearray)

    def receive_data(self, data: bytes) -> list[Event]:
        if self.state is State.CLOSED:
            return []
        buf = self._buf
        buf += data
        events: list[Event] = []
        pos = 0
        while len(buf) - pos >= 5:
            size, ptype = _HDR.unpack_from(buf, pos)
            if not 5 <= size <= MAX_PACKAGE:
                self.state = TRANSITIONS[(self.state, "bad_length")]
                events.append(ProtocolError(f"package length {size}"))
                break
            if len(buf) - pos < size:
                break
            body = bytes(buf[pos + 5:pos + size])
            pos += size
            if ptype == ROBOT_STATE:
                events.append(decode_robot_state(body))
            elif ptype == ROBOT_MESSAGE and len(body) >= _MSG.size:
                events.append(decode_robot_message(body))
            else:
                events.append(OtherPackage(ptype, body))
        del buf[:pos]
        return events


# --------------------------------------------------------------------------------------- to the robot

_DEF = re.compile(r"^(?:def|sec)\s+([A-Za-z_][A-Za-z0-9_]*)\s*\(\s*\)\s*:", re.MULTILINE)


def program_name(text: str) -> str | None:
    """Name of the first ``def``/``sec`` program in ``text`` (column 0), if any."""
    m = _DEF.search(text)
    return m.group(1) if m else None


def encode_script(text: str) -> bytes:
    """URScript as sent on 30001: plain text, always ending in a newline."""
    return (text if text.endswith("\n") else text + "\n").encode("latin-1", "replace")


def encode_keyword(keyword: str) -> bytes:
    if keyword not in KEYWORDS:
        raise ValueError(f"not a controller keyword: {keyword!r}")
    return keyword.encode("ascii") + b"\n"
