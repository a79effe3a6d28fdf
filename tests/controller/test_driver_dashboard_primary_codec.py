"""Dashboard and primary-interface client codecs against tiny server-side encoders written here."""

from __future__ import annotations

import struct

from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.controller.driver.dashboard_codec import (
    DashboardSession,
    Greeting,
    ProtocolError,
    Reply,
    State,
    parse_bool,
    parse_polyscope_version,
    parse_program_state,
    parse_robot_mode,
    parse_safety_mode,
    parse_safety_status,
)
from urhil.controller.driver.enums import ProgramState, RobotMode, SafetyMode
from urhil.controller.driver.primary_codec import (
    ErrorCode,
    KeyMessage,
    OtherPackage,
    PrimarySession,
    RobotMessage,
    RobotState,
    RuntimeException,
    SafetyModeMessage,
    TextMessage,
    VersionMessage,
    encode_keyword,
    encode_script,
    program_name,
)
from urhil.controller.driver.primary_codec import ProtocolError as PrimaryProtocolError

line_st = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), min_size=1, max_size=80)


def split(data: bytes, cuts: list[int]) -> list[bytes]:
    pts = sorted({c % (len(data) + 1) for c in cuts})
    out, last = [], 0
    for p in pts + [len(data)]:
        out.append(data[last:p])
        last = p
    return out


# ----------------------------------------------------------------------------------------- dashboard


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(line_st, line_st), min_size=1, max_size=10), st.lists(st.integers(0, 3000), max_size=8))
def test_dashboard_pairs_replies_with_commands(pairs, cuts) -> None:
    s = DashboardSession()
    sent = b"".join(s.send(c) for c, _ in pairs)
    assert sent == b"".join(c.encode() + b"\n" for c, _ in pairs)
    wire = b"Connected: Universal Robots Dashboard Server\n" + b"".join(r.encode() + b"\n" for _, r in pairs)
    events = [e for chunk in split(wire, cuts) for e in s.receive_data(chunk)]
    assert events[0] == Greeting("Connected: Universal Robots Dashboard Server")
    assert events[1:] == [Reply(c, r) for c, r in pairs]


def test_dashboard_quit_unsolicited_and_long_lines() -> None:
    s = DashboardSession()
    s.receive_data(b"Connected: x\n")
    assert s.receive_data(b"stray\n") == [ProtocolError("unsolicited line 'stray'", fatal=False)]
    s.send("power on")
    (r,) = s.receive_data(b"Powering on\r\n")
    assert r == Reply("power on", "Powering on") and r.ok
    s.send("play")
    (r,) = s.receive_data(b"Failed to execute: play\n")
    assert not r.ok
    s.send("quit")
    assert s.receive_data(b"Disconnected\n") == [Reply("quit", "Disconnected")] and s.state is State.CLOSED
    s2 = DashboardSession()
    (e,) = s2.receive_data(b"x" * 5000)
    assert isinstance(e, ProtocolError) and e.fatal


def test_dashboard_parsers() -> None:
    assert parse_robot_mode("Robotmode: RUNNING") is RobotMode.RUNNING
    assert parse_robot_mode("Robotmode: NO_CONTROLLER") is RobotMode.NO_CONTROLLER
    assert parse_robot_mode("Robotmode: SPINNING") is None
    assert parse_safety_mode("Safetymode: PROTECTIVE_STOP") is SafetyMode.PROTECTIVE_STOP
    assert parse_safety_status("Safetystatus: VALIDATE_JOINT") is SafetyMode.VALIDATE_JOINT_ID
    assert parse_program_state("STOPPED <unnamed>") == (ProgramState.STOPPED, "<unnamed>")
    assert parse_program_state("PLAYING wait_program.urp") == (ProgramState.PLAYING, "wait_program.urp")
    assert parse_program_state("could not understand") is None
    assert parse_polyscope_version("URSoftware 5.15.0.114234 (Jan 01 2024)") == (5, 15, 0, 114234)
    assert parse_polyscope_version("nope") is None
    assert parse_bool("true") is True and parse_bool("Program running: false") is False and parse_bool("?") is None


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=3000))
def test_dashboard_random_bytes_never_raise(data) -> None:
    s = DashboardSession()
    s.send("robotmode")
    for i in range(0, len(data), 101):
        s.receive_data(data[i:i + 101])


# ------------------------------------------------------------------------------------------- primary


def package(ptype: int, body: bytes) -> bytes:
    return struct.pack(">iB", len(body) + 5, ptype) + body


def sub(stype: int, body: bytes) -> bytes:
    return struct.pack(">IB", len(body) + 5, stype) + body


def robot_message(stype: int, body: bytes, ts: int = 7, source: int = -2) -> bytes:
    return package(20, struct.pack(">QbB", ts, source, stype) + body)


f64 = st.floats(allow_nan=False, allow_infinity=False, width=64)
f32 = st.floats(allow_nan=False, allow_infinity=False, width=32)
six = st.tuples(*[f64] * 6)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**63), st.lists(st.booleans(), min_size=7, max_size=7), st.integers(-1, 8),
       st.integers(0, 3), f64, f64, st.lists(st.tuples(f64, f64, f64, f32, f32, f32, st.integers(235, 255)),
                                             min_size=6, max_size=6),
       six, six, st.binary(max_size=40), st.lists(st.integers(0, 2000), max_size=5))
