"""RTDE codec: framing, every package type both ways, checked against a tiny decoder written here."""

from __future__ import annotations

import math
import struct

from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols import rtde
from urhil.emulator.protocols.rtde_fields import RTDEFieldCatalogue
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT, SoftwareVersion

# ----------------------------------------------------------------------------- independent mini codec


def frame(ptype: str, payload: bytes = b"") -> bytes:
    return (len(payload) + 3).to_bytes(2, "big") + ptype.encode() + payload


def unframe(data: bytes) -> list[tuple[str, bytes]]:
    out, pos = [], 0
    while pos < len(data):
        size = int.from_bytes(data[pos:pos + 2], "big")
        assert size >= 3 and pos + size <= len(data), "bad framing"
        out.append((chr(data[pos + 2]), data[pos + 3:pos + size]))
        pos += size
    return out


def one(data: bytes) -> tuple[str, bytes]:
    packages = unframe(data)
    assert len(packages) == 1
    return packages[0]


names_st = st.lists(st.from_regex(r"[a-z][a-z0-9_]{0,30}", fullmatch=True), min_size=1, max_size=20)
text_st = st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=255)


# ----------------------------------------------------------------------------- request / reply packages

@given(st.integers(0, 0xFFFF))
def test_protocol_version_request(version: int) -> None:
    assert one(rtde.encode_protocol_version_request(version)) == ("V", version.to_bytes(2, "big"))


@given(st.sampled_from("VSP"), st.booleans())
def test_accepted_replies(ptype: str, accepted: bool) -> None:
    assert one(rtde.encode_accepted(ord(ptype), accepted)) == (ptype, bytes([int(accepted)]))


@given(st.tuples(*[st.integers(0, 2**32 - 1)] * 4))
def test_version_reply(parts: tuple[int, int, int, int]) -> None:
    ptype, payload = one(rtde.encode_version_reply(SoftwareVersion(*parts)))
    assert ptype == "v" and len(payload) == 16
    assert tuple(int.from_bytes(payload[i:i + 4], "big") for i in range(0, 16, 4)) == parts


def test_version_reply_bytes_of_the_capture() -> None:
    expected = bytes.fromhex("0013 76 00000005 0000000f 00000000 00000000".replace(" ", ""))
    assert rtde.encode_version_reply(SoftwareVersion(5, 15, 0, 0)) == expected


@given(text_st, text_st, st.integers(0, 3))
def test_text_message_v2_encode(message: str, source: str, level: int) -> None:
    ptype, p = one(rtde.encode_text_message(message, source, level, protocol=2))
    n = p[0]
    m = p[1 + n]
    assert ptype == "M" and p[1:1 + n].decode() == message
    assert p[2 + n:2 + n + m].decode() == source and p[2 + n + m] == level and len(p) == n + m + 3


@given(text_st, st.integers(0, 3))
def test_text_message_v1_encode(message: str, level: int) -> None:
    assert one(rtde.encode_text_message(message, "ignored", level, protocol=1)) == (
        "M", bytes([level]) + message.encode())


def test_text_message_truncated_to_uint8_lengths() -> None:
    _, p = one(rtde.encode_text_message("x" * 400, "s" * 300, 1, protocol=2))
    assert p[0] == 255 and p[256] == 255 and len(p) == 255 + 255 + 3


@given(text_st, text_st, st.integers(0, 255))
def test_text_message_decode(message: str, source: str, level: int) -> None:
    payload = bytes([len(message)]) + message.encode() + bytes([len(source)]) + source.encode() + bytes([level])
    assert rtde.decode_text_message(payload, 2) == (message, source, level)
    assert rtde.decode_text_message(bytes([level]) + message.encode(), 1) == (message, "", level)


@given(st.binary(max_size=300))
def test_text_message_decode_never_raises(payload: bytes) -> None:
    result = rtde.decode_text_message(payload, 2)
    assert result is None or isinstance(result[0], str)


@given(names_st, st.one_of(st.none(), st.floats(allow_nan=False)))
def test_setup_outputs_request(names: list[str], frequency: float | None) -> None:
    ptype, p = one(rtde.encode_setup_outputs_request(names, frequency))
    assert ptype == "O"
    if frequency is not None:
        assert struct.unpack(">d", p[:8])[0] == frequency
        p = p[8:]
    assert p.decode().split(",") == names


@given(names_st)
def test_setup_inputs_request_and_split_names(names: list[str]) -> None:
    assert one(rtde.encode_setup_inputs_request(names)) == ("I", ",".join(names).encode())
    # ur_rtde's trailing comma, and stray empty items, are not names
    assert rtde.split_names((",".join(names) + ",").encode()) == names
    assert rtde.split_names((",," + ",".join(names)).encode()) == names


@given(st.sampled_from("OI"), st.one_of(st.none(), st.integers(0, 255)),
       st.lists(st.sampled_from(["DOUBLE", "VECTOR6D", "INT32", "NOT_FOUND", "IN_USE"]), max_size=30))
