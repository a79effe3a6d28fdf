"""Cost of evidence capture: wall time of the HIL suite (tests/hil) with the plugin's evidence
on (pcap per arm from the emulator's traffic log + a rerun .rrd of the cell) and off
(``--ur-no-evidence``), runs interleaved so both see the same machine load.

    python bench/evidence_cost.py [--runs 3] [--suite tests/hil]

Prints each run's wall time, the medians and the ratio on/off.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def one(suite: str, evidence: bool) -> float:
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:randomly", suite]
    if not evidence:
        cmd.append("--ur-no-evidence")
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if out.returncode != 0:
        sys.exit(f"suite failed (evidence={'on' if evidence else 'off'}):\n{out.stdout[-2000:]}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--suite", default="tests/hil")
    a = ap.parse_args()
    on: list[float] = []
    off: list[float] = []
    for i in range(a.runs):
        for evidence, acc in ((True, on), (False, off)) if i % 2 == 0 else ((False, off), (True, on)):
            acc.append(one(a.suite, evidence))
            print(f"run {i + 1}: evidence {'on ' if evidence else 'off'} {acc[-1]:.2f} s", flush=True)
    m_on, m_off = statistics.median(on), statistics.median(off)
    print(f"{a.suite}: evidence on median {m_on:.2f} s, off median {m_off:.2f} s, "
          f"on/off {m_on / m_off:.3f} ({(m_on - m_off):+.2f} s)")


if __name__ == "__main__":
    main()
