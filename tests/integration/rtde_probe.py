"""A deliberately tiny RTDE client for tests, written from the protocol facts alone.

It shares no code with the emulator, so it is a second, independent reading of the wire format
next to ur_rtde. It keeps every data package (ur_rtde keeps only the newest), which is what a
test of "one package per cycle" needs.
"""

from __future__ import annotations

import socket
import struct
import time

_TYPES = {"DOUBLE": "d", "VECTOR6D": "6d", "VECTOR3D": "3d", "INT32": "i", "UINT32": "I",
          "UINT64": "Q", "UINT8": "B", "BOOL": "?", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I"}


class RTDEProbe:
    def __init__(self, host: str, port: int = 30004, timeout: float = 30.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.buf = b""

    def _send(self, ptype: bytes, payload: bytes = b"") -> None:
        self.sock.sendall(struct.pack(">HB", 3 + len(payload), ptype[0]) + payload)

    def recv_package(self) -> tuple[int, bytes]:
        while True:
            if len(self.buf) >= 3:
                size, ptype = struct.unpack_from(">HB", self.buf)
                if len(self.buf) >= size:
                    payload, self.buf = self.buf[3:size], self.buf[size:]
                    return ptype, payload
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            self.buf += chunk

    def request(self, ptype: bytes, payload: bytes = b"") -> bytes:
        self._send(ptype, payload)
        while True:
            t, p = self.recv_package()
            if t == ptype[0]:
                return p

    def setup(self, names: list[str], frequency: float) -> list[str]:
        assert self.request(b"V", struct.pack(">H", 2)) == b"\x01"
        reply = self.request(b"O", struct.pack(">d", frequency) + ",".join(names).encode())
        types = reply[1:].decode().split(",")
        self.fmt = ">B" + "".join(_TYPES.get(t, "?") for t in types)
        self.types = types
        return types

    def setup_inputs(self, names: list[str]) -> int:
        reply = self.request(b"I", ",".join(names).encode())
        assert b"NOT_FOUND" not in reply and b"IN_USE" not in reply, reply
        return reply[0]

    def send_inputs(self, recipe: int, fmt: str, *values) -> None:
        self._send(b"U", struct.pack(">B" + fmt, recipe, *values))

    def next_data(self) -> tuple:
        while True:
            t, p = self.recv_package()
            if t == ord("U"):
                return struct.unpack(self.fmt, p)

    def start(self) -> None:
        assert self.request(b"S") == b"\x01"

    def packages(self, seconds: float) -> list[tuple]:
        out = []
        st = struct.Struct(self.fmt)
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            t, p = self.recv_package()
            if t == ord("U"):
                out.append(st.unpack(p))
        return out

    def close(self) -> None:
        self.sock.close()