def test_robot_state_sub_packages(ts, flags, mode, ctrl, slider, scaling, joints, pose, offset, unknown, cuts) -> None:
    mode_body = struct.pack(">Q7?bBddd", ts, *flags, mode, ctrl, slider, scaling, 1.0) + b"\x00"
    joint_body = b"".join(struct.pack(">dddffffB", q, qt, qd, i, v, t, 0.0, jm) for q, qt, qd, i, v, t, jm in joints)
    cart_body = struct.pack(">12d", *pose, *offset)
    wire = package(16, sub(0, mode_body) + sub(1, joint_body) + sub(42, unknown) + sub(4, cart_body))
    s = PrimarySession()
    events = [e for chunk in split(wire * 2, cuts) for e in s.receive_data(chunk)]
    assert len(events) == 2
    for ev in events:
        assert isinstance(ev, RobotState)
        m = ev.robot_mode
        assert m is not None and m.timestamp == ts and m.robot_mode == mode and m.control_mode == ctrl
        assert [m.real_robot_connected, m.real_robot_enabled, m.power_on, m.emergency_stopped,
                m.protective_stopped, m.program_running, m.program_paused] == flags
        assert (m.target_speed_fraction, m.speed_scaling) == (slider, scaling)
        assert ev.joints is not None
        assert list(ev.joints.q_actual) == [j[0] for j in joints]
        assert list(ev.joints.motor_temperature) == [j[5] for j in joints]
        assert list(ev.joints.joint_mode) == [j[6] for j in joints]
        assert ev.cartesian is not None and ev.cartesian.tcp_pose == pose and ev.cartesian.tcp_offset == offset
        assert ev.raw == {42: unknown}


@settings(max_examples=100, deadline=None)
@given(line_st, st.integers(0, 255), st.integers(0, 255), st.integers(-(2**31), 2**31 - 1),
       st.integers(-(2**31), 2**31 - 1), line_st, st.integers(-(2**31), 2**31 - 1), st.integers(0, 5))
def test_robot_messages(text, major, minor, bugfix, build, title, code, level) -> None:
    name = b"URControl"
    wire = (robot_message(3, bytes([len(name)]) + name + struct.pack(">BBii", major, minor, bugfix, build)
                          + b"01-01-2024, 00:00:00")
            + robot_message(0, text.encode(), source=-3)
            + robot_message(7, struct.pack(">iiB", code, 0, len(title)) + title.encode() + text.encode())
            + robot_message(6, struct.pack(">iiiII", code, 1, level, 0, 9) + text.encode())
            + robot_message(10, struct.pack(">ii", 2, 3) + text.encode())
            + robot_message(5, struct.pack(">iiBII", 0, 0, 3, 0, 1))
            + robot_message(99, b"abc")
            + package(25, b"whatever"))
    s = PrimarySession()
    events = s.receive_data(wire)
    assert events == [
        VersionMessage(7, -2, "URControl", major, minor, bugfix, build, "01-01-2024, 00:00:00"),
        TextMessage(7, -3, text),
        KeyMessage(7, -2, code, 0, title, text),
        ErrorCode(7, -2, code, 1, level, 0, 9, text),
        RuntimeException(7, -2, 2, 3, text),
        SafetyModeMessage(7, -2, 0, 0, 3, 0),
        RobotMessage(7, -2, 99, b"abc"),
        OtherPackage(25, b"whatever"),
    ]


def test_short_sub_packages_are_kept_raw_and_bad_lengths_close() -> None:
    s = PrimarySession()
    (st_,) = s.receive_data(package(16, sub(0, b"\x00" * 10) + sub(1, b"\x01" * 20)))
    assert st_.robot_mode is None and st_.joints is None and set(st_.raw) == {0, 1}
    (ev,) = s.receive_data(robot_message(7, struct.pack(">iiB", 0, 0, 200) + b"short"))
    assert isinstance(ev, RobotMessage)  # title longer than the message: not decoded
    (ev,) = s.receive_data(struct.pack(">iB", 3, 16))
    assert isinstance(ev, PrimaryProtocolError) and s.receive_data(b"more") == []


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000))
def test_primary_random_bytes_never_raise(data) -> None:
    s = PrimarySession()
    for i in range(0, len(data), 64):
        s.receive_data(data[i:i + 64])
    # and random bodies inside valid frames
    s2 = PrimarySession()
    s2.receive_data(package(16, data) + package(20, data + b"\x00" * 10))


def test_script_encoding_and_program_name() -> None:
    assert encode_script("def a():\n  textmsg(1)\nend") == b"def a():\n  textmsg(1)\nend\n"
    assert encode_script("x\n") == b"x\n"
    assert encode_keyword("power on") == b"power on\n"
    assert program_name("stop program\ndef my_prog():\n  sync()\nend\n") == "my_prog"
    assert program_name("sec s1():\nend") == "s1"
    assert program_name("textmsg(1)") is None
