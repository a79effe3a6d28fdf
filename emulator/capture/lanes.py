"""Framing of one direction of a captured stream, with re-synchronisation after holes.

A ``Lane`` cuts a direction's bytes into messages with the channel's framer
(``emulator.faults.framing``). After a hole in the stream (bytes the capture lost) it finds the
next message boundary again: fixed-size messages by the known byte position, lines at the next
newline, length-prefixed packages at the first offset where two plausible headers chain. A
framer that loses the boundaries on its own (garbage in a length field) is caught the same way.
"""

from __future__ import annotations

from collections.abc import Callable

from scapy.packet import Packet
from urhil.emulator.capture import dissect as d
from urhil.emulator.faults import framing
from urhil.models import primary, realtime, rtde

HUNT_LIMIT = 256 * 1024  # bytes searched for a boundary before the oldest are given up
SCRIPT_CHANNELS = {"primary", "secondary", "realtime", "primary_ro", "secondary_ro", "realtime_ro"}
_PRIMARY_TYPES = frozenset(int(t) for t in primary.PackageType if t > 0)
_RTDE_HEADER = rtde.HEADER.size
_PRIMARY_HEADER = primary.HEADER.size
_MAX_PRIMARY = 1 << 16  # no primary package comes near it
_MIN_REALTIME, _MAX_REALTIME = min(realtime.SIZES), 4096  # a real-time packet's size field


def _plausible_rtde(buf: bytes, i: int) -> int:
    if len(buf) - i < _RTDE_HEADER:
        return -1
    n = (buf[i] << 8) | buf[i + 1]
    return n if n >= _RTDE_HEADER and buf[i + 2] in d.RTDE_TYPES else 0


def _plausible_primary(buf: bytes, i: int) -> int:
    if len(buf) - i < _PRIMARY_HEADER:
        return -1
    n = int.from_bytes(buf[i:i + 4], "big", signed=True)
    return n if _PRIMARY_HEADER <= n <= _MAX_PRIMARY and buf[i + 4] in _PRIMARY_TYPES else 0


def _plausible_realtime(buf: bytes, i: int) -> int:
    if len(buf) - i < realtime.SIZE_FIELD:
        return -1
    n = int.from_bytes(buf[i:i + 4], "big", signed=True)
    ok = _MIN_REALTIME <= n <= _MAX_REALTIME and (n - realtime.SIZE_FIELD) % 8 == 0
    return n if ok else 0


class Lane:
    """Framing of one direction, with re-synchronisation after holes."""

    def __init__(self, make: Callable[[], framing.Framer], fixed: int = 0,
                 plausible: Callable[[bytes, int], int] | None = None, lines: bool = False) -> None:
        self.make, self.fixed, self.plausible, self.lines = make, fixed, plausible, lines
        self.framer = make()
        self.pos = 0  # bytes of the stream so far (holes included)
        self.hunt: bytes | None = None  # bytes searched for a boundary after a hole
        self.skipped = 0
        self.pending_gap = 0  # bytes lost before the next message this lane gives

    def feed(self, data: bytes, gap: int) -> list[bytes]:
        if gap:
            self.pos += gap
            self.pending_gap += gap
            self._resync()
        start = self.pos
        self.pos += len(data)
        if self.hunt is not None:
            return self._hunt(data)
        if self.fixed and self._skip_to_boundary:
            k = (-start) % self.fixed
            self._skip_to_boundary = False
            self.skipped += min(k, len(data))
            data = data[k:]
        return self._check(self.framer.split(data))

    _skip_to_boundary = False

    def _resync(self) -> None:
        self.framer = self.make()
        if self.fixed:
            self._skip_to_boundary = True
        elif self.plausible is not None or self.lines:
            self.hunt = b""

    def _check(self, msgs: list[bytes]) -> list[bytes]:
        if self.plausible is None:
            return msgs
        for k, m in enumerate(msgs):
            if self.plausible(m, 0) != len(m):  # the framer lost the boundaries
                self.framer = self.make()
                self.hunt = b""
                return msgs[:k] + self._hunt(m[1:] + b"".join(msgs[k + 1:]))
        return msgs

    def _hunt(self, data: bytes) -> list[bytes]:
        buf = (self.hunt or b"") + data
        if self.lines:
            i = buf.find(b"\n")
            if i < 0:
                self.hunt = buf[-HUNT_LIMIT:]
                return []
            self.hunt = None
            self.skipped += i + 1
            return self.framer.split(buf[i + 1:])
        assert self.plausible is not None
        i = 0
        while i < len(buf):
            n = self.plausible(buf, i)
            if n < 0:
                break  # need more bytes
            if n > 0:
                if i + n == len(buf):
                    break  # might be it: decide with the next bytes
                if i + n < len(buf):
                    m = self.plausible(buf, i + n)
                    if m < 0:
                        break
                    if m > 0:
                        self.hunt = None
                        self.skipped += i
                        return self._check(self.framer.split(buf[i:]))
                else:
                    break
            i += 1
        self.skipped += i
        buf = buf[i:]
        if len(buf) > HUNT_LIMIT:
            self.skipped += len(buf) - HUNT_LIMIT
            buf = buf[-HUNT_LIMIT:]
        self.hunt = buf
        return []


def _size(cls: type[Packet]) -> int:
    return len(bytes(cls()))


# Reverse sockets: (to robot, from robot) message layouts; None: the robot sends nothing framed.
_FIXED: dict[str, tuple[type[Packet], type[Packet] | None]] = {
    "urcl.reverse": (d.URCLReverseMessage, None),
    "urcl.trajectory": (d.URCLTrajectoryPoint, d.URCLResult),
    "urcl.script_command": (d.URCLScriptCommand, d.URCLResult),
    "urhil.command": (d.UrhilCommand, None),
    "urhil.trajectory": (d.UrhilTrajectoryPoint, d.UrhilTrajectoryResult),
    "urhil.script": (d.UrhilScriptCommand, d.UrhilScriptAck),
}
_LINE_CHANNELS = frozenset({"dashboard", "urcl.script_sender", "urhil.program"})


def _fixed(cls: type[Packet]) -> Lane:
    n = _size(cls)
    return Lane(lambda: framing.Fixed(n), fixed=n)


def lanes_for(channel: str) -> tuple[Lane, Lane]:
    """(to robot, from robot) lanes of a channel."""
    if channel in _LINE_CHANNELS:
        return Lane(framing.Lines, lines=True), Lane(framing.Lines, lines=True)
    if channel == "rtde":
        return (Lane(framing.rtde, plausible=_plausible_rtde),
                Lane(framing.rtde, plausible=_plausible_rtde))
    if channel in SCRIPT_CHANNELS:
        back = (Lane(framing.realtime, plausible=_plausible_realtime) if channel.startswith("realtime")
                else Lane(framing.primary, plausible=_plausible_primary))
        return Lane(framing.Lines, lines=True), back
    if channel in _FIXED:
        to_cls, from_cls = _FIXED[channel]
        return _fixed(to_cls), (_fixed(from_cls) if from_cls is not None else Lane(framing.Framer))
    return Lane(framing.Framer), Lane(framing.Framer)
