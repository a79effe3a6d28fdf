"""RTDE client connection: the socket and receive-thread layer over ``rtde_codec``.

``RtdeConnection.connect()`` runs the handshake in the caller's thread (V with protocol 2,
falling back to 1 if refused; v; O; one I per input recipe; S) and raises ``RtdeNotFound`` /
``RtdeInUse`` naming the fields. Then a daemon thread receives packages: it keeps the latest one,
appends every package's host arrival time (see below) and controller ``timestamp`` to arrays
that the state layer takes with ``take_timing()`` (for clock estimation), calls ``on_package`` per
package and ``on_text`` per text message. With ``reconnect=True`` a lost connection is
re-established with the same recipes.

Arrival times (``perf_counter_ns`` base). By default (``kernel_stamps``) the socket has
SO_TIMESTAMPNS set and each read is a ``recvmsg``: Linux hands TCP the software receive
timestamp of the newest segment in the read (CLOCK_REALTIME), taken in the network stack before
this process is scheduled, so the time this thread waits for the GIL or a core is not in it.
It is moved to the perf_counter base by an offset measured (narrowest of a few back-to-back
reads of both clocks) at connect and refreshed every ``STAMP_REFRESH`` s (a stepped wall clock
moves it). Coalesced packages: all packages of one read get that one stamp, which is exact for
the last and late for the earlier ones; late only ever looks like latency, which the clock
estimator's lower envelope ignores, so nothing is interpolated. A read without the ancillary
data (another OS, a stamp that is implausible against now) falls back to ``perf_counter_ns``
after the read, as with ``kernel_stamps=False``.

The output rate is ``frequency`` if given, else the controller maximum (125 Hz for major < 5,
500 Hz otherwise) divided by ``divisor``. Protocol 1 cannot ask for a rate: the controller sends
at its maximum and the client delivers every ``divisor``-th package (it still times all of them).
"""

from __future__ import annotations

import logging
import os
import socket
import struct
import sys
import threading
import time
from array import array
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TypeVar

from urhil.controller.driver._tcp import close_quietly, open_tcp
from urhil.controller.driver.rtde_codec import (
    ControllerVersion,
    DataPackage,
    Event,
    PauseReply,
    ProtocolError,
    ProtocolVersionReply,
    Recipe,
    RtdeClientSession,
    SetupReply,
    StartReply,
    State,
    TextMessage,
)
from urhil.models.ports import PORTS
from urhil.models.rtde import IN_USE, NOT_FOUND
from urhil.models.series import control_frequency

log = logging.getLogger(__name__)
_E = TypeVar("_E")

RTDE_PORT = PORTS["rtde"]
SO_TIMESTAMPNS = 35  # Linux (asm-generic/socket.h); the socket module does not name it
STAMP_REFRESH = 1.0  # s between re-measurements of the wall-clock -> perf_counter offset
# the default (bench/pair_skew.py switches it; URHIL_RTDE_KERNEL_STAMPS=0 turns it off)
KERNEL_STAMPS = sys.platform.startswith("linux") and os.environ.get("URHIL_RTDE_KERNEL_STAMPS", "1") != "0"
_ANC = socket.CMSG_SPACE(16) if hasattr(socket, "CMSG_SPACE") else 0  # one struct timespec


