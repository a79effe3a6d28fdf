"""The fault proxy: the cell's network faults between a PC and a real (or emulated) arm.

``urhil proxy --upstream <arm> --listen 127.0.0.x`` listens on every UR port of ``listen``
(29999, 30001-30004, 30011-30013) and relays each connection to the same port of the arm through
a ``FaultPipe``, message-aware as on the emulated cell: to_arm is PC -> arm, from_arm is arm -> PC.
Its time is the monotonic clock (there is no controller clock to follow); the faults, specs,
seeds, log and control routes are the cell's (``FaultManager``), minus the controller kinds.

Reverse connections (the robot program's ``socket_open`` back to the PC): the proxy rewrites the
address in ``socket_open("<host>", <port>, "<name>")`` of every script that passes through it to
30001-30003 into its own reverse address (``--reverse-host``, default the listen address), listens
there on that port, and relays what the robot opens to ``<host>:<port>``, as channel
``socket:<name>``. Nothing else in a script is touched. ``--no-rewrite`` leaves scripts alone:
reverse connections then go straight to the PC, without faults. A script the robot loads itself
(a program file started from the dashboard) is not seen and its sockets are not relayed.

Everything binds loopback only unless ``allow_remote`` is given.
"""

from __future__ import annotations

import concurrent.futures
import errno
import ipaddress
import logging
import queue
import re
import selectors
import socket
import struct
import threading
import time
from typing import Any

from urhil.emulator.capture.proxy_capture import ProxyCapture
from urhil.emulator.capture.recorder import Tap
from urhil.emulator.config import STANDARD_PORTS
from urhil.emulator.faults.manager import FaultManager
from urhil.emulator.transport.pipe import CUT_RST

log = logging.getLogger(__name__)

RECV = 65536
SCRIPT_CHANNELS = {"primary", "secondary", "realtime"}
LINE_HOLD_NS = 20_000_000  # an incomplete script line is held at most this long for the rewrite
_SOCKET_OPEN = re.compile(rb'socket_open\(\s*"([^"]*)"\s*,\s*(\d+)\s*(?:,\s*"([^"]*)")?')


def _check_bind(host: str, allow_remote: bool, what: str) -> None:
    if not allow_remote and not ipaddress.ip_address(host).is_loopback:
        raise ValueError(f"{what}: {host} is not loopback; pass allow_remote (--allow-remote) "
                         "explicitly to bind it")


class ScriptRewriter:
    """Points ``socket_open`` of scripts at the proxy; reports each (name, host, port) it moved."""

    def __init__(self, reverse_host: str) -> None:
        self.reverse_host = reverse_host.encode()
        self._tail = b""
        self.tail_since = 0

    def feed(self, data: bytes, now: int) -> tuple[bytes, list[tuple[str, str, int]]]:
        buf = self._tail + data
        cut = buf.rfind(b"\n") + 1
        if not self._tail:
            self.tail_since = now
        head, self._tail = buf[:cut], buf[cut:]
        return self._rewrite(head)

    def flush(self) -> tuple[bytes, list[tuple[str, str, int]]]:
        tail, self._tail = self._tail, b""
        return self._rewrite(tail)

    @property
    def holding(self) -> bool:
        return bool(self._tail)

    def _rewrite(self, text: bytes) -> tuple[bytes, list[tuple[str, str, int]]]:
        found: list[tuple[str, str, int]] = []
        if b"socket_open" not in text:
            return text, found

        def sub(m: re.Match) -> bytes:
            host, port, name = m.group(1), int(m.group(2)), m.group(3) or b"socket_0"
            if host == self.reverse_host:
                return m.group(0)
            found.append((name.decode(errors="replace"), host.decode(errors="replace"), port))
            s = m.group(0)
            return s[:m.start(1) - m.start(0)] + self.reverse_host + s[m.end(1) - m.start(0):]

        return _SOCKET_OPEN.sub(sub, text), found


class _Side:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.out = bytearray()
        self.closed = False


