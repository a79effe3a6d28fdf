"""Real-time interface (30003/30013): packet layout per version, and the script-accepting session."""

from __future__ import annotations

import socket
import struct
import threading

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from test_primary_encoders import arm_statuses, distinct_status
from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols.primary_session import InputRejected, KeywordReceived, ScriptReceived
from urhil.emulator.protocols.realtime import RealtimeEncoder, RealtimeSession, encode_realtime, realtime_size
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT, SoftwareVersion

# Reference §7.3: byte offset -> (field, count), restated independently of the encoder.
DOC_TABLE: list[tuple[int, str, int]] = [
    (4, "time", 1), (12, "q_target", 6), (60, "qd_target", 6), (108, "qdd_target", 6),
    (156, "current_target", 6), (204, "moment_target", 6), (252, "q_actual", 6), (300, "qd_actual", 6),
    (348, "current_actual", 6), (396, "joint_control_output", 6), (444, "tcp_pose_actual", 6),
    (492, "tcp_speed_actual", 6), (540, "tcp_force_actual", 6), (588, "tcp_pose_target", 6),
    (636, "tcp_speed_target", 6), (684, "digital_in", 1), (692, "joint_temperatures", 6),
    (740, "execution_time_ms", 1), (748, "zero", 1), (756, "robot_mode", 1), (764, "joint_modes", 6),
    (812, "safety_mode", 1), (820, "zero", 6), (868, "tool_accelerometer", 3), (892, "zero", 6),
    (940, "speed_scaling", 1), (948, "momentum", 1), (956, "zero", 2), (972, "main_voltage", 1),
    (980, "robot_voltage", 1), (988, "robot_current", 1), (996, "joint_voltage", 6),
    (1044, "digital_out", 1), (1052, "runtime_state", 1), (1060, "elbow_position", 3),
    (1084, "elbow_velocity", 3), (1108, "safety_status", 1), (1116, "zero", 3), (1140, "payload_mass", 1),
    (1148, "payload_cog", 3), (1172, "payload_inertia", 6),
]


def expected(s: ArmStatus, name: str, count: int) -> tuple[float, ...]:
    if name == "zero":
        return (0.0,) * count
    value = getattr(s.io, name) if name in ("digital_in", "digital_out") else getattr(s, name)
    values = value if count > 1 else (value,)
    return tuple(float(v) for v in values)


def test_table_is_contiguous_and_ends_at_1220() -> None:
    off = 4
    for start, _, count in DOC_TABLE:
        assert start == off
        off += 8 * count
    assert off == 1220


@pytest.mark.parametrize(("version", "size"), [
    (SoftwareVersion(3, 1), 1044), (SoftwareVersion(3, 4), 1060), (SoftwareVersion(3, 9), 1108),
    (CB3_DEFAULT, 1116), (SoftwareVersion(5, 3), 1108), (SoftwareVersion(5, 9), 1116),
    (SoftwareVersion(5, 10), 1220), (E_SERIES_DEFAULT, 1220), (SoftwareVersion(10, 7), 1220),
])
def test_size_by_version(version: SoftwareVersion, size: int) -> None:
    assert realtime_size(version) == size
    pkt = encode_realtime(ArmStatus(version=version), version)
    assert len(pkt) == size and struct.unpack_from(">i", pkt)[0] == size


@settings(max_examples=150, deadline=None)
@given(arm_statuses(), st.sampled_from([SoftwareVersion(3, 4), SoftwareVersion(3, 9), CB3_DEFAULT,
                                        SoftwareVersion(5, 9), E_SERIES_DEFAULT]))
@example(distinct_status(E_SERIES_DEFAULT), E_SERIES_DEFAULT)
@example(distinct_status(CB3_DEFAULT), CB3_DEFAULT)
def test_fields_at_their_documented_offsets(s: ArmStatus, version: SoftwareVersion) -> None:
    pkt = RealtimeEncoder(version).encode(s)
    for off, name, count in DOC_TABLE:
        if off + 8 * count > len(pkt):
            break
        assert struct.unpack_from(f">{count}d", pkt, off) == expected(s, name, count), name


def test_python_urx_indices_for_5_9() -> None:
    # urx URRTMonitor reads size, then unpacks the body as doubles and takes fixed indices (§7.4).
    s = ArmStatus(version=SoftwareVersion(5, 9), time=12.5, q_actual=(1, 2, 3, 4, 5, 6),
                  tcp_pose_target=(0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    s.io.digital_out = 5
    pkt = encode_realtime(s, s.version)
    unp = struct.unpack(f"!{(len(pkt) - 4) // 8}d", pkt[4:])
    assert len(unp) >= 139  # urx needs >= 1112 body bytes for urFirm 5.9
    assert unp[0] == 12.5 and unp[31:37] == (1, 2, 3, 4, 5, 6) and unp[73:79] == s.tcp_pose_target
    assert unp[94] == s.robot_mode and unp[130] == 5.0 and unp[138] == s.safety_status


# -- session ------------------------------------------------------------------------------------

def test_session_accepts_script_like_30002() -> None:
    rt = RealtimeSession(readonly=False)
    assert rt.initial_bytes(ArmStatus()) == b""
    assert not rt.wants_message(7)
    ev = rt.receive_data(b"def rtde_control():\n    textmsg(\"x\")\nend\npower on\n")
    assert isinstance(ev[0], ScriptReceived) and ev[0].program.name == "rtde_control"
    assert ev[1] == KeywordReceived("power on")


def test_read_only_twin_rejects() -> None:
    ev = RealtimeSession(readonly=True).receive_data(b"def f():\nend\n")
    assert ev == [InputRejected("def f():\nend\n")]


def capture_ur_rtde_script() -> bytes:
    """The control script as ur_rtde 1.6.5 uploads it to 30003, captured on a loopback socket."""
    script_client = pytest.importorskip("script_client")
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    got: list[bytes] = []

    def accept() -> None:
        conn, _ = srv.accept()
        conn.settimeout(2.0)
        chunks = []
        try:
            while data := conn.recv(65536):
                chunks.append(data)
        except TimeoutError:
            pass
        got.append(b"".join(chunks))
        conn.close()

    t = threading.Thread(target=accept, daemon=True)
    t.start()
    client = script_client.ScriptClient("127.0.0.1", 5, 15, srv.getsockname()[1])
    client.connect()
    assert client.sendScript()
    client.disconnect()
    t.join(5.0)
    srv.close()
    return got[0]


@settings(max_examples=20, deadline=None)
@given(st.lists(st.integers(0, 50_000), max_size=40))
def test_ur_rtde_control_script_is_one_program(cuts: list[int]) -> None:
    script = _UR_RTDE.get("script") or _UR_RTDE.setdefault("script", capture_ur_rtde_script())
    assert len(script) > 40_000
    rt = RealtimeSession(readonly=False)
    points = sorted({c % len(script) for c in cuts} - {0})  # b"" would mean end of stream
    events = []
    for a, b in zip([0, *points], [*points, len(script)], strict=True):
        events += rt.receive_data(script[a:b])
    events += rt.receive_data(b"")
    assert len(events) == 1 and isinstance(events[0], ScriptReceived)
    prog = events[0].program
    assert (prog.kind, prog.name, prog.first_line) == ("def", "rtde_control", 1)
    assert prog.text.rstrip("\n") == script.decode().rstrip("\n")


_UR_RTDE: dict[str, bytes] = {}
