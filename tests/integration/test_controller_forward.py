"""Trajectory-forwarding execution (controller/forward.py) against an emulated cell in its own
process: the robot programs interpolate the forwarded carry themselves, start in the same
control cycle, keep the relative pose (physics trace), and a protective stop on one arm stops
the other (its forwarded trajectory canceled) before the recovery completes the carry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from urhil.controller.driver import ProgramConfig
from urhil.controller.forward import Waypoints, robot_targets
from urhil.controller.hal import ArmState
from urhil.controller.hal.base import PROTECTIVE_STOP_BIT
from urhil.controller.motion import check
from urhil.emulator.arm.motion import ServoJ
from urhil.scenarios.tasks import carry_errors

from tests.integration.controller_cell import carry_with_protective_stop, controller_for, standard_carry

MODELS = ["ur10e", "ur10"]
START_CYCLES = 3  # both arms start within this many control cycles (one cell clock, two RTDE writes)


def forwarded(start_emulator, model: str):
    """An emulated cell, a forwarding controller on it, and every state its backends deliver."""
    emu = start_emulator("--model", model, "--boot", "running")
    # stale_after: a shared, loaded host delays packages by 40 ms+ now and then (not tested here)
    c = controller_for(emu, model, execution="forward", stale_after=0.25)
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


@pytest.mark.parametrize("model", MODELS)
def test_forwarded_carry_keeps_the_relative_pose(start_emulator, model: str) -> None:
    emu, c, states = forwarded(start_emulator, model)
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start)
        res = c.carry([task.goal], rel=task.rel, tcp_speed=0.25)
        assert res.completed
        for f in res.faults:
            print(f"{model}: fault on {f.arm}: {f.kind} ({f.detail})")
        run = [r for r in res.runs if r.completed and r.label == "carry"][-1]
        fw = run.forward
        print(f"{model}: {fw.points} waypoints per arm, median spacing {fw.spacing_median * 1e3:.1f} ms, "
              f"interpolation vs plan {fw.max_error * 1e6:.2f} urad; start spread {fw.start_spread_cycles} cycles")
        assert fw.results == ("SUCCESS", "SUCCESS")
        assert fw.max_error <= 5e-6 and fw.points < run.t_end / c.period / 4  # far fewer than the cycles
        assert fw.start_spread_cycles is not None and fw.start_spread_cycles <= START_CYCLES
        # the programs' per-cycle targets are the controller's prediction (wire rounding aside)
        for arm in (0, 1):
            e = [x for _, x in target_vs_plan(c, states, run, arm)]
            worst, n = max(e), len(e)
            print(f"{model}: {c.names[arm]} RTDE target_q vs predicted interpolation max {worst * 1e6:.2f} urad "
                  f"over {n} states")
            assert n > 0.5 * run.t_end / c.period and worst < 1e-5
        dp, dr = carry_errors(emu, c.kin, res, task.rel)
        print(f"{model} forwarded 0.25 m/s: relative pose error max {dp.max() * 1e3:.3f} mm "
              f"RMS {np.sqrt(np.mean(dp**2)) * 1e3:.3f} mm, max {math.degrees(dr.max()):.4f} deg; "
              f"emulator late cycles {emu.control.status().get('late_cycles')}")
        assert len(dp) > 100
        # The bound: the robot programs interpolate on controller time and start in one
        # cycle, so host jitter does not enter (streaming needs lockstep for this bound).
        assert dp.max() < 1e-3 and math.degrees(dr.max()) < 0.1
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


@pytest.mark.parametrize(("model", "arm"), [("ur10e", "left"), ("ur10e", "right"), ("ur10", "left")])
def test_protective_stop_mid_forwarded_carry_stops_both(start_emulator, model: str, arm: str) -> None:
    emu, c, states = forwarded(start_emulator, model)
    try:
        task = standard_carry(c.kin)
        c.move_to(task.q_start)
        res = carry_with_protective_stop(c, emu, task, arm)
        f = res.faults[0]
        k = c.names.index(arm)
        other = 1 - k
        run = next(r for r in res.runs if r.fault is f)
        # the news in controller time: the faulted arm's first state showing the stop
        first = min(st.t_ctrl for st in states if st.arm == arm and st.safety_status_bits & PROTECTIVE_STOP_BIT)
        dep = departure_cycles(c, states, run, other, first)
        print(f"{model}/{arm}: other arm stop commanded {f.cycles_to_stop:.3f} cycles after the news "
              f"({f.other_states_between} of its states in between); its target left the forwarded path "
              f"{dep} cycles after the first stopped state; results {run.forward.results}")
        assert f.other_states_between <= 1  # the hold went out before the other arm's next state
        assert run.forward.results[other] == "CANCELED"  # the healthy arm's program canceled it
        # robot side: the hold reaches the healthy arm's program for its next cycle (1), unless the
        # host was late to read the news (a loaded machine: tolerated up to a few cycles)
        assert dep is not None and 1 <= round(dep, 6) <= 5  # cycles: float sums
        assert res.completed and res.recoveries >= 1
        t_l = c.kin.fk("left", c.q()[:6])
        assert np.linalg.norm(t_l[:3, 3] - task.goal[:3, 3]) < 2e-3
        resumed = [r for r in res.runs if r.completed and r.label == "carry"][-1]
        assert resumed.forward.start_spread_cycles is not None
        assert resumed.forward.start_spread_cycles <= START_CYCLES
    finally:
        c.close()
