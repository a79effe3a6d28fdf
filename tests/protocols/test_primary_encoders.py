"""Primary-interface encoders: robot state (type 16) and robot messages (type 20).

Every package is decoded by a small decoder written here from the reference tables (offsets per
sub-package), not by the encoder's own format strings.
"""

from __future__ import annotations

import re
import struct
from typing import Any

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from urhil.emulator.arm.enums import ControlMode, JointMode, ReportLevel, RobotMode, RuntimeState, SafetyMode
from urhil.emulator.arm.status import ArmStatus, IOState
from urhil.emulator.protocols.primary import (
    RobotStateEncoder,
    encode_error_code,
    encode_key_message,
    encode_popup,
    encode_program_label,
    encode_program_started,
    encode_program_stopped,
    encode_read_only_error,
    encode_request_value,
    encode_robot_state,
    encode_runtime_exception,
    encode_safety_mode_message,
    encode_text_message,
    encode_version_message,
)
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT, SoftwareVersion
from urhil.models.kinhash import kinematics_hash
from urhil.models.params import UR10, UR10E, RobotParams

# Bounded so that float32 fields of the primary interface can hold them (as real values do).
real = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(real, real, real)
vec6 = st.tuples(real, real, real, real, real, real)
modes6 = st.tuples(*[st.sampled_from([int(m) for m in JointMode])] * 6)
versions = st.sampled_from([CB3_DEFAULT, E_SERIES_DEFAULT])


@st.composite
def io_states(draw: st.DrawFn) -> IOState:
    return IOState(
        digital_in=draw(st.integers(0, (1 << 18) - 1)),
        digital_out=draw(st.integers(0, (1 << 18) - 1)),
        analog_in=[draw(real), draw(real)],
        analog_out=[draw(real), draw(real)],
        analog_io_types=draw(st.integers(0, 15)),
        tool_analog_in=[draw(real), draw(real)],
        tool_analog_input_types=draw(st.integers(0, 3)),
        tool_output_voltage=draw(st.sampled_from([0, 12, 24])),
        tool_output_current=draw(real),
        tool_temperature=draw(real),
        io_current=draw(real),
    )


@st.composite
def arm_statuses(draw: st.DrawFn, version: SoftwareVersion | None = None) -> ArmStatus:
    v = version if version is not None else draw(versions)
    kw: dict[str, Any] = {name: draw(vec6) for name in (
        "q_actual", "qd_actual", "q_target", "qd_target", "qdd_target", "current_actual", "current_target",
        "moment_target", "joint_control_output", "joint_temperatures", "joint_voltage", "tcp_pose_actual",
        "tcp_speed_actual", "tcp_force_actual", "tcp_pose_target", "tcp_speed_target", "tcp_offset",
        "payload_inertia")}
    kw |= {name: draw(vec3) for name in ("elbow_position", "elbow_velocity", "tool_accelerometer", "payload_cog")}
    kw |= {name: draw(st.booleans()) for name in (
        "is_robot_connected", "is_real_robot_enabled", "is_power_on", "is_emergency_stopped",
        "is_protective_stopped", "is_program_running", "is_program_paused", "teach_button_pressed")}
    kw |= {name: draw(real) for name in (
        "speed_slider", "speed_scaling", "speed_fraction_limit", "main_voltage", "robot_voltage",
        "robot_current", "masterboard_temperature", "momentum", "payload_mass", "execution_time_ms")}
    return ArmStatus(
        version=v,
        time=draw(st.floats(0, 1e6, allow_nan=False)),
        joint_modes=draw(modes6),
        robot_mode=draw(st.sampled_from(list(RobotMode))),
        safety_mode=draw(st.sampled_from([m for m in SafetyMode if m <= 11])),
        safety_status=draw(st.sampled_from(list(SafetyMode))),
        control_mode=draw(st.sampled_from(list(ControlMode))),
        runtime_state=draw(st.sampled_from(list(RuntimeState))),
        io=draw(io_states()),
        **kw,
    )


