"""Dashboard server session: replies, dialects, framing, and what the real clients accept."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.emulator.arm.enums import RobotMode, RuntimeState, SafetyMode
from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols.dashboard import (
    _COMMANDS,
    GREETING,
    MAX_LINE,
    DashboardBackend,
    DashboardSession,
    LoadResult,
)
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT, SoftwareVersion

# --------------------------------------------------------------------------- fake arm


@dataclass
class FakeBackend:
    """Just enough of the arm's state machine for the dashboard (no delays unless asked)."""

    status: ArmStatus
    model_name: str = "UR10e"
    remote_control: bool = True
    operational_mode: str | None = None
    user_role: str = "NONE"
    programs: set[str] = field(default_factory=lambda: {"/programs/wait_program.urp",
                                                         "/programs/sub/x.urp", "/programs/broken.urp"})
    installations: set[str] = field(default_factory=lambda: {"/programs/default.installation"})
    now: float = 0.0  # test clock, seconds
    stopped_at: float | None = None  # time of the last protective stop
    log: list[str] = field(default_factory=list)
    popups: list[str] = field(default_factory=list)
    calls: list[str] = field(default_factory=list)

    # power and brakes
    def power_on(self) -> None:
        self.calls.append("power_on")
        if self.status.robot_mode in (RobotMode.POWER_OFF, RobotMode.POWER_ON, RobotMode.BOOTING):
            self.status.robot_mode = RobotMode.IDLE
            self.status.is_power_on = True

    def power_off(self) -> None:
        self.calls.append("power_off")
        self._end_program()
        self.status.robot_mode = RobotMode.POWER_OFF
        self.status.is_power_on = False

    def brake_release(self) -> None:
        self.calls.append("brake_release")
        self.power_on()
        self.status.robot_mode = RobotMode.RUNNING

    # safety
    def protective_stop(self) -> None:
        self._end_program()
        self.status.safety_mode = self.status.safety_status = SafetyMode.PROTECTIVE_STOP
        self.status.is_protective_stopped = True
        self.stopped_at = self.now

    def unlock_protective_stop(self) -> bool:
        self.calls.append("unlock_protective_stop")
        if self.stopped_at is not None and self.now - self.stopped_at < 5.0:
            return False
        self.status.safety_mode = self.status.safety_status = SafetyMode.NORMAL
        self.status.is_protective_stopped = False
        self.stopped_at = None
        return True

    def close_safety_popup(self) -> None:
        self.calls.append("close_safety_popup")

    def restart_safety(self) -> None:
        self.calls.append("restart_safety")
        self.power_off()
        self.status.safety_mode = self.status.safety_status = SafetyMode.NORMAL

    def shutdown(self) -> None:
        self.calls.append("shutdown")

    # programs
    def load_program(self, path: str) -> LoadResult:
        self.calls.append(f"load_program {path}")
        full = path if path.startswith("/") else "/programs/" + path
        if full not in self.programs:
            return LoadResult.NOT_FOUND
        if full.endswith("broken.urp"):
            return LoadResult.ERROR
        self._end_program()
        self.status.loaded_program = full
        return LoadResult.OK

    def load_installation(self, path: str) -> LoadResult:
        self.calls.append(f"load_installation {path}")
        full = path if path.startswith("/") else "/programs/" + path
        return LoadResult.OK if full in self.installations else LoadResult.NOT_FOUND

    def play(self) -> bool:
        self.calls.append("play")
        s = self.status
        if s.loaded_program is None or s.robot_mode != RobotMode.RUNNING or s.is_protective_stopped:
            return False
        s.runtime_state, s.is_program_running, s.is_program_paused = RuntimeState.PLAYING, True, False
        return True

    def pause(self) -> bool:
        self.calls.append("pause")
        s = self.status
        if s.runtime_state != RuntimeState.PLAYING:
            return False
        s.runtime_state, s.is_program_running, s.is_program_paused = RuntimeState.PAUSED, False, True
        return True

    def stop(self) -> bool:
        self.calls.append("stop")
        if self.status.loaded_program is None:
            return False
        self._end_program()
        return True

    def _end_program(self) -> None:
        s = self.status
        s.runtime_state, s.is_program_running, s.is_program_paused = RuntimeState.STOPPED, False, False

    # pendant
    def popup(self, text: str) -> None:
        self.popups.append(text)

    def close_popup(self) -> None:
        self.popups.clear()

    def add_to_log(self, text: str) -> None:
        self.log.append(text)

    def set_operational_mode(self, mode: str) -> bool:
        self.operational_mode = mode
        return True

    def clear_operational_mode(self) -> None:
        self.operational_mode = None

    def set_user_role(self, role: str) -> None:
        self.user_role = role


