"""Bad input on every port of one arm of a running ``urhil emulate``, while the other arm streams.

Each test abuses one port of the LEFT arm (random bytes, malformed packages, a megabyte line, a
client that never reads) and asserts the answer the emulator documents for it: an RTDE text
message or refusal, a dashboard ``could not understand`` line, C210 on the read-only primary
port, or a closed connection. After every test the autouse ``healthy`` fixture checks what holds
on any host, however loaded:

* the RIGHT arm's RTDE stream (500 Hz, 125 Hz on CB3) goes on after the abuse and lost no
  package: every timestamp on the control-step grid, consecutive ones one step apart;
* the LEFT arm still answers its dashboard and a fresh RTDE client, and is still powered off
  (no garbage ever turned into a command);
* the emulator process is alive and printed no traceback.

How well the right arm keeps real time meanwhile (inter-arrival gaps, the share of its cycles
delivered) is a figure of the machine as much as of the emulator: ``bench/isolation.py`` prints
it for each attack. One emulator process per model serves the whole module.
"""

from __future__ import annotations

import math
import random
import re
import socket
import struct
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.integration import emulator_process
from tests.integration.raw_wire import (
    ERROR_CODE,
    LEFT,
    PORTS,
    RIGHT,
    TEXT,
    VERSION,
    PrimaryReader,
    RawRTDE,
    StreamWatch,
    connect,
    drain_until_closed,
    error_code,
    read_lines,
    realtime_time,
    recv_exactly,
    recv_for,
    robot_messages,
    rtde_package,
    send_all,
    split_primary,
    split_realtime,
    split_rtde,
)
from tests.integration.wait import until


@dataclass(frozen=True)
class Model:
    name: str
    rate: float  # RTDE maximum, Hz
    step: float  # control step, s
    realtime_size: int  # 30003 packet at the default software version
    version: tuple[int, int, int, int]


MODELS = {"ur10e": Model("ur10e", 500.0, 0.002, 1220, (5, 15, 0, 114234)),
          "ur10": Model("ur10", 125.0, 0.008, 1116, (3, 15, 8, 106339))}

