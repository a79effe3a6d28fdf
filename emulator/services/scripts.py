"""Handling of URScript and controller keywords arriving on 30001-30003 (and read-only twins)."""

from __future__ import annotations

import logging

from urhil.emulator.protocols.primary import encode_read_only_error
from urhil.emulator.protocols.primary_session import (
    CloseConnection,
    InputRejected,
    KeywordReceived,
    ScriptDiscarded,
    ScriptReceived,
)
from urhil.emulator.transport.tcp import Connection

log = logging.getLogger(__name__)

IMPLICIT_PROGRAM_NAME = "statements"  # [U] what the controller calls a program of bare lines


def handle_script_events(arm, conn: Connection, events: list, tell_read_only: bool) -> None:
    for ev in events:
        if isinstance(ev, ScriptReceived):
            p = ev.program
            if p.kind == "sec":
                arm.run_secondary(p.name or "secondary", p.text)
            else:
                arm.run_program(p.name or IMPLICIT_PROGRAM_NAME, p.text,
                                kind="def" if p.kind == "def" else "statements")
        elif isinstance(ev, KeywordReceived):
            arm.keyword(ev.keyword)
        elif isinstance(ev, InputRejected):
            log.info("%s %s: read-only port refused %r", arm.name, conn.channel, ev.text[:80])
            if tell_read_only:
                conn.send(encode_read_only_error(timestamp=round(arm.status.time * 1e9)))
        elif isinstance(ev, ScriptDiscarded):
            arm.text(f"urhil: {ev.size} bytes of script discarded on {conn.channel}: {ev.reason}")
        elif isinstance(ev, CloseConnection):
            conn.close_after_flush = True
            conn.flush()
