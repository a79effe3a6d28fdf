"""Residual skew of the joint-state pair (controller/state.py) under clock faults.

The pair interpolates each arm's states to one host instant through that arm's clock estimate.
Its residual skew is how far apart the physical instants of the two interpolated states are:

* replay (the behaviour test, deterministic): a package stream of two arms whose clocks drift
  smoothly (ppm) and whose cycles are offset in phase by a fraction of a cycle, arriving with the
  delays of a loaded host (seeded: jitter on every package, and host stalls after which the
  queued packages come in a burst), fed through a fresh ``StateSync``: the truth is known
  exactly by construction. The bound is the issue's 0.3 ms on the p99: the estimator's lower
  envelope ignores delays, so the verdict does not depend on them.
* live (a real-time smoke test): an emulated cell (own process) with both arms' controller clocks
  offset (different boot times): the pairs carry the offsets. Its residual skew against the
  physics trace is a real-time figure (the host's scheduling adds to it): bench/pair_skew.py
  prints it, and the replay of a live run's own packages.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from urhil.controller.hal import ArmState
from urhil.controller.state import StateSync

from tests.integration.controller_cell import controller_for

BOUND = 3e-4  # s, the requirement on the pair's residual skew
OFFSETS = {"left": -0.4, "right": 1.2346}  # s, clock_offset faults (whole ticks on the emulator)


def record_states(c) -> list[ArmState]:
    """Every state the controller's backends deliver, in arrival order (before connect())."""
    states: list[ArmState] = []
    for b in c.backends:
        b.set_listener(lambda st: (states.append(st), c.sync.on_state(st)), c.sync.on_link)
    return states


def sample_pairs(sync: StateSync, seconds: float) -> np.ndarray:
    """(controller time of arm 0, of arm 1) of the latest pair after every state, for a while."""
    out, updates = [], sync.updates
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        updates = sync.wait(updates, 0.01)
        p = sync.latest_pair()
        if p is not None:
            out.append(p.t_ctrl)
    return np.array(out)


def physical_cycles(trace: Sequence[tuple[float, object]], taus: np.ndarray) -> np.ndarray:
    """Cell cycle (fractional) of each controller time of one arm, from its physics trace (one
    entry per cell cycle since the emulator started: both arms' traces share the index)."""
    stamps = np.array([t for t, _ in trace])
    return np.interp(taus, stamps, np.arange(len(stamps), dtype=float))


def live_residuals(emu, pairs: np.ndarray, period: float) -> tuple[np.ndarray, float]:
    """The pairs' residual skews (s), and right's timestamp minus left's in one cell cycle."""
    traces = [emu.control.trace(a) for a in ("left", "right")]
    n = min(len(t) for t in traces)
    assert n * period < 110.0, "the trace must still start at the first cycle (120 s kept)"
    k = [physical_cycles(tr[:n], pairs[:, i]) for i, tr in enumerate(traces)]
    return (k[0] - k[1]) * period, traces[1][n - 1][0] - traces[0][n - 1][0]


def replay_residuals(states: Sequence[ArmState], period: float, stamp_offset: float, ppm: Sequence[float],
                     phase: Sequence[float]) -> np.ndarray:
    """Re-time recorded packages as clocks drifting by ``ppm`` with cycles ``phase`` (fractions of
    a cycle) late, replay them through a fresh StateSync, return the pairs' residual skews (s).
    ``stamp_offset``: right's timestamp minus left's in the same cell cycle (the live offsets).

    Arm i's cycle k happens at P_i(k) = t0 + (k * period + phase_i * period) / (1 + r_i): its
    package arrives at P_i(k) plus the latency the real package had (arrival - cycle start),
    stamped with the arm's own clock, as recorded."""
    names = ("left", "right")
    t_host0 = min(s.t_host for s in states)
    t_left = min(s.t_ctrl for s in states if s.arm == "left")
    tau0 = [t_left, t_left + stamp_offset]  # both arms' stamps of one cell cycle
    lat0 = min(s.t_host - t_host0 - (s.t_ctrl - tau0[names.index(s.arm)]) for s in states)

    def physical(i: int, tau: float | np.ndarray) -> float | np.ndarray:
        return ((tau - tau0[i]) + phase[i] * period) / (1.0 + ppm[i] * 1e-6)

    events = []
    for s in states:
        i = names.index(s.arm)
        lat = s.t_host - t_host0 - (s.t_ctrl - tau0[i]) - lat0  # >= 0: this package's delay
        events.append((physical(i, s.t_ctrl) + lat, s, i))
    events.sort(key=lambda e: e[0])
    sync = StateSync(names, [period, period])
    out = []
    for host, s, _ in events:
        sync.on_state(ArmState(s.arm, s.seq, s.t_ctrl, host, s.q, s.qd, s.target_q, s.robot_mode, s.safety_mode,
                               s.runtime_state, s.safety_status_bits, s.speed_scaling))
        if all(c.ready for c in sync.clocks) and (t := sync.common_instant()) is not None:
            p = sync.pair(t, now=host)
            if p is not None:
                out.append(float(physical(0, p.t_ctrl[0]) - physical(1, p.t_ctrl[1])))
    return np.array(out)


