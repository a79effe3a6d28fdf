"""Trajectory-forwarding execution (controller/forward.py) against an emulated UR10e cell in its own
process, on the real-time clock (forwarded execution is refused in lockstep): smoke tests. The
robot programs interpolate the forwarded carry themselves, cycle by cycle on the cell's clock, as
the controller predicts (RTDE target_q against the prediction: cell time, not host time), and the
carry completes at the goal; a protective stop on one arm stops the other (its forwarded trajectory
canceled), both come to rest, the recovery completes the carry. Nothing a loaded 2-core host can
break is asserted: the arms' start spread, the relative pose error and the cycles from the stop to
the other arm's departure from its path depend on the host; bench/forward_carry.py prints them."""

from __future__ import annotations

import numpy as np
from urhil.controller.driver import ProgramConfig
from urhil.controller.forward import Waypoints, robot_targets
from urhil.controller.hal import ArmState
from urhil.controller.motion import check
from urhil.emulator.arm.motion import ServoJ

from tests.integration.controller_cell import (
    SMOKE_STALE_AFTER,
    TIMING_FAULTS,
    carry_with_fault,
    controller_for,
    rest_before_resume,
    standard_carry,
)


def forwarded(start_emulator, model: str):
    """An emulated cell, a forwarding controller on it, and every state its backends deliver."""
    emu = start_emulator("--model", model, "--boot", "running")
    # stale_after: see SMOKE_STALE_AFTER (a loaded host's stalls are not what this tests)
    c = controller_for(emu, model, execution="forward", stale_after=SMOKE_STALE_AFTER)
    states: list[ArmState] = []
    for b in c.backends:
        b.set_listener(lambda st: (states.append(st), c.sync.on_state(st)), c.sync.on_link)  # type: ignore[call-arg]
    c.connect()
    return emu, c, states


def target_vs_plan(c, states, run, arm: int) -> list[tuple[float, float]]:
    """(controller time, |RTDE target_q - its prediction|) of every state of ``arm`` during a
    forwarded run, up to the last waypoint. Prediction: the targets forward.robot_targets
    says the robot program computes (from its target at the start), through the emulator's own
    servoj reference filter (RTDE target_q is that reference)."""
    fw = run.forward
    sl = slice(6 * arm, 6 * arm + 6)
    wp = Waypoints(fw.waypoints.t, fw.waypoints.q[:, sl], fw.waypoints.qd[:, sl])
    states = [(s.t_ctrl, s.target_q) for s in states if s.arm == c.names[arm]]
    q0 = next(q for t, q in reversed(states) if t < fw.start_tctrl[arm])
    tk, qr = robot_targets(wp, q0, c.period)
    servo, prog = ServoJ(q0, np.full(6, 10.0)), ProgramConfig()
    pred = {}
    for t, cmd in zip(tk[:-1] + fw.start_tctrl[arm] - c.period, qr[:-1], strict=True):
        servo.command(cmd, c.period, prog.servo_lookahead, prog.servo_gain)
        pred[round(t, 6)] = servo.step(c.period)[0].q
    return [(t, float(np.abs(q - pred[k]).max())) for t, q in states if (k := round(t, 6)) in pred]


def test_forwarded_carry_runs_as_predicted(start_emulator) -> None:
    emu, c, states = forwarded(start_emulator, "ur10e")
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start, max_recoveries=20)
        res = c.carry([task.goal], rel=task.rel, tcp_speed=0.25, max_recoveries=20)
        print(f"forwarded carry {'completed' if res.completed else 'NOT completed'} after {res.recoveries} "
              f"recoveries; faults {[str(f) for f in res.faults]}")
        assert res.completed
        assert all(f.kind in TIMING_FAULTS for f in res.faults), res.faults
        run = [r for r in res.runs if r.completed and r.label == "carry"][-1]
        fw = run.forward
        print(f"{fw.points} waypoints per arm, median spacing {fw.spacing_median * 1e3:.1f} ms, "
              f"interpolation vs plan {fw.max_error * 1e6:.2f} urad")
        assert fw.results == ("SUCCESS", "SUCCESS")
        assert fw.max_error <= 5e-6 and fw.points < run.t_end / c.period / 4  # far fewer than the cycles
        # the programs' per-cycle targets are the controller's prediction (wire rounding aside)
        for arm in (0, 1):
            e = [x for _, x in target_vs_plan(c, states, run, arm)]
            print(f"{c.names[arm]} RTDE target_q vs predicted interpolation max {max(e) * 1e6:.2f} urad "
                  f"over {len(e)} states")
            assert len(e) > 100 and max(e) < 1e-5
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
        for cmd in c.commands:
            assert check(c.limits.slice(slice(6 * cmd.arm, 6 * cmd.arm + 6)), cmd.q, cmd.qd) == []
    finally:
        c.close()


def departure_cycles(c, states, run, arm: int, after: float) -> float | None:
    """Cycles from controller time ``after`` to the first state of ``arm`` whose target left the
    forwarded interpolation (the program's stop); None if it never did."""
    for t, e in target_vs_plan(c, states, run, arm):
        if t > after - 1e-9 and e > 1e-5:
            return (t - after) / c.period
    return None


def test_protective_stop_mid_forwarded_carry_stops_both(start_emulator) -> None:
    emu, c, states = forwarded(start_emulator, "ur10e")
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start, max_recoveries=20)
        res, _, _ = carry_with_fault(c, task, "left", lambda: emu.control.safety("left", "protective_stop"),
                                     "forwarded protective_stop/left", max_recoveries=20)
        f = next(x for x in res.faults if x.arm == "left" and x.kind == "protective_stop")
        run = next(r for r in res.runs if r.fault is f)
        print(f"fault {f}; results {run.forward.results}; carry {'completed' if res.completed else 'NOT completed'} "
              f"after {res.recoveries} recoveries")
        assert run.forward.results[1] == "CANCELED"  # the healthy (right) arm's program canceled it
        rest_before_resume(emu, c, res, f)
        assert all(x.kind in TIMING_FAULTS | {"protective_stop"} for x in res.faults), res.faults
        assert res.completed and res.recoveries >= 1
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
    finally:
        c.close()
