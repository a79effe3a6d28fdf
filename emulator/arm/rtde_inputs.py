"""Applying one RTDE input data package to an arm's ``ArmStatus``.

Fields not in the package keep their value ("inputs retain their last received value"). The mask
fields act on receipt: only bits set in a mask are copied from its companion value field, and a
mask absent from the package counts as 0 (urcl resets its masks to 0 after each send, so a 0 mask
means "leave untouched"). Analog outputs are given as a ratio 0..1 of their range: 4-20 mA in
current mode, 0-10 V in voltage mode; ``IOState.analog_out`` holds amperes or volts.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from urhil.emulator.arm.status import ArmStatus
from urhil.models.rtde import BIT_REGISTERS, REGISTERS, WORD_BIT_REGISTERS, bit_word_name

_CURRENT_RANGE = (0.004, 0.020)  # A
_VOLTAGE_RANGE = (0.0, 10.0)  # V
_WORD = 0xFFFFFFFF

# digital output word layout (IOState): bits 0-7 standard, 8-15 configurable, 16-17 tool
_DIGITAL_GROUPS = (
    ("standard_digital_output_mask", "standard_digital_output", 0, 0xFF),
    ("configurable_digital_output_mask", "configurable_digital_output", 8, 0xFF),
    ("tool_digital_output_mask", "tool_digital_output", 16, 0x03),
)


def _ratio(value: Any) -> float | None:
    try:
        r = float(value)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(r) else min(max(r, 0.0), 1.0)


def _set_int(status: ArmStatus, n: int, value: Any) -> None:
    status.registers.input_int[n] = int(value)


def _set_double(status: ArmStatus, n: int, value: Any) -> None:
    status.registers.input_double[n] = float(value)


def _set_bit(status: ArmStatus, n: int, value: Any) -> None:
    bit = 1 << n
    regs = status.registers
    regs.input_bits = regs.input_bits | bit if value else regs.input_bits & ~bit


def _set_word(status: ArmStatus, shift: int, value: Any) -> None:
    regs = status.registers
    regs.input_bits = (regs.input_bits & ~(_WORD << shift)) | ((int(value) & _WORD) << shift)


_Setter = Callable[[ArmStatus, Any], None]


def _bind(fn: Callable[[ArmStatus, int, Any], None], n: int) -> _Setter:
    return lambda status, value: fn(status, n, value)


# plain register fields: name -> setter
_REGISTER_SETTERS: dict[str, _Setter] = {
    **{bit_word_name("input", w): _bind(_set_word, 32 * w) for w in range(WORD_BIT_REGISTERS // 32)},
    **{f"input_bit_register_{n}": _bind(_set_bit, n) for n in range(WORD_BIT_REGISTERS, BIT_REGISTERS)},
    **{f"input_int_register_{n}": _bind(_set_int, n) for n in range(REGISTERS)},
    **{f"input_double_register_{n}": _bind(_set_double, n) for n in range(REGISTERS)},
}


def apply_inputs(status: ArmStatus, values: dict[str, Any]) -> None:
    """Write one input package's fields (name -> value, as decoded by the RTDE session)."""
    for name, value in values.items():
        setter = _REGISTER_SETTERS.get(name)
        if setter is not None:
            setter(status, value)

    io = status.io
    for mask_name, value_name, shift, width in _DIGITAL_GROUPS:
        mask = (int(values.get(mask_name, 0)) & width) << shift
        if mask and value_name in values:
            io.digital_out = (io.digital_out & ~mask) | ((int(values[value_name]) << shift) & mask)

    analog_mask = int(values.get("standard_analog_output_mask", 0))
    analog_type = int(values.get("standard_analog_output_type", 0))
    for i in (0, 1):
        value_name = f"standard_analog_output_{i}"
        ratio = _ratio(values.get(value_name))
        if not analog_mask >> i & 1 or ratio is None:
            continue
        voltage = bool(analog_type >> i & 1)
        lo, hi = _VOLTAGE_RANGE if voltage else _CURRENT_RANGE
        io.analog_out[i] = lo + ratio * (hi - lo)
        type_bit = 1 << (2 + i)  # analog_io_types bits 2-3: AO0, AO1 (1 = voltage)
        io.analog_io_types = io.analog_io_types | type_bit if voltage else io.analog_io_types & ~type_bit

    if int(values.get("speed_slider_mask", 0)) & 1:
        fraction = _ratio(values.get("speed_slider_fraction"))
        if fraction is not None:
            status.speed_slider = fraction
    # external_force_torque has no home in ArmStatus yet; the URScript side reads it from the event.