def make(version: SoftwareVersion = E_SERIES_DEFAULT, **kw: object) -> tuple[DashboardSession, FakeBackend]:
    model = "UR10e" if version.is_e_series else "UR10"
    backend = FakeBackend(ArmStatus(version=version), model_name=model)
    for k, v in kw.items():
        setattr(backend, k, v)
    _: DashboardBackend = backend  # the fake satisfies the protocol (checked by mypy)
    return DashboardSession(backend), backend


def ask(session: DashboardSession, line: str) -> str:
    """Send one command, return its one reply line without the newline."""
    out = session.receive_data(line.encode() + b"\n")
    assert out.endswith(b"\n") and out.count(b"\n") == 1, out
    return out[:-1].decode()


E, CB3 = E_SERIES_DEFAULT, CB3_DEFAULT
BOTH = pytest.mark.parametrize("version", [E, CB3], ids=["e-series", "cb3"])

# --------------------------------------------------------------------------- replies


def test_greeting() -> None:
    session, _ = make()
    assert session.greeting() == b"Connected: Universal Robots Dashboard Server\n" == GREETING
    assert not session.closed


@BOTH
def test_program_lifecycle(version: SoftwareVersion) -> None:
    s, b = make(version)
    assert ask(s, "programState") == "STOPPED <unnamed>"
    assert ask(s, "get loaded program") == "No program loaded"
    assert ask(s, "play") == "Failed to execute: play"
    assert ask(s, "stop") == "Failed to execute: stop"
    assert ask(s, "pause") == "Failed to execute: pause"
    assert ask(s, "load nothere.urp") == "File not found: nothere.urp"
    assert ask(s, "load broken.urp") == "Error while loading program: broken.urp"
    assert ask(s, "load /programs/sub/x.urp") == "Loading program: /programs/sub/x.urp"
    assert ask(s, "programState") == "STOPPED x.urp"
    assert ask(s, "load wait_program.urp") == "Loading program: wait_program.urp"
    assert b.calls[-1] == "load_program wait_program.urp"
    assert ask(s, "get loaded program") == "Loaded program: /programs/wait_program.urp"
    assert ask(s, "programState") == "STOPPED wait_program.urp"
    assert ask(s, "isProgramSaved") == "true wait_program.urp"
    assert ask(s, "play") == "Failed to execute: play"  # brakes not released
    ask(s, "brake release")
    assert ask(s, "play") == "Starting program"
    assert ask(s, "programState") == "PLAYING wait_program.urp"
    assert ask(s, "running") == "Program running: true"
    assert ask(s, "pause") == "Pausing program"
    assert ask(s, "programState") == "PAUSED wait_program.urp"
    assert ask(s, "running") == "Program running: false"
    assert ask(s, "play") == "Starting program"
    assert ask(s, "stop") == "Stopped"
    assert ask(s, "programState") == "STOPPED wait_program.urp"
    assert ask(s, "running") == "Program running: false"


def test_program_state_mapping_of_transient_states() -> None:
    s, b = make()
    b.status.loaded_program = "/programs/a.urp"
    expected = {RuntimeState.STOPPING: "STOPPED", RuntimeState.STOPPED: "STOPPED",
                RuntimeState.PLAYING: "PLAYING", RuntimeState.RESUMING: "PLAYING",
                RuntimeState.PAUSING: "PAUSED", RuntimeState.PAUSED: "PAUSED"}
    for state, word in expected.items():
        b.status.runtime_state = state
        assert ask(s, "programState") == f"{word} a.urp"


