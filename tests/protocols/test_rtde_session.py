"""RTDE server session: the real clients' setup sequences byte for byte, recipes, claims, frequency."""

from __future__ import annotations

import math
import struct
import time

import pytest
from urhil.emulator.arm.rtde_inputs import apply_inputs
from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols.rtde import (
    CloseConnection,
    InputClaims,
    InputsReceived,
    Paused,
    ProtocolError,
    RTDEServerSession,
    Started,
    State,
    TextMessageReceived,
)
from urhil.emulator.protocols.rtde_fields import RTDEFieldCatalogue
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT, SoftwareVersion

# ----------------------------------------------------------------------------- wire helpers (independent)


def frame(ptype: str, payload: bytes = b"") -> bytes:
    return struct.pack(">HB", len(payload) + 3, ord(ptype)) + payload


def unframe(data: bytes) -> list[tuple[str, bytes]]:
    out, pos = [], 0
    while pos < len(data):
        size = struct.unpack_from(">H", data, pos)[0]
        out.append((chr(data[pos + 2]), data[pos + 3:pos + size]))
        pos += size
    assert pos == len(data)
    return out


def v2_text(data: bytes) -> tuple[str, int]:
    ptype, p = unframe(data)[-1]
    assert ptype == "M"
    return p[1:1 + p[0]].decode(), p[-1]


def session(version: SoftwareVersion = E_SERIES_DEFAULT, claims: InputClaims | None = None,
            protocol: int = 2) -> RTDEServerSession:
    s = RTDEServerSession(RTDEFieldCatalogue(version), claims or InputClaims())
    if protocol == 2:
        assert s.receive_data(frame("V", b"\x00\x02")) == []
        assert s.data_to_send() == b"\x00\x04V\x01"
    return s


def exchange(s: RTDEServerSession, request: bytes) -> list[tuple[str, bytes]]:
    s.receive_data(request)
    return unframe(s.data_to_send())


# ----------------------------------------------------------------------------- ur_rtde 1.6.5 (doc 4.8, 4.5, capture)

RECEIVE_BASE = (
    "timestamp,target_q,target_qd,target_qdd,target_current,target_moment,actual_q,actual_qd,actual_current,"
    "joint_control_output,actual_TCP_pose,actual_TCP_speed,actual_TCP_force,target_TCP_pose,target_TCP_speed,"
    "actual_digital_input_bits,joint_temperatures,actual_execution_time,robot_mode,joint_mode,safety_mode,"
    "actual_tool_accelerometer,speed_scaling,target_speed_fraction,actual_momentum,actual_main_voltage,"
    "actual_robot_voltage,actual_robot_current,actual_joint_voltage,actual_digital_output_bits,runtime_state,"
    "standard_analog_input0,standard_analog_input1,standard_analog_output0,standard_analog_output1,"
    "robot_status_bits,safety_status_bits,"
)
RECEIVE_REGS = (
    "output_int_register_2,output_int_register_12,output_int_register_13,output_int_register_14,"
    "output_int_register_15,output_int_register_16,output_int_register_17,output_int_register_18,"
    "output_int_register_19,output_double_register_12,output_double_register_13,output_double_register_14,"
    "output_double_register_15,output_double_register_16,output_double_register_17,output_double_register_18,"
    "output_double_register_19,"
)
RECEIVE_NAMES_E = RECEIVE_BASE + "ft_raw_wrench,payload,payload_cog,payload_inertia," + RECEIVE_REGS
RECEIVE_NAMES_CB3 = RECEIVE_BASE + "payload,payload_cog,payload_inertia," + RECEIVE_REGS

