"""The dual-arm controller (controller/) against an emulated cell over TCP: coordinated carry,
state pair skew, supervisor stop + recovery, limits on every command, lockstep determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.motion import check
from scenarios.tasks import carry_errors
from tests.integration.controller_cell import carry_with_protective_stop, controller_for, standard_carry

MODELS = ["ur10e", "ur10"]


def start(start_emulator, model: str, *extra: str):  # noqa: ANN001, ANN201
    emu = start_emulator("--model", model, "--boot", "running", *extra)
    return emu


def all_within_limits(c) -> None:  # noqa: ANN001
    assert c.commands, "no command was sent"
    for cmd in c.commands:
        lim = c.limits.slice(slice(6 * cmd.arm, 6 * cmd.arm + 6))
        assert check(lim, cmd.q, cmd.qd) == [], f"command beyond limits at t={cmd.t_traj}"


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


def _lockstep_run(start_emulator, model: str):  # noqa: ANN001, ANN202
    emu = start_emulator("--model", model, "--boot", "running", "--clock", "lockstep")
    c = controller_for(emu, model, lockstep=True, lockstep_start=75.0)
    c.connect()
    try:
        task = standard_carry(c.kin)
        r = c.joint_move(task.q_start)
        res = c.carry([task.goal], rel=task.rel)
        assert r.completed and res.completed
        t0, t1 = r.t_ctrl_start, res.runs[-1].t_ctrl_start + res.runs[-1].t_end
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