@BOTH
def test_power_and_modes(version: SoftwareVersion) -> None:
    s, b = make(version)
    assert ask(s, "robotmode") == "Robotmode: POWER_OFF"
    assert ask(s, "power on") == "Powering on"
    assert ask(s, "robotmode") == "Robotmode: IDLE"
    assert ask(s, "brake release") == "Brake releasing"
    assert ask(s, "robotmode") == "Robotmode: RUNNING"
    assert ask(s, "power on") == "Powering on"  # already running: same reply, mode unchanged
    assert ask(s, "robotmode") == "Robotmode: RUNNING"
    assert ask(s, "power off") == "Powering off"
    assert ask(s, "robotmode") == "Robotmode: POWER_OFF"
    assert ask(s, "brake release") == "Brake releasing"  # from POWER_OFF: powers on first
    assert ask(s, "robotmode") == "Robotmode: RUNNING"
    assert ask(s, "safetymode") == "Safetymode: NORMAL"
    assert ask(s, "safetystatus") == "Safetystatus: NORMAL"
    assert ask(s, "restart safety") == "Restarting safety"
    assert ask(s, "robotmode") == "Robotmode: POWER_OFF"
    assert ask(s, "close safety popup") == "closing safety popup"
    assert ask(s, "shutdown") == "Shutting down"
    assert b.calls.count("power_on") >= 3 and "shutdown" in b.calls and "close_safety_popup" in b.calls
    assert not s.closed


@BOTH
def test_every_robot_mode_name(version: SoftwareVersion) -> None:
    s, b = make(version)
    for mode in RobotMode:
        b.status.robot_mode = mode
        assert ask(s, "robotmode") == f"Robotmode: {mode.name}"


def test_safety_mode_and_status_names() -> None:
    s, b = make()
    for mode in SafetyMode:
        b.status.safety_status = mode
        assert ask(s, "safetystatus") == f"Safetystatus: {mode.name}"
        b.status.safety_mode = mode
        mode_reply = ask(s, "safetymode")
        # The 1-11 family prints its own name; the extended stops print the plain stop they are.
        plain = {SafetyMode.IMMI_EMERGENCY_STOP: "SYSTEM_EMERGENCY_STOP",
                 SafetyMode.PROFISAFE_EMERGENCY_STOP: "SYSTEM_EMERGENCY_STOP",
                 SafetyMode.PROFISAFE_WAITING_FOR_PARAMETERS: "UNDEFINED_SAFETY_MODE"}.get(mode, "SAFEGUARD_STOP")
        assert mode_reply == (f"Safetymode: {mode.name}" if mode <= 11 else f"Safetymode: {plain}")
    b.status.safety_status = SafetyMode.VALIDATE_JOINT_ID
    assert ask(s, "safetystatus") == "Safetystatus: VALIDATE_JOINT_ID"


@BOTH
def test_protective_stop_unlock(version: SoftwareVersion) -> None:
    s, b = make(version)
    ask(s, "brake release")
    b.now = 100.0
    b.protective_stop()
    assert ask(s, "safetymode") == "Safetymode: PROTECTIVE_STOP"
    b.now = 102.0
    assert ask(s, "unlock protective stop") == (
        "Cannot unlock protective stop until 5s after occurrence. "
        "Always inspect cause of protective stop before unlocking")
    assert ask(s, "safetymode") == "Safetymode: PROTECTIVE_STOP"
    b.now = 105.5
    assert ask(s, "unlock protective stop") == "Protective stop releasing"
    assert ask(s, "safetymode") == "Safetymode: NORMAL"
    assert ask(s, "robotmode") == "Robotmode: RUNNING"


@BOTH
def test_pendant_and_info(version: SoftwareVersion) -> None:
    s, b = make(version)
    assert ask(s, "popup Hello world  ") == "showing popup"
    assert b.popups == ["Hello world"]
    assert ask(s, "close popup") == "closing popup"
    assert b.popups == []
    assert ask(s, "addToLog a log line") == "Added log message"
    assert ask(s, "addToLog") == "No log message to add"
    assert ask(s, "addToLog   ") == "No log message to add"
    assert b.log == ["a log line"]
    assert ask(s, "saveLog") == "Log saved to disk"
    assert ask(s, "get serial number") == "20185500001"
    assert ask(s, "get robot model") == "UR10"  # also for the UR10e
    assert ask(s, "PolyscopeVersion") == f"URSoftware {version} (Mar 05 2024)"
    assert ask(s, "load installation default.installation") == "Loading installation: default.installation"
    assert ask(s, "load installation nope.installation") == "File not found: nope.installation"
    assert ask(s, "isProgramSaved") == "false <unnamed>"
    assert ask(s, "generate flight report controller") == "Flight Report generated with id: 1"
    assert ask(s, "generate flight report") == "Flight Report generated with id: 2"
    assert ask(s, "generate support file /programs/") == \
        "Completed successfully: /programs/support_file_3.zip"


