"""PC-side servers for one arm's robot program: accept its connections, send commands, keepalive.

One ``ReverseServer`` per arm listens on four ports (``ReversePorts``; 50001-50004 for the left
arm, 50005-50008 for the right by default): command, trajectory, script, and a program port that
answers ``request_program`` with the program text (for a PolyScope program that fetches it). A
single IO thread accepts and reads (trajectory results, script acknowledgements) through a
selector; commands are sent from the caller's thread under a lock. ``ArmLink`` (sans-IO) decides
what a connect or a drop means: a dropped channel closes the other two, so the robot program's
blocking reads fail at once and it ends; a new program's connections replace the old ones.

Keepalive: while the commanded mode is IDLE or TRAJECTORY, a thread sends NOOP (with
``idle_timeout_ms``) whenever nothing was sent for ``keepalive_period``. While streaming
(SERVOJ / SPEEDJ) nothing is sent on the caller's behalf: a silent PC makes the robot stop.
A lockstep controller keeps time itself: ``keepalive_thread=False`` and ``keepalive(now)``
with its controller time, and ``settle()`` before each decision: it handles, in the caller's
thread, every connect, byte and close the kernel holds, so whether the program is linked at a
given cycle does not depend on when the IO thread was scheduled.
"""

from __future__ import annotations

import logging
import selectors
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from urhil.controller.driver._tcp import close_quietly
from urhil.controller.driver.reverse_codec import (
    CHANNELS,
    ArmLink,
    Int32Reader,
    LinkState,
    Mode,
    ProgramRequests,
    ScriptCommand,
    TrajectoryResult,
    encode_command,
    encode_point,
    encode_script_command,
    encode_script_command_raw,
    encode_trajectory_start,
)

log = logging.getLogger(__name__)
_INLINE_SEND = 32 * 1024  # bigger trajectories are fed by a thread (the robot reads as it goes)


class ReverseError(Exception):
    pass


@dataclass(frozen=True, slots=True)
class ReversePorts:
    command: int = 50001
    trajectory: int = 50002
    script: int = 50003
    program: int = 50004

    @classmethod
    def for_arm(cls, index: int, base: int = 50001) -> ReversePorts:
        b = base + 4 * index
        return cls(b, b + 1, b + 2, b + 3)

    def by_channel(self) -> dict[str, int]:
        return {"command": self.command, "trajectory": self.trajectory, "script": self.script,
                "program": self.program}


Point = tuple[float, Sequence[float], Sequence[float]]  # (time from start s, q, qd)


