"""scapy layers of the UR controller protocols, written from the protocol references.

Theory of operation
-------------------
One ``Packet`` class per message; every multi-byte number is big-endian. A message layer's
``extract_padding`` cuts it at its own length, so the ``*Segment`` containers (a
``PacketListField`` of messages) dissect a TCP segment that carries several messages, and the
segments are bound to the standard ports with ``bind_layers(TCP, ...)``. That per-packet binding
only sees whole messages that a segment happens to hold: a message split across segments, an
RTDE data package (its layout is the recipe from the setup exchange) or a reverse socket whose
flavour the port does not tell need ``emulator.capture.decode``, which reassembles the streams
and calls these classes on whole messages.

Directions are named from the robot: *ToRobot* is PC -> controller, *FromRobot* the reverse.
The reverse sockets are the ones a robot program opens to the PC: ur_client_library's
(reverse 8 x int32, trajectory 21 x int32, script command 28 x int32; results int32) and the
urhil driver's (command 8 x int32, trajectory point 14 x int32, script command 8 x int32).
"""

# scapy's annotations type every field default as int and fields_desc as invariant lists:
# mypy: disable-error-code="arg-type, list-item, misc"
from __future__ import annotations

import struct
from enum import IntEnum
from typing import Any

from scapy.fields import (
    ByteEnumField,
    ByteField,
    ConditionalField,
    Field,
    FieldLenField,
    FieldListField,
    IEEEDoubleField,
    IEEEFloatField,
    IntField,
    LongField,
    PacketListField,
    ShortField,
    SignedByteField,
    SignedIntEnumField,
    SignedIntField,
    StrField,
    StrLenField,
)
from scapy.layers.inet import TCP
from scapy.packet import Packet, bind_layers
from urhil.models import primary, realtime, rtde
from urhil.models.ports import PORTS
from urhil.models.primary import MessageType, StateType
from urhil.models.ur_enums import ReportLevel, RobotMode, RuntimeState, SafetyMode


# ---------------------------------------------------------------------------------------- enums
def _names(enum: type[IntEnum]) -> dict[int, str]:
    return {int(m): m.name for m in enum}


ROBOT_MODES = _names(RobotMode)
SAFETY_MODES = _names(SafetyMode)
RUNTIME_STATES = _names(RuntimeState)
REPORT_LEVELS = _names(ReportLevel)
RTDE_TYPES = _names(rtde.PackageType)
RTDE_LEVELS = _names(rtde.MessageLevel)
PRIMARY_TYPES = _names(primary.PackageType)
# The sub-package and message names these captures print (snake case, "robot_message.key").
STATE_TYPES = {StateType.ROBOT_MODE: "robot_mode_data", StateType.JOINT: "joint_data",
               StateType.TOOL: "tool_data", StateType.MASTERBOARD: "masterboard_data",
               StateType.CARTESIAN: "cartesian_info", StateType.KINEMATICS: "kinematics_info",
               StateType.CONFIGURATION: "configuration_data", StateType.FORCE_MODE: "force_mode_data",
               StateType.ADDITIONAL_INFO: "additional_info", StateType.CALIBRATION: "calibration_data",
               StateType.SAFETY_DATA: "safety_data", StateType.TOOL_COMMUNICATION: "tool_communication_info",
               StateType.TOOL_MODE: "tool_mode_info", StateType.SINGULARITY: "singularity_info"}
MESSAGE_TYPES = {int(m): m.name.lower() for m in MessageType}
URCL_CONTROL_MODES = {-2: "STOPPED", -1: "UNINITIALIZED", 0: "IDLE", 1: "SERVOJ", 2: "SPEEDJ",
                      3: "FORWARD", 4: "SPEEDL", 5: "POSE", 6: "FREEDRIVE", 7: "TOOL_IN_CONTACT",
                      8: "TORQUE"}
URCL_MOTION_TYPES = {0: "MOVEJ", 1: "MOVEL", 2: "MOVEP", 3: "MOVEC", 4: "OPTIMOVEJ",
                     5: "OPTIMOVEL", 6: "MOVEJ_POSE", 7: "MOVEL_JOINT", 8: "MOVEP_JOINT",
                     9: "MOVEC_JOINT", 10: "MOVEC_JOINT_POSE", 11: "MOVEC_POSE_JOINT",
                     12: "OPTIMOVEJ_POSE", 13: "OPTIMOVEL_JOINT", 51: "SPLINE"}