def test_load_installation_failure() -> None:
    s, b = make()
    b.load_installation = lambda path: LoadResult.ERROR  # type: ignore[method-assign]
    assert ask(s, "load installation x.installation") == "Failed to load installation: x.installation"


def test_string_load_results_are_accepted() -> None:
    s, b = make()
    b.load_program = lambda path: "not_found"  # type: ignore[method-assign,assignment,return-value]
    assert ask(s, "load a.urp") == "File not found: a.urp"


def test_e_series_only_commands() -> None:
    s, b = make(E)
    assert ask(s, "is in remote control") == "true"
    b.remote_control = False
    assert ask(s, "is in remote control") == "false"
    b.remote_control = True
    assert ask(s, "version") == "5.15.0.114234"
    assert ask(s, "get operational mode") == "NONE"
    assert ask(s, "set operational mode automatic") == "Operational mode 'automatic' is set"
    assert b.operational_mode == "AUTOMATIC"
    assert ask(s, "get operational mode") == "AUTOMATIC"
    assert ask(s, "set operational mode MANUAL") == "Operational mode 'MANUAL' is set"
    assert ask(s, "get operational mode") == "MANUAL"
    assert ask(s, "set operational mode sideways") == "Failed setting operational mode: sideways"
    assert ask(s, "clear operational mode") == (
        "No longer controlling the operational mode. Current operational mode: 'NONE'.")
    for cb3_only in ("setUserRole none", "getUserRole"):
        assert ask(s, cb3_only) == f"could not understand: '{cb3_only}'"


def test_cb3_only_commands() -> None:
    s, b = make(CB3)
    assert ask(s, "getUserRole") == "NONE"
    assert ask(s, "setUserRole programmer") == "Setting user role: PROGRAMMER"
    assert ask(s, "getUserRole") == "PROGRAMMER"
    for role in ("OPERATOR", "NONE", "LOCKED", "RESTRICTED"):
        assert ask(s, f"setUserRole {role}") == f"Setting user role: {role}"
        assert ask(s, "getUserRole") == role
    assert ask(s, "setUserRole admin") == "Failed setting user role: admin"
    assert b.user_role == "RESTRICTED"
    for e_only in ("is in remote control", "version", "get operational mode",
                   "set operational mode manual", "clear operational mode"):
        assert ask(s, e_only) == f"could not understand: '{e_only}'"


@pytest.mark.parametrize(("version", "command", "known"), [
    (SoftwareVersion(5, 3, 0, 0), "safetystatus", False),
    (SoftwareVersion(5, 4, 0, 0), "safetystatus", True),
    (SoftwareVersion(5, 5, 9, 0), "is in remote control", False),
    (SoftwareVersion(5, 6, 0, 0), "is in remote control", True),
    (SoftwareVersion(5, 5, 0, 0), "get serial number", False),
    (SoftwareVersion(5, 6, 0, 0), "get operational mode", True),
    (SoftwareVersion(5, 7, 0, 0), "generate flight report", False),
    (SoftwareVersion(5, 8, 0, 0), "generate flight report", True),
    (SoftwareVersion(5, 0, 0, 0), "restart safety", False),
    (SoftwareVersion(5, 1, 0, 0), "restart safety", True),
    (SoftwareVersion(3, 10, 0, 0), "safetystatus", False),
    (SoftwareVersion(3, 11, 0, 0), "safetystatus", True),
    (SoftwareVersion(3, 11, 0, 0), "get robot model", False),
    (SoftwareVersion(3, 12, 0, 0), "get robot model", True),
    (SoftwareVersion(3, 6, 0, 0), "restart safety", False),
    (SoftwareVersion(3, 12, 0, 0), "generate support file /tmp", False),
    (SoftwareVersion(3, 13, 0, 0), "generate support file /tmp", True),
])
def test_version_gates(version: SoftwareVersion, command: str, known: bool) -> None:
    s, _ = make(version)
    reply = ask(s, command)
    assert reply.startswith("could not understand") is not known, reply


def test_version_change_between_reads_switches_dialect() -> None:
    s, b = make(E)
    assert ask(s, "is in remote control") == "true"
    b.status.version = CB3
    assert ask(s, "is in remote control").startswith("could not understand")
    assert ask(s, "PolyscopeVersion").startswith("URSoftware 3.15.8.106339 ")


