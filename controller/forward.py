"""Trajectory-forwarding execution: the robots interpolate the planned trajectory themselves.

The streaming loop (controller.dual) sends one servo target per arm per control cycle, so every
late cycle of the host shows up in the motion. Forwarding sends each arm its part of the planned
12-joint trajectory once, as waypoints (time, q, qd), over the robot program's trajectory channel
(controller/driver/urhil_control.script); the robot program interpolates them with cubic Hermite
on its own controller clock and servos every cycle. Both arms start in the same control cycle
through an RTDE input register (the start token). The host only watches: the supervisor checks
both arms on every state, and a fault holds both (healthy arm first), which cancels the
forwarded trajectory on the healthy arm in its next cycle.

Waypoints (``plan_points``): first the time law's knots (where the planned acceleration may step)
thinned to at least START_CYCLES control cycles apart, then every segment whose robot-side
interpolation strays more than ``tol`` (rad, any joint, at any control cycle) from the plan is
halved, until none does.
``robot_targets`` replays the robot program's arithmetic (wire quantisation included), so the
stated error is the one the arms will get. Every per-cycle target also passes the joint limits
(position, and the step velocity between cycles), as the streamed targets do.

Theory of operation of one forwarded run (``TRANSITIONS``): ARMING sends both trajectories with a
common token and waits until both programs report "armed" in their state register; then the
token goes to both arms back to back (RUNNING). RUNNING ends when both report "done" with
SUCCESS (DONE). A supervisor fault in any state, a trajectory that ends otherwise, or a deadline
on the controller clock (ARM_TIMEOUT; the duration plus END_MARGIN) ends in FAULT: both arms are
held. Real-time clock only: on the lockstep clock the run is refused (a clear HalError).
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray
from urhil.controller.clock import Deadline
from urhil.controller.driver import ArmDriver, DriverError, ReverseError, RtdeError, Sample, TrajectoryResult
from urhil.controller.driver.arm import PHASE_ARMED, PHASE_DONE, PHASE_RUNNING
from urhil.controller.hal.base import HalError
from urhil.controller.motion import JointLimits, JointTrajectory, LimitViolation, Trajectory, check_trajectory
from urhil.controller.results import Command, RunResult
from urhil.controller.supervisor import Fault

if TYPE_CHECKING:
    from urhil.controller.clock import ControlClock
    from urhil.controller.hal.base import ArmBackend
    from urhil.controller.state import StateSync
    from urhil.controller.supervisor import Supervisor

Array = NDArray[np.float64]

MULT = 1e6  # the wire's fixed point (controller/driver/reverse_codec.py)
EPS = 1e-6  # the robot program's time slack per segment end
DEFAULT_TOL = 5e-6  # rad: robot-side interpolation vs the plan, any joint, any cycle
MAX_SPLITS = 12  # halvings of one segment at most
START_CYCLES = 4  # initial waypoints: time-law knots at least this many control cycles apart
ARM_TIMEOUT = 2.0  # s of controller time for both programs to arm
END_MARGIN = 1.0  # s of controller time past the duration for both to report done

# (state, event) -> next state
TRANSITIONS: dict[tuple[str, str], str] = {
    ("ARMING", "armed"): "RUNNING",
    ("ARMING", "timeout"): "FAULT",
    ("ARMING", "fault"): "FAULT",
    ("RUNNING", "done"): "DONE",
    ("RUNNING", "ended"): "FAULT",  # a trajectory ended canceled / failed without our stop
    ("RUNNING", "timeout"): "FAULT",
    ("RUNNING", "fault"): "FAULT",
}


class Controller(Protocol):
    """What a forwarded run uses of the dual-arm controller (controller.dual.Controller)."""

    backends: list[ArmBackend]
    names: list[str]
    sync: StateSync
    supervisor: Supervisor | None
    limits: JointLimits
    clock: ControlClock
    record: bool
    commands: list[Command]
    on_cycle: Callable[[int, float], None] | None
    forward_tol: float | None

    @property
    def period(self) -> float: ...

    def q(self) -> NDArray[np.float64]: ...



# ------------------------------------------------------------------------------------- waypoints


@dataclass
class Waypoints:
    """One waypoint list for all joints (split per arm when sent), and its measured error."""

    t: Array  # (n,) s from the start, > 0, increasing
    q: Array  # (n, dof)
    qd: Array  # (n, dof)
    max_error: float = 0.0  # rad: robot-side interpolation vs the plan, worst joint and cycle

    def arm(self, i: int) -> list[tuple[float, list[float], list[float]]]:
        sl = slice(6 * i, 6 * i + 6)
        return [(float(t), q[sl].tolist(), qd[sl].tolist()) for t, q, qd in zip(self.t, self.q, self.qd, strict=True)]

    @property
    def spacing(self) -> Array:
        return np.diff(np.concatenate([[0.0], self.t]))


def _wire(x: Array) -> Array:
    return np.round(np.asarray(x, dtype=float) * MULT) / MULT


def robot_targets(wp: Waypoints, q0: Array, dt: float) -> tuple[Array, Array]:
    """(cycle times, servo targets) the robot program computes from ``wp`` starting at ``q0``:
    every cycle k*dt in (0, t_last] on the segment (t_i-1, t_i] it falls in (cubic Hermite),
    then q_last once more when t_last is off the cycle grid."""
    t = np.concatenate([[0.0], _wire(wp.t)])
    q = np.vstack([q0, _wire(wp.q)])
    qd = np.vstack([np.zeros_like(q0), _wire(wp.qd)])
    n = int(math.floor((t[-1] + EPS) / dt + 1e-9))
    tk: Array = np.arange(1, n + 1, dtype=float) * dt
    i = np.clip(np.searchsorted(t + EPS, tk, side="left"), 1, len(t) - 1)
    h = t[i] - t[i - 1]
    s = ((tk - t[i - 1]) / h)[:, None]
    s2, s3 = s * s, s * s * s
    out: Array = (q[i - 1] * (2 * s3 - 3 * s2 + 1) + qd[i - 1] * ((s3 - 2 * s2 + s) * h[:, None])
           + q[i] * (3 * s2 - 2 * s3) + qd[i] * ((s3 - s2) * h[:, None]))
    if tk.size == 0 or tk[-1] < t[-1] - 1e-12:
        tk = np.append(tk, t[-1])
        out = np.vstack([out, q[-1]])
    return tk, out


def interpolation_error(traj: JointTrajectory, wp: Waypoints, dt: float) -> tuple[Array, Array]:
    """(cycle times, |robot target - plan| per joint) over the whole trajectory."""
    tk, qr = robot_targets(wp, traj.q_start, dt)
    return tk, np.abs(qr - traj.sample_many(tk)[0])


def plan_points(traj: JointTrajectory, dt: float, tol: float = DEFAULT_TOL) -> Waypoints:
    """Waypoints whose robot-side interpolation stays within ``tol`` of the plan (see module doc)."""
    dur = traj.duration
    if dur <= 0:
        raise ValueError("a trajectory of no duration cannot be forwarded")
    if np.abs(traj.sample(0.0)[1]).max() > 1e-9:
        raise ValueError("a forwarded trajectory must start at rest (the robot program starts with qd = 0)")
    times = _thin(np.asarray(traj.times, dtype=float), dur, START_CYCLES * dt)
    for _ in range(MAX_SPLITS):
        q, qd, _ = traj.sample_many(times)
        wp = Waypoints(times, q, qd)
        tk, err = interpolation_error(traj, wp, dt)
        e = err.max(axis=1)
        seg = np.searchsorted(times + EPS, tk, side="left").clip(0, len(times) - 1)
        worst = np.zeros(len(times))
        np.maximum.at(worst, seg, e)
        wp.max_error = float(e.max())
        starts = np.concatenate([[0.0], times[:-1]])
        bad = (worst > tol) & (times - starts > 2 * dt)
        if not bad.any():
            return wp
        times = np.unique(np.concatenate([times, 0.5 * (starts[bad] + times[bad])]))
    raise ValueError(f"waypoints cannot keep the interpolation within {tol:g} rad ({wp.max_error:.3g} rad)")


def _thin(knots: Array, dur: float, spacing: float) -> Array:
    """The knots at least ``spacing`` apart (greedy from the start), ending at ``dur``."""
    out, last = [], 0.0
    for t in knots:
        if t - last >= spacing and dur - t >= spacing:
            out.append(t)
            last = t
    return np.array([*out, dur])


def check_targets(limits: JointLimits, tk: Array, q: Array, q0: Array) -> None:
    """Every robot-side target within the position band and the step velocity limit."""
    dq = np.diff(np.vstack([q0, q]), axis=0) / np.diff(np.concatenate([[0.0], tk]))[:, None]
    v = check_trajectory(limits, q, dq, np.zeros_like(q), tol=1e-6)
    if v:
        raise LimitViolation(v)


# ------------------------------------------------------------------------------------- the run


@dataclass
class ForwardResult:
    """What a forwarded run adds to the streamed run's result (``RunResult.forward``)."""

    waypoints: Waypoints | None = None  # what was forwarded (all joints; per arm: waypoints.arm(i))
    points: int = 0  # waypoints per arm
    spacing_median: float = 0.0  # s
    max_error: float = 0.0  # rad, robot-side interpolation vs plan
    trajectory_ids: tuple[int, ...] = ()
    start_tctrl: tuple[float | None, ...] = (None, None)  # each arm's controller time at its start
    start_spread_cycles: float | None = None
    results: tuple[str | None, ...] = (None, None)  # each program's answer (None: none in time)


