"""Real-time figures of the production driver (controller/driver) against an emulated UR10e cell
(real-time clock), which tests/integration/test_driver_emulator.py leaves out of its verdicts:

* servo streaming: one servo target per RTDE package, a 0.5 Hz sine of 0.2 rad on the base joint
  for --seconds; the error of actual_q against the target sent for the package before (median,
  p90, p99, max). The PC is on the wall clock: a host stall delays targets by cycles.
* ``start_synchronised``: each arm armed with a trajectory and started by one token the PC writes
  to one arm's RTDE inputs and then the other's; how many control cycles apart the two arms began
  to move, over --runs starts (an idle host: 0-3; a loaded one: as long as the PC was held between
  the two writes).

    python bench/driver_timing.py [--seconds 4] [--runs 20]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.controller.driver import RobotMode, TrajectoryResult, start_synchronised

from bench._stats import summary
from tests.integration import emulator_process
from tests.integration.test_driver_emulator import _motion_start, drivers
from tests.integration.wait import until

STEP = 0.002


def until_at_rest(d) -> None:
    until(lambda: max(map(abs, d.rtde.wait_next(timeout=30).values["actual_qd"])) < 1e-3, 60, f"{d.name} at rest")


def servo_errors(d, seconds: float) -> list[float]:
    q0 = d.q()
    s = d.rtde.wait_next(timeout=30)
    t0, errs = s.timestamp, []
    while s.timestamp - t0 < seconds:
        q = list(q0)
        q[0] += 0.2 * math.sin(math.pi * (s.timestamp - t0))
        d.servo(q)
        s = d.rtde.wait_next(after=s.seq, timeout=30)
        errs.append(abs(s.values["actual_q"][0] - q[0]))
    d.idle()
    return errs[len(errs) // 4:]  # past the start-up


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--runs", type=int, default=20)
    args = ap.parse_args()
    emu = emulator_process.start("--model", "ur10e", "--boot", "running")
    skews, errs = [], []
    try:
        arms = drivers(emu)
        try:
            for d in arms:
                assert d.power_up() is RobotMode.RUNNING
                d.start_program()
            errs = servo_errors(arms[0], args.seconds)
            for d in arms:
                until_at_rest(d)
            for run in range(args.runs):
                q0 = [d.q() for d in arms]
                sign = 1 if run % 2 == 0 else -1  # back and forth
                trajs = [(0.3, [q[0] + sign * 0.05, *q[1:]], [0.0] * 6) for q in q0]
                seqs = [d.rtde.latest.seq for d in arms]  # type: ignore[union-attr]
                ids = start_synchronised([(d, [p]) for d, p in zip(arms, trajs, strict=True)], timeout=30)
                starts = [_motion_start(d, q, s, 30) for d, q, s in zip(arms, q0, seqs, strict=True)]
                for d, tid in zip(arms, ids, strict=True):
                    assert d.wait_trajectory(tid, 30) is TrajectoryResult.SUCCESS
                skews.append(abs(starts[0] - starts[1]) / STEP)
        finally:
            for d in arms:
                d.close()
    finally:
        emu.stop()
    e = np.asarray(errs) * 1e3
    print(f"servo stream, UR10e base joint, {args.seconds:g} s: |actual - target| median {np.median(e):.2f} mrad, "
          f"p90 {np.percentile(e, 90):.2f}, p99 {np.percentile(e, 99):.2f}, max {e.max():.2f} (n={e.size}; "
          "the test bounds p90 at 20 mrad)")
    print(f"start_synchronised, 2 UR10e arms, {args.runs} starts: skew {summary(skews, ' cycles')}")


if __name__ == "__main__":
    main()
