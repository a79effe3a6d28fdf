"""Run one scenario: an emulator process on a leased loopback /24, the dual-arm controller
(own backend, PC-side reverse servers on the lease's .1, so parallel runs never share a port),
the seed, the task with its faults, then the oracles on the run record.

``run(scenario, seed=0, record=None, viz=False, clock=None) -> dict``: the report (scenario,
seed, clock, passed, wall_s, oracles: [{name, ok, figure}], faults, error).

Clocks. ``lockstep`` (the default): the cell runs on virtual time paced by the controller
(controller.lockstep), the faults are added while the cell is held, timed from the trigger
cycle in cell time (``at``), so a scenario replays identically with the same seed and the 5 s
lockouts cost no wall time. ``realtime``: the cell on the wall clock, faults added from a
thread when the carry reaches the trigger (the timing then depends on the host).
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
from typing import Any

import numpy as np
from urhil.controller.dual import DualArmController
from urhil.controller.hal import HalError, make_backend
from urhil.controller.kinematics import CellKinematics
from urhil.controller.supervisor import RecoveryError
from urhil.controller.tasks import CarryTask, standard_carry
from urhil.emulator.process import EmulatorProcess, SubnetLease, start
from urhil.models.cell import dual_cell
from urhil.scenarios.base import RunRecord, Scenario
from urhil.scenarios.library import get
from urhil.scenarios.tasks import collision_goal

log = logging.getLogger(__name__)
ARMS = ("left", "right")
LOCKSTEP_START = 63.0  # s controller time of the first run (lockstep): setup ends near 61 s (boot at 60 s)
LOCKSTEP_STALL = 30.0  # s of wall time an obstacle cell waits for the controller's answer (default 2;
# not for the other scenarios: a restarted arm's lockstep client is given up on after the default)
INJECT_LEAD = 0.04  # s of cell time from the trigger cycle to the injection (lockstep, >= 2 cycles)


def _obstacle_parts(sc: Scenario, lease: SubnetLease, clock: str) -> dict[str, Any]:
    """The controller's obstacle monitor and cloud feed (built before the cell runs: a lockstep cell
    runs freely until the controller connects, and building the monitor's models takes wall time)."""
    if sc.obstacles is None:
        return {}
    from urhil.controller.config import obstacles_from_dict
    from urhil.controller.perception.feed import CloudFeed

    spec = dict(sc.obstacles)
    spec.setdefault("cloud", f"{lease.host(2)}:30010")  # the cell's first sensor: the first arm's address
    ob = obstacles_from_dict(spec, lease.host(2))
    mon = ob.monitor(dual_cell(sc.model))
    return {"obstacles": mon, "clouds": CloudFeed(mon, ob.host, ob.port, lockstep=clock == "lockstep",
                                                  latency=ob.latency), "obstacle_wait": ob.wait}


def _cell_file(sc: Scenario, lease: SubnetLease, task: CarryTask) -> str:
    """A cell file: both arms booted at the task's start (the joint move there is set-up, not
    what a scenario tests, and cost a third of a scenario's time), the scenario's objects there
    from the first cycle (no world rebuild while a lockstep cell runs freely before the
    controller connects)."""
    import os
    import tempfile

    import yaml

    arms = [{"host": lease.host(2 + i), "initial_q": [float(v) for v in task.q_start[6 * i:6 * i + 6]]}
            for i in range(len(ARMS))]
    fd, path = tempfile.mkstemp(prefix="urhil-scenario-", suffix=".yaml")
    with os.fdopen(fd, "w") as f:
        yaml.safe_dump({"arms": arms, "objects": [dict(o) for o in sc.objects]}, f)
    return path


def _controller(emu: EmulatorProcess, lease: SubnetLease, sc: Scenario, clock: str, kin: CellKinematics,
                kw: dict[str, Any] | None = None) -> DualArmController:
    ls = clock == "lockstep"
    bs = [make_backend("own", name, emu.endpoints[name], index=i, pc_host=lease.host(1), lockstep=ls)
          for i, name in enumerate(ARMS)]
    return DualArmController(bs, kin, emulated=True, auto_unlock=True, record=True, stale_after=sc.stale_after,
                             lockstep=ls, lockstep_start=LOCKSTEP_START if ls else None, **(kw or {}))