def test_setup_reply(ptype: str, recipe_id: int | None, types: list[str]) -> None:
    got_type, p = one(rtde.encode_setup_reply(ord(ptype), recipe_id, types))
    assert got_type == ptype
    if recipe_id is not None:
        assert p[0] == recipe_id
        p = p[1:]
    assert p.decode() == ",".join(types)


# ----------------------------------------------------------------------------- data packages

# expected value of a field, from the test's own view of ArmStatus
def expected_value(status: ArmStatus, name: str) -> object:
    regs = status.registers
    if name.startswith("output_int_register_"):
        return regs.output_int[int(name.rsplit("_", 1)[1])]
    if name.startswith("output_double_register_"):
        return regs.output_double[int(name.rsplit("_", 1)[1])]
    if name.startswith("output_bit_register_"):
        return bool(regs.output_bits >> int(name.rsplit("_", 1)[1]) & 1)
    return {
        "timestamp": status.time, "actual_q": status.q_actual, "joint_mode": status.joint_modes,
        "robot_mode": status.robot_mode, "runtime_state": status.runtime_state,
        "actual_digital_output_bits": status.io.digital_out, "payload_cog": status.payload_cog,
        "standard_analog_output0": status.io.analog_out[0], "robot_status_bits": status.robot_status_bits,
        "output_bit_registers32_to_63": regs.output_bits >> 32 & 0xFFFFFFFF,
    }[name]


# the test's own wire layouts (name -> struct format)
LAYOUT = {
    "timestamp": "d", "actual_q": "6d", "joint_mode": "6i", "robot_mode": "i", "runtime_state": "I",
    "actual_digital_output_bits": "Q", "payload_cog": "3d", "standard_analog_output0": "d",
    "robot_status_bits": "I", "output_bit_registers32_to_63": "I",
    **{f"output_int_register_{n}": "i" for n in (0, 1, 12, 47)},
    **{f"output_double_register_{n}": "d" for n in (0, 5, 19, 24)},
    **{f"output_bit_register_{n}": "?" for n in (64, 100, 127)},
}

finite = st.floats(allow_nan=False, allow_infinity=False)
vec6 = st.tuples(*[finite] * 6)


@st.composite
def statuses(draw: st.DrawFn) -> ArmStatus:
    s = ArmStatus()
    s.time = draw(finite)
    s.q_actual = draw(vec6)
    s.joint_modes = draw(st.tuples(*[st.integers(-(2**31), 2**31 - 1)] * 6))
    s.io.digital_out = draw(st.integers(0, 2**18 - 1))
    s.io.analog_out = [draw(finite), 0.0]
    s.payload_cog = draw(st.tuples(finite, finite, finite))
    s.is_power_on, s.is_program_running = draw(st.booleans()), draw(st.booleans())
    s.registers.output_int = draw(st.lists(st.integers(-(2**31), 2**31 - 1), min_size=48, max_size=48))
    s.registers.output_double = draw(st.lists(finite, min_size=48, max_size=48))
    s.registers.output_bits = draw(st.integers(0, 2**128 - 1))
    return s


@settings(max_examples=200)
@given(statuses(), st.lists(st.sampled_from(sorted(LAYOUT)), min_size=1, max_size=25),
       st.sampled_from([1, 2]))
def test_output_data_package_round_trip(status: ArmStatus, names: list[str], protocol: int) -> None:
    packer = RTDEFieldCatalogue(E_SERIES_DEFAULT).output_packer(names, 1 if protocol == 2 else None)
    ptype, payload = one(packer.pack(status))
    assert ptype == "U"
    if protocol == 2:
        assert payload[0] == 1
        payload = payload[1:]
    values = struct.unpack(">" + "".join(LAYOUT[n] for n in names), payload)
    pos = 0
    for name in names:
        count = int(LAYOUT[name][:-1] or 1)
        got = values[pos] if count == 1 else values[pos:pos + count]
        pos += count
        assert got == expected_value(status, name), name


def test_output_values_out_of_wire_range_are_clamped_not_raised() -> None:
    s = ArmStatus()
    s.registers.output_int[0] = 2**40
    s.q_actual = (1.0, 2.0)  # type: ignore[assignment]  # wrong length
    s.time = "bogus"  # type: ignore[assignment]
    packer = RTDEFieldCatalogue(E_SERIES_DEFAULT).output_packer(
        ["output_int_register_0", "actual_q", "timestamp"], 1)
    _, payload = one(packer.pack(s))
    assert struct.unpack(">Bi6dd", payload) == (1, 2**31 - 1, 1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0)


INPUT_LAYOUT = {
    "input_int_register_0": "i", "input_int_register_47": "i", "input_double_register_3": "d",
    "input_bit_register_64": "?", "input_bit_registers0_to_31": "I", "speed_slider_mask": "I",
    "speed_slider_fraction": "d", "standard_digital_output_mask": "B", "standard_digital_output": "B",
    "external_force_torque": "6d",
}
input_values = {
    "i": st.integers(-(2**31), 2**31 - 1), "d": finite, "?": st.booleans(), "I": st.integers(0, 2**32 - 1),
    "B": st.integers(0, 255), "6d": vec6,
}


