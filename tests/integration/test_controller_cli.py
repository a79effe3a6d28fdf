"""``urhil status`` and ``urhil control`` as a user runs them, against an emulated cell in its
own process (the CLI in a third). ``control`` runs on the lockstep clock (the cell file's ``clock:
lockstep``), so its verdict does not depend on the host's load; ``status`` samples the real-time
cell's RTDE stream for a second (its rate is printed, a loaded host's stalls lower it)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from urhil.models.params import HOME_Q

from tests.integration.controller_cell import free_port_base


def cell_file(tmp_path: Path, emu, backend: str = "own", clock: str = "realtime") -> Path:
    f = tmp_path / "cell.yaml"
    f.write_text(
        f"model: ur10e\nbackend: {backend}\nclock: {clock}\nemulated: true\nauto_unlock: true\n"
        f"reverse_port: {free_port_base()}\n"
        "arms:\n"
        f"  - {{name: left, host: {emu.endpoints['left']}, base_xyz: [-0.5, 0, 0]}}\n"
        f"  - {{name: right, host: {emu.endpoints['right']}, base_xyz: [0.5, 0, 0]}}\n")
    return f


# s of wall time: a guard against a hung CLI, far beyond what a loaded host takes (a lockstep carry
# runs its cycles as fast as the host allows: some 60 s beside a busy xdist worker)
TIMEOUT = 900.0


def urhil(*args: str, timeout: float = TIMEOUT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "urhil.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("backend", ["own", "ur_rtde"])
def test_status_prints_links_modes_and_rate_of_both_arms(start_emulator, tmp_path, backend: str) -> None:
    emu = start_emulator("--model", "ur10e")  # boots powered off
    emu.control.power("right", "on")
    r = urhil("status", "--config", str(cell_file(tmp_path, emu, backend)))
    print(r.stdout)
    assert r.returncode == 0, r.stderr
    lines = {ln.split(":")[0]: ln for ln in r.stdout.splitlines() if ln.startswith(("left:", "right:"))}
    assert set(lines) == {"left", "right"}
    for ln in lines.values():
        assert "link rtde=up" in ln and "control=down" in ln  # no robot program started by status
        rate = float(re.search(r"RTDE (\d+) Hz", ln).group(1))  # type: ignore[union-attr]
        assert rate > 0  # states flow (500 Hz on an idle host)
    assert "robot POWER_OFF" in lines["left"]
    assert "robot POWER_OFF" not in lines["right"]


def test_an_unreachable_cell_is_a_clear_error(tmp_path) -> None:
    f = tmp_path / "cell.yaml"
    f.write_text("model: ur10e\nemulated: true\narms:\n  - {host: 127.0.250.2}\n  - {host: 127.0.250.3}\n")
    r = urhil("status", "--config", str(f), timeout=TIMEOUT)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stdout.count("UNREACHABLE") == 2
    r = urhil("control", "--config", str(f), "home", timeout=TIMEOUT)
    assert r.returncode == 1 and "Traceback" not in r.stderr and "cannot bring the cell up" in r.stderr


def test_control_home_then_carry(start_emulator, tmp_path) -> None:
    emu = start_emulator("--model", "ur10e", "--clock", "lockstep")  # powered off: control powers up
    cfg = str(cell_file(tmp_path, emu, clock="lockstep"))
    r = urhil("control", "--config", cfg, "home")
    print(r.stdout, r.stderr[-2000:])
    assert r.returncode == 0 and "home: done" in r.stdout
    for arm in ("left", "right"):
        q = emu.control.trace(arm)[-1][1]
        assert np.allclose(q, HOME_Q, atol=1e-4), f"{arm} not at home: {q}"
    r = urhil("control", "--config", cfg, "carry", "--speed", "0.2")
    print(r.stdout, r.stderr[-2000:])
    assert r.returncode == 0 and "carry: done after 0 recoveries" in r.stdout  # lockstep: no late state
    # the left TCP ended 0.3 m along +y from the carry's start
    from urhil.controller.kinematics import CellKinematics
    from urhil.models.cell import dual_cell

    from tests.integration.controller_cell import standard_carry

    kin = CellKinematics(dual_cell("ur10e"))
    task = standard_carry(kin)
    q = np.array(emu.control.trace("left")[-1][1])
    assert np.linalg.norm(kin.fk("left", q)[:3, 3] - task.goal[:3, 3]) < 0.1e-3
