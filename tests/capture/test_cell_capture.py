"""The capture of an in-process cell on the virtual clock: UR ports and program sockets, the ring
and its pinned starts, taps added to open connections, the off path, the written pcap's headers."""

from __future__ import annotations

import shutil
import socket
import struct
import subprocess
import threading
import time

import pytest
from urhil.emulator.capture.decode import decode_file
from urhil.emulator.capture.pcap import write_capture
from urhil.emulator.capture.recorder import ArmLog

from tests.faults.wire import endpoint as wire_endpoint
from tests.faults.wire import make_cell
from tests.integration.wait import until

scapy_all = pytest.importorskip("scapy.all")


def _spin(cell, cycles: int) -> None:
    for _ in range(cycles):
        cell.cycle()
        time.sleep(0.0003)


def _drain(sock: socket.socket) -> bytes:
    out = b""
    while True:
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return out
        if not data:
            return out
        out += data


def _connect(cell, channel: str) -> socket.socket:
    s = socket.create_connection(wire_endpoint(cell, "arm0", channel), timeout=2)
    s.setblocking(False)
    return s


def test_capture_off_puts_no_tap_anywhere():
    cell = make_cell(arms=1)
    try:
        d = _connect(cell, "dashboard")
        _spin(cell, 20)
        assert cell.reactor.tap_factory is None
        assert all(c.tap is None for c in cell.reactor.connections)
        assert cell.arms["arm0"].script_host.sockets.tap_for is None
        assert "_capture" not in cell.__dict__  # not even created
        d.close()
    finally:
        cell.reactor.close()


def test_dashboard_and_primary_of_a_virtual_cell_decode_with_controller_time(tmp_path):
    cell = make_cell(arms=1)
    try:
        cell.capture.start()
        d = _connect(cell, "dashboard")
        p = _connect(cell, "primary")
        _spin(cell, 30)
        d.sendall(b"robotmode\n")
        p.sendall(b'def cap_t():\n  textmsg("x")\nend\n')
        _spin(cell, 120)
        got = _drain(p)
        assert b"PROGRAM_XXX_STARTED" in got
        d.close()
        _spin(cell, 5)
        files = cell.capture.dump(tmp_path)
    finally:
        cell.reactor.close()
    r = decode_file(files["arm0"])
    dash = [m for m in r.messages if m.channel == "dashboard"]
    assert [m.type for m in dash] == ["greeting", "command", "reply"]
    prim = [m for m in r.messages if m.channel == "primary"]
    started = [m for m in prim if m.type == "robot_message.key"
               and m.summary["title"] == "PROGRAM_XXX_STARTED"]
    assert started and started[0].summary["text"] == "cap_t"
    # controller time from the sidecar: on the 2 ms grid, above the 60 s boot uptime
    assert all(m.ctrl is not None and m.ctrl >= 60.0 for m in r.messages)
    k = started[0].ctrl / 0.002
    assert abs(k - round(k)) < 1e-6
    # the pcap itself: a handshake per stream, FINs for the closed dashboard
    pk = scapy_all.rdpcap(str(files["arm0"]))
    flags = [(p[scapy_all.TCP].sport, str(p[scapy_all.TCP].flags)) for p in pk]
    assert flags.count((29999, "SA")) == 1 and (29999, "FA") in flags


def _ones_complement(data: bytes) -> int:
    if len(data) % 2:
        data += b"\0"
    total = sum(int.from_bytes(data[i:i + 2], "big") for i in range(0, len(data), 2))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    return total


