"""The obstacle monitor: the control loop's interface to mapping, checking and replanning.

Theory of operation. Two threads meet here and neither waits for the other:
- The control loop, every cycle, calls `record(t_ctrl, q)` (joint history for the self-filter)
  and `check(traj, t_now)`; the cloud client calls `update(points, t_ctrl)` per cloud. Each of
  these only replaces a reference (the newest job, the newest cloud) or appends to a deque and
  sets an Event: no lock is held across any work, so a slow replan cannot stall a cycle.
- The worker thread owns the map, the kinematics, the distance query and the replanner (none
  of them is thread-safe). Each pass (`step`) maps the newest cloud if it is new (self-filtered
  at the joints the history gives for the cloud's time), then, at most every `check_period`
  (10 Hz), checks the newest job's trajectory from t_now + lead on and, on a conflict, replans.
  Its result is published as one immutable tuple (seq, trajectory it was planned for, plan).
- `check` hands back a plan once: only if it was planned for the trajectory the loop is running
  now, and (for a detour) only if its splice time is still ahead of the cycle being commanded.
  A late plan is dropped and the lead is raised, so the next one is early enough.

Worker decisions per check (the table the code follows; a check runs when the map or the
trajectory changed, at most every check_period):
  path clear from t_now + lead on                            -> nothing (status only)
  conflict, local detour found                               -> plan "local", splice at t_now + lead
  local fails, global allowed, conflict beyond the travel
    until t_now + global_lead, global detour found           -> plan "global", splice at t_now + global_lead
  otherwise (no detour, or a conflict too close)             -> plan "blocked": stop along the path
The lead: a plan the loop drops as late doubles it (up to 1 s); each check after it lets it
decay by 10 %, down to the larger of `lead` and (worker thread running) twice the running mean
of a local plan's compute time.

Wiring into a streaming loop (controller/dual.py, per cycle, after the supervisor and before
sampling the trajectory at t, the trajectory time of the cycle being commanded):
    mon.record(t_ctrl_of_left_state, q_measured_both_arms)
    plan = mon.check(traj, t, rel)
    if plan is not None and plan.tail is not None:   # a detour: switch at a cycle boundary
        traj = plan.spliced(traj); end = traj.duration + SETTLE_CYCLES * dt
    elif plan is not None:                           # blocked: stop along the path, replan later
        ...
and the cloud client calls mon.update(points, t_ctrl) from its own thread. In lockstep, call
mon.step() right after check() instead of start(): the run stays repeatable.

The GIL: the worker is Python, so it shares the interpreter with the loop. It releases the GIL
between configurations, candidates and map stages (time.sleep(0)), and while it runs the switch
interval is 1 ms (MonitorConfig.switch_interval), so a long C call of the worker delays the loop
by at most about that (bench/obstacle.py measures the loop's wake-up lateness with and without).

A stop and what follows it (waiting for the obstacle to go, replanning from rest) is the loop's
business; the monitor keeps checking whatever trajectory it is handed. `assess(traj, ...)` is the
blocking question the loop asks between runs ("is this new plan clear from its start, and if not,
what detour?"): it posts a job without lead and waits for the worker's verdict on it (or runs the
pass itself when no worker runs).

Clocks: the 10 Hz limit on checks is measured on the wall clock by the worker thread, and on the
controller time the loop passes (`step(now=t_ctrl)`) in a synchronous (lockstep) run, so a run on
the virtual clock checks at the same cycles every time.
"""

from __future__ import annotations

import bisect
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from urhil.controller.kinematics import CellKinematics, Tcp
from urhil.controller.motion.limits import JointLimits
from urhil.controller.motion.trajectory import Trajectory
from urhil.controller.perception.distance import Clearance, DistanceQuery
from urhil.controller.perception.geometry import ArmGeometry, HeldObject
from urhil.controller.perception.occupancy import (
    FLOOR,
    RESOLUTION,
    SELF_MARGIN,
    MapSnapshot,
    OccupancyMap,
    Region,
    SelfFilter,
)
from urhil.controller.perception.replan import Plan, ReplanConfig, Replanner
from urhil.models.cell import CellDescription

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MonitorConfig:
    replan: ReplanConfig = field(default_factory=ReplanConfig)
    check_period: float = 0.1  # s: distance checks at most 10 Hz (issue #7)
    lead: float = 0.15  # s from the job's t_now to a local splice (covers the worker's latency)
    global_lead: float = 1.5  # s to a global splice (the global search takes about a second)
    use_global: bool = True
    held: HeldObject | None = None
    region: Region = field(default_factory=Region)
    resolution: float = RESOLUTION
    floor: float = FLOOR
    keep: float = 0.0  # s: clouds merged into the map (OccupancyMap.keep)
    min_points: int = 1
    self_margin: float = SELF_MARGIN
    history: int = 4096  # joint states kept for the self-filter (8 s at 2 ms)
    # While the worker runs: the interpreter's GIL switch interval (s; None: leave it). A loop
    # thread waiting for the GIL gets it after at most this long from a worker inside a long
    # C call (IK stepping, TOPP-RA); the worker also releases it between configurations.
    switch_interval: float | None = 0.001