URCL_SCRIPT_COMMANDS = {0: "ZERO_FTSENSOR", 1: "SET_PAYLOAD", 2: "SET_TOOL_VOLTAGE",
                        3: "START_FORCE_MODE", 4: "END_FORCE_MODE", 5: "START_TOOL_CONTACT",
                        6: "END_TOOL_CONTACT", 7: "SET_FRICTION_COMPENSATION",
                        8: "FT_RTDE_INPUT_ENABLE", 9: "SET_GRAVITY", 10: "SET_TCP_OFFSET",
                        11: "SET_FRICTION_SCALES", 12: "SET_TARGET_PAYLOAD"}
URCL_RESULTS = {0: "SUCCESS", 1: "CANCELED", 2: "FAILURE"}
URHIL_MODES = {-1: "STOP", 0: "NOOP", 1: "IDLE", 2: "SERVOJ", 3: "SPEEDJ", 4: "TRAJECTORY"}
URHIL_SCRIPT_COMMANDS = {1: "SET_PAYLOAD", 2: "SET_TCP", 3: "ZERO_FTSENSOR", 4: "SET_TOOL_VOLTAGE",
                         5: "SET_GRAVITY"}


# ---------------------------------------------------------------------------------------- helpers
def _doubles(name: str, n: int) -> FieldListField:
    return FieldListField(name, [0.0] * n, IEEEDoubleField("", 0.0), count_from=lambda p, n=n: n)


def _ints(name: str, n: int) -> FieldListField:
    return FieldListField(name, [0] * n, SignedIntField("", 0), count_from=lambda p, n=n: n)


class _Sized(Packet):
    """A message whose first field is its total length (``_hdr`` bytes counted before the body)."""

    _hdr = 0

    def extract_padding(self, s: bytes) -> tuple[bytes, bytes]:
        n = max(int(self.getfieldval(self.fields_desc[0].name) or 0) - self._hdr, 0)
        return s[:n], s[n:]

    def post_build(self, p: bytes, pay: bytes) -> bytes:
        f = self.fields_desc[0]
        if self.getfieldval(f.name) is None:
            n = len(p) + len(pay)
            p = struct.pack(f.fmt, n) + p[f.sz:]
        return p + pay


class _Fixed(Packet):
    """A fixed-size message in a stream of them (reverse sockets)."""

    def extract_padding(self, s: bytes) -> tuple[bytes, bytes]:
        return b"", s


# ---------------------------------------------------------------------------------------- RTDE
class RTDEToRobot(_Sized):
    name = "RTDE (to robot)"
    _hdr = 3
    fields_desc = [ShortField("size", None), ByteEnumField("type", 0, RTDE_TYPES)]


class RTDEFromRobot(_Sized):
    name = "RTDE (from robot)"
    _hdr = 3
    fields_desc = [ShortField("size", None), ByteEnumField("type", 0, RTDE_TYPES)]


class RTDERequestProtocolVersion(Packet):
    name = "RTDE request protocol version"
    fields_desc = [ShortField("protocol_version", 2)]


class RTDEAccepted(Packet):
    name = "RTDE accepted"
    fields_desc = [ByteField("accepted", 1)]


class RTDEURControlVersion(Packet):
    name = "RTDE URControl version"
    fields_desc = [IntField("major", 0), IntField("minor", 0), IntField("bugfix", 0),
                   IntField("build_number", 0)]


class RTDETextMessage(Packet):
    """Protocol 2 (both directions): length-prefixed message and source, then the level."""

    name = "RTDE text message"
    fields_desc = [FieldLenField("message_length", None, length_of="message", fmt="B"),
                   StrLenField("message", b"", length_from=lambda p: p.message_length),
                   FieldLenField("source_length", None, length_of="source", fmt="B"),
                   StrLenField("source", b"", length_from=lambda p: p.source_length),
                   ByteEnumField("warning_level", 3, RTDE_LEVELS)]


class RTDETextMessageV1(Packet):
    name = "RTDE text message (protocol 1)"
    fields_desc = [ByteEnumField("warning_level", 3, RTDE_LEVELS), StrField("message", b"")]


class RTDESetupOutputs(Packet):
    name = "RTDE setup outputs (protocol 2)"
    fields_desc = [IEEEDoubleField("output_frequency", 125.0), StrField("variables", b"")]