def test_local_control_refuses_remote_only_commands() -> None:
    s, b = make(E, remote_control=False)
    for cmd in ("power on", "power off", "brake release", "play", "stop", "pause",
                "load wait_program.urp", "unlock protective stop"):
        assert ask(s, cmd) == "Not in remote control"
    assert b.calls == []  # nothing reached the arm
    assert ask(s, "robotmode") == "Robotmode: POWER_OFF"  # queries still work
    assert ask(s, "popup hi") == "showing popup"
    # URSim-like: reports local control but obeys
    s2, b2 = make(E, remote_control=False)
    s2.enforce_remote_control = False
    assert ask(s2, "power on") == "Powering on" and b2.calls == ["power_on"]
    # CB3 has no local/remote switch
    s3, _ = make(CB3, remote_control=False)
    assert ask(s3, "power on") == "Powering on"


def test_unknown_commands() -> None:
    s, _ = make()
    assert ask(s, "hello") == "could not understand: 'hello'"
    assert ask(s, "") == "could not understand: ''"
    assert ask(s, "power  on") == "could not understand: 'power  on'"
    assert ask(s, "load") == "could not understand: 'load'"  # needs a file name
    assert ask(s, "popup") == "could not understand: 'popup'"
    assert ask(s, "robotmodex") == "could not understand: 'robotmodex'"


def test_case_folding_per_dialect() -> None:
    e, b = make(E)
    assert ask(e, "ROBOTMODE") == "Robotmode: POWER_OFF"
    assert ask(e, "polyscopeversion").startswith("URSoftware 5.15")
    assert ask(e, "LOAD /programs/sub/x.urp") == "Loading program: /programs/sub/x.urp"
    assert b.calls[-1] == "load_program /programs/sub/x.urp"  # argument keeps its case
    cb3, _ = make(CB3)
    assert ask(cb3, "ROBOTMODE") == "could not understand: 'ROBOTMODE'"
    assert ask(cb3, "polyscopeversion") == "could not understand: 'polyscopeversion'"


def test_command_table_covers_the_reference() -> None:
    reference = {
        "load", "play", "stop", "pause", "quit", "shutdown", "running", "robotmode", "get loaded program",
        "popup", "close popup", "addToLog", "isProgramSaved", "programState", "PolyscopeVersion", "version",
        "setUserRole", "getUserRole", "set operational mode", "get operational mode",
        "clear operational mode", "power on", "power off", "brake release", "safetymode", "safetystatus",
        "unlock protective stop", "close safety popup", "load installation", "restart safety",
        "is in remote control", "get serial number", "get robot model", "generate flight report",
        "generate support file", "saveLog",
    }
    assert set(_COMMANDS) == reference
    assert all(callable(spec.handler) for spec in _COMMANDS.values())


# --------------------------------------------------------------------------- framing


def test_quit_closes_and_drops_the_rest() -> None:
    s, b = make()
    out = s.receive_data(b"robotmode\nquit\npower on\n")
    assert out == b"Robotmode: POWER_OFF\nDisconnected\n"
    assert s.closed
    assert s.receive_data(b"robotmode\n") == b""
    assert "power_on" not in b.calls


def test_crlf_and_blanks_tolerated() -> None:
    s, _ = make(CB3)
    assert s.receive_data(b"robotmode\r\n  running \r\n\tprogramState\t\r\n") == \
        b"Robotmode: POWER_OFF\nProgram running: false\nSTOPPED <unnamed>\n"


def test_byte_by_byte_and_coalesced() -> None:
    script = b"power on\nrobotmode\nload wait_program.urp\nprogramState\nbrake release\nplay\nrunning\n"
    whole, _ = make()
    expected = whole.receive_data(script)
    assert expected.count(b"\n") == 7
    s, _ = make()
    got = b"".join(s.receive_data(script[i:i + 1]) for i in range(len(script)))
    assert got == expected
    assert b"Robotmode: IDLE\n" in expected and b"Program running: true\n" in expected