def _observe(c: DualArmController, rec: RunRecord) -> None:
    """Keep every state's (seq, controller time, arrival) and every primary message per arm."""
    for b in c.backends:
        name = b.name
        rec.states[name] = []
        rec.messages[name] = []
        states, msgs = rec.states[name], rec.messages[name]

        def on_state(st, _states=states, _fwd=c.sync.on_state) -> None:
            _states.append((st.seq, st.t_ctrl, st.t_host))
            _fwd(st)

        b.set_listener(on_state, c.sync.on_link)
        b.driver.primary.on_message = msgs.append  # type: ignore[attr-defined]


class _Trigger:
    """Adds the scenario's faults and pushes once the carry reaches ``sc.trigger`` s of trajectory
    time (the controller's per-cycle hook). Lockstep: at once, while the cell is held, at a cell
    cycle fixed by the trigger; real time: from a thread, so the HTTP call never delays the loop."""

    def __init__(self, sc: Scenario, emu: EmulatorProcess, c: DualArmController, rec: RunRecord) -> None:
        self.sc, self.emu, self.c, self.rec = sc, emu, c, rec
        self.fired = False
        self.cell_offset = 0.0
        if rec.lockstep:  # controller time - cell time (the fault schedule's clock), read once
            st = emu.control.status()
            self.cell_offset = st["arms"]["left"]["time"] - st["cycle"] * st["period"]

    def ctrl_now(self) -> float:
        return self.c.sync.clocks[0].to_ctrl(time.perf_counter())

    def inject(self, t_ctrl: float) -> None:
        rec, lockstep = self.rec, self.rec.lockstep
        rec.injected_at = time.perf_counter()
        rec.injected_ctrl = t_ctrl
        for p in self.sc.pushes:  # lockstep: the held cell starts the motion at the cycle in hand (t_ctrl)
            move = {k: v for k, v in p.items() if k != "name"}
            lo = t_ctrl if lockstep else self.ctrl_now()
            self.emu.control.move_object(p["name"], **move)
            rec.pushes.append((dict(p), lo, t_ctrl if lockstep else self.ctrl_now()))
        specs = [dict(f) for f in self.sc.faults]
        if lockstep:  # a cycle fixed by the trigger, however long this request takes
            at = round(t_ctrl - self.cell_offset + INJECT_LEAD, 9)
            specs = [{**f, "at": at} for f in specs]
        if specs:
            rec.injected_ids = self.emu.control.add_faults(specs)

    def on_cycle(self, cycle: int, t: float) -> None:
        st = self.c.sync.latest(0)
        t_ctrl = st.t_ctrl if st is not None else 0.0
        if cycle == 1:
            self.rec.run_starts.append(time.perf_counter())
            self.rec.run_starts_ctrl.append(t_ctrl)
        if not self.fired and t >= self.sc.trigger:
            self.fired = True
            if self.rec.lockstep:
                self.inject(t_ctrl)  # the cell is at most one cycle on: the faults start at ``at``
            else:
                threading.Thread(target=self.inject, args=(t_ctrl,), daemon=True).start()


def _perform(sc: Scenario, c: DualArmController, rec: RunRecord) -> None:
    """The scenario's task, its outcome in the record (an exception is the record's error)."""
    try:
        if sc.task == "carry":
            task = rec.task
            rec.result = c.carry([task.goal], rel=task.rel, tcp_speed=sc.tcp_speed, max_recoveries=sc.max_recoveries)
            rec.runs = rec.result.runs
        elif sc.task == "collide":
            goal = collision_goal(c.kin, c.q())
            rec.runs = [c.joint_move(goal, 0.2, 0.2)]
        else:
            raise ValueError(f"unknown task {sc.task!r}")
    except Exception as e:
        rec.error = f"{type(e).__name__}: {e}"
        log.info("task raised: %s", traceback.format_exc())


