"""Programs sent over the primary interface run, report and fail as on the real controller."""

from __future__ import annotations

import socket
import struct
import time

from tests.integration.rtde_probe import RTDEProbe
from tests.integration.wait import until


class Primary:
    """A minimal primary-interface client (30001): framing and robot messages only."""

    def __init__(self, host: str) -> None:
        self.sock = socket.create_connection((host, 30001), timeout=5)
        self.sock.settimeout(0.1)
        self.buf = b""
        self.messages: list[tuple[int, bytes]] = []  # (sub-type, body after the source/type bytes)

    def send(self, text: str) -> None:
        self.sock.sendall(text.encode())

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                chunk = self.sock.recv(65536)
            except TimeoutError:
                continue
            if not chunk:
                break
            self.buf += chunk
            while len(self.buf) >= 5:
                n, t = struct.unpack_from(">iB", self.buf)
                if len(self.buf) < n:
                    break
                pkg, self.buf = self.buf[:n], self.buf[n:]
                if t == 20:
                    self.messages.append((pkg[14], pkg[15:]))

    def pump_until(self, pred, what: str, timeout: float = 60.0) -> None:
        """Read until ``pred()`` holds (messages arrive as the cell gets to them)."""
        def pumped() -> bool:
            if pred():
                return True
            self.pump(0.05)
            return bool(pred())
        until(pumped, timeout, what, poll=0)

    def key_messages(self) -> list[tuple[str, str]]:
        out = []
        for sub, body in self.messages:
            if sub == 7:
                title_len = body[8]
                out.append((body[9:9 + title_len].decode(), body[9 + title_len:].decode()))
        return out

    def texts(self, sub: int) -> list[bytes]:
        return [body for s, body in self.messages if s == sub]

    def close(self) -> None:
        self.sock.close()


def runtime_state(host: str) -> int:
    """The runtime state in the first RTDE package a new client gets."""
    p = RTDEProbe(host)
    try:
        p.setup(["timestamp", "runtime_state"], 10.0)
        p.start()
        return p.next_data()[2]
    finally:
        p.close()


def test_programs_report_start_stop_text_and_errors_without_touching_the_other_arm(start_emulator):
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    left, right = emu.endpoints["left"], emu.endpoints["right"]
    pr = Primary(right)
    pr.send("def keep_running():\n  while True:\n    sync()\n  end\nend\n")
    pr.pump_until(lambda: ("PROGRAM_XXX_STARTED", "keep_running") in pr.key_messages(), "keep_running started")
    assert runtime_state(right) == 2  # PLAYING

    pl = Primary(left)
    pl.send('def hello():\n  textmsg("hello ", 42)\n  sleep(0.05)\nend\n')
    pl.pump_until(lambda: ("PROGRAM_XXX_STOPPED", "hello") in pl.key_messages(), "hello stopped")
    assert ("PROGRAM_XXX_STARTED", "hello") in pl.key_messages()
    assert any(b"hello 42" in t for t in pl.texts(0))

    pl.messages.clear()
    pl.send("def broken():\n  x = (1 + \nend\n")
    pl.pump_until(lambda: pl.texts(10), "a runtime exception for a syntax error")
    errors = pl.texts(10)
    line, column = struct.unpack_from(">ii", errors[0])
    assert line >= 2 and b"syntax_error_on_line" in errors[0]
    assert not [k for k in pl.key_messages() if k[1] == "broken"]  # never started

    pl.messages.clear()
    pl.send("def unknown_call():\n  no_such_function(1)\nend\n")
    pl.pump_until(lambda: pl.texts(10), "a runtime exception for an unknown function")
    errors = pl.texts(10)
    assert b"no_such_function" in errors[0]
    line, column = struct.unpack_from(">ii", errors[0])
    assert line == 2

    # The right arm's program never noticed.
    assert runtime_state(right) == 2
    pr.pump(0.2)  # a look at what came meanwhile (a stop would have come before the state above)
    assert ("PROGRAM_XXX_STOPPED", "keep_running") not in pr.key_messages()
    pl.close()
    pr.close()


def test_a_bare_statement_runs_as_a_program_and_moves_the_arm(start_emulator):
    emu = start_emulator("--model", "ur10", "--boot", "running")
    left = emu.endpoints["left"]
    p = RTDEProbe(left)
    p.setup(["timestamp", "actual_q", "runtime_state"], 125.0)
    p.start()
    s = socket.create_connection((left, 30002), timeout=5)  # python-urx's way: secondary port
    s.sendall(b"movej([0.3,-1.4,1.4,-1.6,-1.5,0.2], a=1.4, v=1.05)\n")
    pk: list[tuple] = []

    def ran_and_ended() -> bool:
        pk.append(p.next_data())
        return any(row[8] == 2 for row in pk) and pk[-1][8] == 1
    until(ran_and_ended, 60, "the statement to run and end", poll=0)
    s.close()
    p.close()
    assert any(row[8] == 2 for row in pk)  # it ran
    q = pk[-1][2:8]
    assert max(abs(a - b) for a, b in zip(q, [0.3, -1.4, 1.4, -1.6, -1.5, 0.2], strict=True)) < 2e-3
    assert pk[-1][8] == 1  # and ended