RECEIVE_TYPES_BASE = (
    "DOUBLE," + "VECTOR6D," * 14 + "UINT64,VECTOR6D,DOUBLE,INT32,VECTOR6INT32,INT32,VECTOR3D,"
    + "DOUBLE," * 6 + "VECTOR6D,UINT64,UINT32," + "DOUBLE," * 4 + "UINT32,UINT32,"
)
RECEIVE_TYPES_REGS = "INT32," * 9 + ",".join(["DOUBLE"] * 8)
RECEIVE_TYPES_E = RECEIVE_TYPES_BASE + "VECTOR6D,DOUBLE,VECTOR3D,VECTOR6D," + RECEIVE_TYPES_REGS
RECEIVE_TYPES_CB3 = RECEIVE_TYPES_BASE + "DOUBLE,VECTOR3D,VECTOR6D," + RECEIVE_TYPES_REGS

CONTROL_OUTPUTS = ("timestamp,robot_status_bits,safety_status_bits,runtime_state,output_int_register_0,"
                   "output_int_register_1,output_int_register_2,output_double_register_0,output_double_register_1,"
                   "output_double_register_2,output_double_register_3,output_double_register_4,"
                   "output_double_register_5,")
CONTROL_OUTPUT_TYPES = "DOUBLE,UINT32,UINT32,UINT32,INT32,INT32,INT32," + ",".join(["DOUBLE"] * 6)


def _i(*n: int) -> list[str]:
    return [f"input_int_register_{k}" for k in n]


def _d(a: int, b: int) -> list[str]:
    return [f"input_double_register_{k}" for k in range(a, b + 1)]


CONTROL_INPUT_RECIPES: list[list[str]] = [
    _i(0) + _d(0, 7) + _i(1), _i(0) + _d(0, 10), _i(*range(8)) + _d(0, 17), _i(0), _i(0) + _d(0, 8),
    _i(0) + _d(0, 5), _i(0) + _d(0, 3), _i(0) + _d(0, 0), _i(0, 1), _i(0) + _d(0, 13), _i(0),
    _i(0) + _d(0, 11), _i(0) + _d(0, 7), _i(0) + _d(0, 13), _i(0, 1), _i(0) + _d(0, 12),
    _i(*range(7)) + _d(0, 5), _i(0, 1) + _d(0, 6), _i(0) + _d(0, 0) + _i(1), _i(0) + _d(0, 9),
    _i(0) + _d(0, 5) + _i(1), _i(0) + _d(0, 17), _i(0) + ["external_force_torque"],
]

IO_INPUT_RECIPES: list[list[str]] = [
    _i(23), _i(23) + ["standard_digital_output_mask", "standard_digital_output"],
    _i(23) + ["tool_digital_output_mask", "tool_digital_output"],
    _i(23) + ["speed_slider_mask", "speed_slider_fraction"],
    _i(23) + ["standard_analog_output_mask", "standard_analog_output_type", "standard_analog_output_0",
              "standard_analog_output_1"],
    _i(23) + ["configurable_digital_output_mask", "configurable_digital_output"],
    *[_i(23, k) for k in range(18, 23)], *[_i(23) + _d(k, k) for k in range(18, 23)],
]


IO_TYPES = {"speed_slider_mask": "UINT32", "speed_slider_fraction": "DOUBLE", "standard_analog_output_0": "DOUBLE",
            "standard_analog_output_1": "DOUBLE", "external_force_torque": "VECTOR6D"}


def _types_of(names: list[str]) -> str:
    def one(n: str) -> str:
        if n.startswith("input_int_register_"):
            return "INT32"
        if n.startswith("input_double_register_"):
            return "DOUBLE"
        return IO_TYPES.get(n, "UINT8")  # the remaining IO fields are masks and 8-bit words
    return ",".join(one(n) for n in names)


VERSION_REPLY_5_15 = bytes.fromhex("001376" "00000005" "0000000f" "00000000" "0001be3a")
VERSION_REPLY_3_15 = bytes.fromhex("001376" "00000003" "0000000f" "00000008" "00019f63")


