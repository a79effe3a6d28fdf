"""Interpreter cost per arm per cycle for ur_rtde's control script (idle command loop and a
servoJ stream), and the virtual-clock speed of a 2-arm cell running it.

The script is captured at run time from the installed ur-rtde wheel (never stored here). Inputs
are written into the arm's RTDE registers as the RTDE service would.

    python bench/interpreter_cost.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "urscript"))

from urhil.emulator import config  # noqa: E402
from urhil.emulator.cell import Cell  # noqa: E402

from bench._stats import summary  # noqa: E402

VERSIONS = {"ur10e": (5, 15, 0, 114234), "ur10": (3, 15, 8, 106339)}


def timed_engine(arm, samples: list[int]) -> None:
    engine = arm.slot.engine
    inner = engine.step

    def step() -> bool:
        t0 = time.perf_counter_ns()
        done = inner()
        samples.append(time.perf_counter_ns() - t0)
        return done

    engine.step = step


def run(model: str, seconds: float) -> None:
    from urscript_rtde_capture import capture_control_script

    script = capture_control_script(VERSIONS[model])
    cell = Cell(config.build(model=model, clock="virtual", boot="running", control_port=None))
    samples = {name: [] for name in cell.arms}
    for name, arm in cell.arms.items():
        timed_engine(arm, samples[name])
        arm.run_program("rtde_control", script)
    cell.run_cycles(200)
    assert all(a.status.registers.output_int[0] == 1 for a in cell.arms.values()), "script not ready"
    dt = cell.period
    n = int(seconds / dt)
    for s in samples.values():
        s.clear()
    t0 = time.perf_counter()
    cell.run_cycles(n)
    idle_wall = time.perf_counter() - t0
    idle = {k: list(v) for k, v in samples.items()}
    for s in samples.values():
        s.clear()
    q0 = {name: a.status.q_actual for name, a in cell.arms.items()}
    t0 = time.perf_counter()
    for i in range(n):
        for name, arm in cell.arms.items():
            r = arm.status.registers
            q = list(q0[name])
            q[0] += 0.2 * math.sin(2 * math.pi * 0.5 * i * dt)
            r.input_int[0] = 11
            r.input_double[0:11] = [*q, 0.5, 0.5, dt, 0.1, 300.0]
        cell.cycle()
    servo_wall = time.perf_counter() - t0
    moved = max(abs(a.status.q_actual[0] - q0[n_][0]) for n_, a in cell.arms.items())
    print(f"{model} ({cell.period * 1e3:.0f} ms cycle), ur_rtde control script on both arms")
    for name in cell.arms:
        print(f"  {name} idle loop:  {summary(idle[name], ' us', 1e-3)}")
        print(f"  {name} servoJ:     {summary(samples[name], ' us', 1e-3)}")
    print(f"  virtual clock, 2 arms: idle {n / idle_wall:,.0f} cycles/s ({n * dt / idle_wall:.1f}x real time), "
          f"servoJ {n / servo_wall:,.0f} cycles/s ({n * dt / servo_wall:.1f}x); joint 0 moved {moved:.3f} rad")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    for model in VERSIONS:
        run(model, args.seconds)


if __name__ == "__main__":
    main()
