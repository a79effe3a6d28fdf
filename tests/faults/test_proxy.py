"""The fault proxy in process, in front of an emulated arm (all loopback, no ur_rtde here)."""

from __future__ import annotations

import socket
import struct

import pytest
from urhil.emulator import config
from urhil.emulator.cell import Cell
from urhil.emulator.faults.proxy import FaultProxy, ScriptRewriter

from tests.faults.wire import fresh_host
from tests.integration.raw_wire import RawRTDE
from tests.integration.rtde_probe import RTDEProbe
from tests.integration.wait import until


@pytest.fixture
def setup():
    cell = Cell(config.build(model="ur10e", arms=1, clock="realtime", boot="running", host=fresh_host(),
                             control_port=None))
    cell.start()
    upstream = cell.endpoints()["arm0"]["rtde"].split(":")[0]
    proxy = FaultProxy(upstream, listen=fresh_host())
    proxy.start()
    yield cell, proxy
    proxy.stop()
    cell.stop()


def test_relays_rtde_and_dashboard_and_drops_whole_packages(setup):
    cell, proxy = setup
    p = RTDEProbe(proxy.listen_host)
    p.setup(["timestamp"], 500.0)
    p.start()
    ts = [p.next_data()[1] for _ in range(100)]
    d = [round((b - a) / 0.002) for a, b in zip(ts, ts[1:], strict=False)]
    assert set(d) == {1}
    proxy.faults.add({"kind": "slice", "channel": "rtde", "size": 5, "variation": 4, "seed": 1})
    proxy.faults.add({"kind": "drop", "channel": "rtde", "direction": "from_arm", "types": ["U"],
                      "model": "periodic", "every": 4, "burst": 1})
    # Packages relayed before the faults may still be in the socket: read on to the first hole,
    # then 100 more, every one whole (the slicing left the framing intact), holes one package wide.
    last = ts[-1]
    for _ in range(20000):
        t = p.next_data()[1]
        step, last = round((t - last) / 0.002), t
        if step == 2:
            break
        assert step == 1
    else:
        raise AssertionError("no package dropped")
    ts = [last] + [p.next_data()[1] for _ in range(100)]
    d = [round((b - a) / 0.002) for a, b in zip(ts, ts[1:], strict=False)]
    assert 2 in d and set(d) <= {1, 2}  # whole packages lost, the framing intact
    p.close()
    s = socket.create_connection((proxy.listen_host, 29999), timeout=30)
    f = s.makefile("rb")
    assert f.readline().startswith(b"Connected: Universal Robots Dashboard Server")
    s.sendall(b"robotmode\n")
    assert f.readline() == b"Robotmode: RUNNING\n"
    proxy.faults.add({"kind": "disconnect", "channel": "dashboard", "mode": "rst"})
    s.settimeout(30)

    def reset() -> bool:  # a reply while the proxy has not cut yet, then the reset (not a FIN)
        s.sendall(b"robotmode\n")
        assert s.recv(100), "closed with a FIN"
        return False
    with pytest.raises(ConnectionResetError):
        until(reset, 60, "the reset of the dashboard connection")
    log = proxy.faults.get_log()
    assert [e["kind"] for e in log if e["event"] == "inject"] == ["slice", "drop", "disconnect"]


def test_refuse_and_controller_kinds(setup):
    _, proxy = setup
    fid = proxy.faults.add({"kind": "refuse", "channel": "dashboard"})
    with pytest.raises(ConnectionRefusedError):
        socket.create_connection((proxy.listen_host, 29999), timeout=30)
    proxy.faults.clear(fid)
    socket.create_connection((proxy.listen_host, 29999), timeout=2).close()
    with pytest.raises(ValueError, match="not available through the proxy"):
        proxy.faults.add({"kind": "protective_stop"})


def test_a_program_socket_goes_through_the_proxy_to_the_pc(setup):
    cell, proxy = setup
    got: list[str] = []
    arm = cell.arms["arm0"]
    orig = arm.run_program
    arm.run_program = lambda name, text, kind="def": (got.append(text), orig(name, text, kind))
    pc = socket.socket()
    pc.bind(("127.0.0.1", 0))
    pc.listen(1)
    pc.settimeout(30)
    port = pc.getsockname()[1]
    script = (f'def ext():\n  socket_open("127.0.0.1", {port}, "reverse_socket")\n'
              '  socket_send_int(7, "reverse_socket")\n  sleep(2)\nend\n')
    with socket.create_connection((proxy.listen_host, 30002), timeout=2) as s:
        s.sendall(script.encode())
        conn, _ = pc.accept()  # the emulated robot's program, relayed by the proxy
    assert got == [script.replace('"127.0.0.1"', f'"{proxy.listen_host}"')]
    assert proxy.status_summary()["proxy"]["reverse"] == {"socket:reverse_socket": f"127.0.0.1:{port}"}
    conn.settimeout(30)
    assert conn.recv(4) == struct.pack(">i", 7)
    conn.close()
    pc.close()


