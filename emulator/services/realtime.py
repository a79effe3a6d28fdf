"""Real-time interface (30003, read-only 30013): one fixed-layout packet per control cycle.

The packet is encoded once per cycle for all clients and sent as droppable: ur_rtde writes its
control script into 30003 and never reads, so its kernel buffer fills and frames are dropped
for it alone, without blocking the cell or closing the socket it will upload through again.
"""

from __future__ import annotations

from urhil.emulator.protocols.primary import MessageType
from urhil.emulator.protocols.realtime import RealtimeEncoder, RealtimeSession
from urhil.emulator.services.scripts import handle_script_events
from urhil.emulator.transport.tcp import Connection


class RealtimeService:
    def __init__(self, arm, readonly: bool, encoder: RealtimeEncoder) -> None:
        self.arm = arm
        self.readonly = readonly
        self.encoder = encoder
        self.conns: list[Connection] = []

    def on_accept(self, conn: Connection) -> None:
        conn.state = RealtimeSession(self.readonly)
        self.conns.append(conn)

    def on_data(self, conn: Connection, data: bytes) -> None:
        session: RealtimeSession = conn.state  # type: ignore[assignment]
        handle_script_events(self.arm, conn, session.receive_data(data),
                             tell_read_only=session.wants_message(MessageType.ERROR_CODE))

    def on_close(self, conn: Connection) -> None:
        if conn in self.conns:
            self.conns.remove(conn)

    def on_cycle(self) -> None:
        if not self.conns:
            return
        data = self.encoder.encode(self.arm.status)
        for c in self.conns:
            c.send(data, droppable=True)


def realtime_services(arm) -> dict[str, RealtimeService]:
    encoder = RealtimeEncoder(arm.status.version)
    return {"realtime": RealtimeService(arm, False, encoder),
            "realtime_ro": RealtimeService(arm, True, encoder)}