class RTDESetupOutputsV1(Packet):
    name = "RTDE setup outputs (protocol 1)"
    fields_desc = [StrField("variables", b"")]


class RTDESetupInputs(Packet):
    name = "RTDE setup inputs"
    fields_desc = [StrField("variables", b"")]


class RTDESetupReply(Packet):
    """Reply to O (protocol 2) or I: the recipe id, then the type of each variable."""

    name = "RTDE setup reply"
    fields_desc = [ByteField("recipe_id", 0), StrField("types", b"")]


class RTDESetupOutputsReplyV1(Packet):
    name = "RTDE setup outputs reply (protocol 1)"
    fields_desc = [StrField("types", b"")]


class RTDEDataPackage(Packet):
    """A data package before its recipe is known: the id and the packed fields."""

    name = "RTDE data package"
    fields_desc = [ByteField("recipe_id", 0), StrField("data", b"")]


def _bind(lower: type[Packet], field_name: str, pairs: list[tuple[type[Packet], int]]) -> None:
    for cls, value in pairs:
        bind_layers(lower, cls, **{field_name: value})


_R = rtde.PackageType
_bind(RTDEToRobot, "type", [(RTDERequestProtocolVersion, _R.REQUEST_PROTOCOL_VERSION),
                            (RTDETextMessage, _R.TEXT_MESSAGE), (RTDESetupOutputs, _R.CONTROL_PACKAGE_SETUP_OUTPUTS),
                            (RTDESetupInputs, _R.CONTROL_PACKAGE_SETUP_INPUTS),
                            (RTDEDataPackage, _R.DATA_PACKAGE)])
_bind(RTDEFromRobot, "type", [(RTDEAccepted, _R.REQUEST_PROTOCOL_VERSION),
                              (RTDEURControlVersion, _R.GET_URCONTROL_VERSION),
                              (RTDETextMessage, _R.TEXT_MESSAGE), (RTDESetupReply, _R.CONTROL_PACKAGE_SETUP_OUTPUTS),
                              (RTDESetupReply, _R.CONTROL_PACKAGE_SETUP_INPUTS),
                              (RTDEAccepted, _R.CONTROL_PACKAGE_START),
                              (RTDEAccepted, _R.CONTROL_PACKAGE_PAUSE), (RTDEDataPackage, _R.DATA_PACKAGE)])

# The scapy field of one element, by struct code (models.rtde.TYPES); BOOL reads as a byte.
_ELEMENT_FIELDS: dict[str, Any] = {
    "?": lambda n: ByteField(n, 0), "B": lambda n: ByteField(n, 0), "I": lambda n: IntField(n, 0),
    "i": lambda n: SignedIntField(n, 0), "Q": lambda n: LongField(n, 0), "d": lambda n: IEEEDoubleField(n, 0.0),
}


def rtde_field(name: str, type_: str) -> Field:
    """The scapy field of an RTDE variable of this wire type."""
    t = rtde.TYPES[type_]
    element = _ELEMENT_FIELDS[t.code]
    if t.count == 1:
        return element(name)
    zero = 0.0 if t.code == "d" else 0
    return FieldListField(name, [zero] * t.count, element(""), count_from=lambda p, n=t.count: n)


_recipe_classes: dict[tuple, type[Packet]] = {}


def recipe_class(names: tuple[str, ...], types: tuple[str, ...], with_id: bool = True) -> type[Packet]:
    """The ``Packet`` class of a data package of this recipe (cached)."""
    key = (names, types, with_id)
    cls = _recipe_classes.get(key)
    if cls is None:
        fields: list[Field] = [ByteField("recipe_id", 0)] if with_id else []
        for n, t in zip(names, types, strict=True):
            fields.append(rtde_field(recipe_field_name(n), t))
        cls = type(f"RTDERecipe{len(_recipe_classes) + 1}", (Packet,),
                   {"name": "RTDE data package (recipe)", "fields_desc": fields})
        _recipe_classes[key] = cls
    return cls


_RESERVED = frozenset(dir(Packet))


def recipe_field_name(name: str) -> str:
    """The field name of an RTDE variable (``payload`` would shadow ``Packet.payload``)."""
    return name + "_" if name in _RESERVED else name


