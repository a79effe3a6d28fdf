"""Helpers for the controller tests: an emulated cell, a controller on it; the standard carry
and the relative pose figures live in ``scenarios.tasks``."""

from __future__ import annotations

import random
import socket
import threading
import time

import numpy as np
from urhil.controller.dual import DualArmController
from urhil.controller.hal import make_backend
from urhil.controller.kinematics import CellKinematics
from urhil.controller.motion import check
from urhil.controller.tasks import CarryTask, pose, standard_carry  # noqa: F401 - re-exported
from urhil.models.cell import dual_cell
from urhil.scenarios.tasks import REST_SPEED, relative_errors  # noqa: F401 - re-exported

MODELS = ["ur10e", "ur10"]
# Faults a late host causes on the real-time clock: a state older than stale_after, a robot
# program's 100 ms read timeout (its socket closes: control_link, the program stopped, or a
# command that no longer reaches it).
TIMING_FAULTS = {"stale", "program", "control_link", "command"}
# s: the supervisor's stale limit in the real-time smoke tests. A host stall of 250 ms makes the
# emulator re-anchor its cycle grid (emulator/clock.py): its controller time then runs that much
# behind the host's, and the controller's clock estimate (a lower envelope over 4 s of states)
# shows every state that much late until its window forgets the old offset. With a stale limit of
# 0.25 s that is a stale fault on every run for seconds (seen: 20 recoveries in a row, each state
# 250.3-251.5 ms "old", beside two busy processes). Not what these tests look at.
SMOKE_STALE_AFTER = 1.0


def all_within_limits(c: DualArmController) -> None:
    """Every command the controller sent was within its joint limits."""
    assert c.commands, "no command was sent"
    for cmd in c.commands:
        lim = c.limits.slice(slice(6 * cmd.arm, 6 * cmd.arm + 6))
        assert check(lim, cmd.q, cmd.qd) == [], f"command beyond limits at t={cmd.t_traj}"


def free_port_base(n: int = 8) -> int:
    """A base port with n free ports after it (PC-side reverse servers of both arms)."""
    rng = random.Random()
    for _ in range(50):
        base = rng.randrange(20000, 30000)  # below the ephemeral range: no outgoing socket takes it
        ok = True
        for p in range(base, base + n):
            t = socket.socket()
            try:
                t.bind(("127.0.0.1", p))
            except OSError:
                ok = False
            finally:
                t.close()
            if not ok:
                break
        if ok:
            return base
    raise RuntimeError("no free port range")


def controller_for(emu, model: str, backend: str = "own", lockstep: bool = False,
                   **kw) -> DualArmController:
    base = free_port_base()
    kin = CellKinematics(dual_cell(model))
    bs = [make_backend(backend, name, emu.endpoints[name], index=i, reverse_base=base, lockstep=lockstep)
          for i, name in enumerate(("left", "right"))]
    return DualArmController(bs, kin, lockstep=lockstep, emulated=True, auto_unlock=True, record=True, **kw)


def rest_time(trace: list[tuple[float, list[float]]], t_from: float, t_to: float) -> float | None:
    """First controller time in [t_from, t_to] from which the arm stays at rest until t_to (None:
    it does not come to rest in that window)."""
    a = np.array([[t, *q] for t, q in trace if t_from - 0.01 <= t <= t_to])
    if len(a) < 3:
        return None
    speed = np.max(np.abs(np.diff(a[:, 1:], axis=0)), axis=1) / np.diff(a[:, 0])
    moving = np.nonzero(speed > REST_SPEED)[0]
    if len(moving) == 0:
        return float(a[0, 0])
    k = int(moving[-1]) + 1
    return float(a[k, 0]) if k < len(a) - 1 else None


def rest_before_resume(emu, c: DualArmController, res, f) -> dict[str, float]:
    """Controller time each arm came to rest after fault ``f``'s stop, before the first run after
    it that got a state moved them again (asserted: both did)."""
    k_run = next(k for k, r in enumerate(res.runs) if r.fault is f)
    resumed = [r for r in res.runs[k_run + 1:] if r.cycles > 0]
    assert resumed, "no run after the fault got a state"
    other = 1 - c.names.index(f.arm)
    t_stop = c.sync.clocks[other].to_ctrl(f.stopped_at)
    rest = {a: rest_time(emu.control.trace(a, t_stop - 0.05), t_stop, resumed[0].t_ctrl_start)
            for a in c.names}
    assert all(t is not None for t in rest.values()), f"not at rest before the recovery moved it: {rest}"
    return rest  # type: ignore[return-value]


def carry_with_fault(c: DualArmController, task: CarryTask, arm: str, inject, label: str,
                     after: float = 0.6, **carry_kw):
    """The standard carry with ``inject()`` called (off the loop's thread: an HTTP call must not
    block it) once the trajectory passes ``after`` s. Returns (CarryResult, host time of the
    injection, the fault this caused: the first on ``arm`` after it). A busy host can make the
    healthy arm's state late once, a genuine stale fault: printed, tolerated."""
    injected: list[float] = []
    fired = threading.Event()

    def run_inject() -> None:
        injected.append(time.perf_counter())
        inject()

    def hook(cycle: int, t: float) -> None:
        if not fired.is_set() and t > after:
            fired.set()
            threading.Thread(target=run_inject).start()

    c.on_cycle = hook
    try:
        res = c.carry([task.goal], rel=task.rel, **carry_kw)
    finally:
        c.on_cycle = None
    assert fired.is_set() and injected, f"no fault injected: {[(r.label, r.t_end, r.fault) for r in res.runs]}"
    ours = [f for f in res.faults if f.arm == arm and f.news_at >= injected[0]]
    for f in res.faults:
        if f not in ours[:1]:
            print(f"{label}: other fault {f.arm} {f.kind} ({f.detail}) "
                  f"{(f.news_at - injected[0]) * 1e3:.0f} ms after the injection")
    assert ours, f"no fault on {arm} after the injection: {res.faults}"
    return res, injected[0], ours[0]
