"""The wire facts of models/ against the figures the UR guides give."""

from __future__ import annotations

import pytest
from urhil.models import realtime, rtde, series
from urhil.models.safety import MODE_OF_STATUS, safety_status_bits
from urhil.models.ur_enums import SafetyMode, mask, robot_status_bits


@pytest.mark.parametrize("major,cycle,frequency", [(3, 0.008, 125.0), (5, 0.002, 500.0), (10, 0.002, 500.0)])
def test_the_control_cycle_of_each_generation(major: int, cycle: float, frequency: float) -> None:
    assert series.cycle_s(major) == cycle
    assert series.control_frequency(major) == frequency
    assert series.SoftwareVersion(major, 0).is_e_series == (major >= 5)


def test_rtde_type_sizes() -> None:
    sizes = {name: t.size for name, t in rtde.TYPES.items()}
    assert sizes == {"BOOL": 1, "UINT8": 1, "UINT32": 4, "UINT64": 8, "INT32": 4, "DOUBLE": 8,
                     "VECTOR3D": 24, "VECTOR6D": 48, "VECTOR6INT32": 24, "VECTOR6UINT32": 24}
    assert all(f.type in rtde.TYPES for f in [*rtde.OUTPUT_FIELDS.values(), *rtde.INPUT_FIELDS.values()])


def test_the_register_fields() -> None:
    names = set(rtde.INPUT_FIELDS)
    assert {"input_bit_registers0_to_31", "input_bit_registers32_to_63", "input_bit_register_64",
            "input_bit_register_127", "input_int_register_0", "input_int_register_47",
            "input_double_register_47"} <= names
    assert "input_bit_register_63" not in names and "input_int_register_48" not in names
    assert rtde.INPUT_FIELDS["input_int_register_23"].since == rtde.REG_LOW
    assert rtde.INPUT_FIELDS["input_int_register_24"].since == rtde.REG_HIGH


def test_the_real_time_layout_offsets() -> None:
    # byte offsets the Client Interface guide's table gives
    assert realtime.FULL_SIZE == 1220
    assert [realtime.offset(n) for n in ("timestamp", "q_actual", "digital_input_bits", "robot_mode",
                                         "safety_mode", "speed_scaling", "digital_outputs", "elbow_position",
                                         "safety_status", "payload_mass")] == [
        4, 252, 684, 756, 812, 940, 1044, 1060, 1108, 1140]
    assert [realtime.packet_size(*v) for v in ((3, 1), (3, 4), (3, 9), (3, 15), (5, 3), (5, 9), (5, 15))] == [
        1044, 1060, 1108, 1116, 1108, 1116, 1220]


@pytest.mark.parametrize("status,bits", [
    (SafetyMode.NORMAL, {0}), (SafetyMode.REDUCED, {1}), (SafetyMode.PROTECTIVE_STOP, {2, 10}),
    (SafetyMode.RECOVERY, {3}), (SafetyMode.SAFEGUARD_STOP, {4, 10}),
    (SafetyMode.AUTOMATIC_MODE_SAFEGUARD_STOP, {4, 10}), (SafetyMode.SYSTEM_EMERGENCY_STOP, {5, 7, 10}),
    (SafetyMode.ROBOT_EMERGENCY_STOP, {6, 7, 10}), (SafetyMode.VIOLATION, {8, 10}), (SafetyMode.FAULT, {9, 10}),
    (SafetyMode.UNDEFINED_SAFETY_MODE, {10}), (99, {10}),
])
def test_safety_status_bits(status: int, bits: set[int]) -> None:
    assert safety_status_bits(status) == mask(*bits)


def test_robot_status_bits() -> None:
    assert robot_status_bits(True, False, False, False) == 0b0001
    assert robot_status_bits(True, True, False, True) == 0b1011


def test_every_extended_status_shows_as_a_mode_of_the_first_family() -> None:
    for status in SafetyMode:
        if status > SafetyMode.UNDEFINED_SAFETY_MODE:
            assert MODE_OF_STATUS[status] <= SafetyMode.UNDEFINED_SAFETY_MODE