def recipe_size(types: tuple[str, ...]) -> int | None:
    try:
        return sum(rtde.TYPES[t].size for t in types)
    except KeyError:
        return None


# ---------------------------------------------------------------------------------------- primary
class URPrimary(_Sized):
    name = "UR primary/secondary package"
    _hdr = 5
    fields_desc = [SignedIntField("length", None), ByteEnumField("type", 16, PRIMARY_TYPES)]


class RobotStateSub(_Sized):
    name = "robot state sub-package"
    _hdr = 5
    fields_desc = [IntField("length", None), ByteEnumField("subtype", 0, STATE_TYPES)]


class RobotState(Packet):
    name = "robot state"
    fields_desc = [PacketListField("subpackages", [], RobotStateSub)]


def _since(end: int):
    return lambda p: p.underlayer is not None and (p.underlayer.length or 0) >= end


class RobotModeData(Packet):
    name = "robot mode data"
    fields_desc = [LongField("timestamp", 0), ByteField("is_real_robot_connected", 1),
                   ByteField("is_real_robot_enabled", 1), ByteField("is_robot_power_on", 0),
                   ByteField("is_emergency_stopped", 0), ByteField("is_protective_stopped", 0),
                   ByteField("is_program_running", 0), ByteField("is_program_paused", 0),
                   SignedByteField("robot_mode", 0), ByteField("control_mode", 0),
                   IEEEDoubleField("target_speed_fraction", 0.0), IEEEDoubleField("speed_scaling", 0.0),
                   ConditionalField(IEEEDoubleField("target_speed_fraction_limit", 0.0), _since(46)),
                   ConditionalField(ByteField("reserved", 0), _since(47))]


class JointEntry(Packet):
    name = "joint"
    fields_desc = [IEEEDoubleField("q_actual", 0.0), IEEEDoubleField("q_target", 0.0),
                   IEEEDoubleField("qd_actual", 0.0), IEEEFloatField("I_actual", 0.0),
                   IEEEFloatField("V_actual", 0.0), IEEEFloatField("T_motor", 0.0),
                   IEEEFloatField("T_micro", 0.0), ByteField("joint_mode", 253)]

    def extract_padding(self, s: bytes) -> tuple[bytes, bytes]:
        return b"", s


class JointData(Packet):
    name = "joint data"
    fields_desc = [PacketListField("joints", [], JointEntry, count_from=lambda p: 6)]


class ToolData(Packet):
    name = "tool data"
    fields_desc = [ByteField("analog_input_range2", 0), ByteField("analog_input_range3", 0),
                   IEEEDoubleField("analog_input2", 0.0), IEEEDoubleField("analog_input3", 0.0),
                   IEEEFloatField("tool_voltage_48v", 0.0), ByteField("tool_output_voltage", 0),
                   IEEEFloatField("tool_current", 0.0), IEEEFloatField("tool_temperature", 0.0),
                   ByteField("tool_mode", 253)]


def _euromap(p: Packet) -> bool:
    return bool(getattr(p, "euromap67_installed", 0))


def _mb_since(end: int):
    return lambda p: (p.underlayer is not None
                      and (p.underlayer.length or 0) >= end + (16 if _euromap(p) else 0))


class MasterboardData(Packet):
    name = "masterboard data"
    fields_desc = [IntField("digital_input_bits", 0), IntField("digital_output_bits", 0),
                   ByteField("analog_input_range0", 0), ByteField("analog_input_range1", 0),
                   IEEEDoubleField("analog_input0", 0.0), IEEEDoubleField("analog_input1", 0.0),
                   SignedByteField("analog_output_domain0", 0),
                   SignedByteField("analog_output_domain1", 0),
                   IEEEDoubleField("analog_output0", 0.0), IEEEDoubleField("analog_output1", 0.0),
                   IEEEFloatField("masterboard_temperature", 0.0),
                   IEEEFloatField("robot_voltage_48v", 0.0), IEEEFloatField("robot_current", 0.0),
                   IEEEFloatField("master_io_current", 0.0),
                   ByteEnumField("safety_mode", 1, SAFETY_MODES), ByteField("in_reduced_mode", 0),
                   ByteField("euromap67_installed", 0),
                   ConditionalField(IntField("euromap_input_bits", 0), _euromap),
                   ConditionalField(IntField("euromap_output_bits", 0), _euromap),
                   ConditionalField(IEEEFloatField("euromap_voltage_24v", 0.0), _euromap),
                   ConditionalField(IEEEFloatField("euromap_current", 0.0), _euromap),
                   ConditionalField(IntField("ur_software_only", 0), _mb_since(72)),
                   ConditionalField(ByteField("operational_mode_selector_input", 0), _mb_since(73)),
                   ConditionalField(ByteField("three_position_enabling_device_input", 0),
                                    _mb_since(74)),
                   ConditionalField(ByteField("ur_software_only2", 0), _mb_since(75))]


