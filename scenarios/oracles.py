"""Oracles: checks on a run record (``scenarios.runner.RunRecord``) that return a ``Verdict``.

Each factory takes its bounds and returns an ``Oracle``; the figure says what was measured.
Physics figures come from the emulator's trace (what the arms did), not from the controller's
view of it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

import numpy as np
from urhil.controller.motion import check
from urhil.controller.supervisor import Fault
from urhil.scenarios.base import Oracle, Verdict
from urhil.scenarios.tasks import REST_SPEED, relative_errors

COLLISION_CODE = 153
HOLD_AFTER = 0.3  # s an arm must stay at rest after it stopped
# rad/s, every joint: the braking is over (the lockstep stop oracle). Then the physics' position
# servo settles the tracking lag the braking left, below 0.008 rad/s for some 80 ms more (at the
# real-time oracle's REST_SPEED of 0.002 rad/s): not motion a stop must end.
STOPPED_SPEED = 0.01


def _first_fault(rec, arm: str | None = None) -> Fault | None:
    for f in rec.faults:
        if arm is None or f.arm == arm:
            return f
    return None


def fault_reported(arm: str, kinds: Iterable[str]) -> Oracle:
    """The supervisor's first fault names this arm ("*": either) and one of these kinds."""
    kinds = frozenset(kinds)

    def f(rec) -> Verdict:
        if not rec.faults:
            return Verdict(False, f"no fault reported (want {arm}: {'/'.join(sorted(kinds))})")
        x = rec.faults[0]
        return Verdict(arm in (x.arm, "*") and x.kind in kinds, f"{x.arm}: {x.kind} ({x.detail}); "
                       f"want {arm}: {'/'.join(sorted(kinds))}")

    return Oracle(f"fault reported: {arm} {'/'.join(sorted(kinds))}", f)


def no_fault() -> Oracle:
    """The fault does not stop the carry: the supervisor saw nothing."""
    def f(rec) -> Verdict:
        return Verdict(not rec.faults, f"{len(rec.faults)} faults" + (f" (first {rec.faults[0].kind} on "
                                                                      f"{rec.faults[0].arm})" if rec.faults else ""))

    return Oracle("no supervisor fault", f)


def rest_lag(trace: list[tuple[float, list[float]]], t_from: float, cycles: int | None, period: float,
             speed: float = REST_SPEED) -> float | None:
    """Seconds from the first sample at ``t_from`` until every joint stays below ``speed`` (rad/s),
    over the next ``cycles`` samples (None: to the end). Counted in samples (one per cycle) rather
    than in the trace's times, which a controller restart sets back and a clock drift stretches."""
    i0 = next((k for k, (t, _) in enumerate(trace) if t >= t_from), None)
    if i0 is None:
        return None
    q = np.array([s[1] for s in trace[i0:None if cycles is None else i0 + cycles + 1]])
    if len(q) < 3:
        return None
    moving = np.nonzero(np.max(np.abs(np.diff(q, axis=0)), axis=1) / period > speed)[0]
    if len(moving) == 0:
        return 0.0
    k = int(moving[-1]) + 1
    return k * period if k < len(q) - 1 else None


def speed_at(trace: list[tuple[float, list[float]]], t: float, period: float) -> float | None:
    """The fastest joint's speed (rad/s) over the cycle that ends at the first sample at ``t``."""
    i = next((k for k, (ts, _) in enumerate(trace) if ts >= t), None)
    if i is None or i == 0:
        return None
    return float(np.max(np.abs(np.subtract(trace[i][1], trace[i - 1][1])))) / period