def distinct_status(version: SoftwareVersion) -> ArmStatus:
    """Every numeric field a different value, so a swapped field cannot go unnoticed."""
    counter = iter(range(1, 10_000))

    def vec(n: int) -> tuple[float, ...]:
        return tuple(next(counter) + 0.25 for _ in range(n))

    s = ArmStatus(version=version, time=45.002, joint_modes=(253, 255, 239, 238, 252, 251),
                  robot_mode=RobotMode.RUNNING, safety_mode=SafetyMode.REDUCED,
                  safety_status=SafetyMode.AUTOMATIC_MODE_SAFEGUARD_STOP, control_mode=ControlMode.FORCE,
                  runtime_state=RuntimeState.PAUSED, is_power_on=True, is_program_running=True,
                  teach_button_pressed=True)
    for name, value in vars(s).items():
        if isinstance(value, tuple) and name != "joint_modes":
            setattr(s, name, vec(len(value)))
        elif isinstance(value, float) and name not in ("time", "step_time"):
            setattr(s, name, vec(1)[0])
    s.io = IOState(digital_in=0x2_0105, digital_out=0x1_0082, analog_in=[0.011, 2.5], analog_out=[0.006, 7.5],
                   analog_io_types=0b0110, tool_analog_in=[0.5, 9.5], tool_analog_input_types=0b10,
                   tool_output_voltage=24, tool_output_current=0.125, tool_temperature=33.5, io_current=0.75)
    return s


# -- an independent decoder, written from the reference tables (offsets within each sub-package) --

F32 = struct.Struct(">f")


def f32(x: float) -> float:
    return F32.unpack(F32.pack(x))[0]


def u(fmt: str, buf: bytes, off: int) -> tuple:
    return struct.unpack_from(">" + fmt, buf, off)


def split_state(pkg: bytes) -> list[tuple[int, bytes]]:
    size, ptype = u("iB", pkg, 0)
    assert size == len(pkg) and ptype == 16
    subs, off = [], 5
    while off < size:
        length, kind = u("IB", pkg, off)
        assert length >= 5 and off + length <= size
        subs.append((kind, pkg[off:off + length]))
        off += length
    assert off == size
    return subs


def decode_robot_mode(b: bytes) -> dict:
    return dict(timestamp=u("Q", b, 5)[0], flags=tuple(bool(x) for x in b[13:20]), robot_mode=u("b", b, 20)[0],
                control_mode=b[21], speeds=u("3d", b, 22))


def decode_joints(b: bytes) -> list[tuple]:
    return [u("dddffffB", b, 5 + 41 * j) for j in range(6)]


def decode_masterboard(b: bytes) -> dict:
    return dict(di=u("I", b, 5)[0], do=u("I", b, 9)[0], ai_range=(b[13], b[14]), ai=u("dd", b, 15),
                ao_domain=u("bb", b, 31), ao=u("dd", b, 33), floats=u("4f", b, 49), safety_mode=b[65],
                reduced=b[66], euromap=b[67], tail=(u("I", b, 68)[0], b[72], b[73], b[74]))


def decode_tool(b: bytes) -> dict:
    return dict(ranges=(b[5], b[6]), ai=u("dd", b, 7), voltage=u("f", b, 23)[0], out_voltage=b[27],
                current=u("f", b, 28)[0], temperature=u("f", b, 32)[0], mode=b[36])


def decode_kinematics(b: bytes) -> dict:
    return dict(checksum=u("6I", b, 5), theta=u("6d", b, 29), a=u("6d", b, 77), d=u("6d", b, 125),
                alpha=u("6d", b, 173), calibration_status=u("I", b, 221)[0])


def decode_configuration(b: bytes) -> dict:
    return dict(limits=u("12d", b, 5), speeds=u("12d", b, 101), defaults=u("5d", b, 197), a=u("6d", b, 237),
                d=u("6d", b, 285), alpha=u("6d", b, 333), theta=u("6d", b, 381), ints=u("4i", b, 429))


