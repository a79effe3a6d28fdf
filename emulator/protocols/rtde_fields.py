"""RTDE field catalogue: every output and input name, its wire type, and where its value lives.

Type strings are exactly those of ur_client_library's table (urcl drops a package whose layout
differs from its own table). Each field carries the first CB3 (3.x) and e-Series (5.x) software
version that has it; a name the emulated version does not have answers ``NOT_FOUND``. Versions
marked [U] in the reference doc are best guesses, kept here in one place so they are easy to change.

Output values are read from ``ArmStatus`` through a Python expression over ``s`` (the status).
Per recipe the catalogue compiles all expressions and one ``struct.Struct`` into a single lambda,
so packing a 58-field recipe is one Python call plus one ``pack`` (a few µs, no per-field loop).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.version import SoftwareVersion

NOT_FOUND = "NOT_FOUND"
IN_USE = "IN_USE"

# wire type -> (struct code, element count)
TYPE_FORMATS: dict[str, tuple[str, int]] = {
    "BOOL": ("?", 1),
    "UINT8": ("B", 1),
    "UINT32": ("I", 1),
    "UINT64": ("Q", 1),
    "INT32": ("i", 1),
    "DOUBLE": ("d", 1),
    "VECTOR3D": ("d", 3),
    "VECTOR6D": ("d", 6),
    "VECTOR6INT32": ("i", 6),
    "VECTOR6UINT32": ("I", 6),
}

Since = tuple[int, ...] | None  # None: that series never has the field
ALL: tuple[Since, Since] = ((3, 0), (5, 0))
REG_LOW: tuple[Since, Since] = ((3, 4), (5, 0))  # registers 0-23 (ur_rtde's "minor >= 4" check)
REG_HIGH: tuple[Since, Since] = ((3, 9), (5, 3))  # registers 24-47, bits 64-127
NEWEST: tuple[Since, Since] = (None, (5, 23))  # [U] fields of the latest e-Series releases only


@dataclass(frozen=True)
class FieldSpec:
    name: str
    type: str
    since: tuple[Since, Since]  # (CB3, e-Series)
    expr: str = "0"  # outputs: Python expression over ``s: ArmStatus``; unused for inputs

    @property
    def size(self) -> int:
        code, count = TYPE_FORMATS[self.type]
        return struct.calcsize(">" + code) * count


def _o(name: str, type_: str, expr: str, since: tuple[Since, Since] = ALL) -> FieldSpec:
    return FieldSpec(name, type_, since, expr)


_Z6 = "(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)"  # value of fields ArmStatus does not model

_OUTPUTS: list[FieldSpec] = [
    _o("timestamp", "DOUBLE", "s.time"),
    _o("target_q", "VECTOR6D", "s.q_target"),
    _o("target_qd", "VECTOR6D", "s.qd_target"),
    _o("target_qdd", "VECTOR6D", "s.qdd_target"),
    _o("target_current", "VECTOR6D", "s.current_target"),
    _o("target_moment", "VECTOR6D", "s.moment_target"),
    _o("actual_q", "VECTOR6D", "s.q_actual"),
    _o("actual_qd", "VECTOR6D", "s.qd_actual"),
    _o("actual_current", "VECTOR6D", "s.current_actual"),
    _o("actual_current_window", "VECTOR6D", "s.current_window", (None, (5, 0))),
    _o("actual_current_as_torque", "VECTOR6D", "s.torque_actual", (None, (5, 23))),
    _o("joint_control_output", "VECTOR6D", "s.joint_control_output"),
    _o("actual_TCP_pose", "VECTOR6D", "s.tcp_pose_actual"),
    _o("actual_TCP_speed", "VECTOR6D", "s.tcp_speed_actual"),
    _o("actual_TCP_force", "VECTOR6D", "s.tcp_force_actual"),
    _o("target_TCP_pose", "VECTOR6D", "s.tcp_pose_target"),
    _o("target_TCP_speed", "VECTOR6D", "s.tcp_speed_target"),
    _o("tcp_offset", "VECTOR6D", "s.tcp_offset", ((3, 14), (5, 9))),
    _o("actual_TCP_acceleration", "VECTOR6D", _Z6, NEWEST),
    _o("target_TCP_acceleration", "VECTOR6D", _Z6, NEWEST),
    _o("actual_digital_input_bits", "UINT64", "s.io.digital_in"),
    _o("actual_configurable_digital_input_bits", "UINT64", "(s.io.digital_in >> 8) & 0xFF", NEWEST),
    _o("joint_temperatures", "VECTOR6D", "s.joint_temperatures"),
    _o("actual_execution_time", "DOUBLE", "s.execution_time_ms"),
    _o("target_execution_time", "DOUBLE", "s.step_time * 1000.0", NEWEST),
    _o("robot_mode", "INT32", "s.robot_mode"),
    _o("joint_mode", "VECTOR6INT32", "s.joint_modes"),
    _o("safety_mode", "INT32", "s.safety_mode"),
    _o("safety_status", "INT32", "s.safety_status", ((3, 10), (5, 4))),
    _o("actual_tool_accelerometer", "VECTOR3D", "s.tool_accelerometer"),
    _o("speed_scaling", "DOUBLE", "s.speed_scaling"),
    _o("target_speed_fraction", "DOUBLE", "s.speed_slider"),
    _o("actual_momentum", "DOUBLE", "s.momentum"),
    _o("actual_main_voltage", "DOUBLE", "s.main_voltage"),
    _o("actual_robot_voltage", "DOUBLE", "s.robot_voltage"),
    _o("actual_robot_current", "DOUBLE", "s.robot_current"),
    _o("actual_joint_voltage", "VECTOR6D", "s.joint_voltage"),
    _o("actual_digital_output_bits", "UINT64", "s.io.digital_out"),
    _o("actual_configurable_digital_output_bits", "UINT64", "(s.io.digital_out >> 8) & 0xFF", NEWEST),
    _o("runtime_state", "UINT32", "s.runtime_state"),
    _o("elbow_position", "VECTOR3D", "s.elbow_position", ((3, 5), (5, 0))),
    _o("elbow_velocity", "VECTOR3D", "s.elbow_velocity", ((3, 5), (5, 0))),
    _o("robot_status_bits", "UINT32", "s.robot_status_bits", ((3, 4), (5, 0))),
    _o("safety_status_bits", "UINT32", "s.safety_status_bits", ((3, 4), (5, 0))),
    _o("analog_io_types", "UINT32", "s.io.analog_io_types"),
    _o("standard_analog_input0", "DOUBLE", "s.io.analog_in[0]"),
    _o("standard_analog_input1", "DOUBLE", "s.io.analog_in[1]"),
    _o("standard_analog_output0", "DOUBLE", "s.io.analog_out[0]"),
    _o("standard_analog_output1", "DOUBLE", "s.io.analog_out[1]"),
    _o("io_current", "DOUBLE", "s.io.io_current"),
    _o("euromap67_input_bits", "UINT32", "s.io.euromap67_input_bits"),
    _o("euromap67_output_bits", "UINT32", "s.io.euromap67_output_bits"),
    _o("euromap67_24V_voltage", "DOUBLE", "0.0"),
    _o("euromap67_24V_current", "DOUBLE", "0.0"),
    # tool board modes use the joint-mode family; the tool follows the last joint
    _o("tool_mode", "UINT32", "s.joint_modes[5]"),
    _o("tool_analog_input_types", "UINT32", "s.io.tool_analog_input_types"),
    _o("tool_analog_input0", "DOUBLE", "s.io.tool_analog_in[0]"),
    _o("tool_analog_input1", "DOUBLE", "s.io.tool_analog_in[1]"),
    _o("tool_output_voltage", "INT32", "s.io.tool_output_voltage"),
    _o("tool_output_current", "DOUBLE", "s.io.tool_output_current"),
    _o("tool_temperature", "DOUBLE", "s.io.tool_temperature"),
    _o("tool_output_mode", "UINT8", "0", (None, (5, 2))),
    _o("tool_digital_output0_mode", "UINT8", "0", (None, (5, 2))),
    _o("tool_digital_output1_mode", "UINT8", "0", (None, (5, 2))),
    _o("tcp_force_scalar", "DOUBLE", "s.tcp_force_scalar"),
    _o("payload", "DOUBLE", "s.payload_mass", ((3, 11), (5, 5, 1))),
    _o("payload_cog", "VECTOR3D", "s.payload_cog", ((3, 11), (5, 5, 1))),
    _o("payload_inertia", "VECTOR6D", "s.payload_inertia", ((3, 15), (5, 11))),
    _o("script_control_line", "UINT32", "s.script_control_line", ((3, 14), (5, 9))),
    # ArmStatus has no separate raw F/T reading: report the TCP wrench
    _o("ft_raw_wrench", "VECTOR6D", "s.tcp_force_actual", (None, (5, 9))),
    _o("joint_position_deviation_ratio", "DOUBLE", "0.0", (None, (5, 8))),
    _o("collision_detection_ratio", "DOUBLE", "0.0", (None, (5, 8))),
    _o("time_scale_source", "INT32", "0", NEWEST),
    _o("wrench_calc_from_currents", "VECTOR6D", "s.tcp_force_actual", NEWEST),
    _o("actual_robot_energy_consumed", "DOUBLE", "0.0", NEWEST),
    _o("actual_robot_braking_energy_dissipated", "DOUBLE", "0.0", NEWEST),
    _o("encoder0_raw", "INT32", "0", NEWEST),
    _o("encoder1_raw", "INT32", "0", NEWEST),
    _o("target_gravity", "VECTOR3D", "(0.0, 0.0, -9.82)", NEWEST),
    _o("target_base_acceleration", "VECTOR6D", _Z6, NEWEST),
    _o("target_base_wrench", "VECTOR6D", _Z6, NEWEST),
    _o("control_step", "UINT64", "s.tick", NEWEST),
]


def _register_fields(direction: str) -> list[FieldSpec]:
    """The general-purpose registers of one direction ("input"/"output"), read from ArmStatus."""
    regs = "s.registers"
    fields = [
        _o(f"{direction}_bit_registers0_to_31", "UINT32", f"{regs}.{direction}_bits & 0xFFFFFFFF", REG_LOW),
        _o(f"{direction}_bit_registers32_to_63", "UINT32",
           f"({regs}.{direction}_bits >> 32) & 0xFFFFFFFF", REG_LOW),
    ]
    fields += [_o(f"{direction}_bit_register_{n}", "BOOL", f"({regs}.{direction}_bits >> {n}) & 1", REG_HIGH)
               for n in range(64, 128)]
    for kind, type_ in (("int", "INT32"), ("double", "DOUBLE")):
        fields += [_o(f"{direction}_{kind}_register_{n}", type_, f"{regs}.{direction}_{kind}[{n}]",
                      REG_LOW if n < 24 else REG_HIGH) for n in range(48)]
    return fields


_OUTPUTS += _register_fields("output") + _register_fields("input")  # input registers read back

_INPUTS: list[FieldSpec] = [
    FieldSpec("speed_slider_mask", "UINT32", ALL),
    FieldSpec("speed_slider_fraction", "DOUBLE", ALL),
    FieldSpec("standard_digital_output_mask", "UINT8", ALL),
    FieldSpec("standard_digital_output", "UINT8", ALL),
    FieldSpec("configurable_digital_output_mask", "UINT8", ALL),
    FieldSpec("configurable_digital_output", "UINT8", ALL),
    FieldSpec("tool_digital_output_mask", "UINT8", ALL),
    FieldSpec("tool_digital_output", "UINT8", ALL),
    FieldSpec("standard_analog_output_mask", "UINT8", ALL),
    FieldSpec("standard_analog_output_type", "UINT8", ALL),
    FieldSpec("standard_analog_output_0", "DOUBLE", ALL),
    FieldSpec("standard_analog_output_1", "DOUBLE", ALL),
    # ur_rtde requests it unconditionally: must be VECTOR6D on every emulated default version
    FieldSpec("external_force_torque", "VECTOR6D", ((3, 14), (5, 9))),
] + [FieldSpec(f.name, f.type, f.since) for f in _register_fields("input")]

OUTPUT_FIELDS: dict[str, FieldSpec] = {f.name: f for f in _OUTPUTS}
INPUT_FIELDS: dict[str, FieldSpec] = {f.name: f for f in _INPUTS}


def _format(fields: Iterable[FieldSpec]) -> str:
    return "".join(TYPE_FORMATS[f.type][0] * TYPE_FORMATS[f.type][1] for f in fields)


# ----------------------------------------------------------------------------- outputs

_INT_RANGES = {"B": (0, 0xFF), "I": (0, 0xFFFFFFFF), "Q": (0, 2**64 - 1), "i": (-(2**31), 2**31 - 1)}


def _sanitize(value: Any, code: str, count: int) -> list[Any]:
    """Coerce one field value to ``count`` packable items; anything unusable becomes 0."""
    items = list(value) if count > 1 and isinstance(value, Sequence) else [value]
    items = (items + [0] * count)[:count]
    out: list[Any] = []
    for item in items:
        try:
            if code == "d":
                out.append(float(item))
            elif code == "?":
                out.append(bool(item))
            else:
                lo, hi = _INT_RANGES[code]
                out.append(min(max(int(item), lo), hi))
        except (TypeError, ValueError, OverflowError):
            out.append(0.0 if code == "d" else 0)
    return out


class OutputPacker:
    """Packs one output recipe, header included, from an ``ArmStatus``: ``packer.pack(status)``."""

    def __init__(self, fields: Sequence[FieldSpec], recipe_id: int | None) -> None:
        self.fields = tuple(fields)
        self.recipe_id = recipe_id  # None: protocol 1, no id byte
        head = ">HBB" if recipe_id is not None else ">HB"
        self.struct = struct.Struct(head + _format(self.fields))
        consts = [str(self.struct.size), "85"] + ([str(recipe_id)] if recipe_id is not None else [])
        exprs = [("*" if TYPE_FORMATS[f.type][1] > 1 else "") + "(" + f.expr + ")" for f in self.fields]
        # One lambda per recipe: the expressions come from this module's table only.
        self._fast: Callable[[ArmStatus], bytes] = eval(
            "lambda s: _pack(" + ", ".join(consts + exprs) + ")", {"_pack": self.struct.pack})
        self._consts = [int(c) for c in consts]
        self._getters = [eval("lambda s: " + f.expr) for f in self.fields]

    def pack(self, status: ArmStatus) -> bytes:
        try:
            return self._fast(status)
        except Exception:  # a value out of its wire range or of the wrong shape
            return self._pack_sanitized(status)

    def _pack_sanitized(self, status: ArmStatus) -> bytes:
        values: list[Any] = list(self._consts)
        for field, getter in zip(self.fields, self._getters, strict=True):
            try:
                value = getter(status)
            except Exception:
                value = 0
            code, count = TYPE_FORMATS[field.type]
            values += _sanitize(value, code, count)
        return self.struct.pack(*values)


# ----------------------------------------------------------------------------- inputs

class InputUnpacker:
    """Decodes the payload of one input data package (recipe id byte first) into ``{name: value}``."""

    def __init__(self, fields: Sequence[FieldSpec]) -> None:
        self.fields = tuple(fields)
        self.names = tuple(f.name for f in self.fields)
        self.struct = struct.Struct(">B" + _format(self.fields))
        self.payload_size = self.struct.size
        self._scalar_only = all(TYPE_FORMATS[f.type][1] == 1 for f in self.fields)
        self._counts = [TYPE_FORMATS[f.type][1] for f in self.fields]

    def unpack(self, payload: bytes | bytearray | memoryview) -> dict[str, Any]:
        values = self.struct.unpack(payload)[1:]
        if self._scalar_only:
            return dict(zip(self.names, values, strict=True))
        out: dict[str, Any] = {}
        i = 0
        for name, count in zip(self.names, self._counts, strict=True):
            out[name] = values[i] if count == 1 else tuple(values[i:i + count])
            i += count
        return out

    def pack(self, recipe_id: int, values: dict[str, Any]) -> bytes:
        """Client-side encoding (tests, tools): header + id + fields."""
        flat: list[Any] = []
        for field in self.fields:
            code, count = TYPE_FORMATS[field.type]
            flat += _sanitize(values.get(field.name, 0), code, count)
        body = self.struct.pack(recipe_id, *flat)
        return struct.pack(">HB", len(body) + 3, 85) + body


# ----------------------------------------------------------------------------- catalogue

class RTDEFieldCatalogue:
    """The fields one emulated software version offers, and per-recipe packers built from them."""

    def __init__(self, version: SoftwareVersion) -> None:
        self.version = version
        self.outputs = {n: f for n, f in OUTPUT_FIELDS.items() if version.at_least(*f.since)}
        self.inputs = {n: f for n, f in INPUT_FIELDS.items() if version.at_least(*f.since)}

    def output_type(self, name: str) -> str:
        field = self.outputs.get(name)
        return field.type if field else NOT_FOUND

    def input_type(self, name: str) -> str:
        field = self.inputs.get(name)
        return field.type if field else NOT_FOUND

    def output_packer(self, names: Sequence[str], recipe_id: int | None) -> OutputPacker:
        """Names must all be known (check ``output_type`` first)."""
        return OutputPacker([self.outputs[n] for n in names], recipe_id)

    def input_unpacker(self, names: Sequence[str]) -> InputUnpacker:
        return InputUnpacker([self.inputs[n] for n in names])


def frequency_divisor(requested: float, max_frequency: float) -> int | None:
    """Control steps between two output packages, or None for a frequency the controller refuses.

    Valid: 0 < f <= max. The controller can only send on its step grid, so a frequency that does
    not divide the maximum gets the nearest achievable rate max / round(max / f) (half rounds up):
    300 Hz on a 500 Hz controller streams at 250 Hz, every second step, with even spacing.
    """
    if not (math.isfinite(requested) and 0.0 < requested <= max_frequency):
        return None
    ratio = max_frequency / requested
    if not math.isfinite(ratio):
        return None
    return max(1, int(ratio + 0.5))
