"""End to end: SDU ur_rtde 1.6.5 against RTDEServerSession behind a throwaway loopback server.

The server (selectors, one thread) listens on an address of a leased loopback /24 (ur_rtde
cannot choose ports, only the host). ur_rtde's bindings hold the GIL while they block, so each
client runs in a subprocess.
"""

from __future__ import annotations

import json
import selectors
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
from urhil.emulator.arm.enums import RuntimeState
from urhil.emulator.arm.rtde_inputs import apply_inputs
from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.process import SubnetLease
from urhil.emulator.protocols.rtde import InputClaims, InputsReceived, RTDEServerSession
from urhil.emulator.protocols.rtde_fields import RTDEFieldCatalogue
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT, SoftwareVersion

from tests.integration.wait import until

pytestmark = pytest.mark.integration

# A loopback /24 of this process's own, held while it lives (two suites at once never share the
# fixed UR ports; a fixed 127.0.0.9 made the second one skip).
_LEASE = SubnetLease.acquire()
HOST = _LEASE.host(9)
T0 = 100.0  # controller uptime at tick 0


def joint_values(tick: int) -> tuple[float, ...]:
    return tuple(tick * 1e-3 + j for j in range(6))


class LoopbackController:
    """RTDE on 30004 driven at the controller rate; 29999/30003 just enough for RTDEControlInterface."""

    def __init__(self, version: SoftwareVersion) -> None:
        self.version = version
        self.step = 0.002 if version.is_e_series else 0.008
        self.status = ArmStatus(version=version, step_time=self.step, time=T0)
        self.catalogue = RTDEFieldCatalogue(version)
        self.claims = InputClaims()
        self.inputs: list[InputsReceived] = []
        self._sel = selectors.DefaultSelector()
        self._sessions: dict[socket.socket, RTDEServerSession] = {}
        self._stop = threading.Event()
        self._listeners: list[socket.socket] = []
        for port in (30004, 29999, 30003):
            s = socket.socket()
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((HOST, port))
            except OSError as exc:
                self.close_all()
                s.close()
                pytest.skip(f"cannot bind {HOST}:{port}: {exc}")
            s.listen()
            s.setblocking(False)
            self._listeners.append(s)
            self._sel.register(s, selectors.EVENT_READ, ("listen", port))
        self._thread = threading.Thread(target=self._run, daemon=True)

    def close_all(self) -> None:
        for s in list(self._listeners) + list(self._sessions):
            s.close()

    def _on_readable(self, sock: socket.socket, port: int) -> None:
        try:
            data = sock.recv(65536)
        except OSError:
            data = b""
        if port == 30004:
            session = self._sessions[sock]
            for event in session.receive_data(data):
                if isinstance(event, InputsReceived):
                    self.inputs.append(event)
                    apply_inputs(self.status, event.values)
        elif port == 29999 and data:
            for line in data.decode(errors="replace").splitlines():
                answer = {"PolyscopeVersion": f"URSoftware {self.version} (Jan 01 2024)",
                          "is in remote control": "true", "get serial number": "20185500001"}.get(line, "ok")
                sock.sendall((answer + "\n").encode())
        elif port == 30003 and data:  # a program arrived: pretend the control script runs and is ready
            self.status.runtime_state = RuntimeState.PLAYING
            self.status.is_program_running = True
            self.status.registers.output_int[0] = 1
        if not data:
            self._sel.unregister(sock)
            sock.close()
            if sock in self._sessions:
                self._sessions.pop(sock).close()

    def _run(self) -> None:
        tick, next_t = 0, time.monotonic()
        while not self._stop.is_set():
            for key, _ in self._sel.select(timeout=max(0.0, next_t - time.monotonic())):
                kind, port = key.data
                if kind == "listen":
                    conn, _ = key.fileobj.accept()  # type: ignore[union-attr]
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    conn.setblocking(False)
                    self._sel.register(conn, selectors.EVENT_READ, ("conn", port))
                    if port == 30004:
                        self._sessions[conn] = RTDEServerSession(self.catalogue, self.claims)
                    elif port == 29999:
                        conn.sendall(b"Connected: Universal Robots Dashboard Server\n")
                else:
                    self._on_readable(key.fileobj, port)  # type: ignore[arg-type]
            if time.monotonic() < next_t:
                continue
            tick += 1
            next_t += self.step
            s = self.status
            s.tick, s.time, s.q_actual = tick, T0 + tick * self.step, joint_values(tick)  # type: ignore[assignment]
            for conn, session in list(self._sessions.items()):
                out = session.on_cycle(tick, s)
                if out:
                    try:
                        conn.sendall(out)
                    except OSError:
                        pass

    @contextmanager
    def running(self) -> Iterator[LoopbackController]:
        self._thread.start()
        try:
            yield self
        finally:
            self._stop.set()
            self._thread.join(5)
            self.close_all()


def run_client(code: str) -> dict:
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


RECEIVE = f"""
import json, time, rtde_receive
r = rtde_receive.RTDEReceiveInterface({HOST!r}, 500.0)
samples, end = [], time.monotonic() + 60
while (len(samples) < 40 or samples[-1][0] - samples[0][0] <= 0.1) and time.monotonic() < end:
    # Two getters are two reads of the newest package: keep a pair only if none arrived between.
    t0, q, t1 = r.getTimestamp(), r.getActualQ(), r.getTimestamp()
    if t0 == t1:
        samples.append((t0, q))  # until 0.1 s of ticks went by, however slowly
    time.sleep(0.005)
r.disconnect()
print(json.dumps({{"samples": samples}}))
"""


def test_receive_interface_reads_actual_q_and_timestamp() -> None:
    with LoopbackController(E_SERIES_DEFAULT).running():
        samples = run_client(RECEIVE)["samples"]
    stamps = [t for t, _ in samples]
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] > 0.1  # the values change
    for stamp, q in samples:
        tick = round((stamp - T0) / 0.002)
        assert stamp == pytest.approx(T0 + tick * 0.002, abs=1e-9)  # on the 2 ms tick grid
        assert q == pytest.approx(list(joint_values(tick)), abs=1e-12)  # q of that very cycle


IO = f"""
import json, time, rtde_io
io = rtde_io.RTDEIOInterface({HOST!r})
ok = [io.setStandardDigitalOut(1, True), io.setSpeedSlider(0.5), io.setInputIntRegister(18, 5)]
time.sleep(0.1)
io.disconnect()
print(json.dumps({{"ok": ok}}))
"""


def test_io_interface_inputs_reach_the_status_without_start() -> None:
    with LoopbackController(E_SERIES_DEFAULT).running() as ctrl:
        assert run_client(IO)["ok"] == [True, True, True]
        until(lambda: ctrl.status.registers.input_int[18] == 5, 60, "the last input applied")
    assert ctrl.status.io.digital_out == 0b10
    assert ctrl.status.speed_slider == 0.5
    assert ctrl.status.registers.input_int[18] == 5


CONTROL = f"""
import json, time, rtde_control
c = rtde_control.RTDEControlInterface({HOST!r})
running = c.isProgramRunning()
c.disconnect()
print(json.dumps({{"running": running}}))
"""


@pytest.mark.parametrize("version", [CB3_DEFAULT, E_SERIES_DEFAULT])
def test_control_interface_sets_up_its_23_recipes(version: SoftwareVersion) -> None:
    with LoopbackController(version).running() as ctrl:
        assert run_client(CONTROL) == {"running": True}
    assert ctrl.inputs and ctrl.inputs[0] == InputsReceived(4, {"input_int_register_0": 0})  # the "clear"