DOC_SIZES_E = [(0, 47), (1, 251), (4, 101), (5, 225), (9, 53), (3, 75), (2, 37), (6, 445), (7, 61), (8, 9),
               (10, 43), (11, 26), (12, 8)]
DOC_SIZES_CB3 = DOC_SIZES_E[:9] + [(8, 7)]


def test_sub_package_order_and_sizes_match_the_tables() -> None:
    e = encode_robot_state(ArmStatus(version=E_SERIES_DEFAULT), UR10E)
    cb3 = encode_robot_state(ArmStatus(version=CB3_DEFAULT), UR10)
    assert [(k, len(b)) for k, b in split_state(e)] == DOC_SIZES_E
    assert [(k, len(b)) for k, b in split_state(cb3)] == DOC_SIZES_CB3
    # Appendix A: the URSim 5.8 robot state (same sub-package list) is 1386 bytes.
    assert len(e) == 1386 and len(cb3) == 1307
    assert len(e) <= 2000  # python-urx's framing limit


def test_robot_mode_46_byte_variant_for_python_urx_011() -> None:
    s = ArmStatus(version=E_SERIES_DEFAULT)
    pkg = RobotStateEncoder(s.version, UR10E, robot_mode_size=46).encode(s)
    subs = dict(split_state(pkg))
    assert len(subs[0]) == 46 and len(pkg) == 1385
    with pytest.raises(ValueError):
        RobotStateEncoder(s.version, UR10E, robot_mode_size=38)


@settings(max_examples=150, deadline=None)
@given(arm_statuses(), st.sampled_from([UR10, UR10E]))
@example(distinct_status(CB3_DEFAULT), UR10)
@example(distinct_status(E_SERIES_DEFAULT), UR10E)
def test_robot_state_round_trip(s: ArmStatus, params: RobotParams) -> None:
    subs = dict(split_state(encode_robot_state(s, params)))
    rm = decode_robot_mode(subs[0])
    assert rm["timestamp"] == round(s.time * 1e9)
    assert rm["flags"] == (s.is_robot_connected, s.is_real_robot_enabled, s.is_power_on, s.is_emergency_stopped,
                           s.is_protective_stopped, s.is_program_running, s.is_program_paused)
    assert rm["robot_mode"] == s.robot_mode and rm["control_mode"] == s.control_mode
    assert rm["speeds"] == (s.speed_slider, s.speed_scaling, s.speed_fraction_limit)
    for j, joint in enumerate(decode_joints(subs[1])):
        assert joint[:3] == (s.q_actual[j], s.q_target[j], s.qd_actual[j])
        assert joint[3:7] == (f32(s.current_actual[j]), f32(s.joint_voltage[j]), f32(s.joint_temperatures[j]), 0.0)
        assert joint[7] == s.joint_modes[j]
    assert u("12d", subs[4], 5) == s.tcp_pose_actual + s.tcp_offset
    mb = decode_masterboard(subs[3])
    io = s.io
    assert (mb["di"], mb["do"]) == (io.digital_in, io.digital_out)
    assert mb["ai_range"] == (io.analog_io_types & 1, io.analog_io_types >> 1 & 1)
    assert mb["ao_domain"] == (io.analog_io_types >> 2 & 1, io.analog_io_types >> 3 & 1)
    assert mb["ai"] == tuple(io.analog_in) and mb["ao"] == tuple(io.analog_out)
    assert mb["floats"] == tuple(map(f32, (s.masterboard_temperature, s.robot_voltage, s.robot_current,
                                           io.io_current)))
    assert mb["safety_mode"] == s.safety_mode and mb["reduced"] == (s.safety_mode == SafetyMode.REDUCED)
    assert mb["euromap"] == 0
    tool = decode_tool(subs[2])
    assert tool["ranges"] == (io.tool_analog_input_types & 1, io.tool_analog_input_types >> 1 & 1)
    assert tool["ai"] == tuple(io.tool_analog_in) and tool["out_voltage"] == io.tool_output_voltage
    assert (tool["current"], tool["temperature"]) == (f32(io.tool_output_current), f32(io.tool_temperature))
    assert tool["mode"] == (253 if s.is_power_on else 239)
    assert u("7d", subs[7], 5)[:6] == s.tcp_force_actual
    assert bool(subs[8][5]) == s.teach_button_pressed
    assert u("6d", subs[9], 5) == (0.0,) * 6


