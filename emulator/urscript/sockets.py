"""URScript's client sockets (``socket_open`` ... ``socket_close``) as real, non-blocking TCP.

The cell has one thread and must never block: every socket is non-blocking; a built-in that has
to wait (connect, a read without enough buffered bytes) checks once, then once per frame while
its thread waits, and times out after its timeout in *frames* of controller time, so a paused
program's timeouts do not run. Reads return at once (same frame, no time consumed) when the bytes
are already buffered.

Only addresses in ``allow`` (loopback 127.0.0.0/8 by default) are ever connected to; any other
address behaves as an unreachable host: ``socket_open`` waits its timeout and returns False.

Semantics [D = manual, V = relied on by the client scripts, U = chosen]:
``socket_open`` times out after 2 s [D]; ``socket_read_binary_integer(n)`` returns
``[count, v1..vn]`` of signed 32-bit big-endian ints, ``timeout=0`` waits forever [V], on timeout
or a closed peer the count is 0 and the values 0 [U: the manual has used -1 too]; a partial
message stays buffered [U]. ``socket_read_ascii_float`` parses ``(f1, f2, ...)``.

Lockstep (``connect_wait`` > 0, set by a lockstep cell): a loopback connect is resolved within
the frame that opens it, waiting up to ``connect_wait`` s of wall time (the cell is paused
anyway), so the frame a program gets connected in never depends on how fast the host answered
the handshake; a peer that does not answer in that time falls back to the per-frame wait.
"""

from __future__ import annotations

import errno
import ipaddress
import logging
import math
import select
import socket
import struct
from collections.abc import Callable, Generator
from typing import Any

from urhil.emulator.transport.pipe import CUT_RST, Pipe
from urhil.emulator.urscript.builtins import _int, fnum, frames_for
from urhil.emulator.urscript.compiled import BuiltinError, builtin
from urhil.emulator.urscript.values import Value, to_str, type_name, wrap_int

log = logging.getLogger(__name__)

CONNECT_TIMEOUT = 2.0  # s [D]
DEFAULT_ALLOW = (ipaddress.ip_network("127.0.0.0/8"),)
MAX_READ = 1024  # values per read call [U: the manual caps binary reads at 30; clients use <= 28]

Gen = Generator[Any, None, Any]


class _Sock:
    __slots__ = ("sock", "rx", "tx", "eof", "pipe", "tap", "bytes_in", "bytes_out")

    def __init__(self, sock: socket.socket, pipe: Pipe, tap: Any = None) -> None:
        self.sock = sock
        self.rx = bytearray()
        self.tx = bytearray()
        self.eof = False
        self.pipe = pipe  # the fault-aware pipe of this program socket (see emulator.faults)
        self.tap = tap  # traffic capture (emulator.capture.recorder.Tap), None when off
        self.bytes_in = 0
        self.bytes_out = 0


def _name(v: Value) -> str:
    if type(v) is not str:
        raise BuiltinError(f"socket name must be a string, got {type_name(v)}")
    return v


def _text(v: Value) -> bytes:
    return (v if type(v) is str else to_str(v)).encode("latin-1", errors="replace")


