"""RTDE (30004): one ``RTDEServerSession`` per connection; inputs go straight to the arm.

Replies are sent as they arise; output data packages are droppable, so a client that stops
reading loses packages instead of stalling the cell, and it always gets whole packages.
"""

from __future__ import annotations

import logging

from urhil.emulator.arm.rtde_inputs import apply_inputs
from urhil.emulator.protocols.rtde import (
    CloseConnection,
    InputClaims,
    InputsReceived,
    RTDEServerSession,
    encode_text_message,
)
from urhil.emulator.protocols.rtde_fields import RTDEFieldCatalogue
from urhil.emulator.transport.tcp import Connection
from urhil.models.lockstep import LOCKSTEP_FIELD, TICK_LEVEL, TICK_SOURCE, tick_text

log = logging.getLogger(__name__)




class RTDEService:
    """Also the arm's half of lockstep: a connection whose input recipe carries
    ``LOCKSTEP_FIELD`` is a lockstep client. After each output package it is due, the cell
    waits for one input package carrying that field before it starts the next cycle.

    Lockstep under network faults: the cell's cycle is the client's clock, so the client must
    learn that a cycle ended even when its state did not come (a drop, a latency or stall fault
    holding it, a full buffer). Then the cycle ends with a *tick* instead: an RTDE text message
    from ``TICK_SOURCE`` whose text is ``tick <controller time>``, sent past the fault pipe after
    everything the pipe released this cycle. The client answers a tick like a state; a state
    that comes later than its cycle (released by a latency fault) arrives before the tick of
    the cycle it is released in and is data, not a cycle end (its time is older than the last
    cycle end the client saw). Without faults no tick is ever sent.
    """

    def __init__(self, arm) -> None:
        self.arm = arm
        self.waiting: set[Connection] = set()  # lockstep clients the current cycle waits for
        self.catalogue = RTDEFieldCatalogue(arm.status.version)
        self.claims = InputClaims()
        self.max_frequency = arm.status.version.control_frequency
        self.conns: list[Connection] = []

    def on_accept(self, conn: Connection) -> None:
        conn.state = RTDEServerSession(self.catalogue, self.claims, max_frequency=self.max_frequency,
                                       version=self.arm.status.version)
        self.conns.append(conn)

    def on_data(self, conn: Connection, data: bytes) -> None:
        session: RTDEServerSession = conn.state  # type: ignore[assignment]
        for ev in session.receive_data(data):
            if isinstance(ev, InputsReceived):
                apply_inputs(self.arm.status, ev.values)
                self.arm.on_rtde_input(ev.values)
                if LOCKSTEP_FIELD in ev.values:
                    self.waiting.discard(conn)
            elif isinstance(ev, CloseConnection):
                log.info("%s rtde %s: closing: %s", self.arm.name, conn.peer, ev.reason)
                conn.close_after_flush = True
        conn.send(session.data_to_send())
        if conn.close_after_flush:
            conn.flush()

    def on_close(self, conn: Connection) -> None:
        session: RTDEServerSession = conn.state  # type: ignore[assignment]
        session.close()
        if conn in self.conns:
            self.conns.remove(conn)
        self.waiting.discard(conn)

    def on_cycle(self) -> None:
        status = self.arm.status
        tick = status.tick
        for conn in self.conns:
            session: RTDEServerSession = conn.state  # type: ignore[assignment]
            if session.output_due(tick):
                sent = conn.send(session.encode_outputs(status), droppable=True)
                if any(LOCKSTEP_FIELD in u.names for u in session.inputs) and not conn.closed:
                    if not sent:
                        conn.send_unpiped(encode_text_message(tick_text(status.time), TICK_SOURCE, TICK_LEVEL,
                                                              session.protocol))
                    self.waiting.add(conn)
