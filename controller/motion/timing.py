"""Time parameterisation: one time law s(t) for all joints of the cell.

Why TOPP-RA (toppra) and not hand-written timing: the dual-arm carry is one geometric path q(s)
in 12 joints. TOPP-RA finds the fastest s(t) along exactly that path subject to every joint's
velocity and acceleration limit at once (a small LP per grid point, solved by reachability
analysis), so the slowest joint of either arm sets the pace and no joint leaves the shared path.
Because time only re-times s, whatever holds along the path (the relative pose of the two TCPs)
holds at every instant. Per-joint or per-arm timing (independent trapezoids, or an online
generator such as ruckig for each arm) would let the arms drift apart along the path.
A Cartesian TCP speed cap enters as one more bound on sd (PathVelocityConstraint).

A straight joint-space move has constant q', q'' = 0, so its time-optimal law is a trapezoid
in s: joint_move computes it in closed form (exact, no solver).

Recovery: from_state re-times the remaining path from the arms' current (q, qd) (on the path,
moving along it); controller.motion.stopping brings them to rest along the path first.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import toppra.algorithm as ta
import toppra.constraint as tc
from numpy.typing import NDArray
from urhil.controller.motion.limits import PLAN_SCALE, JointLimits
from urhil.controller.motion.path import PolyPath
from urhil.controller.motion.trajectory import JointTrajectory, TimeLaw

Array = NDArray[np.float64]
SdCap = Callable[[PolyPath, Array], Array]  # (path, grid s) -> max path velocity per grid point

MIN_GRID = 100  # grid points at least
GRID_PER_SEGMENT = 2  # grid points per path segment (spline piece)


class PlanningError(RuntimeError):
    """No trajectory: infeasible start state, off the path, or a failed parameterisation."""


class PathVelocityConstraint(tc.LinearConstraint):
    """sd <= sd_max(s): e.g. a Cartesian speed cap (v_max / |dp/ds|)."""

    def __init__(self, sd_max: SdCap, dof: int) -> None:
        super().__init__()
        self.sd_max = sd_max
        self.dof = dof

    def compute_constraint_params(self, path: PolyPath, gridpoints: Array, *args: object, **kwargs: object) -> tuple:
        cap = np.asarray(self.sd_max(path, np.asarray(gridpoints)), dtype=float)
        xb = np.zeros((len(gridpoints), 2))
        xb[:, 1] = np.where(np.isfinite(cap), cap * cap, 1e12)
        return None, None, None, None, None, None, xb


def grid(path: PolyPath, per_segment: int = GRID_PER_SEGMENT, min_points: int = MIN_GRID) -> Array:
    """Breakpoints of the path, each segment split into equal parts, at least min_points."""
    m = len(path.x) - 1
    k = max(per_segment, math.ceil((min_points - 1) / m))
    frac = np.arange(k) / k
    g = (path.x[:-1, None] + np.diff(path.x)[:, None] * frac[None]).ravel()
    return np.concatenate([g, path.x[-1:]])


def parameterize(path: PolyPath, limits: JointLimits, *, sd_start: float = 0.0, sd_end: float = 0.0,
                 sd_max: SdCap | None = None, plan_scale: float = PLAN_SCALE,
                 gridpoints: Array | None = None, arms: Sequence[str] | None = None,
                 sd_start_tol: float = 1e-2) -> JointTrajectory:
    """Time-optimal trajectory along `path` within limits.scaled(plan_scale) (TOPP-RA).

    sd_max (e.g. cartesian.tcp_speed_cap) is scaled by plan_scale too.
    """
    if path.dof != limits.dof:
        raise ValueError(f"path has {path.dof} joints, limits {limits.dof}")
    lim = limits.scaled(plan_scale)
    cons: list[tc.Constraint] = [
        tc.JointVelocityConstraint(np.stack([-lim.qd_max, lim.qd_max], axis=1)),
        tc.JointAccelerationConstraint(np.stack([-lim.qdd_max, lim.qdd_max], axis=1),
                                       discretization_scheme=tc.DiscretizationType.Interpolation),
    ]
    if sd_max is not None:
        cap = sd_max
        cons.append(PathVelocityConstraint(lambda p, ss: cap(p, ss) * plan_scale, path.dof))
    gp = grid(path) if gridpoints is None else np.asarray(gridpoints, dtype=float)
    algo = ta.TOPPRA(cons, path, gridpoints=gp, solver_wrapper="seidel", parametrizer="ParametrizeConstAccel")
    _, sd, _, k = algo.compute_parameterization(sd_start, sd_end, return_data=True)
    if sd is None and k is not None and np.all(np.isfinite(k[0])) and sd_start > 0.0:
        # A start state planned at the very edge (replanning mid-cruise) may sit a hair above the
        # controllable set: start at its edge instead (a relative velocity change <= sd_start_tol).
        edge = float(np.sqrt(max(k[0, 1], 0.0)))
        if sd_start <= edge * (1.0 + sd_start_tol):
            _, sd, _ = algo.compute_parameterization(min(sd_start, edge * (1.0 - 1e-9)), sd_end)
    if sd is None or not np.all(np.isfinite(sd)):
        code = algo.problem_data.return_code
        raise PlanningError(f"TOPP-RA found no parameterisation ({code}); start path velocity {sd_start:.4g}")
    return JointTrajectory(path, TimeLaw.from_velocities(gp, sd), arms)


def joint_move(q_start: Sequence[float] | Array, q_goal: Sequence[float] | Array, limits: JointLimits,
               vel_scale: float = 1.0, acc_scale: float = 1.0, arms: Sequence[str] | None = None) -> JointTrajectory:
    """Synchronised straight joint-space move from rest to rest: all joints start and arrive
    together; the time-optimal trapezoid in s for the most constrained joint (closed form).
    For a move of one arm of the dual cell pass the other arm's current q in both ends.
    """
    a, b = np.asarray(q_start, dtype=float), np.asarray(q_goal, dtype=float)
    for q in (a, b):
        if np.any(q < limits.q_min) or np.any(q > limits.q_max):
            raise PlanningError(f"joint move end point outside the position limits: {q}")
    path = PolyPath.linear(a, b)
    d = np.abs(b - a)
    if not np.any(d > 0.0):
        return JointTrajectory(path, TimeLaw(np.zeros(1), np.zeros(1), np.zeros(1), np.zeros(0)), arms)
    moving = d > 0.0
    v = float(np.min(limits.qd_max[moving] * vel_scale / d[moving]))  # sd limit
    acc = float(np.min(limits.qdd_max[moving] * acc_scale / d[moving]))  # sdd limit
    s_acc = v * v / (2.0 * acc)
    if 2.0 * s_acc >= 1.0:  # triangle: never reaches v
        v = math.sqrt(acc)
        t1 = v / acc
        law = TimeLaw(np.array([0.0, t1, 2 * t1]), np.array([0.0, 0.5, 1.0]), np.array([0.0, v, 0.0]),
                      np.array([acc, -acc]))
    else:
        t1 = v / acc
        t2 = t1 + (1.0 - 2.0 * s_acc) / v
        law = TimeLaw(np.array([0.0, t1, t2, t2 + t1]), np.array([0.0, s_acc, 1.0 - s_acc, 1.0]),
                      np.array([0.0, v, v, 0.0]), np.array([acc, 0.0, -acc]))
    return JointTrajectory(path, law, arms)


def from_state(q_now: Array, qd_now: Array, remaining: PolyPath | Array, limits: JointLimits, *,
               sd_max: SdCap | None = None, join_tol: float = 1e-3, vel_tol: float = 1e-3,
               plan_scale: float = PLAN_SCALE, arms: Sequence[str] | None = None) -> JointTrajectory:
    """Replan the rest of a motion from where the arms are.

    remaining: the exact remaining path (JointTrajectory.remaining_path) or its waypoints.
    - q_now on the path start (within join_tol, max-norm rad): the path is kept; qd_now must be
      along its tangent (within vel_tol rad/s), and its projection is the start path velocity.
    - q_now off the path, arms at rest: a joint-space lead-in to the path's first waypoint is
      added. For a dual-arm carry that lead-in does not keep the TCPs' relative pose: stop along
      the path (stopping.stop_along_path) or re-plan the Cartesian path from FK(q_now) instead.
    """
    q_now, qd_now = np.asarray(q_now, dtype=float), np.asarray(qd_now, dtype=float)
    moving = float(np.max(np.abs(qd_now))) > vel_tol
    if isinstance(remaining, PolyPath):
        path = remaining
        if np.max(np.abs(path(path.x[0]) - q_now)) > join_tol:
            if moving:
                raise PlanningError("arms are moving and off the path: stop first")
            wp = np.vstack([q_now, path.knot_points()])
            path = PolyPath.spline(_dedupe(wp))
    else:
        wp = np.asarray(remaining, dtype=float)
        if np.max(np.abs(wp[0] - q_now)) > join_tol:
            if moving:
                raise PlanningError("arms are moving and off the path: stop first")
            wp = np.vstack([q_now, wp])
        else:
            wp = np.vstack([q_now, wp[1:]])
        path = PolyPath.spline(_dedupe(wp))
    sd0 = 0.0
    if moving:
        tangent = path(path.x[0], 1)
        sd0 = float(tangent @ qd_now / (tangent @ tangent))
        if sd0 < 0.0 or np.max(np.abs(tangent * sd0 - qd_now)) > vel_tol:
            raise PlanningError("arm velocity is not along the remaining path: stop first")
    return parameterize(path, limits, sd_start=sd0, sd_max=sd_max, plan_scale=plan_scale, arms=arms)


def _dedupe(wp: Array, eps: float = 1e-9) -> Array:
    keep = np.concatenate([[True], np.linalg.norm(np.diff(wp, axis=0), axis=1) > eps])
    out = wp[keep]
    if len(out) < 2:
        raise PlanningError("remaining path has no length")
    return out
