"""Splicing a new trajectory tail onto a running one without a jump in position or velocity.

A replanned tail starts at the running trajectory's state (q_s, qd_s) at the splice time t_s.
Position is continuous when the new path starts at q_s. Velocity is continuous when the new
path leaves q_s along qd_s and the new time law starts at the path velocity that reproduces
qd_s: `tangent_spline` builds the joint path as a cubic spline through the new waypoints whose
first derivative at q_s is clamped to the direction of qd_s (a not-a-knot spline would leave
along its own chord), and `retime_from` starts TOPP-RA at the projection of qd_s on that
tangent (what timing.from_state does, with a denser grid). Acceleration may step at the join (within the limits, which TOPP-RA enforces on the
new tail), as it does between any two TOPP-RA segments.

`SplicedTrajectory` is what the control loop runs afterwards: the old trajectory until t_s,
the new one after, on the old one's time axis (sample(t) of the old trajectory's t). Splicing
again appends a segment, so a second replan can splice onto the first one's tail.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline
from urhil.controller.motion.limits import PLAN_SCALE, JointLimits
from urhil.controller.motion.path import PolyPath
from urhil.controller.motion.timing import PlanningError, SdCap, grid, parameterize
from urhil.controller.motion.trajectory import JointTrajectory, State, Trajectory

Array = NDArray[np.float64]

MOVING = 1e-3  # rad/s: below this (max-norm) the arms count as at rest at the splice


def tangent_spline(waypoints: Array, direction: Array | None) -> PolyPath:
    """C2 cubic spline through (n, dof) waypoints, s = chord length, leaving the first one along
    `direction` (unit tangent dq/ds; None: not-a-knot, for a start at rest)."""
    w = np.asarray(waypoints, dtype=float)
    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))])
    if np.any(np.diff(ss) <= 1e-12):
        raise PlanningError("waypoints must be distinct")
    if direction is None or len(w) < 3:
        if direction is not None:  # two points: a straight line cannot also match the tangent
            raise PlanningError("a tangent-continuous splice needs at least three waypoints")
        return PolyPath.spline(w, ss)
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    cs = CubicSpline(ss, w, axis=0, bc_type=((1, d), "not-a-knot"))
    return PolyPath(cs.x, np.transpose(cs.c, (1, 0, 2)))


def retime_from(q_s: Array, qd_s: Array, waypoints: Array, limits: JointLimits, *, sd_max: SdCap | None = None,
                arms: Sequence[str] | None = None, grid_per_segment: int = 3,
                plan_scale: float = PLAN_SCALE) -> JointTrajectory:
    """A trajectory from state (q_s, qd_s) through `waypoints` (the first one is q_s) to rest at
    the last, continuous in position and velocity with whatever brought the arms to (q_s, qd_s)."""
    q_s, qd_s = np.asarray(q_s, dtype=float), np.asarray(qd_s, dtype=float)
    w = np.asarray(waypoints, dtype=float)
    if np.max(np.abs(w[0] - q_s)) > 1e-9:
        raise PlanningError("the new path must start at the splice state")
    moving = float(np.max(np.abs(qd_s))) > MOVING
    path = tangent_spline(w, qd_s if moving else None)
    tangent = path(path.x[0], 1)
    sd0 = float(tangent @ qd_s / (tangent @ tangent)) if moving else 0.0  # qd_s = tangent sd0 exactly
    if sd0 < 0.0:
        raise PlanningError("the new path leaves the splice state against its velocity")
    # A denser TOPP-RA grid than the carry's: the replanned waypoints are further apart (eef_step),
    # and the limits hold at the grid points only.
    return parameterize(path, limits, sd_start=sd0, sd_max=sd_max, gridpoints=grid(path, per_segment=grid_per_segment),
                        arms=arms, plan_scale=plan_scale)


class SplicedTrajectory:
    """Segments (t_start, trajectory) on one time axis; each runs from its t_start until the next
    one starts. Implements the control loop's Trajectory protocol."""

    def __init__(self, first: Trajectory, segments: Sequence[tuple[float, Trajectory]] = ()) -> None:
        self.segments: list[tuple[float, Trajectory]] = [(0.0, first), *segments]
        self._starts = [s for s, _ in self.segments]

    @classmethod
    def splice(cls, running: Trajectory, t_s: float, tail: Trajectory) -> SplicedTrajectory:
        """`running` until t_s, then `tail` (whose time 0 is t_s)."""
        if isinstance(running, SplicedTrajectory):
            keep = [(s, tr) for s, tr in running.segments if s < t_s]
            return cls(keep[0][1], [*keep[1:], (t_s, tail)])
        return cls(running, [(t_s, tail)])

    @property
    def duration(self) -> float:
        s, tr = self.segments[-1]
        return s + tr.duration

    @property
    def dof(self) -> int:
        return self.segments[0][1].dof

    @property
    def arms(self) -> tuple[str, ...]:
        return tuple(getattr(self.segments[0][1], "arms", ()))

    def segment_at(self, t: float) -> tuple[float, Trajectory]:
        return self.segments[max(bisect.bisect_right(self._starts, t) - 1, 0)]

    def sample(self, t: float) -> State:
        s, tr = self.segment_at(t)
        return tr.sample(t - s)

    def sample_many(self, ts: Array) -> State:
        ts = np.asarray(ts, dtype=float)
        out = [np.empty((len(ts), self.dof)) for _ in range(3)]
        idx = np.clip(np.searchsorted(self._starts, ts, side="right") - 1, 0, len(self.segments) - 1)
        for k, (s, tr) in enumerate(self.segments):
            m = idx == k
            if np.any(m):
                got = tr.sample_many(ts[m] - s) if hasattr(tr, "sample_many") else _sample_loop(tr, ts[m] - s)
                for o, g in zip(out, got, strict=True):
                    o[m] = g
        return out[0], out[1], out[2]


def _sample_loop(tr: Trajectory, ts: Array) -> State:
    got = [tr.sample(float(t)) for t in ts]
    return tuple(np.array([g[i] for g in got]) for i in range(3))  # type: ignore[return-value]
