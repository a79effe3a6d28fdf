"""The dual-arm controller (controller/) against an emulated cell over TCP on the lockstep clock
(the controller paces the cell: every figure is in controller time and the same on an idle or a
loaded host): the coordinated carry keeps the relative pose, reaches the goal, sends every command
within limits, and pairs both arms' states of one cell cycle. Faults mid-carry are the scenario
library's (tests/scenarios) and test_controller_faults.py's; the real-time clock path is smoke-tested
in test_controller_realtime.py, its figures printed by bench/controller_loop.py."""

from __future__ import annotations

import math

import numpy as np
import pytest
from urhil.scenarios.tasks import carry_errors

from tests.integration.controller_cell import all_within_limits, controller_for, standard_carry

# Measured in lockstep (max over the carry, physics trace; the same on every run): UR10e 0.1 m/s
# 0.305 mm / 0.030 deg, 0.25 m/s 0.305 mm / 0.065 deg; UR10 (125 Hz) 0.25 m/s 0.226 mm / 0.055 deg.
# A stream a cycle out of step adds 0.5 mm at 0.25 m/s: the bound tells it apart.
REL_MM, REL_DEG = 0.4, 0.08
CASES = [("ur10e", 0.1), ("ur10e", 0.25), ("ur10", 0.25)]
GOAL_TOL = 0.1e-3  # m: the left TCP at the goal after the settle cycles (measured 0.004-0.025 mm)


@pytest.mark.parametrize(("model", "speed"), CASES, ids=[f"{m}-{s}" for m, s in CASES])
def test_coordinated_carry_keeps_the_relative_pose(start_emulator, model: str, speed: float) -> None:
    emu = start_emulator("--model", model, "--boot", "running", "--clock", "lockstep")
    c = controller_for(emu, model, lockstep=True, lockstep_start=63.0)
    c.connect()
    try:
        task = standard_carry(c.kin)
        assert c.joint_move(task.q_start).completed
        res = c.carry([task.goal], rel=task.rel, tcp_speed=speed)
        assert res.completed and not res.faults and len(res.runs) == 1
        dp, dr = carry_errors(emu, c.kin, res, task.rel)
        t_l = c.kin.fk("left", c.q()[:6])
        goal = float(np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]))
        skew = np.abs(res.runs[0].skew)
        print(f"{model} lockstep {speed} m/s: relative pose error max {dp.max() * 1e3:.3f} mm "
              f"RMS {np.sqrt(np.mean(dp**2)) * 1e3:.3f} mm, max {math.degrees(dr.max()):.4f} deg over {len(dp)} "
              f"cycles; left TCP {goal * 1e3:.4f} mm from the goal; pair skew max {skew.max() * 1e6:.3f} us")
        assert len(dp) > (0.3 / speed) / c.period  # every cycle of the carry (0.3 m) paired
        assert dp.max() < REL_MM * 1e-3 and math.degrees(dr.max()) < REL_DEG
        assert goal < GOAL_TOL
        all_within_limits(c)
        # the state pair: both arms' states of one cell cycle (one clock, unanswered together)
        assert len(skew) == res.runs[0].cycles and skew.max() < 1e-9
    finally:
        c.close()
