"""Raw-socket tools for the bad-input tests, written from the wire formats alone (no emulator code).

* ``connect`` / ``drain_until_closed``: sockets that never hang a test.
* ``split_rtde`` / ``split_primary`` / ``split_realtime``: cut a received byte stream into whole
  packages, checking every header on the way; what is left is a package cut off mid-way.
* ``RawRTDE``: an RTDE client that sends anything, including what no real client would.
* ``StreamWatch``: an RTDE client on a background thread that keeps every package with its arrival
  time, to show that one arm streams on time while the other is being abused.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass

from tests.integration.emulator_process import SubnetLease

# A loopback /24 of this process's own, held while the process lives, so parallel suites never
# collide on the fixed UR ports.
_LEASE = SubnetLease.acquire()
LEFT, RIGHT = _LEASE.host(2), _LEASE.host(3)
PORTS = {"dashboard": 29999, "primary": 30001, "secondary": 30002, "realtime": 30003,
         "rtde": 30004, "primary_ro": 30011, "secondary_ro": 30012, "realtime_ro": 30013}

RTDE_TYPES = frozenset(b"VvMUOISP")
_RTDE_HEAD = struct.Struct(">HB")
_PRIMARY_HEAD = struct.Struct(">iB")
_MESSAGE_HEAD = struct.Struct(">iBQbB")  # length, 20, timestamp, source, message type
_ERROR_CODE = struct.Struct(">iiiII")  # code, argument, level, data type, data
ROBOT_STATE, ROBOT_MESSAGE = 16, 20
TEXT, VERSION, ERROR_CODE = 0, 3, 6
MESSAGE_TYPES = frozenset({0, 1, 2, 3, 5, 6, 7, 9, 10})


def connect(port: int, host: str = LEFT, timeout: float = 30.0, rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf is not None:  # before connect, so the window is small from the start
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.settimeout(timeout)
    s.connect((host, port))
    return s


def send_all(sock: socket.socket, data: bytes) -> bool:
    """Send; False if the peer closed or reset the connection meanwhile (a legitimate answer)."""
    try:
        sock.sendall(data)
        return True
    except (BrokenPipeError, ConnectionResetError):
        return False


def drain_until_closed(sock: socket.socket, timeout: float = 30.0) -> bytes:
    """Everything the peer sends until it closes; fails the test if it does not close in time."""
    end = time.monotonic() + timeout
    got = bytearray()
    while True:
        sock.settimeout(max(0.01, end - time.monotonic()))
        try:
            chunk = sock.recv(65536)
        except ConnectionResetError:
            return bytes(got)
        except TimeoutError:
            raise AssertionError(f"peer did not close within {timeout} s ({len(got)} bytes received)") from None
        if not chunk:
            return bytes(got)
        got += chunk


def recv_for(sock: socket.socket, seconds: float) -> bytes:
    """Whatever arrives within ``seconds`` (the connection must stay open)."""
    end = time.monotonic() + seconds
    got = bytearray()
    while (left := end - time.monotonic()) > 0:
        sock.settimeout(left)
        try:
            chunk = sock.recv(65536)
        except TimeoutError:
            break
        assert chunk, "peer closed the connection"
        got += chunk
    return bytes(got)


def recv_exactly(sock: socket.socket, n: int, buf: bytearray) -> bytes:
    while len(buf) < n:
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError(f"closed with {len(buf)} of {n} bytes")
        buf += chunk
    out = bytes(buf[:n])
    del buf[:n]
    return out


def read_lines(sock: socket.socket, n: int, buf: bytearray) -> list[bytes]:
    """``n`` newline-terminated lines (without the newline)."""
    lines: list[bytes] = []
    while len(lines) < n:
        i = buf.find(b"\n")
        if i >= 0:
            lines.append(bytes(buf[:i]))
            del buf[:i + 1]
            continue
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError(f"closed after {len(lines)} of {n} lines")
        buf += chunk
    return lines


# ------------------------------------------------------------------------------- stream splitters

def split_rtde(data: bytes) -> tuple[list[tuple[int, bytes]], bytes]:
    out, pos = [], 0
    while len(data) - pos >= 3:
        size, ptype = _RTDE_HEAD.unpack_from(data, pos)
        assert size >= 3, f"RTDE package with size {size}"
        assert ptype in RTDE_TYPES, f"RTDE package of unknown type {ptype}"
        if len(data) - pos < size:
            break
        out.append((ptype, data[pos + 3:pos + size]))
        pos += size
    return out, data[pos:]


def split_primary(data: bytes) -> tuple[list[tuple[int, bytes]], bytes]:
    """(type, whole package) pairs; robot messages have a known sub-type."""
    out, pos = [], 0
    while len(data) - pos >= 5:
        size, ptype = _PRIMARY_HEAD.unpack_from(data, pos)
        assert ptype in (ROBOT_STATE, ROBOT_MESSAGE), f"primary package of type {ptype}"
        assert 5 < size <= 4092, f"primary package of {size} bytes"
        if len(data) - pos < size:
            break
        pkg = data[pos:pos + size]
        if ptype == ROBOT_MESSAGE:
            assert size >= _MESSAGE_HEAD.size and pkg[_MESSAGE_HEAD.size - 1] in MESSAGE_TYPES, pkg[:20]
        out.append((ptype, pkg))
        pos += size
    return out, data[pos:]


def split_realtime(data: bytes, size: int) -> tuple[list[bytes], bytes]:
    out, pos = [], 0
    while len(data) - pos >= 4:
        (n,) = struct.unpack_from(">i", data, pos)
        assert n == size, f"real-time packet of {n} bytes, expected {size}"
        if len(data) - pos < n:
            break
        out.append(data[pos:pos + n])
        pos += n
    return out, data[pos:]


def realtime_time(packet: bytes) -> float:
    return struct.unpack_from(">d", packet, 4)[0]


@dataclass(frozen=True)
class RobotMessage:
    subtype: int
    body: bytes  # after the message header


def robot_messages(packages: list[tuple[int, bytes]]) -> list[RobotMessage]:
    return [RobotMessage(p[_MESSAGE_HEAD.size - 1], p[_MESSAGE_HEAD.size:])
            for t, p in packages if t == ROBOT_MESSAGE]


def error_code(msg: RobotMessage) -> tuple[int, int, int, str]:
    """(code, argument, level, text) of an error-code message."""
    code, arg, level, _dtype, _data = _ERROR_CODE.unpack_from(msg.body)
    return code, arg, level, msg.body[_ERROR_CODE.size:].decode("utf-8", "replace")


class PrimaryReader:
    """Reads whole primary packages from one connection."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.buf = b""

    def read(self, seconds: float) -> list[tuple[int, bytes]]:
        self.buf += recv_for(self.sock, seconds)
        pkgs, self.buf = split_primary(self.buf)
        return pkgs

    def messages_until(self, predicate, timeout: float = 30.0) -> list[RobotMessage]:
        """Robot messages until one satisfies ``predicate`` (which must happen in time)."""
        seen: list[RobotMessage] = []
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for m in robot_messages(self.read(0.05)):
                seen.append(m)
                if predicate(m):
                    return seen
        raise AssertionError(f"no such robot message within {timeout} s; got {seen}")