@pytest.mark.parametrize("params", [UR10, UR10E])
@pytest.mark.parametrize("version", [CB3_DEFAULT, E_SERIES_DEFAULT])
def test_kinematics_and_configuration_carry_the_model(params: RobotParams, version: SoftwareVersion) -> None:
    subs = dict(split_state(encode_robot_state(ArmStatus(version=version), params)))
    kin = decode_kinematics(subs[5])
    assert kin["checksum"] == (0xFFFFFFFF,) * 6 and kin["calibration_status"] == 0
    assert (kin["theta"], kin["a"], kin["d"]) == (params.dh_theta, params.dh_a, params.dh_d)
    assert kin["alpha"] == pytest.approx(params.dh_alpha, abs=1e-9)
    # what ur_robot_driver's calibration check computes from these values (§9.1.4)
    assert kinematics_hash(kin["theta"], kin["d"], kin["a"], kin["alpha"]) == params.kinematics_hash
    cfg = decode_configuration(subs[6])
    assert (cfg["a"], cfg["d"], cfg["alpha"], cfg["theta"]) == (kin["a"], kin["d"], kin["alpha"], kin["theta"])
    assert cfg["limits"][0::2] == params.q_min and cfg["limits"][1::2] == params.q_max
    assert cfg["speeds"][0::2] == params.qd_max and all(a > 0 for a in cfg["speeds"][1::2])
    masterboard_version, box, robot_type, sub_type = cfg["ints"]
    assert robot_type == 2  # UR10 and UR10e alike; the series comes from the version (§9.1.3)
    assert sub_type == (3 if version.is_e_series else 2)


def test_e_series_tail_packages() -> None:
    subs = dict(split_state(encode_robot_state(ArmStatus(version=E_SERIES_DEFAULT), UR10E)))
    assert u("?IIIff", subs[11], 5) == (False, 115200, 0, 1, 1.5, 3.5)
    assert tuple(subs[12][5:8]) == (0, 1, 1)


def test_encoder_cache_follows_the_params_object() -> None:
    s = ArmStatus(version=E_SERIES_DEFAULT)
    a = decode_kinematics(dict(split_state(encode_robot_state(s, UR10)))[5])
    b = decode_kinematics(dict(split_state(encode_robot_state(s, UR10E)))[5])
    assert a["d"] == UR10.dh_d and b["d"] == UR10E.dh_d


# -- python-urx's view (its ParserUtils logic, restated): framing rules and version-by-length --------

URX_MASTER_LENGTHS = {38: (3, 0), 46: (3, 2), 47: (3, 5)}  # GitHub master
URX_0_11_LENGTHS = {38: (3, 0), 46: (3, 2)}  # PyPI 0.11.0 (client-expectations §4)


def urx_is_running(pkg: bytes, lengths: dict[int, tuple[int, int]]) -> bool:
    size, ptype = u("iB", pkg, 0)
    assert 5 <= size <= 2000 and ptype == 16  # else urx skips the bytes as garbage
    rm = dict(split_state(pkg))[0]
    version = lengths.get(len(rm), (0, 0))
    fields = u("Q???????B", rm, 5)
    connected, enabled, power, estop, pstop = fields[1:6]
    mode = fields[8]
    expected_mode = 7 if version >= (3, 0) else 0
    return mode == expected_mode and enabled and power and connected and not estop and not pstop


def running_status(version: SoftwareVersion) -> ArmStatus:
    return ArmStatus(version=version, robot_mode=RobotMode.RUNNING, is_power_on=True)