def _obstacle_stats(c: DualArmController) -> dict[str, Any]:
    if c.obstacles is None:
        return {}
    st = c.obstacles.status
    return {"checks": st.checks, "plans": dict(st.plans), "late": st.late,
            "clouds_mapped": len(st.map_s), "stale_q": st.stale_q,
            "feed_taken": c.clouds.taken if c.clouds else 0,
            "feed_late": c.clouds.late if c.clouds else 0,
            "map_ms_median": float(np.median(st.map_s) * 1e3) if st.map_s else None,
            "check_ms_median": float(np.median(st.check_s) * 1e3) if st.check_s else None}


def _run_task(sc: Scenario, emu: EmulatorProcess, c: DualArmController, rec: RunRecord) -> None:
    recover = c.recover
    c.recover = lambda timeout=sc.recover_timeout: recover(timeout)  # type: ignore[method-assign]
    c.move_to(rec.task.q_start)
    rec.commands_from = len(c.commands)
    assert c.supervisor is not None
    n_faults = len(c.supervisor.faults)
    c.on_cycle = _Trigger(sc, emu, c, rec).on_cycle
    rec.t_task_start = time.perf_counter()
    try:
        _perform(sc, c, rec)
    finally:
        c.on_cycle = None
        rec.t_task_end = time.perf_counter()
        rec.faults = list(c.supervisor.faults[n_faults:])
        rec.obstacle_stats = _obstacle_stats(c)
    try:  # trace beyond the end, for the oracles' windows
        c.clock.advance(1.0, "the trace after the task")
    except Exception as e:
        log.info("no trace after the task: %s", e)
    try:
        rec.final_q = c.q()
    except Exception:
        rec.final_q = None


def execute(sc: Scenario, seed: int = 0, record: str | None = None, viz: bool = False,
            clock: str | None = None) -> RunRecord:
    """Run ``sc`` and return its record (the emulator is stopped before this returns)."""
    clock = clock or sc.clock
    lease = SubnetLease.acquire()
    kin = CellKinematics(dual_cell(sc.model))
    task = standard_carry(kin, sc.length)
    cell_file = _cell_file(sc, lease, task)
    args = ["--model", sc.model, "--boot", "running", "--clock", clock, "--config", cell_file, *sc.emulator_args]
    if clock == "lockstep" and sc.obstacles:  # a global replan inside one held cycle takes 1.5-2 s here
        args += ["--lockstep-stall", str(LOCKSTEP_STALL)]
    if record:
        args += ["--record", record]
    if viz:
        args += ["--viz"]
    emu = None
    c = None
    try:
        obstacle_kw = _obstacle_parts(sc, lease, clock)
        emu = start(*args)
        emu.control.set_fault_seed(seed)
        c = _controller(emu, lease, sc, clock, kin, obstacle_kw)
        rec = RunRecord(sc, seed, c, task, clock)
        _observe(c, rec)
        c.connect()
        _run_task(sc, emu, c, rec)
        rec.fault_log = emu.control.fault_log()
        t0 = min((r.t_ctrl_start for r in rec.runs), default=0.0) - 1.0
        for a in ARMS:
            tr = emu.control.trace(a, t0, cycles=True)
            rec.traces[a], rec.trace_cycles[a] = [(t, q) for t, q, _ in tr], [k for _, _, k in tr]
        return rec
    finally:
        if c is not None:
            try:
                c.close()
            except Exception:
                pass
        if emu is not None:
            emu.stop()
        import os

        os.unlink(cell_file)
        lease.release()


def evaluate(rec: RunRecord) -> list[dict[str, Any]]:
    out = []
    for o in rec.scenario.oracles:
        try:
            v = o.check(rec)
            out.append({"name": o.name, "ok": bool(v.ok), "figure": v.figure})
        except Exception as e:
            out.append({"name": o.name, "ok": False, "figure": f"error: {type(e).__name__}: {e}"})
    return out


def void(rec: RunRecord) -> str | None:
    """Why a run says nothing about the scenario: a fault before the injection (on a loaded
    machine the real-time cell or the loop stalls now and then), or a setup that failed."""
    if rec.injected_at is None:
        return f"faults never injected ({rec.error or 'the carry did not get that far'})"
    if getattr(rec, "lockstep", False):  # no host timing: a fault before the injection is a finding
        return None
    early = [f for f in rec.faults if f.news_at < rec.injected_at]
    if early:
        return f"{early[0].arm}: {early[0].kind} ({early[0].detail}) before the injection"
    return None


