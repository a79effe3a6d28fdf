"""The obstacle monitor: self-filter at the cloud's time, a control loop that replans around a
box (synchronous and with the worker thread), and a worker that never blocks the loop."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np
import pytest
from urhil.controller.kinematics import CellKinematics, inv_transform, pose_error
from urhil.controller.motion import JointLimits, JointTrajectory, carry_trajectory, check_trajectory
from urhil.controller.motion.trajectory import Trajectory
from urhil.controller.perception.geometry import ArmGeometry, HeldObject
from urhil.controller.perception.monitor import MonitorConfig, ObstacleMonitor
from urhil.controller.perception.replan import SAFETY, Plan
from urhil.controller.perception.synthetic import Box, capsule_points
from urhil.controller.tasks import standard_carry
from urhil.models.cell import dual_cell

from tests.perception.scene import box_surface, capsule_box_brute

DT = 0.008  # CB3 control cycle
T0 = 60.0  # controller time at the carry's start
BOX = Box((-0.055, -0.155, 0.0), (0.055, -0.055, 0.315))
HELD = HeldObject(0.03)


@dataclass
class Carry:
    kin: CellKinematics
    limits: JointLimits
    traj: JointTrajectory
    rel: np.ndarray
    geo: ArmGeometry


@pytest.fixture(scope="module")
def carry() -> Carry:
    kin = CellKinematics(dual_cell("ur10"))
    limits = JointLimits.for_cell(kin.cell)
    task = standard_carry(kin, 0.7)
    traj, _ = carry_trajectory(kin, task.q_start, [task.goal], limits)
    return Carry(kin, limits, traj, task.rel, ArmGeometry(kin, HELD))


def monitor(carry: Carry, **kw: object) -> ObstacleMonitor:
    return ObstacleMonitor(carry.kin.cell, carry.limits, config=MonitorConfig(held=HELD, **kw))  # type: ignore[arg-type]


def cloud(carry: Carry, q: np.ndarray, box: Box | None) -> np.ndarray:
    """What a sensor would see: the arms (and the held object) at q, and the box."""
    arms = capsule_points(carry.geo.place(q), carry.geo.radii, 300)
    return arms if box is None else np.concatenate([arms, box_surface(box)])


@dataclass
class Run:
    q: list[np.ndarray] = field(default_factory=list)
    qd: list[np.ndarray] = field(default_factory=list)
    plans: list[Plan] = field(default_factory=list)
    final: Trajectory | None = None


def control_loop(carry: Carry, mon: ObstacleMonitor, box_from: float, *, threaded: bool,
                 wall_per_cycle: float = 0.0) -> Run:
    """The streaming loop the monitor is designed for: per cycle record the commanded joints,
    check (and take a plan at the cycle boundary), sample; a cloud every 0.1 s (the box in it
    from `box_from` s on). Synchronous: the worker's pass runs right after each cloud. Threaded:
    each cycle sleeps `wall_per_cycle` until the first plan is in, then the loop runs flat out."""
    run = Run()
    traj: Trajectory = carry.traj
    t, next_cloud = 0.0, 0.0
    while t <= traj.duration + 5 * DT:
        plan = mon.check(traj, t, carry.rel)
        if plan is not None:
            assert plan.kind != "blocked", plan
            run.plans.append(plan)
            traj = plan.spliced(traj)
        q, qd, _ = traj.sample(t)
        mon.record(T0 + t, q)
        run.q.append(q)
        run.qd.append(qd)
        if t >= next_cloud - 1e-9:
            mon.update(cloud(carry, q, BOX if t >= box_from - 1e-9 else None), T0 + t)
            next_cloud += 0.1
            if not threaded:
                mon.step(force=True)
        if wall_per_cycle and not run.plans:
            time.sleep(wall_per_cycle)
        t += DT
    run.final = traj
    return run


def assert_safe_continuous_run(carry: Carry, run: Run) -> None:
    q, qd = np.array(run.q), np.array(run.qd)
    lim = carry.limits
    assert np.all(np.abs(np.diff(q, axis=0)) <= lim.qd_max * DT * 1.001)  # no jump in position...
    assert np.all(np.abs(np.diff(qd, axis=0)) <= lim.qdd_max * DT * 1.001)  # ...nor in velocity
    assert check_trajectory(lim, q, qd, np.zeros_like(q)) == []
    lo, hi = np.asarray(BOX.lo)[None], np.asarray(BOX.hi)[None]
    d = [capsule_box_brute(carry.geo.place(x), carry.geo.radii, lo, hi).min() for x in q[::3]]
    assert min(d) >= SAFETY  # the true box, every third commanded cycle
    for x in q[::25]:
        tl, tr = carry.kin.fk_all(x)
        dp, dr = pose_error(inv_transform(tl) @ tr, carry.rel)
        assert dp < 1e-5 and dr < 1e-5
    assert np.max(np.abs(q[-1] - carry.traj.q_end)) < 1e-6  # the carry's goal, reached


def test_self_filter_uses_the_joints_at_the_clouds_time(carry: Carry) -> None:
    mon = monitor(carry)
    for t in np.arange(0.0, 1.0, DT):
        mon.record(T0 + t, carry.traj.sample(t)[0])
    q_then = carry.traj.sample(0.5)[0]
    pts = cloud(carry, q_then, BOX)
    mon.update(pts, T0 + 0.5)
    mon.step(force=True)
    box_only = len(mon.status.map.centres)
    assert mon.status.map.stats.self_voxels > 100 and mon.status.stale_q == 0
    mon.update(pts, T0 + 0.9)  # the same cloud stamped when the arms were elsewhere
    mon.step(force=True)
    assert len(mon.status.map.centres) > box_only + 20
    mon.update(pts, T0 + 5.0)  # after the history: the newest joints are used, and it is counted
    mon.step(force=True)
    assert mon.status.stale_q == 1
    mon.record(T0 - 1.0, q_then)  # controller time went backwards (a restart): a new history
    assert np.array_equal(mon.q_at(T0 + 0.9), q_then)


def test_synchronous_loop_replans_around_a_box_that_appears(carry: Carry) -> None:
    mon = monitor(carry)
    run = control_loop(carry, mon, box_from=0.1, threaded=False)
    assert run.plans and run.plans[0].kind == "local"
    assert mon.status.plans["blocked"] == 0 and mon.status.late == 0
    assert_safe_continuous_run(carry, run)
    assert run.final.duration > carry.traj.duration  # the detour is longer


def test_worker_thread_replans_around_the_box(carry: Carry) -> None:
    # The test's clock: 2.5 cycles of wall time per cycle until the plan is in (a worker slowed
    # down 2.5x by a loaded host still makes the 0.15 s lead), then as fast as the loop goes.
    with monitor(carry) as mon:
        run = control_loop(carry, mon, box_from=0.0, threaded=True, wall_per_cycle=2.5 * DT)
    assert mon.error is None
    assert run.plans and mon.status.checks >= 1
    assert_safe_continuous_run(carry, run)


def test_a_slow_replan_does_not_stall_the_loop(carry: Carry) -> None:
    mon = monitor(carry)
    entered, release = threading.Event(), threading.Event()
    real = mon.replanner.local

    def slow(*a: object, **kw: object) -> Plan | None:
        entered.set()
        release.wait(30.0)  # held until the caller loop below is done
        return real(*a, **kw)  # type: ignore[arg-type]

    mon.replanner.local = slow  # type: ignore[method-assign]
    with mon:
        mon.record(T0, carry.traj.sample(0.0)[0])
        mon.update(cloud(carry, carry.traj.sample(0.0)[0], BOX), T0)
        assert mon.check(carry.traj, 0.0, carry.rel) is None
        assert entered.wait(30.0)  # the worker is inside the replan now, and stays there
        for k in range(200):  # a caller loop: every call returns at once while the replan runs
            mon.record(T0 + k * DT, carry.traj.sample(k * DT)[0])
            mon.update(cloud(carry, carry.traj.sample(k * DT)[0], BOX), T0 + k * DT)
            assert mon.check(carry.traj, 0.0, carry.rel) is None
        assert not release.is_set() and entered.is_set()  # 200 cycles went by during one replan
        release.set()
        end = time.monotonic() + 30.0
        plan = None
        while plan is None and time.monotonic() < end:
            plan = mon.check(carry.traj, 0.0, carry.rel)
            time.sleep(0.01)
    assert plan is not None and plan.kind == "local" and plan.t_splice > 0.0


def test_stale_and_late_plans_are_dropped(carry: Carry) -> None:
    mon = monitor(carry)
    mon.update(box_surface(BOX), T0)
    assert mon.check(carry.traj, 0.0, carry.rel) is None
    plan = mon.step(force=True)
    assert plan is not None and plan.kind == "local"
    other = carry_trajectory(carry.kin, carry.traj.q_start, [carry.kin.fk_all(carry.traj.q_end)[0]], carry.limits)[0]
    assert mon.check(other, 0.0) is None  # planned for another trajectory: dropped
    mon.check(carry.traj, 0.0, carry.rel)
    plan = mon.step(force=True)
    assert plan is not None
    t_late = plan.t_splice + DT
    assert mon.check(carry.traj, t_late, carry.rel) is None  # the loop is past the splice: late
    assert mon.status.late == 1
    plan = mon.step(force=True)  # planned from t_late, the newest job
    assert plan is not None and plan.t_splice == pytest.approx(t_late + 2 * MonitorConfig().lead)  # further ahead
