"""Time-parameterised joint trajectories on one time axis for all joints of the cell.

JointTrajectory = a geometric path q(s) (PolyPath) + a time law s(t). The time law is piecewise
constant path acceleration (what TOPP-RA computes, and exactly a trapezoid for joint moves):
on [t_i, t_(i+1)]: s = s_i + sd_i tau + u_i tau^2 / 2. Then

    q = q(s),  qd = q'(s) sd,  qdd = q''(s) sd^2 + q'(s) u

q and qd are continuous (the path is C2 and sd continuous); qdd may step at the knots.
sample(t) costs a few microseconds, so it can run in the 2 ms / 8 ms control cycle.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from urhil.controller.motion.path import PolyPath

Array = NDArray[np.float64]
State = tuple[Array, Array, Array]  # q, qd, qdd

DUAL_ARMS: tuple[str, ...] = ("left", "right")


class Trajectory(Protocol):
    """What the control loop needs of any trajectory (path-based or ruckig)."""

    @property
    def duration(self) -> float: ...

    @property
    def dof(self) -> int: ...

    def sample(self, t: float) -> State: ...


@dataclass(frozen=True, eq=False)
class TimeLaw:
    """Knots of s(t): t, s, sd (n+1,) and the constant path acceleration u (n,) per segment."""

    t: Array
    s: Array
    sd: Array
    u: Array

    @classmethod
    def from_velocities(cls, ss: Array, sd: Array, t0: float = 0.0) -> TimeLaw:
        """From path velocities at grid points (TOPP-RA's output), constant u in between."""
        ss, sd = np.asarray(ss, dtype=float), np.maximum(np.asarray(sd, dtype=float), 0.0)
        ds = np.diff(ss)
        vsum = sd[:-1] + sd[1:]
        if np.any(vsum <= 0.0):
            raise ValueError("path velocity zero on both ends of a segment: the time law never gets there")
        dt = 2.0 * ds / vsum
        x = sd * sd
        u = (x[1:] - x[:-1]) / (2.0 * ds)
        return cls(np.concatenate([[t0], t0 + np.cumsum(dt)]), ss, sd, u)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def at(self, t: float, t_list: Sequence[float] | None = None) -> tuple[float, float, float]:
        """(s, sd, u) at time t (clamped to the law's span)."""
        tl = self.t.tolist() if t_list is None else t_list
        n = len(tl) - 1
        if n == 0:
            return float(self.s[0]), 0.0, 0.0
        if t < tl[0]:
            return float(self.s[0]), float(self.sd[0]), 0.0
        if t >= tl[-1]:
            return float(self.s[-1]), float(self.sd[-1]), float(self.u[-1]) if t == tl[-1] else 0.0
        i = bisect.bisect_right(tl, t) - 1
        tau = t - tl[i]
        u = float(self.u[i])
        s = float(self.s[i]) + float(self.sd[i]) * tau + 0.5 * u * tau * tau
        s = min(max(s, float(self.s[i])), float(self.s[i + 1]))
        return s, max(float(self.sd[i]) + u * tau, 0.0), u


class JointTrajectory:
    """q(s(t)) for `dof` joints; for the dual cell joints 0..5 are the left arm, 6..11 the right."""

    def __init__(self, path: PolyPath, law: TimeLaw, arms: Sequence[str] | None = None) -> None:
        self.path = path
        self.law = law
        if arms is None:
            arms = DUAL_ARMS if path.dof == 12 else tuple(f"arm{i}" for i in range(path.dof // 6))
        self.arms = tuple(arms)
        self._t_list = law.t.tolist()
        self._t0 = self._t_list[0]

    # --- the control-cycle interface ----------------------------------------------------------

    @property
    def duration(self) -> float:
        return self.law.duration

    @property
    def dof(self) -> int:
        return self.path.dof

    def sample(self, t: float) -> State:
        """(q, qd, qdd) at t seconds from the start (clamped: at rest at both ends)."""
        s, sd, u = self.law.at(t + self._t0, self._t_list)
        e = self.path.eval3(s)
        return e[0], e[1] * sd, e[2] * (sd * sd) + e[1] * u

    def sample_many(self, ts: Array) -> State:
        """sample() over an array of times, vectorised: arrays (n, dof)."""
        law = self.law
        t = np.asarray(ts, dtype=float) + self._t0
        if len(law.u) == 0:
            q = np.broadcast_to(self.path(float(law.s[0])), (len(t), self.dof)).copy()
            return q, np.zeros_like(q), np.zeros_like(q)
        i = np.clip(np.searchsorted(law.t, t, side="right") - 1, 0, len(law.u) - 1)
        inside = (t >= law.t[0]) & (t <= law.t[-1])
        tau = np.clip(t - law.t[i], 0.0, law.t[i + 1] - law.t[i])
        us = law.u[i]
        s = np.clip(law.s[i] + law.sd[i] * tau + 0.5 * us * tau * tau, law.s[i], law.s[i + 1])
        sd = np.maximum(law.sd[i] + us * tau, 0.0)
        u = np.where(inside, us, 0.0)  # at rest (or coasting) outside the span
        d1 = self.path(s, 1)
        return self.path(s), d1 * sd[:, None], self.path(s, 2) * (sd * sd)[:, None] + d1 * u[:, None]

    # --- knots --------------------------------------------------------------------------------

    @property
    def times(self) -> Array:
        return self.law.t - self._t0

    @property
    def q(self) -> Array:
        return self.path(self.law.s)

    @property
    def qd(self) -> Array:
        return self.path(self.law.s, 1) * self.law.sd[:, None]

    @property
    def qdd(self) -> Array:
        u = np.concatenate([self.law.u, self.law.u[-1:]]) if len(self.law.u) else np.zeros(len(self.law.s))
        return self.path(self.law.s, 2) * (self.law.sd**2)[:, None] + self.path(self.law.s, 1) * u[:, None]

    @property
    def q_start(self) -> Array:
        return self.path(float(self.law.s[0]))

    @property
    def q_end(self) -> Array:
        return self.path(float(self.law.s[-1]))

    # --- views and replanning helpers ---------------------------------------------------------

    def split(self, arm: str | int) -> JointTrajectory:
        """One arm's six joints on the same time axis."""
        i = self.arms.index(arm) if isinstance(arm, str) else arm
        return JointTrajectory(self.path.columns(slice(6 * i, 6 * i + 6)), self.law, (self.arms[i],))

    def path_position(self, t: float) -> tuple[float, float]:
        """(s, sd) at t: where along the geometric path the trajectory is, and how fast."""
        s, sd, _ = self.law.at(t + self._t0, self._t_list)
        return s, sd

    def remaining_path(self, t: float) -> PolyPath:
        """The geometric path still to go from time t (exact: no re-interpolation)."""
        return self.path.subpath(self.path_position(t)[0])

    def remaining_waypoints(self, t: float) -> Array:
        """The waypoints still to go from time t, q(s(t)) first."""
        return self.path.knot_points(self.path_position(t)[0])
