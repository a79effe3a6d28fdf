"""The lockstep clock's convention on the RTDE wire: urhil's own, not UR's.

Under the emulator's lockstep clock the cell waits, after each output package it is due, for one
input package carrying ``LOCKSTEP_FIELD`` from every connection whose input recipe holds it: that
connection is the cell's clock. The highest int register is used because ur_rtde's control script
takes the low ones from 0.

A cycle whose state did not reach the client (a network fault held or dropped it) still ends for
it: the emulator sends an RTDE text message from ``TICK_SOURCE`` reading ``tick <controller
time>`` (``tick_text``), which the controller answers like a state (``parse_tick``).
"""

from __future__ import annotations

from urhil.models.rtde import MessageLevel

LOCKSTEP_FIELD = "input_int_register_47"
TICK_SOURCE = "urhil-lockstep"
TICK_LEVEL = MessageLevel.INFO
_TICK = "tick "


def tick_text(controller_time: float) -> str:
    return f"{_TICK}{controller_time!r}"


def parse_tick(source: str, text: str) -> float | None:
    """The controller time of a tick message, or None if the message is no tick."""
    if source != TICK_SOURCE or not text.startswith(_TICK):
        return None
    try:
        return float(text[len(_TICK):])
    except ValueError:
        return None
