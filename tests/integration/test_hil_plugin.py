"""The HIL suite through the pytest plugin: against the emulator, against 'real' arms (a
separately started ``urhil emulate`` is exactly the real-arm code path), and under xdist."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
# A pytest of its own, without hypothesis' plugin (the suites it runs use none; its import is
# seconds of each run on a loaded host).
PYTEST = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:hypothesispytest"]


def run_pytest(*args: str, timeout: float = 400) -> tuple[int, str]:
    r = subprocess.run([*PYTEST, "-rs",
                        str(ROOT / "tests" / "hil"), *args], capture_output=True, text=True,
                       timeout=timeout, cwd=ROOT)
    return r.returncode, r.stdout + r.stderr


def counts(out: str) -> dict[str, int]:
    return {k: int(v) for v, k in re.findall(r"(\d+) (passed|failed|skipped|error)", out)}


def test_the_hil_suite_against_arms_given_by_address(shared_emulator):
    emu = shared_emulator("--model", "ur10e")
    rc, out = run_pytest("--ur-left", emu.endpoints["left"], "--ur-right", emu.endpoints["right"],
                         "--ur-allow-motion", "--ur-speed-cap", "0.5")
    c = counts(out)
    assert rc == 0, out
    assert c.get("failed", 0) == 0 and c.get("passed", 0) >= 4
    # What a real target cannot run is skipped with its reason.
    assert "never injected on real arms" in out and "needs an emulated arm" in out


def test_real_arm_motion_needs_the_explicit_flag(shared_emulator):
    emu = shared_emulator("--model", "ur10e")  # the arms of the run above (the test is skipped before it connects)
    rc, out = run_pytest("--ur-left", emu.endpoints["left"], "--ur-right", emu.endpoints["right"],
                         "-k", "small_joint_move")
    assert rc == 0, out
    assert counts(out).get("skipped") == 1 and "--ur-allow-motion" in out


def test_the_hil_suite_in_parallel_workers():
    rc, out = run_pytest("-n", "2")
    assert rc == 0, out
    assert counts(out).get("passed", 0) == 6
