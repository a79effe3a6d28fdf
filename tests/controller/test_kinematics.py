"""controller.kinematics: the Pinocchio cell model against the numpy DH, Jacobians against finite
differences, IK branch selection and TCP offsets."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.controller.kinematics import (
    CellKinematics,
    inv_transform,
    matrix_to_pose,
    matrix_to_rotvec,
    pose_error,
    pose_to_matrix,
)
from urhil.models.cell import dual_cell
from urhil.models.kinematics import fk as dh_fk
from urhil.models.kinematics import rpy_to_matrix

MODELS = ["ur10", "ur10e"]
TCP = (0.01, -0.02, 0.15, 0.1, -0.2, 0.3)  # a gripper-like offset (m, rotation vector)


@pytest.fixture(scope="module", params=MODELS)
def kin(request: pytest.FixtureRequest) -> CellKinematics:
    return CellKinematics(dual_cell(request.param))


def _rng() -> np.random.Generator:
    return np.random.default_rng(7)


def test_base_frames_are_mounts_turned_pi(kin: CellKinematics) -> None:
    for a, x in zip(kin.arms, (-0.5, 0.5), strict=True):
        expect = np.eye(4)
        expect[:3, :3] = rpy_to_matrix(0.0, 0.0, math.pi)
        expect[0, 3] = x
        assert np.abs(a.world_T_base - expect).max() < 1e-12


def test_pinocchio_fk_equals_dh_fk(kin: CellKinematics) -> None:
    rng = _rng()
    worst_p = worst_r = 0.0
    for _ in range(500):
        q_all = rng.uniform(-2 * np.pi, 2 * np.pi, 12)
        poses = kin.fk_all(q_all)
        for a in kin.arms:
            q = q_all[a.q_slice]
            dh_base = dh_fk(a.params, q)
            for t_pin, t_dh in ((kin.fk(a.name, q, frame="base"), dh_base),
                                (kin.fk(a.name, q), a.world_T_base @ dh_base),
                                (poses[a.index], a.world_T_base @ dh_base)):
                dp, dr = pose_error(t_pin, t_dh)
                worst_p, worst_r = max(worst_p, dp), max(worst_r, dr)
    assert worst_p < 1e-9
    assert worst_r < 1e-9


def test_tcp_offset_composes_on_tool0(kin: CellKinematics) -> None:
    q = _rng().uniform(-3, 3, 6)
    tool0 = kin.fk("right", q)
    with_tcp = kin.fk("right", q, TCP)
    assert np.abs(with_tcp - tool0 @ pose_to_matrix(TCP)).max() < 1e-12
    assert np.abs(kin.fk("right", q, TCP, "base") - kin.arm("right").base_T_world @ with_tcp).max() < 1e-12
    assert np.abs(kin.fk_dh("right", q, TCP) - with_tcp).max() < 1e-9


def _num_jacobian(kin: CellKinematics, arm: str, q: np.ndarray, tcp: object, frame: str,
                  h: float = 1e-6) -> np.ndarray:
    j = np.zeros((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        tp, tm = kin.fk(arm, q + dq, tcp, frame), kin.fk(arm, q - dq, tcp, frame)  # type: ignore[arg-type]
        j[:3, i] = (tp[:3, 3] - tm[:3, 3]) / (2 * h)
        # Angular velocity in the frame's axes: log(R+ R-^T) / 2h.
        j[3:, i] = matrix_to_rotvec(tp[:3, :3] @ tm[:3, :3].T) / (2 * h)
    return j


@pytest.mark.parametrize("frame", ["world", "base"])
@pytest.mark.parametrize("tcp", [None, TCP], ids=["tool0", "tcp"])
def test_jacobian_matches_finite_differences(kin: CellKinematics, frame: str, tcp: object) -> None:
    rng = _rng()
    for _ in range(20):
        for arm in ("left", "right"):
            q = rng.uniform(-3, 3, 6)
            j = kin.jacobian(arm, q, tcp, frame)  # type: ignore[arg-type]
            assert np.abs(j - _num_jacobian(kin, arm, q, tcp, frame)).max() < 1e-6


def test_fast_path_equals_single_arm_calls(kin: CellKinematics) -> None:
    q_all = _rng().uniform(-3, 3, 12)
    out = kin.fk_jacobian_all(q_all, (TCP, None))
    for a, (t, j), tcp in zip(kin.arms, out, (TCP, None), strict=True):
        q = q_all[a.q_slice]
        assert np.abs(t - kin.fk(a.name, q, tcp)).max() < 1e-12
        assert np.abs(j - kin.jacobian(a.name, q, tcp)).max() < 1e-12


def test_relative_pose_is_right_tcp_in_left_tcp(kin: CellKinematics) -> None:
    q_all = _rng().uniform(-3, 3, 12)
    left, r = kin.arms
    t_l = left.world_T_base @ dh_fk(left.params, q_all[:6]) @ pose_to_matrix(TCP)
    t_r = r.world_T_base @ dh_fk(r.params, q_all[6:])
    rel = kin.relative_pose(q_all, (TCP, None))
    dp, dr = pose_error(rel, inv_transform(t_l) @ t_r)
    assert dp < 1e-9 and dr < 1e-9


def _turn_variants(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[np.ndarray]:
    per_joint = [[v + k * 2 * np.pi for k in (-2, -1, 0, 1, 2) if lo[j] <= v + k * 2 * np.pi <= hi[j]]
                 for j, v in enumerate(q)]
    return [np.array(c) for c in itertools.product(*per_joint)]


def test_ik_picks_the_solution_nearest_to_the_seed(kin: CellKinematics) -> None:
    rng = _rng()
    for _ in range(30):
        arm = kin.arm(int(rng.integers(2)))
        q = rng.uniform(-np.pi, np.pi, 6)
        pose = kin.fk(arm.name, q, TCP)
        seed = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        lo, hi = np.full(6, -5.0), np.full(6, 5.0)
        got = kin.ik(arm.name, pose, seed, TCP, q_min=lo, q_max=hi)
        assert got is not None
        dp, dr = pose_error(kin.fk(arm.name, got, TCP), pose)
        assert dp < 1e-8 and dr < 1e-8
        assert np.all(got >= lo) and np.all(got <= hi)
        # Brute force: every solution, every 2pi turn per joint inside the limits.
        best = min(float(np.linalg.norm(c - seed)) for s in kin.ik_all(arm.name, pose, TCP)
                   for c in _turn_variants(s, lo, hi))
        assert float(np.linalg.norm(got - seed)) <= best + 1e-9
        # Seeded right next to a configuration, IK gives that configuration back.
        near = kin.ik(arm.name, pose, q + 1e-3, TCP)
        assert near is not None and np.abs(near - q).max() < 1e-7


def test_ik_respects_limits_or_returns_none(kin: CellKinematics) -> None:
    q = np.array([0.3, -1.2, 1.4, -1.7, -1.5, 0.2])
    pose = kin.fk("left", q)
    lo, hi = q - 0.05, q + 0.05
    got = kin.ik("left", pose, q + 0.5, q_min=lo, q_max=hi)
    assert got is not None and np.abs(got - q).max() < 1e-7
    # A band that excludes every solution of this pose: no answer rather than a wrong one.
    assert kin.ik("left", pose, q, q_min=q + 0.01, q_max=q + 0.02) is None
    far = np.eye(4)
    far[:3, 3] = (5.0, 0.0, 0.5)
    assert kin.ik("left", far, q) is None


def test_branch_labels_tell_the_eight_solutions_apart(kin: CellKinematics) -> None:
    pose = kin.fk("right", np.array([0.4, -1.0, 1.2, -1.3, 1.1, 0.3]))
    sols = kin.ik_all("right", pose)
    assert len(sols) == 8
    assert len({kin.branch("right", s) for s in sols}) == 8
    b = kin.branch("right", np.array([0.4, -1.0, 1.2, -1.3, 1.1, 0.3]))
    assert b.elbow == 1 and b.wrist == 1
    assert kin.branch("right", np.array([0.4, -1.0, -1.2, -1.3, -1.1, 0.3]))[1:] == (-1, -1)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
       st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3), st.floats(0.0, 3.1))
def test_pose_vector_round_trip(p: list[float], axis: list[float], angle: float) -> None:
    a = np.array(axis)
    if np.linalg.norm(a) < 1e-3:
        a = np.array([0.0, 0.0, 1.0])
    rv = a / np.linalg.norm(a) * angle
    pose = (*p, *rv)
    t = pose_to_matrix(pose)
    assert np.abs(pose_to_matrix(matrix_to_pose(t)) - t).max() < 1e-9
    assert np.abs(np.array(matrix_to_pose(t)) - np.array(pose)).max() < 1e-7


def test_switching_tcps_between_calls(kin: CellKinematics) -> None:
    q = np.array([0.3, -1.1, 1.2, -1.5, 0.9, -0.4])
    tool0 = kin.fk_dh("left", q)
    other = np.array([0.0, 0.05, 0.2, 0.0, 0.3, 0.0])
    for tcp in (TCP, other, None, TCP, list(TCP)):
        want = tool0 if tcp is None else tool0 @ pose_to_matrix(tcp)
        assert pose_error(kin.fk("left", q, tcp), want)[0] < 1e-9
    other[2] = 0.5  # the same array changed in place is seen as a new offset
    assert pose_error(kin.fk("left", q, other), tool0 @ pose_to_matrix(other))[0] < 1e-9
    # The offset of one arm never leaks into the other.
    kin.fk("left", q, TCP)
    assert pose_error(kin.fk("right", q), kin.fk_dh("right", q))[0] < 1e-9
