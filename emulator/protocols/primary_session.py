"""One client connection on 30001/30002/30011/30012: what to send first, what its bytes mean.

Theory of operation
-------------------
The controller speaks first: ``initial_bytes(status)`` is the version message, which every client
expects as the very first package (UR's "Client Interface" guide). After that the cell sends robot state at 10 Hz to every
connection, and robot messages (key, text, error code, ...) only where ``wants_message(type)``:
primary ports (30001, 30011) get all of them, secondary ports (30002, 30012) only the version.

Whatever the client writes is URScript text: ``receive_data(data)`` frames it with
``ScriptFramer`` and returns events in arrival order:

* ``KeywordReceived`` for controller keywords (``models.primary.KEYWORDS``: ``power on``, ``stop program``, ...),
* ``ScriptReceived`` for every complete ``def``/``sec`` program or group of bare statements,
* on read-only ports (30011/30012) ``InputRejected`` instead of both (UR documents the
  ports, not what they do with script; the cell may answer with C210 where the port takes error codes),
* ``ScriptDiscarded`` + ``CloseConnection`` when unfinished text exceeds the size cap (a client
  streaming megabytes without ever closing a line or a block): after dropping part of a block
  the rest of the stream cannot be told from statements, so the only safe answer is to close.

``receive_data(b"")`` means the peer closed: a last line without newline still runs (the
controller executes what it received even if the peer closes right away), an open block is
reported as ``ScriptDiscarded``. After close or overflow all input is ignored.

State transitions (the input is what ``receive_data`` was given):

    OPEN   --data-->     OPEN
    OPEN   --eof-->      CLOSED
    OPEN   --overflow--> CLOSED
    CLOSED --data/eof--> CLOSED   (ignored)

``ScriptInput`` is the same machine without the primary-specific parts; the real-time session
(30003/30013) uses it too.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import Enum

from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols.primary import MessageType, encode_version_message
from urhil.emulator.protocols.script_framing import DEFAULT_MAX_PENDING, Program, ScriptFramer
from urhil.models.ports import PORTS
from urhil.models.primary import KEYWORDS


@dataclass(frozen=True, slots=True)
class ScriptReceived:
    program: Program


@dataclass(frozen=True, slots=True)
class KeywordReceived:
    keyword: str  # normalised: single spaces, e.g. "set robotmode run"


@dataclass(frozen=True, slots=True)
class InputRejected:
    text: str  # the program or keyword a read-only port refused


@dataclass(frozen=True, slots=True)
class ScriptDiscarded:
    reason: str  # "too large" | "incomplete at close"
    size: int  # bytes dropped


@dataclass(frozen=True, slots=True)
class CloseConnection:
    reason: str


Event = ScriptReceived | KeywordReceived | InputRejected | ScriptDiscarded | CloseConnection

# URCL / ROS 2 keywords and python-urx's CB2-era toggles. Any other "set ..."/"power ..."
# line is reported as a keyword as well; the arm treats unknown ones as no-ops.
CONTROLLER_KEYWORDS = KEYWORDS | {"set sim", "set real"}
_KEYWORD_LIKE = re.compile(r"(?:set|power)(?: [a-z_]+)+")


def controller_keyword(line: str) -> str | None:
    """The normalised keyword if ``line`` is one, else None (it is URScript)."""
    words = " ".join(line.split())
    if words in CONTROLLER_KEYWORDS or _KEYWORD_LIKE.fullmatch(words):
        return words
    return None


def _is_keyword(line: str) -> bool:
    return controller_keyword(line) is not None


class State(Enum):
    OPEN = "open"
    CLOSED = "closed"


_TRANSITIONS: dict[tuple[State, str], State] = {
    (State.OPEN, "data"): State.OPEN,
    (State.OPEN, "eof"): State.CLOSED,
    (State.OPEN, "overflow"): State.CLOSED,
    (State.CLOSED, "data"): State.CLOSED,
    (State.CLOSED, "eof"): State.CLOSED,
}


class ScriptInput:
    """Client-to-controller half of a script-accepting port (30001/30002/30003 and read-only twins)."""

    def __init__(self, readonly: bool, max_pending: int = DEFAULT_MAX_PENDING) -> None:
        self.readonly = readonly
        self.state = State.OPEN
        self._framer = ScriptFramer(max_pending, standalone=_is_keyword)

    @property
    def closed(self) -> bool:
        return self.state is State.CLOSED

    def receive_data(self, data: bytes) -> list[Event]:
        if self.state is State.CLOSED:
            return []
        if not data:
            return self._eof()
        events = self._events(self._framer.feed(data))
        if self._framer.overflowed:
            self._move("overflow")
            events.append(ScriptDiscarded("too large", self._framer.max_pending))
            events.append(CloseConnection("script text exceeds the size limit"))
        else:
            self._move("data")
        return events

    def _eof(self) -> list[Event]:
        events = self._events(self._framer.finish())
        dropped = self._framer.discard()
        if dropped:
            events.append(ScriptDiscarded("incomplete at close", dropped))
        self._move("eof")
        return events

    def _move(self, what: str) -> None:
        self.state = _TRANSITIONS[(self.state, what)]

    def _events(self, programs: list[Program]) -> list[Event]:
        events: list[Event] = []
        for p in programs:
            keyword = controller_keyword(p.text) if p.kind == "statements" and p.text.count("\n") == 1 else None
            if self.readonly:
                events.append(InputRejected(keyword or p.text))
            elif keyword is not None:
                events.append(KeywordReceived(keyword))
            else:
                events.append(ScriptReceived(p))
        return events


class PortKind(Enum):
    # value: (port, read-only, receives every robot message)
    PRIMARY = (PORTS["primary"], False, True)
    SECONDARY = (PORTS["secondary"], False, False)
    PRIMARY_READONLY = (PORTS["primary_ro"], True, True)
    SECONDARY_READONLY = (PORTS["secondary_ro"], True, False)

    @property
    def port(self) -> int:
        return self.value[0]

    @property
    def readonly(self) -> bool:
        return self.value[1]


class PrimarySession(ScriptInput):
    def __init__(self, kind: PortKind, max_pending: int = DEFAULT_MAX_PENDING) -> None:
        super().__init__(kind.readonly, max_pending)
        self.kind = kind

    def initial_bytes(self, status: ArmStatus) -> bytes:
        return encode_version_message(status)

    def wants_message(self, message_type: int) -> bool:
        """Whether a robot message of this sub-type (``MessageType``) goes to this connection."""
        return self.kind.value[2] or message_type == MessageType.VERSION