def realtime_offset_ns(tries: int = 5) -> int:
    """perf_counter_ns - CLOCK_REALTIME ns, from the narrowest of a few back-to-back reads."""
    best = None
    for _ in range(tries):
        a = time.perf_counter_ns()
        r = time.clock_gettime_ns(time.CLOCK_REALTIME)
        b = time.perf_counter_ns()
        if best is None or b - a < best[0]:
            best = (b - a, (a + b) // 2 - r)
    assert best is not None
    return best[1]


class RtdeError(Exception):
    """The controller refused or broke the RTDE conversation."""


class RtdeFieldError(RtdeError):
    def __init__(self, kind: str, fields: Sequence[str]) -> None:
        self.kind = kind
        self.fields = list(fields)
        super().__init__(f"RTDE fields {kind}: {', '.join(self.fields)}")


class RtdeNotFound(RtdeFieldError):
    def __init__(self, fields: Sequence[str]) -> None:
        super().__init__(NOT_FOUND, fields)


class RtdeInUse(RtdeFieldError):
    def __init__(self, fields: Sequence[str]) -> None:
        super().__init__(IN_USE, fields)


@dataclass(slots=True)
class Sample:
    """One output package as the receive thread saw it."""

    values: dict[str, object]
    arrival_ns: int
    timestamp: float | None
    seq: int  # packages received on this connection object (all reconnects), 1-based


def max_frequency(version: ControllerVersion) -> float:
    return control_frequency(version.major)


class RtdeConnection:
    """One RTDE connection with a receive thread (see the module docstring)."""

    def __init__(self, host: str, port: int = RTDE_PORT, outputs: Sequence[str] = ("timestamp",), *,
                 frequency: float | None = None, divisor: int = 1, inputs: Sequence[Sequence[str]] = (),
                 protocol: int = 2, timeout: float = 5.0,
                 on_package: Callable[[Sample], None] | None = None,
                 on_text: Callable[[TextMessage], None] | None = None,
                 on_connection: Callable[[bool], None] | None = None,
                 reconnect: bool = False, reconnect_delay: float = 0.5,
                 timing_capacity: int = 2_000_000, kernel_stamps: bool | None = None) -> None:
        if divisor < 1:
            raise ValueError("divisor must be >= 1")
        self.host, self.port = host, port
        self.outputs = list(outputs)
        self.input_fields = [list(r) for r in inputs]
        self.requested_frequency, self.divisor = frequency, divisor
        self.requested_protocol, self.timeout = protocol, timeout
        self.on_package, self.on_text, self.on_connection = on_package, on_text, on_connection
        self.reconnect, self.reconnect_delay = reconnect, reconnect_delay
        self.timing_capacity = timing_capacity
        self.kernel_stamps = KERNEL_STAMPS if kernel_stamps is None else kernel_stamps
        self.stamped_reads = 0  # reads timed by the kernel stamp
        self.fallback_reads = 0  # reads timed after the fact (no or implausible stamp)

        self.version: ControllerVersion | None = None
        self.protocol = 1
        self.frequency = 0.0
        self.output_types: dict[str, str] = {}
        self.input_recipes: list[Recipe] = []
        self.texts: deque[TextMessage] = deque(maxlen=200)
        self.latest: Sample | None = None
        self.packages = 0
        self.gaps = 0  # controller timestamps that were skipped (missing packages)
        self.reconnects = 0
        self.errors: deque[str] = deque(maxlen=50)

        self._sock: socket.socket | None = None
        self._session = RtdeClientSession()
        self._send_lock = threading.Lock()
        self._cond = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closing = False
        self._connected = threading.Event()
        self._arrivals = array("q")
        self._stamps = array("d")
        self._last_stamp: float | None = None
        self._n_since_delivery = 0
        self._pending: list[Event] = []
        self._stamping = False
        self._rt_offset = 0
        self._rt_next = 0

    # -- lifecycle --------------------------------------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    def connect(self) -> RtdeConnection:
        self._closing = False
        self._handshake()
        self._thread = threading.Thread(target=self._run, name=f"rtde-{self.host}", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._closing = True
        sock, self._sock = self._sock, None
        if sock is not None and self._session.state is State.STARTED:
            try:
                with self._send_lock:
                    sock.sendall(self._session.pause())
            except Exception:
                pass
        close_quietly(sock)
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        self._connected.clear()

    def __enter__(self) -> RtdeConnection:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- handshake (lock-step) --------------------------------------------------------------------------

    def _handshake(self) -> None:
        """Open the socket, then V (protocol), v (version), O (outputs), I (inputs), S (start)."""
        sock = self._open()
        self._sock, self._session, self._pending = sock, RtdeClientSession(), []
        try:
            self._negotiate()
            self._setup_outputs()
            self._setup_inputs()
            if not self._ask(self._session.start(), StartReply).accepted:
                raise RtdeError("RTDE start refused")
        except BaseException:
            close_quietly(sock)
            self._sock = None
            raise
        self._last_stamp = None
        self._connected.set()
        if self.on_connection:
            self.on_connection(True)

    def _open(self) -> socket.socket:
        """The TCP connection, with kernel receive timestamps where the OS has them."""
        sock = open_tcp(self.host, self.port, self.timeout)
        sock.settimeout(self.timeout)
        self._stamping = False
        if self.kernel_stamps and _ANC:
            try:
                sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self._stamping = True
                self._rt_next = 0
            except OSError as e:
                log.info("RTDE %s: no kernel receive timestamps (%s)", self.host, e)
        return sock

    def _negotiate(self) -> None:
        """Protocol 2 if asked for and accepted (else 1), the controller version, the output rate."""
        s = self._session
        if self.requested_protocol >= 2:
            reply = self._ask(s.request_protocol_version(2), ProtocolVersionReply)
            if not reply.accepted:  # fall back to protocol 1 (nothing to negotiate)
                log.info("RTDE %s refused protocol 2; using protocol 1", self.host)
        self.protocol = s.protocol
        self.version = self._ask(s.request_controller_version(), ControllerVersion)
        self.frequency = self.requested_frequency or max_frequency(self.version) / self.divisor

    def _setup_outputs(self) -> None:
        s = self._session
        assert self.version is not None
        freq = self.frequency if self.protocol >= 2 else None
        out = self._ask(s.setup_outputs(self.outputs, freq), SetupReply)
        if missing := out.fields_with(NOT_FOUND):
            raise RtdeNotFound(missing)
        if not out.ok:
            raise RtdeError(f"output setup refused: {out.types}")
        self.output_types = dict(zip(out.names, out.types, strict=True))
        if self.protocol < 2:  # protocol 1 cannot ask for a rate: the controller sends at its maximum
            self.frequency = max_frequency(self.version)

    def _setup_inputs(self) -> None:
        s = self._session
        self.input_recipes = []
        for names in self.input_fields:
            rep = self._ask(s.setup_inputs(names), SetupReply)
            if missing := rep.fields_with(NOT_FOUND):
                raise RtdeNotFound(missing)
            if used := rep.fields_with(IN_USE):
                raise RtdeInUse(used)
            if not rep.ok or rep.recipe_id == 0:
                raise RtdeError(f"input setup refused: {rep.types}")
            self.input_recipes.append(s.inputs[rep.recipe_id])

    def _ask(self, request: bytes, want: type[_E]) -> _E:
        assert self._sock is not None
        with self._send_lock:
            self._sock.sendall(request)
        deadline = time.monotonic() + self.timeout
        while True:
            for i, ev in enumerate(self._pending):
                if isinstance(ev, want):
                    rest = self._pending[i + 1:]
                    self._pending = []
                    self._dispatch(rest)
                    return ev
                if isinstance(ev, ProtocolError) and ev.fatal:
                    raise RtdeError(ev.reason)
                if isinstance(ev, TextMessage):
                    self._on_text(ev)
            self._pending = []
            if time.monotonic() > deadline:
                raise RtdeError(f"no reply to {request[2:3].decode()!r} within {self.timeout} s")
            data = self._sock.recv(65536)
            if not data:
                raise RtdeError("controller closed the RTDE connection")
            self._pending = self._session.receive_data(data, time.perf_counter_ns())

    # -- receive thread ---------------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._closing:
            sock = self._sock
            try:
                if sock is None:
                    raise OSError("not connected")
                sock.settimeout(max(2.5, 20.0 / max(self.frequency, 1.0)))
                while not self._closing:
                    data, arrival = self._recv(sock)
                    if not data:
                        raise OSError("controller closed the RTDE connection")
                    self._dispatch(self._session.receive_data(data, arrival))
                    if self._session.state is State.CLOSED:
                        raise OSError("RTDE protocol error")
            except (OSError, RtdeError) as e:
                if self._closing:
                    break
                self.errors.append(str(e))
                log.warning("RTDE %s: %s", self.host, e)
                self._lost()
                if not self.reconnect:
                    break
                self._reconnect_loop()

    def _recv(self, sock: socket.socket) -> tuple[bytes, int]:
        """One read and its arrival time (perf_counter ns; the kernel's stamp if there is one)."""
        if not self._stamping:
            data = sock.recv(65536)
            return data, time.perf_counter_ns()
        data, anc, _flags, _addr = sock.recvmsg(65536, _ANC)
        now = time.perf_counter_ns()
        for level, kind, raw in anc:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(raw) >= 16:
                sec, nsec = struct.unpack_from("qq", raw)
                if now >= self._rt_next:
                    self._rt_offset = realtime_offset_ns()
                    self._rt_next = now + int(STAMP_REFRESH * 1e9)
                t = sec * 1_000_000_000 + nsec + self._rt_offset
                if now - 1_000_000_000 < t <= now + 100_000:  # plausible: not ahead, under 1 s old
                    self.stamped_reads += 1
                    return data, min(t, now)
        self.fallback_reads += 1
        return data, now

    def _lost(self) -> None:
        close_quietly(self._sock)
        self._sock = None
        self._connected.clear()
        with self._cond:
            self._cond.notify_all()
        if self.on_connection:
            self.on_connection(False)

    def _reconnect_loop(self) -> None:
        while not self._closing:
            time.sleep(self.reconnect_delay)
            try:
                self._handshake()
                self.reconnects += 1
                return
            except (OSError, RtdeError) as e:
                self.errors.append(f"reconnect: {e}")

    def _dispatch(self, events: list[Event]) -> None:
        for ev in events:
            if type(ev) is DataPackage:
                self._on_data(ev)
            elif isinstance(ev, TextMessage):
                self._on_text(ev)
            elif isinstance(ev, ProtocolError):
                self.errors.append(ev.reason)
            elif isinstance(ev, PauseReply):
                pass

    def _on_data(self, ev: DataPackage) -> None:
        stamp = ev.values.get("timestamp")
        ts = stamp if isinstance(stamp, float) else None
        if ts is not None:
            last = self._last_stamp
            if last is not None and self.frequency > 0:
                missing = round((ts - last) * self.frequency) - 1
                if missing > 0:
                    self.gaps += missing
            self._last_stamp = ts
        if len(self._arrivals) >= self.timing_capacity:
            del self._arrivals[:self.timing_capacity // 2]
            del self._stamps[:self.timing_capacity // 2]
        self._arrivals.append(ev.arrival_ns)
        self._stamps.append(ts if ts is not None else float("nan"))
        self.packages += 1
        if self.protocol < 2 and self.divisor > 1:
            self._n_since_delivery += 1
            if self._n_since_delivery < self.divisor:
                return
            self._n_since_delivery = 0
        sample = Sample(ev.values, ev.arrival_ns, ts, self.packages)
        with self._cond:
            self.latest = sample
            self._cond.notify_all()
        if self.on_package is not None:
            try:
                self.on_package(sample)
            except Exception:  # a broken callback must not kill the receive thread
                log.exception("RTDE on_package callback failed")

    def _on_text(self, ev: TextMessage) -> None:
        self.texts.append(ev)
        if self.on_text is not None:
            self.on_text(ev)

    # -- use ------------------------------------------------------------------------------------------

    def wait_next(self, after: int | None = None, timeout: float = 1.0) -> Sample:
        """The first package with ``seq > after`` (default: newer than the latest now)."""
        with self._cond:
            if after is None:
                after = self.latest.seq if self.latest else 0
            ok = self._cond.wait_for(lambda: self.latest is not None and self.latest.seq > after, timeout)
            if not ok or self.latest is None:
                raise TimeoutError(f"no RTDE package from {self.host} within {timeout} s")
            return self.latest

    def take_timing(self) -> tuple[array, array]:
        """(arrival_ns, controller timestamps) of every package since the last call."""
        with self._cond:
            a, t = self._arrivals, self._stamps
            self._arrivals, self._stamps = array("q"), array("d")
        return a, t

    def send_inputs(self, recipe: int, values: Mapping[str, object] | Sequence[object]) -> None:
        """Send an input package for ``input_recipes[recipe]`` (by name or in recipe order)."""
        sock = self._sock
        if sock is None:
            raise RtdeError("not connected")
        data = self.input_recipes[recipe].pack(values)
        with self._send_lock:
            sock.sendall(data)

    def send_text(self, message: str, source: str = "urhil") -> None:
        sock = self._sock
        if sock is None:
            raise RtdeError("not connected")
        with self._send_lock:
            sock.sendall(self._session.send_text(message, source))


__all__ = ["RtdeConnection", "Sample", "RtdeError", "RtdeFieldError", "RtdeNotFound", "RtdeInUse",
           "max_frequency", "RTDE_PORT"]
