"""Dashboard client (port 29999): one blocking request/reply per call, plus the waits a driver needs.

State-changing calls check the reply against ``dashboard_codec.EXPECTED`` and raise
``DashboardError`` otherwise. ``power_up()`` brings an arm from any powered-off or idle state to
RUNNING the way a careful operator would: ``power on``, poll ``robotmode`` until IDLE (or RUNNING),
``brake release``, poll until RUNNING, each with a timeout. A protective stop is not unlocked
behind the caller's back: ``unlock_protective_stop()`` is separate.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterable

from urhil.controller.driver._tcp import close_quietly, open_tcp
from urhil.controller.driver.dashboard_codec import (
    DashboardSession,
    Greeting,
    ProtocolError,
    Reply,
    parse_bool,
    parse_polyscope_version,
    parse_program_state,
    parse_robot_mode,
    parse_safety_mode,
    parse_safety_status,
)
from urhil.controller.driver.enums import ProgramState, RobotMode, SafetyMode
from urhil.models.ports import PORTS

DASHBOARD_PORT = PORTS["dashboard"]


class DashboardError(Exception):
    def __init__(self, command: str, reply: str) -> None:
        self.command, self.reply = command, reply
        super().__init__(f"dashboard {command!r}: {reply!r}")


class DashboardClient:
    def __init__(self, host: str, port: int = DASHBOARD_PORT, timeout: float = 2.0,
                 connect_timeout: float = 5.0) -> None:
        self.host, self.port = host, port
        self.timeout, self.connect_timeout = timeout, connect_timeout
        self.greeting = ""
        self._sock: socket.socket | None = None
        self._session = DashboardSession()
        self._lock = threading.Lock()
        self._events: list[Greeting | Reply | ProtocolError] = []

    # -- connection -----------------------------------------------------------------------------------

    def connect(self) -> str:
        self.close()
        self._sock = open_tcp(self.host, self.port, self.connect_timeout)
        self._session = DashboardSession()
        self._events = []
        ev = self._next(self.connect_timeout)
        if not isinstance(ev, Greeting):
            raise DashboardError("<connect>", str(ev))
        self.greeting = ev.text
        return ev.text

    def close(self) -> None:
        close_quietly(self._sock)
        self._sock = None

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def __enter__(self) -> DashboardClient:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _next(self, timeout: float) -> Greeting | Reply | ProtocolError:
        assert self._sock is not None
        deadline = time.monotonic() + timeout
        while not self._events:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"dashboard {self.host}: no reply within {timeout} s")
            self._sock.settimeout(left)
            data = self._sock.recv(4096)
            if not data:
                self.close()
                raise ConnectionError(f"dashboard {self.host} closed the connection")
            self._events = [e for e in self._session.receive_data(data)
                            if not (isinstance(e, ProtocolError) and not e.fatal)]
        return self._events.pop(0)

    def request(self, command: str, timeout: float | None = None) -> str:
        """Send one command and return its reply line (reconnecting once if the link broke)."""
        with self._lock:
            for attempt in (0, 1):
                try:
                    if self._sock is None:
                        self.connect()
                    assert self._sock is not None
                    self._sock.sendall(self._session.send(command))
                    ev = self._next(timeout or self.timeout)
                    break
                except TimeoutError:
                    self.close()  # the late reply would pair with the next command
                    raise
                except (ConnectionError, BrokenPipeError) as e:
                    self.close()
                    if attempt:
                        raise DashboardError(command, str(e)) from e
            if isinstance(ev, ProtocolError):
                self.close()
                raise DashboardError(command, ev.reason)
            assert isinstance(ev, Reply)
            if command == "quit":
                self.close()
            return ev.text

    def _checked(self, command: str, timeout: float | None = None) -> str:
        text = self.request(command, timeout)
        if not Reply(command, text).ok:
            raise DashboardError(command, text)
        return text

    # -- commands -------------------------------------------------------------------------------------

    def power_on(self) -> None:
        self._checked("power on")

    def power_off(self) -> None:
        self._checked("power off")

    def brake_release(self) -> None:
        self._checked("brake release")

    def unlock_protective_stop(self) -> None:
        self._checked("unlock protective stop")

    def close_safety_popup(self) -> None:
        self._checked("close safety popup")

    def restart_safety(self) -> None:
        self._checked("restart safety")

    def play(self) -> None:
        self._checked("play")

    def stop(self) -> None:
        self._checked("stop")

    def pause(self) -> None:
        self._checked("pause")

    def load(self, program: str, timeout: float = 10.0) -> None:
        self._checked(f"load {program}", timeout)

    def robot_mode(self) -> RobotMode:
        return self._parsed("robotmode", parse_robot_mode)

    def safety_mode(self) -> SafetyMode:
        return self._parsed("safetymode", parse_safety_mode)

    def safety_status(self) -> SafetyMode:
        return self._parsed("safetystatus", parse_safety_status)

    def program_state(self) -> tuple[ProgramState, str]:
        return self._parsed("programState", parse_program_state)

    def polyscope_version(self) -> tuple[int, ...]:
        return self._parsed("PolyscopeVersion", parse_polyscope_version)

    def is_in_remote_control(self) -> bool:
        return self._parsed("is in remote control", parse_bool)

    def running(self) -> bool:
        return self._parsed("running", parse_bool)

    def _parsed(self, command: str, parse):
        text = self.request(command)
        value = parse(text)
        if value is None:
            raise DashboardError(command, text)
        return value

    # -- waits ----------------------------------------------------------------------------------------

    def wait_robot_mode(self, modes: Iterable[RobotMode], timeout: float, poll: float = 0.1) -> RobotMode:
        wanted = set(modes)
        deadline = time.monotonic() + timeout
        while True:
            mode = self.robot_mode()
            if mode in wanted:
                return mode
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.host}: robot mode {mode.name}, not {sorted(m.name for m in wanted)} "
                                   f"after {timeout} s")
            time.sleep(poll)

    def power_up(self, timeout: float = 30.0, poll: float = 0.1) -> RobotMode:
        """POWER_OFF / IDLE -> RUNNING (power on, wait IDLE, brake release, wait RUNNING)."""
        deadline = time.monotonic() + timeout
        mode = self.robot_mode()
        if mode is RobotMode.RUNNING:
            return mode
        if mode not in (RobotMode.IDLE, RobotMode.POWER_ON):
            self.power_on()
            # Resend ``power on`` every second while booting, as ur_client_library does (harmless).
            while True:
                left = deadline - time.monotonic()
                try:
                    mode = self.wait_robot_mode((RobotMode.IDLE, RobotMode.RUNNING), min(1.0, max(left, 0.0)), poll)
                    break
                except TimeoutError:
                    if time.monotonic() > deadline:
                        raise
                    self.power_on()
        if mode is not RobotMode.RUNNING:
            self.brake_release()
            mode = self.wait_robot_mode((RobotMode.RUNNING,), max(deadline - time.monotonic(), 0.1), poll)
        return mode


__all__ = ["DashboardClient", "DashboardError", "DASHBOARD_PORT"]
