"""RTDE field catalogue: exact type strings, version gating, packing of every field."""

from __future__ import annotations

import struct

import pytest
from urhil.emulator.arm.enums import RobotMode, RuntimeState
from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols.rtde_fields import RTDEFieldCatalogue, frequency_divisor
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT, SoftwareVersion
from urhil.models.rtde import INPUT_FIELDS, NOT_FOUND, OUTPUT_FIELDS

NEWEST = SoftwareVersion(5, 25, 0, 0)

# ur_client_library's table (src/rtde/data_package.cpp), non-register entries
URCL_TYPES = {
    "timestamp": "DOUBLE", "target_q": "VECTOR6D", "target_qd": "VECTOR6D", "target_qdd": "VECTOR6D",
    "target_current": "VECTOR6D", "target_moment": "VECTOR6D", "actual_q": "VECTOR6D", "actual_qd": "VECTOR6D",
    "actual_current": "VECTOR6D", "actual_current_window": "VECTOR6D", "joint_control_output": "VECTOR6D",
    "actual_TCP_pose": "VECTOR6D", "actual_TCP_speed": "VECTOR6D", "actual_TCP_force": "VECTOR6D",
    "target_TCP_pose": "VECTOR6D", "target_TCP_speed": "VECTOR6D", "actual_digital_input_bits": "UINT64",
    "joint_temperatures": "VECTOR6D", "actual_execution_time": "DOUBLE", "robot_mode": "INT32",
    "joint_mode": "VECTOR6INT32", "safety_mode": "INT32", "safety_status": "INT32",
    "actual_tool_accelerometer": "VECTOR3D", "speed_scaling": "DOUBLE", "target_speed_fraction": "DOUBLE",
    "actual_momentum": "DOUBLE", "actual_main_voltage": "DOUBLE", "actual_robot_voltage": "DOUBLE",
    "actual_robot_current": "DOUBLE", "actual_joint_voltage": "VECTOR6D", "actual_digital_output_bits": "UINT64",
    "runtime_state": "UINT32", "elbow_position": "VECTOR3D", "elbow_velocity": "VECTOR3D",
    "robot_status_bits": "UINT32", "safety_status_bits": "UINT32", "analog_io_types": "UINT32",
    "standard_analog_input0": "DOUBLE", "standard_analog_input1": "DOUBLE", "standard_analog_output0": "DOUBLE",
    "standard_analog_output1": "DOUBLE", "io_current": "DOUBLE", "euromap67_input_bits": "UINT32",
    "euromap67_output_bits": "UINT32", "euromap67_24V_voltage": "DOUBLE", "euromap67_24V_current": "DOUBLE",
    "tool_mode": "UINT32", "tool_analog_input_types": "UINT32", "tool_analog_input0": "DOUBLE",
    "tool_analog_input1": "DOUBLE", "tool_output_voltage": "INT32", "tool_output_current": "DOUBLE",
    "tool_temperature": "DOUBLE", "tcp_force_scalar": "DOUBLE", "output_bit_registers0_to_31": "UINT32",
    "output_bit_registers32_to_63": "UINT32", "payload": "DOUBLE", "payload_cog": "VECTOR3D",
    "payload_inertia": "VECTOR6D", "script_control_line": "UINT32", "ft_raw_wrench": "VECTOR6D",
    "joint_position_deviation_ratio": "DOUBLE", "collision_detection_ratio": "DOUBLE",
    "time_scale_source": "INT32", "tcp_offset": "VECTOR6D", "tool_output_mode": "UINT8",
    "tool_digital_output0_mode": "UINT8", "tool_digital_output1_mode": "UINT8",
    "input_bit_registers0_to_31": "UINT32", "input_bit_registers32_to_63": "UINT32",
}
URCL_INPUT_TYPES = {
    "speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE", "standard_digital_output_mask": "UINT8",
    "standard_digital_output": "UINT8", "configurable_digital_output_mask": "UINT8",
    "configurable_digital_output": "UINT8", "tool_digital_output_mask": "UINT8", "tool_digital_output": "UINT8",
    "standard_analog_output_mask": "UINT8", "standard_analog_output_type": "UINT8",
    "standard_analog_output_0": "DOUBLE", "standard_analog_output_1": "DOUBLE",
    "input_bit_registers0_to_31": "UINT32", "input_bit_registers32_to_63": "UINT32",
}


@pytest.mark.parametrize("name,type_", sorted(URCL_TYPES.items()))
def test_output_types_match_urcl(name: str, type_: str) -> None:
    assert RTDEFieldCatalogue(NEWEST).output_type(name) == type_


@pytest.mark.parametrize("name,type_", sorted(URCL_INPUT_TYPES.items()))
def test_input_types_match_urcl(name: str, type_: str) -> None:
    assert RTDEFieldCatalogue(NEWEST).input_type(name) == type_


