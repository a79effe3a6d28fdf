"""The cell on its virtual clock: time grid, determinism, one world for both arms."""

from __future__ import annotations

import numpy as np
import pytest
from urhil.emulator import config
from urhil.emulator.arm.enums import RobotMode, SafetyMode
from urhil.emulator.cell import Cell

TARGET = [0.4, -1.3, 1.4, -1.7, -1.4, 0.3]


def cell(model: str = "ur10e", boot: str = "running") -> Cell:
    return Cell(config.build(model=model, clock="virtual", boot=boot, control_port=None))


@pytest.mark.parametrize("model,step", [("ur10e", 0.002), ("ur10", 0.008)])
def test_controller_time_is_an_exact_tick_grid_above_40_s(model, step):
    c = cell(model)
    times = []
    for _ in range(50):
        c.cycle()
        times.append(c.arms["left"].status.time)
    assert times[0] > 40.0
    k = np.array(times) / step
    assert np.all(np.abs(k - np.round(k)) < 1e-9)
    assert np.all(np.diff(np.round(k)) == 1)


def test_joint_move_is_tracked_by_physics_and_both_arms_are_independent():
    c = cell()
    c.arms["left"].move_joints(TARGET, v=1.0, a=2.0)
    right0 = c.arms["right"].status.q_actual
    c.run_cycles(1500)
    left = c.arms["left"].status
    assert np.max(np.abs(np.subtract(left.q_actual, TARGET))) < 1e-3
    assert np.max(np.abs(np.subtract(c.arms["right"].status.q_actual, right0))) < 1e-4
    assert c.arms["left"].motion_done


def test_two_runs_are_bit_identical():
    def run() -> list[tuple[float, ...]]:
        c = cell()
        c.arms["left"].move_joints(TARGET, v=1.0, a=2.0)
        c.arms["right"].move_joints([-x for x in TARGET], v=0.7, a=1.0)
        out = []
        for _ in range(600):
            c.cycle()
            out.append(c.arms["left"].status.q_actual + c.arms["right"].status.q_actual)
        return out

    assert run() == run()


def test_arms_cannot_move_until_powered_and_released():
    c = cell(boot="power_off")
    arm = c.arms["left"]
    q0 = arm.status.q_actual
    arm.move_joints(TARGET)
    c.run_cycles(500)
    assert arm.status.robot_mode == RobotMode.POWER_OFF
    assert np.max(np.abs(np.subtract(arm.status.q_actual, q0))) < 1e-6
    arm.brake_release()
    c.run_cycles(int(2.0 / 0.002))
    assert arm.status.robot_mode == RobotMode.RUNNING
    arm.move_joints(TARGET)
    c.run_cycles(1500)
    assert np.max(np.abs(np.subtract(arm.status.q_actual, TARGET))) < 1e-3


def test_driving_one_arm_into_the_other_stops_both_with_c153_and_unlock_after_5_s():
    c = cell(model="ur10")
    left, right = c.arms["left"], c.arms["right"]
    left.move_joints([0.0, -0.5, 0.5, -1.57, -1.57, 0.0], v=0.5, a=1.0)
    for _ in range(1000):
        c.cycle()
        if left.status.safety_mode == SafetyMode.PROTECTIVE_STOP:
            break
    assert left.status.safety_mode == SafetyMode.PROTECTIVE_STOP
    assert right.status.safety_mode == SafetyMode.PROTECTIVE_STOP
    assert left.status.is_protective_stopped and left.status.safety_status_bits & 0b100
    t_stop = left.status.time
    c.run_cycles(100)
    assert max(abs(v) for v in left.status.qd_actual) < 0.05  # stopped
    assert not left.unlock_protective_stop()
    while left.status.time < t_stop + 5.0:
        c.cycle()
    assert left.unlock_protective_stop() and right.unlock_protective_stop()
    c.cycle()
    assert left.status.safety_mode == SafetyMode.NORMAL
    left.move_joints([0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0], v=0.5, a=1.0)
    c.run_cycles(400)
    assert left.status.safety_mode == SafetyMode.NORMAL


def test_a_run_changes_modes_only_by_table_rows_and_every_channel_reads_the_same_mode():
    from urhil.emulator.arm.modes import Event, RobotModeChanged, SafetyChanged, transitions

    c = cell(model="ur10")
    arm = c.arms["left"]
    seen: list = []
    handle = arm._notices

    def record(notices):
        seen.extend(n for n in notices if isinstance(n, RobotModeChanged | SafetyChanged))
        return handle(notices)

    arm._notices = record  # every notice of the machine passes here
    steps = [
        lambda: arm.protective_stop(), lambda: None, lambda: arm.unlock_protective_stop(),
        lambda: arm.event(Event.ROBOT_ESTOP), lambda: arm.event(Event.ESTOP_RELEASE),
        lambda: arm.power_on(), lambda: arm.brake_release(), lambda: arm.event(Event.REDUCED_ON),
        lambda: arm.event(Event.SAFEGUARD_STOP), lambda: arm.power_off(),
        lambda: c.restart_arm("left"),
    ]
    for step in steps:
        step()
        for _ in range(int(3.0 / c.period)):  # past every delay and the 5 s lockout, in two steps
            c.cycle()
            s, m = arm.status, arm.modes
            assert (s.robot_mode, s.safety_mode, s.safety_status) == (m.robot_mode, m.safety_mode,
                                                                      m.safety_mode)
            assert s.is_power_on == m.powered and s.speed_scaling == float(m.can_move)
    rows = transitions()
    assert all((n.event, n.old, n.new) in rows for n in seen)
    events = {n.event for n in seen}
    assert events >= {Event.PROTECTIVE_STOP, Event.UNLOCK_PROTECTIVE_STOP, Event.ROBOT_ESTOP,
                      Event.ESTOP_RELEASE, Event.POWER_ON, Event.POWERED_UP, Event.BRAKES_RELEASED,
                      Event.REDUCED_ON, Event.SAFEGUARD_STOP, Event.POWER_OFF, Event.CONTROLLER_BOOT}
    # The restart boots straight into RUNNING (boot "running") through power-on and brake release.
    boot = [(n.event, n.new) for n in seen[-3:]]
    assert boot == [(Event.POWER_ON, RobotMode.POWER_ON), (Event.POWERED_UP, RobotMode.IDLE),
                    (Event.BRAKES_RELEASED, RobotMode.RUNNING)]
    assert arm.status.robot_mode == RobotMode.RUNNING and arm.modes.can_move