@dataclass(frozen=True, eq=False)
class _Job:
    traj: Trajectory
    t_now: float
    rel: Array | None
    lead: float | None = None  # None: the monitor's lead (a running trajectory); 0: from rest (assess)
    posted: float = field(default_factory=time.perf_counter)  # wall time of the post (figures only)
    search: bool = True  # assess(): look for a detour (False: the conflict check alone)


@dataclass(frozen=True, eq=False)
class _Cloud:
    seq: int
    t: float
    points: Array


@dataclass
class MonitorStatus:
    """What the worker saw last (for logs and figures; written by the worker only)."""

    map: MapSnapshot | None = None
    clearance: Clearance | None = None  # at the job's t_now
    clearance_t: float = math.nan
    checks: int = 0
    plans: dict[str, int] = field(default_factory=lambda: {"local": 0, "global": 0, "blocked": 0})
    late: int = 0  # plans dropped because the loop had passed their splice time
    stale_q: int = 0  # clouds whose time was outside the joint history
    last_plan: Plan | None = None
    # Plans the loop took: (kind, job's t_now, loop's t when taken, t_splice, wall s from the
    # job's post to the take); trajectory times of the running trajectory.
    taken: list[tuple[str, float, float, float, float]] = field(default_factory=list)
    map_s: list[float] = field(default_factory=list)  # per cloud
    check_s: list[float] = field(default_factory=list)  # per check (replanning included)


def _yield_gil() -> None:
    time.sleep(0)  # releases the GIL: a waiting control loop runs now