def test_register_families() -> None:
    cat = RTDEFieldCatalogue(NEWEST)
    for n in range(48):
        for direction in ("input", "output"):
            assert cat.output_type(f"{direction}_int_register_{n}") == "INT32"
            assert cat.output_type(f"{direction}_double_register_{n}") == "DOUBLE"
        assert cat.input_type(f"input_int_register_{n}") == "INT32"
        assert cat.input_type(f"input_double_register_{n}") == "DOUBLE"
        assert cat.input_type(f"output_int_register_{n}") == NOT_FOUND  # outputs cannot be written
    for n in range(128):
        expected = "BOOL" if n >= 64 else NOT_FOUND
        assert cat.output_type(f"output_bit_register_{n}") == expected
        assert cat.input_type(f"input_bit_register_{n}") == expected
    assert cat.output_type("output_int_register_48") == NOT_FOUND


def test_version_gating_of_register_ranges() -> None:
    low, high = ("output_int_register_23", "output_int_register_24")
    assert [RTDEFieldCatalogue(v).output_type(high) for v in
            (SoftwareVersion(3, 8), SoftwareVersion(3, 9), SoftwareVersion(5, 2), SoftwareVersion(5, 3))] == [
        NOT_FOUND, "INT32", NOT_FOUND, "INT32"]
    assert RTDEFieldCatalogue(SoftwareVersion(3, 3)).output_type(low) == NOT_FOUND
    assert RTDEFieldCatalogue(SoftwareVersion(3, 4)).output_type(low) == "INT32"


def test_every_field_packs_from_a_default_status() -> None:
    """Catches a broken getter expression: every field alone, then all of them in one recipe."""
    cat = RTDEFieldCatalogue(NEWEST)
    status = ArmStatus()
    assert set(cat.outputs) == set(OUTPUT_FIELDS)  # the newest version has them all
    for name, spec in OUTPUT_FIELDS.items():
        packer = cat.output_packer([name], 1)
        assert len(packer._fast(status)) == 4 + spec.size, name  # the fast path, not the fallback
    everything = list(OUTPUT_FIELDS)[:300]
    assert len(cat.output_packer(everything, 1).pack(status)) == 4 + sum(OUTPUT_FIELDS[n].size for n in everything)
    assert set(INPUT_FIELDS) <= set(cat.inputs)


def test_values_come_from_the_status() -> None:
    s = ArmStatus(time=7.0, robot_mode=RobotMode.RUNNING, runtime_state=RuntimeState.PLAYING,
                  is_power_on=True, is_program_running=True, payload_mass=3.5, speed_slider=0.4)
    s.io.digital_out = 0x30003
    s.registers.output_int[19] = -3
    s.registers.input_double[40] = 2.25
    s.registers.output_bits = (1 << 127) | (0xABCD << 32) | 5
    names = ["timestamp", "robot_mode", "runtime_state", "robot_status_bits", "payload", "target_speed_fraction",
             "actual_digital_output_bits", "output_int_register_19", "input_double_register_40",
             "output_bit_register_127", "output_bit_register_64", "output_bit_registers0_to_31",
             "output_bit_registers32_to_63", "safety_status_bits"]
    payload = RTDEFieldCatalogue(E_SERIES_DEFAULT).output_packer(names, 1).pack(s)
    assert struct.unpack(">HBBdiIIddQid??III", payload) == (
        len(payload), 85, 1, 7.0, 7, 2, 0b11, 3.5, 0.4, 0x30003, -3, 2.25, True, False, 5, 0xABCD, 1)


@pytest.mark.parametrize("version", [CB3_DEFAULT, E_SERIES_DEFAULT])
def test_cb3_has_no_e_series_only_fields(version: SoftwareVersion) -> None:
    cat = RTDEFieldCatalogue(version)
    e_only = {"ft_raw_wrench", "tool_output_mode", "actual_current_window"}
    assert all((cat.output_type(n) == NOT_FOUND) != version.is_e_series for n in e_only)


@pytest.mark.parametrize("freq,max_,expected", [
    (500.0, 500.0, 1), (250.0, 500.0, 2), (200.0, 500.0, 3), (300.0, 500.0, 2), (125.0, 125.0, 1),
    (0.0, 500.0, None), (-5.0, 500.0, None), (float("nan"), 500.0, None), (float("inf"), 500.0, None),
    (500.0, 125.0, None), (5e-324, 500.0, None), (0.001, 500.0, 500000),
])
def test_frequency_divisor(freq: float, max_: float, expected: int | None) -> None:
    assert frequency_divisor(freq, max_) == expected


def test_tiny_frequency_is_valid_but_never_due() -> None:
    divisor = frequency_divisor(1e-300, 500.0)
    assert divisor is not None and divisor > 10**300
