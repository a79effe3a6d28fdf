"""The interpreter on emulated arms in an in-process cell (virtual clock): ur_rtde's real control
script driven through its register protocol, an External-Control-style socket program, errors,
secondary programs, watchdogs and pauses. The arm really moves in MuJoCo."""

from __future__ import annotations

import math
import socket
import struct

import numpy as np
import pytest
from urhil.emulator import config
from urhil.emulator.arm.enums import RuntimeState
from urhil.emulator.arm.messages import KeyMessage, RuntimeExceptionMessage, TextMessage
from urhil.emulator.arm.script import install_interpreter
from urhil.emulator.cell import Cell
from urhil.models.kinematics import fk, matrix_to_pose, pose_to_matrix

MODELS = {"3.15": "ur10", "5.15": "ur10e"}


class Rig:
    """A cell with an interpreter on every arm and a record of every robot message."""

    def __init__(self, model: str, arms: int = 1) -> None:
        self.cell = Cell(config.build(model=model, arms=arms, clock="virtual", boot="running",
                                      control_port=None))
        self.arms = list(self.cell.arms.values())
        self.interps = [install_interpreter(a) for a in self.arms]
        self.log: dict[str, list] = {a.name: [] for a in self.arms}
        for a in self.arms:
            emit = a._emit
            a._emit = lambda m, emit=emit, log=self.log[a.name]: (log.append(m), emit(m))  # type: ignore[method-assign]

    @property
    def arm(self):
        return self.arms[0]

    def texts(self, arm=None) -> list[str]:
        return [m.text for m in self.log[(arm or self.arm).name] if isinstance(m, TextMessage)]

    def errors(self, arm=None) -> list[RuntimeExceptionMessage]:
        return [m for m in self.log[(arm or self.arm).name] if isinstance(m, RuntimeExceptionMessage)]

    def until(self, pred, limit: int, what: str) -> int:
        for n in range(limit):
            if pred():
                return n
            self.cell.run_cycles(1)
        raise AssertionError(f"{what}: not within {limit} cycles; errors {self.errors()}")


# -- ur_rtde's control script -------------------------------------------------------------------------


class RTDEControl:
    """Drives the script's register protocol as ur_rtde does (doc 4.4-4.6), writing the registers
    directly as the RTDE service would."""

    def __init__(self, rig: Rig, script: str) -> None:
        self.rig = rig
        self.regs = rig.arm.status.registers
        rig.arm.run_program("rtde_control", script)
        rig.until(lambda: self.regs.output_int[0] == 1, 50, "ready")

    def send(self, cmd: int, doubles: list[float] = (), ints: list[int] = ()) -> None:  # type: ignore[assignment]
        self.regs.input_double[:len(doubles)] = [float(x) for x in doubles]
        self.regs.input_int[1:1 + len(ints)] = list(ints)
        self.regs.input_int[0] = cmd

    def command(self, cmd: int, doubles: list[float] = (), ints: list[int] = (),  # type: ignore[assignment]
                limit: int = 5000) -> int:
        self.rig.until(lambda: self.regs.output_int[0] == 1, 500, "ready before command")
        self.send(cmd, doubles, ints)
        n = self.rig.until(lambda: self.regs.output_int[0] == 2, limit, f"command {cmd} done")
        self.regs.input_int[0] = 0
        self.rig.until(lambda: self.regs.output_int[0] == 1, 50, "ready after command")
        return n


@pytest.fixture(params=list(MODELS))
def rtde(request, rtde_scripts: dict[str, str]) -> RTDEControl:
    return RTDEControl(Rig(MODELS[request.param]), rtde_scripts[request.param])


def _q(rig: Rig) -> np.ndarray:
    return np.array(rig.arm.status.q_actual)


def _qd(rig: Rig) -> np.ndarray:
    """Measured joint speeds by finite difference over one more cycle (the CB3 model's qd_actual
    of the wrist joints reads low, see the report)."""
    q0 = _q(rig)
    rig.cell.run_cycles(1)
    return (_q(rig) - q0) / rig.arm.step_time


def test_script_starts_and_signals_ready(rtde: RTDEControl) -> None:
    rig = rtde.rig
    assert rig.arm.status.runtime_state == RuntimeState.PLAYING
    assert "RTDE Control Script Loaded (14.02.2024-12:23)" in rig.texts()
    assert not rig.errors()


