"""The joint-state pair: both arms' states on one time base.

Clocks. Each arm stamps its packages with its own controller time tau; the host notes each
package's arrival h = tau * (1 + r) + c + latency, latency >= 0 and jittery. ``ClockEstimator``
fits the lower envelope of h - tau against tau (the minimum of each chunk of packages, then a
robust Theil-Sen line through those minima): c is the offset, r the drift of that arm's clock
against the host's. Maps go both ways: ``to_host(tau)``, ``to_ctrl(h)``. In lockstep the host
clock means nothing; ``FixedClock`` maps tau by a constant (set when the loop starts), so the
pair depends on controller timestamps only and runs are deterministic. There an arm's age is
counted in its own controller time too: its newest cycle end (``on_cycle``: a state, or the
cell's tick when a fault held the state) minus its newest state.

Pair. ``StateSync`` keeps the last few states of every arm in a tuple that the receive thread
replaces whole (publishing is one reference assignment: no lock on the read side). ``pair(T)``
takes a common host instant T, maps it into each arm's controller time and interpolates that
arm's joints there (linear between the bracketing packages; past the newest, extrapolated with
its qd for at most ``max_extrapolate`` cycles). ``latest_pair()`` uses the newest instant every
arm has reached. An arm whose newest state is older than ``stale_cycles`` cycles is stale.

A restarted stream (an arm's timestamp going back: a new connection to a restarted controller,
whose clock starts again near its boot) drops that arm's history and, on the host clock, its clock
estimate: the old offset is off by the restart and its lower envelope would hold the old fit for a
whole window. A reconnect to a controller that kept running keeps its timestamps increasing and
keeps the estimate. (Lockstep's fixed offsets are set when the loop starts, so they stay.)
The condition variable only wakes the control loop; readers never take it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from urhil.controller.hal.base import ArmState

Array = NDArray[np.float64]

HISTORY = 6  # states kept per arm
MAX_DRIFT = 5e-3  # controller clocks drift by ppm; a fit beyond this is latency, not drift


class ClockEstimator:
    """Host time of an arm's controller timestamps (lower-envelope line fit, see module doc)."""

    def __init__(self, window: int = 2000, chunk: int = 25, refit_every: int = 25) -> None:
        self.window, self.chunk, self.refit_every = window, chunk, refit_every
        self._tau = np.zeros(window)
        self._d = np.zeros(window)
        self._n = 0  # samples seen
        self.offset = 0.0  # c
        self.drift = 0.0  # r
        self._tau0 = 0.0  # fit reference (keeps the numbers small)
        self.fits = 0

    @property
    def ready(self) -> bool:
        return self.fits > 0

    @property
    def samples(self) -> int:
        return self._n

    def add(self, tau: float, host: float) -> None:
        i = self._n % self.window
        self._tau[i], self._d[i] = tau, host - tau
        self._n += 1
        if self._n == 1:
            self._tau0, self.offset = tau, host - tau
        elif self._n < self.chunk:
            self.offset = min(self.offset, host - tau)
        elif self._n % self.refit_every == 0:
            self.refit()

    def refit(self) -> None:
        n = min(self._n, self.window)
        start = self._n - n
        idx = (np.arange(start, self._n) % self.window)
        tau, d = self._tau[idx], self._d[idx]
        k = n // self.chunk
        if k < 1:
            return
        tt, dd = tau[: k * self.chunk].reshape(k, self.chunk), d[: k * self.chunk].reshape(k, self.chunk)
        j = np.argmin(dd, axis=1)
        tm, dm = tt[np.arange(k), j], dd[np.arange(k), j]
        if k >= 4 and tm[-1] - tm[0] > 1.0:
            # Theil-Sen line through the minima: a latency step or a stalled stretch covering less
            # than about half the window moves neither slope nor offset (a least-squares line would
            # tilt towards it and make late states look fresh).
            x = tm - tm[0]
            i, j = np.triu_indices(k, 1)
            a = float(np.median((dm[j] - dm[i]) / (x[j] - x[i])))
            a = min(max(a, -MAX_DRIFT), MAX_DRIFT)
            b = float(np.median(dm - a * x))
            self._tau0, self.drift, self.offset = float(tm[0]), a, b
        else:
            self._tau0, self.drift, self.offset = float(tm[-1]), 0.0, float(dm.min())
        self.fits += 1

    def to_host(self, tau: float) -> float:
        return tau + self.offset + self.drift * (tau - self._tau0)

    def to_ctrl(self, host: float) -> float:
        return self._tau0 + (host - self.offset - self._tau0) / (1.0 + self.drift)


class FixedClock:
    """Lockstep: host time := controller time + a constant chosen when the loop starts."""

    def __init__(self) -> None:
        self.offset = 0.0
        self.drift = 0.0
        self.ready = True

    def add(self, tau: float, host: float) -> None:
        pass

    def to_host(self, tau: float) -> float:
        return tau + self.offset

    def to_ctrl(self, host: float) -> float:
        return host - self.offset


@dataclass(frozen=True, slots=True)
class StatePair:
    """Every arm's joints at one instant (host time ``t``), plus what the supervisor needs."""

    t: float
    q: Array  # all joints, cell order (12 for the dual cell)
    qd: Array
    t_ctrl: tuple[float, ...]  # each arm's controller time of that instant
    states: tuple[ArmState, ...]  # each arm's newest state
    age: tuple[float, ...]  # host s since each newest state arrived (at the time of the call)
    stale: tuple[bool, ...]

    @property
    def skew(self) -> float:
        """Spread of the arms' controller times of this instant (0 for one clock; with clock
        faults subtract their offsets to get the true residual skew)."""
        return max(self.t_ctrl) - min(self.t_ctrl)


