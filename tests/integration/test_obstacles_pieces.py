"""The obstacle pipeline's pieces between the monitor and the control loop (issue #7): the cloud
feed over a real loopback socket (lockstep: the due cloud at a defined cycle, however late it
arrives), the stop along the path a blocked plan switches to, the loop hooks, assess() from
rest, the arms' self-clearance the replanner checks, the cell file's obstacles section and the
refusal of trajectory forwarding with obstacles."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from urhil.controller.config import ConfigError, build_controller, from_dict
from urhil.controller.dual import DualArmController, RunResult
from urhil.controller.hal import HalError
from urhil.controller.kinematics import CellKinematics, inv_transform, pose_error
from urhil.controller.motion import JointLimits, carry_trajectory
from urhil.controller.motion.splice import SplicedTrajectory
from urhil.controller.perception.feed import CloudFeed
from urhil.controller.perception.geometry import ArmGeometry, HeldObject, segment_segment_distance
from urhil.controller.perception.hooks import LoopHooks, stop_on_path
from urhil.controller.perception.monitor import MonitorConfig, ObstacleMonitor
from urhil.controller.perception.replan import Plan
from urhil.controller.perception.synthetic import Box
from urhil.controller.tasks import standard_carry
from urhil.emulator.protocols.pointcloud import encode_cloud
from urhil.models.cell import dual_cell

from tests.perception.scene import box_surface

HELD = HeldObject(0.03)
BOX = Box((-0.055, -0.155, 0.0), (0.055, -0.055, 0.315))  # under the 0.7 m carry's path
WALL = Box((-0.07, -0.17, 0.1), (0.07, -0.03, 0.75))  # no lift of at most 0.4 m passes it
GRID_NS = 96_000_000  # a 10 Hz sensor on a CB3 cell: every 12 cycles of 8 ms


class Carry:
    def __init__(self) -> None:
        self.kin = CellKinematics(dual_cell("ur10"))
        self.limits = JointLimits.for_cell(self.kin.cell)
        task = standard_carry(self.kin, 0.7)
        self.rel = task.rel
        self.traj, self.marks = carry_trajectory(self.kin, task.q_start, [task.goal], self.limits)
        self.goal = task.goal

    def monitor(self) -> ObstacleMonitor:
        return ObstacleMonitor(self.kin.cell, self.limits, config=MonitorConfig(held=HELD))


@pytest.fixture(scope="module")
def carry() -> Carry:
    return Carry()


# -- the cloud feed -------------------------------------------------------------------------------

class SlowSensor:
    """A loopback cloud server: frame k (t_end = k GRID_NS) goes out only when the test releases it."""

    def __init__(self) -> None:
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.port = self.srv.getsockname()[1]
        self.release = threading.Semaphore(0)
        self.sent = 0
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        conn, _ = self.srv.accept()
        with conn:
            for k in range(1, 40):
                if not self.release.acquire(timeout=20):
                    return
                pts = np.array([[0.0, 0.0, 0.1 + 0.001 * k]])  # the frame's number, readable in the map
                conn.sendall(encode_cloud(k, k * GRID_NS - GRID_NS, k * GRID_NS, (0, 0, 2), (1, 0, 0, 0), 4, 4,
                                          pts, rolling=True))
                self.sent = k

    def close(self) -> None:
        self.srv.close()


class Recorder:
    def __init__(self) -> None:
        self.got: list[tuple[float, float]] = []

    def update(self, points: np.ndarray, t: float) -> None:
        self.got.append((t, float(points[0, 2])))


def test_lockstep_feed_takes_the_due_cloud_at_its_cycle_however_late_it_arrives() -> None:
    sensor, rec = SlowSensor(), Recorder()
    feed = CloudFeed(rec, "127.0.0.1", sensor.port, lockstep=True, latency=0.02)  # type: ignore[arg-type]
    feed.start()
    try:
        sensor.release.release(2)  # clouds 1 and 2: the grid is known
        end = time.monotonic() + 10
        while len(feed._recent) < 2 and time.monotonic() < end:
            time.sleep(0.01)
        taken = [feed.poll(2 * GRID_NS * 1e-9 + 0.02)]  # cloud 2 is due exactly now
        assert taken[0] is not None and taken[0].seq == 2
        # Cloud 3 is due at its t_end + latency; it is released 0.3 s after the loop asks for it.
        assert feed.poll(3 * GRID_NS * 1e-9 + 0.012) is None  # not due yet: nothing, no wait
        threading.Timer(0.3, sensor.release.release).start()
        t0 = time.monotonic()
        c = feed.poll(3 * GRID_NS * 1e-9 + 0.028)
        assert c is not None and c.seq == 3 and time.monotonic() - t0 >= 0.25  # it waited for it
        assert feed.poll(3 * GRID_NS * 1e-9 + 0.036) is None  # taken once
        # Two clouds arrive before the loop asks: the newest due one is taken, the other skipped.
        sensor.release.release(2)
        c = feed.poll(5 * GRID_NS * 1e-9 + 0.02)
        assert c is not None and c.seq == 5
        assert [round(t, 3) for t, _ in rec.got] == [0.144, 0.24, 0.432]  # exposure middles
        assert [round(z, 3) for _, z in rec.got] == [0.102, 0.103, 0.105]
        assert feed.late == 0
    finally:
        feed.stop()
        sensor.close()


def test_lockstep_feed_gives_up_on_a_cloud_that_never_comes() -> None:
    sensor, rec = SlowSensor(), Recorder()
    feed = CloudFeed(rec, "127.0.0.1", sensor.port, lockstep=True, wait_s=0.3)  # type: ignore[arg-type]
    feed.start()
    try:
        sensor.release.release(2)
        end = time.monotonic() + 10
        while len(feed._recent) < 2 and time.monotonic() < end:
            time.sleep(0.01)
        t0 = time.monotonic()
        c = feed.poll(4 * GRID_NS * 1e-9 + 0.05)  # clouds 3 and 4 are due; neither comes
        assert c is not None and c.seq == 2 and feed.late == 1 and time.monotonic() - t0 < 5
    finally:
        feed.stop()
        sensor.close()


def test_real_time_feed_hands_every_cloud_on_as_it_arrives() -> None:
    sensor, rec = SlowSensor(), Recorder()
    feed = CloudFeed(rec, "127.0.0.1", sensor.port, lockstep=False)  # type: ignore[arg-type]
    feed.start()
    try:
        sensor.release.release(3)
        end = time.monotonic() + 10
        while len(rec.got) < 3 and time.monotonic() < end:
            time.sleep(0.01)
        assert [round(z, 3) for _, z in rec.got] == [0.101, 0.102, 0.103]
        assert feed.poll(100.0) is None  # the loop has nothing to do
    finally:
        feed.stop()
        sensor.close()


# -- stop along the path, hooks ---------------------------------------------------------------------

def _assert_stop(carry: Carry, traj, t: float, dt: float = 0.008) -> None:
    q0, qd0, _ = traj.sample(t - 1e-9)
    q1, qd1, _ = traj.sample(t)
    assert np.max(np.abs(q1 - q0)) < 1e-6 and np.max(np.abs(qd1 - qd0)) < 1e-4  # no jump
    ts = np.arange(t, traj.duration + 0.1, dt)
    q = np.array([traj.sample(x)[0] for x in ts])
    qd = np.array([traj.sample(x)[1] for x in ts])
    assert np.max(np.abs(qd[-1])) < 1e-9 and traj.duration - t < 1.0  # at rest, soon
    assert np.all(np.abs(np.diff(qd, axis=0)) <= carry.limits.qdd_max * dt * 1.01)  # braking within limits
    for x in q[::5]:  # on the carry's path: the relative pose holds while it brakes
        tl, tr = carry.kin.fk_all(x)
        dp, dr = pose_error(inv_transform(tl) @ tr, carry.rel)
        assert dp < 1e-4 and dr < 1e-4


def test_stop_on_path_of_a_carry_and_of_a_spliced_one(carry: Carry) -> None:
    _assert_stop(carry, stop_on_path(carry.traj, 1.0, carry.limits), 1.0)
    # A spliced trajectory: the stop brakes along the segment running then (here: the tail).
    mon = carry.monitor()
    mon.update(box_surface(BOX), 0.0)
    mon.record(0.0, carry.traj.sample(0.3)[0])
    ok, plan = mon.assess(carry.traj, carry.rel, 0.3)
    assert ok and plan is not None and plan.kind == "local", plan
    spliced = plan.spliced(carry.traj)
    stopped = stop_on_path(spliced, 1.5, carry.limits)
    assert isinstance(stopped, SplicedTrajectory) and len(stopped.segments) == 3
    _assert_stop(carry, stopped, 1.5)


def test_assess_from_rest(carry: Carry) -> None:
    mon = carry.monitor()
    assert mon.assess(carry.traj, carry.rel) == (False, None)  # no map yet
    mon.record(60.0, carry.traj.sample(0.0)[0])
    mon.update(np.array([[0.7, 0.5, 1.0]]), 60.0)  # a point far from every path
    assert mon.assess(carry.traj, carry.rel, now=60.0) == (True, None)  # clear
    mon.update(box_surface(WALL), 60.1)
    ok, plan = mon.assess(carry.traj, carry.rel, now=60.1, search=False)
    assert ok and plan is not None and plan.kind == "blocked" and "not searched" in plan.reason
    ok, plan = mon.assess(carry.traj, carry.rel, now=60.2)
    assert ok and plan is not None and plan.kind == "blocked", plan  # searched: no detour passes a wall
    assert mon.check(carry.traj, 0.0) is None  # assess's answers are not handed out again


def test_hooks_splice_a_detour_then_stop_for_a_wall(carry: Carry) -> None:
    """A synchronous loop with the hooks: the box is detoured around (one splice, the loop's
    trajectory continuous), then a wall appears and the arms stop along the path."""
    mon = carry.monitor()
    hooks = LoopHooks(mon, None, carry.limits, rel=carry.rel, synchronous=True)
    traj, dt, t = carry.traj, 0.008, 0.0
    q_prev = qd_prev = None
    while t < traj.duration + 0.08:
        t_ctrl = 60.0 + t
        if abs(t - 0.2) < 1e-9 or abs(t - 1.6) < 1e-9:  # the sensor: the box, later the wall too
            mon.update(box_surface(BOX) if t < 1 else np.concatenate([box_surface(BOX), box_surface(WALL)]), t_ctrl)
        traj = hooks.cycle(t_ctrl, carry.traj.sample(min(t, 0.1))[0], traj, t)
        q, qd, _ = traj.sample(t)
        if q_prev is not None:
            assert np.max(np.abs(q - q_prev)) <= np.max(carry.limits.qd_max) * dt * 1.01
            assert np.max(np.abs(qd - qd_prev)) <= np.max(carry.limits.qdd_max) * dt * 1.01
        q_prev, qd_prev = q, qd
        t = round(t + dt, 9)
    assert [p.kind for p in hooks.plans] == ["local"]
    assert hooks.blocked is not None and hooks.stopped_at > hooks.plans[0].t_splice
    assert np.max(np.abs(traj.sample(traj.duration)[1])) < 1e-9  # at rest
    assert hooks.taken and hooks.taken[0][0] == "local"


def test_a_crashed_worker_stops_the_arms(carry: Carry) -> None:
    mon = carry.monitor()
    mon.error = RuntimeError("boom")
    hooks = LoopHooks(mon, None, carry.limits, rel=carry.rel, synchronous=False)
    traj = hooks.cycle(60.5, carry.traj.sample(0.5)[0], carry.traj, 0.5)
    assert hooks.blocked is not None and "crashed" in hooks.blocked.reason
    _assert_stop(carry, traj, 0.5)


def test_targets_left_after_a_detour_and_after_a_stop(carry: Carry) -> None:
    """carry()'s recovery bookkeeping on a spliced run (SplicedTrajectory has no path position):
    judged on the planned carry up to where the run left it."""
    mid = carry.goal.copy()
    mid[1, 3] -= 0.35
    task = standard_carry(carry.kin, 0.7)
    targets = [mid, carry.goal]
    traj, cp = carry_trajectory(carry.kin, task.q_start, targets, carry.limits)
    marks = [next(j for j, p in enumerate(cp.poses) if np.allclose(p, x, atol=1e-12)) for x in targets]
    late = RunResult(False, t_end=traj.duration * 0.9)
    assert len(DualArmController._targets_left(traj, late, targets, marks)) == 1
    plan = Plan("local", traj.duration * 0.3, None, None, None, 0, 0.0)
    late.detours = [plan]  # detoured before the middle target: both still to do
    assert len(DualArmController._targets_left(traj, late, targets, marks)) == 2
    stop = RunResult(False, t_end=traj.duration * 0.9, blocked=plan, t_blocked=traj.duration * 0.2)
    assert len(DualArmController._targets_left(traj, stop, targets, marks)) == 2
    assert len(DualArmController._targets_left(traj, RunResult(False, t_end=traj.duration * 0.9), targets,
                                               marks, detoured_from_start=True)) == 2


# -- self-clearance ---------------------------------------------------------------------------------

def test_segment_distance_against_sampling() -> None:
    rng = np.random.default_rng(3)
    s1, s2 = rng.normal(size=(200, 2, 3)), rng.normal(size=(200, 2, 3))
    s2[:20] = s1[:20] + 0.3 * rng.normal(size=(20, 1, 3))  # near-parallel pairs
    s2[20:30, 1] = s2[20:30, 0]  # points
    exact = segment_segment_distance(s1, s2)
    u = np.linspace(0.0, 1.0, 801)
    for k in range(len(s1)):
        a = s1[k, 0] + np.outer(u, s1[k, 1] - s1[k, 0])
        b = s2[k, 0] + np.outer(u[::4], s2[k, 1] - s2[k, 0])
        brute = np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1)).min()
        assert exact[k] <= brute + 1e-9 and brute - exact[k] < 5e-3


def test_self_clearance_sees_a_wrist_folded_into_the_upper_arm(carry: Carry) -> None:
    geo = ArmGeometry(carry.kin)
    labels = [(geo.labels[i], geo.labels[j]) for i, j in geo.self_pairs]
    assert ("left_shoulder_link_c0", "left_upper_arm_link_c1") not in labels  # parent and child
    assert ("left_base", "left_upper_arm_link_c1") not in labels  # excluded in the physics
    assert ("left_upper_arm_link_c1", "left_wrist_2_link_c6") in labels
    assert ("left_wrist_3_link_c7", "right_wrist_3_link_c7") in labels
    q = carry.traj.sample(0.0)[0]
    folded = q.copy()
    folded[2] = -3.0  # the left elbow nearly closed: the wrist comes back onto the upper arm
    assert geo.self_clearance(geo.place(q)) > 0.005 and geo.self_clearance(geo.place(folded)) < -0.05
    # The physics (MuJoCo, the emulator's world) agrees: contact there, none at the carry's start.
    from urhil.emulator.physics.world import CellPhysics

    world = CellPhysics(carry.kin.cell)
    for x, touching in ((q, False), (folded, True)):
        world.set_q("left", x[:6])
        world.set_q("right", x[6:])
        pairs = {frozenset((c.body1, c.body2)) for c in world.contacts() if c.arms == ("left",)}
        assert (frozenset(("left_upper_arm_link", "left_wrist_2_link")) in pairs) is touching, pairs


# -- configuration ----------------------------------------------------------------------------------

ARMS = [{"host": "127.0.0.2"}, {"host": "127.0.0.3"}]


def test_cell_file_obstacles_section() -> None:
    cfg = from_dict({"arms": ARMS, "obstacles": {"safety": 0.1, "resolution": 0.04, "held_radius": 0,
                                                 "region": {"lo": [-1, -1, 0], "hi": [1, 1, 1.2]}}})
    ob = cfg.obstacles
    assert ob is not None and (ob.host, ob.port) == ("127.0.0.2", 30010) and ob.safety == 0.1
    c = build_controller(cfg)
    assert c.obstacles.cfg.replan.safety == 0.1 and c.obstacles.cfg.resolution == 0.04
    assert c.obstacles.cfg.held is None and c.obstacles.cfg.region.lo == (-1.0, -1.0, 0.0)
    assert c.clouds.client.address == ("127.0.0.2", 30010) and not c.clouds.lockstep
    assert from_dict({"arms": ARMS}).obstacles is None
    for bad, words in (({"safety": 0}, "safety"), ({"cloud": "127.0.0.2"}, "HOST:PORT"), ({"foo": 1}, "unknown"),
                       ({"region": {"lo": [1, 1, 1]}}, "lo < hi"), ({"global": "yes"}, "true or false"),
                       ({"held_radius": -1}, "held_radius")):
        with pytest.raises(ConfigError, match=words):
            from_dict({"arms": ARMS, "obstacles": bad})
    with pytest.raises(ConfigError, match="execution: stream"):
        from_dict({"arms": ARMS, "obstacles": {}, "execution": "forward"})


def test_obstacles_with_trajectory_forwarding_are_refused(carry: Carry) -> None:
    cfg = from_dict({"arms": ARMS, "obstacles": {}})
    c = build_controller(cfg)
    with pytest.raises(ValueError, match="execution stream"):
        DualArmController(c.backends, c.kin, execution="forward", obstacles=c.obstacles)
    c.execution = "forward"  # set before a run, as forward mode allows: refused at the run
    c.supervisor = object()  # type: ignore[assignment] - the run is refused before it is used
    with pytest.raises(HalError, match="execution stream"):
        c.run(carry.traj, carry.rel)
