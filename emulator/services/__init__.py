"""Services: the glue between a port's connections, its codec sessions and one arm.

A service gets ``on_accept`` / ``on_data`` / ``on_close`` from the transport and ``on_cycle``
from the cell once per arm cycle (after physics), when the arm's status is fresh and its
``outbox`` holds the robot messages raised during the cycle.
"""

from __future__ import annotations

from typing import Any

from urhil.emulator.services.dashboard import DashboardService
from urhil.emulator.services.primary import primary_services
from urhil.emulator.services.realtime import realtime_services
from urhil.emulator.services.rtde import RTDEService


def build_services(arm) -> dict[str, Any]:
    return {"dashboard": DashboardService(arm), **primary_services(arm), **realtime_services(arm),
            "rtde": RTDEService(arm)}