class _PhaseWatch:
    """First controller time each arm's program reported each phase of one trajectory (from every
    RTDE package: the loop itself may skip a package on a busy host)."""

    def __init__(self, drivers: Sequence[ArmDriver]) -> None:
        self.drivers = list(drivers)
        self.ids: list[int] = [0] * len(drivers)
        self.first: list[dict[int, float]] = [{} for _ in drivers]
        self._prev: list[Callable[[Sample], None] | None] = [d.rtde.on_package for d in drivers]
        for i, d in enumerate(drivers):
            d.rtde.on_package = self._chain(i, d, self._prev[i])

    def _chain(self, i: int, d: ArmDriver, prev: Callable[[Sample], None] | None) -> Callable[[Sample], None]:
        field_name = d.state_field

        def on_package(s: Sample) -> None:
            if prev is not None:
                prev(s)
            v = s.values.get(field_name)
            if isinstance(v, int) and v // 4 == self.ids[i] and v % 4 not in self.first[i]:
                self.first[i][v % 4] = s.timestamp or 0.0

        return on_package

    def close(self) -> None:
        for d, prev in zip(self.drivers, self._prev, strict=True):
            d.rtde.on_package = prev


def drivers_of(ctrl: Controller) -> list[ArmDriver]:
    out = []
    for b in ctrl.backends:
        d = getattr(b, "driver", None)
        if not isinstance(d, ArmDriver):
            raise HalError(f"{b.name}: execution forward needs backend own (the urhil robot program's trajectory "
                           f"channel); backend {b.kind} has none")
        out.append(d)
    return out