class ReverseServer:
    def __init__(self, ports: ReversePorts = ReversePorts(), bind_host: str = "127.0.0.1",
                 program: str | Callable[[], str] | None = None, keepalive_period: float = 0.1,
                 idle_timeout_ms: int = 1000, stream_timeout_ms: int = 100,
                 on_link: Callable[[bool, int], None] | None = None, keepalive_thread: bool = True) -> None:
        self.ports, self.bind_host = ports, bind_host
        self.program = program
        self.keepalive_period = keepalive_period
        self.idle_timeout_ms, self.stream_timeout_ms = idle_timeout_ms, stream_timeout_ms
        self.on_link = on_link
        self.link = ArmLink()
        self.mode = Mode.IDLE
        self.commands_sent = 0
        self.program_requests = 0
        self._socks: dict[str, socket.socket] = {}
        self._listeners: dict[str, socket.socket] = {}
        self._readers: dict[socket.socket, tuple[str, object]] = {}
        self._sel = selectors.DefaultSelector()
        self._cond = threading.Condition()
        self._cmd_lock = threading.Lock()
        self._script_lock = threading.Lock()
        self._last_send = 0.0
        self._traj_id = 0
        self._script_seq = 0
        self._results: dict[int, TrajectoryResult] = {}
        self._acks: set[int] = set()
        self._closing = False
        self._threads: list[threading.Thread] = []
        self.keepalive_thread = keepalive_thread
        self._io_lock = threading.Lock()  # the IO thread and settle() never handle events at once
        self._keepalive_at = float("-inf")  # controller time of the last keepalive(now)

    # -- lifecycle --------------------------------------------------------------------------------------

    def start(self) -> ReverseServer:
        for ch, port in self.ports.by_channel().items():
            ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                ls.bind((self.bind_host, port))
            except OSError:
                ls.close()
                self.close()
                raise
            ls.listen(2)
            ls.setblocking(False)
            self._listeners[ch] = ls
            self._sel.register(ls, selectors.EVENT_READ, ("listen", ch))
        loops = [(self._io_loop, "io")] + ([(self._keepalive_loop, "keepalive")] if self.keepalive_thread else [])
        for target, name in loops:
            t = threading.Thread(target=target, name=f"reverse-{self.ports.command}-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def close(self) -> None:
        self._closing = True
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(2.0)
        self._threads = []
        for s in list(self._readers):
            close_quietly(s)
        for ls in self._listeners.values():
            ls.close()
        self._readers.clear()
        self._listeners.clear()
        self._socks.clear()
        try:
            self._sel.close()
        except Exception:
            pass

    def __enter__(self) -> ReverseServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def linked(self) -> bool:
        return self.link.state is LinkState.LINKED

    @property
    def generation(self) -> int:
        return self.link.generation

    def wait_linked(self, timeout: float, after_generation: int = -1) -> int:
        """Wait until a program is linked (a newer one than ``after_generation``); its generation."""
        with self._cond:
            ok = self._cond.wait_for(lambda: self.linked and self.link.generation > after_generation, timeout)
        if not ok:
            raise TimeoutError(f"robot program did not connect to ports {self.ports} within {timeout} s")
        return self.link.generation

    def wait_unlinked(self, timeout: float) -> None:
        with self._cond:
            if not self._cond.wait_for(lambda: not self.linked, timeout):
                raise TimeoutError("robot program still connected")

    # -- IO thread --------------------------------------------------------------------------------------

    def _io_loop(self) -> None:
        while not self._closing:
            try:
                if not self._sel.select(0.05):
                    continue
                with self._io_lock:
                    self._handle(self._sel.select(0))
            except (OSError, ValueError):
                break

    def _handle(self, ready: list[tuple[selectors.SelectorKey, int]]) -> None:
        for key, _ in ready:
            kind, ch = key.data
            sock = key.fileobj
            assert isinstance(sock, socket.socket), "only sockets are registered"
            if kind == "listen":
                self._accept(ch, sock)
            else:
                self._read(sock)

    def settle(self) -> None:
        """Handle everything the kernel holds now (connects, data, closes), in this thread."""
        with self._io_lock:
            for _ in range(64):
                try:
                    ready = self._sel.select(0)
                except (OSError, ValueError):
                    return
                if not ready:
                    return
                self._handle(ready)

    def keepalive(self, now: float) -> None:
        """Controller-time keepalive (lockstep): what the thread does, on the caller's clock."""
        if (self.linked and self.mode in (Mode.IDLE, Mode.TRAJECTORY)
                and now - self._keepalive_at >= self.keepalive_period):
            self._keepalive_at = now
            self._send_keepalive()

    def _accept(self, ch: str, ls: socket.socket) -> None:
        try:
            sock, _ = ls.accept()
        except OSError:
            return
        sock.setblocking(True)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_KEEPALIVE, 1)
        if ch == "program":
            self._readers[sock] = (ch, ProgramRequests())
            self._sel.register(sock, selectors.EVENT_READ, ("read", ch))
            return
        with self._cond:
            for old in self.link.on_connect(ch):
                self._drop_socket(old)
            self._socks[ch] = sock
            reader = Int32Reader(2 if ch == "trajectory" else 1)
            self._readers[sock] = (ch, reader)
            self._sel.register(sock, selectors.EVENT_READ, ("read", ch))
            became_linked = self.linked
            if became_linked:
                self.mode = Mode.IDLE  # a fresh program starts idle
                self._results.clear()
            self._cond.notify_all()
        if became_linked:
            log.info("robot program linked on %s (generation %d)", self.ports, self.link.generation)
            self._send_keepalive()
            if self.on_link:
                self.on_link(True, self.link.generation)

    def _drop_socket(self, ch: str) -> None:
        sock = self._socks.pop(ch, None)
        if sock is None:
            return
        self._readers.pop(sock, None)
        try:
            self._sel.unregister(sock)
        except (KeyError, ValueError):
            pass
        close_quietly(sock)

    def _read(self, sock: socket.socket) -> None:
        entry = self._readers.get(sock)
        if entry is None:
            return
        ch, reader = entry
        try:
            data = sock.recv(4096)
        except OSError:
            data = b""
        if ch == "program":
            if not data:
                self._readers.pop(sock, None)
                self._sel.unregister(sock)
                close_quietly(sock)
                return
            assert isinstance(reader, ProgramRequests)
            for _ in range(reader.feed(data)):
                self.program_requests += 1
                text = self.program() if callable(self.program) else (self.program or "")
                try:
                    sock.sendall(text.encode("latin-1") + b"\n")
                except OSError:
                    pass
            return
        if not data:
            self._lost(ch, sock)
            return
        assert isinstance(reader, Int32Reader)
        with self._cond:
            for msg in reader.feed(data):
                if ch == "trajectory":
                    tid, res = msg
                    self._results[tid] = TrajectoryResult(res) if res in (0, 1, 2) else TrajectoryResult.FAILURE
                elif ch == "script":
                    self._acks.add(msg[0])
            self._cond.notify_all()

    def _lost(self, ch: str, sock: socket.socket) -> None:
        with self._cond:
            if self._socks.get(ch) is not sock:  # an old socket, already replaced
                self._readers.pop(sock, None)
                self._sel.unregister(sock)
                close_quietly(sock)
                return
            was_linked = self.linked
            others = self.link.on_disconnect(ch)
            self._drop_socket(ch)
            for other in others:
                self._drop_socket(other)
                self.link.on_disconnect(other)
            self._cond.notify_all()
        log.info("robot program link lost on %s channel (%s)", ch, self.link.state.value)
        if was_linked and self.on_link:
            self.on_link(False, self.link.generation)

    # -- sending --------------------------------------------------------------------------------------

    def _send_cmd(self, data: bytes) -> None:
        with self._cmd_lock:
            sock = self._socks.get("command")
            if sock is None or not self.linked:
                raise ReverseError("robot program not connected")
            try:
                sock.sendall(data)
            except OSError as e:
                try:
                    sock.shutdown(socket.SHUT_RDWR)  # the IO thread sees the drop and cleans up
                except OSError:
                    pass
                raise ReverseError(f"command send failed: {e}") from e
            self._last_send = time.monotonic()
            self.commands_sent += 1

    def _send_keepalive(self) -> None:
        try:
            self._send_cmd(encode_command(Mode.NOOP, self.idle_timeout_ms))
        except ReverseError:
            pass

    def _keepalive_loop(self) -> None:
        while not self._closing:
            time.sleep(self.keepalive_period / 4)
            if (self.linked and self.mode in (Mode.IDLE, Mode.TRAJECTORY)
                    and time.monotonic() - self._last_send >= self.keepalive_period):
                self._send_keepalive()

    def servo(self, q: Sequence[float], timeout_ms: int | None = None) -> None:
        """One servo target (send one per control cycle)."""
        data = encode_command(Mode.SERVOJ, timeout_ms or self.stream_timeout_ms, q)
        self.mode = Mode.SERVOJ
        self._send_cmd(data)

    def speed(self, qd: Sequence[float], timeout_ms: int | None = None) -> None:
        data = encode_command(Mode.SPEEDJ, timeout_ms or self.stream_timeout_ms, qd)
        self.mode = Mode.SPEEDJ
        self._send_cmd(data)

    def idle(self) -> None:
        """Stop streaming / cancel a trajectory; the arm decelerates and holds."""
        self._send_cmd(encode_command(Mode.IDLE, self.idle_timeout_ms))
        self.mode = Mode.IDLE

    def stop_program(self) -> None:
        """Ask the robot program to stop the arm and end."""
        self._send_cmd(encode_command(Mode.STOP, self.idle_timeout_ms))
        self.mode = Mode.STOP

    # -- trajectories ---------------------------------------------------------------------------------

    def start_trajectory(self, points: Sequence[Point], start_token: int = 0) -> int:
        """Send a whole trajectory; the robot interpolates it (cubic Hermite, servoj per cycle).

        With ``start_token != 0`` the robot waits until its input int register ``start_register``
        holds the token (see ``ArmDriver.start_synchronised``). Returns the trajectory id.
        """
        last = 0.0
        for t, _, _ in points:
            if t <= last:
                raise ValueError("trajectory times must increase from > 0")
            last = t
        with self._cond:
            self._traj_id = self._traj_id % 0x1FFFFFFF + 1  # id * 4 + phase fits a register
            tid = self._traj_id
            self._results.pop(tid, None)
        payload = b"".join(encode_point(tid, t, q, qd) for t, q, qd in points)
        sock = self._socks.get("trajectory")
        if sock is None:
            raise ReverseError("robot program not connected")
        self._send_cmd(encode_trajectory_start(self.idle_timeout_ms, tid, len(points), start_token))
        self.mode = Mode.TRAJECTORY
        if len(payload) <= _INLINE_SEND:
            self._send_points(sock, payload)
        else:
            threading.Thread(target=self._send_points, args=(sock, payload), daemon=True).start()
        return tid

    @staticmethod
    def _send_points(sock: socket.socket, payload: bytes) -> None:
        try:
            sock.sendall(payload)
        except OSError as e:
            log.warning("trajectory points not sent: %s", e)

    def trajectory_result(self, traj_id: int) -> TrajectoryResult | None:
        return self._results.get(traj_id)

    def wait_trajectory(self, traj_id: int, timeout: float) -> TrajectoryResult:
        with self._cond:
            ok = self._cond.wait_for(lambda: traj_id in self._results or not self.linked, timeout)
            if traj_id in self._results:
                return self._results[traj_id]
        raise ReverseError("robot program disconnected" if ok else f"trajectory {traj_id} not done in {timeout} s")

    # -- script commands ------------------------------------------------------------------------------

    def script(self, code: ScriptCommand | int, args: Sequence[float] = (), timeout: float = 1.0,
               raw: Sequence[int] | None = None) -> None:
        with self._script_lock:
            self._script_seq = self._script_seq % 0x7FFFFFFE + 1
            seq = self._script_seq
            data = (encode_script_command_raw(code, seq, raw) if raw is not None
                    else encode_script_command(code, seq, args))
            sock = self._socks.get("script")
            if sock is None or not self.linked:
                raise ReverseError("robot program not connected")
            try:
                sock.sendall(data)
            except OSError as e:
                raise ReverseError(f"script command send failed: {e}") from e
            with self._cond:
                self._cond.wait_for(lambda: seq in self._acks or -seq in self._acks or not self.linked, timeout)
                if -seq in self._acks:
                    self._acks.discard(-seq)
                    raise ReverseError(f"robot program does not know script command {int(code)}")
                if seq not in self._acks:
                    raise ReverseError(f"script command {int(code)} not acknowledged in {timeout} s")
                self._acks.discard(seq)

    def set_payload(self, mass: float, cog: Sequence[float] = (0.0, 0.0, 0.0)) -> None:
        self.script(ScriptCommand.SET_PAYLOAD, [mass, *cog])

    def set_tcp(self, pose: Sequence[float]) -> None:
        self.script(ScriptCommand.SET_TCP, list(pose))

    def zero_ftsensor(self) -> None:
        self.script(ScriptCommand.ZERO_FTSENSOR)

    def set_tool_voltage(self, volts: int) -> None:
        self.script(ScriptCommand.SET_TOOL_VOLTAGE, raw=[int(volts)])

    def set_gravity(self, g: Sequence[float]) -> None:
        self.script(ScriptCommand.SET_GRAVITY, list(g))


__all__ = ["ReverseServer", "ReversePorts", "ReverseError", "CHANNELS"]
