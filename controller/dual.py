"""The dual-arm controller: joint moves and coordinated Cartesian carries on one time axis.

``DualArmController`` owns the two arm backends (controller.hal), the state pair
(controller.state), the supervisor and the clock (controller.clock). The clock is chosen when
the controller is built, real time or lockstep (``lockstep=True``: controller.lockstep), and
everything that keeps time goes through it, so every path below is the same for both.

Execution: streaming (controller.stream). Every control cycle both arms get a target of the same
trajectory instant; on a cell whose arms run in the same control cycle they apply it in the same
cycle, so the carry keeps the TCPs' relative pose; a fault holds both arms at once (the healthy
one first) and ends the run. Plans read the cycle in hand (``clock.plan_start``: in lockstep the
cell is held from the first plan on; recovery steps the held cell itself), so faults and
recoveries replay too. With ``execution="forward"`` (per controller, or set before a run) the
arms get the whole trajectory and interpolate it themselves; the loop only supervises
(controller.forward).

Carry with recovery: ``carry()`` plans the carry (controller.motion.carry_trajectory) from
the measured joints, runs it; after a fault the supervisor recovers the cell, the right arm is
brought back to its relative pose if the stop broke it, and the rest of the path is re-planned
from where the arms are; this repeats until the goal is reached (or ``max_recoveries``).
A protective stop of one arm mid-carry (its states still come) is not answered with a hold of
the other: that arm follows the stopped one to rest at the relative pose (controller.follow;
``follow_stops``), so the grasp holds and no regrasp is needed; every other fault holds both.

Obstacles (optional, ``obstacles``: a controller.perception ObstacleMonitor, ``clouds``: its
CloudFeed): every cycle of a carry the loop hands the monitor the running trajectory and acts on
its plans (controller.perception.hooks): a detour is spliced in without a jump, "blocked" stops
the arms along the path and ends the run with ``RunResult.blocked``; the carry then waits (on
controller time) until a plan from rest is clear or has a detour, and goes on. Before each carry
run the plan from rest is checked the same way. Joint moves are not checked. Real time: the
monitor's worker thread plans; lockstep: the loop runs its pass each cycle and takes clouds at
defined cycles (controller.perception.feed), so a run replays. Not with ``execution="forward"``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import NDArray
from urhil.controller.clock import ControlClock, RealTimeClock
from urhil.controller.hal.base import ArmBackend, HalError
from urhil.controller.kinematics import CellKinematics, Tcp, inv_transform, pose_error
from urhil.controller.lockstep import LockstepArm, LockstepClock
from urhil.controller.motion import (
    CartesianPathError,
    JointLimits,
    JointTrajectory,
    PolyPath,
    dual_cartesian_path,
    joint_move,
    parameterize,
    require_fraction,
    tcp_speed_cap,
)
from urhil.controller.motion.cartesian import DEFAULT_TCP_SPEED
from urhil.controller.motion.splice import SplicedTrajectory
from urhil.controller.motion.trajectory import Trajectory
from urhil.controller.results import CarryResult, Command, RunResult
from urhil.controller.state import StateSync
from urhil.controller.stream import StreamRun
from urhil.controller.supervisor import Confirm, Fault, Supervisor

if TYPE_CHECKING:
    from urhil.controller.perception.hooks import LoopHooks

Array = NDArray[np.float64]
log = logging.getLogger(__name__)

REL_TOL = (1e-4, 1e-3)  # m, rad: the relative pose is re-established beyond this
REL_PLAN_TOL = 2e-3  # m / rad: a measured start this close to the relative pose is planned from
EXECUTIONS = ("stream", "forward")  # one servo target per cycle | the robots interpolate (controller.forward)
OBSTACLES_FORWARD = ("obstacle replanning needs execution stream: a forwarded trajectory runs on the robots "
                     "and cannot be spliced or stopped along its path mid-run")
CLEAR_STEP = 0.1  # controller s between checks of a blocked path (one cloud at 10 Hz)
SEARCH_EVERY = 10  # checks of a blocked path per detour search (the rest: is it clear yet?)


def make_clock(lockstep: bool, backends: Sequence[ArmBackend], sync: StateSync,
               start: float | None = None) -> ControlClock:
    """The controller's clock: lockstep (the backends answer the emulator's cycles) or real time."""
    if not lockstep:
        return RealTimeClock(backends, sync)
    missing = [b.name for b in backends if not isinstance(b, LockstepArm)]
    if missing:
        raise HalError(f"clock lockstep needs backends that answer the cell's cycles (own); not {missing}")
    return LockstepClock(cast(Sequence[LockstepArm], backends), sync, start)


@dataclass
class _CarryBook:
    """A carry's runs, faults and recoveries so far."""

    max_recoveries: int
    on_fault: Callable[[Fault], None] | None
    runs: list[RunResult] = field(default_factory=list)
    faults: list[Fault] = field(default_factory=list)
    recoveries: int = 0
    stops: int = 0

    def fault(self, f: Fault | None) -> bool:
        """Book a run's fault; whether a recovery is still allowed."""
        assert f is not None
        self.faults.append(f)
        if self.on_fault is not None:
            self.on_fault(f)
        return self.recoveries < self.max_recoveries

    def result(self, completed: bool, reason: str = "") -> CarryResult:
        return CarryResult(completed, self.runs, self.faults, self.recoveries, self.stops, reason)