def run_forward(ctrl: Controller, traj: Trajectory) -> RunResult:
    """Forward ``traj`` (12 joints) to both arms, start them together, supervise until done."""
    if not isinstance(traj, JointTrajectory):
        raise HalError(f"execution forward takes a JointTrajectory, not {type(traj).__name__}")
    if ctrl.clock.lockstep:
        raise HalError("execution forward runs on the real-time clock only (lockstep: use execution stream)")
    if ctrl.supervisor is None:
        raise HalError("connect() first")
    return _ForwardRun(ctrl, traj, drivers_of(ctrl)).run()


class _ForwardRun:
    def __init__(self, ctrl: Controller, traj: JointTrajectory, drivers: list[ArmDriver]) -> None:
        self.ctrl, self.traj, self.drivers = ctrl, traj, drivers
        assert ctrl.supervisor is not None
        self.sup, self.sync, self.dt = ctrl.supervisor, ctrl.sync, ctrl.period
        self.res = RunResult(False)
        self.fw = self.res.forward = ForwardResult()
        self.state = "ARMING"
        self.ids: list[int] = []
        self.results: list[TrajectoryResult | None] = [None, None]
        self.t_begin: float | None = None

    def run(self) -> RunResult:
        ctrl, fw = self.ctrl, self.fw
        q0 = ctrl.q()
        try:
            self.wp = wp = plan_points(self.traj, self.dt, ctrl.forward_tol or DEFAULT_TOL)
        except ValueError as e:
            return self._stop(self._fault(0, "command", str(e)))
        fw.waypoints, fw.points, fw.max_error = wp, len(wp.t), wp.max_error
        fw.spacing_median = float(np.median(wp.spacing))
        try:
            tk, qr = robot_targets(wp, self.traj.q_start, self.dt)
            for i in range(2):
                sl = slice(6 * i, 6 * i + 6)
                check_targets(ctrl.limits.slice(sl), tk, qr[:, sl], q0[sl])
        except LimitViolation as e:
            return self._stop(self._fault(0, "command", str(e)))
        if ctrl.record:
            for i in range(2):
                sl = slice(6 * i, 6 * i + 6)
                ctrl.commands.extend(Command(i, float(t), q[sl].copy(), qd[sl].copy())
                                     for t, q, qd in zip(wp.t, wp.q, wp.qd, strict=True))
        watch = _PhaseWatch(self.drivers)
        try:
            return self._loop(watch)
        finally:
            watch.close()
            fw.start_tctrl = tuple(watch.first[i].get(PHASE_RUNNING) for i in range(2))
            if None not in fw.start_tctrl:
                fw.start_spread_cycles = abs(fw.start_tctrl[0] - fw.start_tctrl[1]) / self.dt  # type: ignore[operator]
            # an arm whose trajectory was never sent (a fault during the sends) has no result
            names = [None if (r := d.reverse.trajectory_result(tid)) is None else r.name
                     for d, tid in zip(self.drivers, self.ids, strict=False)]
            fw.results = tuple(names + [None] * (len(self.drivers) - len(names)))

    def _fault(self, i: int, kind: str, detail: str) -> Fault:
        st = self.sync.latest(i)
        return Fault(self.ctrl.names[i], kind, detail, self.ctrl.clock.now(), st.seq if st else 0,
                     st.t_ctrl if st else 0.0)

    def _stop(self, fault: Fault) -> RunResult:
        """Hold both arms (healthy first: idle cancels a forwarded trajectory in the program's next
        cycle), then give the programs still linked a moment to answer, for the record."""
        self.res.fault = self.sup.stop_all(fault)
        moment = Deadline(0.5)
        for d, tid in zip(self.drivers, self.ids, strict=False):
            try:
                d.wait_trajectory(tid, moment.left())
            except ReverseError:
                pass
        return self.res

    def _event(self, tau: float, start: float | None) -> tuple[str | None, int]:
        """This cycle's event (TRANSITIONS) and the arm it concerns."""
        phases = [d.trajectory_phase() for d in self.drivers]
        if self.state == "ARMING":
            if all(p == (tid, PHASE_ARMED) for p, tid in zip(phases, self.ids, strict=True)):
                return "armed", 0
            return ("timeout", 0) if tau - self.t_begin > ARM_TIMEOUT else (None, 0)  # type: ignore[operator]
        self.results = [d.reverse.trajectory_result(tid) for d, tid in zip(self.drivers, self.ids, strict=True)]
        if all(p == (tid, PHASE_DONE) for p, tid in zip(phases, self.ids, strict=True)):
            for i, (d, tid) in enumerate(zip(self.drivers, self.ids, strict=True)):
                if self.results[i] is None:  # the answer is on its way over the trajectory socket
                    try:
                        self.results[i] = d.wait_trajectory(tid, 1.0)
                    except ReverseError:
                        return "ended", i
        ended = [i for i, r in enumerate(self.results) if r is not None and r is not TrajectoryResult.SUCCESS]
        if ended:
            return "ended", ended[0]
        if all(r is TrajectoryResult.SUCCESS for r in self.results):
            return "done", 0
        late = tau - (start if start is not None else self.t_begin) > self.traj.duration + END_MARGIN  # type: ignore[operator]
        return ("timeout", 0) if late else (None, 0)

    def _send(self, watch: _PhaseWatch, token: int) -> Fault | None:
        """Each arm its part of the waypoints, under the common start token."""
        for i, d in enumerate(self.drivers):
            try:
                self.ids.append(d.send_trajectory(self.wp.arm(i), start_token=token))
            except (ReverseError, ValueError) as e:
                return self._fault(i, "command", f"trajectory not sent: {e}")
            watch.ids[i] = self.ids[-1]
        self.fw.trajectory_ids = tuple(self.ids)
        return None

    def _loop(self, watch: _PhaseWatch) -> RunResult:
        """ARMING -> RUNNING -> DONE (TRANSITIONS), one event per cycle of both arms' new states."""
        clock, sync, sup = self.ctrl.clock, self.sync, self.sup
        token = random.randint(1, 2**31 - 1)
        fault = self._send(watch, token)
        if fault is not None:
            return self._stop(fault)
        seen, updates = [0, 0], sync.updates
        while True:
            updates = clock.next_cycle(updates)
            now = clock.now()
            fault = sup.check(now)
            if fault is not None:
                return self._stop(fault)
            sts = [sync.latest(0), sync.latest(1)]
            if sts[0] is None or sts[1] is None or sts[0].seq <= seen[0] or sts[1].seq <= seen[1]:
                continue
            c0 = clock.stopwatch_ns()
            seen = [sts[0].seq, sts[1].seq]
            tau = sts[0].t_ctrl
            start = self._started(tau, watch)
            event, i = self._event(tau, start)
            if event is not None:
                self.state = TRANSITIONS[(self.state, event)]
            fault = self._act(event, i, start, token)
            if fault is not None:
                return self._stop(fault)
            self._log(c0, now)
            if self.state == "DONE":
                return self._done()

    def _started(self, tau: float, watch: _PhaseWatch) -> float | None:
        """The run's times from this cycle's controller time ``tau``; the left program's start, if seen."""
        res, dt = self.res, self.dt
        if self.t_begin is None:
            self.t_begin = res.t_ctrl_start = tau
        start = watch.first[0].get(PHASE_RUNNING)
        if start is not None:  # the program's first target (t = dt) is in its start cycle's state
            res.t_ctrl_start, res.t_end = start - dt, max(0.0, tau - start + dt)
        return start

    def _act(self, event: str | None, i: int, start: float | None, token: int) -> Fault | None:
        """What an event asks: both armed, the start token to both; the fault that ends the run."""
        if event == "armed":
            try:
                for d in self.drivers:  # back to back: both read it in the same control cycle
                    d.fire_start(token)
            except (RtdeError, OSError, DriverError) as e:
                return self._fault(0, "command", f"start token not sent: {e}")
        elif event == "timeout":
            return self._fault(i, "trajectory", f"forwarded trajectory not "
                               f"{'armed' if start is None else 'done'} in time")
        elif event == "ended":
            r = self.results[i]
            return self._fault(i, "trajectory", f"forwarded trajectory {self.ids[i]} ended "
                               f"{r.name if r is not None else 'with the link'}")
        return None

    def _log(self, c0: int, now: float) -> None:
        ctrl, res, sync = self.ctrl, self.res, self.sync
        res.cycles += 1
        res.cost_ns.append(ctrl.clock.stopwatch_ns() - c0)
        if ctrl.record:
            p = sync.pair(sync.common_instant() or now)
            if p is not None:
                res.skew.append(p.t_ctrl[0] - p.t_ctrl[1])
        if ctrl.on_cycle is not None:
            ctrl.on_cycle(res.cycles, res.t_end)

    def _done(self) -> RunResult:
        for b in self.ctrl.backends:
            b.hold()
        self.res.t_end = max(self.res.t_end, self.traj.duration)
        self.res.completed = True
        return self.res


__all__ = ["Waypoints", "ForwardResult", "plan_points", "robot_targets", "interpolation_error", "run_forward",
           "TRANSITIONS", "DEFAULT_TOL"]
