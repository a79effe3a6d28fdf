"""Traffic capture of a fault proxy: what a tcpdump beside the real arm would see.

A proxy relays each connection between a PC side and an arm side; the capture taps the arm side
(bytes exactly as they were sent to and read from the arm's socket, after the faults), so the
pcap shows the arm's view of a faulty link: delayed, sliced, dropped or cut. The proxy has no
controller clock; records carry the proxy's monotonic time as their controller time.

Same interface as ``CellCapture`` (start, stop, clear, stats, dump, enabled, directory), so the
control endpoint's ``/capture`` routes and the pytest plugin's evidence work on a proxy as on a
cell. Logs are touched on the proxy's thread only (``proxy.call``).
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from pathlib import Path
from typing import Any, Protocol

from urhil.emulator.capture.pcap import write_capture
from urhil.emulator.capture.recorder import DEFAULT_LIMIT, DEFAULT_PIN, ArmLog, Tap


class CapturedProxy(Protocol):
    """What the capture needs of a proxy (``emulator.faults.proxy.FaultProxy``): the arm's name,
    its fault manager's clock, its relays, and a way to run a function on the proxy's thread."""

    arm_name: str
    faults: Any

    @property
    def relays(self) -> Iterable[Any]: ...  # read only: any collection of relays will do

    def call(self, fn: Callable[[], Any]) -> Future: ...

CALL_TIMEOUT = 10.0


def _addr(fn: Any) -> tuple[str, int]:
    try:
        a = fn()
        return (str(a[0]), int(a[1]))
    except OSError:
        return ("127.0.0.1", 0)


class ProxyCapture:
    def __init__(self, proxy: CapturedProxy) -> None:
        self.proxy = proxy
        self.log: ArmLog | None = None
        self.enabled = False
        self.directory: str | None = None

    def _on_proxy(self, fn: Any) -> Any:
        return self.proxy.call(fn).result(timeout=CALL_TIMEOUT)

    def tap(self, channel: str, arm_sock: socket.socket, arm_is_server: bool,
            offsets: tuple[int, int] | None = None) -> Tap | None:
        """A tap for the arm side of a new relay (None while capture is off)."""
        if not self.enabled or self.log is None:
            return None
        # The arm is the peer of the arm-side socket either way (we dialled it, or it dialled us).
        return self.log.open(channel, _addr(arm_sock.getpeername), _addr(arm_sock.getsockname),
                             arm_is_server, offsets)

    def start(self, limit_bytes: int = DEFAULT_LIMIT, pin_bytes: int = DEFAULT_PIN) -> None:
        def _start() -> None:
            if self.log is None:
                host = self.proxy.faults.host
                self.log = ArmLog(self.proxy.arm_name, lambda: host.now_ns() / 1e9, limit_bytes, pin_bytes)
            self.log.limit, self.log.pin = max(0, int(limit_bytes)), max(0, int(pin_bytes))
            self.enabled = True
            for relay in self.proxy.relays:  # already open: they show up mid-stream
                relay.attach_tap(offsets=True)

        self._on_proxy(_start)

    def stop(self) -> None:
        def _stop() -> None:
            self.enabled = False
            for relay in self.proxy.relays:
                relay.tap = None

        self._on_proxy(_stop)

    def clear(self) -> None:
        self._on_proxy(lambda: self.log.clear() if self.log is not None else None)

    def stats(self) -> dict[str, dict[str, int]]:
        def _stats() -> dict[str, dict[str, int]]:
            lg = self.log
            if lg is None:
                return {}
            return {lg.arm: {"records": len(lg.ring), "bytes": lg.size, "dropped": lg.dropped,
                             "streams": len(lg.streams)}}

        return self._on_proxy(_stats)

    def dump(self, directory: str | Path | None = None, timebase: str = "wall") -> dict[str, Path]:
        """Write ``<directory>/<arm>.pcap`` (+ ``.json`` sidecar); returns the path by arm name."""
        directory = directory if directory is not None else self.directory
        if directory is None:
            raise ValueError("no capture directory given")
        snap = self._on_proxy(lambda: None if self.log is None else (self.log.snapshot(), self.log.dropped))
        if snap is None:
            return {}
        name = self.proxy.arm_name
        return {name: write_capture(snap[0], Path(directory) / f"{name}.pcap", arm=name,
                                    timebase=timebase, dropped=snap[1])}