def test_movej_movel_ik_and_stop_script(rtde: RTDEControl) -> None:
    rig = rtde.rig
    params = rig.arm.params
    target = [0.4, -1.3, 1.6, -1.8, -1.5, 0.3]
    n = rtde.command(1, [*target, 1.05, 1.4], [0])
    assert n * rig.arm.step_time > 0.3  # a real trapezoid, not a jump
    assert np.max(np.abs(_q(rig) - target)) < 2e-3
    assert "movej done" in rig.texts()

    # moveL 10 cm down: the TCP stays on the straight line.
    start = np.array(rig.arm.status.tcp_pose_actual)
    goal = start.copy()
    goal[2] -= 0.1
    rtde.send(3, [*goal, 0.25, 1.2], [0])
    dev = 0.0
    for _ in range(2000):
        rig.cell.run_cycles(1)
        p = np.array(rig.arm.status.tcp_pose_actual[:3])
        d = goal[:3] - start[:3]
        off = p - start[:3]
        dev = max(dev, float(np.linalg.norm(off - d * (off @ d) / (d @ d))))
        if rtde.regs.output_int[0] == 2:
            break
    rtde.regs.input_int[0] = 0
    assert np.allclose(rig.arm.status.tcp_pose_actual[:3], goal[:3], atol=2e-3)
    assert dev < 3e-3

    # getInverseKinematics of the current pose: a solution whose FK is that pose, near the joints.
    pose = list(rig.arm.status.tcp_pose_actual)
    rtde.command(46, pose)
    q = np.array(rtde.regs.output_double[:6])
    assert np.allclose(matrix_to_pose(fk(params, q))[:3], pose[:3], atol=1e-9)
    assert np.max(np.abs(q - _q(rig))) < 1e-2

    rtde.send(255)
    rig.until(lambda: not rig.arm.slot.running, 20, "stopped")
    rig.cell.run_cycles(2)
    assert rig.arm.status.runtime_state == RuntimeState.STOPPED
    assert "RTDE Control Script Terminated" in rig.texts() and not rig.errors()


