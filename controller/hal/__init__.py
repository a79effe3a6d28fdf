"""Hardware abstraction of one arm (read / write / status); see ``base``.

``make_backend(kind, ...)`` builds the one the cell file names: ``own`` (controller.driver) or
``ur_rtde`` (SDU's ur_rtde from PyPI).
"""

from __future__ import annotations

from urhil.controller.hal.base import ArmBackend, ArmState, HalError, LinkStatus

__all__ = ["ArmBackend", "ArmState", "HalError", "LinkStatus", "make_backend"]


def make_backend(kind: str, name: str, host: str, *, index: int, pc_host: str = "127.0.0.1",
                 reverse_base: int = 50001, lockstep: bool = False) -> ArmBackend:
    if kind == "own":
        from urhil.controller.driver import ReversePorts
        from urhil.controller.hal.own import OwnBackend

        return OwnBackend(name, host, reverse_ports=ReversePorts.for_arm(index, reverse_base), pc_host=pc_host,
                          lockstep=lockstep)
    if kind == "ur_rtde":
        from urhil.controller.hal.urrtde import UrRtdeBackend

        return UrRtdeBackend(name, host, lockstep=lockstep)
    raise HalError(f"unknown backend {kind!r} (own | ur_rtde)")