@st.composite
def input_packages(draw: st.DrawFn) -> tuple[list[str], dict[str, object]]:
    names = draw(st.lists(st.sampled_from(sorted(INPUT_LAYOUT)), min_size=1, max_size=10, unique=True))
    return names, {n: draw(input_values[INPUT_LAYOUT[n]]) for n in names}


@given(input_packages(), st.sampled_from([1, 2]))
def test_input_data_package_round_trip(package: tuple[list[str], dict[str, object]], protocol: int) -> None:
    names, values = package
    session = rtde.RTDEServerSession(RTDEFieldCatalogue(E_SERIES_DEFAULT), rtde.InputClaims())
    if protocol == 2:
        session.receive_data(frame("V", b"\x00\x02"))
        assert session.data_to_send() == frame("V", b"\x01")
    session.receive_data(frame("I", ",".join(names).encode()))
    assert one(session.data_to_send())[1][0] == 1
    flat: list[object] = []
    for n in names:
        value = values[n]
        flat += list(value) if isinstance(value, tuple) else [value]
    body = b"\x01" + struct.pack(">" + "".join(INPUT_LAYOUT[n] for n in names), *flat)
    assert session.receive_data(frame("U", body)) == [rtde.InputsReceived(1, values)]
    # and the helper encoder produces the same bytes
    assert session.inputs[0].pack(1, values) == frame("U", body)


# ----------------------------------------------------------------------------- framing

packages_st = st.lists(st.tuples(st.sampled_from("VvMUOISP"), st.binary(max_size=200)), max_size=20)


@given(packages_st, st.lists(st.integers(0, 5000), max_size=30))
def test_decoder_handles_any_split(packages: list[tuple[str, bytes]], cuts: list[int]) -> None:
    stream = b"".join(frame(t, p) for t, p in packages)
    points = sorted({c % (len(stream) + 1) for c in cuts} | {0, len(stream)})
    decoder = rtde.PackageDecoder()
    got: list[tuple[int, bytes]] = []
    for a, b in zip(points, points[1:], strict=False):
        got += decoder.feed(stream[a:b])
    assert [(chr(t), p) for t, p in got] == packages and decoder.error is None


def test_decoder_one_byte_at_a_time() -> None:
    stream = frame("V", b"\x00\x02") + frame("v") + frame("S")
    decoder = rtde.PackageDecoder()
    got = [pkg for byte in stream for pkg in decoder.feed(bytes([byte]))]
    assert got == [(ord("V"), b"\x00\x02"), (ord("v"), b""), (ord("S"), b"")]


def test_decoder_size_below_header_is_fatal() -> None:
    decoder = rtde.PackageDecoder()
    assert decoder.feed(frame("v") + b"\x00\x02V" + frame("v")) == [(ord("v"), b"")]
    assert decoder.error is not None
    assert decoder.feed(frame("v")) == []


def test_largest_package_is_decoded() -> None:
    body = b"x" * (0xFFFF - 3)
    assert rtde.PackageDecoder().feed(frame("M", body)) == [(ord("M"), body)]


EVENT_TYPES = (rtde.InputsReceived, rtde.Started, rtde.Paused, rtde.TextMessageReceived, rtde.ProtocolError,
               rtde.CloseConnection)


@settings(max_examples=300)
@given(st.binary(max_size=2000), st.lists(st.integers(1, 64), max_size=40),
       st.sampled_from([CB3_DEFAULT, E_SERIES_DEFAULT]), st.booleans())
def test_random_bytes_never_raise(data: bytes, chunks: list[int], version: SoftwareVersion,
                                  prepared: bool) -> None:
    session = rtde.RTDEServerSession(RTDEFieldCatalogue(version), rtde.InputClaims())
    if prepared:  # also hit the data-package and started paths
        session.receive_data(frame("V", b"\x00\x02") + frame("O", struct.pack(">d", 125.0) + b"actual_q")
                             + frame("I", b"input_int_register_0,input_double_register_0") + frame("S"))
    pos = 0
    for n in chunks + [len(data)]:
        events = session.receive_data(data[pos:pos + n]) if data[pos:pos + n] else []
        assert all(isinstance(e, EVENT_TYPES) for e in events)
        pos += n
    out = session.on_cycle(0, ArmStatus())
    unframe(out)  # everything sent is well-framed
    assert session.state in rtde.State


def test_frequency_nan_payload_is_handled() -> None:
    session = rtde.RTDEServerSession(RTDEFieldCatalogue(E_SERIES_DEFAULT), rtde.InputClaims())
    session.receive_data(frame("V", b"\x00\x02"))
    session.data_to_send()
    session.receive_data(frame("O", struct.pack(">d", math.nan) + b"timestamp"))
    assert unframe(session.data_to_send()) == [("O", b"\x00DOUBLE")]
