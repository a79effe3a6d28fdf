"""Local and global replanning of a carry's tail around a box, spliced onto the running carry."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from urhil.controller.kinematics import CellKinematics, inv_transform, pose_error
from urhil.controller.motion import JointLimits, JointTrajectory, carry_trajectory, check_trajectory
from urhil.controller.motion.splice import SplicedTrajectory
from urhil.controller.perception.distance import DistanceQuery
from urhil.controller.perception.geometry import ArmGeometry, HeldObject
from urhil.controller.perception.occupancy import MapSnapshot, OccupancyMap
from urhil.controller.perception.replan import SAFETY, Plan, Replanner
from urhil.controller.perception.synthetic import Box
from urhil.controller.tasks import standard_carry
from urhil.models.cell import dual_cell

from tests.perception.scene import box_surface, capsule_box_brute

DT = 0.002
T_SPLICE = 0.2  # s into the carry: the arms are moving
BOX = Box((-0.055, -0.155, 0.0), (0.055, -0.055, 0.315))  # on the plate, under the held object's path
SHELF = Box((-0.15, -0.155, 0.75), (0.15, -0.055, 0.85))  # hanging over the path: lifting cannot help
HELD = HeldObject(0.03)


@dataclass
class Scene:
    kin: CellKinematics
    limits: JointLimits
    traj: JointTrajectory
    rel: np.ndarray
    geo: ArmGeometry
    planner: Replanner

    def snap(self, *boxes: Box) -> MapSnapshot:
        return OccupancyMap().insert(np.concatenate([box_surface(b) for b in boxes]), 0.0)


@pytest.fixture(scope="module")
def scene() -> Scene:
    kin = CellKinematics(dual_cell("ur10"))
    limits = JointLimits.for_cell(kin.cell)
    task = standard_carry(kin, 0.7)  # the left TCP 0.7 m along +y, right at the fixed relative pose
    traj, _ = carry_trajectory(kin, task.q_start, [task.goal], limits)
    geo = ArmGeometry(kin, HELD)
    return Scene(kin, limits, traj, task.rel, geo, Replanner(kin, limits, DistanceQuery(geo)))


@pytest.fixture(scope="module")
def local(scene: Scene) -> Plan:
    plan = scene.planner.local(scene.snap(BOX), scene.traj, T_SPLICE, scene.rel)
    assert plan is not None and plan.kind == "local", plan
    return plan


@pytest.fixture(scope="module")
def global_(scene: Scene) -> Plan:
    plan = scene.planner.full(scene.snap(SHELF), scene.traj, 0.1, scene.rel)
    assert plan is not None and plan.kind == "global", plan
    return plan


def box_distance(scene: Scene, q: np.ndarray, box: Box) -> float:
    return float(capsule_box_brute(scene.geo.place(q), scene.geo.radii, np.asarray(box.lo)[None],
                                   np.asarray(box.hi)[None]).min())


def assert_continuous_splice(scene: Scene, old: JointTrajectory, plan: Plan) -> SplicedTrajectory:
    sp = plan.spliced(old)
    ts_ = plan.t_splice
    q0, qd0, _ = old.sample(ts_)
    q1, qd1, _ = plan.tail.sample(0.0)
    assert np.max(np.abs(q1 - q0)) < 1e-9  # the same state at the join
    assert np.max(np.abs(qd1 - qd0)) < 1e-6
    # Sampled at the control cycle around the join: steps in q and qd no larger than the limits allow.
    k = np.arange(-20, 21)
    ts = ts_ + k * DT + 0.37 * DT  # not aligned with the join
    q, qd, qdd = sp.sample_many(ts)
    assert np.all(np.abs(np.diff(q, axis=0)) <= scene.limits.qd_max * DT * 1.001)
    assert np.all(np.abs(np.diff(qd, axis=0)) <= scene.limits.qdd_max * DT * 1.001)
    # The whole spliced trajectory within the joint limits, at every cycle.
    ts = np.arange(0.0, sp.duration + DT, DT)
    assert check_trajectory(scene.limits, *sp.sample_many(ts)) == []
    return sp


def test_clear_path_needs_no_plan(scene: Scene) -> None:
    far = Box((-0.7, 0.45, 0.9), (-0.6, 0.55, 1.0))
    assert scene.planner.local(scene.snap(far), scene.traj, T_SPLICE, scene.rel) is None
    assert scene.planner.full(scene.snap(far), scene.traj, T_SPLICE, scene.rel) is None


def test_the_original_carry_passes_too_close_to_the_box(scene: Scene) -> None:
    ts = np.arange(T_SPLICE, scene.traj.duration, 0.02)
    q = scene.traj.sample_many(ts)[0]
    assert min(box_distance(scene, x, BOX) for x in q) < SAFETY - 0.03


def test_local_splice_is_continuous_and_within_limits(scene: Scene, local: Plan) -> None:
    assert local.t_splice == T_SPLICE and local.detour is not None and local.detour.direction[2] == 1.0
    assert_continuous_splice(scene, scene.traj, local)


def test_local_detour_keeps_the_relative_pose_the_distance_and_the_goal(scene: Scene, local: Plan) -> None:
    sp = local.spliced(scene.traj)
    ts = np.arange(T_SPLICE, sp.duration + DT, 5 * DT)
    q = sp.sample_many(ts)[0]
    worst_dp = worst_dr = 0.0
    lifted = 0.0
    for x in q:
        tl, tr = scene.kin.fk_all(x)
        dp, dr = pose_error(inv_transform(tl) @ tr, scene.rel)
        worst_dp, worst_dr = max(worst_dp, dp), max(worst_dr, dr)
        lifted = max(lifted, tl[2, 3] - scene.kin.fk_all(scene.traj.q_start)[0][2, 3])
    assert worst_dp < 1e-5 and worst_dr < 1e-5  # between IK waypoints 1 cm apart: spline error only
    assert lifted > 0.05  # it went over the box
    assert min(box_distance(scene, x, BOX) for x in q) >= SAFETY  # against the true box, not the voxels
    assert np.max(np.abs(sp.sample(sp.duration)[0] - scene.traj.q_end)) < 1e-6  # same goal


def test_global_search_finds_a_way_under_a_shelf_where_lifting_fails(scene: Scene, global_: Plan) -> None:
    snap = scene.snap(SHELF)
    assert scene.planner.local(snap, scene.traj, 0.1, scene.rel).kind == "blocked"
    assert global_.detour is not None and global_.detour.direction[2] < 0  # it went down
    assert global_.candidates > 20
    sp = assert_continuous_splice(scene, scene.traj, global_)
    q = sp.sample_many(np.arange(0.1, sp.duration, 5 * DT))[0]
    assert min(box_distance(scene, x, SHELF) for x in q) >= SAFETY


def test_conflict_at_the_splice_is_blocked(scene: Scene) -> None:
    q = scene.traj.sample(T_SPLICE)[0]
    tl = scene.kin.fk_all(q)[0]
    near = Box.around(tl[:3, 3] + [0.2, 0.0, -0.12], (0.03, 0.03, 0.03))  # just under the held object now
    plan = scene.planner.local(scene.snap(near), scene.traj, T_SPLICE, scene.rel)
    assert plan is not None and plan.kind == "blocked" and plan.tail is None
    assert plan.reason == "conflict at the splice"


def test_second_replan_splices_onto_the_first(scene: Scene, local: Plan) -> None:
    sp = local.spliced(scene.traj)
    # The box pushed on, further along the path and higher, seen after the first splice: the replan
    # runs on the spliced trajectory.
    late = Box((-0.055, -0.105, 0.0), (0.055, -0.005, 0.4))
    plan = scene.planner.local(scene.snap(late), sp, T_SPLICE + 0.3, scene.rel)
    assert plan is not None and plan.kind == "local", plan
    sp2 = assert_continuous_splice(scene, sp, plan)
    assert len(sp2.segments) == 3
    q = sp2.sample_many(np.arange(T_SPLICE + 0.3, sp2.duration, 5 * DT))[0]
    assert min(box_distance(scene, x, late) for x in q) >= SAFETY