# ------------------------------------------------------------------------------- RTDE

def rtde_package(ptype: bytes | int, payload: bytes = b"") -> bytes:
    t = ptype[0] if isinstance(ptype, bytes) else ptype
    return _RTDE_HEAD.pack(3 + len(payload), t) + payload


class RawRTDE:
    def __init__(self, host: str = LEFT, port: int = 30004, timeout: float = 30.0,
                 rcvbuf: int | None = None) -> None:
        self.sock = connect(port, host, timeout, rcvbuf)
        self.buf = b""
        self.protocol = 1

    def send(self, ptype: bytes | int, payload: bytes = b"") -> None:
        self.sock.sendall(rtde_package(ptype, payload))

    def recv(self, timeout: float = 30.0) -> tuple[int, bytes]:
        """The next package (fails the test if none arrives in time)."""
        end = time.monotonic() + timeout
        while True:
            if len(self.buf) >= 3:
                size, ptype = _RTDE_HEAD.unpack_from(self.buf)
                assert size >= 3 and ptype in RTDE_TYPES, self.buf[:16]
                if len(self.buf) >= size:
                    payload, self.buf = self.buf[3:size], self.buf[size:]
                    return ptype, payload
            self.sock.settimeout(max(0.01, end - time.monotonic()))
            try:
                chunk = self.sock.recv(65536)
            except TimeoutError:
                raise AssertionError(f"no RTDE package within {timeout} s") from None
            if not chunk:
                raise ConnectionError("closed")
            self.buf += chunk

    def nothing_within(self, seconds: float) -> bool:
        """True if no byte arrives within ``seconds`` (and the connection stays open)."""
        if self.buf:
            return False
        self.sock.settimeout(seconds)
        try:
            chunk = self.sock.recv(65536)
        except TimeoutError:
            return True
        if not chunk:
            raise ConnectionError("closed")
        self.buf += chunk
        return False

    def request(self, ptype: bytes, payload: bytes = b"") -> tuple[int, bytes]:
        self.send(ptype, payload)
        return self.recv()

    def use_protocol_2(self) -> None:
        assert self.request(b"V", struct.pack(">H", 2)) == (ord("V"), b"\x01")
        self.protocol = 2

    def text(self, payload: bytes) -> tuple[str, str, int]:
        """(message, source, level) of an M package in the current protocol."""
        if self.protocol == 1:
            return payload[1:].decode(), "", payload[0]
        n = payload[0]
        m = payload[1 + n]
        assert len(payload) == 1 + n + 1 + m + 1, payload
        return payload[1:1 + n].decode(), payload[2 + n:2 + n + m].decode(), payload[-1]

    def expect_text(self) -> tuple[str, str, int]:
        ptype, payload = self.recv()
        assert ptype == ord("M"), (chr(ptype), payload)
        return self.text(payload)

    def setup_outputs(self, names: str | bytes, frequency: float | None) -> tuple[int, bytes]:
        raw = names.encode() if isinstance(names, str) else names
        return self.request(b"O", raw if frequency is None else struct.pack(">d", frequency) + raw)

    def close(self) -> None:
        self.sock.close()


class StreamWatch:
    """A background RTDE reader of ``timestamp`` on one arm; keeps (arrival, timestamp) of every package."""

    def __init__(self, host: str, frequency: float) -> None:
        self.client = RawRTDE(host)
        self.client.use_protocol_2()
        assert self.client.setup_outputs("timestamp", frequency) == (ord("O"), b"\x01DOUBLE")
        assert self.client.request(b"S") == (ord("S"), b"\x01")
        self.samples: list[tuple[float, float]] = []
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="stream-watch", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        c = self.client
        try:
            while not self._stop.is_set():
                ptype, payload = c.recv(timeout=30.0)
                if ptype == ord("U"):
                    self.samples.append((time.monotonic(), struct.unpack_from(">d", payload, 1)[0]))
        except BaseException as e:
            if not self._stop.is_set():
                self.error = e

    def mark(self) -> int:
        return len(self.samples)

    def since(self, mark: int) -> list[tuple[float, float]]:
        return self.samples[mark:]

    def close(self) -> None:
        self._stop.set()
        self.client.close()
        self._thread.join(2.0)