def test_servoj_streaming_speedj_and_stopj(rtde: RTDEControl) -> None:
    rig = rtde.rig
    dt = rig.arm.step_time
    q0 = _q(rig)
    # servoJ: one command per cycle, a 0.2 rad sine on the base, lookahead 0.03 / gain 2000.
    lag = []
    for k in range(int(1.0 / dt)):
        q = q0.copy()
        q[0] += 0.2 * math.sin(2 * math.pi * k * dt)
        rtde.send(11, [*q, 0.5, 0.5, dt, 0.03, 2000])
        rig.cell.run_cycles(1)
        lag.append(abs(rig.arm.status.q_actual[0] - q[0]))
    assert max(lag[len(lag) // 2:]) < 0.05  # tracks the stream closely
    assert max(abs(x) for x in rig.arm.status.qd_actual) > 0.5
    rtde.regs.input_int[0] = 0
    rtde.command(16, [4.0])  # servoStop
    rig.cell.run_cycles(int(0.5 / dt))
    assert np.max(np.abs(_qd(rig))) < 1e-2

    # speedJ: the wrist turns at 0.5 rad/s, then stopJ brings it to rest.
    before = _q(rig)[5]
    rtde.send(9, [0, 0, 0, 0, 0, 0.5, 2.0, 0.0])
    rig.cell.run_cycles(int(1.0 / dt))
    assert abs(_qd(rig)[5] - 0.5) < 0.05
    assert _q(rig)[5] - before > 0.3
    rtde.regs.input_int[0] = 0
    rtde.command(15, [5.0])  # speedStop
    rig.cell.run_cycles(int(0.3 / dt))
    assert np.max(np.abs(_qd(rig))) < 1e-2
    rtde.command(34, [2.0], [0])  # stopJ (already at rest: returns at once)
    assert not rig.errors()


def test_watchdog_stops_the_script_when_inputs_stop(rtde: RTDEControl) -> None:
    rig = rtde.rig
    dt = rig.arm.step_time
    rtde.command(35, [20.0])  # 20 Hz: at most 50 ms without an input package
    for _ in range(int(0.3 / dt)):  # kicked like ur_rtde does: the package arrives every cycle
        rig.arm.on_rtde_input({"input_int_register_0": 0})
        rig.cell.run_cycles(1)
    assert rig.arm.slot.running
    n = rig.until(lambda: not rig.arm.slot.running, 100, "watchdog stop")
    assert 0.04 <= n * dt <= 0.07
    assert any("watchdog" in t for t in rig.texts())


# -- hand-written programs --------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class StreamServer:
    """A reverse-interface-like test server in the test's own thread: the test accepts the
    program's connection and writes one message (7 int32: 6 joints x 1e6, a keep-going flag)
    before each cycle it runs, so the program finds exactly one waiting per cycle, however the
    host schedules threads."""

    def __init__(self) -> None:
        self.listener = socket.socket()
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.listener.setblocking(False)
        self.port = self.listener.getsockname()[1]
        self.conn: socket.socket | None = None

    def accept(self) -> bool:
        try:
            self.conn, _ = self.listener.accept()
        except BlockingIOError:
            return False
        self.listener.close()
        return True

    def send(self, q: np.ndarray) -> None:
        assert self.conn is not None
        self.conn.sendall(struct.pack(">7i", *(round(x * 1e6) for x in q), 1))

    def peer_closed(self) -> bool:
        assert self.conn is not None
        self.conn.settimeout(30.0)
        try:
            return self.conn.recv(100) == b""
        except OSError:
            return True

    def close(self) -> None:
        for s in (self.conn, self.listener):
            if s is not None:
                s.close()


EXTERNAL_CONTROL = """def ext_control():
  steptime = get_steptime()
  global n = 0
  if not socket_open("127.0.0.1", {port}, "reverse_socket"):
    textmsg("no connection")
    halt
  end
  write_output_integer_register(0, 1)
  while True:
    msg = socket_read_binary_integer(7, "reverse_socket", {timeout})
    if msg[0] == 0:
      textmsg("Socket timed out waiting for command on reverse_socket")
      break
    end
    q = [msg[1], msg[2], msg[3], msg[4], msg[5], msg[6]] / 1000000.0
    n = n + 1
    write_output_integer_register(1, n)
    servoj(q, t=steptime, lookahead_time=0.03, gain=2000)
  end
  stopj(4.0)
  socket_close("reverse_socket")
  write_output_integer_register(0, 2)
end
"""


def test_external_control_style_stream_and_timeout() -> None:
    rig = Rig("ur10e")
    arm = rig.arm
    dt = arm.step_time
    timeout = 0.1
    server = StreamServer()
    q0 = _q(rig)
    streamed = int(1.5 / dt)
    try:
        arm.run_program("ext_control", EXTERNAL_CONTROL.format(port=server.port, timeout=timeout))
        assert rig.until(server.accept, 500, "the program's connection") >= 0
        regs = arm.status.registers
        last_n, last_change, moved = 0, 0.0, 0.0
        for k in range(int(10.0 / dt)):  # 1.5 s of messages, one before each cycle, then silence
            if k < streamed:
                q = q0.copy()
                q[0] += 0.1 * math.sin(2 * math.pi * 0.5 * k * dt)
                server.send(q)
            rig.cell.run_cycles(1)
            if regs.output_int[1] != last_n:
                last_n, last_change = regs.output_int[1], arm.status.time
            moved = max(moved, abs(arm.status.q_actual[0] - q0[0]))
            if not arm.slot.running:
                break
        stopped_at = arm.status.time
        assert not arm.slot.running and regs.output_int[0] == 2, rig.errors()
        assert last_n == streamed and moved > 0.05  # it really followed the stream, every message
        # Stopped within the read timeout (plus the stop itself) after the last message.
        assert timeout - dt <= stopped_at - last_change <= timeout + 0.5
        assert "Socket timed out waiting for command on reverse_socket" in rig.texts()
        rig.cell.run_cycles(int(0.2 / dt))
        assert np.max(np.abs(_qd(rig))) < 1e-2
        assert server.peer_closed()  # the program closed its socket
    finally:
        server.close()


def test_socket_allow_list_and_refused_connections() -> None:
    rig = Rig("ur10e")
    dt = rig.arm.step_time
    closed_port = _free_port()
    rig.arm.run_program("sock", f"""def sock():
  textmsg("refused ", socket_open("127.0.0.1", {closed_port}, "a"))
  t0 = get_steptime()
  textmsg("outside ", socket_open("203.0.113.40", 80, "b"))
  textmsg("read on nothing ", socket_read_binary_integer(2, "b", 0.01))
end""")
    n = rig.until(lambda: not rig.arm.slot.running, int(5.0 / dt), "program end")
    assert rig.texts() == ["refused False", "outside False", "read on nothing [0,0,0]"]
    assert 2.0 <= n * dt <= 2.2  # the disallowed address behaves as an unreachable host


def test_syntax_and_name_errors_do_not_disturb_the_other_arm() -> None:
    rig = Rig("ur10e", arms=2)
    left, right = rig.arms
    left.run_program("counter", "def counter():\n  i = 0\n  while True:\n    i = i + 1\n"
                                "    write_output_integer_register(0, i)\n    sync()\n  end\nend")
    rig.cell.run_cycles(10)
    right.run_program("bad_syntax", "def bad_syntax():\n  textmsg(\"ran\")\n  x = (1 +\nend")
    rig.cell.run_cycles(3)
    right.run_program("illegal_fun", "def illegal_fun():\n  calldoesntexist()\nend")
    rig.cell.run_cycles(3)
    errs = rig.errors(right)
    assert [(e.line, e.column, e.text) for e in errs] == [
        (4, 1, "syntax_error_on_line:4:end:"),
        (2, 3, "compile_error_name_not_found:calldoesntexist:"),
    ]
    assert rig.texts(right) == []  # nothing of either program ran
    assert right.status.runtime_state == RuntimeState.STOPPED
    # The left arm's program kept running every cycle.
    assert left.slot.running and left.status.registers.output_int[0] == 16
    assert not rig.errors(left)
    assert [m.title for m in rig.log[left.name] if isinstance(m, KeyMessage)] == ["PROGRAM_XXX_STARTED"]


def test_secondary_program_beside_the_primary() -> None:
    rig = Rig("ur10")
    arm = rig.arm
    arm.run_program("main", "def main():\n  while True:\n    sync()\n  end\nend")
    rig.cell.run_cycles(2)
    arm.run_secondary("setp", "sec setp():\n  set_payload(1.5, [0, 0, 0.1])\n  textmsg(\"payload set\")\nend")
    arm.run_secondary("bad", "sec bad():\n  movej([0, 0, 0, 0, 0, 0])\nend")
    rig.cell.run_cycles(2)
    assert arm.status.payload_mass == 1.5 and arm.status.payload_cog == (0.0, 0.0, 0.1)
    assert "payload set" in rig.texts()
    (err,) = rig.errors()
    assert (err.line, err.column, err.text) == (2, 3, "Runtime is too much behind")
    assert arm.slot.running  # the primary program is unaffected


def test_pause_freezes_time_and_motion_resumes() -> None:
    rig = Rig("ur10e")
    arm = rig.arm
    dt = arm.step_time
    target = [0.6, -1.4, 1.5, -1.6, -1.5, 0.0]
    arm.run_program("p", f"def p():\n  movej({target}, a=1.0, v=0.5)\n  sleep(0.2)\n  textmsg(\"done\")\nend")
    rig.cell.run_cycles(int(0.5 / dt))
    assert arm.pause()
    rig.cell.run_cycles(int(2.0 / dt))  # paused: decelerates, holds, nothing times out
    assert arm.slot.paused and rig.texts() == []
    held = _q(rig)
    assert np.max(np.abs(held - target)) > 0.05
    assert arm.play()
    rig.until(lambda: not arm.slot.running, int(5.0 / dt), "finish after resume")
    assert rig.texts() == ["done"] and np.max(np.abs(_q(rig) - target)) < 2e-3


def test_getters_and_pose_math_on_the_arm() -> None:
    rig = Rig("ur10e")
    arm = rig.arm
    arm.run_program("g", """def g():
  q = get_actual_joint_positions()
  p = get_forward_kin(q)
  textmsg(pose_dist(p, get_actual_tcp_pose()) < 1e-6)
  textmsg(str_cat(get_inverse_kin_has_solution(p), " "), get_inverse_kin_has_solution(p[5, 5, 5, 0, 0, 0]))
  textmsg(is_within_safety_limits(q))
  set_tcp(p[0, 0, 0.1, 0, 0, 0])
  tp = get_forward_kin(q)
  textmsg(norm(pose_sub(tp, pose_trans(p, p[0, 0, 0.1, 0, 0, 0]))) < 1e-9)
  textmsg(get_tcp_offset())
  j = get_jacobian()
  textmsg(get_list_length(j))
  textmsg(get_steptime())
end""")
    rig.until(lambda: not arm.slot.running, 10, "end")
    assert rig.texts() == ["True", "True False", "True", "True", "p[0,0,0.1,0,0,0]", "6", "0.002"]
    assert arm.status.tcp_offset == (0.0, 0.0, 0.1, 0.0, 0.0, 0.0)
    assert pose_to_matrix(arm.status.tcp_offset)[2, 3] == pytest.approx(0.1)


def test_stop_closes_sockets_and_kills_threads() -> None:
    rig = Rig("ur10e")
    arm = rig.arm
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        port = listener.getsockname()[1]
        arm.run_program("holder", f"""def holder():
  thread spin():
    while True:
      write_output_integer_register(3, read_output_integer_register(3) + 1)
      sync()
    end
  end
  socket_open("127.0.0.1", {port}, "s")
  rtde_set_watchdog("input_int_register_0", 1.0, "stop")
  run spin()
  while True:
    sync()
  end
end""")
        rig.cell.run_cycles(5)
        listener.settimeout(2.0)
        conn, _ = listener.accept()
        with conn:
            count = arm.status.registers.output_int[3]
            assert count > 0
            arm.stop()
            rig.cell.run_cycles(5)
            conn.settimeout(2.0)
            assert conn.recv(10) == b""  # closed by the program stop
        assert arm.status.registers.output_int[3] == count  # the thread is gone
        assert arm.script_host.watchdogs.armed == {} and arm.script_host.sockets.socks == {}
        assert arm.status.runtime_state == RuntimeState.STOPPED


def test_servoj_beyond_the_joint_speed_limit_is_followed_at_the_limit() -> None:
    rig = Rig("ur10e")
    arm = rig.arm
    q = [float(x) for x in _q(rig)]
    far = [q[0] + 2.0, *q[1:]]
    arm.run_program("jump", f"def jump():\n  while True:\n    servoj({far}, t=0.002, lookahead_time=0.03, gain=2000)\n  end\nend")
    peak = 0.0
    for _ in range(int(1.5 / arm.step_time)):
        rig.cell.run_cycles(1)
        peak = max(peak, abs(arm.ref.qd[0]))
    assert peak <= arm.params.qd_max[0] + 1e-9 and peak > 0.9 * arm.params.qd_max[0]
    assert abs(arm.status.q_actual[0] - far[0]) < 0.01 and not rig.errors()
    assert not arm.status.is_protective_stopped


def test_movel_out_of_reach_is_a_runtime_error() -> None:
    rig = Rig("ur10e")
    arm = rig.arm
    arm.run_program("far", "def far():\n  movel(p[3.0, 0, 0.5, 0, 3.14, 0], a=1, v=0.5)\n  textmsg(\"unreachable\")\nend")
    rig.until(lambda: not arm.slot.running, int(20 / arm.step_time), "error")
    (err,) = rig.errors()
    assert (err.line, err.column) == (2, 3) and "movel" in err.text and rig.texts() == []


@pytest.mark.parametrize("version", list(MODELS))
def test_two_arms_run_ur_rtde_s_script_idle_and_servoing(rtde_scripts: dict[str, str], version: str) -> None:
    """ur_rtde's control script on both arms of one cell, its idle loop and then a servoJ stream:
    no error, both follow. (Its cost per arm per cycle is bench/interpreter_cost.py's figure.)"""
    rig = Rig(MODELS[version], arms=2)
    ctl = []
    for arm, it in zip(rig.arms, rig.interps, strict=True):
        rig.log[arm.name] = []
        sub = Rig.__new__(Rig)
        sub.cell, sub.arms, sub.interps, sub.log = rig.cell, [arm], [it], rig.log
        ctl.append(RTDEControl(sub, rtde_scripts[version]))
    dt = rig.arms[0].step_time
    n = int(0.5 / dt)
    rig.cell.run_cycles(n)
    q0 = [np.array(a.status.q_actual) for a in rig.arms]
    swing = [0.0, 0.0]
    for k in range(n):
        for c, q in zip(ctl, q0, strict=True):
            target = q.copy()
            target[0] += 0.2 * math.sin(2 * math.pi * k * dt)
            c.send(11, [*target, 0.5, 0.5, dt, 0.1, 300])
        rig.cell.run_cycles(1)
        swing = [max(w, abs(a.status.q_actual[0] - q[0])) for w, a, q in zip(swing, rig.arms, q0, strict=True)]
    assert all(not rig.errors(a) for a in rig.arms)
    assert min(swing) > 0.1  # both followed the sine's half wave (0.2 rad at its peak)


def test_speedl_servoc_and_stopl_via_rtde(rtde: RTDEControl) -> None:
    rig = rtde.rig
    dt = rig.arm.step_time
    z0 = rig.arm.status.tcp_pose_actual[2]
    rtde.send(10, [0, 0, 0.05, 0, 0, 0, 0.5, 0.0])  # speedL up at 5 cm/s
    rig.cell.run_cycles(int(1.0 / dt))
    rtde.regs.input_int[0] = 0
    rtde.command(15, [1.0])  # speedStop with speed_type 0: stopl
    rig.cell.run_cycles(int(0.3 / dt))
    rise = rig.arm.status.tcp_pose_actual[2] - z0
    assert 0.03 < rise < 0.06 and np.max(np.abs(_qd(rig))) < 1e-2
    # servoC towards a pose 5 cm along x: arrives and stays there.
    goal = list(rig.arm.status.tcp_pose_actual)
    goal[0] += 0.05
    for _ in range(int(1.5 / dt)):
        rtde.send(12, [*goal, 0.1, 1.0, 0.0])
        rig.cell.run_cycles(1)
    assert np.allclose(rig.arm.status.tcp_pose_actual[:3], goal[:3], atol=2e-3)
    assert not rig.errors()


class EchoServer:
    """Answers the socket built-ins: echoes lines, answers GET with a value, sends floats. It runs
    in the test's own thread between two cycles (``pump``), so every request is answered before
    the next cycle, however the host schedules threads."""

    def __init__(self) -> None:
        self.listener = socket.socket()
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(1)
        self.listener.setblocking(False)
        self.port = self.listener.getsockname()[1]
        self.conn: socket.socket | None = None
        self.closed = False
        self.received = bytearray()
        self.buf = b""

    def pump(self) -> None:
        if self.conn is None:
            try:
                self.conn, _ = self.listener.accept()
            except BlockingIOError:
                return
            self.listener.close()
            self.conn.setblocking(False)
        while not self.closed:
            try:
                data = self.conn.recv(4096)
            except BlockingIOError:
                return
            if not data:
                self.closed = True
                self.conn.close()
                return
            self.received += data
            self.buf += data
            while b"\n" in self.buf:
                line, self.buf = self.buf.split(b"\n", 1)
                self.conn.sendall(self.answer(line))

    @staticmethod
    def answer(line: bytes) -> bytes:
        if line.startswith(b"GET "):
            return line[4:] + b" 42\n"
        if line.startswith(b"SET "):
            return b""
        if line == b"floats":
            return b"(1.5, -2, 3e-1)"
        if line == b"ints":
            return struct.pack(">3i", 7, -8, 2**31 - 1) + b"\x01\xff"
        return b"<" + line + b">\n"


def test_socket_builtins_against_a_server() -> None:
    rig = Rig("ur10")
    server = EchoServer()
    rig.arm.run_program("io", f"""def io():
  textmsg(socket_open("127.0.0.1", {server.port}, "e"))
  socket_send_line("hello", "e")
  textmsg(socket_read_line("e"))
  socket_send_string("a b", "e")
  socket_send_byte(10, "e")
  textmsg(socket_read_string("e", prefix="<", suffix=">"))
  socket_send_line("floats", "e")
  textmsg(socket_read_ascii_float(3, "e"))
  socket_send_line("ints", "e")
  textmsg(socket_read_binary_integer(3, "e"))
  textmsg(socket_read_byte_list(2, "e"))
  textmsg(socket_get_var("speed", "e"))
  socket_set_var("mode", 3, "e")
  socket_send_int(-2, "e")
  textmsg(socket_read_binary_integer(1, "e", 0.05))
  socket_close("e")
end""")
    dt = rig.arm.step_time
    for _ in range(int(5.0 / dt)):
        rig.cell.run_cycles(1)
        server.pump()
        if not rig.arm.slot.running:
            break
    server.pump()  # the close
    assert rig.texts() == ["True", "<hello>", "a b", "[3,1.5,-2,0.3]", "[3,7,-8,2147483647]", "[2,1,255]",
                           "42", "[0,0]"], rig.errors()
    assert server.received.endswith(b"SET mode 3\n" + struct.pack(">i", -2))


def test_freedrive_and_force_mode_state() -> None:
    rig = Rig("ur10e")
    arm = rig.arm
    arm.run_program("fd", """def fd():
  textmsg(get_freedrive_status())
  freedrive_mode()
  textmsg(get_freedrive_status())
  sleep(0.1)
  end_freedrive_mode()
  force_mode(p[0, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 10, 0, 0, 0], 2, [0.1, 0.1, 0.1, 1, 1, 1])
  end_force_mode()
  textmsg(get_freedrive_status())
end""")
    rig.until(lambda: not arm.slot.running, 200, "end")
    assert rig.texts() == ["0", "1", "0"] and not rig.errors()
