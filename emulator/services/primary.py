"""Primary and secondary interfaces (30001/30002, read-only 30011/30012).

Every connection gets the version message at once, then the robot state at 10 Hz of controller
time (every 100 ms: alternately 12 and 13 cycles on CB3). The state package is built once per
tick for all connections of the arm and sent as droppable, so a client that stops reading
cannot stall the cell. Robot messages (key, text, error code, safety mode, runtime exception,
popup) go to primary-kind connections only, as they happen.

python-urx 0.11.0 (secondary port) only parses a 46-byte robot-mode sub-package; ur_client_library
(primary port) accepts both 46 and 47. The secondary ports therefore send 46, the primary ports
the 47 of the real 3.5+/5.x layout.
"""

from __future__ import annotations

from urhil.emulator.arm.messages import (
    ErrorCodeMessage,
    KeyMessage,
    PopupMessage,
    RobotMessage,
    RuntimeExceptionMessage,
    SafetyModeMessage,
    TextMessage,
)
from urhil.emulator.protocols import primary as enc
from urhil.emulator.protocols.primary_session import PortKind, PrimarySession
from urhil.emulator.services.scripts import handle_script_events
from urhil.emulator.transport.tcp import Connection

STATE_PERIOD_NS = 100_000_000


def encode_message(m: RobotMessage, timestamp: int) -> bytes:
    if isinstance(m, TextMessage):
        return enc.encode_text_message(m.text, timestamp=timestamp)
    if isinstance(m, KeyMessage):
        return enc.encode_key_message(m.title, m.text, code=m.code, argument=m.argument, timestamp=timestamp)
    if isinstance(m, ErrorCodeMessage):
        return enc.encode_error_code(m.code, m.argument, int(m.level), m.text, timestamp=timestamp)
    if isinstance(m, SafetyModeMessage):
        return enc.encode_safety_mode_message(int(m.mode), code=m.code, argument=m.argument,
                                              timestamp=timestamp)
    if isinstance(m, RuntimeExceptionMessage):
        return enc.encode_runtime_exception(m.line, m.column, m.text, timestamp=timestamp)
    if isinstance(m, PopupMessage):
        return enc.encode_popup(m.title, m.text, warning=m.warning, error=m.error, blocking=m.blocking,
                                timestamp=timestamp)
    raise TypeError(f"unknown robot message {m!r}")


class PrimaryService:
    def __init__(self, arm, kind: PortKind, shared: _StateCache) -> None:
        self.arm = arm
        self.kind = kind
        self.shared = shared
        self.conns: list[Connection] = []
        self.robot_mode_size = 46 if kind in (PortKind.SECONDARY, PortKind.SECONDARY_READONLY) else 47

    def on_accept(self, conn: Connection) -> None:
        session = PrimarySession(self.kind)
        conn.state = session
        conn.send(session.initial_bytes(self.arm.status))
        conn.send(self.shared.state(self.robot_mode_size), droppable=True)
        self.conns.append(conn)

    def on_data(self, conn: Connection, data: bytes) -> None:
        session: PrimarySession = conn.state  # type: ignore[assignment]
        events = session.receive_data(data)
        handle_script_events(self.arm, conn, events,
                             tell_read_only=session.wants_message(enc.MessageType.ERROR_CODE))

    def on_close(self, conn: Connection) -> None:
        if conn in self.conns:
            self.conns.remove(conn)

    def on_cycle(self) -> None:
        if not self.conns:
            return
        if self.kind in (PortKind.PRIMARY, PortKind.PRIMARY_READONLY):
            for stamped in self.arm.outbox:
                data = encode_message(stamped.message, round(stamped.time * 1e9))
                for c in self.conns:
                    c.send(data)
        if self.shared.state_due():
            data = self.shared.state(self.robot_mode_size)
            for c in self.conns:
                c.send(data, droppable=True)


class _StateCache:
    """The robot-state package of the current tick, built at most once per layout."""

    def __init__(self, arm) -> None:
        self.arm = arm
        self.encoders = {n: enc.RobotStateEncoder(arm.status.version, arm.params, robot_mode_size=n)
                         for n in (46, 47)}
        self._tick = -1
        self._cache: dict[int, bytes] = {}

    def state(self, size: int) -> bytes:
        s = self.arm.status
        if s.tick != self._tick:
            self._tick = s.tick
            self._cache.clear()
        data = self._cache.get(size)
        if data is None:
            data = self._cache[size] = self.encoders[size].encode(s)
        return data

    def state_due(self) -> bool:
        """True on the cycle in which controller time crossed a 100 ms boundary."""
        s = self.arm.status
        now = round(s.time * 1e9)
        return now // STATE_PERIOD_NS != (now - self.arm.config.step_ns) // STATE_PERIOD_NS


def primary_services(arm) -> dict[str, PrimaryService]:
    shared = _StateCache(arm)
    return {
        "primary": PrimaryService(arm, PortKind.PRIMARY, shared),
        "secondary": PrimaryService(arm, PortKind.SECONDARY, shared),
        "primary_ro": PrimaryService(arm, PortKind.PRIMARY_READONLY, shared),
        "secondary_ro": PrimaryService(arm, PortKind.SECONDARY_READONLY, shared),
    }
