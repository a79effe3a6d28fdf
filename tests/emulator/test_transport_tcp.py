"""The cell's TCP reactor on real loopback sockets: accept, read, write, partial writes and
backpressure, peer close and reset, cuts, pipes that hold bytes, and closing down."""

from __future__ import annotations

import fcntl
import socket
import struct
import termios
import time

import pytest
from urhil.emulator.transport.pipe import CUT_FIN, CUT_RST, Pipe
from urhil.emulator.transport.tcp import HARD_LIMIT, HIGH_WATER, RECV_CHUNK, Connection, Reactor

WAIT = 10.0  # s: deadline for a condition on the loopback, never a measured duration


class Recorder:
    """A service that records what the reactor hands it."""

    def __init__(self) -> None:
        self.accepted: list[Connection] = []
        self.data: dict[Connection, bytearray] = {}
        self.eof: list[Connection] = []
        self.closed: list[Connection] = []

    def on_accept(self, conn: Connection) -> None:
        self.accepted.append(conn)
        self.data[conn] = bytearray()

    def on_data(self, conn: Connection, data: bytes) -> None:
        if data:
            self.data[conn] += data
        else:
            self.eof.append(conn)

    def on_close(self, conn: Connection) -> None:
        self.closed.append(conn)


def until(reactor: Reactor, cond, what: str) -> None:
    """Poll the reactor (waiting on its sockets) until ``cond`` holds; fail at the deadline."""
    deadline = time.monotonic() + WAIT
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        reactor.poll(0.005)


@pytest.fixture
def cell():
    reactor = Reactor(realtime=False)
    service = Recorder()
    lsock = reactor.listen("127.0.0.1", 0, service, "left", "dashboard")
    yield reactor, service, lsock.getsockname()
    reactor.close()


def connect(reactor: Reactor, service: Recorder, addr, rcvbuf: int | None = None
            ) -> tuple[socket.socket, Connection]:
    n = len(service.accepted)
    client = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    if rcvbuf:  # before connecting: a small window from the start, not one shrunk later
        client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    client.settimeout(WAIT)
    client.connect(addr)
    until(reactor, lambda: len(service.accepted) > n, "accept")
    return client, service.accepted[-1]


def drain(client: socket.socket) -> bytes:
    """What the client can read now, without blocking."""
    out = bytearray()
    client.setblocking(False)
    try:
        while True:
            try:
                chunk = client.recv(1 << 16)
            except BlockingIOError:
                break
            if not chunk:
                break
            out += chunk
    finally:
        client.settimeout(WAIT)
    return bytes(out)


def read_n(client: socket.socket, n: int) -> bytes:
    """Exactly ``n`` bytes (blocking, with the client's timeout as the deadline)."""
    out = bytearray()
    while len(out) < n:
        chunk = client.recv(n - len(out))
        assert chunk, f"end of stream after {len(out)} of {n} bytes"
        out += chunk
    return bytes(out)


def test_accept_read_and_write(cell):
    reactor, service, addr = cell
    client, conn = connect(reactor, service, addr)
    assert (conn.arm, conn.channel, conn.peer) == ("left", "dashboard", client.getsockname())
    assert conn.sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
    client.sendall(b"hello\n")
    until(reactor, lambda: service.data[conn] == b"hello\n", "data")
    assert conn.bytes_in == 6
    assert conn.send(b"world\n") is True and conn.bytes_out == 6
    assert read_n(client, 6) == b"world\n"
    client.close()


