"""The dual-arm controller's loop on an emulated UR10e cell (``urhil emulate`` in its own process):

- loop cost per cycle (state in hand -> both commands sent), real time at 500 Hz, both arms;
- pair skew (spread of the arms' controller times of the state pair), real time;
- lockstep speed: control cycles per wall second when the loop drives the cell's clock;
- relative pose error (max, RMS, p95) of the standard carry at each speed, real time and lockstep;
- the stream lag: cycles by which each arm's physics follows its commands (the lag with the least
  median joint residual), and that residual: both arms should share one lag (one time axis).

    python bench/controller_loop.py [--speeds 0.1,0.25] [--backend own|ur_rtde] [--runs 1]

(tests/integration/test_controller.py asserts the lockstep figures; the real-time ones depend on
the host's load: on a loaded 2-core host ur_rtde's p95 went from 0.25-0.34 mm to 1.0-1.2 mm.)
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.scenarios.tasks import carry_errors

from bench._stats import summary
from tests.integration import emulator_process as ep
from tests.integration.controller_cell import controller_for, standard_carry


def stream_lag(emu, c, run, arm: int) -> tuple[int, float]:
    """Cycles by which arm's physics follows its commands over a run (the lag with the least
    median joint residual), and that residual (rad)."""
    dt = c.period
    cmd = {round(run.t_ctrl_start + x.t_traj, 6): x.q for x in c.commands if x.arm == arm}
    trace = [(round(t, 6), np.array(q)) for t, q in emu.control.trace(c.names[arm], run.t_ctrl_start)
             if t <= run.t_ctrl_start + run.t_end]
    best = (0, float("inf"))
    for lag in range(12):
        res = [np.abs(q - cmd[k]).max() for t, q in trace if (k := round(t - lag * dt, 6)) in cmd]
        if len(res) > 100 and np.median(res) < best[1]:
            best = (lag, float(np.median(res)))
    return best


def session(lockstep: bool, backend: str, speeds: list[float], runs: int) -> None:
    lease = ep.SubnetLease.acquire()
    args = ["--model", "ur10e", "--boot", "running", "--hosts", f"{lease.host(2)},{lease.host(3)}"]
    emu = ep.start(*args, *(["--clock", "lockstep"] if lockstep else []))
    kw = {"lockstep_start": 63.0} if lockstep else {"stale_after": 0.25}
    c = controller_for(emu, "ur10e", backend=backend, lockstep=lockstep, **kw)
    mode = "lockstep" if lockstep else "real time"
    try:
        c.connect()
        task = standard_carry(c.kin)
        cost: list[int] = []
        skew: list[float] = []
        for speed in speeds:
            for _ in range(runs):
                c.move_to(task.q_start, max_recoveries=10)
                w0 = time.perf_counter()
                res = c.carry([task.goal], rel=task.rel, tcp_speed=speed, max_recoveries=10)
                wall = time.perf_counter() - w0
                cycles = sum(r.cycles for r in res.runs)
                for r in res.runs:
                    cost += r.cost_ns
                    skew += r.skew
                if not any(r.completed and r.label == "carry" for r in res.runs):
                    print(f"{backend} {mode} {speed} m/s: no carry ran to its end ({len(res.faults)} faults)")
                    continue
                dp, dr = carry_errors(emu, c.kin, res, task.rel)
                extra = f", {cycles / wall:.0f} cycles/s" if lockstep else ""
                last = [r for r in res.runs if r.completed and r.label == "carry"][-1]
                lags = [stream_lag(emu, c, last, arm) for arm in (0, 1)]
                print(f"{backend} {mode} {speed} m/s: relative pose error max {dp.max() * 1e3:.3f} mm "
                      f"RMS {np.sqrt(np.mean(dp**2)) * 1e3:.3f} mm p95 {np.percentile(dp, 95) * 1e3:.3f} mm, "
                      f"rotation max {math.degrees(dr.max()):.4f} deg RMS {math.degrees(np.sqrt(np.mean(dr**2))):.4f} "
                      f"deg; {len(res.faults)} faults{extra}; stream lag (cycles, median residual mrad) "
                      f"left {lags[0][0]} {lags[0][1] * 1e3:.2f}, right {lags[1][0]} {lags[1][1] * 1e3:.2f}")
        print(f"{backend} {mode}: loop cost per cycle  {summary(cost, ' us', 1e-3)}")
        if not lockstep:
            print(f"{backend} {mode}: pair skew |dt|       {summary(np.abs(skew), ' us', 1e6)}")
            late = emu.control.status().get("late_cycles")
            print(f"{backend} {mode}: emulator late cycles during the session: {late}")
    finally:
        c.close()
        emu.stop()
        lease.release()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speeds", default="0.1,0.25")
    ap.add_argument("--backend", default="own", choices=["own", "ur_rtde"])
    ap.add_argument("--runs", type=int, default=1, help="carries per speed")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)  # the supervisor's fault warnings: summarised below
    speeds = [float(s) for s in args.speeds.split(",")]
    session(False, args.backend, speeds, args.runs)
    if args.backend == "own":
        session(True, args.backend, speeds, args.runs)


if __name__ == "__main__":
    main()
