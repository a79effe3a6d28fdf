"""RTDE (port 30004), controller side: framing, package codec and the per-connection session.

Theory of operation
-------------------
Sans-IO in the manner of h11. The transport feeds received bytes to
``RTDEServerSession.receive_data`` and gets events back; everything the session wants to send
(replies, text messages) is queued and handed out by ``data_to_send``. Once per control cycle the
transport calls ``on_cycle(tick, status)``, which returns the queued replies followed, if the
session is started and the tick is on its frequency grid, by one output data package. Replies
therefore always precede data: the S reply reaches the client before the first data package, as
ur_rtde requires. ``receive_data(b"")`` means the peer closed; ``close()`` releases the session's
input claims. Nothing here raises on bad input: malformed requests get an RTDE text message (M)
in place of their reply, framing garbage (size < 3) yields ``CloseConnection``.

Per-connection state (transitions in ``_TRANSITIONS``)::

    SETUP --S (output recipe present)--> STARTED --P--> PAUSED --S--> STARTED
    any --peer EOF / framing error / close()--> CLOSED

O and I are served in SETUP and PAUSED; in STARTED they are refused (recipe id 0, then an M
warning, which cannot desynchronise ur_rtde because it never sets up while started). Input data
packages are accepted in every state: ur_rtde's RTDEIOInterface never sends S. The protocol
version starts at 1 and changes with each accepted V; it decides the O/M/U layouts.

Choices where the real controller's behaviour is not pinned down by any client (doc [U]):

* Output frequency f: valid for 0 < f <= max; packages go out on ticks with
  ``tick % round(max / f) == 0``, so a non-divisor f streams at the nearest achievable rate.
  Any other f (<= 0, > max, NaN, inf) is refused: the O reply carries recipe id 0 and the normal
  type list, the previous recipe stays, and no M is sent (ur_rtde reads exactly one package per
  setup request). S without an output recipe is answered 0.
* A setup with any NOT_FOUND / IN_USE answers recipe id 0 and changes nothing.
* Input recipe ids count 1, 2, 3 ... per connection (ur_rtde hard-codes them); the output recipe
  id is 1. A data package for an unknown input recipe, or of the wrong size, is dropped with an M.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols.rtde_fields import (
    InputUnpacker,
    OutputPacker,
    RTDEFieldCatalogue,
    frequency_divisor,
)
from urhil.models.rtde import (
    HEADER,
    IN_USE,
    MAX_NAMES_BYTES,
    MAX_RECIPE_ID,
    NOT_FOUND,
    PROTOCOL_VERSIONS,
    MessageLevel,
    PackageType,
)
from urhil.models.series import SoftwareVersion

# ----------------------------------------------------------------------------- framing

REQUEST_PROTOCOL_VERSION = PackageType.REQUEST_PROTOCOL_VERSION
GET_URCONTROL_VERSION = PackageType.GET_URCONTROL_VERSION
TEXT_MESSAGE = PackageType.TEXT_MESSAGE
DATA_PACKAGE = PackageType.DATA_PACKAGE
SETUP_OUTPUTS = PackageType.CONTROL_PACKAGE_SETUP_OUTPUTS
SETUP_INPUTS = PackageType.CONTROL_PACKAGE_SETUP_INPUTS
START = PackageType.CONTROL_PACKAGE_START
PAUSE = PackageType.CONTROL_PACKAGE_PAUSE

# text message levels
EXCEPTION, ERROR, WARNING, INFO = MessageLevel

_U16 = struct.Struct(">H")
_F64 = struct.Struct(">d")
_VERSION_REPLY = struct.Struct(">IIII")


def encode_package(package_type: int, payload: bytes = b"") -> bytes:
    return HEADER.pack(len(payload) + 3, package_type) + payload


class PackageDecoder:
    """Cuts a byte stream into ``(type, payload)`` packages, across arbitrary splits/coalescing.

    A size field below 3 cannot be resynchronised on: ``error`` is set and nothing more is decoded.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.error: str | None = None

    def feed(self, data: bytes | bytearray | memoryview) -> list[tuple[int, bytes]]:
        if self.error is not None:
            return []
        buf = self._buf
        buf += data
        out: list[tuple[int, bytes]] = []
        pos, end = 0, len(buf)
        while end - pos >= 3:
            size, ptype = HEADER.unpack_from(buf, pos)
            if size < 3:
                self.error = f"invalid package size {size}"
                break
            if end - pos < size:
                break
            out.append((ptype, bytes(buf[pos + 3:pos + size])))
            pos += size
        del buf[:pos]
        return out