def test_without_real_time_budgets_one_poll_reads_all_that_arrived(cell):
    reactor, service, addr = cell
    client, conn = connect(reactor, service, addr)
    blob = bytes(range(256)) * (8 * RECV_CHUNK // 256)  # eight chunks
    client.sendall(blob)
    deadline = time.monotonic() + WAIT
    while _readable(conn.sock) < len(blob):  # all of it in the kernel's queue
        assert time.monotonic() < deadline
    reactor.poll(0)
    assert service.data[conn] == blob
    client.close()


def _readable(sock: socket.socket) -> int:
    return struct.unpack("i", fcntl.ioctl(sock.fileno(), termios.FIONREAD, b"\0\0\0\0"))[0]


def _package(i: int, size: int = 1000) -> bytes:
    return struct.pack(">II", size, i) + bytes([i % 256]) * (size - 8)


def _packages(stream: bytes) -> list[int]:
    """Sequence numbers of the whole, intact packages of ``stream`` (asserts nothing is torn)."""
    seen, pos = [], 0
    while pos < len(stream):
        size, i = struct.unpack_from(">II", stream, pos)
        assert stream[pos + 8:pos + size] == bytes([i % 256]) * (size - 8), f"package {i} torn"
        seen.append(i)
        pos += size
    assert pos == len(stream)
    return seen


def test_a_client_that_does_not_read_loses_whole_droppable_packages_and_never_stalls_the_cell(cell):
    reactor, service, addr = cell
    client, conn = connect(reactor, service, addr, rcvbuf=8192)
    sent = []
    for i in range(2000):  # 2 MB at a client that reads nothing
        if conn.send(_package(i), droppable=True):
            sent.append(i)
    assert conn.dropped_packages > 0 and len(conn.out) <= HIGH_WATER + 1000  # bounded backlog
    assert not conn.closed
    got = bytearray()
    until(reactor, lambda: (got.extend(drain(client)), len(got) >= 1000 * len(sent))[1], "the backlog")
    assert _packages(bytes(got)) == sent  # partial writes resumed where they stopped: nothing torn
    assert len(sent) + conn.dropped_packages == 2000 and not conn.out
    assert conn.send(_package(2000), droppable=True)  # reading again: it gets packages again
    client.close()


def test_replies_are_never_dropped_but_a_client_past_the_hard_limit_is_disconnected(cell):
    reactor, service, addr = cell
    client, conn = connect(reactor, service, addr, rcvbuf=8192)
    n = 0
    while not conn.closed:
        conn.send(_package(n))
        n += 1
        assert n * 1000 < HARD_LIMIT + 2_000_000
    assert conn.dropped_packages == 0 and n * 1000 > HARD_LIMIT // 2
    assert service.closed == [conn]
    until(reactor, lambda: conn not in reactor.connections, "the closed connection to go")
    got = bytearray()
    while chunk := client.recv(1 << 16):  # what the kernel took, then the end of the stream
        got += chunk
    seen = _packages(bytes(got[:len(got) - len(got) % 1000]))
    assert seen == list(range(len(seen)))  # in order, none missing before the cut
    client.close()


def test_a_peer_close_flushes_the_session_then_closes_it(cell):
    reactor, service, addr = cell
    client, conn = connect(reactor, service, addr)
    client.sendall(b"last words")
    client.close()
    until(reactor, lambda: conn.closed, "the close")
    assert service.data[conn] == b"last words" and service.eof == [conn] and service.closed == [conn]
    assert conn not in reactor.connections
    assert conn.send(b"late") is False  # sending to a closed connection is a no-op


def test_a_peer_reset_closes_the_connection(cell):
    reactor, service, addr = cell
    client, conn = connect(reactor, service, addr)
    client.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    client.close()
    until(reactor, lambda: conn.closed, "the reset to close it")
    assert service.closed == [conn]


@pytest.mark.parametrize("cut", [CUT_FIN, CUT_RST])
def test_a_cut_closes_with_a_fin_or_a_reset(cell, cut):
    reactor, service, addr = cell
    client, conn = connect(reactor, service, addr)
    conn.send(b"bye\n")
    conn.abort(cut)
    assert conn.closed and service.closed == [conn]
    if cut == CUT_FIN:
        assert client.recv(64) == b"bye\n" and client.recv(64) == b""
    else:
        with pytest.raises(ConnectionResetError):
            while client.recv(64):
                pass
    client.close()


class HoldingPipe(Pipe):
    """Holds every byte until ``open``; ``cut`` once asked to."""

    def __init__(self) -> None:
        self.held_in, self.held_out = bytearray(), bytearray()
        self.open = False

    def inbound(self, data: bytes) -> bytes:
        self.held_in += data
        return b""

    def outbound(self, data: bytes) -> bytes:
        self.held_out += data
        return b""

    def _take(self, held: bytearray) -> bytes:
        if not self.open or not held:
            return b""
        out = bytes(held[:3])  # in pieces: one write / one session call each
        del held[:3]
        return out

    def release_inbound(self) -> bytes:
        return self._take(self.held_in)

    def release_outbound(self) -> bytes:
        return self._take(self.held_out)

    def has_pending(self) -> bool:
        return bool(self.cut or self.held_in or self.held_out)


def test_bytes_a_pipe_holds_go_out_when_it_releases_them_and_a_cut_applies():
    pipes: list[HoldingPipe] = []
    reactor = Reactor(pipe_factory=lambda arm, channel: pipes.append(HoldingPipe()) or pipes[-1], realtime=False)
    service = Recorder()
    addr = reactor.listen("127.0.0.1", 0, service, "right", "rtde").getsockname()
    try:
        client, conn = connect(reactor, service, addr)
        client.sendall(b"request")
        assert conn.send(b"reply") is False  # held
        until(reactor, lambda: pipes[0].held_in == b"request", "the held request")
        assert service.data[conn] == b"" and drain(client) == b""
        pipes[0].open = True
        reactor.release_held()
        assert service.data[conn] == b"request"
        assert read_n(client, 5) == b"reply"
        pipes[0].cut = CUT_FIN
        reactor.release_held()
        assert conn.closed and client.recv(64) == b""
        client.close()
    finally:
        reactor.close()


def test_a_pipe_cut_at_accept_refuses_the_connection_before_the_service_sees_it():
    cut = Pipe()
    cut.cut = CUT_RST
    reactor = Reactor(pipe_factory=lambda arm, channel: cut, realtime=False)
    service = Recorder()
    addr = reactor.listen("127.0.0.1", 0, service, "left", "primary").getsockname()
    try:
        client = socket.create_connection(addr, timeout=WAIT)
        client.setblocking(False)
        deadline = time.monotonic() + WAIT
        with pytest.raises(ConnectionResetError):
            while time.monotonic() < deadline:  # the reactor accepts it, then resets it
                reactor.poll(0.005)
                try:
                    assert client.recv(64) != b"", "closed with a FIN, not a reset"
                except BlockingIOError:
                    pass
        assert service.accepted == [] and reactor.connections == []
        client.close()
    finally:
        reactor.close()


def test_unpiped_bytes_follow_what_was_queued(cell):
    reactor, service, addr = cell
    client, conn = connect(reactor, service, addr)
    conn.send(b"state,")
    conn.send_unpiped(b"tick")
    assert read_n(client, 10) == b"state,tick"
    client.close()


def test_closing_the_reactor_closes_every_connection_and_listener(cell):
    reactor, service, addr = cell
    a, ca = connect(reactor, service, addr)
    b, cb = connect(reactor, service, addr)
    reactor.close()
    assert service.closed == [ca, cb] and reactor.listeners == []
    assert a.recv(64) == b"" and b.recv(64) == b""
    with pytest.raises(ConnectionRefusedError):
        socket.create_connection(addr, timeout=WAIT)
    a.close()
    b.close()
