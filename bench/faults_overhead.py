"""Cost of the fault layer.

1. Per message, in process: the nominal ``Pipe``, a ``FaultPipe`` with no fault (outbound, and
   inbound RTDE with boundary tracking), with latency active (push + release), with a drop.
2. RTDE period at 500 Hz, in one emulator process (real-time clock, 2 UR10e): the left arm's
   connections go through the fault layer, the right arm's get the nominal pipe
   (URHIL_FAULTS_BYPASS=right); raw probes time every package on arrival. Measured with the
   fault layer idle, then with a constant 5 ms latency on every channel of the left arm.

    python bench/faults_overhead.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import os
import random
import struct
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.emulator.faults.pipes import Drop, FaultPipe, Latency, Stats
from urhil.emulator.transport.pipe import Pipe
from urhil.models.ports import PORTS

N = 200_000


class _Clock:
    now_ns = 0


def per_message() -> dict[str, float]:
    msg = struct.pack(">HB", 1180, ord("U")) + bytes(1177)  # a typical ur_rtde output package
    inp = struct.pack(">HB", 40, ord("U")) + bytes(37)
    out: dict[str, float] = {}

    def timeit(name: str, fn) -> None:
        fn(1000)
        t0 = time.perf_counter_ns()
        fn(N)
        out[name] = (time.perf_counter_ns() - t0) / N / 1e3

    nominal = Pipe()
    timeit("nominal Pipe.outbound", lambda n: [nominal.outbound(msg) for _ in range(n)])
    clock = _Clock()
    idle = FaultPipe(clock, "left", "rtde")
    timeit("FaultPipe idle, outbound", lambda n: [idle.outbound(msg) for _ in range(n)])
    timeit("FaultPipe idle, inbound RTDE (tracked)", lambda n: [idle.inbound(inp) for _ in range(n)])

    lat = FaultPipe(clock, "left", "rtde")
    lat.from_arm.attach(Latency("f", Stats(), None, 4_000_000, 0, "uniform", random.Random(1)))

    def latency(n: int) -> None:
        for _ in range(n):
            clock.now_ns += 2_000_000
            lat.outbound(msg)
            lat.release_outbound()

    timeit("FaultPipe latency 4 ms, outbound + release", latency)
    drop = FaultPipe(clock, "left", "rtde")
    drop.from_arm.attach(Drop("f", Stats(), None, {"model": "bernoulli", "p": 0.1}, random.Random(1)))
    timeit("FaultPipe drop 10 %, outbound", lambda n: [drop.outbound(msg) for _ in range(n)])
    return out


def arrivals(host: str, port: int, seconds: float, out: dict, key: str) -> None:
    from tests.integration.rtde_probe import RTDEProbe

    p = RTDEProbe(host, port)
    p.setup(["timestamp"], 500.0)
    p.start()
    t = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        typ, _ = p.recv_package()
        if typ == ord("U"):
            t.append(time.perf_counter())
    p.close()
    out[key] = np.diff(np.array(t)) * 1e3


def period(seconds: float) -> None:
    from tests.integration import emulator_process

    os.environ["URHIL_FAULTS_BYPASS"] = "right"
    emu = emulator_process.start("--model", "ur10e", "--boot", "running", "--host", "127.0.0.71")
    try:
        rows = []
        for phase in ("idle", "latency 5 ms"):
            if phase != "idle":
                emu.control.add_fault(kind="latency", arm="left", channel="*", delay=0.005)
            res: dict = {}
            ths = [threading.Thread(target=arrivals, args=("127.0.0.71", PORTS["rtde"] + off, seconds, res, arm))
                   for arm, off in (("left", 0), ("right", 100))]
            for t in ths:
                t.start()
            for t in ths:
                t.join()
            rows.append((phase, res))
        status = emu.control.status()
    finally:
        rc = emu.stop()
        if rc not in (0, None):
            print(f"emulator exit code {rc}:\n" + "".join(emu.lines[-30:]))
    print(f"\nRTDE period at 500 Hz, one emulator process, {seconds:.0f} s per phase "
          f"(inter-arrival ms at a raw probe):")
    for phase, res in rows:
        lp, rp = (float(np.percentile(res[a], 99)) for a in ("left", "right"))
        print(f"  fault layer {phase:<13} left (fault layer) p99 {lp:.3f} ms | right (nominal pipe) "
              f"p99 {rp:.3f} ms | ratio {lp / rp:.3f} | medians {np.median(res['left']):.3f} / "
              f"{np.median(res['right']):.3f} ms (n={res['left'].size}/{res['right'].size})")
    print(f"  cell cycle cpu: {status['cycle_cpu_us']}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    print("Per message (µs, RTDE output package of 1180 bytes; inbound 40 bytes):")
    for name, us in per_message().items():
        print(f"  {name:<44} {us:.3f}")
    period(args.seconds)


if __name__ == "__main__":
    main()