def figures(res: np.ndarray) -> str:
    a = np.abs(res) * 1e6
    return f"median {np.median(a):.1f} us  p99 {np.percentile(a, 99):.1f} us  max {a.max():.1f} us (n={a.size})"


def synthetic_states(seconds: float, period: float, seed: int) -> list[ArmState]:
    """Both arms' packages of one cell as a loaded host receives them: stamped on one clock (the
    replay re-times them as drifting, phased clocks), each delayed 0.1 ms plus an exponential
    jitter (mean 0.3 ms); every 0.5-2 s the host stalls 5-100 ms and the packages queued
    meanwhile arrive together at its end."""
    rng = np.random.default_rng(seed)
    n = int(seconds / period)
    cycles = np.arange(n) * period
    stall_at = np.cumsum(rng.uniform(0.5, 2.0, size=int(seconds) + 2))
    stalls = [(t, t + rng.uniform(0.005, 0.1)) for t in stall_at if t < seconds]
    out = []
    q = np.zeros(6)
    for arm in ("left", "right"):
        arrival = cycles + 1e-4 + rng.exponential(3e-4, size=n)
        for t0, t1 in stalls:
            held = (arrival >= t0) & (arrival < t1)
            arrival[held] = t1 + rng.exponential(5e-5, size=int(held.sum()))
        arrival = np.maximum.accumulate(arrival)  # one TCP stream: in order
        out += [ArmState(arm, k + 1, 100.0 + cycles[k], 10.0 + float(arrival[k]), q, q, q, 7, 1, 2, 1, 1.0)
                for k in range(n)]
    out.sort(key=lambda s: s.t_host)
    return out


def test_pair_skew_of_drifting_phased_clocks_under_host_delays() -> None:
    period = 0.002
    states = synthetic_states(8.0, period, seed=1)
    # measured: median 3.7 us p99 17.8 us; median 29.0 us p99 91.3 us (5000 ppm: p99 0.33 ms, the bench's)
    for ppm, phase in (((100.0, -80.0), (0.0, 0.37)), ((1000.0, -500.0), (0.25, 0.75))):
        rr = replay_residuals(states, period, 0.0, ppm, phase)
        warm = rr[len(rr) // 4:]  # after the first two seconds of estimates
        print(f"replay, drift {ppm} ppm, phase {phase} cycles: residual skew {figures(warm)}")
        assert len(warm) > 2000 and np.percentile(np.abs(warm), 99) <= BOUND


def test_live_pairs_carry_the_clock_offsets(start_emulator) -> None:
    """Real time: both arms' clocks offset; the pairs' controller times are that far apart (the
    median: a host stall makes a few pairs late, it does not move the offsets)."""
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    for arm, s in OFFSETS.items():
        emu.control.add_fault({"kind": "clock_offset", "arm": arm, "seconds": s})
    c = controller_for(emu, "ur10e", stale_after=0.25)
    c.connect()
    try:
        pairs = sample_pairs(c.sync, 2.0)
    finally:
        c.close()
    spread = np.median(pairs[:, 0] - pairs[:, 1])
    print(f"live, clocks offset {OFFSETS}: {len(pairs)} pairs, controller times {spread:.4f} s apart (median)")
    assert len(pairs) > 10 and abs(spread - (OFFSETS["left"] - OFFSETS["right"])) < 0.002
