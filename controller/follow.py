"""Following a protectively stopped arm to rest at the carry's relative pose.

A protective stop on one arm of a carry: the arm brakes by itself (its states keep coming); the
other follows it to rest at the relative pose instead of braking on its own profile, so the grasp
holds and no regrasp is needed (controller.stream hands the run's fault here).

Theory of operation, per cycle of the clock (controller.clock) until the follow ends:

1. *Lead.* Each new state of the stopped arm gives its target (its own stop profile) a cycle and
   FOLLOW_LEAD ahead: extrapolated from the last two targets, or from its joint velocity on the
   first. A braking arm's target steps only shrink; a step that grows is the safety system
   re-latching the target where the joints are, at rest: from then on the lead is the joints.
2. *Target.* The follower's pose is the lead's TCP times ``rel`` (IK), approached no faster than
   FOLLOW_SETTLE_SPEED once latched and never beyond the joint speed limits (a little lag
   rather than a stop).
3. *Command.* The CycleGuard checks it, the follower's backend writes it; the first command is
   the reaction to the fault (the supervisor holds every other arm then).
4. *Watch.* The clock lets the cell run the cycle; a fault of the follower, or stale states of
   the stopped arm, end the follow.

It ends with the follower held: once the stopped arm has been at rest and the follower at its
target for SETTLE_CYCLES, on any fault of the follower, when the stopped arm's states go stale,
if the pose is out of reach, or after FOLLOW_MAX_S.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from urhil.controller.clock import ControlClock
from urhil.controller.hal.base import ArmBackend, ArmState, HalError
from urhil.controller.kinematics import CellKinematics, Tcp, inv_transform
from urhil.controller.motion import CycleGuard, JointLimits, LimitViolation
from urhil.controller.results import Command
from urhil.controller.state import StateSync
from urhil.controller.supervisor import Fault, Supervisor, classify

Array = NDArray[np.float64]
log = logging.getLogger(__name__)

SETTLE_CYCLES = 10  # cycles the stopped arm is at rest and the follower at its target before the end
FOLLOW_MAX_S = 1.0  # controller s a healthy arm follows a protectively stopped one to rest, at most
# The follower leads the stopped arm's target by a cycle (the command's way to the arm) and
# FOLLOW_LEAD s (its servo filter; the stopped arm runs its own stop profile, unfiltered).
# Measured on the protective stop scenarios (lockstep), max error through the stop: UR10e lead
# 2 ms 0.92 mm, 4 ms 0.54 mm, 6 ms overshoots (0.53 mm left at rest: a regrasp); UR10 (8 ms
# cycles) 4 ms 1.14 mm, 8 ms 0.87 mm, 10 ms 0.87 mm, 16 ms 1.40 mm.
FOLLOW_LEAD = 0.002
FOLLOW_SETTLE_SPEED = 0.05  # rad/s per joint: the follower's last approach once the stopped arm is at rest
FOLLOW_CONVERGED = 2e-5  # rad: the follower is at its last target (its hold would stop it short)


class FollowController(Protocol):
    """What a follow uses of the dual-arm controller (controller.dual)."""

    backends: list[ArmBackend]
    names: list[str]
    sync: StateSync
    clock: ControlClock
    supervisor: Supervisor | None
    kin: CellKinematics
    tcps: tuple[Tcp, ...]
    limits: JointLimits
    record: bool
    commands: list[Command]

    @property
    def period(self) -> float: ...


def toward(q: Array, goal: Array, step_max: float | Array) -> Array:
    """From q toward goal, along the straight line, no joint further than step_max."""
    gap = goal - q
    return q + gap * min(1.0, float(np.min(step_max / np.maximum(np.abs(gap), 1e-12))))


class Follower:
    """One follow to rest (see the module doc): ``run()`` returns the fault, its reaction noted."""

    def __init__(self, ctrl: FollowController, fault: Fault, guards: Sequence[CycleGuard], rel: Array,
                 seen: list[int], t_last: float) -> None:
        assert ctrl.supervisor is not None, "connect() first"
        self.ctrl, self.fault, self.sup = ctrl, fault, ctrl.supervisor
        self.a = ctrl.names.index(fault.arm)  # the stopped arm
        self.h = 1 - self.a  # the follower
        self.guard = guards[self.h]
        self.arm_h = ctrl.names[self.h]
        self.sl = slice(6 * self.h, 6 * self.h + 6)
        self.back: Callable[[Array], Array] = (lambda t: t @ rel) if self.a == 0 else \
            (lambda t: t @ inv_transform(rel))
        self.seen, self.t_last, self.dt = seen, t_last, ctrl.period
        self.q_prev: Array | None = None  # the stopped arm's last target
        self.t_prev, self.step_prev, self.latched = 0.0, np.inf, False
        self.q_cmd: Array | None = self.guard.last  # the follower's last command
        self.at_rest, self.reacted, self.n = 0, 0.0, 0
        self.t_first: float | None = None

    def run(self) -> Fault:
        ctrl, fault = self.ctrl, self.fault
        end_reason = self._follow()
        ctrl.backends[self.h].hold()
        if not self.reacted:
            self.sup.stop_all(fault)
        fault.reaction = f"{self.arm_h} followed it to rest ({end_reason})"
        log.warning("%s followed %s's protective stop: %s", self.arm_h, fault.arm, end_reason)
        return fault

    def _follow(self) -> str:
        """The cycles of the follow; why it ended."""
        clock, sync = self.ctrl.clock, self.ctrl.sync
        updates = sync.updates
        while True:
            st = sync.latest(self.a)
            if st is not None and st.seq > self.seen[self.a]:
                self.seen[self.a] = st.seq
                why = self._on_state(st)
                if why is not None:
                    return why
            clock.end_cycle(self.seen)
            why = self._watch()
            if why is not None:
                return why
            updates = clock.next_cycle(updates)

    def _on_state(self, st: ArmState) -> str | None:
        """Lead, target and command for one new state of the stopped arm; why the follow ends, if it does."""
        self.t_first = st.t_ctrl if self.t_first is None else self.t_first
        ahead, k = self._lead(st)
        qh = self._target(ahead, k)
        if qh is None:
            return "relative pose out of reach"
        qd = np.zeros(6) if self.q_cmd is None else (qh - self.q_cmd) / (k * self.dt)
        try:
            qh = self.guard.command_after(k, qh, qd)
            self.ctrl.backends[self.h].write(qh)
        except (LimitViolation, HalError) as e:
            return str(e)
        self._sent(qh, qd)
        if self.at_rest >= SETTLE_CYCLES:
            return "at rest"
        if st.t_ctrl - self.t_first > FOLLOW_MAX_S:
            return f"still moving after {FOLLOW_MAX_S} s"
        return None

    def _lead(self, st: ArmState) -> tuple[Array, int]:
        """The stopped arm's target a cycle and FOLLOW_LEAD ahead; the cycles since its last state."""
        dt = self.dt
        qa = np.asarray(st.target_q, dtype=float)
        q_prev = self.q_prev
        k = 1 if q_prev is None else max(1, round((st.t_ctrl - self.t_prev) / dt))
        step = np.inf if q_prev is None else float(np.max(np.abs(qa - q_prev))) / k
        self.latched = self.latched or step > 1.5 * self.step_prev + 1e-5
        moving = step > 1e-7 and not self.latched
        if self.latched:
            ahead = np.asarray(st.q, dtype=float)
        elif q_prev is None:  # the news: its velocity from the joints
            ahead = qa + (dt + FOLLOW_LEAD) * np.asarray(st.qd, dtype=float)
        else:
            ahead = qa + ((dt + FOLLOW_LEAD) / (k * dt)) * (qa - q_prev)
        self.q_prev, self.t_prev, self.step_prev = qa, st.t_ctrl, step
        self.at_rest = 0 if moving or float(np.max(np.abs(st.qd))) > 1e-3 else self.at_rest + 1
        return ahead, k

    def _target(self, ahead: Array, k: int) -> Array | None:
        """The follower's joints for the lead at the relative pose, within the approach speeds."""
        ctrl, sl, q_cmd, dt = self.ctrl, self.sl, self.q_cmd, self.dt
        if q_cmd is not None:
            seed = q_cmd
        else:
            sth = ctrl.sync.latest(self.h)
            assert sth is not None, "the follower has states (the supervisor saw none missing)"
            seed = sth.q
        a = self.a
        qh = ctrl.kin.ik(self.arm_h, self.back(ctrl.kin.fk(self.fault.arm, ahead, ctrl.tcps[a])), seed,
                         ctrl.tcps[self.h], q_min=ctrl.limits.q_min[sl], q_max=ctrl.limits.q_max[sl])
        if qh is None:
            return None
        if self.latched and q_cmd is not None:  # close the last gap gently
            qh = toward(q_cmd, qh, FOLLOW_SETTLE_SPEED * k * dt)
        if q_cmd is not None:  # never beyond the joint speed limits: lag a little rather than stop
            qh = toward(q_cmd, qh, 0.95 * ctrl.limits.qd_max[sl] * k * dt)
        return qh

    def _sent(self, qh: Array, qd: Array) -> None:
        """Book a command: the follower's arrival, the record, the reaction to the fault."""
        ctrl = self.ctrl
        self.q_cmd = qh
        sth = ctrl.sync.latest(self.h)
        if sth is not None and float(np.max(np.abs(sth.q - qh))) > FOLLOW_CONVERGED:
            self.at_rest = 0  # the follower itself has not arrived yet
        self.n += 1
        if ctrl.record:  # on the run's time axis, after its last trajectory instant
            ctrl.commands.append(Command(self.h, self.t_last + self.n * self.dt, qh, qd))
        if not self.reacted:
            self.reacted = ctrl.clock.now()
            self.sup.stop_all(self.fault, keep=(self.arm_h,), reacted_at=self.reacted)

    def _watch(self) -> str | None:
        """After the cycle: a fault of the follower, or the stopped arm's states gone stale."""
        ctrl, sup, sync = self.ctrl, self.sup, self.ctrl.sync
        if (f := classify(ctrl.backends[self.h], sync, self.h, sup.stale_after, ctrl.clock.now())) is not None:
            return f"{f.kind} on {self.arm_h}"
        if sync.age(self.a, ctrl.clock.now()) > sup.stale_after:
            return f"{self.fault.arm}'s states stale"
        return None


__all__ = ["Follower", "FollowController", "toward", "FOLLOW_MAX_S", "FOLLOW_LEAD", "SETTLE_CYCLES"]
