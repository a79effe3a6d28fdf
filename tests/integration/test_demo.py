"""The README's main job: the bimanual carry with a protective stop and recovery, reported. A smoke
test on the real-time clock (the demo is the real thing): it asserts what the demo reports and
what a loaded host cannot change (the stop, the recovery, the goal, no command beyond limits);
the figures it prints (loop cost, pair skew, pose errors) are not judged."""

from __future__ import annotations

import re
import subprocess
import sys


def test_demo_carries_stops_recovers_and_reports():
    # timeout: a guard against a hung demo, far beyond what a loaded host takes
    r = subprocess.run([sys.executable, "-m", "urhil.cli", "demo"], capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout
    assert "fault on left: protective_stop" in out
    assert re.search(r"carry completed after [1-9]\d* recovery", out)
    m = re.search(r"left TCP (\S+) mm from the goal", out)
    assert m and float(m.group(1)) < 2.0
    assert re.search(r"commands sent [1-9]\d*, beyond limits 0", out)
    assert "control loop cost per cycle" in out and "state pair skew" in out
    assert out.strip().endswith("done")