BOTH = pytest.mark.parametrize("cell", ["ur10e", "ur10"], indirect=True)
E_SERIES = pytest.mark.parametrize("cell", ["ur10e"], indirect=True)
FUZZ = settings(max_examples=50, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
SCRIPT_PORTS = ("primary", "secondary", "realtime", "primary_ro", "secondary_ro", "realtime_ro")


class Cell:
    def __init__(self, model: Model) -> None:
        self.model = model
        self.emu = emulator_process.start("--model", model.name, "--hosts", f"{LEFT},{RIGHT}")
        assert self.emu.endpoints == {"left": LEFT, "right": RIGHT}
        self.watch = StreamWatch(RIGHT, model.rate)

    def close(self) -> None:
        self.watch.close()
        self.emu.stop()

    def assert_healthy(self, mark: int) -> None:
        step = self.model.step
        assert self.emu.proc.poll() is None, "emulator exited:\n" + "".join(self.emu.lines)
        # The right arm streams on after the abuse (a starved host only makes it slower).
        after = len(self.watch.samples) + 10
        until(lambda: self.watch.error is not None or len(self.watch.samples) >= after, 60,
              "10 more packages of the right arm's RTDE stream")
        assert self.watch.error is None, f"right arm stream broke: {self.watch.error!r}"
        k = np.array([ts for _, ts in self.watch.samples[mark:]]) / step
        ticks = np.round(k).astype(np.int64)
        assert np.all(np.abs(k - ticks) < 1e-6), "right arm timestamps off the step grid"
        steps = np.diff(ticks)
        assert np.all(steps == 1), f"right arm lost packages: steps {sorted(set(steps.tolist()))}"
        # The abused arm still answers, and nothing it was sent turned into a command.
        d = connect(PORTS["dashboard"])
        buf = bytearray()
        try:
            assert read_lines(d, 1, buf) == [b"Connected: Universal Robots Dashboard Server"]
            d.sendall(b"robotmode\n")
            assert read_lines(d, 1, buf) == [b"Robotmode: POWER_OFF"]
        finally:
            d.close()
        r = RawRTDE(LEFT)
        try:
            r.use_protocol_2()
            assert r.setup_outputs("timestamp", self.model.rate) == (ord("O"), b"\x01DOUBLE")
            assert r.request(b"S") == (ord("S"), b"\x01")
            ts = [struct.unpack_from(">d", r.recv()[1], 1)[0] for _ in range(10)]
            assert np.allclose(np.diff(ts), step, rtol=0, atol=1e-9), ts
        finally:
            r.close()
        bad = [ln for ln in self.emu.lines if "Traceback" in ln or " ERROR " in ln or "CRITICAL" in ln]
        assert not bad, "".join(self.emu.lines)


@pytest.fixture(scope="module")
def cell(request) -> Iterator[Cell]:
    c = Cell(MODELS[request.param])
    yield c
    c.close()


@pytest.fixture(autouse=True)
def healthy(cell: Cell) -> Iterator[None]:
    mark = cell.watch.mark()
    yield
    cell.assert_healthy(mark)


# =============================================================================== dashboard 29999

def dashboard() -> tuple[socket.socket, bytearray]:
    s = connect(PORTS["dashboard"])
    buf = bytearray()
    assert read_lines(s, 1, buf) == [b"Connected: Universal Robots Dashboard Server"]
    return s, buf


def not_understood(line: bytes) -> bytes:
    return b"could not understand: '" + line.decode("utf-8", "replace").strip().encode() + b"'"


# First words of every dashboard command of either series: a random line starting with one of
# them might be a real command, so the fuzzer leaves those out.
COMMAND_WORDS = frozenset("""load play stop pause quit shutdown running robotmode get popup close addtolog
    isprogramsaved programstate polyscopeversion version setuserrole getuserrole set clear power brake
    safetymode safetystatus unlock restart is generate savelog""".split())


def _not_a_command(line: bytes) -> bool:
    words = line.decode("utf-8", "replace").split()
    return not words or words[0].lower() not in COMMAND_WORDS


@BOTH
def test_dashboard_garbage_lines_are_not_understood(cell):
    s, buf = dashboard()
    try:
        lines = [b"", b"   ", b"robotmode please", b"power", b"load", b"brake", b"\x00", b"\xff\xfe\xfd",
                 b"robot\xc3mode", b"\x1b[A\x1b[B", b"'; DROP TABLE robots; --", "élan ∞".encode()]
        s.sendall(b"\n".join(lines) + b"\n")
        assert read_lines(s, len(lines), buf) == [not_understood(x) for x in lines]
        s.sendall(b"robotmode\r\n")  # a CR before the newline is tolerated
        assert read_lines(s, 1, buf) == [b"Robotmode: POWER_OFF"]
    finally:
        s.close()


@BOTH
@FUZZ
@given(lines=st.lists(st.binary(max_size=200).filter(lambda b: b"\n" not in b).filter(_not_a_command),
                      min_size=1, max_size=20))
def test_dashboard_random_lines_get_one_reply_each(cell, lines):
    s, buf = dashboard()
    try:
        s.sendall(b"\n".join(lines) + b"\nrobotmode\n")
        got = read_lines(s, len(lines) + 1, buf)
        assert got[:-1] == [not_understood(x) for x in lines]
        assert got[-1] == b"Robotmode: POWER_OFF"
    finally:
        s.close()


@E_SERIES
def test_dashboard_megabyte_line_is_dropped_with_one_reply(cell):
    s, buf = dashboard()
    try:
        s.sendall(b"A" * (1 << 20))
        assert recv_for(s, 0.3) == b""  # no newline yet: no reply, and still connected
        s.sendall(b"\nrobotmode\n")
        # One reply for the whole line, quoting its first 4096 bytes; the next line is served.
        assert read_lines(s, 2, buf) == [b"could not understand: '" + b"A" * 4096 + b"'",
                                         b"Robotmode: POWER_OFF"]
    finally:
        s.close()


@E_SERIES
def test_dashboard_quit_answers_then_closes(cell):
    s, buf = dashboard()
    try:
        s.sendall(b"quit\nrobotmode\n")  # bytes after quit are not read
        assert bytes(buf) + drain_until_closed(s) == b"Disconnected\n"
    finally:
        s.close()


def flood_until_closed(sock: socket.socket, chunk: bytes, limit: int = 64 << 20, timeout: float = 120.0) -> int:
    """Write ``chunk`` over and over without reading; returns bytes sent when the peer gave up.
    The verdict is the byte count (``limit``); ``timeout`` only keeps a hung peer from hanging the test."""
    sent, end = 0, time.monotonic() + timeout
    sock.settimeout(1.0)
    while sent < limit and time.monotonic() < end:
        try:
            sock.sendall(chunk)
        except (BrokenPipeError, ConnectionResetError):
            return sent
        except TimeoutError:  # the peer stopped reading: it must be about to close
            continue
        sent += len(chunk)
    raise AssertionError(f"still connected after {sent} bytes ({timeout:g} s)")


@E_SERIES
def test_dashboard_client_that_never_reads_replies_is_disconnected(cell):
    s = connect(PORTS["dashboard"], rcvbuf=4096)
    try:
        sent = flood_until_closed(s, b"robotmode\n" * 6000)
        assert sent > 1 << 20  # the limit is 4 MB of unread replies, 2.1 bytes of reply per byte sent
    finally:
        s.close()


# =============================================================================== RTDE 30004

@BOTH
@pytest.mark.parametrize("size", [0, 1, 2])
def test_rtde_size_field_below_3_closes_the_connection(cell, size):
    r = RawRTDE(LEFT)
    try:
        # A valid request first: its reply still goes out before the close.
        r.sock.sendall(rtde_package(b"V", b"\x00\x02") + struct.pack(">HB", size, ord("V")) + b"\x00\x02junk")
        assert drain_until_closed(r.sock) == rtde_package(b"V", b"\x01")
    finally:
        r.close()


@E_SERIES
def test_rtde_size_field_above_the_bytes_sent_waits_for_the_rest(cell):
    r = RawRTDE(LEFT)
    try:
        r.sock.sendall(b"\x00\x05V\x00")  # size 5, four bytes so far
        assert r.nothing_within(0.3)
        r.sock.sendall(b"\x02")
        assert r.recv() == (ord("V"), b"\x01")
        r.protocol = 2
        # A package announced as 65535 bytes swallows the requests sent inside it ...
        r.sock.sendall(b"\xff\xffv" + rtde_package(b"v") * 10)
        assert r.nothing_within(0.3)
        # ... and, once complete, is answered as what it is: a malformed version request.
        r.sock.sendall(b"\x00" * (65535 - 3 - 30))
        assert r.expect_text() == ("malformed controller version request", "RTDE", 1)
        assert r.request(b"v")[0] == ord("v")
    finally:
        r.close()
    r = RawRTDE(LEFT)
    r.sock.sendall(b"\xff\xffO" + b"\x00" * 100)  # half a package, then the client goes away
    r.close()


@E_SERIES
def test_rtde_unknown_package_types_get_a_text_message(cell):
    r = RawRTDE(LEFT)
    try:
        r.send(b"X", b"hello")
        assert r.expect_text() == ("unknown package type 88", "", 1)  # protocol 1: level, text
        r.use_protocol_2()
        for ptype in (0, 1, 0x7F, 0xFF, ord("u"), ord("o")):
            r.send(ptype, b"\x00" * 7)
            assert r.expect_text() == (f"unknown package type {ptype}", "RTDE", 1)
        assert r.request(b"v") == (ord("v"), struct.pack(">IIII", *cell.model.version))
    finally:
        r.close()


@E_SERIES
def test_rtde_malformed_requests_get_a_text_message(cell):
    r = RawRTDE(LEFT)
    try:
        r.send(b"V", b"\x00\x02\x00")
        assert r.expect_text() == ("malformed protocol version request", "", 1)
        assert r.request(b"V", b"\x00\x03") == (ord("V"), b"\x00")  # unknown protocol: refused
        assert r.request(b"V", b"\x00\x00") == (ord("V"), b"\x00")
        r.use_protocol_2()
        r.send(b"v", b"\x00")
        assert r.expect_text() == ("malformed controller version request", "RTDE", 1)
        r.send(b"O", b"\x40\x7f")  # protocol 2 needs 8 bytes of frequency
        assert r.expect_text() == ("malformed output setup", "RTDE", 1)
        r.send(b"O", struct.pack(">d", 500.0) + b", ,,")
        assert r.expect_text() == ("empty variable list", "RTDE", 1)
        r.send(b"I", b"")
        assert r.expect_text() == ("empty variable list", "RTDE", 1)
        r.send(b"S", b"\x01")
        assert r.expect_text() == ("malformed start request", "RTDE", 1)
        r.send(b"P", b"\x01")
        assert r.expect_text() == ("malformed pause request", "RTDE", 1)
        assert r.request(b"S") == (ord("S"), b"\x00")  # no output recipe yet
        r.send(b"M", b"\x05")  # a malformed text message from the client: ignored, no answer ...
        assert r.request(b"v")[0] == ord("v")  # ... so the next package answers the next request
    finally:
        r.close()


@E_SERIES
def test_rtde_unknown_output_names_are_not_found(cell):
    r = RawRTDE(LEFT)
    try:
        # Protocol 1: names only, reply without a recipe id.
        assert r.setup_outputs("timestamp,no_such_field", None) == (ord("O"), b"DOUBLE,NOT_FOUND")
        r.use_protocol_2()
        assert r.setup_outputs("timestamp,no_such_field,actual_q,\xff\xfe", 500.0) == (
            ord("O"), b"\x00DOUBLE,NOT_FOUND,VECTOR6D,NOT_FOUND")
        assert r.setup_outputs("input_int_register_0,actual_current_as_torque", 500.0) == (
            ord("O"), b"\x00INT32,NOT_FOUND")  # an input register reads back; a 5.23 field is absent
        assert r.request(b"S") == (ord("S"), b"\x00")  # nothing was set up
    finally:
        r.close()


@BOTH
def test_rtde_absurd_frequencies_are_refused(cell):
    top = cell.model.rate
    r = RawRTDE(LEFT)
    try:
        r.use_protocol_2()
        for f in (0.0, -0.0, -1.0, math.nan, math.inf, -math.inf, 1e9, top * 1.001, 5e-324):
            # Recipe id 0 with the normal type list, and no M: the next package answers the next request.
            assert r.setup_outputs("timestamp,robot_mode", f) == (ord("O"), b"\x00DOUBLE,INT32"), f
            assert r.request(b"v")[0] == ord("v")
        assert r.request(b"S") == (ord("S"), b"\x00")
        # A frequency that does not divide the maximum streams at the nearest achievable rate.
        assert r.setup_outputs("timestamp", top * 0.3) == (ord("O"), b"\x01DOUBLE")
        assert r.request(b"S") == (ord("S"), b"\x01")
        ts = [struct.unpack_from(">d", r.recv()[1], 1)[0] for _ in range(5)]
        assert np.allclose(np.diff(ts), 3 * cell.model.step, rtol=0, atol=1e-9), ts
    finally:
        r.close()


@E_SERIES
def test_rtde_name_lists_above_2048_bytes_are_refused(cell):
    r = RawRTDE(LEFT)
    try:
        r.use_protocol_2()
        at_limit = ",".join(["timestamp"] * 204) + "," * 9
        assert len(at_limit) == 2048
        assert r.setup_outputs(at_limit, 500.0) == (ord("O"), b"\x01" + b",".join([b"DOUBLE"] * 204))
        r.send(b"O", struct.pack(">d", 500.0) + at_limit.encode() + b",")
        # An M in place of the reply; nothing else follows it.
        assert r.expect_text() == ("variable list of 2049 bytes exceeds 2048", "RTDE", 1)
        assert r.request(b"v")[0] == ord("v")
        r.send(b"I", b"input_int_register_0," * 120)
        assert r.expect_text() == ("variable list of 2520 bytes exceeds 2048", "RTDE", 1)
        assert r.request(b"S") == (ord("S"), b"\x01")  # the 2048-byte recipe stands
    finally:
        r.close()


@E_SERIES
def test_rtde_setup_while_started_is_refused(cell):
    r = RawRTDE(LEFT)
    try:
        r.use_protocol_2()
        assert r.setup_outputs("timestamp", 500.0) == (ord("O"), b"\x01DOUBLE")
        assert r.request(b"S") == (ord("S"), b"\x01")
        r.send(b"O", struct.pack(">d", 500.0) + b"actual_q")
        r.send(b"I", b"input_int_register_3")
        replies = []
        while len([p for p in replies if p[0] != ord("U")]) < 4:
            replies.append(r.recv())
        answers = [p for p in replies if p[0] != ord("U")]
        assert answers[0] == (ord("O"), b"\x00VECTOR6D")
        assert r.text(answers[1][1]) == (
            "output setup refused while synchronization is running; pause first", "RTDE", 2)
        assert answers[2] == (ord("I"), b"\x00INT32")
        assert r.text(answers[3][1]) == (
            "input setup refused while synchronization is running; pause first", "RTDE", 2)
        # Still streaming the first recipe (timestamp only: 1 + 8 bytes).
        assert all(len(p) == 9 for t, p in replies if t == ord("U"))
        assert len(r.recv()[1]) == 9
    finally:
        r.close()


@E_SERIES
def test_rtde_inputs_are_in_use_across_connections(cell):
    a, b = RawRTDE(LEFT), RawRTDE(LEFT)
    try:
        a.use_protocol_2()
        b.use_protocol_2()
        assert a.request(b"I", b"input_int_register_7,input_double_register_7") == (ord("I"), b"\x01INT32,DOUBLE")
        assert b.request(b"I", b"input_int_register_7") == (ord("I"), b"\x00IN_USE")
        assert b.request(b"I", b"input_double_register_8,input_double_register_7,nope") == (
            ord("I"), b"\x00DOUBLE,IN_USE,NOT_FOUND")
        assert a.request(b"I", b"input_int_register_7") == (ord("I"), b"\x02INT32")  # the owner may reuse it
        assert b.request(b"I", b"input_double_register_8") == (ord("I"), b"\x01DOUBLE")  # b's first recipe
        a.close()
        # Closing releases the claims (as soon as the emulator has seen the close).
        got = until(lambda: (r := b.request(b"I", b"input_int_register_7")) != (ord("I"), b"\x00IN_USE") and r,
                    60, "the closed connection's input claims to be released")
        assert got == (ord("I"), b"\x02INT32")
    finally:
        a.close()
        b.close()


@E_SERIES
def test_rtde_input_recipe_ids_stop_at_255(cell):
    r = RawRTDE(LEFT)
    try:
        r.use_protocol_2()
        r.sock.sendall(rtde_package(b"I", b"input_int_register_11") * 256)
        assert [r.recv() for _ in range(255)] == [(ord("I"), bytes([i]) + b"INT32") for i in range(1, 256)]
        assert r.recv() == (ord("I"), b"\x00INT32")
        assert r.expect_text() == ("no more than 255 input recipes per connection", "RTDE", 1)
    finally:
        r.close()


@E_SERIES
def test_rtde_data_packages_for_unknown_recipes_get_a_text_message(cell):
    r = RawRTDE(LEFT)
    try:
        r.use_protocol_2()
        r.send(b"U", b"")
        assert r.expect_text() == ("data package without recipe id", "RTDE", 1)
        r.send(b"U", b"\x07" + b"\x00" * 4)
        assert r.expect_text() == ("data package for unknown input recipe 7", "RTDE", 1)
        assert r.request(b"I", b"input_int_register_5") == (ord("I"), b"\x01INT32")
        r.send(b"U", b"\x01\x00\x00")
        assert r.expect_text() == ("data package of 3 bytes for input recipe 1, expected 5", "RTDE", 1)
        r.send(b"U", b"\x00" + struct.pack(">i", 5))
        assert r.expect_text() == ("data package for unknown input recipe 0", "RTDE", 1)
        r.send(b"U", b"\x01" + struct.pack(">i", -123456))  # well-formed: applied, no answer ...
        assert r.request(b"v")[0] == ord("v")  # ... so the next package answers the next request
        # The value reached the arm: a second client reads the register back.
        q = RawRTDE(LEFT)
        try:
            q.use_protocol_2()
            assert q.setup_outputs("input_int_register_5", 500.0) == (ord("O"), b"\x01INT32")
            assert q.request(b"S") == (ord("S"), b"\x01")
            assert struct.unpack(">Bi", q.recv()[1]) == (1, -123456)
        finally:
            q.close()
    finally:
        r.close()


_VALID = [rtde_package(b"V", b"\x00\x02"), rtde_package(b"V", b"\x00\x01"), rtde_package(b"v"),
          rtde_package(b"O", struct.pack(">d", 500.0) + b"timestamp,actual_q"), rtde_package(b"O", b"timestamp"),
          rtde_package(b"I", b"input_int_register_9"), rtde_package(b"S"), rtde_package(b"P"),
          rtde_package(b"U", b"\x01\x00\x00\x00\x01")]
_MANGLED = st.builds(lambda t, p, d: struct.pack(">HB", min(0xFFFF, max(0, 3 + len(p) + d)), t) + p,
                     st.sampled_from(list(b"VvMUOISP")) | st.integers(0, 255), st.binary(max_size=80),
                     st.sampled_from([0, 0, 0, 0, -3, -2, -1, 1, 40]))
RTDE_INPUT = st.binary(max_size=600) | st.lists(st.sampled_from(_VALID) | _MANGLED, max_size=12).map(b"".join)


@BOTH
@FUZZ
@given(data=RTDE_INPUT)
def test_rtde_random_bytes_get_whole_packages_or_a_close(cell, data):
    r = RawRTDE(LEFT)
    try:
        send_all(r.sock, data)
        r.sock.shutdown(socket.SHUT_WR)  # the emulator closes once it has seen the end
        got = drain_until_closed(r.sock)
        packages, rest = split_rtde(got)
        # Only the output stream may be cut off by the close; its packages are those of the
        # recipes above: timestamp (+ actual_q), with the recipe id in protocol 2.
        assert len(rest) < 3 or rest[2] == ord("U"), rest[:16]
        assert all(len(p) in (8, 9, 56, 57) for t, p in packages if t == ord("U"))
    finally:
        r.close()


@E_SERIES
def test_rtde_client_that_never_reads_replies_is_disconnected(cell):
    s = connect(PORTS["rtde"], rcvbuf=4096)
    try:
        flood_until_closed(s, rtde_package(b"v") * 20000)
    finally:
        s.close()


# =============================================================================== 30001-30003, 30011-30013

def expect_first_package(port: str, s: socket.socket, model: Model) -> bytes:
    """What every connection gets at once: the version message on the primary family."""
    if port.startswith("realtime"):
        return b""
    buf = bytearray()
    (size,) = struct.unpack(">i", recv_exactly(s, 4, buf))
    pkg = struct.pack(">i", size) + recv_exactly(s, size - 4, buf)
    (msg,) = robot_messages(split_primary(pkg)[0])
    assert msg.subtype == VERSION
    n = msg.body[0]
    assert msg.body[1:1 + n] == b"URControl"
    assert struct.unpack_from(">BBii", msg.body, 1 + n) == model.version
    return bytes(buf)


def expect_streaming(port: str, s: socket.socket, data: bytes, model: Model) -> bytes:
    """Read on until a whole package more than ``data`` holds has come: the connection stays open
    and keeps streaming (on a loaded host the next package is merely later)."""
    n = check_stream(port, data, model)
    buf = bytearray(data)

    def one_more() -> bool:
        buf.extend(recv_for(s, 0.05))  # fails the test if the peer closes
        return check_stream(port, bytes(buf), model) > n

    until(one_more, 60, f"another package on {port}")
    return bytes(buf)


def check_stream(port: str, data: bytes, model: Model) -> int:
    """How many whole packages of the port's kind ``data`` holds; each header is checked, and
    the tail may be a package cut off where reading (or the connection) stopped."""
    if port.startswith("realtime"):
        packets = split_realtime(data, model.realtime_size)[0]
        times = [realtime_time(p) for p in packets]
        assert all(b > a for a, b in zip(times, times[1:], strict=False))
        n = len(packets)
    else:
        n = len(split_primary(data)[0])
    return n


@BOTH
@FUZZ
@given(port=st.sampled_from(SCRIPT_PORTS),
       data=st.binary(max_size=2000) | st.lists(
           st.sampled_from([b"def f():", b"sec s():", b"end", b"if True:", b"while x:", b"  movej([0,0,0,0,0,0])",
                            b"power on", b"stop program", b"set robotmode run", b"\"", b"#", b"$ 1 \"x\"",
                            b"\x00\xff", b"\r", b"thread t():", b"textmsg(\"end\")"])
           | st.binary(max_size=40), max_size=30).map(b"\n".join))
def test_script_ports_take_random_bytes(cell, port, data):
    # Keywords that would change the arm's mode are kept out (the health check wants POWER_OFF).
    data = re.sub(rb"(?i)(power\s+on|robotmode\s+run)", rb"\1x", data)
    s = connect(PORTS[port])
    try:
        head = expect_first_package(port, s, cell.model)
        send_all(s, data)
        s.shutdown(socket.SHUT_WR)
        check_stream(port, head + drain_until_closed(s), cell.model)
    finally:
        s.close()


@E_SERIES
@pytest.mark.parametrize("port", SCRIPT_PORTS)
def test_binary_garbage_leaves_the_connection_streaming(cell, port):
    s = connect(PORTS[port])
    try:
        head = expect_first_package(port, s, cell.model)
        garbage = random.Random(port).randbytes(256 * 1024).replace(b"power", b"pOwer")
        assert send_all(s, garbage)
        expect_streaming(port, s, head, cell.model)
    finally:
        s.close()


@pytest.fixture
def primary_observer() -> Iterator[PrimaryReader]:
    s = connect(PORTS["primary"])
    try:
        yield PrimaryReader(s)
    finally:
        s.close()


def text_of(m) -> str:
    return m.body.decode("utf-8", "replace") if m.subtype == TEXT else ""


@E_SERIES
@pytest.mark.parametrize("port", ["primary", "secondary", "realtime"])
@pytest.mark.parametrize("newlines", [False, True])
def test_two_megabyte_script_without_end_closes_the_connection(cell, primary_observer, port, newlines):
    primary_observer.read(0.05)
    s = connect(PORTS[port])
    try:
        head = expect_first_package(port, s, cell.model)
        # A 2 MB line, or a 2 MB ``def`` that never ends: either overflows the 1 MB framing limit.
        script = b"movej([0,0,0,0,0,0])" * 100000 if not newlines else (
            b"def endless():\n" + b"  textmsg(\"still going\")\n" * 80000)
        send_all(s, script)
        check_stream(port, head + drain_until_closed(s), cell.model)
    finally:
        s.close()
    want = f"bytes of script discarded on {port}: too large"
    primary_observer.messages_until(lambda m: want in text_of(m))


@E_SERIES
@pytest.mark.parametrize("port", ["primary", "secondary", "realtime"])
def test_unterminated_def_is_held_then_discarded_at_close(cell, primary_observer, port):
    primary_observer.read(0.05)
    s = connect(PORTS[port])
    try:
        head = expect_first_package(port, s, cell.model)
        s.sendall(b"def unfinished():\n  textmsg(\"hello\")\n  if True:\n    sleep(1)\n  end\n")
        # The open block waits for its end; the connection keeps streaming meanwhile.
        expect_streaming(port, s, head, cell.model)
        s.shutdown(socket.SHUT_WR)
        drain_until_closed(s)
    finally:
        s.close()
    want = f"bytes of script discarded on {port}: incomplete at close"
    seen = primary_observer.messages_until(lambda m: want in text_of(m))
    assert not any("'unfinished' received" in text_of(m) for m in seen)  # never run


@BOTH
def test_read_only_ports_refuse_scripts(cell):
    sockets = {p: connect(PORTS[p]) for p in ("primary_ro", "secondary_ro", "realtime_ro")}
    try:
        heads = {p: expect_first_package(p, s, cell.model) for p, s in sockets.items()}
        for s in sockets.values():
            s.sendall(b"power on\nset robotmode run\ndef p():\n  movej([0,0,0,0,0,0])\nend\n")
        # 30011 answers every refused program with C210; the others refuse silently.
        reader = PrimaryReader(sockets["primary_ro"])
        reader.buf = heads["primary_ro"]
        errors: list = []

        def three_errors() -> bool:
            errors.extend(error_code(m) for m in robot_messages(reader.read(0.05)) if m.subtype == ERROR_CODE)
            return len(errors) >= 3

        until(three_errors, 60, "three C210 errors on 30011")
        assert [e[:3] for e in errors] == [(210, 0, 3)] * 3, errors
        assert all("read-only" in e[3] for e in errors)
        for p in ("secondary_ro", "realtime_ro"):
            got = expect_streaming(p, sockets[p], heads[p], cell.model)
            if p == "secondary_ro":
                assert not [m for m in robot_messages(split_primary(got)[0]) if m.subtype == ERROR_CODE]
    finally:
        for s in sockets.values():
            s.close()


# =============================================================================== floods

FLOODS = {  # port: (what is written, whether the emulator may close the connection)
    "dashboard": (b"x\n" * 8192, True),  # 13 bytes of unread reply per 2 sent: the hard limit
    "rtde": (rtde_package(0x58) * 5461, True),  # an M for every 3-byte package of unknown type
    "primary": (b"x\n" * 8192, False),  # every read is a program of 2048 lines to compile
    "realtime": (b"x\n" * 8192, False),
    "primary_ro": (b"x\n" * 8192, False),  # one C210 per group of refused lines
}


@E_SERIES
@pytest.mark.parametrize("port", list(FLOODS))
def test_a_flood_of_garbage_does_not_stall_the_cell(cell, port):
    """Written faster than the cell can decode it, never read: the other arm streams on while the
    flood goes on (a read loop that never let go of the flood would stop the cell). How closely
    it keeps real time meanwhile is bench/isolation.py's figure."""
    chunk, may_close = FLOODS[port]
    s = connect(PORTS[port], rcvbuf=4096)
    s.settimeout(0.5)
    # Flood until the right arm has streamed 0.5 s of controller time meanwhile.
    start, need = len(cell.watch.samples), round(0.5 / cell.model.step)
    closed, sent, end = False, 0, time.monotonic() + 120.0
    try:
        while len(cell.watch.samples) - start < need:
            assert time.monotonic() < end, (
                f"right arm streamed {len(cell.watch.samples) - start} of {need} packages in 120 s of flood")
            try:
                s.sendall(chunk)
                sent += len(chunk)
            except (BrokenPipeError, ConnectionResetError):
                closed = True
                break
            except TimeoutError:
                continue
            time.sleep(0.001)  # stimulus pacing: ~10 MB/s, several times what the cell can decode, at little CPU
    finally:
        s.close()
    assert may_close or not closed, f"closed after {sent} bytes"


@BOTH
def test_clients_that_reset_mid_request(cell):
    """Half a request on every port, then a TCP reset instead of a close."""
    halves = {"dashboard": b"robotm", "rtde": b"\x00\x40O" + struct.pack(">d", 500.0) + b"time"}
    for port in PORTS:
        s = connect(PORTS[port])
        s.sendall(halves.get(port, b"def half():\n  textmsg(\"x\")\n  movej(["))
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        s.close()


# =============================================================================== clients that never read

RTDE_BIG = ("timestamp,target_q,target_qd,target_qdd,target_current,target_moment,actual_q,actual_qd,"
            "actual_current,joint_control_output,actual_TCP_pose,actual_TCP_speed")  # 8 + 11 * 48 bytes


@BOTH
def test_clients_that_never_read_do_not_stall_the_cell(cell):
    m = cell.model
    rtde = RawRTDE(LEFT)
    rtde.use_protocol_2()
    assert rtde.setup_outputs(RTDE_BIG, m.rate)[1][:1] == b"\x01"
    rtde.send(b"S")  # its reply, and seconds of data behind it, are read only at the end
    streams = {p: connect(PORTS[p], rcvbuf=4096) for p in SCRIPT_PORTS}
    try:
        # Unread for 4 s (2.5 s on CB3) of controller time, so buffers overflow however slowly the cell runs.
        need = len(cell.watch.samples) + round((4.0 if m.name == "ur10e" else 2.5) / m.step)
        until(lambda: cell.watch.error is not None or len(cell.watch.samples) >= need, 120,
              "the cell to run on while nobody reads")
        # Every one of them is still connected and gets whole packages when it reads again.
        first, payload = rtde.recv()
        assert (first, payload) == (ord("S"), b"\x01")
        ts = []
        for _ in range(200):
            ptype, payload = rtde.recv()
            assert ptype == ord("U") and len(payload) == 1 + 8 + 11 * 48
            ts.append(struct.unpack_from(">d", payload, 1)[0])
        assert all(b > a for a, b in zip(ts, ts[1:], strict=False))
        for p, s in streams.items():
            expect_streaming(p, s, expect_first_package(p, s, m), m)
    finally:
        rtde.close()
        for s in streams.values():
            s.close()
