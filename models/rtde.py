"""RTDE facts read by both sides: package types, wire types, and every field with its type and versions.

As UR's "Real-Time Data Exchange (RTDE) Guide" lists them (sections "Protocol" and "Field names
and associated types"). A package is ``uint16 size (header included), uint8 type, payload``,
big-endian. The type strings are exactly those of ur_client_library's field table (urcl drops a
package whose layout differs from its own table).

Each field carries the first CB3 (3.x) and e-Series (5.x) software version that has it (checked
with ``SoftwareVersion.at_least``); a name a version does not have answers ``NOT_FOUND``. Most
first versions are best guesses: the guide's tables were not at hand, so they come from the
version checks of the clients (ur_rtde's "minor >= 4" for the registers, among others) and are
kept here, in one place, so they are easy to change.

The emulator packs output fields from its arm status and unpacks inputs onto it; the controller's
driver decodes the packages by the types the controller names in its setup replies.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

from urhil.models.series import Since


class PackageType(IntEnum):
    """The type byte of a package: an ASCII letter."""

    REQUEST_PROTOCOL_VERSION = ord("V")
    GET_URCONTROL_VERSION = ord("v")
    TEXT_MESSAGE = ord("M")
    DATA_PACKAGE = ord("U")
    CONTROL_PACKAGE_SETUP_OUTPUTS = ord("O")
    CONTROL_PACKAGE_SETUP_INPUTS = ord("I")
    CONTROL_PACKAGE_START = ord("S")
    CONTROL_PACKAGE_PAUSE = ord("P")


class MessageLevel(IntEnum):
    """The level of a text message (M)."""

    EXCEPTION = 0
    ERROR = 1
    WARNING = 2
    INFO = 3


HEADER = struct.Struct(">HB")  # size (header included), type
MAX_PACKAGE_SIZE = 0xFFFF  # the size field is a uint16
MAX_NAMES_BYTES = 2048  # the guide's limit of the comma-separated variable list of a setup
MAX_RECIPE_ID = 255  # recipe ids are one byte; 0 means "refused"
PROTOCOL_VERSIONS = (1, 2)  # protocol 2 adds the output frequency and the recipe id to O and U

# Setup replies name one of these instead of a type.
NOT_FOUND = "NOT_FOUND"  # the controller (at its version) has no such field
IN_USE = "IN_USE"  # another connection's input recipe holds the field


@dataclass(frozen=True)
class WireType:
    """One RTDE type: ``count`` big-endian elements of struct code ``code`` (count 1: a scalar)."""

    name: str
    code: str
    count: int = 1

    @property
    def format(self) -> str:
        """The struct format of the whole value, without byte order (``"dddddd"``)."""
        return self.code * self.count

    @property
    def size(self) -> int:
        return struct.calcsize(">" + self.format)


TYPES: dict[str, WireType] = {t.name: t for t in (
    WireType("BOOL", "?"),
    WireType("UINT8", "B"),
    WireType("UINT32", "I"),
    WireType("UINT64", "Q"),
    WireType("INT32", "i"),
    WireType("DOUBLE", "d"),
    WireType("VECTOR3D", "d", 3),
    WireType("VECTOR6D", "d", 6),
    WireType("VECTOR6INT32", "i", 6),
    WireType("VECTOR6UINT32", "I", 6),
)}

# The general-purpose registers, both directions: ints and doubles 0-47, bits 0-127 (0-63 as two
# UINT32 words, 64-127 one BOOL each). The lower half (ints/doubles 0-23, bits 0-63) came first.
REGISTERS = 48
BIT_REGISTERS = 128
LOWER_REGISTERS = 24  # ints/doubles 0-23; the guide reserves them for fieldbus/PLC use by convention
WORD_BIT_REGISTERS = 64  # bits 0-63, as the words ..._bit_registers0_to_31 and ..._bit_registers32_to_63

ALL: tuple[Since, Since] = ((3, 0), (5, 0))
REG_LOW: tuple[Since, Since] = ((3, 4), (5, 0))  # registers 0-23, bits 0-63 (ur_rtde's "minor >= 4")
REG_HIGH: tuple[Since, Since] = ((3, 9), (5, 3))  # registers 24-47, bits 64-127 (ur_rtde's check)
NEWEST: tuple[Since, Since] = (None, (5, 23))  # fields of the latest e-Series releases only


@dataclass(frozen=True)
class FieldSpec:
    name: str
    type: str  # a key of TYPES
    since: tuple[Since, Since] = ALL  # (CB3, e-Series) first versions

    @property
    def wire(self) -> WireType:
        return TYPES[self.type]

    @property
    def size(self) -> int:
        return TYPES[self.type].size


def _f(name: str, type_: str, since: tuple[Since, Since] = ALL) -> FieldSpec:
    return FieldSpec(name, type_, since)


# Outputs (controller -> client), in the guide's order.
_OUTPUTS: list[FieldSpec] = [
    _f("timestamp", "DOUBLE"),
    _f("target_q", "VECTOR6D"),
    _f("target_qd", "VECTOR6D"),
    _f("target_qdd", "VECTOR6D"),
    _f("target_current", "VECTOR6D"),
    _f("target_moment", "VECTOR6D"),
    _f("actual_q", "VECTOR6D"),
    _f("actual_qd", "VECTOR6D"),
    _f("actual_current", "VECTOR6D"),
    _f("actual_current_window", "VECTOR6D", (None, (5, 0))),
    _f("actual_current_as_torque", "VECTOR6D", (None, (5, 23))),
    _f("joint_control_output", "VECTOR6D"),
    _f("actual_TCP_pose", "VECTOR6D"),
    _f("actual_TCP_speed", "VECTOR6D"),
    _f("actual_TCP_force", "VECTOR6D"),
    _f("target_TCP_pose", "VECTOR6D"),
    _f("target_TCP_speed", "VECTOR6D"),
    _f("tcp_offset", "VECTOR6D", ((3, 14), (5, 9))),
    _f("actual_TCP_acceleration", "VECTOR6D", NEWEST),
    _f("target_TCP_acceleration", "VECTOR6D", NEWEST),
    _f("actual_digital_input_bits", "UINT64"),
    _f("actual_configurable_digital_input_bits", "UINT64", NEWEST),
    _f("joint_temperatures", "VECTOR6D"),
    _f("actual_execution_time", "DOUBLE"),
    _f("target_execution_time", "DOUBLE", NEWEST),
    _f("robot_mode", "INT32"),
    _f("joint_mode", "VECTOR6INT32"),
    _f("safety_mode", "INT32"),
    _f("safety_status", "INT32", ((3, 10), (5, 4))),
    _f("actual_tool_accelerometer", "VECTOR3D"),
    _f("speed_scaling", "DOUBLE"),
    _f("target_speed_fraction", "DOUBLE"),
    _f("actual_momentum", "DOUBLE"),
    _f("actual_main_voltage", "DOUBLE"),
    _f("actual_robot_voltage", "DOUBLE"),
    _f("actual_robot_current", "DOUBLE"),
    _f("actual_joint_voltage", "VECTOR6D"),
    _f("actual_digital_output_bits", "UINT64"),
    _f("actual_configurable_digital_output_bits", "UINT64", NEWEST),
    _f("runtime_state", "UINT32"),
    _f("elbow_position", "VECTOR3D", ((3, 5), (5, 0))),
    _f("elbow_velocity", "VECTOR3D", ((3, 5), (5, 0))),
    _f("robot_status_bits", "UINT32", ((3, 4), (5, 0))),
    _f("safety_status_bits", "UINT32", ((3, 4), (5, 0))),
    _f("analog_io_types", "UINT32"),
    _f("standard_analog_input0", "DOUBLE"),
    _f("standard_analog_input1", "DOUBLE"),
    _f("standard_analog_output0", "DOUBLE"),
    _f("standard_analog_output1", "DOUBLE"),
    _f("io_current", "DOUBLE"),
    _f("euromap67_input_bits", "UINT32"),
    _f("euromap67_output_bits", "UINT32"),
    _f("euromap67_24V_voltage", "DOUBLE"),
    _f("euromap67_24V_current", "DOUBLE"),
    _f("tool_mode", "UINT32"),
    _f("tool_analog_input_types", "UINT32"),
    _f("tool_analog_input0", "DOUBLE"),
    _f("tool_analog_input1", "DOUBLE"),
    _f("tool_output_voltage", "INT32"),
    _f("tool_output_current", "DOUBLE"),
    _f("tool_temperature", "DOUBLE"),
    _f("tool_output_mode", "UINT8", (None, (5, 2))),
    _f("tool_digital_output0_mode", "UINT8", (None, (5, 2))),
    _f("tool_digital_output1_mode", "UINT8", (None, (5, 2))),
    _f("tcp_force_scalar", "DOUBLE"),
    _f("payload", "DOUBLE", ((3, 11), (5, 5, 1))),
    _f("payload_cog", "VECTOR3D", ((3, 11), (5, 5, 1))),
    _f("payload_inertia", "VECTOR6D", ((3, 15), (5, 11))),
    _f("script_control_line", "UINT32", ((3, 14), (5, 9))),
    _f("ft_raw_wrench", "VECTOR6D", (None, (5, 9))),
    _f("joint_position_deviation_ratio", "DOUBLE", (None, (5, 8))),
    _f("collision_detection_ratio", "DOUBLE", (None, (5, 8))),
    _f("time_scale_source", "INT32", NEWEST),
    _f("wrench_calc_from_currents", "VECTOR6D", NEWEST),
    _f("actual_robot_energy_consumed", "DOUBLE", NEWEST),
    _f("actual_robot_braking_energy_dissipated", "DOUBLE", NEWEST),
    _f("encoder0_raw", "INT32", NEWEST),
    _f("encoder1_raw", "INT32", NEWEST),
    _f("target_gravity", "VECTOR3D", NEWEST),
    _f("target_base_acceleration", "VECTOR6D", NEWEST),
    _f("target_base_wrench", "VECTOR6D", NEWEST),
    _f("control_step", "UINT64", NEWEST),
]


def bit_word_name(direction: str, word: int) -> str:
    """``input_bit_registers0_to_31`` (word 0) / ``..._32_to_63`` (word 1) of a direction."""
    lo = 32 * word
    return f"{direction}_bit_registers{lo}_to_{lo + 31}"


def register_fields(direction: str) -> list[FieldSpec]:
    """The general-purpose registers of one direction ("input" / "output")."""
    fields = [_f(bit_word_name(direction, w), "UINT32", REG_LOW) for w in range(WORD_BIT_REGISTERS // 32)]
    fields += [_f(f"{direction}_bit_register_{n}", "BOOL", REG_HIGH)
               for n in range(WORD_BIT_REGISTERS, BIT_REGISTERS)]
    for kind, type_ in (("int", "INT32"), ("double", "DOUBLE")):
        fields += [_f(f"{direction}_{kind}_register_{n}", type_, REG_LOW if n < LOWER_REGISTERS else REG_HIGH)
                   for n in range(REGISTERS)]
    return fields


_OUTPUTS += register_fields("output") + register_fields("input")  # the input registers read back

# Inputs (client -> controller).
_INPUTS: list[FieldSpec] = [
    _f("speed_slider_mask", "UINT32"),
    _f("speed_slider_fraction", "DOUBLE"),
    _f("standard_digital_output_mask", "UINT8"),
    _f("standard_digital_output", "UINT8"),
    _f("configurable_digital_output_mask", "UINT8"),
    _f("configurable_digital_output", "UINT8"),
    _f("tool_digital_output_mask", "UINT8"),
    _f("tool_digital_output", "UINT8"),
    _f("standard_analog_output_mask", "UINT8"),
    _f("standard_analog_output_type", "UINT8"),
    _f("standard_analog_output_0", "DOUBLE"),
    _f("standard_analog_output_1", "DOUBLE"),
    # ur_rtde requests it unconditionally: VECTOR6D on every version it is to work with
    _f("external_force_torque", "VECTOR6D", ((3, 14), (5, 9))),
] + register_fields("input")

OUTPUT_FIELDS: dict[str, FieldSpec] = {f.name: f for f in _OUTPUTS}
INPUT_FIELDS: dict[str, FieldSpec] = {f.name: f for f in _INPUTS}
