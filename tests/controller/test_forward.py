"""Waypoints of the trajectory-forwarding mode (controller/forward.py), without a cell: the
robot-side interpolation stays within the stated tolerance, sparse knots are refined, targets
pass the limits; the cell file's execution key."""

from __future__ import annotations

import numpy as np
import pytest
from urhil.controller.config import ConfigError, from_dict
from urhil.controller.forward import Waypoints, check_targets, interpolation_error, plan_points, robot_targets
from urhil.controller.kinematics import CellKinematics
from urhil.controller.motion import (
    JointLimits,
    JointTrajectory,
    LimitViolation,
    PolyPath,
    TimeLaw,
    dual_cartesian_path,
    joint_move,
    parameterize,
    require_fraction,
    tcp_speed_cap,
)
from urhil.controller.tasks import standard_carry
from urhil.models.cell import dual_cell

ARMS = [{"host": "127.0.0.2"}, {"host": "127.0.0.3"}]


def carry(model: str, speed: float) -> tuple[JointTrajectory, JointLimits]:
    kin = CellKinematics(dual_cell(model))
    limits = JointLimits.for_cell(kin.cell)
    task = standard_carry(kin)
    cp = require_fraction(dual_cartesian_path(kin, task.q_start, [task.goal], rel=task.rel, limits=limits, rel_tol=2e-3))
    traj = parameterize(PolyPath.spline(cp.waypoints), limits, sd_max=tcp_speed_cap(kin, speed))
    return traj, limits


@pytest.mark.parametrize(("model", "dt"), [("ur10e", 0.002), ("ur10", 0.008)])
@pytest.mark.parametrize("speed", [0.1, 0.25])
def test_carry_waypoints_keep_the_robot_interpolation_within_tolerance(model: str, dt: float, speed: float) -> None:
    traj, limits = carry(model, speed)
    tol = 5e-6
    wp = plan_points(traj, dt, tol)
    tk, err = interpolation_error(traj, wp, dt)
    assert err.max() <= tol and wp.max_error == pytest.approx(err.max())
    assert tk[-1] == pytest.approx(traj.duration) and np.all(np.diff(wp.t) > 0)
    assert len(wp.t) < 0.25 * traj.duration / dt  # a fraction of the cycles
    # the robot ends exactly at the plan's end, and every per-cycle target is within the limits
    _, qr = robot_targets(wp, traj.q_start, dt)
    assert np.abs(qr[-1] - traj.q_end).max() < 1e-6
    for i in range(2):
        sl = slice(6 * i, 6 * i + 6)
        check_targets(limits.slice(sl), tk, qr[:, sl], traj.q_start[sl])


def test_sparse_knots_are_refined_until_within_tolerance() -> None:
    # two time-law segments (speed up, slow down) over a curved path: the knots alone are far off
    q = np.array([[0.0] * 12, [0.3] + [0.1] * 11, [0.1] + [0.4] * 11, [0.5] * 12])
    path = PolyPath.spline(q)
    x0, x1 = path.x[0], path.x[-1]
    big = x1 - x0
    law = TimeLaw(np.array([0.0, 1.0, 2.0]), np.array([x0, x0 + big / 2, x1]), np.array([0.0, big, 0.0]),
                  np.array([big, -big]))
    traj = JointTrajectory(path, law)
    knots = np.array([1.0, 2.0])
    coarse = Waypoints(knots, *traj.sample_many(knots)[:2])
    assert interpolation_error(traj, coarse, 0.002)[1].max() > 1e-3
    wp = plan_points(traj, 0.002, 1e-5)
    assert wp.max_error <= 1e-5 and len(wp.t) > 4


def test_a_joint_move_needs_its_knots_only() -> None:
    traj, limits = carry("ur10e", 0.25)
    jm = joint_move(traj.q_start, traj.q_start + 0.2, limits)
    wp = plan_points(jm, 0.002, 5e-6)
    assert len(wp.t) <= len(jm.times) and wp.max_error <= 1e-6  # piecewise quadratic: Hermite is exact


def test_a_trajectory_that_does_not_start_at_rest_is_refused() -> None:
    traj, _ = carry("ur10e", 0.25)
    with pytest.raises(ValueError, match="at rest"):
        plan_points(_moving(traj), 0.002)


def _moving(traj: JointTrajectory) -> JointTrajectory:
    law = traj.law
    return JointTrajectory(traj.path, TimeLaw(law.t, law.s, np.concatenate([[law.sd[1]], law.sd[1:]]), law.u))


def test_targets_beyond_the_limits_are_refused() -> None:
    traj, limits = carry("ur10e", 0.25)
    wp = plan_points(traj, 0.002)
    tk, qr = robot_targets(wp, traj.q_start, 0.002)
    slow = JointLimits(limits.q_min[:6], limits.q_max[:6], limits.qd_max[:6] * 0.05, limits.qdd_max[:6])
    with pytest.raises(LimitViolation, match="velocity"):  # the step between cycles
        check_targets(slow, tk, qr[:, :6], traj.q_start[:6])


def test_cell_file_execution_key() -> None:
    assert from_dict({"arms": ARMS}).execution == "stream"
    assert from_dict({"arms": ARMS, "execution": "forward"}).execution == "forward"
    with pytest.raises(ConfigError, match="stream or forward"):
        from_dict({"arms": ARMS, "execution": "servo"})
    with pytest.raises(ConfigError, match="backend: own"):
        from_dict({"arms": ARMS, "execution": "forward", "backend": "ur_rtde"})
    with pytest.raises(ConfigError, match="clock: realtime"):
        from_dict({"arms": ARMS, "execution": "forward", "clock": "lockstep", "emulated": True})
