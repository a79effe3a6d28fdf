"""Age of ur_rtde's data under a latency fault: the arm's controller time minus the newest
timestamp ur_rtde's RTDEReceiveInterface holds, sampled every 10 ms for --seconds before, during
and after a 0.4 s latency on the RTDE stream, (a) injected by the emulator's fault layer (cell
time), (b) by ``urhil proxy`` in front of the arm (wall time). Median, p99, max per phase.

tests/integration/test_faults.py and test_faults_proxy.py assert only what holds on any host (no
state younger than the delay while it acts, fresh data before and after); these figures depend on
the machine's load: the proxy's wall-clock delay shows as less controller time on a slow cell.

    python bench/latency_age.py [--seconds 2]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import rtde_receive
from urhil.emulator.control_client import ControlClient

from bench._stats import summary
from tests.integration import emulator_process
from tests.integration.wait import controller_time

DELAY = 0.4


def ages(emu, r, seconds: float) -> list[float]:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        ts = r.getTimestamp()
        out.append(controller_time(emu) - ts)
        time.sleep(0.01)
    return out


def phases(emu, r, faults: ControlClient, seconds: float) -> dict[str, list[float]]:
    got = {"before": ages(emu, r, seconds)}
    faults.add_fault(kind="latency", channel="rtde", direction="from_arm", delay=DELAY)
    time.sleep(DELAY)  # let the delay fill
    got["during"] = ages(emu, r, seconds)
    faults.clear_faults()
    time.sleep(DELAY)
    got["after"] = ages(emu, r, seconds)
    return got


def start_proxy(upstream: str, listen: str) -> tuple[subprocess.Popen, ControlClient]:
    p = subprocess.Popen([sys.executable, "-m", "urhil.cli", "proxy", "--control-port", "0", "--upstream", upstream,
                          "--listen", listen], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
    url = None
    for line in p.stdout:  # type: ignore[union-attr]
        if m := re.match(r"control: (\S+)", line):
            url = m.group(1)
        if line.strip() == "ready":
            break
    assert url, "proxy did not start"
    return p, ControlClient(url)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0, help="per phase")
    args = ap.parse_args()
    lease = emulator_process.SubnetLease.acquire()
    emu = emulator_process.start("--model", "ur10e", "--arms", "1", "--boot", "running", "--hosts", lease.host(2))
    proxy = None
    try:
        host = emu.endpoints["arm0"]
        r = rtde_receive.RTDEReceiveInterface(host, 500.0)
        results = {"emulator fault (cell time)": phases(emu, r, emu.control, args.seconds)}
        r.disconnect()
        proxy, ctl = start_proxy(host, lease.host(9))
        r = rtde_receive.RTDEReceiveInterface(lease.host(9), 500.0)
        results["urhil proxy (wall time)"] = phases(emu, r, ctl, args.seconds)
        r.disconnect()
    finally:
        if proxy is not None:
            proxy.terminate()
            proxy.wait(60)
        emu.stop()
        lease.release()
    print(f"ur_rtde data age (controller time), {DELAY} s latency on RTDE from the arm, {args.seconds:g} s per phase")
    for where, got in results.items():
        for phase, a in got.items():
            print(f"  {where:27s} {phase:6s} {summary(a, ' ms', 1e3)}")


if __name__ == "__main__":
    main()