class _Relay:
    """One relayed connection: its PC side, its arm side and their pipe.

    For the UR ports the PC is the client and the arm the server; for a program's reverse
    socket it is the other way round. The pipe's directions always read from the arm's side.
    """

    def __init__(self, proxy: FaultProxy, channel: str, client: socket.socket, target: tuple[str, int],
                 robot_is_client: bool = False) -> None:
        self.proxy = proxy
        self.channel = channel
        up = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        up.setblocking(False)
        up.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.client, self.server = _Side(client), _Side(up)
        self.arm, self.pc = (self.client, self.server) if robot_is_client else (self.server, self.client)
        self.connected = False
        self.robot_is_client = robot_is_client
        self.tap: Tap | None = None  # capture of the arm side (emulator.capture.proxy_capture)
        self.arm_bytes = [0, 0]  # bytes (to the arm, from the arm): a late tap's offsets
        self.arm_eof = False
        self.pipe = proxy.faults.pipe(proxy.arm_name, channel, aligned_out=False)
        self.rewriter = (ScriptRewriter(proxy.reverse_host)
                         if proxy.rewrite and channel in SCRIPT_CHANNELS else None)
        err = up.connect_ex(target)
        if err not in (0, errno.EINPROGRESS):
            up.close()
            raise OSError(err, f"cannot reach {target[0]}:{target[1]}")
        proxy.sel.register(up, selectors.EVENT_WRITE, ("connect", self, None))

    def on_connected(self) -> None:
        err = self.server.sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        self.proxy.sel.unregister(self.server.sock)
        if err:
            self.close(CUT_RST)
            return
        self.connected = True
        for side in (self.client, self.server):
            self.proxy.sel.register(side.sock, selectors.EVENT_READ, ("data", self, side))
        self.attach_tap()

    def attach_tap(self, offsets: bool = False) -> None:
        cap = self.proxy.capture
        if self.tap is None and self.connected and cap.enabled and cap.log is not None:
            # A relay already under way shows up mid-stream, at its byte offsets.
            self.tap = cap.tap(self.channel, self.arm.sock, not self.robot_is_client,
                               (self.arm_bytes[0], self.arm_bytes[1]) if offsets else None)

    def on_readable(self, side: _Side, now: int) -> None:
        try:
            data = side.sock.recv(RECV)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            if side is self.arm:
                self.arm_eof = True
                if self.tap is not None:
                    self.tap.fin(1)  # the arm closed its side
            self.close()
            return
        if side is self.pc:
            self._to_arm(data, now)
        else:
            self.arm_bytes[1] += len(data)
            if self.tap is not None:
                self.tap.sent(data)  # the arm sent it (capture directions are the arm's)
            data = self.pipe.outbound(data)
            if data:
                self.pc.out += data

    def _to_arm(self, data: bytes, now: int, flush: bool = False) -> None:
        if self.rewriter is not None:
            data, found = self.rewriter.flush() if flush else self.rewriter.feed(data, now)
            for name, host, port in found:
                self.proxy.reverse(name, host, port)
        data = self.pipe.inbound(data)
        if data:
            self.arm.out += data

    def pump(self, now: int) -> None:
        if not self.connected:
            return
        rw = self.rewriter
        if rw is not None and rw.holding and now - rw.tail_since > LINE_HOLD_NS:
            self._to_arm(b"", now, flush=True)
        p = self.pipe
        if p.has_pending():
            while piece := p.release_inbound():  # one write per piece (slicing)
                self.arm.out += piece
                self._send(self.arm)
            while piece := p.release_outbound():
                self.pc.out += piece
                self._send(self.pc)
            if p.cut:
                self.close(p.cut)
                return
        self._send(self.arm)
        self._send(self.pc)

    def _send(self, side: _Side) -> None:
        while side.out and not side.closed:
            try:
                n = side.sock.send(side.out)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # the peer is gone: what it was owed cannot go out (close() would retry it)
                side.out.clear()
                self.close()
                return
            if side is self.arm and n:
                self.arm_bytes[0] += n
                if self.tap is not None:
                    self.tap.received(bytes(side.out[:n]))
            del side.out[:n]

    @property
    def busy(self) -> bool:
        return bool(self.pc.out or self.arm.out or self.pipe.has_pending()
                    or (self.rewriter is not None and self.rewriter.holding))

    def close(self, cut: int = 0) -> None:
        """Close both sides; a fault's cut (FIN or RST) is what the PC side sees."""
        for side in (self.pc, self.arm):
            if side.closed:
                continue
            if not cut:
                self._send(side)
            side.closed = True
            if side is self.arm and self.tap is not None and not self.arm_eof:
                self.tap.fin(0)  # we close toward the arm
            try:
                self.proxy.sel.unregister(side.sock)
            except (KeyError, ValueError):
                pass
            if cut == CUT_RST and side is self.pc:
                try:
                    side.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                except OSError:
                    pass
            side.sock.close()
        self.proxy.relays.discard(self)


