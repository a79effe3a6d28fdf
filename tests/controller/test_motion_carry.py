"""The coordinated dual-arm carry: Cartesian path, dual IK, one TOPP-RA time law for 12 joints."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from urhil.controller.kinematics import CellKinematics, pose_error
from urhil.controller.motion import (
    CartesianPathError,
    JointLimits,
    carry_trajectory,
    cartesian_path,
    check_trajectory,
    dual_cartesian_path,
    from_state,
    stop_along_path,
    tcp_speed_cap,
)
from urhil.controller.tasks import pose
from urhil.models.cell import dual_cell
from urhil.models.kinematics import rpy_to_matrix

DT = 0.002
V_TCP = 0.25


@dataclass
class Carry:
    """Both TCPs 0.4 m apart between the bases, in front of them, tool z axes facing each other."""

    kin: CellKinematics
    limits: JointLimits
    q0: np.ndarray  # 12 joints
    left_start: np.ndarray
    left_goal: np.ndarray  # 0.3 m further along world +y
    rel: np.ndarray  # right TCP in the left TCP frame, as designed


def make_carry(model: str) -> Carry:
    kin = CellKinematics(dual_cell(model))
    t_l = pose((-0.2, -0.45, 0.45), rpy_to_matrix(0.0, math.pi / 2, 0.0))  # tool z -> world +x
    t_r = pose((0.2, -0.45, 0.45), rpy_to_matrix(0.0, -math.pi / 2, 0.0))  # tool z -> world -x
    # Elbow-up branches whose wrists are far from singular here (|sin q5| ~ 0.7).
    ql = kin.ik("left", t_l, np.array([2.34, -1.44, -2.0, -2.84, -2.37, -1.57]))
    qr = kin.ik("right", t_r, np.array([-2.34, 0.2, -2.0, 1.8, 2.37, 1.57]))
    assert ql is not None and qr is not None
    goal = t_l.copy()
    goal[1, 3] += 0.3
    rel = np.linalg.inv(t_l) @ t_r
    return Carry(kin, JointLimits.for_cell(kin.cell), np.concatenate([ql, qr]), t_l, goal, rel)


@pytest.fixture(scope="module", params=["ur10", "ur10e"])
def carry(request: pytest.FixtureRequest) -> Carry:
    return make_carry(request.param)


@pytest.fixture(scope="module")
def planned(carry: Carry) -> tuple:
    traj, cp = carry_trajectory(carry.kin, carry.q0, [carry.left_goal], carry.limits, tcp_speed=V_TCP)
    ts = np.arange(0.0, traj.duration + DT, DT)
    return traj, cp, ts, *traj.sample_many(ts)


def test_path_is_complete_and_keeps_the_designed_relative_pose(carry: Carry, planned: tuple) -> None:
    traj, cp, *_ = planned
    assert cp.complete and cp.fraction == 1.0
    assert len(cp.waypoints) == 61  # 0.3 m in 5 mm steps, plus the start
    assert np.array_equal(cp.waypoints[0], carry.q0)
    dp, dr = pose_error(cp.rel, carry.rel)  # IK is the DH; the URDF differs by ~1e-10
    assert dp < 1e-8 and dr < 1e-8
    # The left TCP ends at the goal.
    dp, dr = pose_error(carry.kin.fk("left", traj.q_end[:6]), carry.left_goal)
    assert dp < 1e-8 and dr < 1e-8


def test_relative_pose_exact_along_the_whole_trajectory(carry: Carry, planned: tuple) -> None:
    _, _, ts, q, _, _ = planned
    worst_p = worst_r = 0.0
    for qq in q:
        dp, dr = pose_error(carry.kin.relative_pose(qq), carry.rel)
        worst_p, worst_r = max(worst_p, dp), max(worst_r, dr)
    assert worst_p < 1e-6
    assert worst_r < 1e-6


def test_within_joint_limits_and_tcp_speed(carry: Carry, planned: tuple) -> None:
    traj, _, ts, q, qd, qdd = planned
    assert check_trajectory(carry.limits, q, qd, qdd) == []
    for a in carry.kin.arms:
        p = np.array([carry.kin.fk(a.name, qq[a.q_slice])[:3, 3] for qq in q])
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / DT
        assert speed.max() <= V_TCP * 1.0001
        assert speed.max() > 0.9 * V_TCP  # it does cruise at the cap
    # Time-optimal: some joint's acceleration limit is active at some point.
    assert np.max(np.abs(qdd) / carry.limits.qdd_max) > 0.9


def test_q_and_qd_continuous_and_consistent(carry: Carry, planned: tuple) -> None:
    traj, _, ts, q, qd, qdd = planned
    # Position steps bounded by the velocity, velocity steps by the acceleration limit.
    assert np.all(np.abs(np.diff(q, axis=0)) <= carry.limits.qd_max * DT * 1.001)
    assert np.all(np.abs(np.diff(qd, axis=0)) <= carry.limits.qdd_max * DT * 1.001)
    # qd is the derivative of q, qdd of qd (central differences).
    fd = (q[2:] - q[:-2]) / (2 * DT)
    assert np.abs(fd - qd[1:-1]).max() < 1e-3
    fdd = (qd[2:] - qd[:-2]) / (2 * DT)
    inner = np.abs(fdd - qdd[1:-1])
    assert np.median(inner) < 1e-3  # qdd may step at knots, so only the typical sample
    assert np.abs(q[0] - carry.q0).max() < 1e-12 and np.abs(qd[0]).max() == 0.0 and np.abs(qd[-1]).max() < 1e-9
    # sample() and sample_many() agree; split() is the arm's columns on the same time axis.
    for t in (0.0, 0.3 * traj.duration, traj.duration):
        one = traj.sample(t)
        many = traj.sample_many(np.array([t]))
        for a, b in zip(one, many, strict=True):
            assert np.abs(a - b[0]).max() < 1e-12
        right = traj.split("right").sample(t)
        assert np.abs(right[0] - one[0][6:]).max() == 0.0 and np.abs(right[1] - one[1][6:]).max() == 0.0
    assert traj.split("left").dof == 6 and traj.split("left").duration == traj.duration


def test_refuses_when_the_right_arm_cannot_follow(carry: Carry) -> None:
    far = carry.left_start.copy()
    far[0, 3] += 0.3  # left TCP to (0.1, 0, 0.45): fine for the left arm alone, but the right
    far[1, 3] += 0.45  # TCP target (0.4 m further along +x) runs into the right base's shoulder
    alone = cartesian_path(carry.kin, "left", carry.q0[:6], [far], limits=carry.limits)
    assert alone.complete
    cp = dual_cartesian_path(carry.kin, carry.q0, [far], limits=carry.limits)
    assert 0.0 < cp.fraction < 1.0
    assert cp.stop_arm == "right" and cp.stop_reason in ("ik", "jump")
    with pytest.raises(CartesianPathError):
        carry_trajectory(carry.kin, carry.q0, [far], carry.limits)
    # A lower bar accepts the achieved part, and that part still holds the relative pose.
    traj, cp2 = carry_trajectory(carry.kin, carry.q0, [far], carry.limits, min_fraction=cp.fraction)
    assert cp2.fraction == cp.fraction
    dp, _ = pose_error(carry.kin.relative_pose(traj.q_end), carry.rel)
    assert dp < 1e-6


def test_refuses_a_start_off_the_given_relative_pose(carry: Carry) -> None:
    q = carry.q0.copy()
    q[8] += 0.01
    with pytest.raises(CartesianPathError):
        dual_cartesian_path(carry.kin, q, [carry.left_goal], rel=carry.rel)
    # Captured from the start instead, the (new) relative pose is kept.
    cp = dual_cartesian_path(carry.kin, q, [carry.left_goal])
    assert cp.complete


def test_stop_along_path_then_replan_keeps_the_relative_pose(carry: Carry, planned: tuple) -> None:
    traj, cp, *_ = planned
    t_fault = 0.5 * traj.duration
    stop = stop_along_path(traj, t_fault, carry.limits)
    a, b = traj.sample(t_fault), stop.sample(0.0)
    assert np.abs(a[0] - b[0]).max() < 1e-12 and np.abs(a[1] - b[1]).max() < 1e-12
    ts = np.arange(0.0, stop.duration + DT, DT)
    q, qd, qdd = stop.sample_many(ts)
    assert check_trajectory(carry.limits, q, qd, qdd) == []
    assert np.abs(qd[-1]).max() < 1e-9
    assert stop.duration < 1.0  # braking from 0.25 m/s, not crawling
    for qq in q[::10]:
        assert pose_error(carry.kin.relative_pose(qq), carry.rel)[0] < 1e-6
    # Recovery: from the rest state, the rest of the same path, then on to the goal.
    s_stop = float(stop.law.s[-1])
    rest = from_state(q[-1], qd[-1], traj.path.subpath(s_stop), carry.limits, sd_max=tcp_speed_cap(carry.kin, V_TCP))
    assert np.abs(rest.q_start - q[-1]).max() < 1e-12
    assert np.abs(rest.q_end - traj.q_end).max() < 1e-12
    q2, qd2, qdd2 = rest.sample_many(np.arange(0.0, rest.duration + DT, DT))
    assert check_trajectory(carry.limits, q2, qd2, qdd2) == []
    for qq in q2[::10]:
        assert pose_error(carry.kin.relative_pose(qq), carry.rel)[0] < 1e-6


def test_replan_while_moving_is_continuous(carry: Carry, planned: tuple) -> None:
    traj, *_ = planned
    t = 0.4 * traj.duration
    q, qd, _ = traj.sample(t)
    new = from_state(q, qd, traj.remaining_path(t), carry.limits, sd_max=tcp_speed_cap(carry.kin, V_TCP))
    q1, qd1, _ = new.sample(0.0)
    assert np.abs(q1 - q).max() < 1e-12
    assert np.abs(qd1 - qd).max() < 1e-2 * np.abs(qd).max()
    assert abs(new.duration - (traj.duration - t)) < 0.05 * traj.duration
    # The same from the waypoint list (re-splined) instead of the exact path.
    new2 = from_state(q, np.zeros(12), traj.remaining_waypoints(t), carry.limits)
    assert np.abs(new2.q_end - traj.q_end).max() < 1e-9


def test_stop_near_the_end_still_ends_at_rest_on_the_path(carry: Carry, planned: tuple) -> None:
    traj, *_ = planned
    for t in (traj.duration - 0.05, traj.duration - 0.002, traj.duration):
        stop = stop_along_path(traj, t, carry.limits)
        q, qd, qdd = stop.sample_many(np.arange(0.0, stop.duration + DT, DT))
        assert np.abs(qd[-1]).max() < 1e-9
        assert check_trajectory(carry.limits, q, qd, qdd) == []
        assert stop.law.s[-1] <= traj.path.x[-1]
        assert pose_error(carry.kin.relative_pose(q[-1]), carry.rel)[0] < 1e-6