# ----------------------------------------------------------------------------- codec

def encode_text_message(message: str, source: str, level: int, protocol: int) -> bytes:
    """M package. v2: len-prefixed message and source, then level; v1: level, then message."""
    msg = message.encode("utf-8", "replace")[:255]
    if protocol == 1:
        return encode_package(TEXT_MESSAGE, bytes([level & 0xFF]) + msg)
    src = source.encode("utf-8", "replace")[:255]
    return encode_package(TEXT_MESSAGE, bytes([len(msg)]) + msg + bytes([len(src)]) + src
                          + bytes([level & 0xFF]))


def decode_text_message(payload: bytes, protocol: int) -> tuple[str, str, int] | None:
    """(message, source, level) of a client's M package, or None if malformed."""
    if protocol == 1:
        if not payload:
            return None
        return payload[1:].decode("utf-8", "replace"), "", payload[0]
    if len(payload) < 3:
        return None
    n = payload[0]
    if len(payload) < 1 + n + 2:
        return None
    m = payload[1 + n]
    if len(payload) != 1 + n + 1 + m + 1:
        return None
    text = payload[1:1 + n].decode("utf-8", "replace")
    source = payload[2 + n:2 + n + m].decode("utf-8", "replace")
    return text, source, payload[-1]


def encode_accepted(package_type: int, accepted: bool) -> bytes:
    """Reply to V, S or P: one byte, 1 = accepted."""
    return encode_package(package_type, b"\x01" if accepted else b"\x00")


def encode_version_reply(version: SoftwareVersion) -> bytes:
    return encode_package(GET_URCONTROL_VERSION, _VERSION_REPLY.pack(
        version.major, version.minor, version.bugfix, version.build))


def encode_setup_reply(package_type: int, recipe_id: int | None, types: Iterable[str]) -> bytes:
    """O / I reply: recipe id byte (absent for O in protocol 1), then comma-separated types."""
    head = b"" if recipe_id is None else bytes([recipe_id])
    return encode_package(package_type, head + ",".join(types).encode("ascii"))


def split_names(raw: bytes) -> list[str]:
    """Comma-separated names; empty items (ur_rtde's trailing comma) are dropped."""
    text = raw.decode("ascii", "replace")
    return [n for n in (part.strip() for part in text.split(",")) if n]


# client-side request encoders (tests and tools)

def encode_protocol_version_request(version: int) -> bytes:
    return encode_package(REQUEST_PROTOCOL_VERSION, _U16.pack(version))


def encode_setup_outputs_request(names: Iterable[str], frequency: float | None) -> bytes:
    """frequency None: protocol 1 layout (names only)."""
    body = ",".join(names).encode("ascii")
    return encode_package(SETUP_OUTPUTS, body if frequency is None else _F64.pack(frequency) + body)


def encode_setup_inputs_request(names: Iterable[str]) -> bytes:
    return encode_package(SETUP_INPUTS, ",".join(names).encode("ascii"))


# ----------------------------------------------------------------------------- input claims

class InputClaims:
    """Which connection owns which input field, one instance per arm.

    A field in a live input recipe of one connection is IN_USE for every other connection; the
    owner itself may use it in any number of recipes (ur_rtde puts input_int_register_0 in 23).
    """

    def __init__(self) -> None:
        self._owner: dict[str, object] = {}

    def is_free_for(self, owner: object, name: str) -> bool:
        current = self._owner.get(name)
        return current is None or current is owner

    def claim(self, owner: object, names: Iterable[str]) -> None:
        for name in names:
            self._owner.setdefault(name, owner)

    def release(self, owner: object) -> None:
        for name in [n for n, o in self._owner.items() if o is owner]:
            del self._owner[name]


# ----------------------------------------------------------------------------- events

@dataclass(frozen=True)
class InputsReceived:
    recipe_id: int
    values: dict[str, Any]


@dataclass(frozen=True)
class Started:
    pass


@dataclass(frozen=True)
class Paused:
    pass


@dataclass(frozen=True)
class TextMessageReceived:
    message: str
    source: str
    level: int


@dataclass(frozen=True)
class ProtocolError:
    """A request was malformed or refused; ``replied`` tells whether an M went to the client."""

    message: str
    replied: bool


@dataclass(frozen=True)
class CloseConnection:
    reason: str


Event = InputsReceived | Started | Paused | TextMessageReceived | ProtocolError | CloseConnection


# ----------------------------------------------------------------------------- session

