"""Stopping and online target smoothing.

- stop_along_path: brake a path trajectory as hard as the limits allow while staying on its
  geometric path (piecewise constant path deceleration, checked at every step). The arms stay on
  the shared path, so a dual-arm carry stops with the TCPs' relative pose intact; recovery then
  re-times the rest with timing.from_state(q_stop, 0, traj.path.subpath(s_stop)).
- ruckig (jerk-limited online trajectory generation) is used where there is no geometric path
  to keep: ruckig_stop brings joints from any (q, qd, qdd) to rest (e.g. after a target stream
  broke off), and TargetSmoother follows a target that may jump each cycle (teleoperation, a
  servo target from outside) within velocity, acceleration and jerk limits. Ruckig synchronises
  the joints in time, not along a path: do not use it for a coordinated carry.
UR publishes no jerk limit either; DEFAULT_QDDD_MAX is a conservative parameter.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import ruckig
from numpy.typing import NDArray
from urhil.controller.motion.limits import PLAN_SCALE, JointLimits
from urhil.controller.motion.trajectory import JointTrajectory, State, TimeLaw

Array = NDArray[np.float64]

DEFAULT_QDDD_MAX = 20.0  # rad/s^3 per joint
STOP_STEPS = 400  # path-grid steps per stop (upper bound on the knots of a stop)


def stop_along_path(traj: JointTrajectory, t: float, limits: JointLimits,
                    plan_scale: float = PLAN_SCALE) -> JointTrajectory:
    """From traj's state at t, the fastest stop along traj's path (time starts at 0).

    Each step takes the strongest path deceleration u the joint accelerations allow
    (|q' u + q'' sd^2| <= qdd_max per joint) at the step's start; the step length adapts so
    that the stop takes about STOP_STEPS steps. Ends at rest at s_stop (law.s[-1]).
    """
    path, lim = traj.path, limits.scaled(plan_scale)
    s, sd = traj.path_position(t)
    s_end = float(path.x[-1])
    if sd <= 0.0 or s >= s_end:
        return JointTrajectory(path, TimeLaw(np.zeros(1), np.array([s]), np.zeros(1), np.zeros(0)), traj.arms)
    e = path.eval3(s)
    u0 = _max_decel(e[1], e[2], sd * sd, lim.qdd_max)
    h = max(sd * sd / (2.0 * max(-u0, 1e-9)) / STOP_STEPS, 1e-7)  # nominal step in s
    ts, ss, sds, us = [0.0], [s], [sd], []
    x = sd * sd
    while x > 0.0:
        e = path.eval3(s)
        u = _max_decel(e[1], e[2], x, lim.qdd_max)
        if u >= 0.0:
            u = -1e-6  # curvature term dominates: still brake, gently
        step = min(h, s_end - s)
        x_next = x + 2.0 * u * step
        if x_next <= 0.0 or step <= 0.0:  # comes to rest inside this step
            step = x / (-2.0 * u)
            x_next = 0.0
        v, v_next = np.sqrt(x), np.sqrt(x_next)
        ts.append(ts[-1] + 2.0 * step / (v + v_next))
        s += step
        ss.append(min(s, s_end))
        sds.append(v_next)
        us.append(u)
        x = x_next
        if s >= s_end:
            break
    if sds[-1] > 0.0:  # ran into the path's end still moving (numerics only): rest exactly there
        ds = ss[-1] - ss[-2]
        us[-1] = -sds[-2] ** 2 / (2.0 * ds)
        sds[-1] = 0.0
        ts[-1] = ts[-2] + 2.0 * ds / sds[-2]
    return JointTrajectory(path, TimeLaw(np.array(ts), np.array(ss), np.array(sds), np.array(us)), traj.arms)


def _max_decel(dq: Array, ddq: Array, x: float, a: Array) -> float:
    """The most negative u with |dq u + ddq x| <= a for every joint (clipped to the feasible set)."""
    lo, hi = -np.inf, np.inf
    for j in range(len(dq)):
        if abs(dq[j]) < 1e-12:
            continue
        b1 = (-a[j] - ddq[j] * x) / dq[j]
        b2 = (a[j] - ddq[j] * x) / dq[j]
        lo = max(lo, min(b1, b2))
        hi = min(hi, max(b1, b2))
    if not np.isfinite(lo):
        return -1e6
    return float(min(lo, hi)) if lo > hi else float(lo)


class RuckigTrajectory:
    """A ruckig trajectory behind the Trajectory interface (sample, duration, dof)."""

    def __init__(self, traj: ruckig.Trajectory, dof: int) -> None:
        self._traj = traj
        self._dof = dof

    @property
    def duration(self) -> float:
        return float(self._traj.duration)

    @property
    def dof(self) -> int:
        return self._dof

    def sample(self, t: float) -> State:
        p, v, a = self._traj.at_time(min(max(t, 0.0), self.duration))
        return np.array(p), np.array(v), np.array(a)


def _jerk(limits: JointLimits, qddd_max: float | Sequence[float] | None) -> list[float]:
    j = DEFAULT_QDDD_MAX if qddd_max is None else qddd_max
    return np.broadcast_to(np.asarray(j, dtype=float), (limits.dof,)).tolist()


def ruckig_stop(q: Array, qd: Array, qdd: Array, limits: JointLimits,
                qddd_max: float | Sequence[float] | None = None) -> RuckigTrajectory:
    """Jerk-limited, time-synchronised stop of all joints from (q, qd, qdd)."""
    n = limits.dof
    inp = ruckig.InputParameter(n)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position, inp.current_velocity = list(map(float, q)), list(map(float, qd))
    inp.current_acceleration = list(map(float, qdd))
    inp.target_velocity, inp.target_acceleration = [0.0] * n, [0.0] * n
    inp.max_velocity, inp.max_acceleration = limits.qd_max.tolist(), limits.qdd_max.tolist()
    inp.max_jerk = _jerk(limits, qddd_max)
    out = ruckig.Trajectory(n)
    res = ruckig.Ruckig(n).calculate(inp, out)
    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise RuntimeError(f"ruckig stop failed: {res}")
    return RuckigTrajectory(out, n)


class TargetSmoother:
    """Online: each cycle, step towards the latest target within velocity/acceleration/jerk limits."""

    def __init__(self, limits: JointLimits, dt: float, q0: Array,
                 qddd_max: float | Sequence[float] | None = None) -> None:
        n = limits.dof
        self.limits = limits
        self._otg = ruckig.Ruckig(n, dt)
        self._inp = ruckig.InputParameter(n)
        self._out = ruckig.OutputParameter(n)
        self._inp.max_velocity, self._inp.max_acceleration = limits.qd_max.tolist(), limits.qdd_max.tolist()
        self._inp.max_jerk = _jerk(limits, qddd_max)
        self.reset(q0)

    def reset(self, q: Array, qd: Array | None = None) -> None:
        n = self.limits.dof
        self._inp.current_position = list(map(float, q))
        self._inp.current_velocity = [0.0] * n if qd is None else list(map(float, qd))
        self._inp.current_acceleration = [0.0] * n
        self._inp.target_position = list(map(float, q))
        self._inp.target_velocity = [0.0] * n

    def set_target(self, q: Array) -> None:
        clipped = np.clip(np.asarray(q, dtype=float), self.limits.q_min, self.limits.q_max)
        self._inp.target_position = clipped.tolist()

    def step(self) -> State:
        """The next cycle's (q, qd, qdd)."""
        res = self._otg.update(self._inp, self._out)
        if res not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"ruckig update failed: {res}")
        self._out.pass_to_input(self._inp)
        return (np.array(self._out.new_position), np.array(self._out.new_velocity),
                np.array(self._out.new_acceleration))
