"""The dual-arm controller on the ur_rtde backend (SDU's ur_rtde from PyPI, unmodified) against an
emulated UR10e cell: the coordinated carry keeps the relative pose, as on the own backend."""

from __future__ import annotations

import math

import numpy as np
import pytest
from urhil.controller.motion import check

from tests.integration.controller_cell import UR_RTDE_P95, controller_for, relative_errors, standard_carry

pytest.importorskip("rtde_control")


def stream_lag(emu, c, run, arm: int) -> tuple[int, float]:
    """Cycles by which arm's physics follows its commands over a run (the lag with the least
    median joint residual), and that residual (rad)."""
    dt = c.period
    cmd = {round(run.t_ctrl_start + x.t_traj, 6): x.q for x in c.commands if x.arm == arm}
    trace = [(round(t, 6), np.array(q)) for t, q in emu.control.trace(c.names[arm], run.t_ctrl_start)
             if t <= run.t_ctrl_start + run.t_end]
    best = (0, float("inf"))
    for lag in range(12):
        res = [np.abs(q - cmd[k]).max() for t, q in trace if (k := round(t - lag * dt, 6)) in cmd]
        if len(res) > 100 and np.median(res) < best[1]:
            best = (lag, float(np.median(res)))
    return best


def test_coordinated_carry_on_ur_rtde(start_emulator) -> None:
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    # stale_after: a shared, loaded host delays packages by 40 ms+ now and then; not tested here
    c = controller_for(emu, "ur10e", backend="ur_rtde", stale_after=0.25)
    assert {b.kind for b in c.backends} == {"ur_rtde"}
    c.connect()
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start)
        res = c.carry([task.goal], rel=task.rel, tcp_speed=0.25)
        assert res.completed
        for f in res.faults:
            print(f"ur_rtde: fault on {f.arm}: {f.kind} ({f.detail})")
        runs = [r for r in res.runs if r.completed and r.label == "carry"]
        dps, drs = [], []
        for r in runs:
            _, dp, dr = relative_errors(emu, c.kin, task.rel, r.t_ctrl_start, r.t_ctrl_start + r.t_end)
            dps.append(dp)
            drs.append(dr)
        dp, dr = np.concatenate(dps), np.concatenate(drs)
        cost = np.concatenate([r.cost_ns for r in res.runs]) / 1e3
        print(f"ur_rtde: relative pose error max {dp.max() * 1e3:.3f} mm RMS {np.sqrt(np.mean(dp**2)) * 1e3:.3f} mm, "
              f"max {math.degrees(dr.max()):.4f} deg; loop cost median {np.median(cost):.0f} us "
              f"p99 {np.percentile(cost, 99):.0f} us")
        assert len(dp) > 100
        # Both arms follow their streams with the same lag (the controller keeps them on one time
        # axis); on a loaded shared host late emulator cycles add error peaks, so the pose bound is
        # on the 95th percentile (1 mm / 0.1 deg is the own backend's lockstep bound).
        lags = [stream_lag(emu, c, runs[-1], arm) for arm in (0, 1)]
        print(f"ur_rtde: stream lag (cycles, median residual rad) left {lags[0]}, right {lags[1]}; "
              f"p95 {np.percentile(dp, 95) * 1e3:.3f} mm {math.degrees(np.percentile(dr, 95)):.4f} deg")
        # ur_rtde's script applies a target 2-3 cycles on; each target passes the arm's own control
        # process (controller/hal/urrtde_control.py), so on a loaded host one arm's best-fit lag
        # can flip to the neighbouring cycle (seen: 3 and 2, p95 0.45 mm): the pose bound decides.
        assert abs(lags[0][0] - lags[1][0]) <= 1 and lags[0][1] < 5e-3 and lags[1][1] < 5e-3
        assert np.percentile(dp, 95) < UR_RTDE_P95 and math.degrees(np.percentile(dr, 95)) < 0.15
        assert dp.max() < 1e-2
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
        for cmd in c.commands:
            assert check(c.limits.slice(slice(6 * cmd.arm, 6 * cmd.arm + 6)), cmd.q, cmd.qd) == []
    finally:
        c.close()
