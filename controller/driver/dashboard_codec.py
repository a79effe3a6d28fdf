"""Dashboard client codec and session (port 29999), sans-IO.

Theory of operation
-------------------
The server greets with one line, then answers each ``\\n``-terminated command with exactly one
line, in order. ``DashboardSession`` keeps the queue of commands awaiting their reply and turns
received bytes into ``Greeting`` / ``Reply`` events (a reply is paired with its command).
``quit`` is answered with ``Disconnected`` and the server closes; the session moves to CLOSED.
A line longer than ``MAX_LINE`` without a newline is a fatal ``ProtocolError``; a line that
arrives with nothing outstanding is a non-fatal one (it is dropped).

``EXPECTED`` lists what a successful reply to each state-changing command looks like, and the
``parse_*`` helpers read the state queries; none of them raises on odd text (they return None).
"""

from __future__ import annotations

import re
from collections import deque
from dataclasses import dataclass, field
from enum import Enum

from urhil.controller.driver.enums import ProgramState, RobotMode, SafetyMode
from urhil.models import dashboard as ur

MAX_LINE = 4096
GREETING_PREFIX = ur.GREETING_HEAD


class State(Enum):
    AWAIT_GREETING = "AWAIT_GREETING"
    READY = "READY"
    CLOSED = "CLOSED"


# (state, event) -> next state
TRANSITIONS: dict[tuple[State, str], State] = {
    (State.AWAIT_GREETING, "greeting"): State.READY,
    (State.READY, "reply"): State.READY,
    (State.READY, "disconnected"): State.CLOSED,
}


def _reply_pattern(text: str) -> re.Pattern[str]:
    """The reply in full; one ending in ": " is followed by the command's argument."""
    return re.compile(re.escape(text) + (".*" if text.endswith(": ") else ""))


# Command (or its first word(s)) -> regex a successful reply matches in full.
EXPECTED: dict[str, re.Pattern[str]] = {k: _reply_pattern(ur.REPLY_OK[k]) for k in (
    "power on", "power off", "brake release", "unlock protective stop", "close safety popup", "restart safety",
    "play", "stop", "pause", "load", "quit", "close popup", "popup", "addToLog")}


def expected_for(command: str) -> re.Pattern[str] | None:
    if command in EXPECTED:
        return EXPECTED[command]
    head = command.split(" ", 1)[0]
    return EXPECTED.get(head) if head in ("load", "popup", "addToLog") else None


@dataclass(slots=True)
class Greeting:
    text: str


@dataclass(slots=True)
class Reply:
    command: str
    text: str

    @property
    def ok(self) -> bool:
        pat = expected_for(self.command)
        return pat is None or pat.fullmatch(self.text) is not None


@dataclass(slots=True)
class ProtocolError:
    reason: str
    fatal: bool = True


Event = Greeting | Reply | ProtocolError


@dataclass
class DashboardSession:
    state: State = State.AWAIT_GREETING
    pending: deque[str] = field(default_factory=deque)
    _buf: bytearray = field(default_factory=bytearray)

    def send(self, command: str) -> bytes:
        if "\n" in command or "\r" in command:
            raise ValueError("a dashboard command is one line")
        if self.state is State.CLOSED:
            raise ValueError("the dashboard session is closed")
        self.pending.append(command)
        return command.encode("latin-1", "replace") + b"\n"

    def receive_data(self, data: bytes) -> list[Event]:
        if self.state is State.CLOSED:
            return []
        self._buf += data
        events: list[Event] = []
        while self.state is not State.CLOSED:
            i = self._buf.find(b"\n")
            if i < 0:
                if len(self._buf) > MAX_LINE:
                    self.state = State.CLOSED
                    events.append(ProtocolError(f"line longer than {MAX_LINE} bytes"))
                break
            line = self._buf[:i].decode("latin-1").rstrip("\r\t ")
            del self._buf[:i + 1]
            events.append(self._line(line))
        return events

    def _line(self, line: str) -> Event:
        if self.state is State.AWAIT_GREETING:
            self.state = TRANSITIONS[(self.state, "greeting")]
            return Greeting(line)
        if not self.pending:
            return ProtocolError(f"unsolicited line {line!r}", fatal=False)
        cmd = self.pending.popleft()
        event = "disconnected" if cmd == "quit" and line == ur.REPLY_OK["quit"] else "reply"
        self.state = TRANSITIONS[(self.state, event)]
        return Reply(cmd, line)


# ----------------------------------------------------------------------------------------- parsers


def _enum_after(prefix: str, text: str, enum: type[Enum]) -> Enum | None:
    prefix = prefix.rstrip()  # a missing blank after the colon is forgiven
    if not text.startswith(prefix):
        return None
    name = text[len(prefix):].strip()
    if name == "VALIDATE_JOINT":
        name = "VALIDATE_JOINT_ID"
    return enum.__members__.get(name)


def parse_robot_mode(text: str) -> RobotMode | None:
    return _enum_after(ur.ROBOT_MODE, text, RobotMode)  # type: ignore[return-value]


def parse_safety_mode(text: str) -> SafetyMode | None:
    return _enum_after(ur.SAFETY_MODE, text, SafetyMode)  # type: ignore[return-value]


def parse_safety_status(text: str) -> SafetyMode | None:
    return _enum_after(ur.SAFETY_STATUS, text, SafetyMode)  # type: ignore[return-value]


def parse_program_state(text: str) -> tuple[ProgramState, str] | None:
    word, _, name = text.partition(" ")
    state = ProgramState.__members__.get(word)
    return None if state is None else (state, name)


_VERSION = re.compile(re.escape(ur.POLYSCOPE_VERSION) + r"(\d+(?:\.\d+){1,3})")


def parse_polyscope_version(text: str) -> tuple[int, ...] | None:
    m = _VERSION.match(text)
    return None if m is None else tuple(int(x) for x in m.group(1).split("."))


def parse_bool(text: str) -> bool | None:
    t = text.strip().lower()
    if t.endswith("true"):
        return True
    if t.endswith("false"):
        return False
    return None