class ScriptSockets:
    """The sockets of one program, by name."""

    def __init__(self, step_time: float, allow: tuple = DEFAULT_ALLOW) -> None:
        self.step_time = step_time
        self.allow = tuple(ipaddress.ip_network(a) if isinstance(a, str) else a for a in allow)
        self.socks: dict[str, _Sock] = {}
        # Set by the cell: the pipe of a new socket, and whether a refuse fault is active.
        self.pipe_for: Callable[[str], Pipe] = lambda name: Pipe()
        self.connect_allowed: Callable[[str], bool] = lambda name: True
        # Set by a traffic capture: the tap of a new socket (None when no capture runs).
        self.tap_for: Callable[[str, socket.socket], Any] | None = None
        self.connect_wait = 0.0  # s of wall time a connect may take within its frame (lockstep)

    # -- plumbing -------------------------------------------------------------------------------
    def allowed(self, host: str) -> str | None:
        if host == "localhost":
            host = "127.0.0.1"
        try:
            ip = ipaddress.ip_address(host)
        except ValueError:
            return None  # no name resolution: only literal addresses
        if ip.version != 4 or not any(ip in net for net in self.allow):
            return None
        return str(ip)

    def _poll(self, s: _Sock) -> None:
        """Read what arrived and flush what is queued (never blocks)."""
        if s.eof:
            return
        try:
            while True:
                data = s.sock.recv(65536)
                if not data:
                    s.eof = True
                    if s.tap is not None:
                        s.tap.fin(0)
                    break
                s.bytes_in += len(data)
                if s.tap is not None:
                    s.tap.received(data)
                s.rx += s.pipe.inbound(data)
                if len(data) < 65536:
                    break
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            s.eof = True
        self._flush(s)

    def _flush(self, s: _Sock) -> bool:
        if not s.tx or s.eof:
            return not s.eof
        try:
            n = s.sock.send(s.tx)
            s.bytes_out += n
            if s.tap is not None:
                s.tap.sent(bytes(s.tx[:n]))
            del s.tx[:n]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            s.eof = True
            return False
        return True

    def frame(self) -> None:
        """Once per frame: release what the pipes held, flush queued output of every socket."""
        for s in self.socks.values():
            pipe = s.pipe
            if pipe.has_pending():
                s.rx += pipe.release_inbound()
                while piece := pipe.release_outbound():  # one write per piece (slicing faults)
                    s.tx += piece
                    self._flush(s)
            if pipe.cut and not s.eof:
                self._cut(s, pipe.cut)
            if s.tx:
                self._flush(s)

    def _cut(self, s: _Sock, how: int) -> None:
        """A disconnect fault: FIN, or RST through a zero linger."""
        if s.tap is not None:
            (s.tap.rst if how == CUT_RST else s.tap.fin)(1)
            s.tap = None
        if how == CUT_RST:
            try:
                s.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            except OSError:
                pass
        try:
            s.sock.close()
        except OSError:
            pass
        s.eof = True

    def close(self, name: str) -> None:
        s = self.socks.pop(name, None)
        if s is not None:
            if s.tx:
                self._flush(s)
            if s.tap is not None:
                s.tap.fin(1)
                s.tap = None
            try:
                s.sock.close()
            except OSError:
                pass

    def close_all(self) -> None:
        for name in list(self.socks):
            self.close(name)

    def _get(self, name: Value) -> _Sock | None:
        return self.socks.get(_name(name))

    def _deadline(self, timeout: Value) -> float:
        t = fnum(timeout)
        return math.inf if t <= 0.0 else frames_for(t, self.step_time)

    def _wait(self, s: _Sock | None, ready, timeout: Value) -> Gen:
        """Wait until ``ready(s)`` gives a result (not None), the peer closes or the timeout."""
        if s is None:
            return None
        limit = self._deadline(timeout)
        waited = 0
        while True:
            self._poll(s)
            r = ready(s)
            if r is not None:
                return r
            if s.eof or waited >= limit:
                return None
            yield None
            waited += 1

    # -- built-ins ------------------------------------------------------------------------------
    @builtin(blocking=True)
    def socket_open(self, address: Value, port: Value, socket_name: Value = "socket_0",
                    timeout: Value = CONNECT_TIMEOUT) -> Gen:
        name = _name(socket_name)
        if type(address) is not str:
            raise BuiltinError(f"address must be a string, got {type_name(address)}")
        p = _int(port)
        self.close(name)
        limit = frames_for(fnum(timeout), self.step_time) if fnum(timeout) > 0 else frames_for(
            CONNECT_TIMEOUT, self.step_time)
        host = self.allowed(address.strip())
        if host is not None and not self.connect_allowed(name):
            return False  # a refuse fault: the connection is refused at once
        if host is None or not 0 < p < 65536:
            log.info("urscript: socket_open(%r, %r) refused: not in the allow-list", address, port)
            for _ in range(limit):  # as an unreachable host: the call times out
                yield None
            return False
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        err = sock.connect_ex((host, p))
        if err not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK, errno.EALREADY):
            sock.close()
            return False
        waited = 0
        try:
            while err != 0:
                _, w, _ = select.select([], [sock], [], self.connect_wait if waited == 0 else 0)
                if w:
                    err = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
                    if err != 0:
                        sock.close()
                        return False
                    break
                if waited >= limit:
                    sock.close()
                    return False
                yield None
                waited += 1
        except GeneratorExit:
            sock.close()
            raise
        self.socks[name] = _Sock(sock, self.pipe_for(name),
                                 self.tap_for(name, sock) if self.tap_for is not None else None)
        return True

    @builtin()
    def socket_close(self, socket_name: Value = "socket_0") -> None:
        self.close(_name(socket_name))

    def _read_ints(self, number: Value, socket_name: Value, timeout: Value, size: int) -> Gen:
        n = _int(number)
        if not 1 <= n <= MAX_READ:
            raise BuiltinError(f"number must be between 1 and {MAX_READ}, got {n}")
        need = n * size
        fmt = struct.Struct(">" + ("i" if size == 4 else "B") * n)

        def ready(s: _Sock) -> list | None:
            if len(s.rx) < need:
                return None
            vals = list(fmt.unpack_from(s.rx))
            del s.rx[:need]
            return [n, *vals]

        r = yield from self._wait(self._get(socket_name), ready, timeout)
        return r if r is not None else [0] * (n + 1)

    @builtin(blocking=True)
    def socket_read_binary_integer(self, number: Value, socket_name: Value = "socket_0",
                                   timeout: Value = 2) -> Gen:
        return (yield from self._read_ints(number, socket_name, timeout, 4))

    @builtin(blocking=True)
    def socket_read_byte_list(self, number: Value, socket_name: Value = "socket_0",
                              timeout: Value = 2) -> Gen:
        return (yield from self._read_ints(number, socket_name, timeout, 1))

    @builtin(blocking=True)
    def socket_read_ascii_float(self, number: Value, socket_name: Value = "socket_0",
                                timeout: Value = 2) -> Gen:
        n = _int(number)
        if not 1 <= n <= MAX_READ:
            raise BuiltinError(f"number must be between 1 and {MAX_READ}, got {n}")

        def ready(s: _Sock) -> list | None:
            start = s.rx.find(b"(")
            end = s.rx.find(b")", start + 1) if start >= 0 else -1
            if end < 0:
                return None
            body = bytes(s.rx[start + 1:end]).decode("latin-1")
            del s.rx[:end + 1]
            try:
                vals = [float(x) for x in body.split(",")]
            except ValueError:
                return [0] * (n + 1)
            return [n, *vals] if len(vals) == n else [0] * (n + 1)

        r = yield from self._wait(self._get(socket_name), ready, timeout)
        return r if r is not None else [0] * (n + 1)

    @builtin(blocking=True)
    def socket_read_string(self, socket_name: Value = "socket_0", prefix: Value = "",
                           suffix: Value = "", interpret_escape: Value = False,
                           timeout: Value = 2) -> Gen:
        pre, suf = _text(prefix), _text(suffix)

        def ready(s: _Sock) -> str | None:
            if not s.rx:
                return None
            start = 0
            if pre:
                i = s.rx.find(pre)
                if i < 0:
                    return None
                start = i + len(pre)
            if suf:
                j = s.rx.find(suf, start)
                if j < 0:
                    return None
                out = bytes(s.rx[start:j])
                del s.rx[:j + len(suf)]
            else:
                out = bytes(s.rx[start:])
                s.rx.clear()
            text = out.decode("latin-1")
            if interpret_escape is True:
                text = text.encode("latin-1").decode("unicode_escape", errors="replace")
            return text

        r = yield from self._wait(self._get(socket_name), ready, timeout)
        return r if r is not None else ""

    @builtin(blocking=True)
    def socket_read_line(self, socket_name: Value = "socket_0", timeout: Value = 2) -> Gen:
        def ready(s: _Sock) -> str | None:
            i = s.rx.find(b"\n")
            if i < 0:
                return None
            line = bytes(s.rx[:i]).rstrip(b"\r").decode("latin-1")
            del s.rx[:i + 1]
            return line

        r = yield from self._wait(self._get(socket_name), ready, timeout)
        return r if r is not None else ""

    def _send(self, socket_name: Value, data: bytes) -> bool:
        s = self._get(socket_name)
        if s is None or s.eof:
            return False
        data = s.pipe.outbound(data)
        if data:
            s.tx += data
        return self._flush(s)

    @builtin()
    def socket_send_int(self, value: Value, socket_name: Value = "socket_0") -> bool:
        return self._send(socket_name, struct.pack(">i", wrap_int(_int(value))))

    @builtin()
    def socket_send_byte(self, value: Value, socket_name: Value = "socket_0") -> bool:
        return self._send(socket_name, bytes([_int(value) & 0xFF]))

    @builtin()
    def socket_send_string(self, str: Value, socket_name: Value = "socket_0") -> bool:
        return self._send(socket_name, _text(str))

    @builtin()
    def socket_send_line(self, str: Value, socket_name: Value = "socket_0") -> bool:
        return self._send(socket_name, _text(str) + b"\n")

    @builtin()
    def socket_set_var(self, name: Value, value: Value, socket_name: Value = "socket_0") -> None:
        if type(name) is not str:
            raise BuiltinError(f"variable name must be a string, got {type_name(name)}")
        self._send(socket_name, f"SET {name} {_int(value)}\n".encode("latin-1", errors="replace"))

    @builtin(blocking=True)
    def socket_get_var(self, name: Value, socket_name: Value = "socket_0") -> Gen:
        # Sends "GET <name>\n" and expects "<name> <int>\n" back [D]; 0 when nothing comes [U].
        if type(name) is not str:
            raise BuiltinError(f"variable name must be a string, got {type_name(name)}")
        if not self._send(socket_name, f"GET {name}\n".encode("latin-1", errors="replace")):
            return 0

        def ready(s: _Sock) -> int | None:
            i = s.rx.find(b"\n")
            if i < 0:
                return None
            line = bytes(s.rx[:i]).decode("latin-1").split()
            del s.rx[:i + 1]
            try:
                return wrap_int(int(line[-1]))
            except (ValueError, IndexError):
                return 0

        r = yield from self._wait(self._get(socket_name), ready, 2.0)
        return r if r is not None else 0
