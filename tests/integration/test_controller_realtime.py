"""Smoke test of the controller's real-time clock path (own backend, the loop paced by the arms'
states on the wall clock) against an emulated cell in its own process: a joint move and the
coordinated carry complete and end at the goal, every command within limits. It asserts nothing
a loaded 2-core host can break: no timing, no pose error (the behaviour is asserted in lockstep,
test_controller.py); what a late host causes (a stale state, a robot program's read timeout) is a
fault the carry recovers from. The real-time figures (relative pose error, loop cost, pair skew)
are bench/controller_loop.py's."""

from __future__ import annotations

import numpy as np

from tests.integration.controller_cell import (
    SMOKE_STALE_AFTER,
    TIMING_FAULTS,
    all_within_limits,
    controller_for,
    standard_carry,
)


def test_real_time_carry_completes(start_emulator) -> None:
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    c = controller_for(emu, "ur10e", stale_after=SMOKE_STALE_AFTER)
    c.connect()
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start, max_recoveries=20)
        res = c.carry([task.goal], rel=task.rel, tcp_speed=0.25, max_recoveries=20)
        print(f"real time: carry {'completed' if res.completed else 'NOT completed'} after {res.recoveries} "
              f"recoveries; faults {[str(f) for f in res.faults]}")
        assert res.completed
        assert all(f.kind in TIMING_FAULTS for f in res.faults), res.faults  # a late host, nothing else
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
        all_within_limits(c)
    finally:
        c.close()