def run(scenario: Scenario | str, seed: int = 0, record: str | None = None, viz: bool = False,
        attempts: int | None = None, clock: str | None = None) -> dict[str, Any]:
    """Run and judge ``scenario``. On the real-time clock a void run (see ``void``: the host
    stalled before the injection) is repeated, up to ``attempts`` (default 3); on the lockstep
    clock a run is never repeated (default 1): the host's timing cannot void it, so a run that
    went wrong is a finding."""
    sc = get(scenario) if isinstance(scenario, str) else scenario
    clock = clock or sc.clock
    attempts = attempts if attempts is not None else 1 if clock == "lockstep" else 3
    t0 = time.monotonic()
    voided = []
    for _ in range(attempts):
        try:
            rec = execute(sc, seed, record, viz, clock)
        except (HalError, RecoveryError) as e:  # setup (connect, move to the start) failed: nothing injected yet
            voided.append(f"setup: {e}")
            continue
        why = void(rec)
        if why is None:
            break
        voided.append(why)
    else:
        return {"scenario": sc.name, "seed": seed, "clock": clock, "passed": False,
                "wall_s": round(time.monotonic() - t0, 2),
                "oracles": [{"name": "run not void", "ok": False, "figure": "; ".join(voided)}],
                "error": voided[-1], "faults": [], "recoveries": 0, "voided": voided}
    verdicts = evaluate(rec)
    return {
        "scenario": sc.name, "seed": seed, "clock": clock, "passed": all(v["ok"] for v in verdicts),
        "voided": voided,
        "wall_s": round(time.monotonic() - t0, 2), "oracles": verdicts, "error": rec.error,
        "faults": [str(f) for f in rec.faults],
        "recoveries": rec.result.recoveries if rec.result else 0,
        **({"obstacles": obstacle_figures(rec)} if sc.obstacles is not None else {}),
    }


def obstacle_figures(rec: RunRecord) -> dict[str, Any]:
    """Replans the loop took (kind, when, how long after the check that found the conflict),
    obstacle stops, and the monitor's counts."""
    dt = rec.c.period
    taken = [x for r in rec.runs for x in r.taken]
    out: dict[str, Any] = {
        "replans": {k: sum(1 for x in taken if x[0] == k) for k in ("local", "global", "blocked")},
        "obstacle_stops": rec.result.obstacle_stops if rec.result else 0,
        # check -> splice as the loop saw it: trajectory time from the job the worker checked to
        # the cycle that took the plan (cycles), the wall time between the two, and the splice lead
        "loop_latency": [{"kind": k, "cycles": round((t_take - t_job) / dt), "wall_ms": round(w * 1e3, 2),
                          "splice_ahead_ms": round((t_s - t_take) * 1e3, 1)} for k, t_job, t_take, t_s, w in taken],
        **rec.obstacle_stats,
    }
    if rec.result is not None and rec.result.reason:
        out["reason"] = rec.result.reason
    return out


def format_report(rep: dict[str, Any]) -> str:
    w = max([len(v["name"]) for v in rep["oracles"]] + [6])
    lines = [f"scenario {rep['scenario']} (seed {rep['seed']}, {rep.get('clock', 'lockstep')} clock): "
             f"{'PASS' if rep['passed'] else 'FAIL'} "
             f"in {rep['wall_s']:.1f} s; faults seen: {', '.join(rep['faults']) or 'none'}; "
             f"recoveries {rep['recoveries']}"]
    for v in rep.get("voided", []):
        lines.append(f"  void run repeated: {v}")
    if rep["error"]:
        lines.append(f"  task error: {rep['error']}")
    for v in rep["oracles"]:
        lines.append(f"  {'ok  ' if v['ok'] else 'FAIL'} {v['name']:<{w}}  {v['figure']}")
    if "obstacles" in rep:
        lines.append(f"  obstacles: {rep['obstacles']}")
    return "\n".join(lines)