@pytest.mark.parametrize("version", [CB3_DEFAULT, E_SERIES_DEFAULT])
def test_python_urx_sees_a_running_robot(version: SoftwareVersion) -> None:
    s = running_status(version)
    assert urx_is_running(RobotStateEncoder(version, UR10E).encode(s), URX_MASTER_LENGTHS)
    assert not urx_is_running(RobotStateEncoder(version, UR10E).encode(s), URX_0_11_LENGTHS)
    assert urx_is_running(RobotStateEncoder(version, UR10E, robot_mode_size=46).encode(s), URX_0_11_LENGTHS)
    stopped = running_status(version)
    stopped.is_protective_stopped = True
    assert not urx_is_running(RobotStateEncoder(version, UR10E).encode(stopped), URX_MASTER_LENGTHS)


def test_python_urx_sub_package_formats_parse() -> None:
    # urx unpacks prefixes: joints "dddffffB"x6, tool "BBddfBffB", masterboard "iibbddbbddffff",
    # kinematics "6I24dI", configuration "12d12d5d24d4I"; every one must fit its sub-package.
    subs = dict(split_state(encode_robot_state(running_status(E_SERIES_DEFAULT), UR10E)))
    for kind, fmt in [(1, "dddffffB" * 6), (2, "BBddfBffB"), (3, "iibbddbbddffff"), (4, "12d"),
                      (5, "6I24dI"), (6, "12d12d5d24d4I"), (7, "7d"), (8, "??")]:
        assert struct.calcsize(">IB" + fmt) <= len(subs[kind]), kind


# -- robot messages ---------------------------------------------------------------------------------

def split_message(pkg: bytes) -> tuple[int, int, int, bytes]:
    size, ptype, ts, source, kind = u("iBQbB", pkg, 0)
    assert size == len(pkg) <= 2000 and ptype == 20
    return ts, source, kind, pkg[15:]


def test_version_message_matches_the_capture_layout() -> None:
    pkg = encode_version_message(ArmStatus(version=SoftwareVersion(5, 24, 0, 0)))
    ts, source, kind, body = split_message(pkg)
    assert (ts, source, kind) == (0, -2, 3)
    n = body[0]
    assert body[1:1 + n] == b"URControl"
    assert u("BBii", body, 1 + n) == (5, 24, 0, 0)
    assert re.fullmatch(rb"\d\d-\d\d-\d{4}, \d\d:\d\d:\d\d", body[11 + n:])
    assert len(pkg) == 55  # same length as URSim 5.24's capture (same date format)


@given(st.builds(SoftwareVersion, st.integers(0, 255), st.integers(0, 255), st.integers(0, 2**31 - 1),
                 st.integers(0, 2**31 - 1)))
def test_version_message_round_trip(v: SoftwareVersion) -> None:
    _, _, _, body = split_message(encode_version_message(ArmStatus(version=v)))
    n = body[0]
    assert u("BBii", body, 1 + n) == (v.major, v.minor, v.bugfix, v.build)
    # python-urx's older reading ("b A b B i") lands on the same major/minor
    assert (u("b", body, 1 + n)[0], body[2 + n]) == (v.major if v.major < 128 else v.major - 256, v.minor)


texts = st.text(max_size=3000)
ints32 = st.integers(-(2**31), 2**31 - 1)


def clipped(text: str, room: int) -> bytes:
    return text.encode("utf-8", "replace")[:room]


@given(texts, st.integers(0, 2**64 - 1), st.sampled_from([-2, -3, 7]))
def test_text_message_round_trip(text: str, ts: int, source: int) -> None:
    got_ts, got_source, kind, body = split_message(encode_text_message(text, timestamp=ts, source=source))
    assert (got_ts, got_source, kind) == (ts, source, 0)
    assert body == clipped(text, 2000 - 15)


@given(ints32, texts)
def test_program_label_round_trip(label_id: int, text: str) -> None:
    _, _, kind, body = split_message(encode_program_label(label_id, text))
    assert kind == 1 and u("i", body, 0)[0] == label_id and body[4:] == clipped(text, 2000 - 19)


@given(st.integers(0, 2**32 - 1), st.integers(0, 8), st.booleans(), st.booleans(), st.booleans(),
       st.text(max_size=400), texts)