class StateSync:
    """Latest states of every arm and their clocks; builds ``StatePair``s (see module doc)."""

    def __init__(self, arms: Sequence[str], periods: Sequence[float], *, lockstep: bool = False,
                 stale_cycles: float = 3.0, max_extrapolate: float = 1.5) -> None:
        self.arms = tuple(arms)
        self.index = {a: i for i, a in enumerate(self.arms)}
        self.periods = tuple(periods)
        self.lockstep = lockstep
        self.clocks: list[ClockEstimator | FixedClock] = [FixedClock() if lockstep else ClockEstimator()
                                                           for _ in self.arms]
        self._hist: list[tuple[ArmState, ...]] = [() for _ in self.arms]
        self.stale_cycles, self.max_extrapolate = stale_cycles, max_extrapolate
        self.cond = threading.Condition()
        self.links = [True for _ in self.arms]
        self.updates = 0
        self.clock_resets = 0
        self.cycle_t = [float("-inf") for _ in self.arms]  # lockstep: newest cycle end per arm

    # -- writers (receive threads) -----------------------------------------------------------------

    def on_state(self, st: ArmState) -> None:
        i = self.index[st.arm]
        h = self._hist[i]
        if h and st.t_ctrl <= h[-1].t_ctrl:  # a reconnect restarted the stream: forget the old
            h = ()
            if isinstance(self.clocks[i], ClockEstimator):
                self.clocks[i] = ClockEstimator()
                self.clock_resets += 1
        self.clocks[i].add(st.t_ctrl, st.t_host)
        self._hist[i] = (h + (st,))[-HISTORY:]
        self.links[i] = True
        with self.cond:
            self.updates += 1
            self.cond.notify_all()

    def on_cycle(self, arm: str, t_ctrl: float) -> None:
        """Lockstep: arm's cycle at controller time ``t_ctrl`` ended (with or without a state)."""
        self.cycle_t[self.index[arm]] = t_ctrl
        with self.cond:
            self.updates += 1
            self.cond.notify_all()

    def on_link(self, arm: str, up: bool) -> None:
        self.links[self.index[arm]] = up
        with self.cond:
            self.updates += 1
            self.cond.notify_all()

    def wait(self, updates: int, timeout: float) -> int:
        """Block until something changed after ``updates`` (or timeout); the new count."""
        with self.cond:
            if self.updates == updates:
                self.cond.wait(timeout)
            return self.updates

    # -- readers ------------------------------------------------------------------------------------

    def latest(self, arm: str | int) -> ArmState | None:
        h = self._hist[arm if isinstance(arm, int) else self.index[arm]]
        return h[-1] if h else None

    def history(self, arm: str | int) -> tuple[ArmState, ...]:
        return self._hist[arm if isinstance(arm, int) else self.index[arm]]

    def age(self, i: int, now: float) -> float:
        """How old arm i's newest state is, in its controller time: excess latency included."""
        h = self._hist[i]
        if not h:
            return float("inf")
        if self.lockstep and self.cycle_t[i] > float("-inf"):
            return max(0.0, self.cycle_t[i] - h[-1].t_ctrl)
        return now - self.clocks[i].to_host(h[-1].t_ctrl)

    def align_lockstep(self) -> None:
        """Lockstep: put every arm's newest state on the same instant (they are the same cycle)."""
        newest = [h[-1].t_ctrl if h else 0.0 for h in self._hist]
        for c, tau in zip(self.clocks, newest, strict=True):
            assert isinstance(c, FixedClock)
            c.offset = newest[0] - tau

    def common_instant(self) -> float | None:
        """The newest host instant that every arm has a state for."""
        ts = []
        for c, h in zip(self.clocks, self._hist, strict=True):
            if not h:
                return None
            ts.append(c.to_host(h[-1].t_ctrl))
        return min(ts)

    def now(self) -> float:
        """Host time now (lockstep: the newest common controller instant)."""
        if self.lockstep:
            t = self.common_instant()
            return 0.0 if t is None else t
        return time.perf_counter()

    def pair(self, t: float, now: float | None = None) -> StatePair | None:
        hists = list(self._hist)  # one consistent set of references
        if not all(hists):
            return None
        now = self.now() if now is None else now
        qs, qds, taus, ages, stale = [], [], [], [], []
        for i, h in enumerate(hists):
            c, dt = self.clocks[i], self.periods[i]
            tau = c.to_ctrl(t)
            q, qd = _interpolate(h, tau, self.max_extrapolate * dt)
            qs.append(q)
            qds.append(qd)
            taus.append(tau)
            age = self.age(i, now) if self.lockstep else now - c.to_host(h[-1].t_ctrl)
            ages.append(age)
            stale.append(age > self.stale_cycles * dt or not self.links[i])
        return StatePair(t, np.concatenate(qs), np.concatenate(qds), tuple(taus), tuple(h[-1] for h in hists),
                         tuple(ages), tuple(stale))

    def latest_pair(self) -> StatePair | None:
        t = self.common_instant()
        return None if t is None else self.pair(t)


def _interpolate(h: tuple[ArmState, ...], tau: float, max_extra: float) -> tuple[Array, Array]:
    last = h[-1]
    if tau >= last.t_ctrl:
        dt = min(tau - last.t_ctrl, max_extra)
        return last.q + last.qd * dt, last.qd
    for k in range(len(h) - 1, 0, -1):
        a, b = h[k - 1], h[k]
        if a.t_ctrl <= tau:
            f = (tau - a.t_ctrl) / (b.t_ctrl - a.t_ctrl)
            return a.q + (b.q - a.q) * f, a.qd + (b.qd - a.qd) * f
    return h[0].q, h[0].qd  # older than the history: the oldest we have
