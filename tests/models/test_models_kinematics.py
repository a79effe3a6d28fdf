"""Numpy DH forward kinematics, rotation vectors, closed-form IK."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.models.kinematics import (
    dh_transform,
    fk,
    fk_all,
    ik_all,
    ik_nearest,
    matrix_to_pose,
    matrix_to_rotvec,
    pose_to_matrix,
    rotvec_to_matrix,
)
from urhil.models.params import HOME_Q, UR10, UR10E

PARAMS = [UR10, UR10E]
IDS = ["ur10", "ur10e"]
HP = math.pi / 2

# Section 1.1 of ur10-models.md: tool0 in 'Base'.
VECTORS = [
    ([0.0] * 6, {"ur10": (-1.1843, -0.256141, 0.0116), "ur10e": (-1.18425, -0.2907, 0.06085)},
     (1.570796, 0.0, 0.0)),
    (list(HOME_Q), {"ur10": (-0.688, -0.163941, 0.6471), "ur10e": (-0.6914, -0.17415, 0.67685)},
     (2.221441, 2.221441, 0.0)),
    ([0.1, -1.2, 1.4, -1.8, -1.5, 0.3], {"ur10": (-0.879472, -0.25956, 0.495458),
                                         "ur10e": (-0.882635, -0.271869, 0.525502)},
     (2.396709, 1.961688, -0.098298)),
]


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
@pytest.mark.parametrize("q, xyz, rv", VECTORS)
def test_fk_test_vectors(p, q, xyz, rv) -> None:
    pose = matrix_to_pose(fk(p, q))
    assert pose[:3] == pytest.approx(xyz[p.name], abs=2e-6)
    assert pose[3:] == pytest.approx(rv, abs=2e-6)


def _generic_fk(p, q) -> np.ndarray:
    t = np.eye(4)
    for i in range(6):
        t = t @ dh_transform(q[i] + p.dh_theta[i], p.dh_d[i], p.dh_a[i], p.dh_alpha[i])
    return t


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_closed_form_fk_equals_dh_product(p) -> None:
    rng = np.random.default_rng(1)
    for _ in range(500):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        frames = fk_all(p, q)
        assert np.abs(fk(p, q) - _generic_fk(p, q)).max() < 1e-12
        assert np.abs(frames[6] - fk(p, q)).max() < 1e-12
        assert np.allclose(frames[0], np.eye(4))
        # Frame 1 origin is on the pan axis at height d1.
        assert frames[1][:3, 3] == pytest.approx((0.0, 0.0, p.dh_d[0]), abs=1e-12)


def test_fk_all_elbow_position() -> None:
    # At home the elbow (frame 2 origin) sits straight above the shoulder at d1 - a2.
    f = fk_all(UR10, HOME_Q)
    assert f[2][:3, 3] == pytest.approx((0.0, 0.0, 0.1273 + 0.612), abs=1e-12)


# --- rotation vectors ------------------------------------------------------------------------

unit = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(lambda v: 0.1 < np.linalg.norm(v))


@settings(max_examples=300, deadline=None)
@given(unit, st.one_of(st.floats(0, math.pi), st.floats(math.pi - 1e-6, math.pi), st.floats(0, 1e-6)))
def test_rotvec_roundtrip(axis, angle: float) -> None:
    k = np.array(axis) / np.linalg.norm(axis)
    rv = k * angle
    r = rotvec_to_matrix(rv)
    assert np.abs(r @ r.T - np.eye(3)).max() < 1e-12 and np.linalg.det(r) == pytest.approx(1.0)
    back = matrix_to_rotvec(r)
    assert not np.isnan(back).any()
    assert np.linalg.norm(back) <= math.pi + 1e-12
    # The same rotation (at exactly pi the sign of the axis is a free choice).
    assert np.abs(rotvec_to_matrix(back) - r).max() < 1e-9
    if angle < math.pi - 1e-3:
        assert back == pytest.approx(rv, abs=1e-9)


def test_rotvec_near_pi_against_scipy_like_reference() -> None:
    # Rotation by pi - eps about a diagonal axis: the antisymmetric part is tiny.
    k = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    for eps in (1e-3, 1e-7, 1e-10, 0.0):
        rv = k * (math.pi - eps)
        back = matrix_to_rotvec(rotvec_to_matrix(rv))
        if eps > 0.0:
            assert back == pytest.approx(rv, abs=1e-8)
        else:
            assert np.abs(np.abs(back) - np.abs(rv)).max() < 1e-8


@settings(max_examples=200, deadline=None)
@given(st.tuples(*[st.floats(-2, 2, allow_nan=False)] * 3), unit, st.floats(0, math.pi - 1e-3))
def test_pose_roundtrip(xyz, axis, angle: float) -> None:
    rv = np.array(axis) / np.linalg.norm(axis) * angle
    p = (*xyz, *rv)
    assert matrix_to_pose(pose_to_matrix(p)) == pytest.approx(p, abs=1e-9)


# --- inverse kinematics ----------------------------------------------------------------------


def _wrapdiff(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(np.remainder(a - b + np.pi, 2 * np.pi) - np.pi).max())


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_ik_all_random(p) -> None:
    rng = np.random.default_rng(1234)
    worst, counts = 0.0, []
    for _ in range(4000):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        t = fk(p, q)
        sols = ik_all(p, t)
        counts.append(len(sols))
        assert 1 <= len(sols) <= 8
        for s in sols:
            assert np.all(np.abs(s) <= np.pi)
            worst = max(worst, float(np.abs(fk(p, s) - t).max()))
        assert min(_wrapdiff(s, q) for s in sols) < 1e-7
        # Solutions are distinct configurations.
        for a, b in itertools.combinations(sols, 2):
            assert _wrapdiff(a, b) > 1e-9
    assert worst < 1e-9
    assert max(counts) == 8


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_ik_nearest_returns_the_seed(p) -> None:
    rng = np.random.default_rng(99)
    for _ in range(2000):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        got = ik_nearest(p, fk(p, q), q)
        assert got is not None
        assert np.abs(got - q).max() < 1e-7


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_ik_nearest_is_the_brute_force_minimum(p) -> None:
    rng = np.random.default_rng(7)
    shifts = np.array(list(itertools.product((-2 * np.pi, 0.0, 2 * np.pi), repeat=6)))  # (729, 6)
    lo, hi = np.array(p.q_min), np.array(p.q_max)
    for _ in range(300):
        t = fk(p, rng.uniform(-np.pi, np.pi, 6))
        q_near = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        got = ik_nearest(p, t, q_near)
        assert got is not None
        assert np.abs(fk(p, got) - t).max() < 1e-9
        assert np.all(got >= lo) and np.all(got <= hi)
        best = math.inf
        for s in ik_all(p, t, q6_free=q_near[5]):
            cand = s + shifts
            ok = np.all((cand >= lo) & (cand <= hi), axis=1)
            best = min(best, float(np.min(np.sum((cand[ok] - q_near) ** 2, axis=1))))
        assert float(np.sum((got - q_near) ** 2)) == pytest.approx(best, rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
@pytest.mark.parametrize(
    "q",
    [
        [0.3, -1.0, 1.2, 0.4, 0.0, 0.7],  # wrist singular, q5 = 0
        [0.3, -1.0, 1.2, 0.4, math.pi, 0.7],  # wrist singular, q5 = pi
        [0.3, -1.0, 1.2, 0.4, 1e-12, 0.7],  # just off the wrist singularity
        [0.3, -1.0, 0.0, 0.4, 0.9, 0.7],  # elbow straight
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # zero: elbow straight and wrist singular
        list(HOME_Q),
    ],
)
def test_ik_singular_configurations(p, q) -> None:
    t = fk(p, q)
    sols = ik_all(p, t, q6_free=q[5])
    assert sols and not any(np.isnan(s).any() for s in sols)
    for s in sols:
        assert np.abs(fk(p, s) - t).max() < 1e-9
    assert min(_wrapdiff(s, np.array(q)) for s in sols) < 1e-6
    got = ik_nearest(p, t, q)
    assert got is not None and np.abs(got - np.array(q)).max() < 1e-6


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_ik_shoulder_singularity(p) -> None:
    # Wrist centre on the shoulder cylinder (r = d4): frame-4 origin above the pan axis
    # (a2 c2 + a3 c23 = 0) and joint 5 axis vertical (q2 + q3 + q4 = 0).
    q2 = -1.2
    q23 = -math.acos(-p.dh_a[1] * math.cos(q2) / p.dh_a[2])
    q = [0.4, q2, q23 - q2, -q23, 0.8, -0.3]
    t = fk(p, q)
    sols = ik_all(p, t)
    assert sols and not any(np.isnan(s).any() for s in sols)
    for s in sols:
        assert np.abs(fk(p, s) - t).max() < 1e-9
    assert min(_wrapdiff(s, np.array(q)) for s in sols) < 1e-6


@pytest.mark.parametrize("p", PARAMS, ids=IDS)
def test_ik_unreachable(p) -> None:
    t = np.eye(4)
    t[:3, 3] = (3.0, 0.0, 0.5)  # far out of reach
    assert ik_all(p, t) == []
    assert ik_nearest(p, t, np.zeros(6)) is None
    t[:3, 3] = (0.0, 0.0, 0.5)
    t[:3, :3] = np.eye(3)  # wrist centre on the pan axis: inside the shoulder cylinder
    t[2, 3] = 0.5 + p.dh_d[5]
    assert ik_all(p, t) == []


def test_non_ur_geometry_falls_back_and_ik_refuses() -> None:
    import dataclasses

    odd = dataclasses.replace(UR10, dh_a=(0.0, -0.612, -0.5723, 0.05, 0.0, 0.0))
    q = [0.1, -1.2, 1.4, -1.8, -1.5, 0.3]
    assert np.abs(fk(odd, q) - _generic_fk(odd, q)).max() < 1e-15
    assert np.abs(fk(odd, q) - fk(UR10, q)).max() > 1e-3
    with pytest.raises(ValueError):
        ik_all(odd, fk(odd, q))
