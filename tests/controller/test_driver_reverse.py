"""Reverse-socket wire format, link state machine, the PC-side servers against a fake robot program
(plain sockets here), and the rendered robot program."""

from __future__ import annotations

import socket
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.controller.driver.reverse import ReverseError, ReversePorts, ReverseServer
from urhil.controller.driver.reverse_codec import (
    CHANNELS,
    ArmLink,
    Int32Reader,
    LinkState,
    Mode,
    ProgramRequests,
    ScriptCommand,
    TrajectoryResult,
    encode_command,
    encode_point,
    encode_script_command,
    encode_trajectory_start,
)
from urhil.controller.driver.robot_program import ProgramConfig, render
from urhil.emulator.process import free_ports

from tests.integration.wait import until

joint = st.floats(min_value=-2000.0, max_value=2000.0, allow_nan=False)
six = st.lists(joint, min_size=6, max_size=6)


def ints(data: bytes) -> list[int]:
    assert len(data) % 4 == 0
    return [int.from_bytes(data[i:i + 4], "big", signed=True) for i in range(0, len(data), 4)]


# ----------------------------------------------------------------------------------------- wire format


@given(st.sampled_from(list(Mode)), st.integers(0, 2**31 - 1), six)
def test_command_messages(mode, timeout, q) -> None:
    data = encode_command(mode, timeout, q)
    assert len(data) == 32
    w = ints(data)
    assert w[:2] == [int(mode), timeout]
    assert all(abs(v / 1e6 - x) <= 0.5e-6 for v, x in zip(w[2:], q, strict=True))
    assert ints(encode_command(Mode.NOOP, 5)) == [0, 5, 0, 0, 0, 0, 0, 0]


@given(st.integers(1, 2**29), st.floats(min_value=1e-6, max_value=2000.0), six, six)
def test_trajectory_points_and_start(tid, t, q, qd) -> None:
    w = ints(encode_point(tid, t, q, qd))
    assert len(w) == 14 and w[0] == tid and abs(w[1] / 1e6 - t) <= 0.5e-6
    assert all(abs(a / 1e6 - b) <= 0.5e-6 for a, b in zip(w[2:], q + qd, strict=True))
    assert ints(encode_trajectory_start(200, tid, 7, 99)) == [4, 200, tid, 7, 99, 0, 0, 0]


@given(st.sampled_from(list(ScriptCommand)), st.integers(1, 2**31 - 1), st.lists(joint, max_size=6))
def test_script_commands(code, seq, args) -> None:
    w = ints(encode_script_command(code, seq, args))
    assert len(w) == 8 and w[:2] == [int(code), seq]
    assert w[2:2 + len(args)] == [round(a * 1e6) for a in args] and w[2 + len(args):] == [0] * (6 - len(args))


def test_out_of_range_values_are_refused() -> None:
    with pytest.raises(ValueError):
        encode_command(Mode.SERVOJ, 10, [3000.0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError):
        encode_command(Mode.SERVOJ, 10, [0.0] * 5)
    with pytest.raises(ValueError):
        encode_command(Mode.IDLE, -1)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1)), max_size=20),
       st.lists(st.integers(0, 400), max_size=10))
def test_int32_reader_reframes_any_segmentation(pairs, cuts) -> None:
    data = b"".join(struct.pack(">ii", a, b) for a, b in pairs)
    r = Int32Reader(2)
    got, last = [], 0
    for c in sorted({c % (len(data) + 1) for c in cuts}) + [len(data)]:
        got += r.feed(data[last:c])
        last = c
    assert got == pairs


def test_program_requests() -> None:
    p = ProgramRequests()
    assert p.feed(b"request_pro") == 0 and p.feed(b"gram\nhello\nrequest_program\n") == 2


# ----------------------------------------------------------------------------------------- link state