def test_non_utf8_line() -> None:
    s, _ = make()
    out = s.receive_data(b"robot\xffmode\n\xc3\x28\nrobotmode\n")
    lines = out.split(b"\n")[:-1]
    assert len(lines) == 3
    assert lines[0].decode() == "could not understand: 'robot\ufffdmode'"
    assert lines[1].startswith(b"could not understand: '")
    assert lines[2] == b"Robotmode: POWER_OFF"


def test_overlong_line_is_answered_once_and_memory_stays_bounded() -> None:
    s, _ = make()
    assert s.receive_data(b"x" * 3000) == b""
    for _ in range(100):  # 100 KiB without a newline
        assert s.receive_data(b"y" * 1024) == b""
        assert len(s._buf) <= MAX_LINE
    out = s.receive_data(b"zzz\nrobotmode\n")
    lines = out.split(b"\n")[:-1]
    assert len(lines) == 2
    assert lines[0].startswith(b"could not understand: 'xxx") and len(lines[0]) < MAX_LINE + 64
    assert lines[1] == b"Robotmode: POWER_OFF"
    # an overlong line arriving complete in one read
    out = s.receive_data(b"a" * (MAX_LINE + 10) + b"\nrunning\n")
    assert out.count(b"\n") == 2 and out.endswith(b"Program running: false\n")


def test_line_at_the_limit_is_still_a_command() -> None:
    s, b = make()
    text = "addToLog " + "m" * (MAX_LINE - 9)
    assert len(text) == MAX_LINE
    assert ask(s, text) == "Added log message"
    assert b.log == ["m" * (MAX_LINE - 9)]


# --------------------------------------------------------------------------- real client checks
# What ur_rtde 1.6.5 and URCL do with the replies (doc sections 8.2, 8.3, 9.3), re-implemented.

def ur_rtde_polyscope_version(reply: str) -> tuple[int, int, int, int]:
    m = re.search(r"\d+.\d+.\d+.\d+", reply)  # ur_rtde's regex, "." unescaped as in its source
    assert m, "ur_rtde: PolyScopeVersion::parse failed"
    parts = re.split(r"\D", m.group(0))
    assert len(parts) == 4
    return tuple(int(p) for p in parts)  # type: ignore[return-value]


@BOTH
def test_ur_rtde_dashboard_client_sequence(version: SoftwareVersion) -> None:
    """The lines ur_rtde's DashboardClient sends, one API call after the other (doc 8.2)."""
    s, b = make(version)
    v = ur_rtde_polyscope_version(ask(s, "PolyscopeVersion"))
    assert v == (version.major, version.minor, version.bugfix, version.build)
    if v[0] == 5 and v[1] > 5:
        assert "true" in ask(s, "is in remote control")
        serial = ask(s, "get serial number")
        assert serial.isdigit() and serial.startswith("20") and len(serial) == 11
    assert "Loading program:" in ask(s, "load /programs/wait_program.urp")
    ask(s, "brake release")
    assert ask(s, "play") == "Starting program"
    assert ask(s, "stop") == "Stopped"
    assert ask(s, "play") == "Starting program"
    assert ask(s, "pause") == "Pausing program"
    assert "true" not in ask(s, "running").lower()
    for name in ("PAUSED",):
        assert name in ask(s, "programState")
    ask(s, "power on")
    ask(s, "power off")
    ask(s, "brake release")
    assert ask(s, "unlock protective stop") == "Protective stop releasing"
    assert "RUNNING" in ask(s, "robotmode")
    assert ask(s, "get robot model").startswith("UR")
    assert ask(s, "get loaded program") == "Loaded program: /programs/wait_program.urp"
    # ur_rtde looks for a capital "True"; the controller writes "true", so ur_rtde says False.
    assert "True" not in ask(s, "isProgramSaved")
    assert "NORMAL" in ask(s, "safetymode")
    assert "NORMAL" in ask(s, "safetystatus")
    for line in ("close safety popup", "restart safety", "popup hello", "close popup", "addToLog msg"):
        ask(s, line)
    assert s.receive_data(b"quit\n") == b"Disconnected\n" and s.closed


def test_ur_rtde_control_interface_sequence() -> None:
    """RTDEControlInterface's dashboard lines on a 5.6+ controller and a non-local host (doc 8.2)."""
    s, _ = make(E)
    out = s.receive_data(b"PolyscopeVersion\nget serial number\nPolyscopeVersion\nis in remote control\n")
    v1, serial, v2, remote = out.decode().split("\n")[:4]
    assert ur_rtde_polyscope_version(v1)[:2] == (5, 15) and v1 == v2
    assert serial.isdigit()
    assert "true" in remote  # else "Please enable remote control on the robot!"
    assert s.receive_data(b"stop\n") == b"Failed to execute: stop\n"  # nothing loaded


