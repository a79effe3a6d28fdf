"""Framers and lanes: message boundaries survive any chunking; lanes keep TCP's order."""

from __future__ import annotations

import struct

from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.emulator.faults import framing as fr
from urhil.emulator.faults.pipes import Drop, Lane, Latency, Slice, Stats


def rtde_msg(payload: bytes, t: int) -> bytes:
    return struct.pack(">HB", 3 + len(payload), t) + payload


def primary_msg(payload: bytes, t: int) -> bytes:
    return struct.pack(">iB", 5 + len(payload), t) + payload


payloads = st.lists(st.tuples(st.binary(max_size=60), st.integers(0, 255)), min_size=1, max_size=20)


def chop(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in zip(points, points[1:], strict=False)]


@settings(max_examples=200)
@given(payloads, st.lists(st.integers(0, 10_000), max_size=30), st.sampled_from(["rtde", "primary"]))
def test_split_returns_exactly_the_messages_under_any_chunking(msgs, cuts, kind):
    make = rtde_msg if kind == "rtde" else primary_msg
    wire = [make(p, t) for p, t in msgs]
    f = fr.rtde() if kind == "rtde" else fr.primary()
    out = [m for chunk in chop(b"".join(wire), cuts) for m in f.split(chunk)]
    assert out == wire
    assert f.at_boundary()
    assert [f.kind(m) for m in out] == [(chr(t) if kind == "rtde" else t) for _, t in msgs]


@settings(max_examples=200)
@given(payloads, st.lists(st.integers(0, 10_000), max_size=30), st.integers(0, 30))
def test_a_lane_woken_mid_stream_starts_on_a_boundary(msgs, cuts, wake):
    wire = [rtde_msg(p, t) for p, t in msgs]
    chunks = chop(b"".join(wire), cuts)
    f = fr.rtde()
    wake = min(wake, len(chunks))
    for c in chunks[:wake]:
        f.track(c)
    out = [m for c in chunks[wake:] for m in f.split(c)]
    seen = b"".join(chunks[:wake])
    rest = b"".join(out)
    assert seen + rest == b"".join(wire)  # nothing lost, nothing doubled
    # Past the fragment that finishes the message in flight, every piece is one whole message.
    starts = {sum(map(len, wire[:i])) for i in range(len(wire))}
    pos = len(seen)
    for m in out:
        if pos in starts:
            assert m in wire
        pos += len(m)


@settings(max_examples=300)
@given(st.binary(max_size=400), st.lists(st.integers(0, 1000), max_size=10),
       st.sampled_from(["rtde", "primary", "realtime", "line", "fixed:8", "raw"]))
def test_random_bytes_never_crash_and_nothing_is_invented(data, cuts, kind):
    f = {"rtde": fr.rtde, "primary": fr.primary, "realtime": fr.realtime}.get(kind, lambda: fr.parse_framing(kind))()
    out = b"".join(m for c in chop(data, cuts) for m in f.split(c))
    assert data.startswith(out)


@given(st.lists(st.binary(min_size=0, max_size=30).map(lambda b: b.replace(b"\n", b"") + b"\n"), max_size=20),
       st.lists(st.integers(0, 1000), max_size=20))
def test_lines_and_fixed(lines, cuts):
    f = fr.Lines()
    data = b"".join(lines)
    assert [m for c in chop(data, cuts) for m in f.split(c)] == lines
    g = fr.Fixed(32)
    blob = bytes(range(256)) * 2
    assert b"".join(m for c in chop(blob, cuts) for m in g.split(c)) == blob
    assert all(len(m) == 32 for m in fr.Fixed(32).split(blob))


class _Clock:
    now_ns = 0


@settings(max_examples=100)
@given(st.lists(st.binary(min_size=1, max_size=40), min_size=1, max_size=40), st.integers(0, 2**32),
       st.booleans(), st.booleans())
def test_a_lane_is_a_fifo_whatever_its_effects(msgs, seed, slicing, dropping):
    import random

    msgs = [bytes([i]) + m for i, m in enumerate(msgs)]
    clock = _Clock()
    lane = Lane(clock, fr.Framer(), track=False)
    stats = Stats()
    lane.attach(Latency("a", stats, None, 3_000_000, 2_500_000, "normal", random.Random(seed)))
    if slicing:
        lane.attach(Slice("b", stats, None, 3, 2, 500_000, random.Random(seed + 1)))
    if dropping:
        lane.attach(Drop("c", stats, None, {"model": "bernoulli", "p": 0.3}, random.Random(seed + 2)))
    out = b""
    for m in msgs:
        out += lane.push(m)
        clock.now_ns += 1_000_000
        while piece := lane.release():
            out += piece
    lane.detach("a")
    lane.detach("b")
    lane.detach("c")
    while piece := lane.release():
        out += piece
    # Each message starts with its own index: the output must be the kept ones, whole, in order.
    pos = kept = 0
    for m in msgs:
        if pos < len(out) and out[pos] == m[0]:
            assert out[pos:pos + len(m)] == m
            pos += len(m)
            kept += 1
    assert pos == len(out)
    assert kept == len(msgs) - stats.dropped
    if not dropping:
        assert out == b"".join(msgs)
    assert lane.idle and not lane.queue
