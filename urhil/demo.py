"""``urhil demo``: the main job on two embedded emulated arms.

Starts the emulator (two UR10e, powered, on a free loopback /24) in its own process, as it
would run beside a real controller; the dual-arm controller (controller/) connects over TCP
only, moves both arms to the carry start, runs a bimanual carry (the left TCP 0.3 m along +y,
the right keeping its pose relative to the left), injects a protective stop on the left arm
mid-path through the emulator's control endpoint; the right arm follows the stopped left to rest
at the relative pose; recovers (5 s lockout, unlock, program restart, re-plan from where the arms
are), completes the path and reports.
"""

from __future__ import annotations

import math
import sys
import threading
import time

import numpy as np

from urhil.controller.dual import DualArmController
from urhil.controller.hal import make_backend
from urhil.controller.kinematics import CellKinematics
from urhil.controller.tasks import standard_carry
from urhil.emulator.process import EmulatorProcess, SubnetLease, start
from urhil.models.cell import dual_cell
from urhil.scenarios.tasks import relative_errors


def _errors(emu: EmulatorProcess, kin: CellKinematics, rel: np.ndarray, spans) -> tuple[np.ndarray, np.ndarray]:
    """Relative pose errors (m, rad) of the physics over controller-time spans of the left arm."""
    parts = [relative_errors(emu, kin, rel, t0, t1)[1:] for t0, t1 in spans]
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])) if parts else \
        (np.array([]), np.array([]))


def main(model: str = "ur10e") -> int:
    lease = SubnetLease.acquire()  # a loopback /24 no other cell (test run, scenario) holds
    try:
        emu = start("--model", model, "--boot", "running", "--hosts", f"{lease.host(2)},{lease.host(3)}")
    except RuntimeError as e:
        lease.release()
        print(f"urhil demo: {e}", file=sys.stderr)
        return 1
    eps, ctl = emu.endpoints, emu.control
    print(f"urhil demo: two emulated {model.upper()} arms, left at {eps['left']}, right at {eps['right']}")
    kin = CellKinematics(dual_cell(model))
    bs = [make_backend("own", name, eps[name], index=i, pc_host=lease.host(1)) for i, name in enumerate(("left", "right"))]
    c = DualArmController(bs, kin, emulated=True, auto_unlock=True, record=True)
    try:
        t = time.perf_counter()
        c.connect()
        print(f"  connected (dashboard, primary, RTDE at {1 / c.period:.0f} Hz, robot programs linked) "
              f"in {time.perf_counter() - t:.2f} s")
        task = standard_carry(kin)
        q0, rel, goal = task.q_start, task.rel, task.goal
        runs = c.move_to(q0)
        print(f"  joint move to the carry start: done ({sum(x.cycles for x in runs)} cycles, "
              f"{len(runs) - 1} recoveries)")
        fired = threading.Event()

        def inject(cycle: int, t_traj: float) -> None:
            if not fired.is_set() and t_traj > 0.7:
                fired.set()
                threading.Thread(target=ctl.safety, args=("left", "protective_stop")).start()
                print(f"  injecting a protective stop on the left arm at t = {t_traj:.3f} s of the carry")

        c.on_cycle = inject
        t = time.perf_counter()
        res = c.carry([goal], rel=rel, tcp_speed=0.25)
        c.on_cycle = None
        for f in res.faults:
            print(f"  fault on {f.arm}: {f.kind}; {f.reaction or 'the other arm held'}: its first command went "
                  f"out {f.cycles_to_stop:.3f} cycles ({(f.stopped_at - f.news_at) * 1e6:.0f} us) after the "
                  "state showing the fault arrived")
        print(f"  carry {'completed' if res.completed else 'NOT completed'} after {res.recoveries} recovery "
              f"({time.perf_counter() - t:.1f} s wall)")
        t_l = kin.fk("left", c.q()[:6])
        print(f"  left TCP {np.linalg.norm(t_l[:3, 3] - goal[:3, 3]) * 1e3:.3f} mm from the goal")
        carry_runs = [x for x in res.runs if x.completed and x.label == "carry"]
        spans = [(x.t_ctrl_start, x.t_ctrl_start + x.t_end) for x in carry_runs]
        dp, dr = _errors(emu, kin, rel, spans)
        if len(dp):
            print(f"  relative pose error (physics, carry segments): max {dp.max() * 1e3:.3f} mm, "
                  f"RMS {np.sqrt(np.mean(dp**2)) * 1e3:.3f} mm, max {math.degrees(dr.max()):.4f} deg")
        stopped = [x for x in res.runs if x.fault is not None and x.label == "carry"]
        if stopped:
            t0 = stopped[0].t_ctrl_start + stopped[0].t_end
            dp_s, _ = _errors(emu, kin, rel, [(t0, t0 + 1.0)])
            if len(dp_s):
                print(f"  relative pose through the stop: max {dp_s.max() * 1e3:.3f} mm, at rest {dp_s[-1] * 1e3:.3f} mm; "
                      f"runs: {' -> '.join(x.label for x in res.runs)}")
        cost = np.concatenate([x.cost_ns for x in res.runs]) / 1e3
        skew = np.abs(np.concatenate([x.skew for x in res.runs])) * 1e6
        print(f"  control loop cost per cycle: median {np.median(cost):.0f} us, p99 {np.percentile(cost, 99):.0f} us")
        print(f"  state pair skew: median {np.median(skew):.1f} us, p99 {np.percentile(skew, 99):.1f} us")
        bad = 0
        for cmd in c.commands:
            from urhil.controller.motion import check
            bad += bool(check(c.limits.slice(slice(6 * cmd.arm, 6 * cmd.arm + 6)), cmd.q, cmd.qd))
        print(f"  commands sent {len(c.commands)}, beyond limits {bad}")
        ok = res.completed and bool(res.faults) and bad == 0
    finally:
        c.close()
        emu.stop()
        lease.release()
    print("done" if ok else "FAILED")
    return 0 if ok else 1
