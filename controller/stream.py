"""One streamed run: a servo target per arm per control cycle, both arms on one time axis.

Theory of operation
-------------------
The run is paced by the controller's clock (controller.clock: real time or lockstep, chosen when
the controller is built; the loop has one path for both). One cycle:

1. *Wait* for the next cycle (``clock.next_cycle``): real time, any arm's new state or a link
   change; lockstep, every linked arm's cycle end in hand (a state, or the cell's tick when a
   fault held or lost it), the robot programs' sockets settled.
2. *Supervisor*: ``check`` on each arm's newest state. A fault ends the run: both arms held
   (the healthy one first), or, a protective stop during a carry (``follow_stops``), the healthy
   arm follows the stopped one to rest at the relative pose (controller.follow).
3. *Read the pair*: paced by the reference (left) arm's states; without a new one there is no
   command this cycle (``clock.skip_cycle``). A late state of the other arm (latency below the
   stale limit, which the supervisor watches) must not hold both arms' commands back, or they
   would stop and then jump together (30 ms of RTDE latency on the right arm: a 16-cycle gap
   and 3.7 mm of relative error).
4. *Motion*: the trajectory time of this cycle is the last one plus the controller cycles since
   the last command (k, from the reference arm's controller time) times the slower arm's speed
   (slider x scaling), one time axis for both, so a slowed arm's servo keeps up and the relative
   pose holds. The rate follows the reported speed at once, as the arm itself slows at once: a
   ramp of even 40 ms let a 20 % slider open a 3.6 mm gap (1.7 mm without). Obstacles
   (controller.perception.hooks) may splice a detour in or stop along the path first.
5. *Limits*: every target passes its arm's CycleGuard (position band, and the step velocity
   over the k cycles); a refused target is a ``command`` fault, both arms held.
6. *Write both* arms; past the trajectory's end plus SETTLE_CYCLES both are held (before the
   cycle is answered: in lockstep the hold acts in the next cycle, as in real time).
7. *Log*: cycles, the loop's cost, the pair's skew when recording, the ``on_cycle`` hook (in
   lockstep the cell is still held: the hook acts in this cycle); then ``clock.end_cycle`` lets
   the cell run the cycle (lockstep: answers it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray
from urhil.controller.follow import FollowController, Follower
from urhil.controller.hal.base import ArmState, HalError
from urhil.controller.motion import CycleGuard, LimitViolation
from urhil.controller.motion.trajectory import Trajectory
from urhil.controller.results import Command, RunResult
from urhil.controller.supervisor import Fault

if TYPE_CHECKING:
    from urhil.controller.perception.hooks import LoopHooks

Array = NDArray[np.float64]

SETTLE_CYCLES = 10  # cycles of the final target after a trajectory's end


class StreamController(FollowController, Protocol):
    """What a streamed run uses of the dual-arm controller (controller.dual)."""

    on_cycle: Callable[[int, float], None] | None
    follow_stops: bool

    def q(self) -> Array: ...


class StreamRun:
    """One run of ``traj`` (12 joints); ``rel``: a carry's relative pose (follow to rest, obstacles)."""

    def __init__(self, ctrl: StreamController, traj: Trajectory, rel: Array | None, hooks: LoopHooks | None) -> None:
        assert ctrl.supervisor is not None, "connect() first"
        self.ctrl, self.sup, self.clock, self.sync = ctrl, ctrl.supervisor, ctrl.clock, ctrl.sync
        self.traj, self.rel, self.hooks = traj, rel, hooks
        self.dt = dt = ctrl.period
        self.guards = [CycleGuard(ctrl.limits.slice(slice(6 * i, 6 * i + 6)), dt) for i in range(2)]
        q0 = ctrl.q()
        for i, g in enumerate(self.guards):
            g.reset(q0[6 * i:6 * i + 6])
        self.res = RunResult(False)
        self.seen = self.clock.run_start()
        self.started = False
        self.t_prev = 0.0  # the reference arm's controller time of the last command
        self.end = traj.duration + SETTLE_CYCLES * dt

    def run(self) -> RunResult:
        """The cycles (see the module doc) until the run is done or a fault ends it."""
        clock, res = self.clock, self.res
        updates = self.sync.updates
        while True:
            updates = clock.next_cycle(updates)
            now = clock.now()
            fault = self.sup.check(now)
            if fault is not None:
                res.fault = self._stop(fault)
                return res
            sts = self._new_states()
            if sts is None:
                clock.skip_cycle()
                continue
            c0 = clock.stopwatch_ns()
            self.seen = [s.seq for s in sts]
            k, t, rate = self._time_step(sts)
            q, qd = self._sample(sts, t, rate)
            fault = self._write(k, t, q, qd)
            if fault is not None:
                res.fault = self.sup.stop_all(fault)
                return res
            done = t >= self.end
            if done:
                for b in self.ctrl.backends:
                    b.hold()
            self._log(t, now, c0)
            clock.end_cycle(self.seen)
            if done:
                return self._finish()

    def _stop(self, fault: Fault) -> Fault:
        """A fault: follow a protective stop to rest in a carry, else hold both arms."""
        ctrl = self.ctrl
        if ctrl.follow_stops and self.rel is not None and fault.kind == "protective_stop":
            return Follower(ctrl, fault, self.guards, self.rel, self.seen, self.res.t_end).run()
        return self.sup.stop_all(fault)

    def _new_states(self) -> tuple[ArmState, ArmState] | None:
        """Both arms' newest states if the reference arm has a new one, else None."""
        s0, s1 = self.sync.latest(0), self.sync.latest(1)
        if s0 is None or s1 is None or s0.seq <= self.seen[0]:
            return None
        return s0, s1

    def _time_step(self, sts: tuple[ArmState, ArmState]) -> tuple[int, float, float]:
        """(k cycles since the last command, this cycle's trajectory time, the rate it runs at)."""
        dt, res = self.dt, self.res
        ref = sts[0].t_ctrl
        if not self.started:
            self.clock.first_cycle()
            self.started = True
            res.t_ctrl_start = ref
            self.t_prev = ref - dt
        k = max(1, round((ref - self.t_prev) / dt))
        self.t_prev = ref
        rate = min(max(0.0, min(s.speed for s in sts)), 1.0)
        t = (res.t_end if res.cycles else 0.0) + k * dt * rate
        return k, t, rate

    def _sample(self, sts: tuple[ArmState, ArmState], t: float, rate: float) -> tuple[Array, Array]:
        """Both arms' targets at trajectory time t (after the obstacles' say), qd per controller second."""
        if self.hooks is not None:  # obstacles: map, check; a detour spliced in, or a stop along the path
            nxt = self.hooks.cycle(sts[0].t_ctrl, np.concatenate([sts[0].q, sts[1].q]), self.traj, t)
            if nxt is not self.traj:
                self.traj, self.end = nxt, nxt.duration + SETTLE_CYCLES * self.dt
        q, qd, _ = self.traj.sample(t)
        return q, qd * rate

    def _write(self, k: int, t: float, q: Array, qd: Array) -> Fault | None:
        """Each arm's target through its guard to its backend; the command fault, if one is refused."""
        ctrl = self.ctrl
        i = 0
        try:
            for i, b in enumerate(ctrl.backends):
                sl = slice(6 * i, 6 * i + 6)
                qa = self.guards[i].command_after(k, q[sl], qd[sl])
                b.write(qa)
                if ctrl.record:
                    ctrl.commands.append(Command(i, t, qa, np.array(qd[sl])))
        except (LimitViolation, HalError) as e:
            return Fault(ctrl.names[i], "command", str(e), self.clock.now(), 0)
        return None

    def _log(self, t: float, now: float, c0: int) -> None:
        res, sync, ctrl = self.res, self.sync, self.ctrl
        res.cycles += 1
        res.t_end = t
        res.cost_ns.append(self.clock.stopwatch_ns() - c0)
        if ctrl.record:
            p = sync.pair(sync.common_instant() or now)
            if p is not None:
                res.skew.append(p.t_ctrl[0] - p.t_ctrl[1])
        if ctrl.on_cycle is not None:
            ctrl.on_cycle(res.cycles, t)

    def _finish(self) -> RunResult:
        res, hooks = self.res, self.hooks
        res.completed = True
        if hooks is not None:
            res.blocked, res.detours, res.taken = hooks.blocked, hooks.plans, hooks.taken
            res.t_blocked = hooks.stopped_at
            res.completed = hooks.blocked is None
        return res


__all__ = ["StreamRun", "StreamController", "SETTLE_CYCLES"]
