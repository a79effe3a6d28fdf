"""RTDE field catalogue of the emulated controller: which fields a version offers, and where each
output's value lives in the arm status.

The fields themselves (names, wire types, first versions) are UR's table in ``models.rtde``; this
module adds, per output, a Python expression over ``s`` (the ``ArmStatus``) that gives its value.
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
from urhil.models.rtde import (
    BIT_REGISTERS,
    HEADER,
    INPUT_FIELDS,
    NOT_FOUND,
    OUTPUT_FIELDS,
    REGISTERS,
    TYPES,
    WORD_BIT_REGISTERS,
    FieldSpec,
    PackageType,
    bit_word_name,
)
from urhil.models.series import SoftwareVersion

_Z6 = "(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)"  # value of fields ArmStatus does not model

# Where each output's value lives: a Python expression over ``s: ArmStatus``.
_SOURCES: dict[str, str] = {
    "timestamp": "s.time",
    "target_q": "s.q_target",
    "target_qd": "s.qd_target",
    "target_qdd": "s.qdd_target",
    "target_current": "s.current_target",
    "target_moment": "s.moment_target",
    "actual_q": "s.q_actual",
    "actual_qd": "s.qd_actual",
    "actual_current": "s.current_actual",
    "actual_current_window": "s.current_window",
    "actual_current_as_torque": "s.torque_actual",
    "joint_control_output": "s.joint_control_output",
    "actual_TCP_pose": "s.tcp_pose_actual",
    "actual_TCP_speed": "s.tcp_speed_actual",
    "actual_TCP_force": "s.tcp_force_actual",
    "target_TCP_pose": "s.tcp_pose_target",
    "target_TCP_speed": "s.tcp_speed_target",
    "tcp_offset": "s.tcp_offset",
    "actual_TCP_acceleration": _Z6,
    "target_TCP_acceleration": _Z6,
    "actual_digital_input_bits": "s.io.digital_in",
    "actual_configurable_digital_input_bits": "(s.io.digital_in >> 8) & 0xFF",
    "joint_temperatures": "s.joint_temperatures",
    "actual_execution_time": "s.execution_time_ms",
    "target_execution_time": "s.step_time * 1000.0",
    "robot_mode": "s.robot_mode",
    "joint_mode": "s.joint_modes",
    "safety_mode": "s.safety_mode",
    "safety_status": "s.safety_status",
    "actual_tool_accelerometer": "s.tool_accelerometer",
    "speed_scaling": "s.speed_scaling",
    "target_speed_fraction": "s.speed_slider",
    "actual_momentum": "s.momentum",
    "actual_main_voltage": "s.main_voltage",
    "actual_robot_voltage": "s.robot_voltage",
    "actual_robot_current": "s.robot_current",
    "actual_joint_voltage": "s.joint_voltage",
    "actual_digital_output_bits": "s.io.digital_out",
    "actual_configurable_digital_output_bits": "(s.io.digital_out >> 8) & 0xFF",
    "runtime_state": "s.runtime_state",
    "elbow_position": "s.elbow_position",
    "elbow_velocity": "s.elbow_velocity",
    "robot_status_bits": "s.robot_status_bits",
    "safety_status_bits": "s.safety_status_bits",
    "analog_io_types": "s.io.analog_io_types",
    "standard_analog_input0": "s.io.analog_in[0]",
    "standard_analog_input1": "s.io.analog_in[1]",
    "standard_analog_output0": "s.io.analog_out[0]",
    "standard_analog_output1": "s.io.analog_out[1]",
    "io_current": "s.io.io_current",
    "euromap67_input_bits": "s.io.euromap67_input_bits",
    "euromap67_output_bits": "s.io.euromap67_output_bits",
    "euromap67_24V_voltage": "0.0",
    "euromap67_24V_current": "0.0",
    # tool board modes use the joint-mode family; the tool follows the last joint
    "tool_mode": "s.joint_modes[5]",
    "tool_analog_input_types": "s.io.tool_analog_input_types",
    "tool_analog_input0": "s.io.tool_analog_in[0]",
    "tool_analog_input1": "s.io.tool_analog_in[1]",
    "tool_output_voltage": "s.io.tool_output_voltage",
    "tool_output_current": "s.io.tool_output_current",
    "tool_temperature": "s.io.tool_temperature",
    "tool_output_mode": "0",
    "tool_digital_output0_mode": "0",
    "tool_digital_output1_mode": "0",
    "tcp_force_scalar": "s.tcp_force_scalar",
    "payload": "s.payload_mass",
    "payload_cog": "s.payload_cog",
    "payload_inertia": "s.payload_inertia",
    "script_control_line": "s.script_control_line",
    # ArmStatus has no separate raw F/T reading: report the TCP wrench
    "ft_raw_wrench": "s.tcp_force_actual",
    "joint_position_deviation_ratio": "0.0",
    "collision_detection_ratio": "0.0",
    "time_scale_source": "0",
    "wrench_calc_from_currents": "s.tcp_force_actual",
    "actual_robot_energy_consumed": "0.0",
    "actual_robot_braking_energy_dissipated": "0.0",
    "encoder0_raw": "0",
    "encoder1_raw": "0",
    "target_gravity": "(0.0, 0.0, -9.82)",
    "target_base_acceleration": _Z6,
    "target_base_wrench": _Z6,
    "control_step": "s.tick",
}


def _register_sources(direction: str) -> dict[str, str]:
    """The general-purpose registers of one direction, read from ``ArmStatus.registers``."""
    bits = f"s.registers.{direction}_bits"
    out = {bit_word_name(direction, w): f"({bits} >> {32 * w}) & 0xFFFFFFFF"
           for w in range(WORD_BIT_REGISTERS // 32)}
    out.update({f"{direction}_bit_register_{n}": f"({bits} >> {n}) & 1"
                for n in range(WORD_BIT_REGISTERS, BIT_REGISTERS)})
    for kind in ("int", "double"):
        out.update({f"{direction}_{kind}_register_{n}": f"s.registers.{direction}_{kind}[{n}]"
                    for n in range(REGISTERS)})
    return out


_SOURCES.update(_register_sources("output"))
_SOURCES.update(_register_sources("input"))  # input registers read back


@dataclass(frozen=True)
class OutputField:
    """An output of the RTDE table and where the emulator reads its value."""

    spec: FieldSpec
    expr: str  # a Python expression over ``s: ArmStatus``

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def type(self) -> str:
        return self.spec.type

    @property
    def size(self) -> int:
        return self.spec.size


def _outputs() -> dict[str, OutputField]:
    missing = sorted(set(OUTPUT_FIELDS) - set(_SOURCES))
    if missing:  # a field added to the table needs its source here
        raise RuntimeError(f"RTDE outputs without a source in the emulator: {missing}")
    return {name: OutputField(spec, _SOURCES[name]) for name, spec in OUTPUT_FIELDS.items()}


OUTPUTS: dict[str, OutputField] = _outputs()


def _wire(type_: str) -> tuple[str, int]:
    t = TYPES[type_]
    return t.code, t.count


def _format(fields: Iterable[OutputField | FieldSpec]) -> str:
    return "".join(TYPES[f.type].format for f in fields)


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

    def __init__(self, fields: Sequence[OutputField], recipe_id: int | None) -> None:
        self.fields = tuple(fields)
        self.recipe_id = recipe_id  # None: protocol 1, no id byte
        head = ">HBB" if recipe_id is not None else ">HB"
        self.struct = struct.Struct(head + _format(self.fields))
        consts = [str(self.struct.size), str(int(PackageType.DATA_PACKAGE))]
        consts += [str(recipe_id)] if recipe_id is not None else []
        exprs = [("*" if TYPES[f.type].count > 1 else "") + "(" + f.expr + ")" for f in self.fields]
        # One lambda per recipe: the expressions come from this module's _SOURCES only.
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
            code, count = _wire(field.type)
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
        self._scalar_only = all(TYPES[f.type].count == 1 for f in self.fields)
        self._counts = [TYPES[f.type].count for f in self.fields]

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
            code, count = _wire(field.type)
            flat += _sanitize(values.get(field.name, 0), code, count)
        body = self.struct.pack(recipe_id, *flat)
        return HEADER.pack(len(body) + HEADER.size, PackageType.DATA_PACKAGE) + body


# ----------------------------------------------------------------------------- catalogue

class RTDEFieldCatalogue:
    """The fields one emulated software version offers, and per-recipe packers built from them."""

    def __init__(self, version: SoftwareVersion) -> None:
        self.version = version
        self.outputs = {n: f for n, f in OUTPUTS.items() if version.at_least(*f.spec.since)}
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
