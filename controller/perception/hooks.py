"""What the streaming loop (controller.dual) does about obstacles, per cycle and between runs.

Per cycle of a carry, before the trajectory is sampled at t (the cycle being commanded):
take the cloud due now (lockstep: controller.perception.feed), record the measured joints,
hand the monitor the running trajectory, run the worker's pass in the loop when there is no
worker thread (lockstep: repeatable), then act on a plan the monitor hands back:

    plan                         | the loop
    none                         | goes on
    local / global (a tail)      | runs plan.spliced(traj): the old trajectory until t_splice, the
                                 | tail after (no jump in position or velocity, motion.splice)
    blocked                      | stops along the path from t (motion.stopping): the run ends at
                                 | rest with the plan in `blocked`, the carry waits and re-plans
    (stopping already)           | ignores further plans: the run is ending
A crashed worker counts as blocked (the pipeline is blind): stop, and the carry gives up.

Between runs controller.dual asks the monitor (`assess`) whether a plan from rest is clear (a
detour, or "blocked": wait and ask again), stepping the held cell in lockstep so that the wait is
on controller time too.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from urhil.controller.motion.limits import JointLimits
from urhil.controller.motion.splice import SplicedTrajectory
from urhil.controller.motion.stopping import stop_along_path
from urhil.controller.motion.trajectory import JointTrajectory, Trajectory
from urhil.controller.perception.feed import CloudFeed
from urhil.controller.perception.monitor import ObstacleMonitor
from urhil.controller.perception.replan import Plan

Array = NDArray[np.float64]


class ObstacleError(RuntimeError):
    pass


def stop_on_path(traj: Trajectory, t: float, limits: JointLimits) -> SplicedTrajectory:
    """`traj` until t, then the fastest stop along the path of the segment running at t."""
    if isinstance(traj, SplicedTrajectory):
        s0, seg = traj.segment_at(t)
    else:
        s0, seg = 0.0, traj
    if not isinstance(seg, JointTrajectory):
        raise ObstacleError(f"cannot stop a {type(seg).__name__} along its path")
    return SplicedTrajectory.splice(traj, t, stop_along_path(seg, t - s0, limits))


class LoopHooks:
    """One run's obstacle handling (controller.dual creates one per monitored run)."""

    def __init__(self, monitor: ObstacleMonitor, feed: CloudFeed | None, limits: JointLimits, *,
                 rel: Array | None, synchronous: bool) -> None:
        self.monitor, self.feed, self.limits = monitor, feed, limits
        self.rel = rel
        self.synchronous = synchronous
        self.blocked: Plan | None = None  # the plan that stopped this run
        self.stopped_at = 0.0  # trajectory time the stop began
        self.plans: list[Plan] = []  # detours spliced in this run
        self.taken_from = len(monitor.status.taken)

    def cycle(self, t_ctrl: float, q: Array, traj: Trajectory, t: float) -> Trajectory:
        """The trajectory to sample at t (the same object unless a plan changed it)."""
        mon = self.monitor
        if self.feed is not None:
            self.feed.poll(t_ctrl)
        mon.record(t_ctrl, q)
        if self.blocked is not None:
            return traj
        plan = mon.check(traj, t, self.rel)
        if self.synchronous:
            mon.step(now=t_ctrl)
        if mon.error is not None and plan is None:
            plan = Plan("blocked", t, None, None, None, 0, 0.0, f"obstacle monitor crashed: {mon.error!r}")
        if plan is None:
            return traj
        if plan.tail is not None:
            self.plans.append(plan)
            return plan.spliced(traj)
        self.blocked, self.stopped_at = plan, t
        return stop_on_path(traj, t, self.limits)

    @property
    def taken(self) -> list[tuple[str, float, float, float, float]]:
        return self.monitor.status.taken[self.taken_from:]


__all__ = ["LoopHooks", "ObstacleError", "stop_on_path"]
