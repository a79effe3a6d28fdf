"""The emulator's encoder against the controller's decoder (written from docs/pointcloud.md
alone): the document's example, random clouds in random segmentation, through a real socket."""

from __future__ import annotations

import pathlib
import re
import socket
import struct
import threading
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from urhil.controller.perception.cloud_codec import CloudDecoder, CloudFormatError
from urhil.emulator.protocols.pointcloud import encode_cloud

DOC = pathlib.Path(__file__).resolve().parents[2] / "docs" / "pointcloud.md"

f32 = st.floats(-10.0, 10.0, allow_nan=False, width=32)
clouds = st.builds(
    lambda seq, t0, dt, pos, quat, w, h, n, rolling, data: dict(
        seq=seq, t_start_ns=t0, t_end_ns=t0 + dt, pos=pos, quat=quat, width=w, height=h,
        points=np.array(data.draw(st.lists(st.tuples(f32, f32, f32), min_size=min(n, w * h),
                                           max_size=min(n, w * h))), dtype=np.float32).reshape(-1, 3),
        rolling=rolling),
    st.integers(0, 2**64 - 1), st.integers(0, 2**62), st.integers(0, 10**9),
    st.tuples(*[st.floats(-5, 5)] * 3), st.tuples(*[st.floats(-1, 1)] * 4),
    st.integers(1, 40), st.integers(1, 30), st.integers(0, 60), st.booleans(), st.data(),
)


def _check(got, want) -> None:
    assert got.seq == want["seq"] and got.t_start_ns == want["t_start_ns"] and got.t_end_ns == want["t_end_ns"]
    assert got.position == tuple(want["pos"]) and got.orientation == tuple(want["quat"])
    assert (got.width, got.height, got.rolling) == (want["width"], want["height"], want["rolling"])
    assert got.points.dtype == np.float32 and np.array_equal(got.points, want["points"])


def _cuts(total: int, data) -> list[int]:
    cuts = sorted(set(data.draw(st.lists(st.integers(0, total), max_size=12))))
    return [0, *cuts, total]


def test_the_documented_example_is_what_the_encoder_writes():
    text = DOC.read_text()
    block = re.search(r"## Example.*?```\n(.*?)```", text, re.S).group(1)  # type: ignore[union-attr]
    doc_bytes = bytes.fromhex(block.replace("\n", " "))
    frame = encode_cloud(7, 61_000_000_000, 61_000_000_000, (0.0, 1.6, 2.0), (1.0, 0.0, 0.0, 0.0), 160, 120,
                         np.array([[0.5, 0.25, 1.0], [-0.5, 0.0, 0.125]]))
    assert frame == doc_bytes
    (c,) = CloudDecoder().feed(doc_bytes)
    assert c.seq == 7 and c.t_end == 61.0 and c.points.tolist() == [[0.5, 0.25, 1.0], [-0.5, 0.0, 0.125]]


@settings(max_examples=200, deadline=None)
@given(st.lists(clouds, min_size=1, max_size=4), st.data())
def test_round_trip_in_any_segmentation(items, data):
    stream = b"".join(encode_cloud(**c) for c in items)
    cuts = _cuts(len(stream), data)
    dec, got = CloudDecoder(), []
    for a, b in zip(cuts, cuts[1:], strict=False):
        got += dec.feed(stream[a:b])
    assert len(got) == len(items) and dec.buffered == 0
    for g, w in zip(got, items, strict=True):
        _check(g, w)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(clouds, min_size=1, max_size=3), st.data())
def test_round_trip_through_a_real_socket(items, data):
    frames = [encode_cloud(**c) for c in items]
    stream = b"".join(frames)
    cuts = _cuts(len(stream), data)  # every draw before the sockets: nothing can leave them open
    recv_size = data.draw(st.sampled_from([1, 7, 104, 4096, 65536]))
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)

    def send() -> None:
        conn, _ = srv.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with conn:
            for a, b in zip(cuts, cuts[1:], strict=False):
                conn.sendall(stream[a:b])

    t = threading.Thread(target=send)
    t.start()
    dec, got = CloudDecoder(), []
    try:
        with socket.create_connection(srv.getsockname(), timeout=5) as c:
            while chunk := c.recv(recv_size):
                got += dec.feed(chunk)
    finally:
        t.join(5)
        srv.close()
    assert len(got) == len(items)
    for g, w in zip(got, items, strict=True):
        _check(g, w)


def _frame(**kw) -> bytes:
    base = dict(seq=1, t_start_ns=0, t_end_ns=0, pos=(0, 0, 0), quat=(1, 0, 0, 0), width=2, height=2,
                points=np.zeros((3, 3), np.float32))
    return encode_cloud(**{**base, **kw})


@pytest.mark.parametrize("offset,value,what", [(0, b"XPCL", "magic"), (4, struct.pack("<H", 2), "version"),
                                               (6, struct.pack("<H", 50), "header_size"),
                                               (12, struct.pack("<I", 5), "points"),
                                               (104, b"\x01", "CRC")])
def test_broken_frames_are_refused_and_the_decoder_stays_dead(offset, value, what):
    f = bytearray(_frame())
    f[offset : offset + len(value)] = value
    dec = CloudDecoder()
    with pytest.raises(CloudFormatError, match=what if what != "points" else "grid"):
        dec.feed(bytes(f))
    with pytest.raises(CloudFormatError):
        dec.feed(_frame())
    with pytest.raises(CloudFormatError) as e:  # clouds completed before the break are kept
        CloudDecoder().feed(_frame(seq=4) + bytes(f))
    assert [c.seq for c in e.value.clouds] == [4]


def test_a_longer_header_is_skipped():
    """A later version-1 header may grow: the decoder skips what it does not know."""
    f = bytearray(_frame())
    pts = f[104:]
    f = f[:104] + b"\xee" * 8 + pts
    f[6:8] = struct.pack("<H", 112)
    f[100:104] = struct.pack("<I", zlib.crc32(bytes(pts)))
    (c,) = CloudDecoder().feed(bytes(f))
    assert len(c) == 3 and c.seq == 1
