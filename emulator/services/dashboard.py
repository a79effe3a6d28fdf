"""Dashboard server (29999): one ``DashboardSession`` per connection, the arm as its backend."""

from __future__ import annotations

from urhil.emulator.protocols.dashboard import DashboardSession
from urhil.emulator.transport.tcp import Connection


class DashboardService:
    def __init__(self, arm) -> None:
        self.arm = arm

    def on_accept(self, conn: Connection) -> None:
        conn.state = DashboardSession(self.arm, enforce_remote_control=True)
        conn.send(conn.state.greeting())

    def on_data(self, conn: Connection, data: bytes) -> None:
        session: DashboardSession = conn.state  # type: ignore[assignment]
        reply = session.receive_data(data)
        if reply:
            conn.send(reply)
        if session.closed:
            conn.close_after_flush = True
            conn.flush()

    def on_close(self, conn: Connection) -> None:
        pass

    def on_cycle(self) -> None:
        pass