class DualArmController:
    follow_stops = True  # a protective stop mid-carry: the other arm follows it to rest (controller.follow)

    def __init__(self, backends: Sequence[ArmBackend], kin: CellKinematics, limits: JointLimits | None = None, *,
                 lockstep: bool = False, tcps: Sequence[Tcp] = (None, None), auto_unlock: bool = False,
                 emulated: bool = False, confirm: Confirm | None = None, stale_after: float | None = None,
                 record: bool = False, lockstep_start: float | None = None, execution: str = "stream",
                 obstacles: Any = None, clouds: Any = None, obstacle_wait: float = 30.0) -> None:
        if len(backends) != 2:
            raise ValueError("the dual-arm controller takes two arms")
        if execution not in EXECUTIONS:
            raise ValueError(f"execution must be one of {EXECUTIONS}, got {execution!r}")
        if obstacles is not None and execution == "forward":
            raise ValueError(OBSTACLES_FORWARD)
        self.obstacles = obstacles  # controller.perception.monitor.ObstacleMonitor
        self.clouds = clouds  # controller.perception.feed.CloudFeed feeding it
        self.obstacle_wait = obstacle_wait  # controller s a carry waits for a blocked path to clear
        self.execution = execution  # per run: set it before the run (controller.forward for "forward")
        self.forward_tol: float | None = None  # forward: waypoint tolerance, rad (None: the default)
        self.backends = list(backends)
        self.kin = kin
        self.limits = limits if limits is not None else JointLimits.for_cell(kin.cell)
        self.tcps = tuple(tcps)
        self.names = [b.name for b in self.backends]
        self.sync = StateSync(self.names, [0.002, 0.002], lockstep=lockstep)
        # lockstep_start: controller time of the first run (lockstep): runs repeat bit for bit
        self.clock = make_clock(lockstep, self.backends, self.sync, lockstep_start)
        self.stale_after, self.auto_unlock, self.emulated, self.confirm = stale_after, auto_unlock, emulated, confirm
        self.supervisor: Supervisor | None = None
        self.record = record
        self.commands: list[Command] = []
        self.on_cycle: Callable[[int, float], None] | None = None  # (cycle, t_traj): test hooks
        for b in self.backends:
            b.set_listener(self.sync.on_state, self.sync.on_link)

    # -- lifecycle ----------------------------------------------------------------------------------

    @property
    def period(self) -> float:
        return self.backends[0].period

    @property
    def lockstep(self) -> bool:
        """The controller paces the cell (controller.lockstep), as chosen when it was built."""
        return self.clock.lockstep

    def connect(self, power_up: bool = True, timeout: float = 30.0) -> None:
        if self.clouds is not None:  # first: the feed learns the sensor's grid during the setup
            self.clouds.start()
        if self.obstacles is not None and not self.clock.lockstep:  # lockstep: the loop plans, no thread
            self.obstacles.start()
        for b in self.backends:
            b.connect()
        periods = [b.period for b in self.backends]
        if len(set(periods)) != 1:
            raise HalError(f"arms with different control cycles {periods} cannot share one loop")
        self.sync.periods = tuple(periods)
        self.supervisor = Supervisor(self.backends, self.sync, clock=self.clock, stale_after=self.stale_after,
                                     auto_unlock=self.auto_unlock, confirm=self.confirm, emulated=self.emulated)
        wait = self.clock.wait_for
        wait(lambda: all(self.sync.latest(i) is not None for i in range(2)), 5.0, "first states")
        wait(lambda: all(c.ready and getattr(c, "samples", 10**9) * self.period >= 1.0
                         for c in self.sync.clocks), 10.0, "a second of clock estimates")
        if power_up:
            for b in self.backends:
                b.power_up(timeout)
        for b in self.backends:
            b.start_control()
            b.hold()
        wait(lambda: all((s := self.sync.latest(i)) is not None and s.runtime_state == 2 and b.control_link
                         for i, b in enumerate(self.backends)), 5.0, "robot programs running")

    def close(self) -> None:
        self.clock.release()
        try:
            for b in self.backends:
                try:
                    b.stop_control()
                finally:
                    b.close()
        finally:
            if self.obstacles is not None:
                self.obstacles.stop()
            if self.clouds is not None:
                self.clouds.stop()

    def __enter__(self) -> DualArmController:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def q(self) -> Array:
        """Both arms' measured joints (newest states)."""
        sts = [self.sync.latest(i) for i in range(2)]
        if sts[0] is None or sts[1] is None:
            raise HalError("no state yet")
        return np.concatenate([sts[0].q, sts[1].q])

    # -- a run --------------------------------------------------------------------------------------

    def run(self, traj: Trajectory, rel: Array | None = None) -> RunResult:
        """Stream ``traj`` (12 joints) to both arms under supervision (or forward it: ``execution``);
        stops at the first fault. ``rel``: a carry's relative pose (obstacles: the run is checked
        and detoured, the right TCP kept at T_left @ rel)."""
        assert self.supervisor is not None, "connect() first"
        self.clock.plan_start()
        if self.execution == "forward":
            if self.obstacles is not None:
                raise HalError(OBSTACLES_FORWARD)
            from urhil.controller.forward import run_forward

            return run_forward(self, traj)
        try:
            return StreamRun(self, traj, rel, self._obstacle_hooks(rel)).run()
        finally:
            if self.obstacles is not None:  # the run is over, however it ended: nothing left to check
                self.obstacles.idle()

    # -- tasks --------------------------------------------------------------------------------------

    def joint_move(self, q_goal: Array, vel_scale: float = 1.0, acc_scale: float = 1.0) -> RunResult:
        """Both arms (12 joints) on a synchronised straight joint move from where they are."""
        self.clock.plan_start()
        traj = joint_move(self.q(), q_goal, self.limits, vel_scale, acc_scale, arms=self.names)
        return self.run(traj)

    def move_to(self, q_goal: Array, vel_scale: float = 1.0, acc_scale: float = 1.0,
                max_recoveries: int = 3) -> list[RunResult]:
        """Joint move that recovers from faults and re-plans from where the arms are."""
        runs = []
        for _ in range(max_recoveries + 1):
            runs.append(self.joint_move(q_goal, vel_scale, acc_scale))
            if runs[-1].completed:
                return runs
            self.recover()
        raise HalError(f"joint move not completed after {max_recoveries} recoveries: {runs[-1].fault}")

    def recover(self, timeout: float = 60.0) -> None:
        assert self.supervisor is not None
        self.clock.hold()  # lockstep: the supervisor steps the held cell (controller.lockstep)
        self.supervisor.recover(timeout)

    def regrasp(self, rel: Array) -> RunResult | None:
        """Bring the right TCP back to T_left @ rel (right arm only) if a stop broke the pose."""
        q = self.q()
        t_l, t_r = self.kin.fk_all(q, self.tcps)
        want = t_l @ rel
        dp, dr = pose_error(t_r, want)
        if dp <= REL_TOL[0] and dr <= REL_TOL[1]:
            return None
        qr = self.kin.ik(self.names[1], want, q[6:], self.tcps[1], q_min=self.limits.q_min[6:],
                         q_max=self.limits.q_max[6:])
        if qr is None:
            raise HalError("right arm cannot reach the relative pose again")
        goal = np.concatenate([q[:6], qr])
        return self.joint_move(goal, 0.3, 0.3)

    def plan_carry(self, targets: Sequence[Array], rel: Array,
                   tcp_speed: float = DEFAULT_TCP_SPEED) -> tuple[JointTrajectory, list[int]]:
        """Carry trajectory from the measured joints; also the waypoint index of every target."""
        self.clock.plan_start()
        cp = require_fraction(dual_cartesian_path(self.kin, self.q(), targets, rel=rel, tcps=self.tcps,
                                                  limits=self.limits, rel_tol=REL_PLAN_TOL))
        if len(cp.waypoints) < 2:
            raise CartesianPathError("Cartesian path has no length")
        path = PolyPath.spline(cp.waypoints)
        cap = tcp_speed_cap(self.kin, tcp_speed, self.tcps) if tcp_speed > 0 else None
        traj = parameterize(path, self.limits, sd_max=cap, arms=self.names)
        marks, k = [], 0
        for j, pose in enumerate(cp.poses):
            if k < len(targets) and np.allclose(pose, targets[k], atol=1e-12):
                marks.append(j)
                k += 1
        return traj, marks

    def carry(self, left_targets: Sequence[Array], *, rel: Array | None = None,
              tcp_speed: float = DEFAULT_TCP_SPEED, max_recoveries: int = 3,
              on_fault: Callable[[Fault], None] | None = None) -> CarryResult:
        """Coordinated carry: left TCP through ``left_targets`` (world), right at T_left @ rel
        (rel: from the measured start if None). Recovers and resumes after faults: each pass plans
        the targets left from where the arms are, checks the plan from rest (obstacles), runs it;
        a stop for an obstacle re-plans the rest, a fault recovers (and regrasps) first."""
        self.clock.plan_start()
        rel = self._measured_rel() if rel is None else rel
        targets = [np.asarray(t, dtype=float) for t in left_targets]
        book = _CarryBook(max_recoveries, on_fault)
        while True:
            traj, marks = self.plan_carry(targets, rel, tcp_speed)
            run_traj, why, start_plan = self._checked_start(traj)
            if why:
                return book.result(False, why)
            r = self._carry_run(run_traj, rel, start_plan)
            book.runs.append(r)
            if r.completed:
                return book.result(True)
            if r.fault is None and r.blocked is not None:  # stopped along the path: wait, re-plan the rest
                book.stops += 1
                if "crashed" in r.blocked.reason:
                    return book.result(False, r.blocked.reason)
                targets = self._targets_left(traj, r, targets, marks, run_traj is not traj)
                continue
            if not book.fault(r.fault):
                return book.result(False)
            targets = self._targets_left(traj, r, targets, marks, run_traj is not traj)
            if not self._recover_regrasp(rel, book):
                return book.result(False)
            if self._at_goal(targets):
                return book.result(True)

    def _measured_rel(self) -> Array:
        """The relative pose the arms hold now: T_left^-1 @ T_right."""
        t_l, t_r = self.kin.fk_all(self.q(), self.tcps)
        return inv_transform(t_l) @ t_r

    def _carry_run(self, traj: Trajectory, rel: Array, start_plan: Any) -> RunResult:
        r = self.run(traj, rel)
        r.label = "carry"
        if start_plan is not None:  # the detour planned from rest comes first
            r.detours.insert(0, start_plan)
        return r

    def _recover_regrasp(self, rel: Array, book: _CarryBook) -> bool:
        """Recover after a fault, then bring the right arm back to the relative pose (recovering
        again after a fault during the regrasp); False once the recoveries are used up."""
        self.recover()
        book.recoveries += 1
        while (rg := self.regrasp(rel)) is not None:
            rg.label = "regrasp"
            book.runs.append(rg)
            if rg.completed:
                break
            if not book.fault(rg.fault):
                return False
            self.recover()
            book.recoveries += 1
        return True

    def _at_goal(self, targets: list[Array]) -> bool:
        """Only the last target left and the left TCP there (the fault came at the very end)."""
        t_l = self.kin.fk(self.names[0], self.q()[:6], self.tcps[0])
        return len(targets) == 1 and pose_error(t_l, targets[0])[0] < 1e-4

    @staticmethod
    def _targets_left(traj: JointTrajectory, r: RunResult, targets: list[Array], marks: list[int],
                      detoured_from_start: bool = False) -> list[Array]:
        """The targets whose waypoint the run had not passed yet. The run is judged on the planned
        carry up to where it left that plan: its first detour (whose targets are displaced), or
        the start of a stop along the path (the plan went on at speed, the arms did not); what
        lay after that is still to do."""
        t = 0.0 if detoured_from_start else r.t_end
        if r.detours:
            t = min(t, min(p.t_splice for p in r.detours))
        if r.blocked is not None:
            t = min(t, r.t_blocked)
        j = int(np.searchsorted(traj.path.x, traj.path_position(t)[0], side="right")) - 1
        return [x for x, m in zip(targets, marks, strict=False) if m > j] or targets[-1:]

    # -- obstacles ------------------------------------------------------------------------------------

    def _obstacle_hooks(self, rel: Array | None) -> LoopHooks | None:
        """Per-run obstacle handling: carries only (a joint move has no relative pose to detour with)."""
        if self.obstacles is None or rel is None:
            return None
        from urhil.controller.perception.hooks import LoopHooks

        return LoopHooks(self.obstacles, self.clouds, self.limits, rel=rel, synchronous=self.clock.lockstep)

    def _obstacle_tick(self) -> None:
        """Between runs: the arms' joints and (lockstep) the cloud due now, into the monitor."""
        st = self.sync.latest(0)
        if st is None:
            return
        if self.clouds is not None:
            self.clouds.poll(st.t_ctrl)
        self.obstacles.record(st.t_ctrl, self.q())

    def _checked_start(self, traj: JointTrajectory) -> tuple[Trajectory, str, Any]:
        """A carry plan from rest checked against the map (``_clear_start``); unchecked without obstacles."""
        if self.obstacles is None:
            return traj, "", None
        with self.clock.planning(self.obstacles.replanner):  # lockstep: the search steps the held cell
            return self._clear_start(traj)

    def _clear_start(self, traj: JointTrajectory) -> tuple[Trajectory, str, Any]:
        """(what to run, "", the detour's plan or None) with a detour spliced in if there is a
        conflict, waiting (CLEAR_STEP of controller time at a time) while the path is blocked;
        (traj, reason, None) after ``obstacle_wait``."""
        mon = self.obstacles
        waited = 0.0
        k = 0
        while True:
            self._obstacle_tick()
            st = self.sync.latest(0)
            search = k % SEARCH_EVERY == 0  # a detour search about once a second; the cheap check between
            checked, plan = mon.assess(traj, None, 0.0, now=st.t_ctrl if st is not None else None, search=search)
            k += 1
            if not checked or plan is None:
                return traj, "", None  # no map yet (nothing seen), or clear
            if plan.tail is not None:
                return SplicedTrajectory.splice(traj, plan.t_splice, plan.tail), "", plan
            if waited >= self.obstacle_wait:
                return traj, f"obstacle: path blocked for {waited:.1f} s ({plan.reason})", None
            self.clock.advance(CLEAR_STEP, "waiting for the path to clear")
            waited += CLEAR_STEP


__all__ = ["DualArmController", "RunResult", "CarryResult", "Command", "make_clock"]