def both_stopped_within(ms: float, arms: tuple[str, ...] = ("left", "right"),
                        decel: Mapping[str, float] | None = None, lockstep_ms: float | None = None,
                        delay: Mapping[str, float] | None = None) -> Oracle:
    """Both arms stopped (physics trace) soon after the first fault's news, and staying stopped
    for ``HOLD_AFTER`` s more (or until the next run started, if sooner).

    Lockstep (controller time: the same figure on any host), ``decel`` given: each arm's braking
    is over (every joint below ``STOPPED_SPEED``) within its braking time plus one cycle, the
    braking time being its fastest joint's speed at the news over ``decel[arm]``, the deceleration
    of the stop that arm gets (rad/s²), plus ``delay[arm]`` (s) where the fault itself holds the
    stop back (a stale limit's news is the last state seen, the stop follows once it is that
    late; a latency on the command socket delays the hold). ``lockstep_ms`` instead: within that
    many ms. Real time: at rest (``REST_SPEED``) within ``ms`` of the news (the host's stalls add
    to it)."""
    def bounds(rec, t_news: dict[str, float], period: float) -> dict[str, float]:
        if not rec.lockstep:
            return {a: ms * 1e-3 for a in arms}
        if decel is None:
            return {a: (lockstep_ms if lockstep_ms is not None else ms) * 1e-3 for a in arms}
        out = {}
        for arm in arms:
            v = speed_at(rec.traces[arm], t_news[arm], period)
            out[arm] = math.inf if v is None else v / decel[arm] + period + (delay or {}).get(arm, 0.0)
        return out

    def f(rec) -> Verdict:
        x = _first_fault(rec)
        if x is None:
            return Verdict(False, "no fault to stop on")
        period = rec.c.period
        lockstep = rec.lockstep  # lockstep: no host time, controller time throughout
        t0 = rec.news_ctrl(x) if lockstep else x.news_at
        nxt = [t for t in (rec.run_starts_ctrl if lockstep else rec.run_starts) if t > t0]
        t_news = {a: t0 if lockstep else rec.c.sync.clocks[k].to_ctrl(x.news_at)
                  for k, a in enumerate(("left", "right")) if a in arms}
        bound = bounds(rec, t_news, period)
        speed = STOPPED_SPEED if lockstep else REST_SPEED
        lags = {}
        for arm in arms:
            # the recovery may power up (brake release) later
            cycles = int((min(bound[arm], 10.0) + HOLD_AFTER) / period)
            if nxt:
                cycles = min(cycles, int((nxt[0] - t0) / period))
            t = rest_lag(rec.traces[arm], t_news[arm], cycles, period, speed)
            lags[arm] = None if t is None else t
        ok = all(v is not None and v <= bound[a] + 1e-9 for a, v in lags.items())
        fig = ", ".join(f"{a} {'moving' if v is None else f'{v * 1e3:.0f} ms'} (bound {bound[a] * 1e3:.1f} ms)"
                        for a, v in lags.items())
        what = "braking over" if lockstep else "at rest"
        return Verdict(ok, f"{what} after the news: {fig}")

    what = "both arms" if len(arms) == 2 else " and ".join(arms)
    how = "within their braking time + 1 cycle" if decel is not None else f"within {lockstep_ms or ms:.0f} ms"
    return Oracle(f"{what} stopped {how}", f)


def _bound(rec, lockstep: tuple[float, float], realtime: tuple[float, float] | None) -> tuple[float, float]:
    return lockstep if rec.lockstep or realtime is None else realtime


