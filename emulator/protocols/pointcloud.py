"""Encoder of the urhil point-cloud stream (docs/pointcloud.md, version 1): a cloud -> one frame.

Sans-IO: bytes out, nothing else. The decoder lives on the controller side
(controller/perception/cloud_codec.py) and is written from the document, not from this file.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence

import numpy as np

MAGIC = b"UPCL"
VERSION = 1
HEADER = struct.Struct("<4sHHIIQQQ3d4dHHI")  # the table of docs/pointcloud.md, in order
FLAG_ROLLING = 1


def encode_cloud(seq: int, t_start_ns: int, t_end_ns: int, pos: Sequence[float], quat: Sequence[float],
                 width: int, height: int, points: np.ndarray, rolling: bool = False) -> bytes:
    """One frame. ``points``: (n, 3) world coordinates, sent as little-endian float32."""
    pts = np.ascontiguousarray(points, dtype="<f4").reshape(-1, 3)
    if len(pts) > width * height:
        raise ValueError(f"{len(pts)} points from a {width}x{height} grid")
    payload = pts.tobytes()
    header = HEADER.pack(MAGIC, VERSION, HEADER.size, FLAG_ROLLING if rolling else 0, len(pts), seq,
                         t_start_ns, t_end_ns, *pos, *quat, width, height, zlib.crc32(payload))
    return header + payload


def encode(cloud) -> bytes:
    """A frame of an ``emulator.sensors.depth.Cloud``."""
    return encode_cloud(cloud.seq, cloud.t_start_ns, cloud.t_end_ns, cloud.pos, cloud.quat, cloud.width,
                        cloud.height, cloud.points, cloud.rolling)