class ObstacleMonitor:
    def __init__(self, cell: CellDescription, limits: JointLimits, tcps: Sequence[Tcp] = (None, None),
                 config: MonitorConfig | None = None) -> None:
        self.cfg = cfg = config or MonitorConfig()
        # Everything below is the worker's: its own Pinocchio model and data.
        self.kin = CellKinematics(cell)
        self.geometry = ArmGeometry(self.kin, cfg.held, tcps)
        self.query = DistanceQuery(self.geometry)
        self.map = OccupancyMap(cfg.region, cfg.resolution, cfg.floor, cfg.min_points, cfg.keep,
                                SelfFilter(ArmGeometry(self.kin, cfg.held, tcps), cfg.self_margin))
        self.replanner = Replanner(self.kin, limits, self.query, tcps, cfg.replan)
        self.status = MonitorStatus()
        self.lead = cfg.lead
        # Shared references: each written by one side, read by the other.
        self._job: _Job | None = None
        self._cloud: _Cloud | None = None
        self._out: tuple[int, _Job, Plan] | None = None
        self._verdict: tuple[_Job, Plan | None, int] | None = None  # the last check: job, outcome, plan seq
        self._checked_event = threading.Event()
        self._history: deque[tuple[float, Array]] = deque(maxlen=cfg.history)
        self._cloud_seq = 0
        # Worker-only state.
        self._mapped = 0
        self._seq = 0
        self._checked: Trajectory | None = None
        self._checked_map: MapSnapshot | None = None
        self._last_check = -math.inf
        self._late_seen = 0
        self._plan_s: float | None = None  # running mean of a local plan's compute time
        self._plans_timed = 0
        # Loop-only state.
        self._taken = 0
        self._switch: float | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None  # the worker's crash, if any (it then stops)

    # --- the loop's side: never blocks ---------------------------------------------------------

    def record(self, t_ctrl: float, q: Array) -> None:
        """The arms' joints at controller time t_ctrl (every cycle): the self-filter's history.
        Time going backwards (a controller restarted) starts a new history."""
        h = self._history
        if h and t_ctrl < h[-1][0]:
            h.clear()
        h.append((float(t_ctrl), np.array(q, dtype=float)))

    def update(self, points: Array, t_ctrl: float) -> None:
        """The newest cloud ((N, 3) world points taken at controller time t_ctrl)."""
        self._cloud_seq += 1
        self._cloud = _Cloud(self._cloud_seq, float(t_ctrl), np.asarray(points))
        self._wake.set()

    def check(self, traj: Trajectory, t_now: float, rel: Array | None = None) -> Plan | None:
        """Hand the worker the running trajectory at trajectory time t_now (the cycle being
        commanded); return a plan for this trajectory if one is ready (once)."""
        job = self._job
        if job is None or job.traj is not traj or t_now - job.t_now >= 0.5 * self.cfg.check_period:
            self._job = _Job(traj, float(t_now), rel)
            self._wake.set()
        out = self._out
        if out is None or out[0] <= self._taken:
            return None
        self._taken = out[0]
        seq, base, plan = out
        if base.traj is not traj:
            return None
        if plan.kind != "blocked" and plan.t_splice <= t_now:
            self.status.late += 1  # the worker sees it and splices further ahead next time
            return None
        self.status.taken.append((plan.kind, base.t_now, float(t_now), plan.t_splice,
                                  time.perf_counter() - base.posted))
        return plan

    def assess(self, traj: Trajectory, rel: Array | None = None, t: float = 0.0, timeout: float = 5.0,
               now: float | None = None, search: bool = True) -> tuple[bool, Plan | None]:
        """Check `traj` from trajectory time t (no lead: the arms are at rest there) against the
        current map and wait for the answer: (checked, plan). checked False: no map yet (or the
        worker did not answer within `timeout` s of wall time); plan None: the path is clear.
        `search` False: the conflict check alone (a blocked plan, no detour searched; cheap, for
        waiting on a path to clear). Between runs only (it blocks)."""
        job = _Job(traj, float(t), rel, lead=0.0, search=search)
        self._checked_event.clear()
        self._job = job
        if self._thread is None:
            self.step(force=True, now=now)
        else:
            self._wake.set()
            end = time.monotonic() + timeout
            while (v := self._verdict) is None or v[0] is not job:
                left = end - time.monotonic()
                if left <= 0 or self.error is not None or self.map.snapshot is None:
                    return False, None
                self._checked_event.wait(min(left, 0.05))
                self._checked_event.clear()
        if self._job is job:  # answered (or not): the worker must not search it again on every new map
            self._job = None
        v = self._verdict
        if v is None or v[0] is not job:
            return False, None
        self._taken = max(self._taken, v[2])  # the answer is handed back here, not by check()
        return True, v[1]

    def idle(self) -> None:
        """The loop's run ended: nothing to check until the next check() or assess()."""
        self._job = None

    # --- the worker ----------------------------------------------------------------------------

    def start(self) -> ObstacleMonitor:
        if self._thread is None:
            if self.cfg.switch_interval is not None:
                self._switch = sys.getswitchinterval()
                sys.setswitchinterval(self.cfg.switch_interval)
            self.replanner.pause = _yield_gil
            self._thread = threading.Thread(target=self._run, name="obstacle-monitor", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
            if self._switch is not None:
                sys.setswitchinterval(self._switch)
                self._switch = None

    def __enter__(self) -> ObstacleMonitor:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._wake.wait(self.cfg.check_period)
                self._wake.clear()
                if not self._stop.is_set():
                    self.step()
        except BaseException as e:
            self.error = e

    def q_at(self, t: float) -> Array | None:
        """Joints at controller time t from the history (linear between records, nearest outside)."""
        hist = list(self._history)  # one C-level copy: consistent even while the loop appends
        if not hist:
            return None
        ts = [h[0] for h in hist]
        i = bisect.bisect_left(ts, t)
        if i == 0 or i == len(hist):
            if not (ts[0] - 1e-9 <= t <= ts[-1] + 1e-9):
                self.status.stale_q += 1
            return hist[0][1] if i == 0 else hist[-1][1]
        (t0, q0), (t1, q1) = hist[i - 1], hist[i]
        f = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        return q0 + (q1 - q0) * f

    def step(self, force: bool = False, now: float | None = None) -> Plan | None:
        """One worker pass: map a new cloud, then check (and replan) if due. Synchronous; the
        worker thread calls it, tests may too (`force`: ignore the check period). `now`: the
        clock of the check period (a synchronous loop passes controller time; None: the wall
        clock, monotonic)."""
        cloud = self._cloud
        if cloud is not None and cloud.seq != self._mapped:
            t0 = time.perf_counter()
            q = self.q_at(cloud.t)
            _yield_gil()
            self.map.insert(cloud.points, cloud.t, q)
            _yield_gil()
            self._mapped = cloud.seq
            self.status.map_s.append(time.perf_counter() - t0)
            self.status.map = self.map.snapshot
        job, snap = self._job, self.map.snapshot
        if job is None or snap is None:
            return None
        now = time.monotonic() if now is None else now
        changed = snap is not self._checked_map or job.traj is not self._checked
        # (a clock that went backwards, a new run on controller time after a restart: due)
        if not force and (not changed or 0.0 <= now - self._last_check < self.cfg.check_period):
            return None  # same map, same trajectory: the same answer; and 10 Hz at most
        self._last_check, self._checked, self._checked_map = now, job.traj, snap
        t0 = time.perf_counter()
        plan = self._check(job, snap)
        self.status.check_s.append(time.perf_counter() - t0)
        self.status.checks += 1
        if plan is not None:
            self.status.plans[plan.kind] += 1
            self.status.last_plan = plan
            self._seq += 1
            self._out = (self._seq, job, plan)
        self._verdict = (job, plan, self._seq)
        self._checked_event.set()
        return plan

    def _check(self, job: _Job, snap: MapSnapshot) -> Plan | None:
        late = self.status.late
        if late > self._late_seen:  # the loop dropped a late plan: splice further ahead
            self._late_seen = late
            self.lead = min(2.0 * self.lead, 1.0)
        q_now = job.traj.sample(job.t_now)[0]
        self.status.clearance = self.query.clearance(snap, q_now)
        self.status.clearance_t = job.t_now
        if job.lead is not None:  # assess(): from rest, no lead, no lead bookkeeping
            return self._from_rest(job, snap)
        # The worker thread: the loop has moved on since it posted the job (the job is renewed
        # every half check period, and the worker picks it up when it wakes): splice ahead of where
        # the loop is now (trajectory time runs about as the wall clock). Synchronous: exact.
        t_base = job.t_now + (time.perf_counter() - job.posted if self._thread is not None else 0.0)
        t_s = t_base + self.lead
        if t_s >= job.traj.duration:
            return None
        plan = self.replanner.local(snap, job.traj, t_s, job.rel)
        if plan is not None and plan.kind == "local" and self._thread is not None:  # real time: the loop
            # moves on while the worker plans (synchronous step() calls: it waits). The first plan
            # (cold caches, lazy imports) does not count.
            if self._plans_timed:
                self._plan_s = plan.compute_s if self._plan_s is None else 0.7 * self._plan_s + 0.3 * plan.compute_s
            self._plans_timed += 1
        # Back towards `lead` after a late plan, but never below twice what a local plan takes here.
        self.lead = max(self.cfg.lead, 2.0 * (self._plan_s or 0.0), 0.9 * self.lead)
        if plan is None or plan.kind != "blocked":
            return plan
        t_g = t_base + max(self.cfg.global_lead, self.lead)
        if self.cfg.use_global and plan.conflict is not None and plan.conflict[0] > 0.0 and t_g < job.traj.duration:
            # The global search splices later: only if the arms are still short of the conflict then.
            if plan.conflict[0] > self._travel(job.traj, t_s, t_g):
                full = self.replanner.full(snap, job.traj, t_g, job.rel)
                if full is not None and full.kind == "global":
                    return full
        return plan

    def _from_rest(self, job: _Job, snap: MapSnapshot) -> Plan | None:
        """A new plan from rest: clear, a local detour (also with a ramp short enough for a near
        conflict: at rest a tight bend costs no speed), else the global search (no hurry: the arms
        wait), else blocked. Without `search`: the conflict check alone."""
        if not job.search:
            return self.replanner.blocked(snap, job.traj, job.t_now)
        plan = self.replanner.local(snap, job.traj, job.t_now, job.rel)
        if plan is None or plan.kind != "blocked" or plan.conflict is None or plan.conflict[0] <= 0.0:
            return plan
        rc = self.replanner.cfg
        short = max(plan.conflict[0] - rc.pad, 0.03)
        if short < rc.ramp:
            near = self.replanner.local(snap, job.traj, job.t_now, job.rel, ramps=(short,))
            if near is not None and near.kind == "local":
                return near
        if not self.cfg.use_global:
            return plan
        full = self.replanner.full(snap, job.traj, job.t_now, job.rel)
        return full if full is not None and full.kind == "global" else plan

    def _travel(self, traj: Trajectory, t0: float, t1: float, n: int = 24) -> float:
        """Left-TCP path length between trajectory times t0 and t1."""
        arm = self.kin.arms[0]
        p = np.array([self.kin.fk(arm.name, traj.sample(float(t))[0][arm.q_slice], self.replanner.tcps[0])[:3, 3]
                      for t in np.linspace(t0, t1, n)])
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
