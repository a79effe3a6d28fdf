"""What the fault manager needs from where it runs: the cell (here) or the fault proxy.

The manager never reaches into the cell itself; ``CellHost`` is the one place that knows the
cell's reactor, arms, clock and boot ticks.
"""

from __future__ import annotations

import logging
import selectors
from typing import Any

from urhil.emulator.clock import RealTimeClock

log = logging.getLogger(__name__)


class CellHost:
    controller = True
    aligned_out = True  # services write whole messages

    def __init__(self, cell) -> None:
        self.cell = cell
        self.arm_names = list(cell.arms)
        self.base_ns = cell.base_ns
        self._held: dict[tuple[str, str], tuple[Any, Any, tuple]] = {}  # closed/paused listeners

    # time
    def now_ns(self) -> int:
        return self.cell.cycle_index * self.cell.base_ns

    def cycle(self) -> int:
        return self.cell.cycle_index

    def elapsed(self) -> float | None:
        c = self.cell.clock
        return c.elapsed() if isinstance(c, RealTimeClock) else None

    def arm_tick(self, arm: str) -> int:
        return self.cell.cycle_index // self.cell._every[arm]

    def arm_time(self, arm: str) -> float:
        return self.cell.arm_time(arm, self.arm_tick(arm))

    def step_ns(self, arm: str) -> int:
        return self.cell.arms[arm].config.step_ns

    # arms
    def arm(self, name: str):
        return self.cell.arms[name]

    def status(self, name: str):
        return self.cell.arms[name].status

    def restart_arm(self, name: str, uptime_s: float) -> None:
        self.cell.restart_arm(name, uptime_s)

    def shift_arm_ticks(self, name: str, ticks: int) -> None:
        self.cell.shift_arm_ticks(name, ticks)

    # threads
    def call(self, fn):
        return self.cell.call(fn).result(timeout=10.0)

    # network
    def release_held(self) -> None:
        self.cell.reactor.release_held()

    def listening_channels(self, arm: str) -> list[str]:
        return list(self.cell.services.get(arm, {}))

    def set_listening(self, arm: str, channel: str, mode: str | None) -> None:
        """mode None: listening; "hang": open but never accepted; "refuse": closed."""
        reactor = self.cell.reactor
        key = (arm, channel)
        held = self._held.get(key)
        if held is None:
            if mode is None:
                return
            found = next((k for k in reactor.sel.get_map().values()
                          if k.data[0] == "listen" and k.data[2] == arm and k.data[3] == channel), None)
            if found is None:
                return
            sock = found.fileobj
            reactor.sel.unregister(sock)
            held = (sock, found.data, sock.getsockname())
            self._held[key] = held
            if mode == "refuse":
                self._close(sock)
            return
        sock, data, addr = held
        if mode == "refuse" and sock.fileno() >= 0:
            self._close(sock)
        elif mode == "hang" and sock.fileno() < 0:
            self._reopen(key, data, addr, register=False)
        elif mode is None:
            if sock.fileno() >= 0:
                reactor.sel.register(sock, selectors.EVENT_READ, data)
            else:
                self._reopen(key, data, addr, register=True)
                return
            del self._held[key]

    def _close(self, sock) -> None:
        reactor = self.cell.reactor
        if sock in reactor.listeners:
            reactor.listeners.remove(sock)
        sock.close()

    def _reopen(self, key, data, addr, register: bool) -> None:
        _, service, arm, channel = data
        reactor = self.cell.reactor
        try:
            sock = reactor.listen(addr[0], addr[1], service, arm, channel)
        except OSError as e:  # keep serving; the next clearance or restart tries again
            log.warning("%s %s: cannot listen again on %s:%s: %s", arm, channel, addr[0], addr[1], e)
            return
        if register:
            self._held.pop(key, None)
        else:
            reactor.sel.unregister(sock)
            self._held[key] = (sock, data, addr)