class CartesianInfo(Packet):
    name = "cartesian info"
    fields_desc = [_doubles("tcp_pose", 6), ConditionalField(_doubles("tcp_offset", 6), _since(101))]


class KinematicsInfo(Packet):
    name = "kinematics info"
    fields_desc = [FieldListField("checksum", [0] * 6, IntField("", 0), count_from=lambda p: 6),
                   _doubles("dh_theta", 6), _doubles("dh_a", 6), _doubles("dh_d", 6),
                   _doubles("dh_alpha", 6), IntField("calibration_status", 0)]


class ConfigurationData(Packet):
    name = "configuration data"
    fields_desc = [_doubles("joint_limits", 12), _doubles("joint_max_speed_acc", 12),
                   IEEEDoubleField("v_joint_default", 0.0), IEEEDoubleField("a_joint_default", 0.0),
                   IEEEDoubleField("v_tool_default", 0.0), IEEEDoubleField("a_tool_default", 0.0),
                   IEEEDoubleField("eq_radius", 0.0), _doubles("dh_a", 6), _doubles("dh_d", 6),
                   _doubles("dh_alpha", 6), _doubles("dh_theta", 6),
                   SignedIntField("masterboard_version", 0), SignedIntField("controller_box_type", 0),
                   SignedIntField("robot_type", 0), SignedIntField("robot_sub_type", 0)]


class ForceModeData(Packet):
    name = "force mode data"
    fields_desc = [_doubles("wrench", 6), IEEEDoubleField("robot_dexterity", 0.0)]


class CalibrationData(Packet):
    name = "calibration data"
    fields_desc = [_doubles("values", 6)]


class ToolCommunicationInfo(Packet):
    name = "tool communication info"
    fields_desc = [ByteField("enabled", 0), IntField("baud_rate", 0), IntField("parity", 0),
                   IntField("stop_bits", 0), IEEEFloatField("rx_idle_chars", 0.0),
                   IEEEFloatField("tx_idle_chars", 0.0)]


class ToolModeInfo(Packet):
    name = "tool mode info"
    fields_desc = [ByteField("output_mode", 0), ByteField("digital_output_mode0", 0),
                   ByteField("digital_output_mode1", 0)]


class RobotMessage(Packet):
    name = "robot message"
    fields_desc = [LongField("timestamp", 0), SignedByteField("source", -2),
                   ByteEnumField("message_type", 0, MESSAGE_TYPES)]


class TextMessage(Packet):
    name = "text message"
    fields_desc = [StrField("text", b"")]


class ProgramLabelMessage(Packet):
    name = "program label message"
    fields_desc = [SignedIntField("label_id", 0), StrField("text", b"")]


class PopupMessage(Packet):
    name = "popup message"
    fields_desc = [IntField("request_id", 0), IntField("requested_type", 8), ByteField("warning", 0),
                   ByteField("error", 0), ByteField("blocking", 0),
                   FieldLenField("title_size", None, length_of="title", fmt="B"),
                   StrLenField("title", b"", length_from=lambda p: p.title_size),
                   StrField("text", b"")]


class VersionMessage(Packet):
    name = "version message"
    fields_desc = [FieldLenField("project_name_size", None, length_of="project_name", fmt="b"),
                   StrLenField("project_name", b"", length_from=lambda p: p.project_name_size),
                   ByteField("major", 0), ByteField("minor", 0), SignedIntField("bugfix", 0),
                   SignedIntField("build_number", 0), StrField("build_date", b"")]


class SafetyModeMessage(Packet):
    name = "safety mode message"
    fields_desc = [SignedIntField("code", 0), SignedIntField("argument", 0),
                   ByteEnumField("safety_mode", 1, SAFETY_MODES), IntField("report_data_type", 0),
                   IntField("report_data", 0)]


