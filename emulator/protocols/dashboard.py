"""Dashboard server (TCP 29999) as a sans-IO session.

Theory of operation
-------------------
The dashboard server is line based. The server speaks first (``greeting()``), then answers every
``\\n``-terminated command line with exactly one ``\\n``-terminated reply line, in order, until the
client sends ``quit``. One ``DashboardSession`` is one connection::

    bytes in -> framer (split on \\n, lines capped at MAX_LINE bytes)
             -> decode UTF-8 + strip (so "\\r\\n" and stray blanks are tolerated)
             -> look up in the dialect (exact name, else longest "name " prefix)
             -> handler: reads backend.status / calls the backend, formats the reply
             -> reply bytes out

``_COMMANDS`` is the command table: wire name -> (handler, first CB3 version, first e-Series version,
argument kind, needs remote control). A session compiles it once per controller software version into
a ``_Dialect`` holding only the commands that version has; everything else (unknown words, garbage,
commands of the other series) gets the same ``could not understand: '<line>'`` reply the real server
gives an unknown command. The e-Series dialect matches command words case-insensitively, CB3's exactly.

Framer states (``_TRANSITIONS``): OPEN answers lines; a line growing past MAX_LINE without a ``\\n``
moves to DISCARDING, which drops bytes (memory stays bounded) until the ``\\n`` and then answers that
one overlong line with one error reply; ``quit`` moves to CLOSED, after which every byte is ignored and
the transport closes the socket once it has sent the ``Disconnected`` reply.

The session changes no arm state itself: power, brakes, programs and protective stops belong to the
backend (the emulated arm), including their delays and refusals. The session only parses, calls and
formats, which includes the wire names of robot mode, safety mode/status and program state.

Reply strings follow UR's "Dashboard Server" guides (CB-Series and e-Series), as ``models.dashboard``
holds them, and what ur_client_library, ur_rtde and the ROS drivers match them against. Wording no
client pins down is marked [U] next to its constant.
"""

from __future__ import annotations

import enum
import posixpath
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Literal, Protocol

from urhil.emulator.arm.enums import RobotMode, RuntimeState, SafetyMode
from urhil.emulator.arm.status import ArmStatus
from urhil.models import dashboard as ur
from urhil.models.safety import MODE_OF_STATUS
from urhil.models.series import SoftwareVersion

GREETING = (ur.GREETING + "\n").encode()
MAX_LINE = 4096  # bytes; a real client never sends more than a path or a popup text
BUILD_DATE = "Mar 05 2024"  # [U] the "(date)" tail of PolyscopeVersion; no client reads it

USER_ROLES = frozenset({"PROGRAMMER", "OPERATOR", "NONE", "LOCKED", "RESTRICTED"})
OPERATIONAL_MODES = frozenset({"MANUAL", "AUTOMATIC"})


class LoadResult(enum.StrEnum):  # a str: a backend may also return "ok" / "not_found" / "error"
    OK = "ok"
    NOT_FOUND = "not_found"
    ERROR = "error"  # e.g. the installation needs a safety confirmation


class DashboardBackend(Protocol):
    """What the session needs from the arm. State semantics (delays, refusals) live behind it."""

    @property
    def status(self) -> ArmStatus: ...
    @property
    def model_name(self) -> str: ...  # "UR10" / "UR10e"
    @property
    def remote_control(self) -> bool: ...  # e-Series local/remote switch
    @property
    def operational_mode(self) -> str | None: ...  # "MANUAL" / "AUTOMATIC", None = not set
    @property
    def user_role(self) -> str: ...  # CB3: one of USER_ROLES

    def power_on(self) -> None: ...
    def power_off(self) -> None: ...
    def brake_release(self) -> None: ...
    def unlock_protective_stop(self) -> bool: ...  # False: refused (within 5 s of the stop)
    def close_safety_popup(self) -> None: ...
    def restart_safety(self) -> None: ...
    def shutdown(self) -> None: ...
    def load_program(self, path: str) -> LoadResult: ...  # resolves relative paths itself
    def load_installation(self, path: str) -> LoadResult: ...
    def play(self) -> bool: ...
    def pause(self) -> bool: ...
    def stop(self) -> bool: ...
    def popup(self, text: str) -> None: ...
    def close_popup(self) -> None: ...
    def add_to_log(self, text: str) -> None: ...
    def set_operational_mode(self, mode: str) -> bool: ...  # mode in OPERATIONAL_MODES
    def clear_operational_mode(self) -> None: ...
    def set_user_role(self, role: str) -> None: ...  # role in USER_ROLES