URCL_CHECKS = [  # (command, URCL regex that must match the whole reply)
    ("power off", r"Powering off"), ("robotmode", r"Robotmode: POWER_OFF"),
    ("PolyscopeVersion", r"URSoftware .*"), ("close safety popup", r"closing safety popup"),
    ("power on", r"Powering on"), ("robotmode", r"Robotmode: (IDLE|RUNNING)"),
    ("brake release", r"Brake releasing"), ("robotmode", r"Robotmode: RUNNING"),
    ("load wait_program.urp", r"(?:Loading program: ).*(?:wait_program.urp).*"),
    ("programState", r"STOPPED wait_program.urp"),
    ("play", r"Starting program"), ("programState", r"(?:PLAYING ).*"),
    ("running", r"(?:Program running: )(true)"),
    ("pause", r"Pausing program"), ("programState", r"(?:PAUSED ).*"),
    ("play", r"Starting program"), ("stop", r"Stopped"), ("programState", r"(?:STOPPED ).*"),
    ("running", r"(?:Program running: )(false)"), ("isProgramSaved", r"(?:true|false).*"),
    ("get loaded program", r"(?:Loaded program: ).*"), ("saveLog", r"Log saved to disk"),
    ("addToLog Testing Log:", r"Added log message"), ("popup Test Popup", r"showing popup"),
    ("close popup", r"closing popup"), ("safetymode", r"(?:Safetymode: ).*"),
    ("get robot model", r"(?:UR).*"), ("get serial number", r"(?:20).*"),
    ("load installation default.installation", r"(?:Loading installation: ).*(?:default.installation).*"),
    ("restart safety", r"Restarting safety"), ("robotmode", r"Robotmode: POWER_OFF"),
    ("generate flight report", r"(?:Flight Report generated with id:).*"),
    ("generate support file .", r"(?:Completed successfully:).*"),
    ("shutdown", r"Shutting down"), ("quit", r"Disconnected"),
]


@BOTH
def test_urcl_dashboard_regexes(version: SoftwareVersion) -> None:
    s, _ = make(version)
    for command, pattern in URCL_CHECKS:
        reply = ask(s, command)
        assert re.fullmatch(pattern, reply), (command, reply)
    version_text = ask(make(version)[0], "PolyscopeVersion")
    between = version_text[version_text.find(" ") + 1:version_text.find(" (")]
    assert between == str(version)
    assert s.closed


def test_urcl_e_series_regexes() -> None:
    s, _ = make(E)
    for command, pattern in [
        ("safetystatus", r"(?:Safetystatus: ).*"), ("is in remote control", r"(?:true|false)"),
        ("set operational mode AUTOMATIC", r"(?:Operational mode ).*(?:AUTOMATIC).*"),
        ("get operational mode", r"(NONE|MANUAL|AUTOMATIC)"),
        ("clear operational mode", r"(?:No longer controlling the operational mode.).*"),
    ]:
        reply = ask(s, command)
        assert re.fullmatch(pattern, reply), (command, reply)


def test_urcl_cb3_user_roles() -> None:
    s, _ = make(CB3)
    for role in ("PROGRAMMER", "OPERATOR", "NONE", "LOCKED", "RESTRICTED"):
        assert re.fullmatch(f"Setting user role: {role}", ask(s, f"setUserRole {role}"))
        assert re.fullmatch(r"(PROGRAMMER|OPERATOR|NONE|LOCKED|RESTRICTED)", ask(s, "getUserRole"))


# --------------------------------------------------------------------------- properties

def expected_reply_count(data: bytes, fold: bool, max_line: int = MAX_LINE) -> tuple[int, bool]:
    """Independent oracle: how many replies a byte stream gets, and whether it ends closed."""
    count = 0
    for line in data.split(b"\n")[:-1]:
        count += 1
        if len(line) <= max_line and _is_quit(line, fold):
            return count, True
    return count, False


def _is_quit(line: bytes, fold: bool) -> bool:
    try:
        text = line.decode("utf-8").strip()
    except UnicodeDecodeError:
        return False
    return text == "quit" or (fold and text.isascii() and text.lower() == "quit")


