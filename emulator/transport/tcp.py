"""Non-blocking TCP plumbing for the cell's one thread.

Every cycle the cell calls ``Reactor.poll()`` once: it accepts new connections and reads
what arrived, handing bytes to each connection's service. Sending never blocks: bytes go
into a per-connection buffer that is flushed as far as the kernel takes it. Streams that a
client may not read (real-time, RTDE data, robot state) are sent as *droppable*: when a client's
backlog is above ``high_water`` the whole package is dropped (and counted), so a client that
never reads cannot stall the controller or make it buffer without bound, and it still gets
whole packages when it reads again. Replies (dashboard lines, RTDE setup replies) are never
dropped; a client that lets them pile up past ``hard_limit`` is disconnected.

Reading is bounded per cycle: every ready connection gets one ``RECV_CHUNK``, more only while
the poll's ``READ_BUDGET_NS`` lasts; the rest waits in the kernel for the next cycle. Decoding
costs up to ~0.6 µs a byte (a flood of one-character lines), so a client writing as fast as
loopback allows would otherwise hold the cell in one poll for hundreds of milliseconds, and
every stream of every arm would stall with it. What the arm does with input can cost more
still (compiling a program: ~12 µs a line), so a connection whose input took longer than
``SLOW_INPUT_NS`` to handle is not read again for ``INPUT_PAUSE`` times that long: one client
then gets at most about a fifth of the cell's time, however costly its input. These budgets
protect a real-time cell only: on a virtual or lockstep clock (``realtime = False``) every poll
reads everything, so what a session sees never depends on how fast the host ran.

Every byte in and out of a connection passes through its ``pipe`` (see ``pipe.py``), where
faults are injected. A connection's ``tap`` (``emulator.capture``; None unless a capture runs)
sees the bytes as the kernel took and gave them.
"""

from __future__ import annotations

import errno
import logging
import selectors
import socket
import struct
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

from urhil.emulator.transport.pipe import CUT_RST, Pipe

if TYPE_CHECKING:
    from urhil.emulator.capture.recorder import Tap

log = logging.getLogger(__name__)

RECV_CHUNK = 4096  # decoding one chunk stays near a cycle even for the costliest input
READ_BUDGET_NS = 1_000_000  # input handling per poll beyond each connection's first chunk
SLOW_INPUT_NS = 500_000  # input that took longer than this to handle ...
INPUT_PAUSE = 4  # ... pauses reading that connection for 4x as long
SNDBUF = 64 * 1024
HIGH_WATER = 64 * 1024
HARD_LIMIT = 4 * 1024 * 1024


class Service(Protocol):
    def on_accept(self, conn: Connection) -> None: ...
    def on_data(self, conn: Connection, data: bytes) -> None: ...
    def on_close(self, conn: Connection) -> None: ...


class Connection:
    def __init__(self, sock: socket.socket, peer: tuple, service: Service, channel: str,
                 pipe: Pipe, on_close: Callable[[Connection], None] | None = None,
                 arm: str = "") -> None:
        self.sock = sock
        self.arm = arm
        self.tap: Tap | None = None  # traffic capture (emulator.capture.recorder.Tap)
        self._on_close = on_close
        self.peer = peer
        self.service = service
        self.channel = channel
        self.pipe = pipe
        self.out = bytearray()
        self.closed = False
        self.close_after_flush = False
        self.read_after_ns = 0  # perf_counter_ns before which the reactor does not read it
        self.dropped_packages = 0
        self.bytes_in = 0
        self.bytes_out = 0
        self.state: object = None  # the service's per-connection session

    def send(self, data: bytes, droppable: bool = False) -> bool:
        """Queue ``data`` through the pipe; True if it went out now (not held, dropped or closed)."""
        if self.closed or not data:
            return False
        data = self.pipe.outbound(data)
        if not data:
            if self.pipe.has_pending():  # held by a fault; segments due now go out now
                self.flush()
            return False
        if droppable and len(self.out) > HIGH_WATER:
            self.dropped_packages += 1
            return False
        self.out += data
        if len(self.out) > HARD_LIMIT:
            log.warning("%s %s: client is not reading, closing", self.channel, self.peer)
            self.close()
            return False
        self.flush()
        return True

    def send_unpiped(self, data: bytes) -> None:
        """Harness signalling that no fault may touch (the lockstep tick): after all queued bytes."""
        if self.closed or not data:
            return
        self.flush()
        self.out += data
        self._send_out()

    def _send_out(self) -> bool:
        """Write what is queued; False if the socket is full or closed (the rest waits)."""
        while self.out and not self.closed:
            try:
                n = self.sock.send(self.out)
            except (BlockingIOError, InterruptedError):
                return False
            except OSError:
                self.close()
                return False
            self.bytes_out += n
            if self.tap is not None:
                self.tap.sent(bytes(self.out[:n]))
            del self.out[:n]
        return not self.closed

    def flush(self) -> None:
        if self.closed:
            return
        while True:  # one socket write per released piece: a slicing fault releases segments
            released = self.pipe.release_outbound()
            if released:
                self.out += released
            if not self._send_out():
                return
            if not released:
                break
        if self.close_after_flush:
            self.close()

    def abort(self, cut: int) -> None:
        """Close at once, as a fault asks: FIN, or RST (SO_LINGER 0) for ``CUT_RST``."""
        if cut == CUT_RST and not self.closed:
            if self.tap is not None:
                self.tap.rst(1)
                self.tap = None
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            except OSError:
                pass
        self.close()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.tap is not None:
            self.tap.fin(1)
        if self._on_close is not None:
            self._on_close(self)
        try:
            self.sock.close()
        except OSError:
            pass
        self.service.on_close(self)