# --------------------------------------------------------------------------- reply formatting

def _line(text: str) -> bytes:
    if "\n" in text:  # only possible through a backend string; a reply must stay one line
        text = text.replace("\n", " ")
    return (text + "\n").encode("utf-8", "replace")


def _unknown(text: str) -> bytes:
    return _line(f"{ur.UNKNOWN}: '{text}'")  # [U] tail after "could not understand"


# [X] third-party reading of UR's e-Series dashboard manual; only sent when enforcing local mode.
NOT_IN_REMOTE_CONTROL = b"Not in remote control\n"
UNLOCK_REFUSED_TEXT = ur.UNLOCK_REFUSED  # [X]

_ROBOTMODE = {int(m): _line(f"{ur.ROBOT_MODE}{m.name}") for m in RobotMode}

# Safety status names, 1-22. 10 is printed as UR's enum spells it (URCL datatypes.h); the ROS 2
# node's "VALIDATE_JOINT" key is [U] for the wire.
_SAFETYSTATUS = {int(m): _line(f"{ur.SAFETY_STATUS}{m.name}") for m in SafetyMode}
_SAFETYMODE = {int(m): _line(f"{ur.SAFETY_MODE}{MODE_OF_STATUS.get(m, m).name}") for m in SafetyMode}
_SAFETY_UNDEFINED = int(SafetyMode.UNDEFINED_SAFETY_MODE)

# programState reports the requested end state: PAUSING already reads PAUSED (clients poll for it).
_STOPPED, _PLAYING, _PAUSED = (s.name for s in ur.ProgramState)
_PROGRAM_STATE = {
    int(RuntimeState.STOPPING): _STOPPED, int(RuntimeState.STOPPED): _STOPPED,
    int(RuntimeState.PLAYING): _PLAYING, int(RuntimeState.RESUMING): _PLAYING,
    int(RuntimeState.PAUSING): _PAUSED, int(RuntimeState.PAUSED): _PAUSED,
}
UNNAMED = "<unnamed>"  # [X] programState / isProgramSaved with nothing loaded


def _program_name(path: str | None) -> str:
    """The file name without directory, as programState prints it."""
    return (posixpath.basename(path) or UNNAMED) if path else UNNAMED


# --------------------------------------------------------------------------- handlers
# Each takes (session, argument) and returns the whole reply line as bytes.

Handler = Callable[["DashboardSession", str], bytes]


def _static(reply: str, action: Callable[[DashboardBackend], object] | None = None) -> Handler:
    line = _line(reply)

    def handler(s: DashboardSession, _arg: str) -> bytes:
        if action is not None:
            action(s.backend)
        return line

    return handler


def _checked(ok: str, failed: str, action: Callable[[DashboardBackend], bool]) -> Handler:
    ok_line, failed_line = _line(ok), _line(failed)
    return lambda s, _arg: ok_line if action(s.backend) else failed_line


def _loader(ok: str, not_found: str, error: str,
            action: Callable[[DashboardBackend, str], LoadResult]) -> Handler:
    formats = {LoadResult.OK: ok, LoadResult.NOT_FOUND: not_found, LoadResult.ERROR: error}
    return lambda s, arg: _line(formats.get(action(s.backend, arg), error) + arg)


def _robotmode(s: DashboardSession, _arg: str) -> bytes:
    mode = s.backend.status.robot_mode
    return _ROBOTMODE.get(mode) or _line(f"Robotmode: {mode}")


def _safetymode(s: DashboardSession, _arg: str) -> bytes:
    return _SAFETYMODE.get(s.backend.status.safety_mode) or _SAFETYMODE[_SAFETY_UNDEFINED]


def _safetystatus(s: DashboardSession, _arg: str) -> bytes:
    return _SAFETYSTATUS.get(s.backend.status.safety_status) or _SAFETYSTATUS[_SAFETY_UNDEFINED]


def _program_state(s: DashboardSession, _arg: str) -> bytes:
    st = s.backend.status
    return _line(f"{_PROGRAM_STATE.get(st.runtime_state, _STOPPED)} {_program_name(st.loaded_program)}")


_RUNNING = {True: _line(f"{ur.PROGRAM_RUNNING}true"), False: _line(f"{ur.PROGRAM_RUNNING}false")}
_TRUE_FALSE = {True: _line("true"), False: _line("false")}


def _running(s: DashboardSession, _arg: str) -> bytes:
    return _RUNNING[bool(s.backend.status.is_program_running)]


