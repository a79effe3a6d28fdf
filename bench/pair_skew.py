"""Residual skew of the joint-state pair under clock faults (see tests/integration/test_state_skew.py).

Live, on an emulated UR10e cell (``urhil emulate`` in its own process), against the physics trace:
no fault; both clocks offset; the emulator's drift fault (whole ticks: a 2 ms sawtooth against
any linear clock, so the figure shows the emulation's limit, not the estimator's); its phase-offset
fault (outputs released a fraction of a cycle late by the host's sleep: truth = trace + fraction).
Replay: each live run's packages (real arrival jitter) re-timed as smoothly drifting clocks
with cycles offset in phase, through a fresh StateSync (exact truth). During a carry (the control
loop running) unless --idle. --stamps picks the host arrival times: the kernel's receive timestamps
(controller/driver/rtde.py, the default), perf_counter after the read ("arrival"), or "both": each
case runs twice, arrival first, on the same machine minutes apart.

    python bench/pair_skew.py [--seconds 6] [--idle] [--stamps kernel|arrival|both] [--cases N]
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.controller.driver import rtde

from tests.integration import emulator_process as ep
from tests.integration.controller_cell import controller_for, standard_carry
from tests.integration.test_state_skew import (
    OFFSETS,
    figures,
    live_residuals,
    record_states,
    replay_residuals,
    sample_pairs,
)

CASES = {
    "no fault": ([], 0.0),
    "clocks offset": ([{"kind": "clock_offset", "arm": a, "seconds": s} for a, s in OFFSETS.items()], 0.0),
    "emulator drift +1000 ppm right (ticks)": ([{"kind": "clock_drift", "arm": "right", "ppm": 1000.0}], 0.0),
    "emulator phase 0.5 cycle right (host sleep)": (
        [{"kind": "phase_offset", "arm": "right", "channel": "rtde", "fraction": 0.5}], 0.5),
}
REPLAYS = [((0.0, 0.0), (0.0, 0.0)), ((100.0, -80.0), (0.0, 0.37)), ((1000.0, -500.0), (0.25, 0.75)),
           ((5000.0, 0.0), (0.0, 0.5))]


def case(name: str, specs: list[dict], phase: float, seconds: float, carry: bool, kernel: bool) -> None:
    rtde.KERNEL_STAMPS = kernel
    name = f"{name} [{'kernel' if kernel else 'arrival'}]"
    lease = ep.SubnetLease.acquire()
    emu = ep.start("--model", "ur10e", "--boot", "running", "--hosts", f"{lease.host(2)},{lease.host(3)}")
    try:
        for s in specs:
            emu.control.add_fault(s)
        c = controller_for(emu, "ur10e", stale_after=0.25)
        states = record_states(c)
        c.connect()
        try:
            worker = None
            if carry:
                task = standard_carry(c.kin)
                c.move_to(task.q_start, max_recoveries=10)
                worker = threading.Thread(target=c.carry, args=([task.goal],),
                                          kwargs={"rel": task.rel, "tcp_speed": 0.1, "max_recoveries": 10})
                worker.start()
            pairs = sample_pairs(c.sync, seconds)
            if worker is not None:
                worker.join()
            res, stamp_offset = live_residuals(emu, pairs, c.period)
            reads = [(b.driver.rtde.stamped_reads, b.driver.rtde.fallback_reads) for b in c.backends
                     if hasattr(b, "driver")]
        finally:
            c.close()
        res = res - phase * c.period  # the phase fault's truth: right's instants that much later
        print(f"live   {name:44s} {figures(res)}")
        print(f"       reads (kernel-stamped, fallback) per arm: {reads}")
        if name.split(" [")[0] in ("no fault", "clocks offset"):
            for ppm, ph in REPLAYS:
                rr = replay_residuals(states, c.period, stamp_offset, ppm, ph)
                label = f"replay of '{name}': drift {ppm} ppm, phase {ph}"
                print(f"replay {label:44s} {figures(rr[len(rr) // 4:])}")
        print(f"       emulator late cycles: {emu.control.status().get('late_cycles')}")
    finally:
        emu.stop()
        lease.release()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=6.0, help="sampling time per case")
    ap.add_argument("--idle", action="store_true", help="sample with the arms at rest (no carry)")
    ap.add_argument("--stamps", choices=("kernel", "arrival", "both"), default="kernel")
    ap.add_argument("--cases", type=int, default=len(CASES), help="only the first N cases")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    print(f"pair residual skew |physical instant left - right| ({'idle' if args.idle else 'during a carry'})")
    modes = {"kernel": [True], "arrival": [False], "both": [False, True]}[args.stamps]
    for name, (specs, phase) in list(CASES.items())[:args.cases]:
        for kernel in modes:
            case(name, specs, phase, args.seconds, not args.idle, kernel)


if __name__ == "__main__":
    main()
