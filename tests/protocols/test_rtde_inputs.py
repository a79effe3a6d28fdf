"""apply_inputs: RTDE input fields onto ArmStatus, with the mask semantics of the RTDE guide."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from urhil.emulator.arm.rtde_inputs import apply_inputs
from urhil.emulator.arm.status import ArmStatus


@given(st.integers(0, 2**18 - 1), st.integers(0, 255), st.integers(0, 255))
def test_standard_digital_output_mask(before: int, mask: int, value: int) -> None:
    s = ArmStatus()
    s.io.digital_out = before
    apply_inputs(s, {"standard_digital_output_mask": mask, "standard_digital_output": value})
    for bit in range(18):
        expected = (value >> bit & 1) if bit < 8 and mask >> bit & 1 else (before >> bit & 1)
        assert s.io.digital_out >> bit & 1 == expected


@given(st.integers(0, 2**18 - 1), st.integers(0, 255), st.integers(0, 255))
def test_configurable_digital_output_mask(before: int, mask: int, value: int) -> None:
    s = ArmStatus()
    s.io.digital_out = before
    apply_inputs(s, {"configurable_digital_output_mask": mask, "configurable_digital_output": value})
    assert s.io.digital_out & 0xFF == before & 0xFF
    assert s.io.digital_out >> 16 == before >> 16
    assert (s.io.digital_out >> 8) & 0xFF == (before >> 8 & 0xFF & ~mask) | (value & mask)


def test_tool_digital_outputs_are_bits_16_17_only() -> None:
    s = ArmStatus()
    apply_inputs(s, {"tool_digital_output_mask": 0xFF, "tool_digital_output": 0xFF})
    assert s.io.digital_out == 0b11 << 16
    apply_inputs(s, {"tool_digital_output_mask": 0b01, "tool_digital_output": 0})
    assert s.io.digital_out == 0b10 << 16


def test_zero_or_missing_mask_leaves_outputs_alone() -> None:
    s = ArmStatus()
    s.io.digital_out = 0b1010
    apply_inputs(s, {"standard_digital_output_mask": 0, "standard_digital_output": 0xFF})
    apply_inputs(s, {"standard_digital_output": 0xFF})
    assert s.io.digital_out == 0b1010
    apply_inputs(s, {"speed_slider_fraction": 0.1})
    assert s.speed_slider == 1.0


def test_analog_outputs() -> None:
    s = ArmStatus()
    apply_inputs(s, {"standard_analog_output_mask": 0b10, "standard_analog_output_type": 0b10,
                     "standard_analog_output_0": 0.9, "standard_analog_output_1": 0.25})
    assert s.io.analog_out == [0.004, 2.5]  # AO0 untouched (mask), AO1 voltage 0-10 V
    assert s.io.analog_io_types == 0b1000
    apply_inputs(s, {"standard_analog_output_mask": 0b11, "standard_analog_output_type": 0b00,
                     "standard_analog_output_0": 1.0, "standard_analog_output_1": 0.5})
    assert s.io.analog_out == pytest.approx([0.020, 0.012])  # current mode: 4-20 mA
    assert s.io.analog_io_types == 0
    apply_inputs(s, {"standard_analog_output_mask": 1, "standard_analog_output_0": math.nan})
    assert s.io.analog_out[0] == pytest.approx(0.020)


@pytest.mark.parametrize("mask,fraction,expected", [(1, 0.3, 0.3), (0, 0.3, 1.0), (1, 7.0, 1.0),
                                                    (1, -1.0, 0.0), (1, math.nan, 1.0)])
def test_speed_slider(mask: int, fraction: float, expected: float) -> None:
    s = ArmStatus()
    apply_inputs(s, {"speed_slider_mask": mask, "speed_slider_fraction": fraction})
    assert s.speed_slider == expected


def test_bit_registers_words_and_individual_bits() -> None:
    s = ArmStatus()
    s.registers.input_bits = 1 << 100
    apply_inputs(s, {"input_bit_registers0_to_31": 0x80000001, "input_bit_registers32_to_63": 0x3})
    assert s.registers.input_bits == (1 << 100) | 0x80000001 | (0x3 << 32)
    apply_inputs(s, {"input_bit_register_64": True, "input_bit_register_100": False,
                     "input_bit_register_127": True})
    assert s.registers.input_bits == 0x80000001 | (0x3 << 32) | (1 << 64) | (1 << 127)
    apply_inputs(s, {"input_bit_registers0_to_31": 0})
    assert s.registers.input_bits & 0xFFFFFFFF == 0 and s.registers.input_bits >> 32 & 0x3 == 0x3


def test_int_and_double_registers_and_unknown_fields() -> None:
    s = ArmStatus()
    apply_inputs(s, {"input_int_register_0": -5, "input_int_register_47": 9, "input_double_register_23": 1.5,
                     "external_force_torque": (1.0,) * 6})
    assert s.registers.input_int[0] == -5 and s.registers.input_int[47] == 9
    assert s.registers.input_double[23] == 1.5
    assert s.registers.output_int == [0] * 48  # inputs never touch the output registers