class ErrorCodeMessage(Packet):
    name = "error code message"
    fields_desc = [SignedIntField("code", 0), SignedIntField("argument", 0),
                   SignedIntEnumField("report_level", 0, REPORT_LEVELS), IntField("data_type", 0),
                   IntField("data", 0), StrField("text", b"")]


class KeyMessage(Packet):
    name = "key message"
    fields_desc = [SignedIntField("code", 0), SignedIntField("argument", 0),
                   FieldLenField("title_size", None, length_of="title", fmt="B"),
                   StrLenField("title", b"", length_from=lambda p: p.title_size),
                   StrField("text", b"")]


class RequestValueMessage(Packet):
    name = "request value message"
    fields_desc = [IntField("request_id", 0), IntField("requested_type", 0), StrField("text", b"")]


class RuntimeExceptionMessage(Packet):
    name = "runtime exception message"
    fields_desc = [SignedIntField("line", 0), SignedIntField("column", 0), StrField("text", b"")]


bind_layers(URPrimary, RobotState, type=primary.PackageType.ROBOT_STATE)
bind_layers(URPrimary, RobotMessage, type=primary.PackageType.ROBOT_MESSAGE)
_S, _M = StateType, MessageType
_bind(RobotStateSub, "subtype", [(RobotModeData, _S.ROBOT_MODE), (JointData, _S.JOINT), (ToolData, _S.TOOL),
                                 (MasterboardData, _S.MASTERBOARD), (CartesianInfo, _S.CARTESIAN),
                                 (KinematicsInfo, _S.KINEMATICS), (ConfigurationData, _S.CONFIGURATION),
                                 (ForceModeData, _S.FORCE_MODE), (CalibrationData, _S.CALIBRATION),
                                 (ToolCommunicationInfo, _S.TOOL_COMMUNICATION), (ToolModeInfo, _S.TOOL_MODE)])
_bind(RobotMessage, "message_type", [(TextMessage, _M.TEXT), (ProgramLabelMessage, _M.PROGRAM_LABEL),
                                     (PopupMessage, _M.POPUP), (VersionMessage, _M.VERSION),
                                     (SafetyModeMessage, _M.SAFETY_MODE), (ErrorCodeMessage, _M.ERROR_CODE),
                                     (KeyMessage, _M.KEY), (RequestValueMessage, _M.REQUEST_VALUE),
                                     (RuntimeExceptionMessage, _M.RUNTIME_EXCEPTION)])


# ---------------------------------------------------------------------------------------- real-time
def _rt_fields() -> list[Any]:
    out: list[Any] = [SignedIntField("size", None)]
    end = realtime.SIZE_FIELD
    for name, n in realtime.FIELDS:
        end += 8 * n
        f = IEEEDoubleField(name, 0.0) if n == 1 else _doubles(name, n)
        out.append(ConditionalField(f, lambda p, e=end: (p.size or 0) >= e))
    return out


class URRealtime(_Sized):
    """One real-time packet; which fields are there follows from its size (version layouts)."""

    name = "UR real-time packet"
    _hdr = 0
    fields_desc = _rt_fields()

    def extract_padding(self, s: bytes) -> tuple[bytes, bytes]:
        n = max(int(self.size or 0) - realtime.SIZE_FIELD - self._body_len(), 0)
        return s[:n], s[n:]

    def _body_len(self) -> int:
        end = realtime.SIZE_FIELD
        for _name, n in realtime.FIELDS:
            if end + 8 * n > (self.size or 0):
                break
            end += 8 * n
        return end - realtime.SIZE_FIELD


# ---------------------------------------------------------------------------------------- text
class DashboardLine(Packet):
    name = "dashboard line"
    fields_desc = [StrField("line", b"")]


class URScriptText(Packet):
    name = "URScript text"
    fields_desc = [StrField("text", b"")]


# ---------------------------------------------------------------------------------------- reverse
class URCLReverseMessage(_Fixed):
    name = "urcl reverse interface message"
    fields_desc = [SignedIntField("read_timeout_ms", 0), _ints("values", 6),
                   SignedIntEnumField("control_mode", 0, URCL_CONTROL_MODES)]


class URCLTrajectoryPoint(_Fixed):
    name = "urcl trajectory point"
    fields_desc = [_ints("block1", 6), _ints("block2", 6), _ints("block3", 6),
                   SignedIntField("duration", 0), SignedIntField("blend_or_spline_type", 0),
                   SignedIntEnumField("motion_type", 0, URCL_MOTION_TYPES)]


