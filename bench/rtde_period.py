"""RTDE output period at 500 Hz: 2 arms, one ur_rtde RTDEReceiveInterface per arm (each in its own
process: ur_rtde holds the GIL while it blocks), for --seconds (default 60).

Measured twice:
* at the client: a raw RTDE probe per arm timestamps every package on arrival (deviation of the
  inter-arrival time from 2 ms; packages arriving later than 2 ms after the previous one);
* at the source: the emulator's clock records how late each cycle started against its grid.

    python bench/rtde_period.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from tests.integration import emulator_process
from tests.integration.rtde_probe import RTDEProbe

UR_RTDE_CLIENT = textwrap.dedent("""
    import sys, time, rtde_receive
    r = rtde_receive.RTDEReceiveInterface(sys.argv[1], 500.0)
    n, last = 0, None
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        t = r.getTimestamp()
        n += t != last
        last = t
        time.sleep(0.001)
    print(n)
    r.disconnect()
""")


def probe_arrivals(host: str, seconds: float, out: dict) -> None:
    p = RTDEProbe(host)
    p.setup(["timestamp"], 500.0)
    p.start()
    arrivals, stamps = [], []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t, payload = p.recv_package()
        if t == ord("U"):
            arrivals.append(time.perf_counter())
            stamps.append(payload)
    p.close()
    out[host] = (np.array(arrivals), len(stamps))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    emu = emulator_process.start("--model", "ur10e", "--boot", "running")
    try:
        clients = [subprocess.Popen([sys.executable, "-c", UR_RTDE_CLIENT, host, str(args.seconds)],
                                    stdout=subprocess.PIPE, text=True) for host in emu.endpoints.values()]
        time.sleep(0.5)
        results: dict = {}
        threads = [threading.Thread(target=probe_arrivals, args=(h, args.seconds, results))
                   for h in emu.endpoints.values()]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        status = emu.control.status()
        distinct = [c.communicate(timeout=30)[0].strip() for c in clients]
    finally:
        emu.stop()
    print(f"RTDE at 500 Hz, 2 arms (UR10e), {args.seconds:.0f} s, one ur_rtde receive client per arm")
    for (host, (arr, n)), d in zip(results.items(), distinct, strict=True):
        period = np.diff(arr) * 1e3
        dev = np.abs(period - 2.0)
        print(f"  {host}: {n} packages; inter-arrival deviation from 2 ms: median {np.median(dev):.3f} ms, "
              f"p99 {np.percentile(dev, 99):.3f} ms, max {dev.max():.3f} ms; "
              f"periods > 2.5 ms: {(period > 2.5).sum()}, > 4 ms: {(period > 4.0).sum()}; "
              f"ur_rtde saw {d} distinct timestamps")
    late = status["cycle_start_lateness_us"]
    print(f"  emulator: cycles started late {status['late_cycles']} of {status['cycle']}; "
          f"start lateness median {late['median']:.1f} us, p99 {late['p99']:.1f} us, max {late['max']:.1f} us; "
          f"CPU per cycle median {status['cycle_cpu_us']['median']:.1f} us, p99 {status['cycle_cpu_us']['p99']:.1f} us")


if __name__ == "__main__":
    main()
