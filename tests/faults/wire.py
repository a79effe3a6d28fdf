"""In-process clients of a cell on the virtual clock: each step runs one cell cycle, then reads
what the socket holds. Written from the protocol facts, sharing no code with the emulator."""

from __future__ import annotations

import itertools
import os
import socket
import struct

from urhil.emulator import config
from urhil.emulator.cell import Cell

_n = itertools.count()
RTDE_FIELDS = ["timestamp", "safety_mode", "safety_status_bits", "robot_mode", "actual_q"]
_RTDE_FMT = struct.Struct(">Bdi" + "I" + "i" + "6d")


def fresh_host() -> str:
    """A loopback address of its own, so parallel tests never share ports."""
    n = next(_n)
    return f"127.{60 + os.getpid() % 190}.{(n // 200) % 250}.{n % 200 + 2}"


def make_cell(model: str = "ur10e", boot: str = "running", arms: int = 2, servers: bool = True) -> Cell:
    c = Cell(config.build(model=model, arms=arms, clock="virtual", boot=boot, host=fresh_host(),
                          port_offset=100, control_port=None))
    if servers:
        c.start_servers()
    return c


def endpoint(cell: Cell, arm: str, channel: str) -> tuple[str, int]:
    host, port = cell.endpoints()[arm][channel].split(":")
    return host, int(port)


class Client:
    def __init__(self, cell: Cell, arm: str, channel: str) -> None:
        self.cell = cell
        self.sock = socket.create_connection(endpoint(cell, arm, channel), timeout=2)
        self.sock.setblocking(False)
        self.buf = b""
        self.closed: str | None = None  # "fin" or "rst" once the peer closed

    def step(self, cycles: int = 1) -> None:
        for _ in range(cycles):
            self.cell.cycle()
            self.read()

    def read(self) -> None:
        while self.closed is None:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return
            except ConnectionResetError:
                self.closed = "rst"
                return
            if not data:
                self.closed = "fin"
                return
            self.buf += data

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def close(self) -> None:
        self.sock.close()


class RTDE(Client):
    """Setup, start, then every data package as (timestamp, safety_mode, bits, robot_mode, q)."""

    def __init__(self, cell: Cell, arm: str, frequency: float = 500.0) -> None:
        super().__init__(cell, arm, "rtde")
        self.packages: list[tuple] = []
        self.replies: list[tuple[int, bytes]] = []
        self._request(b"V", struct.pack(">H", 2))
        self._request(b"O", struct.pack(">d", frequency) + ",".join(RTDE_FIELDS).encode())
        self._request(b"S")

    def _request(self, t: bytes, payload: bytes = b"") -> bytes:
        self.send(struct.pack(">HB", 3 + len(payload), t[0]) + payload)
        for _ in range(50):
            self.step()
            for pt, p in self.replies:
                if pt == t[0]:
                    self.replies.clear()
                    return p
        raise AssertionError(f"no reply to {t!r}")

    def _split(self) -> list[tuple[int, bytes]]:
        out = []
        while len(self.buf) >= 3:
            size, pt = struct.unpack_from(">HB", self.buf)
            if len(self.buf) < size:
                break
            out.append((pt, self.buf[3:size]))
            self.buf = self.buf[size:]
        for pt, p in out:
            if pt == ord("U"):
                v = _RTDE_FMT.unpack(p)
                self.packages.append((v[1], v[2], v[3], v[4], v[5:]))
            else:
                self.replies.append((pt, p))
        return out

    def step(self, cycles: int = 1) -> None:
        for _ in range(cycles):
            super().step()
            self._split()


class Lines(Client):
    def __init__(self, cell: Cell, arm: str, channel: str = "dashboard") -> None:
        super().__init__(cell, arm, channel)
        self.lines: list[str] = []
        if channel == "dashboard":  # the server speaks first
            for _ in range(20):
                self.step()
                if self.lines:
                    break

    def step(self, cycles: int = 1) -> None:
        for _ in range(cycles):
            super().step()
            *done, self.buf = self.buf.split(b"\n")
            self.lines += [x.decode() for x in done]

    def ask(self, line: str, cycles: int = 20) -> str:
        n = len(self.lines)
        self.send(line.encode() + b"\n")
        for _ in range(cycles):
            self.step()
            if len(self.lines) > n:
                return self.lines[n]
        raise AssertionError(f"no reply to {line!r}")


class Primary(Client):
    """Robot mode data (sub-package 0) and safety-mode messages (robot message sub-type 5)."""

    def __init__(self, cell: Cell, arm: str, channel: str = "primary") -> None:
        super().__init__(cell, arm, channel)
        self.robot_modes: list[dict] = []
        self.safety_messages: list[int] = []
        self.error_codes: list[tuple[int, int]] = []
        self.runtime_exceptions: list[str] = []
        self.popups: list[str] = []
        self.keys: list[tuple[str, str]] = []

    def step(self, cycles: int = 1) -> None:
        for _ in range(cycles):
            super().step()
            self.parse()

    def parse(self) -> None:
        while len(self.buf) >= 5:
            size, ptype = struct.unpack_from(">iB", self.buf)
            if len(self.buf) < size:
                break
            pkg, self.buf = self.buf[:size], self.buf[size:]
            if ptype == 16:
                self._state(pkg)
            elif ptype == 20:
                self._message(pkg)

    def _state(self, pkg: bytes) -> None:
        pos = 5
        while pos + 5 <= len(pkg):
            n, sub = struct.unpack_from(">iB", pkg, pos)
            if sub == 0:
                f = struct.unpack_from(">Q7?bBddd", pkg, pos + 5)
                self.robot_modes.append({"power_on": f[3], "estop": f[4], "protective": f[5],
                                         "running": f[6], "paused": f[7], "robot_mode": f[8],
                                         "slider": f[10]})
            pos += n

    def _message(self, pkg: bytes) -> None:
        sub = pkg[14]
        if sub == 5:
            self.safety_messages.append(pkg[23])
        elif sub == 6:
            self.error_codes.append(struct.unpack_from(">ii", pkg, 15))
        elif sub == 10:
            self.runtime_exceptions.append(pkg[23:].decode(errors="replace"))
        elif sub == 2:
            self.popups.append(pkg.decode(errors="replace"))
        elif sub == 7:
            n = pkg[23]
            self.keys.append((pkg[24:24 + n].decode(), pkg[24 + n:].decode()))