command_words = st.sampled_from([
    b"robotmode", b"running", b"programState", b"power on", b"brake release", b"play", b"pause", b"stop",
    b"load wait_program.urp", b"load nope.urp", b"popup hi", b"addToLog x", b"safetystatus", b"quit",
    b"PolyscopeVersion", b"get serial number", b"unlock protective stop", b"", b"\r", b"\xff\xfe",
    b"get loaded program", b"is in remote control", b"setUserRole none", b"QUIT",
])
streams = st.lists(st.one_of(command_words, st.binary(max_size=40)), max_size=25).map(b"\n".join)


@settings(max_examples=300, deadline=None)
@given(data=streams, cuts=st.lists(st.integers(min_value=0, max_value=2000), max_size=8),
       version=st.sampled_from([E, CB3]), max_line=st.sampled_from([MAX_LINE, 12]))
def test_any_bytes_any_split_one_reply_per_line(data: bytes, cuts: list[int], version: SoftwareVersion,
                                                max_line: int) -> None:
    def session() -> DashboardSession:
        s, b = make(version)
        return DashboardSession(b, max_line=max_line)

    whole = session()
    expected = whole.receive_data(data)
    count, closes = expected_reply_count(data, version.is_e_series, max_line)
    assert expected.count(b"\n") == count
    assert whole.closed is closes
    if closes:
        assert expected.endswith(b"Disconnected\n")
    # the same bytes cut anywhere give the same replies
    split = session()
    points = sorted({min(c, len(data)) for c in cuts})
    pieces = [data[a:b] for a, b in zip([0, *points], [*points, len(data)], strict=True)]
    assert b"".join(split.receive_data(p) for p in pieces) == expected
    assert split.closed is closes


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=10_000), st.integers(min_value=1, max_value=5000))
def test_random_bytes_never_raise_and_stay_bounded(data: bytes, chunk: int) -> None:
    s, _ = make()
    for i in range(0, len(data), chunk):
        out = s.receive_data(data[i:i + chunk])
        assert isinstance(out, bytes)
        assert len(s._buf) <= MAX_LINE


file_names = st.text(alphabet=st.characters(blacklist_categories=("Cs", "Cc", "Zs", "Zl", "Zp"),
                                            blacklist_characters="/\\"), min_size=1, max_size=30)


@settings(max_examples=200, deadline=None)
@given(mode=st.sampled_from(list(RobotMode)), safety=st.sampled_from(list(SafetyMode)),
       runtime=st.sampled_from(list(RuntimeState)), directory=st.sampled_from(["/programs/", "/a/b/", "/"]),
       name=file_names, running=st.booleans())
def test_state_replies_decode_back(mode: RobotMode, safety: SafetyMode, runtime: RuntimeState,
                                   directory: str, name: str, running: bool) -> None:
    """Encode arm state as replies, decode them with a small independent parser."""
    s, b = make()
    st_ = b.status
    st_.robot_mode, st_.safety_status, st_.runtime_state = mode, safety, runtime
    st_.is_program_running, st_.loaded_program = running, directory + name
    out = s.receive_data(b"robotmode\nsafetystatus\nprogramState\nrunning\nget loaded program\n").decode()
    rm, ss, ps, rn, lp = out.split("\n")[:5]
    m1 = re.fullmatch(r"Robotmode: ([A-Z_]+)", rm)
    m2 = re.fullmatch(r"Safetystatus: ([A-Z_]+)", ss)
    assert m1 and m2
    assert RobotMode[m1.group(1)] is mode
    assert SafetyMode[m2.group(1)] is safety
    word, shown = ps.split(" ", 1)
    assert shown == name
    assert word == {0: "STOPPED", 1: "STOPPED", 2: "PLAYING", 3: "PAUSED", 4: "PAUSED", 5: "PLAYING"}[runtime]
    assert rn == f"Program running: {'true' if running else 'false'}"
    assert lp == f"Loaded program: {directory}{name}"


@settings(max_examples=200, deadline=None)
@given(name=file_names)
def test_load_echoes_the_argument(name: str) -> None:
    s, b = make()
    b.programs.add("/programs/" + name)
    reply = ask(s, f"load {name}")
    assert reply == (f"Error while loading program: {name}" if name.endswith("broken.urp")
                     else f"Loading program: {name}")