class Reactor:
    """Listeners and connections of a whole cell, polled once per cycle."""

    def __init__(self, pipe_factory: Callable[[str, str], Pipe] | None = None,
                 realtime: bool = True) -> None:
        self.realtime = realtime  # read budgets apply (a real-time cell), or read everything
        self.tap_factory: Callable[[Connection], Tap | None] | None = None  # set by a capture
        self.sel = selectors.DefaultSelector()
        self.connections: list[Connection] = []
        self.listeners: list[socket.socket] = []
        self.pipe_factory = pipe_factory or (lambda arm, channel: Pipe())

    def listen(self, host: str, port: int, service: Service, arm: str, channel: str) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
        s.listen(16)
        s.setblocking(False)
        self.sel.register(s, selectors.EVENT_READ, ("listen", service, arm, channel))
        self.listeners.append(s)
        return s

    def poll(self, timeout: float = 0.0) -> None:
        """Accept and read what is ready, waiting at most ``timeout`` s for something (lockstep)."""
        events = self.sel.select(timeout)
        now = time.perf_counter_ns()
        deadline = now + READ_BUDGET_NS if self.realtime else None
        for key, _ in events:
            kind = key.data[0]
            if kind == "listen":
                self._accept(key.fileobj, *key.data[1:])
            elif key.data[1].read_after_ns <= now or not self.realtime:
                self._read(key.data[1], deadline)
        self.connections = [c for c in self.connections if not c.closed]
        self.release_held()

    def release_held(self) -> None:
        """Send what waits in buffers and pipes, feed held input, apply cuts (also between cycles)."""
        for c in self.connections:
            if c.out or c.pipe.has_pending():
                c.flush()
                self._release_inbound(c)
                if c.pipe.cut and not c.closed:
                    c.abort(c.pipe.cut)

    def _accept(self, lsock, service: Service, arm: str, channel: str) -> None:
        while True:
            try:
                sock, peer = lsock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:  # EMFILE and friends: keep serving the others
                if e.errno not in (errno.ECONNABORTED,):
                    log.warning("%s: accept failed: %s", channel, e)
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # A small kernel send buffer: a client that stops reading is dropped to after
            # ~0.1 s of stream instead of seconds of stale data (the kernel auto-tunes to 4 MB).
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF)
            pipe = self.pipe_factory(arm, channel)
            if pipe.cut:  # a fault refuses new connections: reset it before the service sees it
                if pipe.cut == CUT_RST:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                sock.close()
                continue
            conn = Connection(sock, peer, service, channel, pipe, on_close=self._unregister, arm=arm)
            if self.tap_factory is not None:
                conn.tap = self.tap_factory(conn)
            self.sel.register(sock, selectors.EVENT_READ, ("conn", conn))
            self.connections.append(conn)
            service.on_accept(conn)

    def _read(self, conn: Connection, deadline: int | None) -> None:
        t0 = time.perf_counter_ns()
        while not conn.closed:
            try:
                data = conn.sock.recv(RECV_CHUNK)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                data = b""
            if not data:  # end of stream: sessions flush what they hold (h11 style), then close
                if conn.tap is not None:
                    conn.tap.fin(0)
                conn.service.on_data(conn, b"")
                conn.close()
                return
            n = len(data)
            conn.bytes_in += n
            if conn.tap is not None:
                conn.tap.received(data)
            data = conn.pipe.inbound(data)
            if data:
                conn.service.on_data(conn, data)
            if n < RECV_CHUNK or (deadline is not None and time.perf_counter_ns() > deadline):
                break
        self._release_inbound(conn)
        if deadline is not None:
            cost = time.perf_counter_ns() - t0
            if cost > SLOW_INPUT_NS:
                conn.read_after_ns = t0 + cost * (1 + INPUT_PAUSE)

    @staticmethod
    def _release_inbound(conn: Connection) -> None:
        while not conn.closed:  # one session call per released piece (slicing releases segments)
            released = conn.pipe.release_inbound()
            if not released:
                return
            conn.service.on_data(conn, released)

    def _unregister(self, conn: Connection) -> None:
        try:
            self.sel.unregister(conn.sock)
        except (KeyError, ValueError, OSError):
            pass

    def close(self) -> None:
        for c in list(self.connections):
            c.close()
        for s in self.listeners:
            try:
                self.sel.unregister(s)
            except (KeyError, ValueError):
                pass
            s.close()
        self.listeners.clear()
        self.sel.close()
