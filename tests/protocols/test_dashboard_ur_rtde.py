"""The real ur_rtde 1.6.5 DashboardClient against DashboardSession over loopback (127.0.0.9 only)."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator

import pytest
from urhil.emulator.arm.enums import RobotMode
from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols.dashboard import DashboardSession
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT, SoftwareVersion

try:
    from .test_dashboard import FakeBackend
except ImportError:  # rootdir-style collection (no package __init__)
    from test_dashboard import FakeBackend

dashboard_client = pytest.importorskip("dashboard_client")

HOST = "127.0.0.9"  # this helper's loopback address; never anything outside 127/8
pytestmark = pytest.mark.integration


class LoopbackDashboard:
    """A throw-away threaded server: one DashboardSession per connection, one shared backend."""

    def __init__(self, backend: FakeBackend, port: int) -> None:
        self.backend = backend
        self.lock = threading.Lock()
        self.received = bytearray()  # everything the client sent, for checking its command lines
        self._stop = threading.Event()
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind((HOST, port))
        self._listener.listen(4)
        self._listener.settimeout(0.1)
        self.port = self._listener.getsockname()[1]
        self._threads = [threading.Thread(target=self._accept, daemon=True)]
        self._threads[0].start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            t = threading.Thread(target=self._serve, args=(conn,), daemon=True)
            self._threads.append(t)
            t.start()

    def _serve(self, conn: socket.socket) -> None:
        with conn:
            session = DashboardSession(self.backend)
            conn.settimeout(0.1)
            conn.sendall(session.greeting())
            while not self._stop.is_set() and not session.closed:
                try:
                    data = conn.recv(4096)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not data:
                    return
                with self.lock:
                    self.received += data
                    out = session.receive_data(data)
                if out:
                    conn.sendall(out)

    def lines(self) -> list[str]:
        with self.lock:
            return self.received.decode().split("\n")[:-1]

    def close(self) -> None:
        self._stop.set()
        self._listener.close()
        for t in self._threads:
            t.join(timeout=2.0)


def start(version: SoftwareVersion, port: int) -> LoopbackDashboard:
    backend = FakeBackend(ArmStatus(version=version), model_name="UR10e" if version.is_e_series else "UR10")
    try:
        return LoopbackDashboard(backend, port)
    except OSError as exc:  # pragma: no cover - environment problem, not a protocol one
        pytest.fail(f"cannot bind {HOST}:{port}: {exc}")


@pytest.fixture
def e_server() -> Iterator[LoopbackDashboard]:
    server = start(E_SERIES_DEFAULT, 29999)  # the client's default port
    yield server
    server.close()


@pytest.fixture
def cb3_server() -> Iterator[LoopbackDashboard]:
    server = start(CB3_DEFAULT, 0)  # DashboardClient takes a port argument; any free one will do
    yield server
    server.close()


def test_ur_rtde_e_series_session(e_server: LoopbackDashboard) -> None:
    b = e_server.backend
    client = dashboard_client.DashboardClient(HOST)
    client.connect()
    try:
        assert client.isConnected()
        assert client.polyscopeVersion() == "5.15.0.114234"
        assert client.isInRemoteControl() is True
        assert client.getSerialNumber() == "20185500001"
        client.powerOn()
        assert client.robotmode() == "Robotmode: IDLE"
        client.brakeRelease()
        assert client.robotmode() == "Robotmode: RUNNING"
        assert client.safetymode() == "Safetymode: NORMAL"
        assert client.safetystatus() == "Safetystatus: NORMAL"
        assert client.programState() == "STOPPED <unnamed>"
        with pytest.raises(RuntimeError, match="^Failed to execute: play$"):
            client.play()
        with pytest.raises(RuntimeError, match="^File not found: nope.urp$"):
            client.loadURP("nope.urp")
        client.loadURP("wait_program.urp")
        assert client.programState() == "STOPPED wait_program.urp"
        assert client.getLoadedProgram() == "Loaded program: /programs/wait_program.urp"
        client.play()
        assert client.running() is True
        assert client.programState() == "PLAYING wait_program.urp"
        client.pause()
        assert client.programState() == "PAUSED wait_program.urp"
        client.play()
        client.stop()
        assert client.running() is False
        assert client.getRobotModel() == "UR10"
        assert client.isProgramSaved() is False  # ur_rtde looks for "True"; the server says "true ..."
        client.popup("hello")
        client.closePopup()
        client.addToLog("msg")
        client.closeSafetyPopup()
        with e_server.lock:
            b.now = 10.0
            b.protective_stop()
            b.now = 12.0
        with pytest.raises(RuntimeError, match="^Unlock protective stop failure: Cannot unlock protective"):
            client.unlockProtectiveStop()
        with e_server.lock:
            b.now = 15.5
        client.unlockProtectiveStop()
        assert client.safetymode() == "Safetymode: NORMAL"
        client.restartSafety()
        assert client.robotmode() == "Robotmode: POWER_OFF"
        client.powerOff()
        client.quit()
    finally:
        client.disconnect()
    assert b.popups == [] and b.log == ["msg"]
    assert b.status.robot_mode == RobotMode.POWER_OFF
    lines = e_server.lines()
    assert lines[:8] == ["PolyscopeVersion", "PolyscopeVersion", "is in remote control", "PolyscopeVersion",
                         "get serial number", "power on", "robotmode", "brake release"]
    assert lines[-1] == "quit"


def test_ur_rtde_cb3_session(cb3_server: LoopbackDashboard) -> None:
    client = dashboard_client.DashboardClient(HOST, cb3_server.port)
    client.connect()
    try:
        assert client.polyscopeVersion() == "3.15.8.106339"
        assert client.isInRemoteControl() is False  # refused inside ur_rtde, nothing sent
        with pytest.raises(RuntimeError, match="not supported"):
            client.getSerialNumber()
        client.brakeRelease()
        assert client.robotmode() == "Robotmode: RUNNING"
        client.loadURP("/programs/sub/x.urp")
        client.play()
        assert client.programState() == "PLAYING x.urp"
        assert client.safetystatus() == "Safetystatus: NORMAL"
        client.unlockProtectiveStop()
        client.stop()
    finally:
        client.disconnect()
    lines = cb3_server.lines()
    assert "is in remote control" not in lines and "get serial number" not in lines
    assert lines.count("PolyscopeVersion") == 3


def test_two_clients_at_once(cb3_server: LoopbackDashboard) -> None:
    """RTDEControlInterface opens its own dashboard connection next to the user's."""
    first = dashboard_client.DashboardClient(HOST, cb3_server.port)
    second = dashboard_client.DashboardClient(HOST, cb3_server.port)
    first.connect()
    second.connect()
    try:
        first.powerOn()
        assert second.robotmode() == "Robotmode: IDLE"
        second.brakeRelease()
        assert first.robotmode() == "Robotmode: RUNNING"
    finally:
        first.disconnect()
        second.disconnect()