def relative_pose_error(max_mm: float, max_deg: float, min_samples: int = 100, stopped: bool = False,
                        realtime: tuple[float, float] | None = None) -> Oracle:
    """Physics relative pose error over every carry run that ran to its end (undisturbed motion;
    for faults that do not stop the carry, the motion under the fault); ``stopped``: also the runs
    the controller itself stopped along the path (an obstacle), whose stop must keep the pose too.
    ``realtime``: the (mm, deg) bound on the real-time clock, if not the lockstep one."""
    def f(rec) -> Verdict:
        bound_mm, bound_deg = _bound(rec, (max_mm, max_deg), realtime)
        dps, drs = [], []
        for r in rec.runs:
            if (r.completed or (stopped and getattr(r, "blocked", None) is not None)) and r.label == "carry":
                _, dp, dr = relative_errors(rec, rec.c.kin, rec.task.rel, r.t_ctrl_start, r.t_ctrl_start + r.t_end)
                dps.append(dp)
                drs.append(dr)
        if not dps or sum(len(d) for d in dps) < min_samples:
            return Verdict(False, f"fewer than {min_samples} samples of a completed carry run")
        dp, dr = np.concatenate(dps), np.concatenate(drs)
        mm, deg = dp.max() * 1e3, math.degrees(dr.max())
        return Verdict(mm < bound_mm and deg < bound_deg, f"max {mm:.3f} mm / {deg:.4f} deg over {len(dp)} "
                       f"samples (bound {bound_mm} mm / {bound_deg} deg)")

    return Oracle(f"relative pose error < {max_mm} mm", f)


def pose_kept_through_stop(max_mm: float, max_deg: float, window: float = 1.0,
                           realtime: tuple[float, float] | None = None) -> Oracle:
    """Physics relative pose error from the last trajectory instant of the first run a fault
    stopped until ``window`` s later (both arms at rest by then; a protective stop's lockout
    holds them there): a stop that keeps the grasp. ``realtime``: as in relative_pose_error."""
    def f(rec) -> Verdict:
        bound_mm, bound_deg = _bound(rec, (max_mm, max_deg), realtime)
        r = next((r for r in rec.runs if r.fault is not None and r.label == "carry" and r.cycles), None)
        if r is None:
            return Verdict(False, "no carry run was stopped by a fault")
        t0 = r.t_ctrl_start + r.t_end
        _, dp, dr = relative_errors(rec, rec.c.kin, rec.task.rel, t0 - rec.c.period, t0 + window)
        if len(dp) < 10:
            return Verdict(False, f"only {len(dp)} samples through the stop")
        mm, deg = dp.max() * 1e3, math.degrees(dr.max())
        return Verdict(mm < bound_mm and deg < bound_deg, f"through the stop max {mm:.3f} mm / {deg:.4f} deg, "
                       f"at rest {dp[-1] * 1e3:.3f} mm (bound {bound_mm} mm / {bound_deg} deg)")

    return Oracle(f"relative pose kept through the stop < {max_mm} mm", f)


def task_completed(tol_mm: float = 2.0, min_recoveries: int = 0) -> Oracle:
    """The carry completed (after at least ``min_recoveries`` recoveries) with the left TCP at the goal."""
    def f(rec) -> Verdict:
        if rec.result is None or not rec.result.completed or rec.final_q is None:
            return Verdict(False, f"not completed ({rec.error or 'carry gave up'})")
        t_l = rec.c.kin.fk("left", rec.final_q[:6])
        d = float(np.linalg.norm(t_l[:3, 3] - rec.task.goal[:3, 3])) * 1e3
        n = rec.result.recoveries
        return Verdict(d < tol_mm and n >= min_recoveries,
                       f"completed, {n} recoveries (min {min_recoveries}), left TCP {d:.2f} mm from the goal")

    return Oracle("task completed" + (" after recovery" if min_recoveries else ""), f)


def within_limits() -> Oracle:
    """Every command the task sent was within the joint position and speed limits."""
    def f(rec) -> Verdict:
        cmds = rec.commands
        if not cmds:
            return Verdict(False, "no command was sent")
        bad = [cm for cm in cmds if check(rec.c.limits.slice(slice(6 * cm.arm, 6 * cm.arm + 6)), cm.q, cm.qd)]
        return Verdict(not bad, f"{len(bad)} of {len(cmds)} commands beyond limits")

    return Oracle("commands within limits", f)