def test_popup_round_trip(rid: int, rtype: int, warning: bool, error: bool, blocking: bool, title: str,
                          text: str) -> None:
    _, _, kind, body = split_message(encode_popup(title, text, request_id=rid, requested_type=rtype,
                                                  warning=warning, error=error, blocking=blocking))
    assert kind == 2
    assert u("II???B", body, 0)[:5] == (rid, rtype, warning, error, blocking)
    n = body[11]
    assert body[12:12 + n] == title.encode("utf-8", "replace")[:255][:n]
    assert n == min(255, len(title.encode("utf-8", "replace")))


@given(st.sampled_from(list(SafetyMode)[:11]), ints32, ints32, st.sampled_from([0, 1, 2, 3]),
       st.integers(-(2**31), 2**32 - 1))
def test_safety_mode_message_round_trip(mode: SafetyMode, code: int, arg: int, dtype: int, data: int) -> None:
    pkg = encode_safety_mode_message(mode, code=code, argument=arg, report_data_type=dtype, report_data=data)
    assert len(pkg) == 32  # §4.6
    _, source, kind, body = split_message(pkg)
    assert (source, kind) == (-3, 5)
    assert u("iiBI", body, 0) == (code, arg, mode, dtype)
    got = u({2: "i", 3: "f"}.get(dtype, "I"), body, 13)[0]
    if dtype == 3:
        assert got == f32(float(data))
    elif dtype == 2:
        assert got == (data if data < 2**31 else data - 2**32)
    else:
        assert got == data % 2**32


@given(ints32, ints32, st.sampled_from(list(ReportLevel)), st.integers(0, 2**32 - 1), texts)
def test_error_code_round_trip(code: int, arg: int, level: ReportLevel, data: int, text: str) -> None:
    _, _, kind, body = split_message(encode_error_code(code, arg, level, text, data_type=1, data=data))
    assert kind == 6 and u("iiiII", body, 0) == (code, arg, level, 1, data)
    assert body[20:] == clipped(text, 2000 - 35)


def test_read_only_error_is_c210_violation() -> None:
    _, _, kind, body = split_message(encode_read_only_error())
    assert kind == 6 and u("iii", body, 0) == (210, 0, ReportLevel.VIOLATION)


@given(st.text(max_size=400), texts, ints32, ints32)
def test_key_message_round_trip(title: str, text: str, code: int, arg: int) -> None:
    _, source, kind, body = split_message(encode_key_message(title, text, code=code, argument=arg))
    assert (source, kind) == (-2, 7)
    c, a, n = u("iiB", body, 0)
    t = title.encode("utf-8", "replace")[:255]
    assert (c, a, n) == (code, arg, len(t)) and body[9:9 + n] == t
    assert body[9 + n:] == clipped(text, 2000 - 24 - n)


def test_program_started_matches_the_capture() -> None:
    # URCL's 5.24 capture: 50 bytes, code 0, argument 0, title PROGRAM_XXX_STARTED, text "textmsg"
    pkg = encode_program_started("textmsg")
    assert len(pkg) == 50
    assert pkg.hex() == ("00000032" "14" "0000000000000000" "fe" "07" "00000000" "00000000" "13"
                         + b"PROGRAM_XXX_STARTED".hex() + b"textmsg".hex())
    assert split_message(encode_program_stopped("f"))[3][9:] == b"PROGRAM_XXX_STOPPEDf"


@given(st.integers(0, 2**32 - 1), st.integers(0, 8), texts)
def test_request_value_round_trip(rid: int, rtype: int, text: str) -> None:
    _, _, kind, body = split_message(encode_request_value(rid, rtype, text))
    assert kind == 9 and u("II", body, 0) == (rid, rtype) and body[8:] == clipped(text, 2000 - 23)


@given(ints32, ints32, texts)
def test_runtime_exception_round_trip(line: int, col: int, text: str) -> None:
    _, source, kind, body = split_message(encode_runtime_exception(line, col, text))
    assert (source, kind) == (-3, 10)
    assert u("ii", body, 0) == (line, col) and body[8:] == clipped(text, 2000 - 23)