class State(enum.Enum):
    SETUP = "SETUP"
    STARTED = "STARTED"
    PAUSED = "PAUSED"
    CLOSED = "CLOSED"


# (state, trigger) -> next state; triggers not listed leave the state unchanged
_TRANSITIONS: dict[tuple[State, str], State] = {
    (State.SETUP, "start"): State.STARTED,
    (State.PAUSED, "start"): State.STARTED,
    (State.STARTED, "pause"): State.PAUSED,
    (State.SETUP, "close"): State.CLOSED,
    (State.STARTED, "close"): State.CLOSED,
    (State.PAUSED, "close"): State.CLOSED,
}
_SETUP_ALLOWED = frozenset({State.SETUP, State.PAUSED})


@dataclass
class _OutputRecipe:
    names: list[str]
    divisor: int
    packer: OutputPacker = field(repr=False)


class RTDEServerSession:
    """One RTDE connection as the controller sees it. See the module docstring."""

    def __init__(self, catalogue: RTDEFieldCatalogue, claims: InputClaims,
                 status_provider: Callable[[], ArmStatus] | None = None,
                 max_frequency: float | None = None, version: SoftwareVersion | None = None) -> None:
        self.catalogue = catalogue
        self.claims = claims
        self.status_provider = status_provider
        self.version = version or catalogue.version
        self.max_frequency = max_frequency or self.version.control_frequency
        self.state = State.SETUP
        self.protocol = 1
        self.output: _OutputRecipe | None = None
        self.inputs: list[InputUnpacker] = []  # recipe id n is inputs[n - 1]
        self._decoder = PackageDecoder()
        self._out = bytearray()
        self._handlers: dict[int, Callable[[bytes, list[Event]], None]] = {
            REQUEST_PROTOCOL_VERSION: self._on_protocol_version,
            GET_URCONTROL_VERSION: self._on_get_version,
            TEXT_MESSAGE: self._on_text_message,
            DATA_PACKAGE: self._on_data,
            SETUP_OUTPUTS: self._on_setup_outputs,
            SETUP_INPUTS: self._on_setup_inputs,
            START: self._on_start,
            PAUSE: self._on_pause,
        }

    # --- transport-facing API

    def receive_data(self, data: bytes) -> list[Event]:
        """Feed received bytes; ``b""`` means the peer closed the connection."""
        if self.state is State.CLOSED:
            return []
        if not data:
            self.close()
            return [CloseConnection("peer closed the connection")]
        events: list[Event] = []
        for ptype, payload in self._decoder.feed(data):
            handler = self._handlers.get(ptype)
            if handler is None:
                self._error(events, f"unknown package type {ptype}")
            else:
                handler(payload, events)
        if self._decoder.error is not None:
            self.close()
            events.append(CloseConnection(self._decoder.error))
        return events

    def data_to_send(self) -> bytes:
        out = bytes(self._out)
        self._out.clear()
        return out

    def output_due(self, tick: int) -> bool:
        return self.state is State.STARTED and self.output is not None and tick % self.output.divisor == 0

    def encode_outputs(self, status: ArmStatus | None = None) -> bytes:
        """One output data package of the current recipe (b"" if there is none)."""
        if self.output is None:
            return b""
        if status is None:
            if self.status_provider is None:
                return b""
            status = self.status_provider()
        return self.output.packer.pack(status)

    def on_cycle(self, tick: int, status: ArmStatus | None = None) -> bytes:
        """Queued replies, then the output package if this tick is on the frequency grid."""
        out = self.data_to_send()
        if self.output_due(tick):
            out += self.encode_outputs(status)
        return out

    def close(self) -> None:
        if self.state is not State.CLOSED:
            self.claims.release(self)
            self.state = _TRANSITIONS[(self.state, "close")]

    # --- helpers

    def _send(self, package: bytes) -> None:
        self._out += package

    def _error(self, events: list[Event], message: str, level: int = ERROR) -> None:
        self._send(encode_text_message(message, "RTDE", level, self.protocol))
        events.append(ProtocolError(message, replied=True))

    def _names(self, raw: bytes, events: list[Event]) -> list[str] | None:
        if len(raw) > MAX_NAMES_BYTES:
            self._error(events, f"variable list of {len(raw)} bytes exceeds {MAX_NAMES_BYTES}")
            return None
        names = split_names(raw)
        if not names:
            self._error(events, "empty variable list")
            return None
        return names

    # --- package handlers

    def _on_protocol_version(self, payload: bytes, events: list[Event]) -> None:
        if len(payload) != 2:
            self._error(events, "malformed protocol version request")
            return
        (requested,) = _U16.unpack(payload)
        accepted = requested in PROTOCOL_VERSIONS
        if accepted and requested != self.protocol:
            self.protocol = requested
            if self.output is not None:  # data package layout follows the protocol
                self.output.packer = self.catalogue.output_packer(self.output.names, self._output_id())
        self._send(encode_accepted(REQUEST_PROTOCOL_VERSION, accepted))

    def _on_get_version(self, payload: bytes, events: list[Event]) -> None:
        if payload:
            self._error(events, "malformed controller version request")
            return
        self._send(encode_version_reply(self.version))

    def _on_text_message(self, payload: bytes, events: list[Event]) -> None:
        decoded = decode_text_message(payload, self.protocol)
        if decoded is None:
            events.append(ProtocolError("malformed text message", replied=False))
        else:
            events.append(TextMessageReceived(*decoded))

    def _output_id(self) -> int | None:
        return 1 if self.protocol == 2 else None

    def _on_setup_outputs(self, payload: bytes, events: list[Event]) -> None:
        frequency = self.max_frequency
        if self.protocol == 2:
            if len(payload) < 8:
                self._error(events, "malformed output setup")
                return
            (frequency,) = _F64.unpack_from(payload)
            payload = payload[8:]
        names = self._names(payload, events)
        if names is None:
            return
        types = [self.catalogue.output_type(n) for n in names]
        divisor = frequency_divisor(frequency, self.max_frequency)
        ok = NOT_FOUND not in types and divisor is not None and self.state in _SETUP_ALLOWED
        if ok and divisor is not None:
            self.output = _OutputRecipe(names, divisor, self.catalogue.output_packer(names, self._output_id()))
        self._send(encode_setup_reply(SETUP_OUTPUTS, (1 if ok else 0) if self.protocol == 2 else None, types))
        if self.state not in _SETUP_ALLOWED:
            self._error(events, "output setup refused while synchronization is running; pause first", WARNING)
        elif divisor is None:
            events.append(ProtocolError(f"output frequency {frequency!r} refused", replied=False))

    def _on_setup_inputs(self, payload: bytes, events: list[Event]) -> None:
        names = self._names(payload, events)
        if names is None:
            return
        types = []
        for name in names:
            type_ = self.catalogue.input_type(name)
            if type_ != NOT_FOUND and not self.claims.is_free_for(self, name):
                type_ = IN_USE
            types.append(type_)
        full = len(self.inputs) >= MAX_RECIPE_ID
        ok = NOT_FOUND not in types and IN_USE not in types and self.state in _SETUP_ALLOWED and not full
        if ok:
            self.inputs.append(self.catalogue.input_unpacker(names))
            self.claims.claim(self, names)
        self._send(encode_setup_reply(SETUP_INPUTS, len(self.inputs) if ok else 0, types))
        if self.state not in _SETUP_ALLOWED:
            self._error(events, "input setup refused while synchronization is running; pause first", WARNING)
        elif full:
            self._error(events, f"no more than {MAX_RECIPE_ID} input recipes per connection")

    def _on_start(self, payload: bytes, events: list[Event]) -> None:
        if payload:
            self._error(events, "malformed start request")
            return
        if self.output is None:
            self._send(encode_accepted(START, False))
            return
        self._send(encode_accepted(START, True))
        if self.state is not State.STARTED:
            self.state = _TRANSITIONS[(self.state, "start")]
            events.append(Started())

    def _on_pause(self, payload: bytes, events: list[Event]) -> None:
        if payload:
            self._error(events, "malformed pause request")
            return
        self._send(encode_accepted(PAUSE, True))
        if self.state is State.STARTED:
            self.state = _TRANSITIONS[(self.state, "pause")]
            events.append(Paused())

    def _on_data(self, payload: bytes, events: list[Event]) -> None:
        if not payload:
            self._error(events, "data package without recipe id")
            return
        recipe_id = payload[0]
        if not 1 <= recipe_id <= len(self.inputs):
            self._error(events, f"data package for unknown input recipe {recipe_id}")
            return
        unpacker = self.inputs[recipe_id - 1]
        if len(payload) != unpacker.payload_size:
            self._error(events, f"data package of {len(payload)} bytes for input recipe {recipe_id}, "
                                f"expected {unpacker.payload_size}")
            return
        events.append(InputsReceived(recipe_id, unpacker.unpack(payload)))