class _ProxyHost:
    controller = False
    aligned_out = False  # the arm's bytes arrive in arbitrary chunks
    base_ns = 1_000_000

    def __init__(self, proxy: FaultProxy) -> None:
        self.proxy = proxy
        self.arm_names = [proxy.arm_name]
        self._t0 = time.monotonic_ns()

    def now_ns(self) -> int:
        return time.monotonic_ns() - self._t0

    def cycle(self) -> int:
        return self.proxy.iterations

    def elapsed(self) -> float | None:
        return None

    def arm_time(self, arm: str) -> float | None:
        return None

    def arm_tick(self, arm: str) -> int:
        return 0

    def step_ns(self, arm: str) -> int:
        return self.proxy.step_ns

    def call(self, fn):
        return self.proxy.call(fn).result(timeout=10.0)

    def release_held(self) -> None:
        pass

    def listening_channels(self, arm: str) -> list[str]:
        return list(self.proxy.ports)

    def set_listening(self, arm: str, channel: str, mode: str | None) -> None:
        self.proxy.set_listening(channel, mode)


class FaultProxy:
    def __init__(self, upstream: str, listen: str = "127.0.0.9", arm_name: str = "arm",
                 ports: dict[str, int] | None = None, upstream_port_offset: int = 0,
                 port_offset: int = 0, rewrite: bool = True, reverse_host: str | None = None,
                 allow_remote: bool = False, step_ns: int = 2_000_000, seed: int = 0) -> None:
        _check_bind(listen, allow_remote, "proxy listen address")
        self.reverse_host = reverse_host or listen
        _check_bind(self.reverse_host, allow_remote, "proxy reverse address")
        self.upstream = upstream
        self.listen_host = listen
        self.arm_name = arm_name
        self.ports = dict(ports or STANDARD_PORTS)
        self.upstream_port_offset = upstream_port_offset
        self.port_offset = port_offset
        self.rewrite = rewrite
        self.step_ns = step_ns
        self.arms: dict[str, Any] = {}  # the control endpoint's /arms routes: none here
        self.clock = None
        self.iterations = 0
        self.sel = selectors.DefaultSelector()
        self.relays: set[_Relay] = set()
        self.listeners: dict[str, socket.socket] = {}
        self.reverse_targets: dict[str, tuple[str, tuple[str, int]]] = {}  # channel -> (name, pc addr)
        self._held: dict[str, socket.socket | None] = {}  # refused (None) or hanging listeners
        self._held_addr: dict[str, tuple] = {}
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self.sel.register(self._wake_r, selectors.EVENT_READ, ("wake", None, None))
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.faults = FaultManager(host=_ProxyHost(self), seed=seed)
        self.capture = ProxyCapture(self)
        for channel, port in self.ports.items():
            self._listen(channel, self.listen_host, port + port_offset)

    # -- the control endpoint's view (a duck-typed cell) --------------------------------
    def call(self, fn) -> concurrent.futures.Future:
        fut: concurrent.futures.Future = concurrent.futures.Future()
        t = self._thread
        if t is None or not t.is_alive() or threading.current_thread() is t:  # nobody else runs it
            try:
                fut.set_result(fn())
            except Exception as e:
                fut.set_exception(e)
            return fut
        self._requests.put((fn, fut))
        self._wake_w.send(b"x")
        return fut

    def status_summary(self) -> dict[str, Any]:
        return {"proxy": {"upstream": self.upstream, "listen": self.listen_host,
                          "connections": len(self.relays),
                          "reverse": {ch: f"{a[0]}:{a[1]}" for ch, (_, a) in self.reverse_targets.items()}},
                "arms": {}}

    def endpoints(self) -> dict[str, str]:
        return {ch: "{}:{}".format(*s.getsockname()[:2]) for ch, s in self.listeners.items()}

    # -- listeners ------------------------------------------------------------------------
    def _listen(self, channel: str, host: str, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
        s.listen(16)
        s.setblocking(False)
        self.sel.register(s, selectors.EVENT_READ, ("listen", channel, None))
        self.listeners[channel] = s
        return s

    def set_listening(self, channel: str, mode: str | None) -> None:
        """mode None: listening; "hang": open but never accepted; "refuse": closed."""
        if mode is not None and channel not in self._held:
            s = self.listeners.get(channel)
            if s is None:
                return
            self._held_addr[channel] = s.getsockname()
            self.sel.unregister(s)
            if mode == "refuse":
                s.close()
                del self.listeners[channel]
                self._held[channel] = None
            else:
                self._held[channel] = s
        elif mode is None and channel in self._held:
            kept = self._held.pop(channel)
            if kept is not None:
                self.sel.register(kept, selectors.EVENT_READ, ("listen", channel, None))
            else:
                host, port = self._held_addr[channel][:2]
                self._listen(channel, host, port)

    def reverse(self, name: str, host: str, port: int) -> None:
        """A script opens ``name`` to ``host:port``: relay the robot's connection to it."""
        channel = f"socket:{name}"
        if channel in self.listeners:
            self.reverse_targets[channel] = (name, (host, port))
            return
        try:
            self._listen(channel, self.reverse_host, port)
        except OSError as e:
            log.warning("proxy: cannot listen for %s on %s:%d: %s", channel, self.reverse_host, port, e)
            return
        self.reverse_targets[channel] = (name, (host, port))
        log.info("proxy: relaying %s %s:%d -> %s:%d", channel, self.reverse_host, port, host, port)

    # -- the loop -------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="urhil-proxy", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=5)
        for r in list(self.relays):
            r.close()
        for s in self.listeners.values():
            s.close()
        for held in self._held.values():
            if held is not None:
                held.close()
        self.sel.close()
        self._wake_r.close()
        self._wake_w.close()

    def _loop(self) -> None:
        while not self._stop.is_set():
            busy = any(r.busy for r in self.relays)
            for key, _ in self.sel.select(0.001 if busy else 0.02):
                kind, obj, side = key.data
                now = self.faults.clock.now_ns
                if kind == "wake":
                    try:
                        self._wake_r.recv(4096)
                    except BlockingIOError:
                        pass
                elif kind == "listen":
                    self._accept(key.fileobj, obj)  # type: ignore[arg-type]
                elif kind == "connect":
                    obj.on_connected()
                elif not side.closed:
                    obj.on_readable(side, now)
            while True:
                try:
                    fn, fut = self._requests.get_nowait()
                except queue.Empty:
                    break
                try:
                    fut.set_result(fn())
                except Exception as e:
                    fut.set_exception(e)
            self.faults.on_cycle()
            now = self.faults.clock.now_ns
            for r in list(self.relays):
                r.pump(now)
            self.iterations += 1

    def _accept(self, lsock: socket.socket, channel: str) -> None:
        while True:
            try:
                sock, _peer = lsock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:
                log.warning("proxy %s: accept failed: %s", channel, e)
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            reverse = channel.startswith("socket:")
            if reverse:  # the robot opened a program socket: the PC is the server here
                target = self.reverse_targets[channel][1]
            else:
                target = (self.upstream, self.ports[channel] + self.upstream_port_offset)
            try:
                relay = _Relay(self, channel, sock, target, robot_is_client=reverse)
            except OSError as e:
                log.info("proxy %s: upstream refused: %s", channel, e)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                sock.close()
                continue
            if relay.pipe.cut:  # a refuse fault in reset mode
                relay.close(relay.pipe.cut)
                continue
            self.relays.add(relay)
