"""Single-arm Cartesian paths: interpolation, IK continuity, jump truncation at a wrist singularity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from urhil.controller.kinematics import CellKinematics, pose_error, rotvec_to_matrix
from urhil.controller.motion import (
    CartesianPathError,
    JointLimits,
    cartesian_path,
    require_fraction,
    straight_line,
)
from urhil.controller.motion.cartesian import interpolate
from urhil.models.cell import dual_cell

TCP = (0.0, 0.0, 0.12, 0.0, 0.0, 0.4)


@pytest.fixture(scope="module")
def kin() -> CellKinematics:
    return CellKinematics(dual_cell("ur10"))


def _line_near_wrist_singularity(kin: CellKinematics, tilt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 0.2 m line along world y whose midpoint has the tool z axis `tilt` rad off the wrist-
    singular direction (parallel to the shoulder/elbow axes, q5 = 0): min |sin q5| ~ tilt."""
    qs = np.array([0.0, -1.2, 1.5, -0.3, 0.0, 0.0])
    t = kin.fk("left", qs)
    z = t[:3, 2]
    axis = np.cross(z, [0.0, 0.0, 1.0])
    t[:3, :3] = rotvec_to_matrix(axis / np.linalg.norm(axis) * tilt) @ t[:3, :3]
    a, b = t.copy(), t.copy()
    a[1, 3] -= 0.1
    b[1, 3] += 0.1
    q0 = kin.ik("left", a, qs)
    assert q0 is not None
    return q0, a, b


def test_interpolation_steps_and_straightness() -> None:
    a = np.eye(4)
    b = np.eye(4)
    b[:3, 3] = (0.1, 0.02, -0.03)
    b[:3, :3] = rotvec_to_matrix([0.0, 0.3, 0.1])
    poses = interpolate(a, b, eef_step=0.01, rot_step=0.1)
    assert len(poses) == math.ceil(np.linalg.norm(b[:3, 3]) / 0.01)
    assert np.abs(poses[-1] - b).max() == 0.0
    for i, p in enumerate(poses, start=1):
        f = i / len(poses)
        assert np.abs(p[:3, 3] - f * b[:3, 3]).max() < 1e-15
        # slerp: constant rotation axis, angle proportional to the fraction
        assert np.abs(p[:3, :3] - rotvec_to_matrix(np.array([0.0, 0.3, 0.1]) * f)).max() < 1e-12
    rot_only = np.eye(4)
    rot_only[:3, :3] = rotvec_to_matrix([0.0, 0.0, 0.5])
    assert len(interpolate(a, rot_only, rot_step=0.1)) == 5
    assert len(straight_line(a, [b, a], eef_step=0.01, rot_step=0.1)) == 1 + 2 * len(poses)
    assert len(interpolate(a, b, eef_step=0.01)) == math.ceil(0.3162 / math.radians(1.0))  # rotation-bound


def test_path_follows_the_line_with_a_tcp(kin: CellKinematics) -> None:
    q0 = np.array([0.2, -1.3, 1.6, -1.8, -1.5, 0.3])
    start = kin.fk("right", q0, TCP)
    goal = start.copy()
    goal[:3, 3] += (0.05, -0.1, 0.08)
    goal[:3, :3] = goal[:3, :3] @ rotvec_to_matrix([0.2, 0.0, -0.1])
    cp = cartesian_path(kin, "right", q0, [goal], tcp=TCP, eef_step=0.01)
    assert cp.complete and cp.fraction == 1.0 and np.array_equal(cp.waypoints[0], q0)
    assert len(cp.waypoints) == len(cp.poses) == 15  # 0.137 m / 1 cm, plus the start
    for q, p in zip(cp.waypoints, cp.poses, strict=True):
        dp, dr = pose_error(kin.fk("right", q, TCP), p)
        assert dp < 1e-9 and dr < 1e-9
    assert cp.max_step < 0.05  # seeded IK stays on the branch: small steps only


def test_jump_threshold_truncates_a_path_through_a_wrist_singularity(kin: CellKinematics) -> None:
    lim = JointLimits.for_cell(kin.cell)
    q0, _, b = _line_near_wrist_singularity(kin, tilt=0.01)
    free = cartesian_path(kin, "left", q0, [b], limits=lim, jump_threshold=np.inf)
    assert free.complete
    assert np.abs(np.sin(free.waypoints[:, 4])).min() < 0.011  # passes the singularity closely
    assert free.max_step > 0.3  # wrist 1 / wrist 3 swing round within a few 5 mm steps
    cut = cartesian_path(kin, "left", q0, [b], limits=lim, jump_threshold=0.1)
    assert cut.stop_reason == "jump" and cut.stop_arm == "left"
    assert 0.2 < cut.fraction < 0.5
    assert cut.fraction == pytest.approx((len(cut.waypoints) - 1) / 40)  # 0.2 m in 5 mm steps
    assert np.all(np.abs(np.diff(cut.waypoints, axis=0)) <= 0.1)
    assert np.array_equal(cut.waypoints, free.waypoints[: len(cut.waypoints)])
    with pytest.raises(CartesianPathError):
        require_fraction(cut, 0.9)
    assert require_fraction(cut, 0.2) is cut
    # The relative criterion (MoveIt's jump_threshold factor) catches it too.
    assert cartesian_path(kin, "left", q0, [b], limits=lim, jump_threshold=np.inf, jump_factor=5.0).stop_reason == "jump"


def test_same_line_far_from_the_singularity_is_complete(kin: CellKinematics) -> None:
    lim = JointLimits.for_cell(kin.cell)
    q0, _, b = _line_near_wrist_singularity(kin, tilt=0.3)
    cp = cartesian_path(kin, "left", q0, [b], limits=lim, jump_threshold=0.1, jump_factor=5.0)
    assert cp.complete and cp.max_step < 0.05


def test_unreachable_target_stops_on_ik(kin: CellKinematics) -> None:
    q0 = np.array([0.2, -1.3, 1.6, -1.8, -1.5, 0.3])
    goal = kin.fk("left", q0)
    goal[:3, 3] += (0.0, -2.0, 0.0)  # 2 m further away: beyond the UR10's 1.3 m reach
    # (no jump limit: near full reach the elbow straightens and would stop it as a jump first)
    cp = cartesian_path(kin, "left", q0, [goal], eef_step=0.01, jump_threshold=np.inf)
    assert cp.stop_reason == "ik" and 0.0 < cp.fraction < 1.0
    assert len(cp.waypoints) - 1 == round(cp.fraction * 200)


def test_position_limits_bound_the_ik(kin: CellKinematics) -> None:
    q0 = np.array([0.2, -1.3, 1.6, -1.8, -1.5, 0.3])
    goal = kin.fk("left", q0)
    goal[2, 3] += 0.1
    lim = JointLimits.for_cell(kin.cell)
    tight = JointLimits(np.concatenate([q0 - 0.02, lim.q_min[6:]]), np.concatenate([q0 + 0.02, lim.q_max[6:]]),
                        lim.qd_max, lim.qdd_max)
    cp = cartesian_path(kin, "left", q0, [goal], limits=tight)
    assert cp.stop_reason == "ik" and cp.fraction < 1.0
    assert np.all(cp.waypoints >= q0 - 0.02) and np.all(cp.waypoints <= q0 + 0.02)
