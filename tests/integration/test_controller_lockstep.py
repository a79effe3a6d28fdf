"""The dual-arm controller against an emulated cell in lockstep: the carry's own accuracy without
host timing noise, and runs that repeat bit for bit. Not timing-sensitive, so not in the real-time
xdist group (tests/conftest.py): these run beside it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from urhil.scenarios.tasks import carry_errors

from tests.integration.controller_cell import MODELS, all_within_limits, controller_for, standard_carry


@pytest.mark.parametrize("speed", [0.1, 0.25])
def test_coordinated_carry_accuracy_in_lockstep(start_emulator, speed: float) -> None:
    """The carry's own error, without host timing noise: within 1 mm / 0.1 deg (UR10e)."""
    emu = start_emulator("--model", "ur10e", "--boot", "running", "--clock", "lockstep")
    c = controller_for(emu, "ur10e", lockstep=True, lockstep_start=75.0)
    c.connect()
    try:
        task = standard_carry(c.kin)
        assert c.joint_move(task.q_start).completed
        res = c.carry([task.goal], rel=task.rel, tcp_speed=speed)
        assert res.completed and not res.faults
        dp, dr = carry_errors(emu, c.kin, res, task.rel)
        print(f"ur10e lockstep {speed} m/s: relative pose error max {dp.max() * 1e3:.3f} mm "
              f"RMS {np.sqrt(np.mean(dp**2)) * 1e3:.3f} mm, max {math.degrees(dr.max()):.4f} deg")
        assert len(dp) > 100
        assert dp.max() < 1e-3 and math.degrees(dr.max()) < 0.1
        all_within_limits(c)
    finally:
        c.close()


def _lockstep_run(start_emulator, model: str):
    emu = start_emulator("--model", model, "--boot", "running", "--clock", "lockstep")
    c = controller_for(emu, model, lockstep=True, lockstep_start=75.0)
    c.connect()
    try:
        task = standard_carry(c.kin)
        r = c.joint_move(task.q_start)
        res = c.carry([task.goal], rel=task.rel)
        assert r.completed and res.completed
        t0, t1 = r.t_ctrl_start, res.runs[-1].t_ctrl_start + res.runs[-1].t_end
        c.clock.step("the last command's cycle")  # the cell has run cycle t1 before its trace is read
        trace = {a: np.array([[t, *q] for t, q in emu.control.trace(a, t0) if t <= t1]) for a in ("left", "right")}
        all_within_limits(c)
        return trace, np.array([cm.q for cm in c.commands])
    finally:
        c.close()


@pytest.mark.parametrize("model", MODELS)
def test_lockstep_runs_repeat_bit_for_bit(start_emulator, model) -> None:
    a, ca = _lockstep_run(start_emulator, model)
    b, cb = _lockstep_run(start_emulator, model)
    assert ca.shape == cb.shape and np.array_equal(ca, cb)
    for arm in a:
        assert len(a[arm]) > (1000 if model == "ur10e" else 250) and a[arm].shape == b[arm].shape
        assert np.array_equal(a[arm], b[arm]), f"{arm}: physics differs"
    assert not np.array_equal(a["left"][0, 1:], a["left"][-1, 1:])  # it did move