def commands_continuous(max_gap_ms: float = 80.0) -> Oracle:
    """Within each run both arms got commands without a gap beyond ``max_gap_ms`` (below the
    robot program's 100 ms read timeout; a missed cycle is caught up by the step guard) and the
    trajectory time went back only where a new run started."""
    def f(rec) -> Verdict:
        dt = rec.c.period
        worst, back, n = 0.0, 0, 0
        per_arm: dict[int, list[float]] = {0: [], 1: []}
        for cm in rec.commands:
            per_arm[cm.arm].append(cm.t_traj)
        for ts in per_arm.values():
            a = np.array(ts)
            if len(a) < 2:
                continue
            d = np.diff(a)
            back += int(np.sum(d < -1e-9))  # a new run starts from t = dt again
            fwd = d[d > -1e-9]
            n += len(a)
            if len(fwd):
                worst = max(worst, float(fwd.max()) / dt)
        runs = len([r for r in rec.runs if r.cycles])
        ok = n > 0 and worst * dt * 1e3 <= max_gap_ms and back <= 2 * max(runs - 1, 0)
        return Verdict(ok, f"largest step {worst:.0f} cycles = {worst * dt * 1e3:.0f} ms (bound {max_gap_ms:.0f} ms), "
                       f"{back} restarts for {runs} runs, {n} commands")

    return Oracle("command log continuous", f)


def stream_no_gap(arm: str, max_gap_cycles: float = 1.5) -> Oracle:
    """The arm's RTDE stream during the task: no missing package (sequence) and no gap in its
    controller time beyond ``max_gap_cycles`` control cycles (1.5: every cycle's package came)."""
    def f(rec) -> Verdict:
        s = [x for x in rec.states[arm] if rec.t_task_start <= x[2] <= rec.t_task_end]
        if len(s) < 10:
            return Verdict(False, f"only {len(s)} states during the task")
        a = np.array(s)
        seq_gaps = int(np.sum(np.diff(a[:, 0]) != 1))
        gap = float(np.diff(a[:, 1]).max()) * 1e3
        bound = max_gap_cycles * rec.c.period * 1e3
        return Verdict(seq_gaps == 0 and gap <= bound,
                       f"{len(s)} states, {seq_gaps} sequence breaks, largest controller-time gap {gap:.1f} ms "
                       f"(bound {bound:.1f} ms)")

    return Oracle(f"{arm} RTDE stream without a gap", f)


def _collisions(rec) -> list[tuple[str, str]]:
    out = []
    for arm, msgs in rec.messages.items():
        for m in msgs:
            if getattr(m, "code", None) == COLLISION_CODE and "ollision" in getattr(m, "text", ""):
                out.append((arm, m.text))
    return out


def no_collision() -> Oracle:
    """No C153 collision report on either arm's primary interface."""
    def f(rec) -> Verdict:
        c = _collisions(rec)
        return Verdict(not c, f"{len(c)} collision reports" + (f": {c[0][0]} {c[0][1]}" if c else ""))

    return Oracle("no collision (C153)", f)


def collision_detected() -> Oracle:
    """The collision scenario: the arms' contact was reported (C153) and stopped the motion."""
    def f(rec) -> Verdict:
        c = _collisions(rec)
        stopped = bool(rec.runs) and not rec.runs[0].completed
        return Verdict(bool(c) and stopped, f"{len(c)} collision reports"
                       + (f" (first: {c[0][0]} {c[0][1]})" if c else "") + f"; move stopped: {stopped}")

    return Oracle("collision reported (C153) and move stopped", f)


def fault_injected(kind: str, min_count: int = 1) -> Oracle:
    """The emulator's fault log shows the fault acted (else a scenario checks nothing)."""
    def f(rec) -> Verdict:
        n = sum(1 for e in rec.fault_log if e["kind"] == kind and e["event"] in ("inject", "injected", "start"))
        events = sorted({e["event"] for e in rec.fault_log if e["kind"] == kind})
        return Verdict(n >= min_count, f"{n} injections of {kind} (events: {', '.join(events) or 'none'})")

    return Oracle(f"{kind} injected", f)
