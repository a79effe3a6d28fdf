"""Message streams -> traffic log -> pcap -> ``decode``: the same messages come back, whatever the
segmentation; and captures written by scapy itself (retransmissions, reordering, lost segments)
decode sanely."""

from __future__ import annotations

import itertools
import random
import struct
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from urhil.emulator.capture.decode import decode_file
from urhil.emulator.capture.pcap import write_capture
from urhil.emulator.capture.recorder import IN, OUT, ArmLog

from tests.capture import wire

scapy_all = pytest.importorskip("scapy.all")

ARM, PC = "127.0.5.2", "127.0.0.1"
CHANNEL_PORTS = {"rtde": 30004, "primary": 30001, "dashboard": 29999}
SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


def _log() -> ArmLog:
    clock = itertools.count()
    return ArmLog("a", lambda: 60.0, wall=lambda: 1_700_000_000 + next(clock) * 1e-4)


def _play(log: ArmLog, channel: str, port: int, msgs: list[tuple[bool, bytes]], cuts: list[int],
          arm_is_server: bool = True, peer_port: int = 40000) -> None:
    """Deliver the messages in order, each direction's run of bytes cut at ``cuts``."""
    if arm_is_server:
        tap = log.open(channel, (ARM, port), (PC, peer_port), True)
    else:
        tap = log.open(channel, (ARM, peer_port), (PC, port), False)
    runs: list[tuple[bool, bytes]] = []
    for to_robot, m in msgs:
        if runs and runs[-1][0] == to_robot:
            runs[-1] = (to_robot, runs[-1][1] + m)
        else:
            runs.append((to_robot, m))
    for to_robot, data in runs:
        for piece in wire.cut(data, cuts):
            (tap.received if to_robot else tap.sent)(piece)
    tap.fin(IN if arm_is_server else OUT)
    tap.fin(OUT if arm_is_server else IN)


def _decoded(path: Path, channel: str, **kw) -> list[tuple[bool, bytes]]:
    r = decode_file(path, **kw)
    return [(m.to_robot, m.raw) for m in r.messages if m.channel == channel]


@SETTINGS
@given(session=wire.rtde_session(), cuts=st.lists(st.integers(1, 2000), max_size=30))
def test_rtde_with_random_segmentation_decodes_to_the_same_packages_and_values(tmp_path, session, cuts):
    msgs, names, values = session
    log = _log()
    _play(log, "rtde", 30004, msgs, cuts)
    path = write_capture(log.snapshot(), tmp_path / "a.pcap")
    r = decode_file(path)
    got = [m for m in r.messages if m.channel == "rtde"]
    assert [(m.to_robot, m.raw) for m in got] == msgs
    data = [m for m in got if m.type.startswith("U")]
    assert len(data) == len(values)
    for m, row in zip(data, values, strict=True):
        assert not m.note
        for n in names:
            assert m.summary[n] == row[n]


@SETTINGS
@given(p=wire.primary_session(), dsh=wire.dashboard_session(), rev=wire.urcl_reverse_session(),
       cuts=st.lists(st.integers(1, 300), max_size=20))
def test_several_channels_interleaved_decode_back(tmp_path, p, dsh, rev, cuts):
    log = _log()
    _play(log, "primary", 30001, p, cuts, peer_port=40001)
    _play(log, "dashboard", 29999, dsh, cuts, peer_port=40002)
    _play(log, "socket:reverse_socket", 50001, rev, cuts, arm_is_server=False, peer_port=40003)
    path = write_capture(log.snapshot(), tmp_path / "a.pcap")
    assert _decoded(path, "primary") == [(t, m) for t, m in p]
    assert _decoded(path, "dashboard") == dsh
    assert _decoded(path, "urcl.reverse") == rev
    # without the sidecar the ports and the default flavour say the same
    Path(str(path) + ".json").unlink()
    assert _decoded(path, "urcl.reverse") == rev
    assert _decoded(path, "dashboard") == dsh


def _scapy_capture(path: Path, msgs: list[tuple[bool, bytes]], seed: int, port: int,
                   duplicate: float = 0.0, swap: float = 0.0, lose: set[int] | None = None,
                   syn: bool = True, isn: tuple[int, int] = (1000, 5000)) -> None:
    """An independent TCP capture written with scapy: the client is the PC."""
    ether, ip, tcp = scapy_all.Ether, scapy_all.IP, scapy_all.TCP
    rnd = random.Random(seed)
    seq = {True: isn[0], False: isn[1]}  # True: PC -> robot
    pkts = []

    def seg(up: bool, flags: str, payload: bytes = b"") -> object:
        src, dst = (PC, ARM) if up else (ARM, PC)
        sp, dp = (41000, port) if up else (port, 41000)
        return ether() / ip(src=src, dst=dst) / tcp(sport=sp, dport=dp, flags=flags,
                                                    seq=seq[up] & 0xFFFFFFFF,
                                                    ack=seq[not up] & 0xFFFFFFFF) / payload

    if syn:
        pkts.append(seg(True, "S"))
        seq[True] += 1
        pkts.append(seg(False, "SA"))
        seq[False] += 1
    n = 0
    for up, m in msgs:
        pieces = wire.cut(m, [rnd.randint(1, max(1, len(m))) for _ in range(rnd.randint(0, 3))])
        burst = []
        for piece in pieces:
            n += 1
            p = seg(up, "PA", piece)
            seq[up] += len(piece)
            if lose and n in lose:
                continue
            burst.append(p)
            if rnd.random() < duplicate:
                burst.append(p.copy())
        for i in range(len(burst) - 1):  # out of order within the message's own direction
            if rnd.random() < swap:
                burst[i], burst[i + 1] = burst[i + 1], burst[i]
        pkts += burst
    for i, p in enumerate(pkts):
        p.time = 1_700_000_000 + i * 1e-3
    scapy_all.wrpcap(str(path), pkts)


