"""The dual-arm controller (controller/) against an emulated cell over TCP: coordinated carry,
state pair skew, supervisor stop + recovery, limits on every command (real time; the lockstep
tests are in test_controller_lockstep.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from urhil.scenarios.tasks import carry_errors

from tests.integration.controller_cell import (
    MODELS,
    all_within_limits,
    carry_with_protective_stop,
    controller_for,
    standard_carry,
)


def start(start_emulator, model: str, *extra: str):
    emu = start_emulator("--model", model, "--boot", "running", *extra)
    return emu


@pytest.mark.parametrize("model", MODELS)
def test_coordinated_carry_keeps_the_relative_pose(start_emulator, model) -> None:
    emu = start(start_emulator, model)
    c = controller_for(emu, model)
    c.connect()
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start)
        res = c.carry([task.goal], rel=task.rel, tcp_speed=0.25)
        assert res.completed
        dp, dr = carry_errors(emu, c.kin, res, task.rel)
        assert len(dp) > 100
        print(f"{model}: relative pose error max {dp.max() * 1e3:.3f} mm RMS {np.sqrt(np.mean(dp**2)) * 1e3:.3f} mm, "
              f"max {math.degrees(dr.max()):.4f} deg")
        # Real time: the host's timing noise (late packages, late emulator cycles on a shared
        # machine) adds to the error; the 1 mm / 0.1 deg bound is asserted in lockstep below.
        assert dp.max() < 2e-3 and math.degrees(dr.max()) < 0.3
        # the left TCP reached the goal
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
        all_within_limits(c)
        # state pair: one clock for both arms, so the arms' controller times of the pair agree
        skew = np.abs(np.concatenate([r.skew for r in res.runs]))
        print(f"{model}: pair skew median {np.median(skew) * 1e6:.1f} us, max {skew.max() * 1e6:.1f} us")
        assert np.median(skew) < 3e-4
    finally:
        c.close()


@pytest.mark.parametrize(("model", "arm"), [("ur10e", "left"), ("ur10e", "right"), ("ur10", "left")])
def test_protective_stop_mid_carry_stops_both_and_recovery_completes(start_emulator, model, arm) -> None:
    emu = start(start_emulator, model)
    c = controller_for(emu, model)
    c.connect()
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start)
        res = carry_with_protective_stop(c, emu, task, arm)
        f = res.faults[0]
        print(f"{model}/{arm}: other arm stopped {f.cycles_to_stop:.3f} cycles after the news, "
              f"{f.other_states_between} of its states in between")
        assert f.other_states_between <= 1
        assert res.completed and res.recoveries >= 1
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
        all_within_limits(c)
    finally:
        c.close()