def test_checksums_and_lengths_are_valid(tmp_path):
    log = ArmLog("a", lambda: 60.0)
    tap = log.open("dashboard", ("127.0.5.2", 29999), ("127.0.0.1", 40000), True)
    tap.sent(b"Connected: Universal Robots Dashboard Server\n")
    tap.received(b"x" * 70001)  # more than one IPv4 packet holds
    tap.fin(1)
    path = write_capture(log.snapshot(), tmp_path / "c.pcap")
    pkts = scapy_all.rdpcap(str(path))
    for p in pkts:
        ip = p[scapy_all.IP]
        assert ip.len <= 65535 and ip.len == len(bytes(ip))
        raw_ip = bytes(ip)
        assert _ones_complement(raw_ip[:20]) == 0xFFFF  # a valid header sums to all ones
        pseudo = raw_ip[12:20] + struct.pack(">BBH", 0, 6, len(raw_ip) - 20)
        assert _ones_complement(pseudo + raw_ip[20:]) == 0xFFFF
    big = [p for p in pkts if len(p[scapy_all.TCP].payload) > 1000]
    assert sum(len(p[scapy_all.TCP].payload) for p in big) == 70001 and len(big) == 2
    # sequence numbers: the second piece starts where the first ended
    assert big[1][scapy_all.TCP].seq - big[0][scapy_all.TCP].seq == len(big[0][scapy_all.TCP].payload)


def test_a_program_socket_is_captured_with_the_arm_as_the_client(tmp_path):
    cell = make_cell(arms=1)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    got: list[bytes] = []
    sent = threading.Event()

    def serve() -> None:
        c, _ = srv.accept()
        c.sendall(struct.pack(">8i", 1000, 1, 2, 3, 4, 5, 6, 0))  # urcl reverse: IDLE
        sent.set()
        c.settimeout(30)
        try:
            while data := c.recv(64):
                got.append(data)
        except OSError:
            pass
        c.close()

    threading.Thread(target=serve, daemon=True).start()
    try:
        cell.capture.start()
        prog = (f'def rev():\n  socket_open("127.0.0.1", {port}, "reverse_socket")\n'
                '  m = socket_read_binary_integer(8, "reverse_socket", 1.0)\n'
                '  socket_send_int(m[1], "reverse_socket")\n  socket_close("reverse_socket")\nend\n')
        cell.arms["arm0"].run_program("rev", prog)
        def waiting_for_the_pc() -> bool:  # the program's socket is open, the PC has not sent yet
            return "reverse_socket" in cell.arms["arm0"].script_host.sockets.socks and not sent.is_set()

        # The program connects, then waits 1 s of controller time for the PC's command: the cell's
        # clock stands still until the PC's thread has sent it, however late that thread runs.
        for _ in range(400):
            if waiting_for_the_pc():
                until(sent.is_set, 60, "the PC's command sent")
            _spin(cell, 1)
            if got:
                break
        until(lambda: got, 60, "the arm's answer at the PC")
        _spin(cell, 20)
        files = cell.capture.dump(tmp_path)
    finally:
        srv.close()
        cell.reactor.close()
    assert got == [struct.pack(">i", 1000)]
    r = decode_file(files["arm0"])
    rev = [m for m in r.messages if m.channel == "urcl.reverse"]
    assert len(rev) == 2
    cmd = next(m for m in rev if m.to_robot)
    assert cmd.summary["mode"] == "IDLE" and cmd.summary["read_timeout_ms"] == 1000
    assert cmd.src == f"127.0.0.1:{port}"  # from the PC's server port to the arm
    back = next(m for m in rev if not m.to_robot)
    assert back.raw == struct.pack(">i", 1000)
    pk = scapy_all.rdpcap(str(files["arm0"]))
    syn = [p for p in pk if str(p[scapy_all.TCP].flags) == "S"]
    assert syn and syn[0][scapy_all.TCP].dport == port  # the arm connected out


def test_a_capture_started_on_open_connections_shows_them_mid_stream(tmp_path):
    cell = make_cell(arms=1)
    try:
        d = _connect(cell, "dashboard")
        _spin(cell, 20)
        d.sendall(b"robotmode\n")
        _spin(cell, 20)
        cell.capture.start()
        d.sendall(b"safetymode\n")
        _spin(cell, 20)
        files = cell.capture.dump(tmp_path)
        d.close()
    finally:
        cell.reactor.close()
    pk = scapy_all.rdpcap(str(files["arm0"]))
    assert not any("S" in str(p[scapy_all.TCP].flags) for p in pk)  # no handshake was seen
    first = next(p for p in pk if p[scapy_all.TCP].dport == 29999)
    # the stream is numbered from its real start: "Connected..." and "robotmode\n" came before
    r = decode_file(files["arm0"])
    dash = [(m.type, m.summary["line"]) for m in r.messages if m.channel == "dashboard"]
    assert ("command", "safetymode") in dash and ("command", "robotmode") not in dash
    assert first[scapy_all.TCP].seq  # a real sequence number, not zero-based