@SETTINGS
@given(session=wire.rtde_session(), seed=st.integers(0, 10**6),
       isn=st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1)))
def test_retransmissions_reordering_and_wrapping_sequence_numbers(tmp_path, session, seed, isn):
    msgs, _names, _values = session
    path = tmp_path / "s.pcap"
    _scapy_capture(path, msgs, seed, 30004, duplicate=0.3, swap=0.3, isn=isn)
    assert _decoded(path, "rtde") == msgs


def test_a_lost_segment_is_skipped_and_the_decoder_resynchronises(tmp_path):
    names = ["timestamp", "actual_q"]
    msgs = [(True, wire.rtde("V", struct.pack(">H", 2))), (False, wire.rtde("V", b"\x01")),
            (True, wire.rtde("O", struct.pack(">d", 500.0) + b"timestamp,actual_q,")),
            (False, wire.rtde("O", b"\x01DOUBLE,VECTOR6D")), (True, wire.rtde("S", b"")),
            (False, wire.rtde("S", b"\x01"))]
    data = [(False, wire.rtde("U", struct.pack(">Bd6d", 1, 60 + i * 0.002, *[i * 0.1] * 6)))
            for i in range(40)]
    # the messages are cut deterministically: segment numbers 1..6 are the setup, then one each
    path = tmp_path / "lost.pcap"
    _scapy_capture(path, msgs + data, seed=1, port=30004, lose={20})
    r = decode_file(path)
    got = [m for m in r.messages if m.channel == "rtde" and m.type.startswith("U")]
    stamps = [m.summary["timestamp"] for m in got if not m.note]
    assert 30 <= len(stamps) < 40
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))
    assert stamps[-1] == pytest.approx(60 + 39 * 0.002)
    assert names[0] in got[-1].summary


def test_a_capture_begun_mid_connection_decodes_from_the_next_boundary(tmp_path):
    lines = [(True, b"robotmode\n"), (False, b"Robotmode: RUNNING\n")] * 5
    partial = [(True, b"mode\n")] + lines  # the capture starts inside a line
    path = tmp_path / "mid.pcap"
    _scapy_capture(path, partial, seed=3, port=29999, syn=False)
    got = _decoded(path, "dashboard")
    assert got[-10:] == lines


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(port=st.sampled_from([29999, 30001, 30003, 30004, 50001, 50003, 50004, 12345]),
       blobs=st.lists(st.tuples(st.booleans(), st.binary(min_size=1, max_size=400)), max_size=12),
       seed=st.integers(0, 1000))
def test_random_bytes_on_any_port_never_crash_the_decoder(tmp_path, port, blobs, seed):
    path = tmp_path / "junk.pcap"
    _scapy_capture(path, blobs, seed, port, duplicate=0.2, swap=0.2)
    r = decode_file(path)
    for m in r.messages:
        m.line(r.t0)
        m.as_json()


def test_a_truncated_or_foreign_file_is_an_error_or_empty_not_a_crash(tmp_path):
    p = tmp_path / "x.pcap"
    p.write_bytes(b"not a capture at all")
    with pytest.raises(ValueError):
        decode_file(p)
    good = tmp_path / "g.pcap"
    _scapy_capture(good, [(False, b"Connected: x\n")] * 3, 0, 29999)
    cut = tmp_path / "c.pcap"
    cut.write_bytes(good.read_bytes()[:-7])
    decode_file(cut)


def test_urhil_program_sockets_are_told_apart_by_the_script_that_opened_them(tmp_path):
    log = _log()
    script = (b"def urhil_control():\n  socket_open(h, 50001, \"urhil_cmd\")\n"
              b"  socket_open(h, 50002, \"urhil_traj\")\nend\n")
    _play(log, "primary", 30001, [(True, script)], [], peer_port=40001)
    cmd = [(True, struct.pack(">8i", 2, 100, *[i * 1000 for i in range(6)]))]
    point = [(True, struct.pack(">14i", 7, 250000, *range(12)))] * 3
    result = [(False, struct.pack(">ii", 7, 0))]
    _play(log, "socket:urhil_cmd", 50001, cmd, [5], arm_is_server=False, peer_port=40010)
    _play(log, "socket:urhil_traj", 50002, point + result, [30, 100], arm_is_server=False,
          peer_port=40011)
    path = write_capture(log.snapshot(), tmp_path / "u.pcap")
    Path(str(path) + ".json").unlink()  # only the ports and the script tell
    r = decode_file(path)
    c = [m for m in r.messages if m.channel == "urhil.command"]
    assert len(c) == 1 and c[0].summary["mode"] == "SERVOJ" and c[0].summary["timeout_ms"] == 100
    assert c[0].summary["values"] == pytest.approx([i * 1e-3 for i in range(6)])
    t = [m for m in r.messages if m.channel == "urhil.trajectory"]
    assert [m.type for m in t] == ["trajectory_point"] * 3 + ["result"]
    assert t[0].summary["time"] == 0.25 and t[-1].summary == {"trajectory_id": 7, "result": 0}
    # forcing the other flavour reads them as ur_client_library's sockets
    r2 = decode_file(path, reverse="urcl")
    assert {m.channel for m in r2.messages} >= {"urcl.reverse", "urcl.script_sender"}
