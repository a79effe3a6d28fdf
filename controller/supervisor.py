"""Safety supervisor of the cell: what counts as a fault, how both arms stop, how they recover.

``check()`` runs in the control loop on every wake-up (any arm's new state or link change), on
each arm's newest state only, so a fault on one arm is seen as soon as that arm's package is in,
without waiting for the other's. Faults: RTDE link down, stale state (older than
``stale_after``), not powered/running, a protective stop, an emergency stop or another safety
mode that forbids motion, the robot-side control program not linked or not playing.

The loop's answer to a fault is ``hold()`` on every arm, the healthy one first (the faulted arm
has stopped itself or cannot be reached). ``recover()`` then brings the cell back: wait for the
links and fresh states; per arm: a protective stop is unlocked through the dashboard after its
5 s lockout (the controller refuses earlier), an emergency stop needs its release first; power
up what is not RUNNING; restart the robot-side programs that are not running; wait until both
arms are at rest. On real arms every unlock needs an operator's confirmation (UR forbids
automatic resets): ``confirm(arm, what)`` is called and must return True; ``auto_unlock``
(emulated cells only, never the default) skips it.

Every wait and timeout goes through the controller's clock (``clock``, controller.clock). On
the lockstep clock (controller.lockstep) that is the same recovery on the cell's cycles: every
wait steps the cell until its condition holds at a cycle end, timeouts count controller time,
every request is made while the cell is held: the dashboard unlock is retried every 0.25 s of
controller time until the lockout is over, the robot program is ended and sent again and the
arm powered up by single requests (the own backend's; a blocking driver call would wait on the
wall clock), so a recovery replays cycle for cycle.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from urhil.controller.clock import ControlClock, Expiry, RealTimeClock
from urhil.controller.hal.base import (
    EMERGENCY_STOP_BITS,
    PROTECTIVE_STOP_BIT,
    ROBOT_RUNNING,
    RUNTIME_PLAYING,
    ArmBackend,
    HalError,
)
from urhil.controller.state import StateSync
from urhil.models.safety import EMERGENCY_STOP_MODES, MOTION_SAFETY_MODES
from urhil.models.ur_enums import RobotMode, SafetyMode

log = logging.getLogger(__name__)

STALE_AFTER = 0.04  # s: a state older than this (in its controller time) is stale
SETTLE_STATES = 2  # recovery reads each arm's state only after this many have arrived since it began
Confirm = Callable[[str, str], bool]
SAFETY_KINDS = ("protective_stop", "emergency_stop", "safety")


class RecoveryError(RuntimeError):
    pass


@dataclass
class Fault:
    arm: str
    kind: str  # rtde_link | stale | protective_stop | emergency_stop | safety | robot_mode | control_link | program
    detail: str
    news_at: float  # host time (perf_counter s) the news arrived (state arrival, or detection)
    news_seq: int  # the arm's state sequence number showing it (0: none)
    news_tctrl: float = 0.0  # controller time of that state
    stopped_at: float = 0.0  # host time the other arms' stop commands were sent
    other_states_between: int = 0  # other arms' states that arrived between news and stop
    cycles_to_stop: float = 0.0  # (stopped_at - news_at) / period
    cause: str = ""  # what the arm's states showed once settled, when it says more than the news
    reaction: str = ""  # how the other arms stopped, if not simply held (followed it to rest)

    def __str__(self) -> str:
        why = f"; then {self.cause}" if self.cause else ""
        how = f"; {self.reaction}" if self.reaction else ""
        return f"{self.arm}:{self.kind} ({self.detail}{why}{how})"


def classify(backend: ArmBackend, sync: StateSync, i: int, stale_after: float, now: float) -> Fault | None:
    st = sync.latest(i)
    name = backend.name
    if not backend.state_link or not sync.links[i]:
        return Fault(name, "rtde_link", "RTDE connection lost", now, 0)
    if st is None:
        return Fault(name, "stale", "no state yet", now, 0)
    age = sync.age(i, now)
    if age > stale_after:
        return Fault(name, "stale", f"newest state {age * 1e3:.1f} ms old", now, 0)
    at = st.t_host

    def fault(kind: str, detail: str) -> Fault:
        return Fault(name, kind, detail, at, st.seq, st.t_ctrl)

    if st.safety_status_bits & PROTECTIVE_STOP_BIT or st.safety_mode == SafetyMode.PROTECTIVE_STOP:
        return fault("protective_stop", "protective stop")
    if st.safety_status_bits & EMERGENCY_STOP_BITS or st.safety_mode in EMERGENCY_STOP_MODES:
        return fault("emergency_stop", f"safety mode {st.safety_mode}")
    if st.safety_mode not in MOTION_SAFETY_MODES:
        return fault("safety", f"safety mode {st.safety_mode}")
    if st.robot_mode != ROBOT_RUNNING:
        return fault("robot_mode", f"robot mode {st.robot_mode}")
    if not backend.control_link:
        return Fault(name, "control_link", "robot-side control program not connected", now, 0)
    if st.runtime_state != RUNTIME_PLAYING:
        return fault("program", f"runtime state {st.runtime_state}")
    return None


class Supervisor:
    def __init__(self, backends: Sequence[ArmBackend], sync: StateSync, *, stale_after: float | None = None,
                 auto_unlock: bool = False, confirm: Confirm | None = None, emulated: bool = False,
                 clock: ControlClock | None = None) -> None:
        if auto_unlock and not emulated:
            raise ValueError("auto_unlock is for emulated cells only: real arms need an operator's confirmation")
        self.backends = list(backends)
        self.sync = sync
        period = max(b.period for b in self.backends)
        self.stale_after = stale_after if stale_after is not None else max(5 * period, STALE_AFTER)
        self.auto_unlock, self.confirm = auto_unlock, confirm
        self.faults: list[Fault] = []
        self.clock = clock if clock is not None else RealTimeClock(self.backends, sync)

    def check(self, now: float) -> Fault | None:
        for i, b in enumerate(self.backends):
            f = classify(b, self.sync, i, self.stale_after, now)
            if f is not None:
                return f
        return None

    def stop_all(self, fault: Fault, keep: Sequence[str] = (), reacted_at: float = 0.0) -> Fault:
        """Hold every arm, the healthy ones first; records the reaction in ``fault``. ``keep``:
        arms not held because the caller commands them on (following the faulted arm to rest),
        ``reacted_at`` the host time their first such command went out."""
        order = sorted(self.backends, key=lambda b: b.name == fault.arm)
        if reacted_at:
            fault.stopped_at = reacted_at
        for b in order:
            if b.name in keep:
                continue
            b.hold()
            if b.name != fault.arm and not fault.stopped_at:
                fault.stopped_at = self.clock.now()
        # Other arms' states of a later control cycle than the news that came in before the stop.
        k = self.sync.index[fault.arm]
        shown = self.sync.clocks[k].to_host(fault.news_tctrl) if fault.news_seq else fault.news_at
        half = 0.5 * self.backends[0].period
        n = 0
        for i, _ in enumerate(self.backends):
            if i == k:
                continue
            for st in self.sync.history(i):
                if self.sync.clocks[i].to_host(st.t_ctrl) > shown + half and st.t_host <= fault.stopped_at:
                    n += 1
        fault.other_states_between = n
        fault.cycles_to_stop = (fault.stopped_at - fault.news_at) / self.backends[0].period
        self.faults.append(fault)
        log.warning("fault on %s: %s (%s); %s", fault.arm, fault.kind, fault.detail,
                    f"{', '.join(keep)} following it to rest" if keep else "all arms holding")
        return fault

    # -- recovery -------------------------------------------------------------------------------

    def _confirm(self, arm: str, what: str) -> None:
        if self.auto_unlock:
            return
        if self.confirm is None or not self.confirm(arm, what):
            raise RecoveryError(f"{arm}: {what} needs an operator's confirmation")

    def _wait(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        self.clock.until(pred, timeout, what)

    def recover(self, timeout: float = 60.0) -> None:
        sync = self.sync
        begun = time.perf_counter()  # the states' arrival stamps are wall time (on both clocks)
        for b in self.backends:
            b.hold()
        self._wait(lambda: all(b.state_link for b in self.backends), timeout, "RTDE links up")
        self._wait(lambda: all(sync.age(i, self.clock.now()) < self.stale_after for i in range(len(self.backends))),
                   timeout, "fresh states")
        # Decide on states that postdate the fault: news on one channel can outrun the state that
        # explains it (an emergency stop ends the program, whose socket closes before that cycle's
        # RTDE package is out), and a program restarted on the state before is refused.
        self._wait(lambda: all(len(h := sync.history(i)) >= SETTLE_STATES
                               and h[-SETTLE_STATES].t_host > begun for i in range(len(self.backends))),
                   timeout, "states newer than the fault")
        self._explain(self.clock.now())
        for i, b in enumerate(self.backends):
            st = sync.latest(i)
            assert st is not None
            if st.safety_status_bits & PROTECTIVE_STOP_BIT or st.safety_mode == SafetyMode.PROTECTIVE_STOP:
                self._confirm(b.name, "unlock protective stop")
                self._unlock(b, i, timeout)
            st = sync.latest(i)
            assert st is not None
            if st.safety_mode in EMERGENCY_STOP_MODES:
                self._confirm(b.name, "emergency stop released? power up")
                self._wait(self._released(i), timeout, f"{b.name} emergency stop released")
            st = sync.latest(i)
            assert st is not None
            if st.robot_mode != ROBOT_RUNNING:
                self._power_up(b, i, timeout)
        for i, b in enumerate(self.backends):
            st = sync.latest(i)
            if not b.control_link or st is None or st.runtime_state != RUNTIME_PLAYING:
                self._restart_program(b, i, timeout)
        self._wait(lambda: all((s := sync.latest(i)) is not None and s.moving_ok
                               and float(np.max(np.abs(s.qd))) < 1e-3 for i in range(len(self.backends))),
                   timeout, "arms ready and at rest")
        self._wait(lambda: all(b.control_link for b in self.backends), timeout, "control programs linked")

    def _explain(self, now: float) -> None:
        """Name the safety event behind the last fault, if its news was only its consequence
        (the program's socket closed: an emergency stop ended the program)."""
        if not self.faults:
            return
        f = self.faults[-1]
        i = self.sync.index[f.arm]
        seen = classify(self.backends[i], self.sync, i, self.stale_after, now)
        if seen is not None and seen.kind in SAFETY_KINDS and f.kind not in SAFETY_KINDS and not f.cause:
            f.cause = f"{seen.kind} ({seen.detail})"
            log.warning("fault on %s: the states now show %s", f.arm, f.cause)

    def _released(self, i: int) -> Callable[[], bool]:
        """Arm i's emergency stop is released (its states say)."""
        return lambda: (s := self.sync.latest(i)) is not None and s.safety_mode not in EMERGENCY_STOP_MODES

    def _power_up(self, b: ArmBackend, i: int, timeout: float) -> None:
        if not self.clock.lockstep:
            b.power_up(timeout)
            return
        mode = lambda: (s := self.sync.latest(i)) is not None and s.robot_mode  # noqa: E731
        if mode() not in (RobotMode.IDLE, ROBOT_RUNNING):  # powered, brakes on
            b.robot_mode_request("power on")  # type: ignore[attr-defined]
            self._wait(lambda: mode() in (RobotMode.IDLE, ROBOT_RUNNING), timeout, f"{b.name} powered")
        if mode() != ROBOT_RUNNING:
            b.robot_mode_request("brake release")  # type: ignore[attr-defined]
            self._wait(lambda: mode() == ROBOT_RUNNING, timeout, f"{b.name} running")

    def _restart_program(self, b: ArmBackend, i: int, timeout: float) -> None:
        if not self.clock.lockstep:
            b.stop_control()
            b.start_control()
            b.hold()
            return
        b.end_program()  # type: ignore[attr-defined]
        # A paused program (protective stop) reads nothing: the new one replaces it.
        self._wait(lambda: not b.control_link or (s := self.sync.latest(i)) is None
                   or s.runtime_state != RUNTIME_PLAYING, timeout, f"{b.name} program ended")
        gen = b.begin_program()  # type: ignore[attr-defined]
        rev = b.driver.reverse  # type: ignore[attr-defined]
        self._wait(lambda: b.control_link and rev.generation > gen
                   and (s := self.sync.latest(i)) is not None and s.runtime_state == RUNTIME_PLAYING,
                   timeout, f"{b.name} program running and linked")
        b.hold()

    def _unlock(self, b: ArmBackend, i: int, timeout: float) -> None:
        clock = self.clock
        deadline = clock.deadline(timeout)
        if clock.lockstep:
            self._unlock_lockstep(b, i, timeout, deadline)
            return
        while True:
            st = self.sync.latest(i)
            if (st is not None and not st.safety_status_bits & PROTECTIVE_STOP_BIT
                    and st.safety_mode != SafetyMode.PROTECTIVE_STOP):
                return
            if deadline.passed:
                raise RecoveryError(f"{b.name}: protective stop not unlocked within {timeout} s")
            try:
                b.unlock_protective_stop()
                clock.advance(0.05, f"{b.name} unlock")
            except HalError:  # still in the 5 s lockout: try again
                clock.advance(0.25, f"{b.name} lockout")

    def _unlock_lockstep(self, b: ArmBackend, i: int, timeout: float, deadline: Expiry) -> None:
        """Lockstep: each request while the cell is held, then one cycle to act on it."""
        stopped = lambda: (s := self.sync.latest(i)) is not None and bool(  # noqa: E731
            s.safety_status_bits & PROTECTIVE_STOP_BIT or s.safety_mode == SafetyMode.PROTECTIVE_STOP)
        while stopped():
            if deadline.passed:
                raise RecoveryError(f"{b.name}: protective stop not unlocked within {timeout} s")
            try:
                b.unlock_protective_stop()  # answered while the cell is held
            except HalError:  # still in the 5 s lockout (controller time): try again
                self.clock.advance(0.25, f"{b.name} lockout")
                continue
            self.clock.step(f"{b.name} unlock")
