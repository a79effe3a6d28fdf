"""RTDE client codec and session, sans-IO: bytes in -> events out, requests in -> bytes out.

Theory of operation
-------------------
A package is ``uint16 size (incl. the 3 header bytes), uint8 type, payload``, big-endian. The
client drives a lock-step handshake: it sends one request (V, v, O, I, S or P) and waits for the
reply of the same type before the next one; data (U) and text messages (M) need no reply.

``RtdeClientSession`` tracks the state (SETUP -> STARTED on an accepted S, back to SETUP on an
accepted P, CLOSED on a fatal error) in ``TRANSITIONS`` and refuses requests that ``ALLOWED``
does not list for the state (that is a bug of the caller, so it raises ``RtdeUsageError``). Bytes
from the controller never raise: malformed framing yields a fatal ``ProtocolError`` (close the
connection), a package that does not fit its recipe a non-fatal one (the package is dropped).

Protocol 1 differs from 2 in three places: O carries no frequency, the O reply and the output
data packages carry no recipe id, and text messages are ``level, text``. The session starts in
protocol 1 and switches to 2 when a V(2) request is accepted.

Decoding is on the hot path (500 Hz per arm): each recipe precompiles one ``struct.Struct`` and
a list of (name, start, stop) slices; a package becomes one dict of typed values (vectors as
tuples) plus the host arrival time the caller passes in.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum

from urhil.models.rtde import HEADER, TYPES, MessageLevel, PackageType
from urhil.models.rtde import MAX_PACKAGE_SIZE as MAX_PACKAGE

_U8 = struct.Struct(">B")
_U16 = struct.Struct(">H")
_F64 = struct.Struct(">d")
_VERSION = struct.Struct(">IIII")
_DATA = PackageType.DATA_PACKAGE

# Text message levels.
EXCEPTION, ERROR, WARNING, INFO = MessageLevel


class RtdeUsageError(Exception):
    """A request the session cannot send in its state (a bug of the caller)."""


class State(Enum):
    SETUP = "SETUP"
    STARTED = "STARTED"
    CLOSED = "CLOSED"


# Requests the client may send in each state (U = input data, M = log message).
ALLOWED: dict[State, frozenset[str]] = {
    State.SETUP: frozenset("VvOISUM"),
    State.STARTED: frozenset("PUM"),
    State.CLOSED: frozenset(),
}
# (state, reply type, accepted) -> next state; replies not listed keep the state.
TRANSITIONS: dict[tuple[State, str, bool], State] = {
    (State.SETUP, "S", True): State.STARTED,
    (State.STARTED, "P", True): State.SETUP,
}
_NEEDS_REPLY = frozenset("VvOISP")


class Recipe:
    """One output or input recipe: names, types and a precompiled codec."""

    __slots__ = ("recipe_id", "names", "types", "with_id", "_struct", "_slices", "size")

    def __init__(self, recipe_id: int, names: Sequence[str], types: Sequence[str], with_id: bool = True) -> None:
        bad = [n for n, t in zip(names, types, strict=True) if t not in TYPES]
        if bad:
            raise ValueError(f"fields without a data type: {bad}")
        self.recipe_id = recipe_id
        self.names = tuple(names)
        self.types = tuple(types)
        self.with_id = with_id
        fmt = ">" + ("B" if with_id else "") + "".join(TYPES[t].format for t in types)
        self._struct = struct.Struct(fmt)
        self.size = self._struct.size
        slices: list[tuple[str, int, int]] = []
        pos = 1 if with_id else 0
        for n, t in zip(self.names, self.types, strict=True):
            count = TYPES[t].count
            slices.append((n, pos, pos + count if count > 1 else -1))
            pos += count
        self._slices = slices

    def unpack(self, buf: bytes | bytearray | memoryview, offset: int = 0) -> dict[str, object]:
        flat = self._struct.unpack_from(buf, offset)
        return {n: (flat[a:b] if b >= 0 else flat[a]) for n, a, b in self._slices}

    def pack(self, values: Mapping[str, object] | Sequence[object]) -> bytes:
        """A whole U package (header included) carrying ``values`` (by name or in recipe order)."""
        if isinstance(values, Mapping):
            seq = [values[n] for n in self.names]
        else:
            seq = list(values)
            if len(seq) != len(self.names):
                raise ValueError(f"recipe has {len(self.names)} fields, got {len(seq)} values")
        flat: list[object] = [self.recipe_id] if self.with_id else []
        for v, t in zip(seq, self.types, strict=True):
            if TYPES[t].count > 1:
                flat.extend(v)  # type: ignore[arg-type]
            else:
                flat.append(v)
        body = self._struct.pack(*flat)
        return HEADER.pack(len(body) + HEADER.size, _DATA) + body


# ------------------------------------------------------------------------------------------- events


@dataclass(slots=True)
class ProtocolVersionReply:
    version: int
    accepted: bool


@dataclass(slots=True)
class ControllerVersion:
    major: int
    minor: int
    bugfix: int
    build: int

    def __str__(self) -> str:
        return f"{self.major}.{self.minor}.{self.bugfix}.{self.build}"


@dataclass(slots=True)
class SetupReply:
    """Reply to O (``kind == "O"``) or I (``kind == "I"``)."""

    kind: str
    recipe_id: int
    names: tuple[str, ...]
    types: tuple[str, ...]

    def fields_with(self, what: str) -> list[str]:
        return [n for n, t in zip(self.names, self.types, strict=False) if t == what]

    @property
    def ok(self) -> bool:
        return len(self.types) == len(self.names) and all(t in TYPES for t in self.types)


@dataclass(slots=True)
class StartReply:
    accepted: bool


@dataclass(slots=True)
class PauseReply:
    accepted: bool


@dataclass(slots=True)
class TextMessage:
    level: int
    message: str
    source: str = ""


@dataclass(slots=True)
class DataPackage:
    recipe_id: int
    values: dict[str, object]
    arrival_ns: int = 0

    @property
    def timestamp(self) -> float | None:
        t = self.values.get("timestamp")
        return t if isinstance(t, float) else None


@dataclass(slots=True)
class ProtocolError:
    reason: str
    fatal: bool = True


Event = (ProtocolVersionReply | ControllerVersion | SetupReply | StartReply | PauseReply | TextMessage
         | DataPackage | ProtocolError)


def frame(ptype: str, payload: bytes = b"") -> bytes:
    return HEADER.pack(len(payload) + 3, ord(ptype)) + payload


@dataclass
class RtdeClientSession:
    """The client's view of one RTDE connection."""

    state: State = State.SETUP
    protocol: int = 1
    pending: str | None = None  # type letter of the request awaiting its reply
    outputs: dict[int, Recipe] = field(default_factory=dict)
    inputs: dict[int, Recipe] = field(default_factory=dict)
    dropped: int = 0  # data packages that did not fit any recipe
    _buf: bytearray = field(default_factory=bytearray)
    _asked_version: int = 0
    _asked_names: tuple[str, ...] = ()

    # -- requests -------------------------------------------------------------------------------------

    def _request(self, ptype: str, payload: bytes = b"") -> bytes:
        if ptype not in ALLOWED[self.state]:
            raise RtdeUsageError(f"cannot send {ptype!r} in state {self.state.value}")
        if ptype in _NEEDS_REPLY:
            if self.pending is not None:
                raise RtdeUsageError(f"{ptype!r} while the reply to {self.pending!r} is outstanding")
            self.pending = ptype
        data = frame(ptype, payload)
        if len(data) > MAX_PACKAGE:
            self.pending = None if ptype in _NEEDS_REPLY else self.pending
            raise RtdeUsageError(f"{ptype!r} package of {len(data)} bytes is too large")
        return data

    def request_protocol_version(self, version: int = 2) -> bytes:
        self._asked_version = version
        return self._request("V", _U16.pack(version))

    def request_controller_version(self) -> bytes:
        return self._request("v")

    def setup_outputs(self, names: Iterable[str], frequency: float | None = None) -> bytes:
        self._asked_names = tuple(names)
        text = ",".join(self._asked_names).encode("ascii")
        if self.protocol >= 2:
            if frequency is None or frequency <= 0:
                raise RtdeUsageError("protocol 2 needs an output frequency > 0")
            return self._request("O", _F64.pack(frequency) + text)
        return self._request("O", text)

    def setup_inputs(self, names: Iterable[str]) -> bytes:
        self._asked_names = tuple(names)
        return self._request("I", ",".join(self._asked_names).encode("ascii"))

    def start(self) -> bytes:
        return self._request("S")

    def pause(self) -> bytes:
        return self._request("P")

    def send_inputs(self, recipe_id: int, values: Mapping[str, object] | Sequence[object]) -> bytes:
        if "U" not in ALLOWED[self.state]:
            raise RtdeUsageError(f"cannot send inputs in state {self.state.value}")
        recipe = self.inputs.get(recipe_id)
        if recipe is None:
            raise RtdeUsageError(f"no input recipe {recipe_id}")
        return recipe.pack(values)

    def send_text(self, message: str, source: str = "urhil", level: int = INFO) -> bytes:
        m, s = message.encode("ascii", "replace")[:255], source.encode("ascii", "replace")[:255]
        if self.protocol >= 2:
            return self._request("M", _U8.pack(len(m)) + m + _U8.pack(len(s)) + s + _U8.pack(level))
        return self._request("M", _U8.pack(level) + m)

    # -- replies --------------------------------------------------------------------------------------

    def receive_data(self, data: bytes, arrival_ns: int = 0) -> list[Event]:
        """Feed bytes from the socket; ``arrival_ns`` is stamped on the data packages they complete."""
        if self.state is State.CLOSED:
            return []
        buf = self._buf
        buf += data
        events: list[Event] = []
        pos, end = 0, len(buf)
        while end - pos >= 3:
            size, ptype = HEADER.unpack_from(buf, pos)
            if size < 3:
                self.state = State.CLOSED
                events.append(ProtocolError(f"package size {size} < 3"))
                break
            if end - pos < size:
                break
            if ptype == _DATA:  # the hot path
                self._data(buf, pos + 3, size - 3, arrival_ns, events)
            else:
                self._reply(chr(ptype), bytes(buf[pos + 3:pos + size]), events)
            pos += size
            if self.state is State.CLOSED:
                break
        del buf[:pos]
        return events

    def _data(self, buf: bytearray, off: int, n: int, arrival_ns: int, events: list[Event]) -> None:
        if self.protocol >= 2:
            if n < 1:
                self.dropped += 1
                return
            rid = buf[off]
        else:
            rid = next(iter(self.outputs), 0)
        recipe = self.outputs.get(rid)
        if recipe is None or recipe.size != n or self.state is not State.STARTED:
            self.dropped += 1
            if recipe is not None and recipe.size != n:
                events.append(ProtocolError(f"data package of {n} bytes for a {recipe.size}-byte recipe",
                                            fatal=False))
            return
        events.append(DataPackage(rid, recipe.unpack(buf, off), arrival_ns))

    def _reply(self, ptype: str, body: bytes, events: list[Event]) -> None:
        if ptype == "M":
            events.append(self._text(body))
            return
        if ptype != self.pending:
            self.state = State.CLOSED
            events.append(ProtocolError(f"unexpected {ptype!r} package (awaiting {self.pending!r})"))
            return
        self.pending = None
        try:
            ev = self._decode_reply(ptype, body)
        except (struct.error, UnicodeDecodeError, ValueError) as e:
            self.state = State.CLOSED
            events.append(ProtocolError(f"malformed {ptype!r} reply: {e}"))
            return
        accepted = getattr(ev, "accepted", True)
        self.state = TRANSITIONS.get((self.state, ptype, accepted), self.state)
        events.append(ev)

    def _decode_reply(self, ptype: str, body: bytes) -> Event:
        if ptype == "V":
            if len(body) != 1:
                raise ValueError(f"{len(body)} bytes")
            ok = body[0] == 1
            if ok:
                self.protocol = self._asked_version
            return ProtocolVersionReply(self._asked_version, ok)
        if ptype == "v":
            if len(body) != 16:
                raise ValueError(f"{len(body)} bytes")
            return ControllerVersion(*_VERSION.unpack(body))
        if ptype in "SP":
            if len(body) != 1:
                raise ValueError(f"{len(body)} bytes")
            return (StartReply if ptype == "S" else PauseReply)(body[0] == 1)
        # O or I
        with_id = ptype == "I" or self.protocol >= 2
        rid = body[0] if with_id else 1
        text = body[1:] if with_id else body
        types = tuple(t for t in text.decode("ascii").split(",") if t)
        reply = SetupReply(ptype, rid, self._asked_names, types)
        if reply.ok:
            recipe = Recipe(rid, self._asked_names, types, with_id=ptype == "I" or self.protocol >= 2)
            if ptype == "O":
                self.outputs = {rid: recipe}  # a new O replaces the output recipe
            elif rid:
                self.inputs[rid] = recipe
        return reply

    def _text(self, body: bytes) -> TextMessage | ProtocolError:
        if self.protocol >= 2:
            try:
                n = body[0]
                msg = body[1:1 + n]
                m = body[1 + n]
                src = body[2 + n:2 + n + m]
                level = body[2 + n + m]
                return TextMessage(level, msg.decode("latin-1"), src.decode("latin-1"))
            except IndexError:
                pass  # not the v2 layout: fall through to v1
        if not body:
            return ProtocolError("empty text message", fatal=False)
        return TextMessage(body[0], body[1:].decode("latin-1"))