@settings(max_examples=300)
@given(st.lists(st.tuples(st.sampled_from(["connect", "disconnect"]), st.sampled_from(CHANNELS)), max_size=30))
def test_link_state_follows_the_connected_set(events) -> None:
    link = ArmLink()
    live: set[str] = set()
    gens = 0
    prev = link.state
    for what, ch in events:
        if what == "connect":
            closed = link.on_connect(ch)
            if closed:
                assert set(closed) == live
                live.clear()
            live.add(ch)
        else:
            closed = link.on_disconnect(ch)
            live.discard(ch)
            for other in closed:  # the IO layer closes the rest
                link.on_disconnect(other)
                live.discard(other)
            assert not (closed and link.state is not LinkState.WAITING)
        assert link.connected == live
        want = (LinkState.WAITING if not live else LinkState.LINKED if live == set(CHANNELS) else None)
        if want is not None:
            assert link.state is want
        else:
            assert link.state in (LinkState.PARTIAL, LinkState.BROKEN)
        gens += link.state is LinkState.LINKED and prev is not LinkState.LINKED
        prev = link.state
        assert link.generation == gens


# ----------------------------------------------------------------------------------- server, fake robot




class FakeRobot:
    """Connects like urhil_control.script does (script, trajectory, command) and reads raw ints."""

    def __init__(self, ports: ReversePorts) -> None:
        self.script = socket.create_connection(("127.0.0.1", ports.script), 2)
        self.traj = socket.create_connection(("127.0.0.1", ports.trajectory), 2)
        self.cmd = socket.create_connection(("127.0.0.1", ports.command), 2)
        for s in (self.script, self.traj, self.cmd):
            s.settimeout(30.0)

    @staticmethod
    def read(sock: socket.socket, n: int) -> list[int]:
        buf = b""
        while len(buf) < 4 * n:
            chunk = sock.recv(4 * n - len(buf))
            if not chunk:
                raise ConnectionError("closed")
            buf += chunk
        return ints(buf)

    def close(self) -> None:
        for s in (self.script, self.traj, self.cmd):
            s.close()


@pytest.fixture
def server():
    p = free_ports(4)
    srv = ReverseServer(ReversePorts(*p), keepalive_period=0.05, idle_timeout_ms=500,
                        program="def urhil_control():\nend").start()
    yield srv
    srv.close()


def test_server_link_keepalive_servo_trajectory_script(server: ReverseServer) -> None:
    robot = FakeRobot(server.ports)
    server.wait_linked(30.0)
    assert FakeRobot.read(robot.cmd, 8) == [0, 500, 0, 0, 0, 0, 0, 0]  # keepalive at once
    assert FakeRobot.read(robot.cmd, 8)[0] == 0  # and again (every keepalive_period: a timing, not asserted)
    server.servo([0.1, -0.2, 0.3, 0, 0, 1.5], timeout_ms=40)
    while (m := FakeRobot.read(robot.cmd, 8))[0] == 0:
        pass
    assert m == [2, 40, 100000, -200000, 300000, 0, 0, 1500000]
    # no keepalive while streaming: the robot must be left to time out
    robot.cmd.settimeout(0.3)
    with pytest.raises(TimeoutError):
        robot.cmd.recv(32)
    robot.cmd.settimeout(30.0)
    tid = server.start_trajectory([(0.5, [0.0] * 6, [0.0] * 6), (1.0, [0.1] * 6, [0.0] * 6)], start_token=77)
    assert FakeRobot.read(robot.cmd, 8) == [4, 500, tid, 2, 77, 0, 0, 0]
    pts = FakeRobot.read(robot.traj, 28)
    assert pts[0] == tid and pts[1] == 500000 and pts[14] == tid and pts[15] == 1000000 and pts[16] == 100000
    assert server.trajectory_result(tid) is None
    robot.traj.sendall(struct.pack(">i", tid)[:2])  # results may come in pieces
    time.sleep(0.05)  # the stimulus: the server reads the first piece on its own
    robot.traj.sendall(struct.pack(">i", tid)[2:] + struct.pack(">i", 1))
    assert server.wait_trajectory(tid, 30.0) is TrajectoryResult.CANCELED
    assert FakeRobot.read(robot.cmd, 8)[0] == 0  # keepalive again while a trajectory is commanded

    def ack(value_sign: int) -> None:
        cmd = FakeRobot.read(robot.script, 8)
        robot.script.sendall(struct.pack(">i", value_sign * cmd[1]))
        acks.append(cmd)

    import threading

    acks: list[list[int]] = []
    th = threading.Thread(target=ack, args=(1,))
    th.start()
    server.set_payload(2.5, [0.0, 0.0, 0.1])
    th.join()
    assert acks[0][0] == 1 and acks[0][2:6] == [2500000, 0, 0, 100000]
    th = threading.Thread(target=ack, args=(-1,))
    th.start()
    with pytest.raises(ReverseError, match="does not know"):
        server.script(99)
    th.join()
    robot.close()


