"""The dual-arm control loop: joint moves and coordinated Cartesian carries on one time axis.

``DualArmController`` owns the two arm backends (controller.hal), the state pair
(controller.state), the supervisor and a ``CommandGuard`` per arm (every target passes it).

Execution: streaming. The loop wakes on every arm's package (or link change). First the
supervisor looks at the newest states; a fault holds both arms at once (the healthy one
first) and ends the run. When every arm has a new state, the trajectory time of the next
control cycle is the reference arm's (left's) controller time since the start plus one cycle:
both arms get the same trajectory instant, and on a cell whose arms run in the same control
cycle they apply it in the same cycle, so the carry keeps the TCPs' relative pose. Lockstep:
the loop answers both arms' states (``ack``) after writing that cycle's commands, so the
cell advances one cycle per loop iteration and a run depends on controller timestamps only.
The loop acts on *cycle ends* there (a state, or the cell's tick when a fault held or lost
it) and commands when every arm has a new state, as in real time; plans read the cycle in
hand; recovery steps the held cell itself (controller.lockstep), so faults and recoveries
replay too.
With ``execution="forward"`` (per controller, or set before a run) the arms get the whole
trajectory and interpolate it themselves; the loop only supervises (controller.forward).

Carry with recovery: ``carry()`` plans the carry (controller.motion.carry_trajectory) from
the measured joints, runs it; after a fault the supervisor recovers the cell, the right arm is
brought back to its relative pose if the stop broke it, and the rest of the path is re-planned
from where the arms are; this repeats until the goal is reached (or ``max_recoveries``).
A protective stop of one arm mid-carry (its states still come) is not answered with a hold of
the other: that arm follows the stopped one to rest at the relative pose (``_follow_to_rest``;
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
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from urhil.controller.hal.base import ArmBackend, HalError
from urhil.controller.kinematics import CellKinematics, Tcp, inv_transform, pose_error
from urhil.controller.lockstep import Pacer
from urhil.controller.motion import (
    CartesianPathError,
    CommandGuard,
    JointLimits,
    JointTrajectory,
    LimitViolation,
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
from urhil.controller.supervisor import Confirm, Fault, Supervisor, classify

Array = NDArray[np.float64]
log = logging.getLogger(__name__)

SETTLE_CYCLES = 10  # cycles of the final target after a trajectory's end
FOLLOW_MAX_S = 1.0  # controller s a healthy arm follows a protectively stopped one to rest, at most
# The follower leads the stopped arm's target by a cycle (the command's way to the arm) and
# FOLLOW_LEAD s (its servo filter; the stopped arm runs its own stop profile, unfiltered).
# Measured on the protective stop scenarios (lockstep), max error through the stop: UR10e lead
# 2 ms 0.92 mm, 4 ms 0.54 mm, 6 ms overshoots (0.53 mm left at rest: a regrasp); UR10 (8 ms
# cycles) 4 ms 1.14 mm, 8 ms 0.87 mm, 10 ms 0.87 mm, 16 ms 1.40 mm.
FOLLOW_LEAD = 0.002
FOLLOW_SETTLE_SPEED = 0.05  # rad/s per joint: the follower's last approach once the stopped arm is at rest
FOLLOW_CONVERGED = 2e-5  # rad: the follower is at its last target (its hold would stop it short)
REL_TOL = (1e-4, 1e-3)  # m, rad: the relative pose is re-established beyond this
REL_PLAN_TOL = 2e-3  # m / rad: a measured start this close to the relative pose is planned from
EXECUTIONS = ("stream", "forward")  # one servo target per cycle | the robots interpolate (controller.forward)
OBSTACLES_FORWARD = ("obstacle replanning needs execution stream: a forwarded trajectory runs on the robots "
                     "and cannot be spliced or stopped along its path mid-run")
CLEAR_STEP = 0.1  # controller s between checks of a blocked path (one cloud at 10 Hz)
SEARCH_EVERY = 10  # checks of a blocked path per detour search (the rest: is it clear yet?)
PAUSES_PER_CYCLE = 10  # lockstep: planner pauses (configurations, candidates) per cell cycle between runs


def _toward(q: Array, goal: Array, step_max: float | Array) -> Array:
    """From q toward goal, along the straight line, no joint further than step_max."""
    gap = goal - q
    return q + gap * min(1.0, float(np.min(step_max / np.maximum(np.abs(gap), 1e-12))))


class CycleGuard(CommandGuard):
    """CommandGuard whose step check spans the cycles since the previous command: a loop that
    missed a cycle sends a target two cycles on, which the arm reaches at the same speed."""

    def command_after(self, cycles: int, q: Array, qd: Array) -> Array:
        k = max(1, cycles)
        self._step_max = self.limits.qd_max * (self.dt * k) * (1.0 + self.step_tol)
        dt, self.dt = self.dt, self.dt * k
        try:
            return self.command(q, qd)
        finally:
            self.dt = dt


class DualArmController:
    follow_stops = True  # a protective stop mid-carry: the other arm follows it to rest (_follow_to_rest)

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
        self.lockstep = lockstep
        self.tcps = tuple(tcps)
        self.names = [b.name for b in self.backends]
        self.sync = StateSync(self.names, [0.002, 0.002], lockstep=lockstep)
        self._sup_args = {"auto_unlock": auto_unlock, "confirm": confirm, "emulated": emulated,
                          "stale_after": stale_after}
        self.supervisor: Supervisor | None = None
        self.record = record
        self.commands: list[Command] = []
        self.on_cycle: Callable[[int, float], None] | None = None  # (cycle, t_traj): test hooks
        self._holding = False
        self.lockstep_start = lockstep_start  # controller time of the first run (lockstep): runs repeat bit for bit
        self._hold_seen = [0, 0]
        self.pacer: Pacer | None = None  # lockstep: steps the held cell outside the loop
        for b in self.backends:
            b.set_listener(self.sync.on_state, self.sync.on_link)  # type: ignore[call-arg]
            if lockstep:
                b.cycle_listener = self.sync.on_cycle  # type: ignore[attr-defined]

    # -- lifecycle ----------------------------------------------------------------------------------

    @property
    def period(self) -> float:
        return self.backends[0].period

    def connect(self, power_up: bool = True, timeout: float = 30.0) -> None:
        if self.clouds is not None:  # first: the feed learns the sensor's grid during the setup
            self.clouds.start()
        if self.obstacles is not None and not self.lockstep:
            self.obstacles.start()
        for b in self.backends:
            b.connect()
        periods = [b.period for b in self.backends]
        if len(set(periods)) != 1:
            raise HalError(f"arms with different control cycles {periods} cannot share one loop")
        self.sync.periods = tuple(periods)
        if self.lockstep:
            self.pacer = Pacer(self.backends, self.sync, HalError)
        self.supervisor = Supervisor(self.backends, self.sync, pacer=self.pacer,  # type: ignore[arg-type]
                                     **self._sup_args)
        self._wait(lambda: all(self.sync.latest(i) is not None for i in range(2)), 5.0, "first states")
        self._wait(lambda: all(c.ready and getattr(c, "samples", 10**9) * self.period >= 1.0
                               for c in self.sync.clocks), 10.0, "a second of clock estimates")
        if power_up:
            for b in self.backends:
                b.power_up(timeout)
        for b in self.backends:
            b.start_control()
            b.hold()
        self._wait(lambda: all((s := self.sync.latest(i)) is not None and s.runtime_state == 2 and b.control_link
                               for i, b in enumerate(self.backends)), 5.0, "robot programs running")

    def close(self) -> None:
        self._hold_clock(False)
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

    def _wait(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                raise HalError(f"{what} not within {timeout} s")
            time.sleep(0.01)

    def q(self) -> Array:
        """Both arms' measured joints (newest states)."""
        sts = [self.sync.latest(i) for i in range(2)]
        if any(s is None for s in sts):
            raise HalError("no state yet")
        return np.concatenate([s.q for s in sts])  # type: ignore[union-attr]

    # -- the loop -----------------------------------------------------------------------------------

    def run(self, traj: Trajectory, rel: Array | None = None) -> RunResult:
        """Stream ``traj`` (12 joints) to both arms under supervision (or forward it: ``execution``);
        stops at the first fault. ``rel``: a carry's relative pose (obstacles: the run is checked
        and detoured, the right TCP kept at T_left @ rel)."""
        sup = self.supervisor
        assert sup is not None, "connect() first"
        sync, bs, dt = self.sync, self.backends, self.period
        self._lockstep_hold()
        if self.execution == "forward":
            if self.obstacles is not None:
                raise HalError(OBSTACLES_FORWARD)
            from urhil.controller.forward import run_forward

            return run_forward(self, traj)  # type: ignore[arg-type]
        try:
            return self._loop(traj, sup, sync, bs, dt, rel)
        finally:
            if self.obstacles is not None:  # the run is over, however it ended: nothing left to check
                self.obstacles.idle()

    def _lockstep_hold(self) -> None:
        """Lockstep: hold the clock before reading the state a plan starts from (the cycle in hand)."""
        if self.lockstep:
            if self.lockstep_start is not None and not self._holding:
                self._hold_at(self.lockstep_start)
            self._hold_clock(True)
            if self.pacer is not None:
                self.pacer.wait_in_hand("a plan's start state")

    def _hold_at(self, t_start: float) -> None:
        """Lockstep: let the cell run until controller time t_start, then hold it there."""
        for i, b in enumerate(self.backends):
            st = self.sync.latest(i)
            if st is not None and st.t_ctrl > t_start:
                raise HalError(f"lockstep start {t_start} s already passed ({st.t_ctrl} s)")
            b.ack_until = t_start  # type: ignore[attr-defined]
        self._wait(lambda: all((s := self.sync.latest(i)) is not None and s.t_ctrl >= t_start - 1e-9
                               for i in range(2)), 600.0, "lockstep start time")
        self._holding = True
        for b in self.backends:
            b.auto_ack = False  # type: ignore[attr-defined]
            b.ack_until = float("inf")  # type: ignore[attr-defined]
        self._hold_seen = [s.seq - 1 if (s := self.sync.latest(i)) else 0 for i in range(2)]

    def _hold_clock(self, hold: bool) -> None:
        """Lockstep: hold the cell's clock (only the loop answers states) or let it run freely.
        Held between runs, so the time spent planning does not change what the arms do."""
        if not self.lockstep or hold == self._holding:
            return
        self._holding = hold
        for b in self.backends:
            b.auto_ack = not hold  # type: ignore[attr-defined]
            b.ack()  # the state in hand: answered now (release) or by the loop's next cycle (hold)
        if hold:  # answered just now: the loop starts from the next, unanswered state
            self._hold_seen = [s.seq if (s := self.sync.latest(i)) else 0 for i in range(2)]

    def _loop(self, traj: Trajectory, sup: Supervisor, sync: StateSync, bs: list[ArmBackend],  # noqa: C901 - to split (#11)
              dt: float, rel: Array | None = None) -> RunResult:
        hooks = self._obstacle_hooks(rel)
        guards = [CycleGuard(self.limits.slice(slice(6 * i, 6 * i + 6)), dt) for i in range(2)]
        q0 = self.q()
        for i, g in enumerate(guards):
            g.reset(q0[6 * i:6 * i + 6])
        res = RunResult(False)
        seen = list(self._hold_seen) if self.lockstep else [0, 0]
        updates = sync.updates
        t0: float | None = None
        t_prev = 0.0
        end = traj.duration + SETTLE_CYCLES * dt
        wait = dt if not self.lockstep else 0.05
        while True:
            updates = sync.wait(updates, wait)
            if self.lockstep:  # decide at cycle ends only, on what the robot programs' sockets hold
                if not all(b.cycles > b.acked or not b.state_link for b in bs):  # type: ignore[attr-defined]
                    continue
                for b in bs:
                    b.settle()  # type: ignore[attr-defined]
            now = sync.now()
            fault = sup.check(now)
            if fault is not None:
                if self.follow_stops and rel is not None and fault.kind == "protective_stop":
                    res.fault = self._follow_to_rest(fault, sup, sync, bs, guards, rel, seen, dt, res.t_end)
                else:
                    res.fault = sup.stop_all(fault)
                return res
            sts = [sync.latest(0), sync.latest(1)]
            # Paced by the reference (left) arm's states: a late state of the other arm (latency
            # below the stale limit, which the supervisor watches) must not hold both arms' commands
            # back, or they would stop and then jump together (30 ms of RTDE latency on the right
            # arm: a 16-cycle gap and 3.7 mm of relative error).
            if sts[0] is None or sts[1] is None or sts[0].seq <= seen[0]:
                if self.lockstep:  # the reference arm without a new state (a fault held or lost it): no command
                    for b in bs:
                        b.ack()
                continue
            c0 = time.perf_counter_ns()
            seen = [s.seq for s in sts]  # type: ignore[union-attr]
            ref = sts[0].t_ctrl  # type: ignore[union-attr]
            if t0 is None:
                if self.lockstep:  # both states unanswered: the same cycle
                    sync.align_lockstep()
                t0 = ref
                res.t_ctrl_start = ref
                t_prev = ref - dt
            # Trajectory time runs at the slower arm's speed (slider x scaling), one time axis for
            # both, so a slowed arm's servo keeps up and the relative pose holds. The rate follows
            # the reported speed at once, as the arm itself slows at once: a ramp of even 40 ms
            # let a 20 % slider open a 3.6 mm gap (1.7 mm without). k: controller cycles since
            # the last command (the guard's step bound spans them).
            k = max(1, round((ref - t_prev) / dt))
            t_prev = ref
            rate = min(max(0.0, min(s.speed for s in sts)), 1.0)  # type: ignore[union-attr]
            t = (res.t_end if res.cycles else 0.0) + k * dt * rate
            if hooks is not None:  # obstacles: map, check; a detour spliced in, or a stop along the path
                nxt = hooks.cycle(ref, np.concatenate([sts[0].q, sts[1].q]), traj, t)
                if nxt is not traj:
                    traj, end = nxt, nxt.duration + SETTLE_CYCLES * dt
            q, qd, _ = traj.sample(t)
            qd = qd * rate  # per controller second
            try:
                for i, b in enumerate(bs):
                    sl = slice(6 * i, 6 * i + 6)
                    qa = guards[i].command_after(k, q[sl], qd[sl])
                    b.write(qa)
                    if self.record:
                        self.commands.append(Command(i, t, qa, np.array(qd[sl])))
            except (LimitViolation, HalError) as e:
                f = Fault(self.names[i], "command", str(e), time.perf_counter(), 0)
                res.fault = sup.stop_all(f)
                return res
            done = t >= end
            if done:  # before the answer (lockstep: the hold acts in the next cycle, as in real time)
                for b in bs:
                    b.hold()
            res.cycles += 1
            res.t_end = t
            res.cost_ns.append(time.perf_counter_ns() - c0)
            if self.record:
                p = sync.pair(sync.common_instant() or now)
                if p is not None:
                    res.skew.append(p.t_ctrl[0] - p.t_ctrl[1])
            if self.on_cycle is not None:  # lockstep: the cell is still held (the hook acts in this cycle)
                self.on_cycle(res.cycles, t)
            if self.lockstep:
                for b in bs:
                    b.ack()
                self._hold_seen = list(seen)
            if done:
                res.completed = True
                if hooks is not None:
                    res.blocked, res.detours, res.taken = hooks.blocked, hooks.plans, hooks.taken
                    res.t_blocked = hooks.stopped_at
                    res.completed = hooks.blocked is None
                return res

    def _follow_to_rest(self, fault: Fault, sup: Supervisor, sync: StateSync, bs: list[ArmBackend],  # noqa: C901 - to split (#11)
                        guards: list[CycleGuard], rel: Array, seen: list[int], dt: float, t_last: float) -> Fault:
        """A protective stop on one arm of a carry: the arm brakes by itself (its states keep
        coming); the other follows it to rest at the relative pose instead of braking on its own
        profile, so the grasp holds. Each of the stopped arm's states gives its target (its own
        stop profile), a cycle and FOLLOW_LEAD ahead; the healthy arm is commanded to that pose
        times ``rel`` (IK, the command guard). Ends with the healthy arm held: once the stopped
        arm has been at rest and the follower at its target for SETTLE_CYCLES, on any fault of
        the healthy arm, when the stopped arm's states go stale, if the pose is out of reach, or
        after FOLLOW_MAX_S."""
        a = self.names.index(fault.arm)
        h = 1 - a
        arm_h = self.names[h]
        sl = slice(6 * h, 6 * h + 6)
        back = (lambda t: t @ rel) if a == 0 else (lambda t: t @ inv_transform(rel))
        q_prev: Array | None = None
        t_prev, step_prev, latched = 0.0, np.inf, False
        q_cmd = guards[h].last
        at_rest, reacted, t_first, n = 0, 0.0, None, 0
        updates = sync.updates
        end_reason = "at rest"
        while True:
            st = sync.latest(a)
            if st is not None and st.seq > seen[a]:
                seen[a] = st.seq
                t_first = st.t_ctrl if t_first is None else t_first
                qa = np.asarray(st.target_q, dtype=float)
                k = 1 if q_prev is None else max(1, round((st.t_ctrl - t_prev) / dt))  # cycles since the last state
                step = np.inf if q_prev is None else float(np.max(np.abs(qa - q_prev))) / k
                # A braking arm's target steps only shrink; one that grows is the safety system
                # re-latching the target where the joints are, at rest: from then on the joints.
                latched = latched or step > 1.5 * step_prev + 1e-5
                moving = step > 1e-7 and not latched
                if latched:
                    ahead = np.asarray(st.q, dtype=float)
                elif q_prev is None:  # the news: its velocity from the joints
                    ahead = qa + (dt + FOLLOW_LEAD) * np.asarray(st.qd, dtype=float)
                else:
                    ahead = qa + ((dt + FOLLOW_LEAD) / (k * dt)) * (qa - q_prev)
                q_prev, t_prev, step_prev = qa, st.t_ctrl, step
                at_rest = 0 if moving or float(np.max(np.abs(st.qd))) > 1e-3 else at_rest + 1
                seed = q_cmd if q_cmd is not None else sync.latest(h).q  # type: ignore[union-attr]
                qh = self.kin.ik(arm_h, back(self.kin.fk(fault.arm, ahead, self.tcps[a])), seed, self.tcps[h],
                                 q_min=self.limits.q_min[sl], q_max=self.limits.q_max[sl])
                if qh is None:
                    end_reason = "relative pose out of reach"
                    break
                if latched and q_cmd is not None:  # close the last gap gently
                    moving = moving or float(np.max(np.abs(qh - q_cmd))) > FOLLOW_SETTLE_SPEED * k * dt
                    qh = _toward(q_cmd, qh, FOLLOW_SETTLE_SPEED * k * dt)
                if q_cmd is not None:  # never beyond the joint speed limits: lag a little rather than stop
                    qh = _toward(q_cmd, qh, 0.95 * self.limits.qd_max[sl] * k * dt)
                qd = np.zeros(6) if q_cmd is None else (qh - q_cmd) / (k * dt)
                try:
                    qh = guards[h].command_after(k, qh, qd)
                    bs[h].write(qh)
                except (LimitViolation, HalError) as e:
                    end_reason = str(e)
                    break
                q_cmd = qh
                sth = sync.latest(h)
                if sth is not None and float(np.max(np.abs(sth.q - qh))) > FOLLOW_CONVERGED:
                    at_rest = 0  # the follower itself has not arrived yet
                n += 1
                if self.record:  # on the run's time axis, after its last trajectory instant
                    self.commands.append(Command(h, t_last + n * dt, qh, qd))
                if not reacted:
                    reacted = sync.now()
                    sup.stop_all(fault, keep=(arm_h,), reacted_at=reacted)
                if at_rest >= SETTLE_CYCLES:
                    break
                if st.t_ctrl - t_first > FOLLOW_MAX_S:
                    end_reason = f"still moving after {FOLLOW_MAX_S} s"
                    break
            if self.lockstep:
                for b in bs:
                    b.ack()
                self._hold_seen = list(seen)
            if (f := classify(bs[h], sync, h, sup.stale_after, sync.now())) is not None:
                end_reason = f"{f.kind} on {arm_h}"
                break
            if sync.age(a, sync.now()) > sup.stale_after:
                end_reason = f"{fault.arm}'s states stale"
                break
            updates = sync.wait(updates, dt if not self.lockstep else 0.05)
            if self.lockstep:
                while not all(b.cycles > b.acked or not b.state_link for b in bs):  # type: ignore[attr-defined]
                    updates = sync.wait(updates, 0.05)
                for b in bs:
                    b.settle()  # type: ignore[attr-defined]
        bs[h].hold()
        if not reacted:
            sup.stop_all(fault)
        fault.reaction = f"{arm_h} followed it to rest ({end_reason})"
        log.warning("%s followed %s's protective stop: %s", arm_h, fault.arm, end_reason)
        return fault

    # -- tasks --------------------------------------------------------------------------------------

    def joint_move(self, q_goal: Array, vel_scale: float = 1.0, acc_scale: float = 1.0) -> RunResult:
        """Both arms (12 joints) on a synchronised straight joint move from where they are."""
        self._lockstep_hold()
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
        self._hold_clock(True)  # lockstep: the supervisor steps the held cell (controller.lockstep)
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
        self._lockstep_hold()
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

    def carry(self, left_targets: Sequence[Array], *, rel: Array | None = None,  # noqa: C901 - to split (#11)
              tcp_speed: float = DEFAULT_TCP_SPEED, max_recoveries: int = 3,
              on_fault: Callable[[Fault], None] | None = None) -> CarryResult:
        """Coordinated carry: left TCP through ``left_targets`` (world), right at T_left @ rel
        (rel: from the measured start if None). Recovers and resumes after faults."""
        self._lockstep_hold()
        if rel is None:
            t_l, t_r = self.kin.fk_all(self.q(), self.tcps)
            rel = inv_transform(t_l) @ t_r
        targets = [np.asarray(t, dtype=float) for t in left_targets]
        runs: list[RunResult] = []
        faults: list[Fault] = []
        recoveries = stops = 0
        while True:
            traj, marks = self.plan_carry(targets, rel, tcp_speed)
            run_traj: Trajectory = traj
            start_plan = None
            if self.obstacles is not None:
                run_traj, why, start_plan = self._clear_start(traj)
                if why:
                    return CarryResult(False, runs, faults, recoveries, stops, why)
            r = self.run(run_traj, rel)
            r.label = "carry"
            if start_plan is not None:  # the detour planned from rest comes first
                r.detours.insert(0, start_plan)
            runs.append(r)
            if r.completed:
                return CarryResult(True, runs, faults, recoveries, stops)
            if r.fault is None and r.blocked is not None:  # stopped along the path: wait, re-plan the rest
                stops += 1
                if "crashed" in r.blocked.reason:
                    return CarryResult(False, runs, faults, recoveries, stops, r.blocked.reason)
                targets = self._targets_left(traj, r, targets, marks, run_traj is not traj)
                continue
            assert r.fault is not None
            faults.append(r.fault)
            if on_fault is not None:
                on_fault(r.fault)
            if recoveries >= max_recoveries:
                return CarryResult(False, runs, faults, recoveries, stops)
            targets = self._targets_left(traj, r, targets, marks, run_traj is not traj)
            self.recover()
            recoveries += 1
            while (rg := self.regrasp(rel)) is not None:  # a fault during the regrasp: recover, again
                rg.label = "regrasp"
                runs.append(rg)
                if rg.completed:
                    break
                assert rg.fault is not None
                faults.append(rg.fault)
                if on_fault is not None:
                    on_fault(rg.fault)
                if recoveries >= max_recoveries:
                    return CarryResult(False, runs, faults, recoveries, stops)
                self.recover()
                recoveries += 1
            t_l = self.kin.fk(self.names[0], self.q()[:6], self.tcps[0])
            if len(targets) == 1 and pose_error(t_l, targets[0])[0] < 1e-4:
                return CarryResult(True, runs, faults, recoveries, stops)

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

    def _obstacle_hooks(self, rel: Array | None):
        """Per-run obstacle handling: carries only (a joint move has no relative pose to detour with)."""
        if self.obstacles is None or rel is None:
            return None
        from urhil.controller.perception.hooks import LoopHooks

        return LoopHooks(self.obstacles, self.clouds, self.limits, rel=rel, synchronous=self.lockstep)

    def _obstacle_tick(self) -> None:
        """Between runs: the arms' joints and (lockstep) the cloud due now, into the monitor."""
        st = self.sync.latest(0)
        if st is None:
            return
        if self.clouds is not None:
            self.clouds.poll(st.t_ctrl)
        self.obstacles.record(st.t_ctrl, self.q())

    def _clear_start(self, traj: JointTrajectory) -> tuple[Trajectory, str, Any]:
        """A carry plan from rest checked against the map: (what to run, "", the detour's plan or
        None) with a detour spliced in if there is a conflict, waiting (CLEAR_STEP of controller
        time at a time, the cell stepped in lockstep) while the path is blocked; (traj, reason,
        None) after ``obstacle_wait``."""
        mon = self.obstacles
        if self.pacer is not None:  # lockstep: the search takes controller time, in bounded chunks
            pause, mon.replanner.pause = mon.replanner.pause, self._planning_pause()
            try:
                return self._clear_wait(traj)
            finally:
                mon.replanner.pause = pause
        return self._clear_wait(traj)

    def _planning_pause(self) -> Callable[[], None]:
        """Lockstep, between runs: a pause hook that steps the held cell one cycle every
        PAUSES_PER_CYCLE calls, so a long search from rest (the arms wait at rest) never holds the
        cell past the emulator's stall limit and still replays (the calls come at fixed points)."""
        n = [0]
        pacer = self.pacer

        def pause() -> None:
            n[0] += 1
            if n[0] % PAUSES_PER_CYCLE == 0:
                pacer.step("planning from rest")  # type: ignore[union-attr]

        return pause

    def _clear_wait(self, traj: JointTrajectory) -> tuple[Trajectory, str, Any]:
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
            if self.pacer is not None:
                self.pacer.advance(CLEAR_STEP, "waiting for the path to clear")
            else:
                time.sleep(CLEAR_STEP)
            waited += CLEAR_STEP


__all__ = ["DualArmController", "RunResult", "CarryResult", "Command"]
