"""Clouds from a CloudClient into an ObstacleMonitor, on the controller's time base.

Real time: the client's thread hands every cloud to the monitor as it arrives (`update` only
swaps a reference). Lockstep: when a cloud reaches the host is not part of the run, so the loop
takes clouds at defined cycles instead: at the cycle ending at controller time T, the newest
cloud whose t_end <= T - latency. A sensor's clouds lie on a fixed grid (t_end = t_0 + k P,
docs/pointcloud.md), so the loop knows when one is due; if it has not been read yet, the loop
waits for it. It was sent already: the cell publishes a cycle's cloud before that cycle's state,
and the cell is held until the loop answers. The wait is bounded by wall time (a fault on the
cloud channel may hold the frame back); a cloud that does not come is counted in `late`.

The time given to the monitor (its self-filter looks the arms up at it) is the middle of the
cloud's exposure, t_start .. t_end (a rolling shutter spans the sensor period).

Lockstep `poll(T)`, per cycle (the table the code follows):
  grid unknown (fewer than two clouds seen)      -> the newest received with t_end <= T - latency
  no grid point in (last taken, T - latency]     -> nothing
  the due cloud received                         -> update the monitor with it
  the due cloud not received                     -> wait (<= wait_s wall), then as above; else late += 1
Grid and times are integers (ns), so due-ness is exact.
"""

from __future__ import annotations

import threading
import time
from collections import deque

from urhil.controller.perception.cloud_client import CloudClient
from urhil.controller.perception.cloud_codec import Cloud
from urhil.controller.perception.monitor import ObstacleMonitor

LATENCY = 0.02  # s of controller time from a cloud's end to the cycle that takes it (lockstep)
WAIT_S = 2.0  # s of wall time the lockstep loop waits for a due cloud


class CloudFeed:
    def __init__(self, monitor: ObstacleMonitor, host: str, port: int, *, lockstep: bool = False,
                 latency: float = LATENCY, wait_s: float = WAIT_S) -> None:
        self.monitor = monitor
        self.lockstep = lockstep
        self.latency_ns = round(latency * 1e9)
        self.wait_s = wait_s
        self._cond = threading.Condition()
        self._recent: deque[Cloud] = deque(maxlen=8)  # received, in order (client thread appends)
        self._period_ns: int | None = None
        self._last_ns: int | None = None  # t_end of the last cloud handed to the monitor
        self.taken = 0
        self.late = 0
        self.client = CloudClient(host, port, on_cloud=self._on_cloud)

    def start(self) -> CloudFeed:
        self.client.start()
        return self

    def stop(self) -> None:
        self.client.stop()

    @staticmethod
    def _t_mid(c: Cloud) -> float:
        return (c.t_start_ns + c.t_end_ns) * 0.5e-9

    def _on_cloud(self, c: Cloud) -> None:
        if not self.lockstep:
            self.monitor.update(c.points, self._t_mid(c))
            self.taken += 1
            return
        with self._cond:
            prev = self._recent[-1] if self._recent else None
            if prev is not None and c.seq > prev.seq and c.t_end_ns > prev.t_end_ns:
                p = (c.t_end_ns - prev.t_end_ns) // (c.seq - prev.seq)
                self._period_ns = p if self._period_ns is None else min(self._period_ns, p)
            elif prev is not None and c.seq <= prev.seq:  # the sensor restarted: a new grid
                self._recent.clear()
                self._period_ns = None
                self._last_ns = None
            self._recent.append(c)
            self._cond.notify_all()

    def poll(self, t_ctrl: float) -> Cloud | None:
        """Lockstep: hand the monitor the cloud due at the cycle ending at t_ctrl (see the table);
        the cloud taken, or None. Real time: nothing to do."""
        if not self.lockstep:
            return None
        limit = round(t_ctrl * 1e9) - self.latency_ns
        with self._cond:
            if not self._recent:
                return None
            due = self._due(limit)
            if due is not None and (self._last_ns is None or due > self._last_ns):
                end = time.monotonic() + self.wait_s
                while self._recent[-1].t_end_ns < due:
                    left = end - time.monotonic()
                    if left <= 0:
                        self.late += 1
                        break
                    self._cond.wait(left)
            got = [c for c in self._recent if c.t_end_ns <= limit]
            if not got or (self._last_ns is not None and got[-1].t_end_ns <= self._last_ns):
                return None
            c = got[-1]
            self._last_ns = c.t_end_ns
        self.monitor.update(c.points, self._t_mid(c))
        self.taken += 1
        return c

    def _due(self, limit: int) -> int | None:
        """t_end (ns) of the newest grid cloud at or before `limit`; None while the grid is unknown."""
        p = self._period_ns
        if p is None or p <= 0:
            return None
        ref = self._recent[-1].t_end_ns
        if ref >= limit:
            return None if ref > limit else ref
        return ref + ((limit - ref) // p) * p


__all__ = ["CloudFeed", "LATENCY"]
