"""Fault injection: network, controller and safety faults, scheduled, conditional and live.

``FaultManager`` is the cell's one entry point: the transport asks it for the pipe of every new
connection, the cell calls ``on_cycle`` at the start of every cycle (schedules and conditions
are evaluated on controller time, so a seeded campaign replays exactly on the virtual clock),
and the control endpoint hands it every ``/faults`` request.

    spec.py       fault specs (plain dicts) and their validation; the kinds and parameters;
                  the fault grammar of ``urhil fault add`` and the console
    schedule.py   when a fault is active: time windows, repeats, conditions of the cell
    framing.py    message boundaries of every channel
    pipes.py      the per-connection pipe and its network effects
    controller.py controller and safety faults through the arm's one safety state machine
    manager.py    the manager: faults, seeds, the log, the control routes
    hosts.py      the cell as the manager sees it
    proxy.py      the same network faults between a PC and a real arm
"""

from __future__ import annotations

from urhil.emulator.faults.manager import FaultManager, derive_seed
from urhil.emulator.faults.spec import KINDS, catalogue

__all__ = ["FaultManager", "KINDS", "catalogue", "derive_seed"]
