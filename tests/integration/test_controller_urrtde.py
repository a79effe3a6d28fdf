"""The dual-arm controller on the ur_rtde backend (SDU's ur_rtde from PyPI, unmodified) against an
emulated UR10e cell, on the real-time clock (ur_rtde is no lockstep client): a smoke test. The
carry with a protective stop on one arm mid-path completes: both arms come to rest before the
recovery moves them again, the recovery (lockout, unlock, script re-upload) completes the carry at
the goal, every command within limits. Nothing a loaded 2-core host can break is asserted (no
timing, no pose error: late states are stale faults the carry recovers from); the figures
(relative pose error, stream lag, reaction and stop times) are bench/controller_loop.py's
(``--backend ur_rtde``) and bench/controller_faults.py's (``--backend ur_rtde``)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.integration.controller_cell import (
    SMOKE_STALE_AFTER,
    TIMING_FAULTS,
    all_within_limits,
    carry_with_fault,
    controller_for,
    rest_before_resume,
    standard_carry,
)

pytest.importorskip("rtde_control")

# ur_rtde may see its script stop (control_link, program) before the state shows the stop
STOP_KINDS = {"protective_stop", "control_link", "program", "command"}


def test_carry_with_a_protective_stop_on_ur_rtde(start_emulator) -> None:
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    c = controller_for(emu, "ur10e", backend="ur_rtde", stale_after=SMOKE_STALE_AFTER)
    assert {b.kind for b in c.backends} == {"ur_rtde"}
    c.connect()
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start, max_recoveries=20)
        res, _, f = carry_with_fault(c, task, "left", lambda: emu.control.safety("left", "protective_stop"),
                                     "ur_rtde protective_stop/left", tcp_speed=0.25, max_recoveries=20)
        print(f"ur_rtde: fault {f}; carry {'completed' if res.completed else 'NOT completed'} after "
              f"{res.recoveries} recoveries; all faults {[str(x) for x in res.faults]}")
        assert f.kind in STOP_KINDS
        stop = next(x for x in res.faults if x.arm == "left" and x.kind not in {"stale"})
        rest_before_resume(emu, c, res, stop)
        assert all(x.kind in STOP_KINDS | TIMING_FAULTS for x in res.faults), res.faults
        assert res.completed and res.recoveries >= 1
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
        all_within_limits(c)
    finally:
        c.close()