def test_the_ring_drops_the_oldest_but_keeps_the_rtde_setup(tmp_path):
    cell = make_cell(arms=1)
    try:
        cell.capture.start(limit_bytes=40_000, pin_bytes=4096)
        s = _connect(cell, "rtde")

        def req(kind: str, payload: bytes) -> None:
            s.sendall(struct.pack(">HB", 3 + len(payload), ord(kind)) + payload)
            _spin(cell, 3)

        req("V", struct.pack(">H", 2))
        req("O", struct.pack(">d", 500.0) + b"timestamp,actual_q")
        req("S", b"")
        for _ in range(10):
            _spin(cell, 50)
            _drain(s)
        stats = cell.capture.stats()["arm0"]
        files = cell.capture.dump(tmp_path)
        s.close()
    finally:
        cell.reactor.close()
    assert stats["dropped"] > 0 and stats["bytes"] <= 40_000
    r = decode_file(files["arm0"])
    rtde = [m for m in r.messages if m.channel == "rtde"]
    assert rtde[0].type.startswith("V")  # the pinned start
    data = [m for m in rtde if m.type.startswith("U")]
    assert data[-1].summary.get("timestamp", 0) > 60.5 and not data[-1].note
    late = [m for m in data if m.summary.get("timestamp", 0) > 60.5]
    assert late and sum(1 for m in data if m.gap) == 1  # the one hole the ring left


def _skip_without_tshark() -> None:
    if shutil.which("tshark") is None:
        pytest.skip("tshark is not installed")


def test_tshark_follows_a_synthesised_stream_byte_for_byte(tmp_path):
    _skip_without_tshark()
    log = ArmLog("a", lambda: 60.0)
    tap = log.open("dashboard", ("127.0.5.2", 29999), ("127.0.0.1", 40000), True)
    sent = b"Connected: Universal Robots Dashboard Server\n"
    tap.sent(sent)
    for i in range(50):
        tap.received(f"cmd{i}\n".encode())
        tap.sent(f"reply {i}\n".encode())
    tap.fin(0)
    tap.fin(1)
    path = write_capture(log.snapshot(), tmp_path / "t.pcap")
    r = subprocess.run(["tshark", "-r", str(path), "-q", "-z", "follow,tcp,ascii,0"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    text = r.stdout
    assert "Connected: Universal Robots Dashboard Server" in text
    assert text.index("cmd0") < text.index("reply 0") < text.index("cmd49") < text.index("reply 49")
    expert = subprocess.run(["tshark", "-r", str(path), "-Y", "tcp.analysis.flags && !tcp.analysis.window_update"],
                            capture_output=True, text=True, timeout=60)
    assert expert.stdout.strip() == ""


def test_controller_timebase_stamps_frames_with_controller_time(tmp_path):
    ctrl = iter([60.0, 60.002, 60.004, 60.006])
    log = ArmLog("a", lambda: next(ctrl), wall=lambda: 1_700_000_000.0)
    tap = log.open("dashboard", ("127.0.5.2", 29999), ("127.0.0.1", 40000), True)
    tap.sent(b"Connected: Universal Robots Dashboard Server\n")
    tap.received(b"robotmode\n")
    tap.sent(b"Robotmode: RUNNING\n")
    path = write_capture(log.snapshot(), tmp_path / "c.pcap", timebase="controller")
    times = [float(p.time) for p in scapy_all.rdpcap(str(path))]
    assert times[:3] == [60.0, 60.0, 60.0]  # the handshake at the open
    assert times[3:] == pytest.approx([60.002, 60.004, 60.006], abs=1e-9)
    with pytest.raises(ValueError):
        write_capture(log.snapshot(), tmp_path / "x.pcap", timebase="gps")