def _loaded_program(s: DashboardSession, _arg: str) -> bytes:
    path = s.backend.status.loaded_program
    return _line(f"{ur.LOADED_PROGRAM}{path}") if path else _line("No program loaded")


def _is_program_saved(s: DashboardSession, _arg: str) -> bytes:
    # The emulator never edits a program, so a loaded one is always saved. [U] nothing loaded.
    path = s.backend.status.loaded_program
    return _line(f"{'true' if path else 'false'} {_program_name(path)}")


def _polyscope_version(s: DashboardSession, _arg: str) -> bytes:
    return s.dialect.polyscope_version


def _version(s: DashboardSession, _arg: str) -> bytes:
    return _line(str(s.dialect.version))  # [U] bare number


def _remote(s: DashboardSession, _arg: str) -> bytes:
    return _TRUE_FALSE[bool(s.backend.remote_control)]


def _serial(s: DashboardSession, _arg: str) -> bytes:
    return _line(s.backend.status.serial_number)


def _model(s: DashboardSession, _arg: str) -> bytes:
    # [X] the e-Series server names the arm without the series suffix ("UR10" for a UR10e).
    name = s.backend.model_name
    if name[-1:] == "e" and name[2:-1].isdigit():
        name = name[:-1]
    return _line(name)


def _popup(s: DashboardSession, arg: str) -> bytes:
    s.backend.popup(arg)
    return _line(ur.REPLY_OK["popup"])


def _add_to_log(s: DashboardSession, arg: str) -> bytes:
    if not arg:
        return b"No log message to add\n"
    s.backend.add_to_log(arg)
    return _line(ur.REPLY_OK["addToLog"])


def _set_user_role(s: DashboardSession, arg: str) -> bytes:
    role = arg.upper()  # any case accepted; printed upper-case as a real CB3 does [X]
    if role not in USER_ROLES:
        return _line(f"Failed setting user role: {arg}")  # [U]
    s.backend.set_user_role(role)
    return _line(f"Setting user role: {role}")


def _get_user_role(s: DashboardSession, _arg: str) -> bytes:
    return _line(s.backend.user_role)


def _set_operational_mode(s: DashboardSession, arg: str) -> bytes:
    mode = arg.upper()
    if mode in OPERATIONAL_MODES and s.backend.set_operational_mode(mode):
        return _line(f"Operational mode '{arg}' is set")  # [U] wording; URCL only needs the arg in it
    return _line(f"Failed setting operational mode: {arg}")  # [U]


def _get_operational_mode(s: DashboardSession, _arg: str) -> bytes:
    return _line(s.backend.operational_mode or "NONE")


def _clear_operational_mode(s: DashboardSession, _arg: str) -> bytes:
    s.backend.clear_operational_mode()
    mode = s.backend.operational_mode or "NONE"
    return _line(f"No longer controlling the operational mode. Current operational mode: '{mode}'.")


def _flight_report(s: DashboardSession, _arg: str) -> bytes:
    s.reports += 1
    return _line(f"Flight Report generated with id: {s.reports}")  # [U] id format


def _support_file(s: DashboardSession, arg: str) -> bytes:
    s.reports += 1
    return _line(f"Completed successfully: {arg.rstrip('/')}/support_file_{s.reports}.zip")  # [U] name


def _quit(s: DashboardSession, _arg: str) -> bytes:
    s.close()
    return _line(ur.REPLY_OK["quit"])


# --------------------------------------------------------------------------- command table

Arg = Literal["none", "required", "optional"]  # "optional": bare name allowed, argument ""
V = tuple[int, ...] | None  # first version with the command; None: the series never had it


@dataclass(frozen=True, slots=True)
class _Spec:
    handler: Handler
    cb3: V
    e_series: V
    arg: Arg = "none"
    remote: bool = False  # refused on an e-Series in local control