class URCLScriptCommand(_Fixed):
    name = "urcl script command"
    fields_desc = [SignedIntEnumField("command_code", 0, URCL_SCRIPT_COMMANDS), _ints("arguments", 27)]


class URCLResult(_Fixed):
    name = "urcl result"
    fields_desc = [SignedIntEnumField("result", 0, URCL_RESULTS)]


class UrhilCommand(_Fixed):
    name = "urhil command"
    fields_desc = [SignedIntEnumField("mode", 0, URHIL_MODES), SignedIntField("timeout_ms", 0),
                   _ints("values", 6)]


class UrhilTrajectoryPoint(_Fixed):
    name = "urhil trajectory point"
    fields_desc = [SignedIntField("trajectory_id", 0), SignedIntField("time_us", 0),
                   _ints("q", 6), _ints("qd", 6)]


class UrhilTrajectoryResult(_Fixed):
    name = "urhil trajectory result"
    fields_desc = [SignedIntField("trajectory_id", 0), SignedIntEnumField("result", 0, URCL_RESULTS)]


class UrhilScriptCommand(_Fixed):
    name = "urhil script command"
    fields_desc = [SignedIntEnumField("code", 0, URHIL_SCRIPT_COMMANDS), SignedIntField("sequence", 0),
                   _ints("arguments", 6)]


class UrhilScriptAck(_Fixed):
    name = "urhil script acknowledgement"
    fields_desc = [SignedIntField("sequence", 0)]


# ---------------------------------------------------------------------------------------- segments
def _segment(name: str, cls: type[Packet]) -> type[Packet]:
    return type(name, (Packet,), {"name": f"{cls.name} segment",
                                  "fields_desc": [PacketListField("messages", [], cls)]})


RTDEToRobotSegment = _segment("RTDEToRobotSegment", RTDEToRobot)
RTDEFromRobotSegment = _segment("RTDEFromRobotSegment", RTDEFromRobot)
URPrimarySegment = _segment("URPrimarySegment", URPrimary)
URRealtimeSegment = _segment("URRealtimeSegment", URRealtime)
URCLReverseSegment = _segment("URCLReverseSegment", URCLReverseMessage)
URCLTrajectorySegment = _segment("URCLTrajectorySegment", URCLTrajectoryPoint)
URCLScriptCommandSegment = _segment("URCLScriptCommandSegment", URCLScriptCommand)
URCLResultSegment = _segment("URCLResultSegment", URCLResult)

UR_PORTS = PORTS
# ur_client_library's default ports for the sockets its robot program opens to the PC.
URCL_PORTS = {"reverse": 50001, "script_sender": 50002, "trajectory": 50003, "script_command": 50004}

bind_layers(TCP, RTDEToRobotSegment, dport=PORTS["rtde"])
bind_layers(TCP, RTDEFromRobotSegment, sport=PORTS["rtde"])
for _ch in ("primary", "secondary", "primary_ro", "secondary_ro"):
    bind_layers(TCP, URPrimarySegment, sport=PORTS[_ch])
for _ch in ("primary", "secondary", "realtime"):
    bind_layers(TCP, URScriptText, dport=PORTS[_ch])
for _ch in ("realtime", "realtime_ro"):
    bind_layers(TCP, URRealtimeSegment, sport=PORTS[_ch])
bind_layers(TCP, DashboardLine, sport=PORTS["dashboard"])
bind_layers(TCP, DashboardLine, dport=PORTS["dashboard"])
# ur_client_library's default ports: the robot program connects to the PC, so PC -> robot
# segments come *from* the port. (The urhil driver uses 50001.. too, with its own layouts:
# ``decode`` tells them apart.)
bind_layers(TCP, URCLReverseSegment, sport=URCL_PORTS["reverse"])
bind_layers(TCP, URCLTrajectorySegment, sport=URCL_PORTS["trajectory"])
bind_layers(TCP, URCLResultSegment, dport=URCL_PORTS["trajectory"])
bind_layers(TCP, URCLScriptCommandSegment, sport=URCL_PORTS["script_command"])
bind_layers(TCP, URCLResultSegment, dport=URCL_PORTS["script_command"])
