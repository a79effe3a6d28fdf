"""The limits checker and the command guard that every joint target passes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.controller.motion import (
    DEFAULT_QDD_MAX,
    CommandGuard,
    JointLimits,
    LimitViolation,
    check,
    check_trajectory,
)
from urhil.models.cell import dual_cell
from urhil.models.params import UR10, UR10E

LIM = JointLimits.for_cell(dual_cell("ur10e"))


def test_limits_come_from_the_models() -> None:
    assert LIM.dof == 12
    margin = math.radians(1.0)
    assert np.allclose(LIM.q_max, np.tile(UR10E.q_max, 2) - margin)
    assert np.allclose(LIM.q_min, np.tile(UR10E.q_min, 2) + margin)
    assert np.array_equal(LIM.qd_max, np.tile(UR10E.qd_max, 2))
    assert np.all(LIM.qdd_max == DEFAULT_QDD_MAX)
    one = JointLimits.for_arm(UR10, qdd_max=(1, 2, 3, 4, 5, 6), pos_margin=0.0, vel_scale=0.5)
    assert np.array_equal(one.q_max, UR10.q_max) and np.array_equal(one.qd_max, np.asarray(UR10.qd_max) * 0.5)
    assert np.array_equal(one.qdd_max, [1, 2, 3, 4, 5, 6])
    with pytest.raises(ValueError):
        JointLimits(np.zeros(6), np.zeros(6), np.ones(6), np.ones(6))  # empty band
    with pytest.raises(ValueError):
        JointLimits(np.zeros(6), np.ones(6), np.ones(5), np.ones(6))


def test_check_flags_each_kind() -> None:
    q, qd, qdd = np.zeros(12), np.zeros(12), np.zeros(12)
    assert check(LIM, q, qd, qdd) == []
    q[3] = LIM.q_max[3] + 1e-6
    qd[7] = -LIM.qd_max[7] * 1.001
    qdd[11] = LIM.qdd_max[11] * 1.5
    v = check(LIM, q, qd, qdd)
    assert [(x.kind, x.joint) for x in v] == [("position", 3), ("velocity", 7), ("acceleration", 11)]
    assert v[0].limit == LIM.q_max[3] and v[1].limit == LIM.qd_max[7]
    q2 = np.zeros(12)
    q2[0] = LIM.q_min[0] - 0.1
    assert check(LIM, q2)[0].limit == LIM.q_min[0]
    q2[:] = 0.0
    q2[5] = np.nan
    assert [(x.kind, x.joint) for x in check(LIM, q2)] == [("position", 5)]  # NaN is never within limits
    assert check(LIM, np.zeros(12), np.full(12, np.inf))  # neither is inf


def test_exactly_at_the_limit_is_allowed() -> None:
    assert check(LIM, LIM.q_max.copy(), LIM.qd_max.copy(), -LIM.qdd_max) == []


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-8.0, 8.0), min_size=12, max_size=12),
       st.lists(st.floats(-4.0, 4.0), min_size=12, max_size=12))
def test_check_agrees_with_a_plain_comparison(q: list[float], qd: list[float]) -> None:
    qa, qda = np.array(q), np.array(qd)
    got = {(v.kind, v.joint) for v in check(LIM, qa, qda, tol=0.0)}
    want = {("position", j) for j in range(12) if not LIM.q_min[j] <= qa[j] <= LIM.q_max[j]}
    want |= {("velocity", j) for j in range(12) if abs(qda[j]) > LIM.qd_max[j]}
    assert got == want


def test_check_trajectory_reports_first_violation_per_joint() -> None:
    q = np.zeros((5, 12))
    qd = np.zeros((5, 12))
    qdd = np.zeros((5, 12))
    qd[2:, 4] = 10.0
    q[4, 0] = 7.0
    v = check_trajectory(LIM, q, qd, qdd)
    assert [(x.kind, x.joint, x.value) for x in v] == [("position", 0, 7.0), ("velocity", 4, 10.0)]


def test_command_guard() -> None:
    dt = 0.002
    g = CommandGuard(LIM, dt)
    q = np.zeros(12)
    assert np.array_equal(g.command(q), q)
    step = q.copy()
    step[2] = LIM.qd_max[2] * dt * 0.999
    g.command(step)
    too_far = step.copy()
    too_far[2] += LIM.qd_max[2] * dt * 1.01  # a step faster than the joint may move
    with pytest.raises(LimitViolation) as e:
        g.command(too_far)
    assert e.value.violations[0].kind == "step" and e.value.violations[0].joint == 2
    # The refused target did not become the reference: a valid step from `step` still passes.
    ok = step.copy()
    ok[2] += LIM.qd_max[2] * dt * 0.5
    g.command(ok)
    with pytest.raises(LimitViolation):
        g.command(ok, qdd=np.full(12, 100.0))
    beyond = ok.copy()
    beyond[0] = LIM.q_max[0] + 0.01
    g.reset(beyond)  # even with the reference next to it, a target beyond the band is refused
    with pytest.raises(LimitViolation):
        g.command(beyond)
    g.reset()
    far = np.full(12, 1.0)
    assert np.array_equal(g.command(far), far)  # after reset no step reference