@pytest.mark.parametrize("version,freq,names,types,reply,size", [
    (E_SERIES_DEFAULT, 500.0, RECEIVE_NAMES_E, RECEIVE_TYPES_E, VERSION_REPLY_5_15, 1180),
    (CB3_DEFAULT, 125.0, RECEIVE_NAMES_CB3, RECEIVE_TYPES_CB3, VERSION_REPLY_3_15, 1132),
])
def test_ur_rtde_receive_interface_sequence(version: SoftwareVersion, freq: float, names: str, types: str,
                                            reply: bytes, size: int) -> None:
    s = RTDEServerSession(RTDEFieldCatalogue(version), InputClaims())
    wire = [
        (b"\x00\x05V\x00\x02", b"\x00\x04V\x01"),
        (b"\x00\x03v", reply),
        (b"\x00\x03v", reply),  # asked twice, answered twice
        (frame("O", struct.pack(">d", freq) + names.encode()), frame("O", b"\x01" + types.encode())),
        (b"\x00\x03S", b"\x00\x04S\x01"),
    ]
    assert len(names.rstrip(",").split(",")) == (58 if version.is_e_series else 57)
    for request, expected in wire:
        s.receive_data(request)
        assert s.data_to_send() == expected
    status = ArmStatus(time=123.5, q_actual=(0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    package = s.on_cycle(0, status)
    ((ptype, payload),) = unframe(package)
    assert ptype == "U" and len(package) == size and payload[0] == 1
    assert struct.unpack_from(">d", payload, 1) == (123.5,)
    assert struct.unpack_from(">6d", payload, 1 + 8 + 5 * 48) == status.q_actual  # actual_q is field 7


@pytest.mark.parametrize("version,freq,reply", [(E_SERIES_DEFAULT, 500.0, VERSION_REPLY_5_15),
                                               (CB3_DEFAULT, 125.0, VERSION_REPLY_3_15)])
def test_ur_rtde_control_interface_sequence(version: SoftwareVersion, freq: float, reply: bytes) -> None:
    s = RTDEServerSession(RTDEFieldCatalogue(version), InputClaims())
    wire = [(b"\x00\x05V\x00\x02", b"\x00\x04V\x01"), (b"\x00\x03v", reply), (b"\x00\x03v", reply),
            (frame("O", struct.pack(">d", freq) + CONTROL_OUTPUTS.encode()),
             frame("O", b"\x01" + CONTROL_OUTPUT_TYPES.encode()))]
    for n, names in enumerate(CONTROL_INPUT_RECIPES, start=1):  # ids 1..23, as ur_rtde hard-codes them
        wire.append((frame("I", (",".join(names) + ",").encode()),
                     frame("I", bytes([n]) + _types_of(names).encode())))
    wire.append((b"\x00\x03S", b"\x00\x04S\x01"))
    for request, expected in wire:
        assert s.receive_data(request) in ([], [Started()])
        assert s.data_to_send() == expected
    # the "clear" command (recipe 4, input_int_register_0 = 0), then a servoj on recipe 2
    assert s.receive_data(bytes.fromhex("000855" "04" "00000000")) == [InputsReceived(4, {"input_int_register_0": 0})]
    servoj = struct.pack(">Bi11d", 2, 11, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.5, 0.5, 0.002, 0.1, 300.0)
    ((event,),) = [s.receive_data(frame("U", servoj))]
    assert isinstance(event, InputsReceived) and event.recipe_id == 2
    assert event.values["input_int_register_0"] == 11 and event.values["input_double_register_8"] == 0.002
    # recipe 23 carries a VECTOR6D
    ((ext,),) = [s.receive_data(frame("U", struct.pack(">Bi6d", 23, 55, 1, 2, 3, 4, 5, 6)))]
    assert ext == InputsReceived(23, {"input_int_register_0": 55, "external_force_torque": (1, 2, 3, 4, 5, 6)})
    assert s.data_to_send() == b""  # no M anywhere in the sequence


def test_ur_rtde_io_interface_never_starts_but_inputs_apply() -> None:
    s = RTDEServerSession(RTDEFieldCatalogue(E_SERIES_DEFAULT), InputClaims())
    assert exchange(s, b"\x00\x05V\x00\x02") == [("V", b"\x01")]
    for n, names in enumerate(IO_INPUT_RECIPES, start=1):
        assert exchange(s, frame("I", (",".join(names) + ",").encode())) == [
            ("I", bytes([n]) + _types_of(names).encode())]
    status = ArmStatus()
    # captured: setStandardDigitalOut(1, True), then setSpeedSlider(0.5)
    for hexbytes in ("000a55" "020000000d0202", "001455" "0400000016000000013fe0000000000000"):
        (event,) = s.receive_data(bytes.fromhex(hexbytes))
        assert isinstance(event, InputsReceived)
        apply_inputs(status, event.values)
    assert status.io.digital_out == 0b10 and status.speed_slider == 0.5
    assert status.registers.input_int[23] == 22
    assert s.state is State.SETUP
    assert exchange(s, b"\x00\x03P") == [("P", b"\x01")]


# ----------------------------------------------------------------------------- recipes and claims

def test_in_use_across_connections_not_within_one() -> None:
    claims = InputClaims()
    a, b = session(claims=claims), session(claims=claims)
    assert exchange(a, frame("I", b"input_int_register_0,input_double_register_0")) == [("I", b"\x01INT32,DOUBLE")]
    assert exchange(a, frame("I", b"input_int_register_0")) == [("I", b"\x02INT32")]  # same owner: fine
    assert exchange(b, frame("I", b"input_int_register_1,input_int_register_0")) == [("I", b"\x00INT32,IN_USE")]
    assert exchange(b, frame("I", b"input_int_register_1")) == [("I", b"\x01INT32")]  # failed setup took no id
    assert exchange(a, frame("I", b"input_int_register_1")) == [("I", b"\x00IN_USE")]
    a.close()
    assert exchange(b, frame("I", b"input_int_register_0")) == [("I", b"\x02INT32")]


def test_claims_released_on_peer_close_and_framing_error() -> None:
    claims = InputClaims()
    a, b = session(claims=claims), session(claims=claims)
    exchange(a, frame("I", b"speed_slider_mask,speed_slider_fraction"))
    assert exchange(b, frame("I", b"speed_slider_mask")) == [("I", b"\x00IN_USE")]
    assert a.receive_data(b"") == [CloseConnection("peer closed the connection")]
    assert exchange(b, frame("I", b"speed_slider_mask")) == [("I", b"\x01UINT32")]
    c = session(claims=claims)
    (event,) = b.receive_data(b"\x00\x01X")
    assert isinstance(event, CloseConnection) and b.state is State.CLOSED
    assert b.receive_data(frame("v")) == [] and b.data_to_send() == b""
    assert exchange(c, frame("I", b"speed_slider_mask")) == [("I", b"\x01UINT32")]


def test_recipe_ids_restart_per_connection() -> None:
    claims = InputClaims()
    a = session(claims=claims)
    exchange(a, frame("I", b"input_int_register_5"))
    a.close()
    b = session(claims=claims)
    assert exchange(b, frame("I", b"input_int_register_5")) == [("I", b"\x01INT32")]


@pytest.mark.parametrize("version,name,kind", [
    (E_SERIES_DEFAULT, "no_such_field", "O"),
    (E_SERIES_DEFAULT, "no_such_field", "I"),
    (CB3_DEFAULT, "ft_raw_wrench", "O"),
    (SoftwareVersion(3, 8, 0, 0), "output_int_register_30", "O"),
    (SoftwareVersion(5, 2, 0, 0), "input_int_register_24", "I"),
    (SoftwareVersion(5, 2, 0, 0), "input_bit_register_64", "O"),
    (SoftwareVersion(3, 14, 0, 0), "payload_inertia", "O"),
    (SoftwareVersion(5, 5, 0, 0), "payload", "O"),
    (SoftwareVersion(3, 3, 0, 0), "output_int_register_0", "O"),
    (E_SERIES_DEFAULT, "actual_current_as_torque", "O"),  # 5.23+
    (E_SERIES_DEFAULT, "actual_q", "I"),  # an output is not an input
    (E_SERIES_DEFAULT, "output_bit_register_3", "O"),  # only 64..127 exist individually
])
def test_not_found(version: SoftwareVersion, name: str, kind: str) -> None:
    s = session(version)
    body = (struct.pack(">d", 10.0) if kind == "O" else b"") + f"timestamp,{name},".encode()
    expected_first = "DOUBLE" if kind == "O" else "NOT_FOUND"
    assert exchange(s, frame(kind, body)) == [(kind, f"\x00{expected_first},NOT_FOUND".encode())]
    assert s.output is None and s.inputs == []


@pytest.mark.parametrize("version,name,type_", [
    (SoftwareVersion(5, 3, 0, 0), "input_int_register_24", "INT32"),
    (SoftwareVersion(5, 5, 1, 0), "payload", "DOUBLE"),
    (SoftwareVersion(5, 23, 0, 0), "actual_current_as_torque", "VECTOR6D"),
    (E_SERIES_DEFAULT, "ft_raw_wrench", "VECTOR6D"),
    (E_SERIES_DEFAULT, "input_bit_register_127", "BOOL"),
    (E_SERIES_DEFAULT, "input_double_register_47", "DOUBLE"),
    (CB3_DEFAULT, "tcp_offset", "VECTOR6D"),
    (CB3_DEFAULT, "input_bit_registers32_to_63", "UINT32"),
])
def test_found_from_its_version(version: SoftwareVersion, name: str, type_: str) -> None:
    s = session(version)
    assert exchange(s, frame("O", struct.pack(">d", 10.0) + name.encode())) == [("O", b"\x01" + type_.encode())]


@pytest.mark.parametrize("version", [CB3_DEFAULT, E_SERIES_DEFAULT])
def test_external_force_torque_is_vector6d(version: SoftwareVersion) -> None:
    assert RTDEFieldCatalogue(version).input_type("external_force_torque") == "VECTOR6D"


def test_failed_output_setup_keeps_previous_recipe() -> None:
    s = session()
    exchange(s, frame("O", struct.pack(">d", 500.0) + b"timestamp"))
    assert exchange(s, frame("O", struct.pack(">d", 500.0) + b"timestamp,bogus")) == [("O", b"\x00DOUBLE,NOT_FOUND")]
    assert s.output is not None and s.output.names == ["timestamp"]
    exchange(s, frame("O", struct.pack(">d", 500.0) + b"actual_q"))  # re-sending O replaces the recipe
    assert s.output.names == ["actual_q"]


# ----------------------------------------------------------------------------- frequency

def due_ticks(s: RTDEServerSession, n: int = 1000) -> list[int]:
    return [t for t in range(n) if s.output_due(t)]


@pytest.mark.parametrize("version,freq,divisor", [
    (E_SERIES_DEFAULT, 500.0, 1), (E_SERIES_DEFAULT, 250.0, 2), (E_SERIES_DEFAULT, 125.0, 4),
    (E_SERIES_DEFAULT, 100.0, 5), (E_SERIES_DEFAULT, 10.0, 50), (E_SERIES_DEFAULT, 1.0, 500),
    (E_SERIES_DEFAULT, 300.0, 2),  # not a divisor: nearest achievable rate, 250 Hz
    (E_SERIES_DEFAULT, 400.0, 1),
    (E_SERIES_DEFAULT, 0.5, 1000),
    (CB3_DEFAULT, 125.0, 1), (CB3_DEFAULT, 62.5, 2), (CB3_DEFAULT, 25.0, 5),
])
def test_frequency_divisors(version: SoftwareVersion, freq: float, divisor: int) -> None:
    s = session(version)
    assert exchange(s, frame("O", struct.pack(">d", freq) + b"timestamp"))[0][1][0] == 1
    assert due_ticks(s) == []  # nothing before S
    exchange(s, frame("S"))
    assert due_ticks(s, 2000) == list(range(0, 2000, divisor))


@pytest.mark.parametrize("version,freq", [
    (E_SERIES_DEFAULT, 0.0), (E_SERIES_DEFAULT, -1.0), (E_SERIES_DEFAULT, 500.001),
    (E_SERIES_DEFAULT, math.inf), (E_SERIES_DEFAULT, -math.inf), (E_SERIES_DEFAULT, math.nan),
    (E_SERIES_DEFAULT, 5e-324), (CB3_DEFAULT, 500.0), (CB3_DEFAULT, 126.0),
])
def test_absurd_frequency_refused_without_text_message(version: SoftwareVersion, freq: float) -> None:
    s = session(version)
    (event,) = s.receive_data(frame("O", struct.pack(">d", freq) + b"timestamp,actual_q"))
    assert isinstance(event, ProtocolError) and not event.replied
    assert unframe(s.data_to_send()) == [("O", b"\x00DOUBLE,VECTOR6D")]  # one reply, nothing else
    assert exchange(s, frame("S")) == [("S", b"\x00")]  # nothing to stream
    assert s.state is State.SETUP


def test_protocol_1_uses_max_frequency_and_no_recipe_ids() -> None:
    s = session(CB3_DEFAULT, protocol=1)
    assert exchange(s, frame("O", b"timestamp,robot_mode")) == [("O", b"DOUBLE,INT32")]
    assert exchange(s, frame("S")) == [("S", b"\x01")]
    assert due_ticks(s, 10) == list(range(10))
    assert unframe(s.encode_outputs(ArmStatus(time=2.0))) == [("U", struct.pack(">di", 2.0, 3))]
    # M in protocol 1 layout: level byte then text
    ((ptype, payload),) = exchange(s, frame("Z"))
    assert ptype == "M" and payload[0] == 1 and b"unknown package type" in payload
    # upgrading the protocol changes the data package layout of the current recipe
    exchange(s, frame("V", b"\x00\x02"))
    assert unframe(s.encode_outputs(ArmStatus(time=2.0))) == [("U", struct.pack(">Bdi", 1, 2.0, 3))]


# ----------------------------------------------------------------------------- state machine

def test_start_reply_precedes_first_data_package() -> None:
    s = session()
    exchange(s, frame("O", struct.pack(">d", 500.0) + b"timestamp"))
    assert s.receive_data(frame("S")) == [Started()]
    assert unframe(s.on_cycle(0, ArmStatus(time=1.0))) == [("S", b"\x01"), ("U", b"\x01" + struct.pack(">d", 1.0))]
    assert s.receive_data(frame("S")) == []  # start while started: accepted, no new event
    assert s.data_to_send() == frame("S", b"\x01")


def test_start_without_outputs_refused() -> None:
    s = session()
    assert s.receive_data(frame("S")) == [] and unframe(s.data_to_send()) == [("S", b"\x00")]
    assert s.state is State.SETUP and s.on_cycle(0, ArmStatus()) == b""


def test_urcl_sequence_output_start_pause_input_start() -> None:
    s = session()
    exchange(s, frame("O", struct.pack(">d", 500.0) + b"timestamp,actual_q"))
    assert s.receive_data(frame("S")) == [Started()]
    s.data_to_send()
    assert s.receive_data(frame("P")) == [Paused()]
    assert unframe(s.on_cycle(0, ArmStatus())) == [("P", b"\x01")]  # no data after the pause reply
    assert exchange(s, frame("I", b"speed_slider_mask,speed_slider_fraction")) == [("I", b"\x01UINT32,DOUBLE")]
    assert s.receive_data(frame("S")) == [Started()]
    assert [t for t, _ in unframe(s.on_cycle(0, ArmStatus()))] == ["S", "U"]


def test_setup_while_started_is_refused_with_a_warning() -> None:
    s = session()
    exchange(s, frame("O", struct.pack(">d", 500.0) + b"timestamp"))
    exchange(s, frame("S"))
    replies = exchange(s, frame("O", struct.pack(">d", 500.0) + b"actual_q"))
    assert replies[0] == ("O", b"\x00VECTOR6D") and replies[1][0] == "M"
    assert s.output is not None and s.output.names == ["timestamp"]
    replies = exchange(s, frame("I", b"input_int_register_0"))
    assert replies[0] == ("I", b"\x00INT32") and replies[1][0] == "M" and s.inputs == []


def test_version_requests() -> None:
    s = RTDEServerSession(RTDEFieldCatalogue(E_SERIES_DEFAULT), InputClaims())
    assert exchange(s, frame("V", b"\x00\x03")) == [("V", b"\x00")]
    assert s.protocol == 1
    assert exchange(s, frame("V", b"\x00\x01")) == [("V", b"\x01")]
    assert exchange(s, frame("V", b"\x00\x02")) == [("V", b"\x01")] and s.protocol == 2
    (reply,) = exchange(s, frame("V", b"\x02"))  # malformed: M instead of the reply
    assert reply[0] == "M"
    custom = RTDEServerSession(RTDEFieldCatalogue(E_SERIES_DEFAULT), InputClaims(),
                               version=SoftwareVersion(5, 23, 1, 7))
    assert exchange(custom, frame("v")) == [("v", struct.pack(">IIII", 5, 23, 1, 7))]


def test_bad_data_packages_get_a_text_message_and_no_event() -> None:
    s = session()
    exchange(s, frame("I", b"input_int_register_0"))
    for body in (b"\x02\x00\x00\x00\x01", b"\x01\x00\x00\x00", b"", b"\x00"):
        (event,) = s.receive_data(frame("U", body))
        assert isinstance(event, ProtocolError) and event.replied
        message, level = v2_text(s.data_to_send())
        assert level == 1 and message
    assert s.receive_data(frame("U", b"\x01\x00\x00\x00\x07")) == [InputsReceived(1, {"input_int_register_0": 7})]


@pytest.mark.parametrize("request_", [
    frame("v", b"x"), frame("S", b"x"), frame("P", b"\x00"), frame("O", b"\x00" * 7),
    frame("O", struct.pack(">d", 500.0)), frame("I", b""), frame("I", b",,"),
    frame("I", b"a" * 2049), frame("R", b"v1.software.version"),
])
def test_malformed_requests_answered_with_text_message(request_: bytes) -> None:
    s = session()
    (event,) = s.receive_data(request_)
    assert isinstance(event, ProtocolError)
    (reply,) = unframe(s.data_to_send())
    assert reply[0] == "M" and s.state is State.SETUP


def test_text_message_from_client() -> None:
    s = session()
    payload = b"\x05hello\x06client\x03"
    assert s.receive_data(frame("M", payload)) == [TextMessageReceived("hello", "client", 3)]
    assert s.data_to_send() == b""


def test_coalesced_setup_gets_replies_in_order() -> None:
    s = RTDEServerSession(RTDEFieldCatalogue(E_SERIES_DEFAULT), InputClaims())
    stream = (frame("V", b"\x00\x02") + frame("v") + frame("O", struct.pack(">d", 250.0) + b"timestamp,")
              + frame("I", b"input_int_register_0,") + frame("S"))
    events = [e for i in range(0, len(stream), 7) for e in s.receive_data(stream[i:i + 7])]
    assert events == [Started()]
    assert [t for t, _ in unframe(s.data_to_send())] == ["V", "v", "O", "I", "S"]


def test_status_provider_used_when_no_status_given() -> None:
    status = ArmStatus(time=42.0)
    s = RTDEServerSession(RTDEFieldCatalogue(E_SERIES_DEFAULT), InputClaims(), status_provider=lambda: status)
    s.receive_data(frame("V", b"\x00\x02") + frame("O", struct.pack(">d", 500.0) + b"timestamp") + frame("S"))
    assert unframe(s.on_cycle(0))[-1] == ("U", b"\x01" + struct.pack(">d", 42.0))


def test_receive_recipe_packing_cost_is_small() -> None:
    """Not a benchmark: a loose bound that only a per-field slow path would break."""
    names = RECEIVE_NAMES_E.rstrip(",").split(",")
    packer = RTDEFieldCatalogue(E_SERIES_DEFAULT).output_packer(names, 1)
    status = ArmStatus()
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        packer.pack(status)
    per_call = (time.perf_counter() - t0) / n
    assert per_call < 200e-6