def reverse_relay_dropping_every_other(proxy):
    """A PC-side server, the proxy relaying a robot's program socket to it, every other PC->arm
    message dropped: (pc listener, port, robot side, PC side)."""
    pc = socket.socket()
    pc.bind(("127.0.0.1", 0))
    pc.listen(1)
    port = pc.getsockname()[1]
    proxy.call(lambda: proxy.reverse("reverse_socket", "127.0.0.1", port)).result()
    robot = socket.create_connection((proxy.listen_host, port), timeout=2)
    conn, _ = pc.accept()
    proxy.faults.add({"kind": "drop", "channel": "socket:reverse_socket", "direction": "to_arm",
                      "model": "periodic", "every": 2, "burst": 1})
    return pc, port, robot, conn


def test_reverse_relay_frames_the_pcs_int32_messages(setup):
    _, proxy = setup
    pc, port, robot, conn = reverse_relay_dropping_every_other(proxy)
    msgs = [struct.pack(">8i", i, 0, 0, 0, 0, 0, 0, 1) for i in range(10)]
    for m in msgs:
        conn.sendall(m[:13])  # the PC's writes arrive in odd pieces: the proxy frames int32[8]
        conn.sendall(m[13:])
    robot.settimeout(30)
    buf = b""
    while len(buf) < 5 * 32:
        buf += robot.recv(4096)
    assert [struct.unpack_from(">i", buf, k)[0] for k in range(0, len(buf), 32)] == [1, 3, 5, 7, 9]
    robot.sendall(b"\x00\x00\x00\x01")  # robot -> PC passes through
    conn.settimeout(30)
    assert conn.recv(4) == b"\x00\x00\x00\x01"
    for s in (robot, conn, pc):
        s.close()


def test_rewriter_touches_only_socket_open():
    rw = ScriptRewriter("127.0.0.9")
    text, found = rw.feed(b'  socket_open("198.51.100.5", 50001, "reverse_socket")\n  x = "198.51.100.5"\n  soc', 0)
    assert text == b'  socket_open("127.0.0.9", 50001, "reverse_socket")\n  x = "198.51.100.5"\n'
    assert found == [("reverse_socket", "198.51.100.5", 50001)]
    text, found = rw.feed(b'ket_open("203.0.113.1",50003)\n', 0)
    assert text == b'  socket_open("127.0.0.9",50003)\n' and found == [("socket_0", "203.0.113.1", 50003)]


def test_capture_shows_the_arm_side_of_a_faulty_link(setup, tmp_path):
    """The proxy's pcap is what the arm saw: dashboard commands and replies, and of a program
    socket whose PC->arm messages the proxy drops, only the messages that reached the arm."""
    from urhil.emulator.capture.decode import decode_file

    _, proxy = setup
    proxy.capture.start()
    with socket.create_connection((proxy.listen_host, 29999), timeout=30) as s:
        f = s.makefile("rb")
        f.readline()
        for cmd in (b"robotmode\n", b"safetymode\n"):
            s.sendall(cmd)
            f.readline()
    pc, port, robot, conn = reverse_relay_dropping_every_other(proxy)
    for i in range(6):
        conn.sendall(struct.pack(">8i", i, 0, 0, 0, 0, 0, 0, 1))
    robot.settimeout(30)
    got = b""
    while len(got) < 3 * 32:
        got += robot.recv(4096)
    for x in (robot, conn, pc):
        x.close()
    until(lambda: proxy.capture.stats()["arm"]["streams"] >= 2, 60, "both streams in the proxy's capture")
    files = proxy.capture.dump(tmp_path)
    assert set(files) == {"arm"} and files["arm"].stat().st_size > 0
    r = decode_file(files["arm"])
    dash = [(m.type, m.summary.get("line")) for m in r.messages if m.channel == "dashboard"]
    assert [t for t, _ in dash] == ["greeting", "command", "reply", "command", "reply"]
    assert dash[2][1] == "Robotmode: RUNNING" and dash[4][1] == "Safetymode: NORMAL"
    # Of the program socket: exactly the bytes the arm was given (every other message dropped).
    streams = [c for c in r.connections if c["channel"].startswith("socket:") or c["server"].endswith(f":{port}")]
    assert streams, r.connections
    assert sum(c["bytes_up"] + c["bytes_down"] for c in streams) == len(got) == 96


@pytest.mark.parametrize("how", ["fin", "rst"])
def test_a_client_gone_while_its_data_is_queued_leaves_the_proxy_serving(setup, how):
    """A PC that stopped reading, then closes while the proxy still has its stream queued: the
    proxy's writes into the closed connection fail; it closes that relay and serves on."""
    _, proxy = setup
    p = RawRTDE(proxy.listen_host, rcvbuf=4096)
    p.use_protocol_2()
    assert p.setup_outputs(",".join(["actual_q", "target_q", "actual_qd", "target_qd"] * 4), 500.0)[0] == ord("O")
    p.send(b"S")  # and never read: the proxy queues what the socket does not take
    until(lambda: any(r.pc.out for r in list(proxy.relays) if r.channel == "rtde"), 60, "output queued")
    if how == "rst":
        p.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    p.close()
    until(lambda: not [r for r in list(proxy.relays) if r.channel == "rtde"], 60, "the relay closed")
    q = RTDEProbe(proxy.listen_host)
    q.setup(["timestamp"], 500.0)
    q.start()
    ts = [q.next_data()[1] for _ in range(10)]
    assert [round((b - a) / 0.002) for a, b in zip(ts, ts[1:], strict=False)] == [1] * 9
    assert proxy._thread is not None and proxy._thread.is_alive()
    q.close()
