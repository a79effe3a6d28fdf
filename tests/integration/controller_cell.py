"""Helpers for the controller tests: an emulated cell, a controller on it; the standard carry
and the relative pose figures live in ``scenarios.tasks``."""

from __future__ import annotations

import random
import socket
import threading
import time

from urhil.controller.dual import DualArmController
from urhil.controller.hal import make_backend
from urhil.controller.kinematics import CellKinematics
from urhil.controller.motion import check
from urhil.controller.tasks import CarryTask, pose, standard_carry  # noqa: F401 - re-exported
from urhil.models.cell import dual_cell
from urhil.scenarios.tasks import relative_errors  # noqa: F401 - re-exported

MODELS = ["ur10e", "ur10"]

# m: the 95th percentile of the relative pose error of a real-time carry on ur_rtde. Idle host
# 0.25-0.34 mm; beside the other xdist worker's lockstep scenarios CI saw 1.03-1.20 mm (late
# states: ur_rtde's receive interface shares the controller's process). A stream a cycle out of
# step costs ~0.5 mm at 0.25 m/s, a held arm in a stop 8 mm: 1.5 mm still tells those apart.
UR_RTDE_P95 = 1.5e-3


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


def carry_with_protective_stop(c: DualArmController, emu, task: CarryTask, arm: str,
                               after: float = 0.6, **carry_kw):
    """The standard carry with a protective stop on ``arm`` once the trajectory passes ``after``
    seconds (injected through the emulator's control endpoint, off the loop's thread); returns
    the CarryResult after asserting the supervisor named that arm and kind first."""
    fired = threading.Event()

    def hook(cycle: int, t: float) -> None:
        if not fired.is_set() and t > after:
            fired.set()
            threading.Thread(target=emu.control.safety, args=(arm, "protective_stop")).start()

    c.on_cycle = hook
    try:
        res = c.carry([task.goal], rel=task.rel, **carry_kw)
    finally:
        c.on_cycle = None
    assert fired.is_set() and res.faults
    assert (res.faults[0].arm, res.faults[0].kind) == (arm, "protective_stop")
    return res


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
