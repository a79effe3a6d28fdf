"""Isolation under attack: how well one arm keeps real time while the other arm's ports are abused.

One ``urhil emulate`` cell (real-time clock); the right arm's RTDE ``timestamp`` stream is read
on a thread of its own, and each attack of tests/integration/test_bad_input.py is run against
the LEFT arm for --seconds. For each, the right arm's packages while it ran: the share of the
cycles real time would give, and the inter-arrival gaps (median, p99, max). The bound the
isolation claim names, per attack: at least 99 % of the cycles, no gap over 20 ms.

The tests assert what holds on any host (the stream goes on, no package lost, timestamps on
the grid); these figures depend on the machine and its load, so they are printed here.

    python bench/isolation.py [--model ur10e|ur10] [--seconds 2]
"""

from __future__ import annotations

import argparse
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._stats import summary
from tests.integration import emulator_process
from tests.integration.raw_wire import LEFT, PORTS, RIGHT, RawRTDE, StreamWatch, connect, rtde_package

RATES = {"ur10e": (500.0, 0.002), "ur10": (125.0, 0.008)}
SHARE_BOUND, GAP_BOUND = 0.99, 0.020  # the isolation claim: >= 99 % of samples, no gap over 20 ms

FLOODS = {  # as in test_bad_input: written faster than the cell decodes it, never read
    "dashboard": b"x\n" * 8192,
    "rtde": rtde_package(0x58) * 5461,
    "primary": b"x\n" * 8192,
    "realtime": b"x\n" * 8192,
    "primary_ro": b"x\n" * 8192,
}
RTDE_BIG = ("timestamp,target_q,target_qd,target_qdd,target_current,target_moment,actual_q,actual_qd,"
            "actual_current,joint_control_output,actual_TCP_pose,actual_TCP_speed")


def flood(port: str) -> Callable[[threading.Event], None]:
    def run(stop: threading.Event) -> None:
        chunk = FLOODS[port]
        while not stop.is_set():  # a port that closes the flood is connected to again
            s = connect(PORTS[port], rcvbuf=4096)
            s.settimeout(0.5)
            try:
                while not stop.is_set():
                    try:
                        s.sendall(chunk)
                    except TimeoutError:
                        continue
                    time.sleep(0.001)
            except (BrokenPipeError, ConnectionResetError):
                pass
            finally:
                s.close()
    return run


def never_read(stop: threading.Event) -> None:
    r = RawRTDE(LEFT)
    r.use_protocol_2()
    r.setup_outputs(RTDE_BIG, 500.0)
    r.send(b"S")
    socks = [connect(PORTS[p], rcvbuf=4096) for p in ("primary", "secondary", "realtime",
                                                      "primary_ro", "secondary_ro", "realtime_ro")]
    stop.wait()
    r.close()
    for s in socks:
        s.close()


def big_scripts(stop: threading.Event) -> None:
    script = b"def endless():\n" + b"  textmsg(\"still going\")\n" * 80000
    while not stop.is_set():
        for port in ("primary", "secondary", "realtime"):
            s = connect(PORTS[port])
            try:
                s.sendall(script)
            except (BrokenPipeError, ConnectionResetError):
                pass
            s.close()


def garbage(stop: threading.Event) -> None:
    rng = np.random.default_rng(1)
    while not stop.is_set():
        for port in PORTS:
            s = connect(PORTS[port])
            try:
                s.sendall(rng.bytes(64 * 1024))
                s.shutdown(socket.SHUT_WR)
            except (BrokenPipeError, ConnectionResetError):
                pass
            s.close()


ATTACKS: dict[str, Callable[[threading.Event], None] | None] = {
    "none (baseline)": None,
    **{f"flood {p}": flood(p) for p in FLOODS},
    "clients that never read": never_read,
    "2 MB scripts on 30001-30003": big_scripts,
    "random bytes on every port": garbage,
}


def measure(watch: StreamWatch, attack: Callable[[threading.Event], None] | None, seconds: float,
            step: float) -> tuple[float, np.ndarray]:
    stop = threading.Event()
    thread = threading.Thread(target=attack, args=(stop,), daemon=True) if attack else None
    if thread:
        thread.start()
    mark, t0 = watch.mark(), time.monotonic()
    time.sleep(seconds)  # the measurement window
    samples, t1 = watch.since(mark), time.monotonic()
    stop.set()
    if thread:
        thread.join(10)
    arrivals = np.array([t0, *(a for a, _ in samples), t1])
    return len(samples) / ((t1 - t0) / step), np.diff(arrivals)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", choices=sorted(RATES), default="ur10e")
    ap.add_argument("--seconds", type=float, default=2.0, help="per attack")
    args = ap.parse_args()
    rate, step = RATES[args.model]
    emu = emulator_process.start("--model", args.model, "--hosts", f"{LEFT},{RIGHT}")
    watch = StreamWatch(RIGHT, rate)
    print(f"isolation: {args.model}, right arm's RTDE stream at {rate:.0f} Hz while the left arm is "
          f"attacked, {args.seconds:g} s per attack; bound >= {SHARE_BOUND:.0%} of cycles, gaps <= "
          f"{GAP_BOUND * 1e3:.0f} ms")
    status = None
    try:
        for name, attack in ATTACKS.items():
            share, gaps = measure(watch, attack, args.seconds, step)
            met = share >= SHARE_BOUND and gaps.max() <= GAP_BOUND
            print(f"  {name:28s} cycles {share:6.1%}  gaps {summary(gaps, ' ms', 1e3)}  "
                  f"{'meets' if met else 'MISSES'} the bound")
            if watch.error is not None:
                print(f"  right arm stream broke: {watch.error!r}")
                break
        status = emu.control.status()
    finally:
        watch.close()
        emu.stop()
    if status is not None:
        late = status["cycle_start_lateness_us"]
        print(f"  emulator: cycles started late {status['late_cycles']} of {status['cycle']}; start "
              f"lateness median {late['median']:.1f} us, p99 {late['p99']:.1f} us, max {late['max']:.1f} us")


if __name__ == "__main__":
    main()
