"""Residual skew of the joint-state pair (controller/state.py) under clock faults.

The pair interpolates each arm's states to one host instant through that arm's clock estimate.
Its residual skew is how far apart the physical instants of the two interpolated states are:

* live: an emulated cell (own process) with both arms' controller clocks offset (different
  boot times); the physics trace gives each arm's timestamp of every cell cycle, so a pair's
  controller time of each arm maps to a physical instant (cycle index, interpolated) exactly;
* replay: the same run's packages (real host arrival times, real jitter) re-timed as arms
  whose clocks drift smoothly (ppm) and whose cycles are offset in phase by a fraction of a
  cycle, fed through a fresh ``StateSync``: the truth is known exactly by construction. (The
  emulator cannot show either on the physics: both arms run in one cell cycle, its drift fault
  adds whole ticks -- a 2 ms sawtooth against a drifting clock -- and its phase-offset fault is
  as precise as the host's sleep; bench/pair_skew.py prints those figures too.)

The bound is the issue's 0.3 ms. Skew is about timestamps: host load delays packages, which the
estimator's lower envelope ignores, so the bound is asserted on the p99 even on a noisy host.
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


def test_pair_skew_with_offset_drifting_and_phased_clocks(start_emulator) -> None:
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    for arm, s in OFFSETS.items():
        emu.control.add_fault({"kind": "clock_offset", "arm": arm, "seconds": s})
    c = controller_for(emu, "ur10e", stale_after=0.25)
    states = record_states(c)
    c.connect()
    try:
        pairs = sample_pairs(c.sync, 6.0)
        res, stamp_offset = live_residuals(emu, pairs, c.period)
    finally:
        c.close()
    spread = np.median(np.abs(pairs[:, 0] - pairs[:, 1]))
    print(f"live, clocks offset {OFFSETS} (controller times {spread:.4f} s apart): residual skew {figures(res)}")
    assert len(res) > 1000 and abs(spread - 1.6346) < 0.002  # the offsets are in the timestamps
    assert np.percentile(np.abs(res), 99) <= BOUND
    # the same packages as smoothly drifting clocks, cycles offset in phase
    for ppm, phase in (((100.0, -80.0), (0.0, 0.37)), ((1000.0, -500.0), (0.25, 0.75))):
        rr = replay_residuals(states, c.period, stamp_offset, ppm, phase)
        warm = rr[len(rr) // 4:]  # after the first second of estimates (connect() waits as long)
        print(f"replay, drift {ppm} ppm, phase {phase} cycles: residual skew {figures(warm)}")
        assert len(warm) > 1000 and np.percentile(np.abs(warm), 99) <= BOUND