def test_dropped_channel_closes_the_others_and_a_new_program_relinks(server: ReverseServer) -> None:
    links: list[tuple[bool, int]] = []
    server.on_link = lambda linked, gen: links.append((linked, gen))
    robot = FakeRobot(server.ports)
    g1 = server.wait_linked(30.0)
    robot.script.close()
    server.wait_unlinked(30.0)
    # the PC closed the other channels, so a robot program blocked in a read sees it at once
    robot.cmd.settimeout(30.0)
    while robot.cmd.recv(4096):
        pass
    with pytest.raises(ReverseError):
        server.servo([0.0] * 6)
    robot.close()
    robot2 = FakeRobot(server.ports)
    g2 = server.wait_linked(30.0, after_generation=g1)
    until(lambda: len(links) >= 3, 30, "the third link event")  # on_link runs on the IO thread, just after
    assert g2 == g1 + 1 and links == [(True, g1), (False, g1), (True, g2)]
    assert server.mode is Mode.IDLE
    # a third program connecting while the second is still connected replaces it
    robot3 = FakeRobot(server.ports)
    assert server.wait_linked(30.0, after_generation=g2) == g2 + 1
    robot2.cmd.settimeout(30.0)
    while robot2.cmd.recv(4096):  # the server closes the old program's sockets (else: timeout)
        pass
    server.stop_program()
    while (m := FakeRobot.read(robot3.cmd, 8))[0] == 0:
        pass
    assert m[0] == -1
    robot2.close()
    robot3.close()


def test_program_port_serves_the_program(server: ReverseServer) -> None:
    with socket.create_connection(("127.0.0.1", server.ports.program), 2) as s:
        s.sendall(b"request_program\n")
        s.settimeout(30.0)
        buf = b""
        while not buf.endswith(b"end\n"):
            buf += s.recv(4096)
    assert buf == b"def urhil_control():\nend\n" and server.program_requests == 1


def test_ports_per_arm() -> None:
    assert ReversePorts.for_arm(0) == ReversePorts(50001, 50002, 50003, 50004)
    assert ReversePorts.for_arm(1) == ReversePorts(50005, 50006, 50007, 50008)


# ------------------------------------------------------------------------------------- robot program


def test_program_renders_and_parses() -> None:
    from urhil.emulator.urscript.parser import parse  # tests may use the emulator; the driver never does

    for e_series in (True, False):
        cfg = ProgramConfig(pc_host="198.51.100.5", command_port=50005, trajectory_port=50006, script_port=50007,
                            servo_lookahead=0.1, servo_gain=300, e_series=e_series)
        text = render(cfg)
        assert "{{" not in text and "}}" not in text
        assert text.startswith("def urhil_control():\n") and text.rstrip().endswith("end")
        assert 'PC_HOST = "198.51.100.5"' in text and "SERVO_LOOKAHEAD = 0.1\n" in text and "SERVO_GAIN = 300\n" in text
        assert 'connect(50007, "urhil_script") and connect(50006, "urhil_traj") and connect(50005, "urhil_cmd")' in text
        assert ("zero_ftsensor()" in text) is e_series
        parse(text)
    for bad in (ProgramConfig(name="1x"), ProgramConfig(pc_host='a"b'), ProgramConfig(command_port=0),
                ProgramConfig(start_register=48)):
        with pytest.raises(ValueError):
            render(bad)


def test_program_uses_only_the_allowed_builtins() -> None:
    import re

    allowed = {"socket_open", "socket_close", "socket_read_binary_integer", "socket_send_int", "servoj", "speedj",
               "stopj", "movej", "textmsg", "get_actual_joint_positions", "get_target_joint_positions",
               "get_steptime", "sync", "sleep", "read_input_integer_register", "write_output_integer_register",
               "set_payload", "set_tcp", "zero_ftsensor", "set_tool_voltage", "set_gravity"}
    text = render()
    body = re.sub(r"#.*", "", re.sub(r'"[^"]*"', '""', text))
    own = set(re.findall(r"(?:def|thread)\s+(\w+)\(", body))
    calls = set(re.findall(r"\b([a-z_][a-z0-9_]*)\(", body)) - own - {"if", "while", "elif", "and", "or", "not", "p"}
    assert calls <= allowed, calls - allowed
