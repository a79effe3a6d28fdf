"""Start the emulator (``python -m urhil.emulator``) in its own process, as it would run beside a real controller; lease
loopback subnets so parallel test processes (pytest-xdist workers) never collide."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

from urhil.emulator.control_client import ControlClient
from urhil.models.ports import PORTS


class SubnetLease:
    """Exclusive use of 127.0.N.0/24 among all processes on this machine, held by a bound socket
    on 127.0.N.1 (a lock the kernel releases if the holder dies)."""

    LOCK_PORT = 29990

    def __init__(self, n: int, sock: socket.socket) -> None:
        self.n = n
        self.sock = sock

    @classmethod
    def acquire(cls) -> SubnetLease:
        start = 10 + os.getpid() % 200
        for i in range(240):
            n = 10 + (start - 10 + i) % 240
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                s.bind((f"127.0.{n}.1", cls.LOCK_PORT))
                s.listen(1)
            except OSError:
                s.close()
                continue
            if not cls._unused(n):
                s.close()
                continue
            return cls(n, s)
        raise RuntimeError("no free loopback subnet for an emulated cell")

    @staticmethod
    def _unused(n: int) -> bool:
        """Nothing listens on the RTDE port of the addresses cells and proxies take in 127.0.N.0/24.
        An emulator whose starter was killed outlives its lease (the kernel released the lock
        with the starter) and still holds them."""
        for last in (2, 3, 5, 9):
            probe = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                probe.bind((f"127.0.{n}.{last}", PORTS["rtde"]))
            except OSError:
                return False
            finally:
                probe.close()
        return True

    def host(self, last: int) -> str:
        return f"127.0.{self.n}.{last}"

    def release(self) -> None:
        self.sock.close()


@dataclass
class EmulatorProcess:
    proc: subprocess.Popen
    control: ControlClient
    endpoints: dict[str, str]
    ready_ms: float
    lines: list[str] = field(default_factory=list)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode


def start(*args: str, timeout: float = 30.0) -> EmulatorProcess:
    cmd = [sys.executable, "-m", "urhil.emulator", "--quiet", "--exit-with-parent", "--control-port", "0", *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines: list[str] = []
    endpoints: dict[str, str] = {}
    url = None
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while True:
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError("emulator exited before it was ready:\n" + "".join(lines))
        lines.append(line)
        if m := re.match(r"arm (\w+): .* at (\S+) ", line):
            endpoints[m.group(1)] = m.group(2)
        if m := re.match(r"control: (\S+)", line):
            url = m.group(1)
        if m := re.match(r"ready in (\d+) ms", line):
            ready_ms = float(m.group(1))
            break
        if time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError("emulator not ready in time:\n" + "".join(lines))
    assert url is not None

    def _drain() -> None:  # keep the pipe from filling up
        for ln in proc.stdout:  # type: ignore[union-attr]
            lines.append(ln)

    threading.Thread(target=_drain, daemon=True).start()
    return EmulatorProcess(proc, ControlClient(url), endpoints, ready_ms, lines)


def free_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """n ports free on ``host`` right now (for PC-side servers of a test)."""
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind((host, 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports
