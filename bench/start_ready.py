"""Start to all ports ready, 2 arms: from spawning ``urhil emulate`` to every one of the 16 ports
of both arms accepting a connection (the process's own "ready in" figure is reported beside it).

    python bench/start_ready.py [--runs 10]
"""

from __future__ import annotations

import argparse
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.emulator.config import STANDARD_PORTS

from bench._stats import summary

HOSTS = ("127.0.0.2", "127.0.0.3")


def all_accepting() -> bool:
    for h in HOSTS:
        for p in STANDARD_PORTS.values():
            try:
                socket.create_connection((h, p), timeout=0.2).close()
            except OSError:
                return False
    return True


def one(model: str) -> tuple[float, float]:
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "urhil.cli", "emulate", "--model", model, "--quiet",
                             "--control-port", "-1"], stdout=subprocess.PIPE, text=True)
    try:
        while not all_accepting():
            if proc.poll() is not None:
                raise RuntimeError("emulator exited")
            time.sleep(0.002)
        wall = time.perf_counter() - t0
        own = None
        assert proc.stdout is not None
        for line in proc.stdout:
            if m := re.match(r"ready in (\d+) ms", line):
                own = float(m.group(1)) / 1e3
                break
        return wall, own or float("nan")
    finally:
        proc.terminate()
        proc.wait(10)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    args = ap.parse_args()
    for model in ("ur10", "ur10e"):
        walls, owns = zip(*(one(model) for _ in range(args.runs)), strict=True)
        print(f"{model}, 2 arms, {args.runs} runs")
        print(f"  spawn -> all 16 ports accepting: {summary(walls, ' ms', 1e3)}")
        print(f"  in-process (after imports) -> ready: {summary(owns, ' ms', 1e3)}")


if __name__ == "__main__":
    main()
