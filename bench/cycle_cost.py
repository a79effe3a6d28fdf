"""Emulator CPU time per cycle for a 2-arm cell, and virtual-clock speed with no client attached.

    python bench/cycle_cost.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.emulator import config
from urhil.emulator.cell import Cell

from bench._stats import summary


def run(model: str, seconds: float) -> None:
    cell = Cell(config.build(model=model, clock="virtual", boot="running", control_port=None))
    for name, q in (("left", [0.4, -1.3, 1.4, -1.7, -1.4, 0.3]), ("right", [-0.4, -1.8, 1.7, -1.4, -1.7, -0.3])):
        cell.arms[name].move_joints(q, v=0.5, a=1.0)
    cell.run_cycles(200)  # warm up
    cell.cycle_cpu_ns.clear()
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        cell.run_cycles(100)
        n += 100
    wall = time.perf_counter() - t0
    period = cell.period
    print(f"{model}: cycle {period * 1e3:.0f} ms, 2 arms, no clients")
    print(f"  CPU per cycle: {summary(list(cell.cycle_cpu_ns), ' us', 1e-3)}")
    print(f"  virtual clock: {n / wall:,.0f} cycles/s = {n * period / wall:.1f}x real time")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    for model in ("ur10e", "ur10"):
        run(model, args.seconds)


if __name__ == "__main__":
    main()