_OK = ur.REPLY_OK
# First versions from URCL's command tables; where old and new tables disagree the
# older (more permissive) bound is kept, as the real controllers at the default versions have both.
_COMMANDS: dict[str, _Spec] = {
    "load": _Spec(_loader(_OK["load"], ur.FILE_NOT_FOUND, "Error while loading program: ",
                          lambda b, a: b.load_program(a)), (1, 4), (5, 0), "required", True),
    "play": _Spec(_checked(_OK["play"], ur.FAILED_TO_EXECUTE + "play", lambda b: b.play()),
                  (1, 4), (5, 0), remote=True),
    "stop": _Spec(_checked(_OK["stop"], ur.FAILED_TO_EXECUTE + "stop", lambda b: b.stop()),
                  (1, 4), (5, 0), remote=True),
    "pause": _Spec(_checked(_OK["pause"], ur.FAILED_TO_EXECUTE + "pause", lambda b: b.pause()),
                   (1, 4), (5, 0), remote=True),
    "quit": _Spec(_quit, (1, 4), (5, 0)),
    "shutdown": _Spec(_static(_OK["shutdown"], lambda b: b.shutdown()), (1, 4), (5, 0)),
    "running": _Spec(_running, (1, 6), (5, 0)),
    "robotmode": _Spec(_robotmode, (1, 6), (5, 0)),
    "get loaded program": _Spec(_loaded_program, (1, 6), (5, 0)),
    "popup": _Spec(_popup, (1, 6), (5, 0), "required"),
    "close popup": _Spec(_static(_OK["close popup"], lambda b: b.close_popup()), (1, 6), (5, 0)),
    "addToLog": _Spec(_add_to_log, (1, 8), (5, 0), "optional"),
    "isProgramSaved": _Spec(_is_program_saved, (1, 8), (5, 0)),
    "programState": _Spec(_program_state, (1, 8), (5, 0)),
    "PolyscopeVersion": _Spec(_polyscope_version, (1, 8), (5, 0)),
    "version": _Spec(_version, None, (5, 0)),
    "setUserRole": _Spec(_set_user_role, (1, 8), None, "required"),
    "getUserRole": _Spec(_get_user_role, (1, 8), None),
    "set operational mode": _Spec(_set_operational_mode, None, (5, 0), "required"),
    "get operational mode": _Spec(_get_operational_mode, None, (5, 6)),
    "clear operational mode": _Spec(_clear_operational_mode, None, (5, 0)),
    "power on": _Spec(_static(_OK["power on"], lambda b: b.power_on()), (3, 0), (5, 0), remote=True),
    "power off": _Spec(_static(_OK["power off"], lambda b: b.power_off()), (3, 0), (5, 0), remote=True),
    "brake release": _Spec(_static(_OK["brake release"], lambda b: b.brake_release()), (3, 0), (5, 0),
                           remote=True),
    "safetymode": _Spec(_safetymode, (3, 0), (5, 0)),
    "safetystatus": _Spec(_safetystatus, (3, 11), (5, 4)),
    "unlock protective stop": _Spec(
        _checked(_OK["unlock protective stop"], UNLOCK_REFUSED_TEXT, lambda b: b.unlock_protective_stop()),
        (3, 1), (5, 0), remote=True),
    "close safety popup": _Spec(_static(_OK["close safety popup"], lambda b: b.close_safety_popup()),
                                (3, 1), (5, 0)),
    "load installation": _Spec(
        _loader(_OK["load installation"], ur.FILE_NOT_FOUND, "Failed to load installation: ",
                lambda b, a: b.load_installation(a)), (3, 2), (5, 0), "required"),
    "restart safety": _Spec(_static(_OK["restart safety"], lambda b: b.restart_safety()), (3, 7), (5, 1)),
    "is in remote control": _Spec(_remote, None, (5, 6)),
    "get serial number": _Spec(_serial, (3, 12), (5, 6)),
    "get robot model": _Spec(_model, (3, 12), (5, 6)),
    "generate flight report": _Spec(_flight_report, (3, 13), (5, 8), "optional"),
    "generate support file": _Spec(_support_file, (3, 13), (5, 8), "required"),
    "saveLog": _Spec(_static(_OK["saveLog"]), (1, 8), (5, 0)),
}


@dataclass(frozen=True, slots=True)
class _Dialect:
    """The command table compiled for one software version."""

    version: SoftwareVersion
    e_series: bool
    fold: bool  # match command words case-insensitively (e-Series) [X]
    exact: dict[str, _Spec]  # whole (stripped) line -> command without argument
    prefixed: tuple[tuple[str, _Spec], ...]  # "name " -> command with argument, longest first
    polyscope_version: bytes


@lru_cache(maxsize=32)
def _dialect(version: SoftwareVersion, build_date: str) -> _Dialect:
    e = version.is_e_series
    fold = e
    exact: dict[str, _Spec] = {}
    prefixed: list[tuple[str, _Spec]] = []
    for name, spec in _COMMANDS.items():
        if not version.at_least(spec.cb3, spec.e_series):
            continue
        key = name.lower() if fold else name
        if spec.arg != "required":
            exact[key] = spec
        if spec.arg != "none":
            prefixed.append((key + " ", spec))
    prefixed.sort(key=lambda p: -len(p[0]))  # "load installation " before "load "
    return _Dialect(version, e, fold, exact, tuple(prefixed),
                    _line(f"{ur.POLYSCOPE_VERSION}{version} ({build_date})"))


