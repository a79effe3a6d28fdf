"""Decoder of the urhil point-cloud stream (docs/pointcloud.md, version 1), written from that
document alone: the controller never imports the emulator.

Sans-IO: ``CloudDecoder.feed(bytes)`` takes the stream in any segmentation and returns the
clouds it completed. A broken stream raises ``CloudFormatError`` (its ``clouds`` holds those
completed before the break in the same call); the decoder is then dead (the stream has no
resync marker) and the caller should drop the connection.

Theory of operation: two states. HEADER waits for the 104 known header bytes, checks them and
learns the frame length (header_size + 12 N); BODY waits for the rest, checks the CRC and emits
the cloud, then back to HEADER.

    state   | needs                       | on enough bytes                  | next
    HEADER  | 104 bytes                   | validate, frame length known     | BODY
    BODY    | header_size + 12 N in all   | check CRC, emit Cloud            | HEADER
    (any)   | a check fails               | raise CloudFormatError           | FAILED
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

_MAGIC = b"UPCL"
_VERSION = 1
# magic, version, header_size, flags, point_count, sequence, t_start_ns, t_end_ns,
# position (3 f64), orientation (4 f64), width, height, payload_crc32
_FIXED = struct.Struct("<4s H H I I Q Q Q 3d 4d H H I")
_POINT = 12
MAX_HEADER = 65535


class CloudFormatError(ValueError):
    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.clouds: list[Cloud] = []  # completed in the same feed() before the break


@dataclass(frozen=True)
class Cloud:
    seq: int
    t_start: float  # controller time, s
    t_end: float
    t_start_ns: int
    t_end_ns: int
    position: tuple[float, float, float]  # sensor origin, world frame
    orientation: tuple[float, float, float, float]  # w, x, y, z
    width: int
    height: int
    rolling: bool
    points: np.ndarray  # (n, 3) float32, world frame, read-only

    def __len__(self) -> int:
        return len(self.points)


class CloudDecoder:
    HEADER, BODY, FAILED = "header", "body", "failed"

    def __init__(self) -> None:
        self._buf = bytearray()
        self.state = self.HEADER
        self._head: tuple | None = None
        self._frame_len = 0
        self.frames = 0

    def feed(self, data: bytes) -> list[Cloud]:
        if self.state == self.FAILED:
            raise CloudFormatError("the stream broke earlier; reconnect")
        self._buf += data
        out = []
        try:
            while True:
                if self.state == self.HEADER:
                    if len(self._buf) < _FIXED.size:
                        break
                    self._header()
                if len(self._buf) < self._frame_len:
                    break
                out.append(self._body())
        except CloudFormatError as e:
            self.state = self.FAILED
            self._buf.clear()
            e.clouds = out
            raise
        return out

    @property
    def buffered(self) -> int:
        return len(self._buf)

    def _header(self) -> None:
        h = _FIXED.unpack_from(self._buf)
        magic, version, hsize, _flags, n, *_rest = h
        width, height = h[-3], h[-2]
        if magic != _MAGIC:
            raise CloudFormatError(f"bad magic {bytes(magic)!r}")
        if version != _VERSION:
            raise CloudFormatError(f"unknown version {version}")
        if hsize < _FIXED.size:
            raise CloudFormatError(f"header_size {hsize} below {_FIXED.size}")
        if n > width * height:
            raise CloudFormatError(f"{n} points from a {width}x{height} grid")
        self._head = h
        self._frame_len = hsize + n * _POINT
        self.state = self.BODY

    def _body(self) -> Cloud:
        h = self._head
        assert h is not None
        hsize, flags, n, seq, t0, t1 = h[2], h[3], h[4], h[5], h[6], h[7]
        payload = bytes(self._buf[hsize : self._frame_len])
        if zlib.crc32(payload) != h[-1]:
            raise CloudFormatError(f"CRC mismatch in cloud {seq}")
        del self._buf[: self._frame_len]
        self.state = self.HEADER
        self.frames += 1
        pts = np.frombuffer(payload, dtype="<f4").reshape(n, 3)
        return Cloud(seq, t0 / 1e9, t1 / 1e9, t0, t1, tuple(h[8:11]), tuple(h[11:15]), h[15], h[16],
                     bool(flags & 1), pts)
