"""Start skew of ``start_synchronised``: two arms of one emulated cell (real-time clock), each armed
with a trajectory and started by one token the PC writes to one arm's RTDE inputs and then the
other's. Prints how many control cycles apart the two arms began to move (median, p99, max) over
--runs starts; an idle host gives 0-3 cycles, a loaded one as many as the PC was held between the
two writes (tests/integration/test_driver_emulator.py asserts only that both start).

    python bench/sync_start.py [--runs 20]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.controller.driver import TrajectoryResult, start_synchronised

from bench._stats import summary
from tests.integration import emulator_process
from tests.integration.test_driver_emulator import _motion_start, drivers

STEP = 0.002


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=20)
    args = ap.parse_args()
    emu = emulator_process.start("--model", "ur10e", "--boot", "running")
    skews = []
    try:
        arms = drivers(emu)
        try:
            for d in arms:
                d.start_program()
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
    print(f"start_synchronised, 2 UR10e arms, {args.runs} starts: skew {summary(skews, ' cycles')}")


if __name__ == "__main__":
    main()
