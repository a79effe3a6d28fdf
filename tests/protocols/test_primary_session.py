"""PrimarySession: greeting, message routing per port, script and keyword events, limits."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols.primary import MessageType, encode_version_message
from urhil.emulator.protocols.primary_session import (
    CloseConnection,
    Event,
    InputRejected,
    KeywordReceived,
    PortKind,
    PrimarySession,
    ScriptDiscarded,
    ScriptReceived,
    State,
    controller_keyword,
)
from urhil.emulator.protocols.script_framing import Program
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT


def prog(event: Event) -> Program:
    assert isinstance(event, ScriptReceived)
    return event.program


def summary(events: list) -> list[tuple[str, str | None]]:
    out: list[tuple[str, str | None]] = []
    for e in events:
        if isinstance(e, ScriptReceived):
            out.append((prog(e).kind, prog(e).name))
        elif isinstance(e, KeywordReceived):
            out.append(("keyword", e.keyword))
        else:
            out.append((type(e).__name__, None))
    return out


@pytest.mark.parametrize("kind", list(PortKind))
@pytest.mark.parametrize("version", [CB3_DEFAULT, E_SERIES_DEFAULT])
def test_version_message_first_on_every_port(kind: PortKind, version) -> None:
    status = ArmStatus(version=version)
    first = PrimarySession(kind).initial_bytes(status)
    assert first == encode_version_message(status)
    size, ptype, _, _, sub = struct.unpack_from(">iBQbB", first)
    assert (size, ptype, sub) == (len(first), 20, MessageType.VERSION)


def test_message_routing_per_port() -> None:
    assert [k.port for k in PortKind] == [30001, 30002, 30011, 30012]
    for kind in (PortKind.PRIMARY, PortKind.PRIMARY_READONLY):
        assert all(PrimarySession(kind).wants_message(t) for t in MessageType)
    for kind in (PortKind.SECONDARY, PortKind.SECONDARY_READONLY):
        s = PrimarySession(kind)
        assert [t for t in MessageType if s.wants_message(t)] == [MessageType.VERSION]


def test_urcl_headless_start() -> None:
    # URCL: "stop program" then "set robotmode run" (two writes), then stop + program in one write.
    s = PrimarySession(PortKind.PRIMARY)
    ev = s.receive_data(b"stop program\n") + s.receive_data(b"set robotmode run\n")
    body = "".join(f"\tline_{i} = {i}\n" for i in range(1000))
    ev += s.receive_data(f"stop program\ndef externalControl():\n{body}end\n".encode())
    assert summary(ev) == [("keyword", "stop program"), ("keyword", "set robotmode run"),
                           ("keyword", "stop program"), ("def", "externalControl")]
    assert prog(ev[-1]).first_line == 4


def test_send_script_blocking_payload_and_bad_code() -> None:
    s = PrimarySession(PortKind.PRIMARY)
    ev = s.receive_data(b'def test_fun():\n  textmsg("x")\nend\n\n'
                        b"sec sec_script():\n  set_tool_voltage(24)\nend\ndef bad_code():\n  calldoesntexist()\nend\n")
    assert summary(ev) == [("def", "test_fun"), ("sec", "sec_script"), ("def", "bad_code")]
    assert prog(ev[2]).text == "def bad_code():\n  calldoesntexist()\nend\n"


def test_python_urx_single_lines() -> None:
    s = PrimarySession(PortKind.SECONDARY)
    ev = s.receive_data(b"movej([0.1,-1.5708,1.5708,-1.5708,-1.5708,0.0], a=0.1, v=0.1, r=0)\n")
    ev += s.receive_data(b'textmsg("hello from urx")\n')
    assert summary(ev) == [("statements", None), ("statements", None)]
    assert prog(ev[1]).text == 'textmsg("hello from urx")\n'


@pytest.mark.parametrize(("line", "keyword"), [
    ("power on", "power on"), ("  power   off \r", "power off"), ("set robotmode run", "set robotmode run"),
    ("set unlock protective stop", "set unlock protective stop"), ("stop program", "stop program"),
    ("set sim", "set sim"), ("set robotmode freedrive", "set robotmode freedrive"),
    ("set_digital_out(0, True)", None), ("stop", None), ("power_on()", None), ("stop program()", None),
    ("set x = 1", None),
])
def test_keyword_recognition(line: str, keyword: str | None) -> None:
    assert controller_keyword(line) == keyword


def test_keywords_between_statements_keep_order() -> None:
    ev = PrimarySession(PortKind.PRIMARY).receive_data(b"a()\npower on\nb()\nc()\nset robotmode run\n")
    assert summary(ev) == [("statements", None), ("keyword", "power on"), ("statements", None),
                           ("keyword", "set robotmode run")]
    assert prog(ev[2]).text == "b()\nc()\n"


@pytest.mark.parametrize("kind", [PortKind.PRIMARY_READONLY, PortKind.SECONDARY_READONLY])
def test_read_only_ports_reject_everything(kind: PortKind) -> None:
    s = PrimarySession(kind)
    ev = s.receive_data(b"power on\ndef f():\n  x()\nend\nmovej(q)\n")
    assert ev == [InputRejected("power on"), InputRejected("def f():\n  x()\nend\n"), InputRejected("movej(q)\n")]
    assert not s.closed


def test_ten_megabytes_without_newline_closes_with_bounded_memory() -> None:
    s = PrimarySession(PortKind.PRIMARY)
    chunk = b"\x00garbage" * 8192  # 64 kB reads
    events: list = []
    for _ in range(160):  # 10 MB
        events += s.receive_data(chunk)
        assert s._framer.pending_bytes <= s._framer.max_pending
        if s.closed:
            break
    assert summary(events) == [("ScriptDiscarded", None), ("CloseConnection", None)]
    assert isinstance(events[-1], CloseConnection) and s.state is State.CLOSED
    assert s.receive_data(b"\npower on\n") == [] and s.receive_data(b"") == []


def test_unterminated_block_after_overflow_cap() -> None:
    s = PrimarySession(PortKind.PRIMARY, max_pending=10_000)
    ev = s.receive_data(b"def f():\n" + b"  x = 1\n" * 2000)
    assert summary(ev) == [("ScriptDiscarded", None), ("CloseConnection", None)]


def test_end_of_stream() -> None:
    s = PrimarySession(PortKind.PRIMARY)
    first = s.receive_data(b"def f():\n  x()\nend\ntextmsg(1)")
    assert summary(first) == [("def", "f")]
    last = s.receive_data(b"")  # the peer closed right after sending: the last line still runs
    assert summary(last) == [("statements", None)] and prog(last[0]).text == "textmsg(1)\n"
    assert s.closed
    s2 = PrimarySession(PortKind.PRIMARY)
    s2.receive_data(b"def g():\n  y()\n")
    assert s2.receive_data(b"") == [ScriptDiscarded("incomplete at close", len(b"def g():\n  y()\n"))]


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(list(PortKind)), st.lists(st.binary(min_size=1, max_size=500), max_size=30))
def test_random_bytes_never_raise(kind: PortKind, chunks: list[bytes]) -> None:
    s = PrimarySession(kind, max_pending=4096)
    for c in chunks:
        for e in s.receive_data(c):
            assert isinstance(e, (ScriptReceived, KeywordReceived, InputRejected, ScriptDiscarded,
                                  CloseConnection))
            if kind.readonly:
                assert not isinstance(e, (ScriptReceived, KeywordReceived))
    s.receive_data(b"")
    assert s.closed