# --------------------------------------------------------------------------- session

class _State(enum.Enum):
    OPEN = "open"
    DISCARDING = "discarding"  # inside a line longer than the cap
    CLOSED = "closed"


_TRANSITIONS: dict[tuple[_State, str], _State] = {
    (_State.OPEN, "line"): _State.OPEN,
    (_State.OPEN, "overflow"): _State.DISCARDING,
    (_State.OPEN, "quit"): _State.CLOSED,
    (_State.DISCARDING, "quit"): _State.CLOSED,
    (_State.DISCARDING, "overflow"): _State.DISCARDING,
    (_State.DISCARDING, "line"): _State.OPEN,  # the overlong line ended: one error reply
}


class DashboardSession:
    """One dashboard connection: bytes in, reply bytes out. Never raises on client input."""

    def __init__(self, backend: DashboardBackend, *, enforce_remote_control: bool = True,
                 build_date: str = BUILD_DATE, max_line: int = MAX_LINE) -> None:
        self.backend: DashboardBackend = backend
        # A real e-Series in local mode refuses the remote-only commands; URSim reports
        # "is in remote control: false" yet obeys everything (URCL CI), hence the switch.
        self.enforce_remote_control = enforce_remote_control
        self.reports = 0  # flight reports / support files generated on this connection
        self._build_date = build_date
        self._max_line = max_line
        self._state = _State.OPEN
        self._buf = bytearray()
        self._head = b""  # first max_line bytes of an overlong line, for its error reply
        self.dialect = _dialect(backend.status.version, build_date)

    @property
    def closed(self) -> bool:
        return self._state is _State.CLOSED

    def greeting(self) -> bytes:
        return GREETING

    def close(self) -> None:
        self._event("quit")
        self._buf.clear()

    def receive_data(self, data: bytes) -> bytes:
        """Feed received bytes; return the replies to every line completed by them."""
        if self._state is _State.CLOSED or not data:
            return b""
        version = self.backend.status.version
        # The arm may be reconfigured to another software version while a client stays connected.
        if version is not self.dialect.version and version != self.dialect.version:
            self.dialect = _dialect(version, self._build_date)
        buf = self._buf
        if b"\n" not in data:
            buf += data
            self._check_overflow()
            return b""
        lines: list[bytes] | list[bytearray]
        if buf:
            buf += data
            lines = buf.split(b"\n")
        else:
            lines = data.split(b"\n")
        tail = lines.pop()
        out: list[bytes] = []
        for raw in lines:
            if self._state is _State.DISCARDING:
                out.append(_unknown(self._head.decode("utf-8", "replace").strip()))
                self._head = b""
                self._event("line")
            elif len(raw) > self._max_line:
                out.append(_unknown(raw[: self._max_line].decode("utf-8", "replace").strip()))
            else:
                out.append(self._answer(raw))
                if self._state is _State.CLOSED:
                    return b"".join(out)  # bytes after quit are never read by a real server
        buf.clear()
        buf += tail
        self._check_overflow()
        return b"".join(out)

    def _event(self, event: str) -> None:
        self._state = _TRANSITIONS.get((self._state, event), self._state)

    def _check_overflow(self) -> None:
        buf = self._buf
        if len(buf) > self._max_line:
            if self._state is _State.OPEN:
                self._head = bytes(buf[: self._max_line])
            self._event("overflow")
            buf.clear()

    def _answer(self, raw: bytes | bytearray) -> bytes:
        try:
            text = raw.decode("utf-8").strip()
        except UnicodeDecodeError:
            return _unknown(raw.decode("utf-8", "replace").strip())
        d = self.dialect
        # ASCII-only folding keeps offsets equal between key and text for the argument slice.
        key = text.lower() if d.fold and text.isascii() else text
        spec = d.exact.get(key)
        arg = ""
        if spec is None:
            for prefix, candidate in d.prefixed:
                if key.startswith(prefix):
                    spec, arg = candidate, text[len(prefix):].strip()
                    break
            else:
                return _unknown(text)
        if (spec.remote and d.e_series and self.enforce_remote_control
                and not self.backend.remote_control):
            return NOT_IN_REMOTE_CONTROL
        return spec.handler(self, arg)
