"""Geometric paths, time laws, joint moves, TOPP-RA on generic paths, ruckig stops/smoothing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.controller.motion import (
    JointLimits,
    PlanningError,
    PolyPath,
    TargetSmoother,
    check_trajectory,
    from_state,
    joint_move,
    parameterize,
    ruckig_stop,
)
from urhil.models.cell import dual_cell

LIM = JointLimits.for_cell(dual_cell("ur10"))
DT = 0.002


def _waypoints(seed: int, n: int = 8, dof: int = 12) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.uniform(-0.15, 0.15, (n, dof)), axis=0)


def test_spline_interpolates_and_differentiates() -> None:
    wp = _waypoints(1)
    p = PolyPath.spline(wp)
    assert np.abs(p(p.x) - wp).max() < 1e-12
    ss = np.linspace(p.x[0], p.x[-1], 37)
    h = 1e-6
    for s in ss[1:-1]:
        e = p.eval3(float(s))
        assert np.abs(e[0] - p(s)).max() < 1e-14
        assert np.abs(e[1] - (p(s + h) - p(s - h)) / (2 * h)).max() < 1e-6
        assert np.abs(e[2] - (p(s + h, 1) - p(s - h, 1)) / (2 * h)).max() < 1e-5
        assert np.abs(p(s, 2) - e[2]).max() < 1e-12
    line = PolyPath.linear(wp[0], wp[1])
    assert np.abs(line(0.25) - (0.75 * wp[0] + 0.25 * wp[1])).max() < 1e-15
    assert np.abs(line(0.3, 2)).max() == 0.0
    with pytest.raises(ValueError):
        PolyPath.spline(np.vstack([wp[0], wp[0], wp[1]]))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.floats(0.0, 1.0))
def test_subpath_is_the_same_curve(seed: int, frac: float) -> None:
    p = PolyPath.spline(_waypoints(seed, n=6, dof=3))
    s0 = p.x[0] + frac * (p.x[-1] - p.x[0])
    sub = p.subpath(s0)
    assert sub.x[0] == pytest.approx(s0, abs=1e-9) and sub.x[-1] == pytest.approx(p.x[-1], abs=1e-9)
    ss = np.linspace(sub.x[0], sub.x[-1], 23)
    for order in (0, 1, 2):
        assert np.abs(sub(ss, order) - p(ss, order)).max() < 1e-9


def test_joint_move_synchronised_within_limits() -> None:
    q0 = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0] * 2)
    q1 = q0 + np.array([1.0, -0.5, 0.8, 2.0, 0.1, -3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])  # left only
    traj = joint_move(q0, q1, LIM)
    ts = np.arange(0.0, traj.duration + DT, DT)
    q, qd, qdd = traj.sample_many(ts)
    assert check_trajectory(LIM, q, qd, qdd) == []
    assert np.abs(q[0] - q0).max() == 0.0 and np.abs(traj.sample(traj.duration)[0] - q1).max() < 1e-12
    assert np.all(q[:, 6:] == q0[6:])  # the right arm does not move
    # Synchronised: every moving joint covers the same fraction of its way at every instant.
    frac = (q[:, :6] - q0[:6]) / (q1[:6] - q0[:6])
    assert np.abs(frac - frac[:, :1]).max() < 1e-12
    # Time-optimal for the limiting joint (wrist 3, 3 rad, trapezoid with the 180 deg/s cap or not).
    a, v, d = LIM.qdd_max[5], LIM.qd_max[5], 3.0
    t_opt = 2 * np.sqrt(d / a) if d * a < v * v else d / v + v / a
    assert traj.duration == pytest.approx(t_opt, rel=1e-12)
    assert np.max(np.abs(qdd[:, 5])) == pytest.approx(a, rel=1e-9)


def test_joint_move_reaches_cruise_speed_on_long_moves() -> None:
    lim = JointLimits.for_cell(dual_cell("ur10"), qdd_max=6.0)
    q0 = np.zeros(12)
    q1 = np.full(12, 5.0)
    traj = joint_move(q0, q1, lim)
    _, qd, _ = traj.sample_many(np.arange(0.0, traj.duration, DT))
    assert np.max(np.abs(qd[:, 0])) == pytest.approx(lim.qd_max[0], rel=1e-12)  # base joint limits
    assert len(traj.law.u) == 3
    with pytest.raises(PlanningError):
        joint_move(q0, np.full(12, 7.0), lim)  # beyond +-2pi minus the margin
    still = joint_move(q0, q0, lim)
    assert still.duration == 0.0 and np.array_equal(still.sample(1.0)[0], q0)


def test_toppra_on_a_generic_path_within_limits() -> None:
    traj = parameterize(PolyPath.spline(_waypoints(3)), LIM)
    ts = np.arange(0.0, traj.duration + DT, DT)
    q, qd, qdd = traj.sample_many(ts)
    assert check_trajectory(LIM, q, qd, qdd) == []
    assert np.max(np.abs(qdd) / LIM.qdd_max) > 0.95  # uses the limits it has
    assert np.abs(qd[0]).max() == 0.0 and np.abs(qd[-1]).max() < 1e-9
    # Knot arrays are consistent with sample().
    for i in (0, len(traj.times) // 2, len(traj.times) - 1):
        q_i, qd_i, _ = traj.sample(float(traj.times[i]))
        assert np.abs(q_i - traj.q[i]).max() < 1e-12 and np.abs(qd_i - traj.qd[i]).max() < 1e-9


def test_a_tighter_limit_slows_the_same_path() -> None:
    path = PolyPath.spline(_waypoints(4))
    fast = parameterize(path, LIM)
    slow = parameterize(path, LIM.scaled(0.5, 0.25))
    assert slow.duration > 1.5 * fast.duration


def test_from_state_refuses_inconsistent_states() -> None:
    wp = _waypoints(5)
    traj = parameterize(PolyPath.spline(wp), LIM)
    t = 0.5 * traj.duration
    q, qd, _ = traj.sample(t)
    with pytest.raises(PlanningError):  # moving and off the path
        from_state(q + 0.01, qd, traj.remaining_path(t), LIM)
    with pytest.raises(PlanningError):  # on the path, moving across it
        from_state(q, qd + 0.05 * np.abs(qd).max() * np.roll(np.sign(qd), 1), traj.remaining_path(t), LIM)
    with pytest.raises(PlanningError):  # moving backwards
        from_state(q, -qd, traj.remaining_path(t), LIM)
    # At rest off the path: a lead-in, then the path; ends at the goal.
    back = from_state(q + 0.05, np.zeros(12), traj.remaining_path(t), LIM)
    assert np.abs(back.q_start - (q + 0.05)).max() < 1e-12
    assert np.abs(back.q_end - wp[-1]).max() < 1e-9


def test_ruckig_stop_from_motion() -> None:
    rng = np.random.default_rng(9)
    q = rng.uniform(-2, 2, 12)
    qd = rng.uniform(-1, 1, 12) * LIM.qd_max
    stop = ruckig_stop(q, qd, np.zeros(12), LIM)
    ts = np.arange(0.0, stop.duration + DT, DT)
    out = [stop.sample(float(t)) for t in ts]
    qs, qds, qdds = (np.array([o[i] for o in out]) for i in range(3))
    assert np.abs(qds[-1]).max() < 1e-9
    assert np.all(np.abs(qds) <= LIM.qd_max * (1 + 1e-9))
    assert np.all(np.abs(qdds) <= LIM.qdd_max * (1 + 1e-6))
    # Time-synchronised: every joint comes to rest at the end, not before (the slowest sets it).
    assert stop.duration >= np.max(np.abs(qd) / LIM.qdd_max)


def test_target_smoother_follows_a_jumping_target() -> None:
    q0 = np.zeros(12)
    sm = TargetSmoother(LIM, DT, q0)
    sm.set_target(np.full(12, 0.3))
    prev = q0
    states = []
    for _ in range(2000):
        s = sm.step()
        assert np.all(np.abs(s[0] - prev) <= LIM.qd_max * DT * (1 + 1e-6))
        prev = s[0]
        states.append(s)
    assert np.abs(states[-1][0] - 0.3).max() < 1e-9
    assert max(np.max(np.abs(s[2]) / LIM.qdd_max) for s in states) <= 1 + 1e-6
    sm.set_target(np.full(12, 100.0))  # beyond the limits: clipped into the band
    for _ in range(20000):
        s = sm.step()
    assert np.all(s[0] <= LIM.q_max + 1e-9)
