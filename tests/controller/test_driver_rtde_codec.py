"""RTDE client codec: every reply and data package against a tiny controller-side encoder written here,
requests against a tiny decoder, and random bytes never crash the session."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.controller.driver.rtde_codec import (
    ControllerVersion,
    DataPackage,
    PauseReply,
    ProtocolError,
    ProtocolVersionReply,
    Recipe,
    RtdeClientSession,
    RtdeUsageError,
    SetupReply,
    StartReply,
    State,
    TextMessage,
)

# ------------------------------------------------------------------------------ independent mini codec

FMT = {"BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
       "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I"}
N = {"VECTOR3D": 3, "VECTOR6D": 6, "VECTOR6INT32": 6, "VECTOR6UINT32": 6}


def pkg(ptype: str, payload: bytes = b"") -> bytes:
    return struct.pack(">HB", len(payload) + 3, ord(ptype)) + payload


def unpkg(data: bytes) -> tuple[str, bytes]:
    size, t = struct.unpack(">HB", data[:3])
    assert size == len(data)
    return chr(t), data[3:]


def value_st(t: str) -> st.SearchStrategy:
    scalar = {
        "BOOL": st.booleans(), "UINT8": st.integers(0, 255), "UINT32": st.integers(0, 2**32 - 1),
        "UINT64": st.integers(0, 2**64 - 1), "INT32": st.integers(-(2**31), 2**31 - 1),
        "DOUBLE": st.floats(allow_nan=False), "VECTOR3D": st.floats(allow_nan=False),
        "VECTOR6D": st.floats(allow_nan=False), "VECTOR6INT32": st.integers(-(2**31), 2**31 - 1),
        "VECTOR6UINT32": st.integers(0, 2**32 - 1),
    }[t]
    return st.tuples(*[scalar] * N[t]) if t in N else scalar


def encode_values(types: list[str], values: list) -> bytes:
    out = b""
    for t, v in zip(types, values, strict=True):
        out += struct.pack(">" + FMT[t], *(v if t in N else (v,)))
    return out


recipe_st = st.lists(st.sampled_from(sorted(FMT)), min_size=1, max_size=12).flatmap(
    lambda types: st.tuples(st.just(types), st.tuples(*[value_st(t) for t in types]).map(list)))


def chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    out, last = [], 0
    for p in points + [len(data)]:
        out.append(data[last:p])
        last = p
    return out


def feed(s: RtdeClientSession, data: bytes, cuts: list[int] = (), t_ns: int = 0) -> list:  # type: ignore[assignment]
    events = []
    for c in chunks(data, list(cuts)):
        events += s.receive_data(c, t_ns)
    return events


def started_session(types: list[str], protocol: int = 2) -> RtdeClientSession:
    s = RtdeClientSession()
    if protocol == 2:
        s.request_protocol_version(2)
        assert feed(s, pkg("V", b"\x01")) == [ProtocolVersionReply(2, True)]
    names = [f"f{i}" for i in range(len(types))]
    s.setup_outputs(names, 500.0)
    head = b"\x01" if protocol == 2 else b""
    (rep,) = feed(s, pkg("O", head + ",".join(types).encode()))
    assert isinstance(rep, SetupReply) and rep.ok
    s.start()
    assert feed(s, pkg("S", b"\x01")) == [StartReply(True)]
    assert s.state is State.STARTED
    return s


# ----------------------------------------------------------------------------------------------- tests


@settings(max_examples=150, deadline=None)
@given(recipe_st, st.sampled_from([1, 2]), st.lists(st.integers(0, 2000), max_size=6), st.integers(0, 2**62))
def test_data_packages_decode_to_typed_values(recipe, protocol, cuts, t_ns) -> None:
    types, values = recipe
    s = started_session(types, protocol)
    body = (b"\x01" if protocol == 2 else b"") + encode_values(types, values)
    events = feed(s, pkg("U", body) * 3, cuts, t_ns)
    assert len(events) == 3
    for ev in events:
        assert isinstance(ev, DataPackage) and ev.arrival_ns == t_ns
        assert list(ev.values) == [f"f{i}" for i in range(len(types))]
        for v, want in zip(ev.values.values(), values, strict=True):
            assert v == want
            assert type(v) is type(want)


@settings(max_examples=100, deadline=None)
@given(recipe_st)
def test_input_packages_encode_by_name_and_in_order(recipe) -> None:
    types, values = recipe
    names = [f"in{i}" for i in range(len(types))]
    r = Recipe(7, names, types)
    for data in (r.pack(values), r.pack(dict(zip(names, values, strict=True)))):
        t, payload = unpkg(data)
        assert t == "U" and payload[0] == 7
        assert payload[1:] == encode_values(types, values)


@given(st.floats(min_value=1.0, max_value=500.0), st.lists(st.from_regex(r"[a-z_0-9]{1,20}", fullmatch=True),
                                                           min_size=1, max_size=30))
def test_setup_requests_carry_frequency_and_names(freq, names) -> None:
    s = RtdeClientSession(protocol=2)
    t, body = unpkg(s.setup_outputs(names, freq))
    assert t == "O" and struct.unpack(">d", body[:8])[0] == freq and body[8:].decode().split(",") == names
    s.pending = None
    t, body = unpkg(s.setup_inputs(names))
    assert t == "I" and body.decode().split(",") == names
    s1 = RtdeClientSession(protocol=1)
    t, body = unpkg(s1.setup_outputs(names))
    assert t == "O" and body.decode().split(",") == names  # protocol 1: no frequency


def test_handshake_replies_and_version() -> None:
    s = RtdeClientSession()
    assert unpkg(s.request_protocol_version(2)) == ("V", b"\x00\x02")
    with pytest.raises(RtdeUsageError):
        s.request_controller_version()  # one request at a time
    assert feed(s, pkg("V", b"\x00")) == [ProtocolVersionReply(2, False)]
    assert s.protocol == 1  # refused: stays on protocol 1
    s.request_controller_version()
    assert feed(s, pkg("v", struct.pack(">IIII", 5, 15, 0, 114234))) == [ControllerVersion(5, 15, 0, 114234)]
    s.setup_outputs(["timestamp", "nope"])
    (rep,) = feed(s, pkg("O", b"DOUBLE,NOT_FOUND"))
    assert not rep.ok and rep.fields_with("NOT_FOUND") == ["nope"]
    s.setup_inputs(["a", "b"])
    (rep,) = feed(s, pkg("I", b"\x00INT32,IN_USE"))
    assert not rep.ok and rep.fields_with("IN_USE") == ["b"] and s.inputs == {}
    s.setup_inputs(["a"])
    (rep,) = feed(s, pkg("I", b"\x03INT32,"))
    assert rep.ok and rep.recipe_id == 3 and s.inputs[3].names == ("a",)
    assert unpkg(s.send_inputs(3, {"a": -5})) == ("U", b"\x03" + struct.pack(">i", -5))
    s.start()
    assert feed(s, pkg("S", b"\x00")) == [StartReply(False)] and s.state is State.SETUP


def test_pause_and_state_rules() -> None:
    s = started_session(["DOUBLE"])
    with pytest.raises(RtdeUsageError):
        s.setup_outputs(["x"], 10.0)  # no setup while started
    s.pause()
    # data still in flight before the P reply is delivered, then the P reply moves to SETUP
    events = feed(s, pkg("U", b"\x01" + struct.pack(">d", 1.5)) + pkg("P", b"\x01"))
    assert isinstance(events[0], DataPackage) and events[1] == PauseReply(True)
    assert s.state is State.SETUP
    s.setup_inputs(["input_int_register_0"])  # I after P works


@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=200),
       st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=50), st.integers(0, 3))
def test_text_messages_both_protocols(msg, src, level) -> None:
    s2 = RtdeClientSession(protocol=2)
    body = bytes([len(msg)]) + msg.encode() + bytes([len(src)]) + src.encode() + bytes([level])
    assert feed(s2, pkg("M", body)) == [TextMessage(level, msg, src)]
    s1 = RtdeClientSession(protocol=1)
    assert feed(s1, pkg("M", bytes([level]) + msg.encode())) == [TextMessage(level, msg)]
    # and the client's own log message decodes with the same layout
    t, payload = unpkg(s2.send_text(msg, src, level))
    assert t == "M" and payload == body


def test_mismatched_and_unknown_packages() -> None:
    s = started_session(["DOUBLE", "INT32"])
    events = feed(s, pkg("U", b"\x01" + b"\x00" * 5))  # too short for the recipe
    assert len(events) == 1 and isinstance(events[0], ProtocolError) and not events[0].fatal
    assert feed(s, pkg("U", b"\x09" + b"\x00" * 12)) == []  # unknown recipe id: dropped
    assert s.dropped == 2
    (ev,) = feed(s, pkg("v", b"\x00" * 16))  # a reply nobody asked for: desynchronised
    assert isinstance(ev, ProtocolError) and ev.fatal and s.state is State.CLOSED
    (ev,) = feed(RtdeClientSession(), b"\x00\x01U")  # size < 3
    assert isinstance(ev, ProtocolError) and ev.fatal


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600), st.sampled_from(["setup", "started", "pending_o"]))
def test_random_bytes_never_raise(data, where) -> None:
    if where == "started":
        s = started_session(["DOUBLE", "VECTOR6D", "UINT32"])
    else:
        s = RtdeClientSession()
        if where == "pending_o":
            s.setup_outputs(["a", "b"])
    for i in range(0, len(data), 37):
        for ev in s.receive_data(data[i:i + 37]):
            assert isinstance(ev, ProtocolVersionReply | ControllerVersion | SetupReply | StartReply | PauseReply
                              | TextMessage | DataPackage | ProtocolError)
    assert len(s._buf) < 2**16


def test_nan_survives() -> None:
    s = started_session(["DOUBLE"])
    (ev,) = feed(s, pkg("U", b"\x01" + struct.pack(">d", math.nan)))
    assert math.isnan(ev.values["f0"])
