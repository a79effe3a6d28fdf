"""Traffic capture of a whole cell: one ``ArmLog`` per arm, taps on every connection, pcap dumps.

``cell.capture.start()`` puts a tap on every connection of the UR ports and every program socket
(those already open too: they show up mid-stream, as in a capture started late) and on every new
one; ``stop()`` removes them, keeping what was logged; ``dump(dir)`` writes ``<arm>.pcap`` (and its
``.json`` sidecar) per arm. The taps are set and read on the cell's thread (``Cell.call``); the
files are written on the caller's.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from urhil.emulator.capture.pcap import write_capture
from urhil.emulator.capture.recorder import DEFAULT_LIMIT, DEFAULT_PIN, ArmLog, Tap

if TYPE_CHECKING:
    from urhil.emulator.transport.tcp import Connection, Reactor

CALL_TIMEOUT = 10.0


def _controller_time(arm: Any) -> Callable[[], float]:
    return lambda: arm.status.time


def _addr(a: Any) -> tuple[str, int]:
    return (str(a[0]), int(a[1])) if isinstance(a, tuple) and len(a) >= 2 else ("127.0.0.1", 0)


class CapturedCell(Protocol):
    """What the capture needs of a cell (``emulator.cell.Cell``): its arms, its reactor's
    connections, and a way to run a function on the cell's thread."""

    arms: Mapping[str, Any]
    reactor: Reactor

    @property
    def alive(self) -> bool: ...

    def call(self, fn: Callable[[], Any]) -> Future: ...


class CellCapture:
    def __init__(self, cell: CapturedCell) -> None:
        self.cell = cell
        self.logs: dict[str, ArmLog] = {}
        self.enabled = False
        self.directory: str | None = None  # where ``dump`` writes when no directory is given

    def _on_cell(self, fn: Any) -> Any:
        if not self.cell.alive:  # not started, or stopped: nothing else touches the state
            return fn()
        return self.cell.call(fn).result(timeout=CALL_TIMEOUT)

    # -- taps ---------------------------------------------------------------------------------
    def _conn_tap(self, conn: Connection, offsets: tuple[int, int] | None = None) -> Tap | None:
        log = self.logs.get(conn.arm)
        if log is None:
            return None
        try:
            local = conn.sock.getsockname()
        except OSError:
            local = ("127.0.0.1", 0)
        return log.open(conn.channel, _addr(local), _addr(conn.peer), True, offsets)

    def _socket_tap(self, arm: str, name: str, sock: socket.socket,
                    offsets: tuple[int, int] | None = None) -> Tap | None:
        log = self.logs.get(arm)
        if log is None:
            return None
        try:
            local, peer = sock.getsockname(), sock.getpeername()
        except OSError:
            return None
        return log.open(f"socket:{name}", _addr(local), _addr(peer), False, offsets)

    # -- API ----------------------------------------------------------------------------------
    def start(self, limit_bytes: int = DEFAULT_LIMIT, pin_bytes: int = DEFAULT_PIN) -> None:
        """Log every connection of every arm from now on (a ring of ``limit_bytes`` per arm)."""
        self._on_cell(lambda: self._start(limit_bytes, pin_bytes))

    def _start(self, limit_bytes: int, pin_bytes: int) -> None:
        cell = self.cell
        for name, arm in cell.arms.items():
            log = self.logs.get(name)
            if log is None:
                log = self.logs[name] = ArmLog(name, _controller_time(arm), limit_bytes, pin_bytes)
            log.limit, log.pin = max(0, int(limit_bytes)), max(0, int(pin_bytes))
        cell.reactor.tap_factory = self._conn_tap
        for conn in cell.reactor.connections:
            if conn.tap is None and not conn.closed:
                conn.tap = self._conn_tap(conn, (conn.bytes_in, conn.bytes_out))
        for name, arm in cell.arms.items():
            if arm.script_host is None:
                continue
            socks = arm.script_host.sockets
            socks.tap_for = lambda sname, sock, a=name: self._socket_tap(a, sname, sock)
            for sname, s in socks.socks.items():
                if s.tap is None and not s.eof:
                    s.tap = self._socket_tap(name, sname, s.sock, (s.bytes_in, s.bytes_out))
        self.enabled = True

    def stop(self) -> None:
        """No more logging (what was logged stays until ``clear``)."""
        self._on_cell(self._stop)

    def _stop(self) -> None:
        cell = self.cell
        cell.reactor.tap_factory = None
        for conn in cell.reactor.connections:
            conn.tap = None
        for arm in cell.arms.values():
            if arm.script_host is None:
                continue
            socks = arm.script_host.sockets
            socks.tap_for = None
            for s in socks.socks.values():
                s.tap = None
        self.enabled = False

    def clear(self) -> None:
        def _clear() -> None:
            for log in self.logs.values():
                log.clear()

        self._on_cell(_clear)

    def stats(self) -> dict[str, dict[str, int]]:
        return self._on_cell(lambda: {n: {"records": len(log.ring), "bytes": log.size,
                                          "dropped": log.dropped, "streams": len(log.streams)}
                                      for n, log in self.logs.items()})

    def dump(self, directory: str | Path | None = None, timebase: str = "wall") -> dict[str, Path]:
        """Write ``<directory>/<arm>.pcap`` (+ ``.pcap.json``) for every arm; returns the paths."""
        if directory is None:
            directory = self.directory
        if directory is None:
            raise ValueError("no capture directory given")
        snaps = self._on_cell(lambda: {n: (log.snapshot(), log.dropped)
                                       for n, log in self.logs.items()})
        out: dict[str, Path] = {}
        for name, (records, dropped) in snaps.items():
            out[name] = write_capture(records, Path(directory) / f"{name}.pcap", arm=name,
                                      timebase=timebase, dropped=dropped)
        return out
