"""Forwarded vs streamed execution of the standard carry on an emulated UR10e cell (real time,
``urhil emulate`` in its own process): relative pose error of the two TCPs from the physics trace
(max, RMS) per speed and mode, the waypoints forwarded and their interpolation error, the start
spread of the two arms, and the emulator's late cycles (host noise) during each run. With
``--stops N``: N protective stops on either arm mid forwarded carry: the other arm's stop command
after the news (cycles, states in between), the cycles from the stopped arm's first stopped state to
the other arm's departure from its forwarded path (1: the hold reached its program for its next
cycle), and the programs' results.

    python bench/forward_carry.py [--speeds 0.1,0.25] [--runs 2] [--model ur10e] [--stops 0]

(tests/integration/test_controller_forward.py smoke-tests both on the real-time clock without these
figures: a loaded host moves them.)
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.scenarios.tasks import carry_errors

from bench._stats import summary
from tests.integration import emulator_process as ep
from tests.integration.controller_cell import carry_with_fault, controller_for, standard_carry
from tests.integration.test_controller_forward import departure_cycles, forwarded


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--speeds", default="0.1,0.25")
    ap.add_argument("--runs", type=int, default=2, help="carries per speed and mode")
    ap.add_argument("--model", default="ur10e", choices=["ur10e", "ur10"])
    ap.add_argument("--stops", type=int, default=0, help="protective stops mid forwarded carry")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    lease = ep.SubnetLease.acquire()
    emu = ep.start("--model", args.model, "--boot", "running", "--hosts", f"{lease.host(2)},{lease.host(3)}")
    c = controller_for(emu, args.model, stale_after=0.25)
    try:
        c.connect()
        task = standard_carry(c.kin)
        for speed in (float(s) for s in args.speeds.split(",")):
            for mode in ("stream", "forward"):
                dps, drs, faults, late, extra = [], [], 0, 0, []
                for _ in range(args.runs):
                    c.execution = mode
                    c.move_to(task.q_start, max_recoveries=10)
                    late0 = emu.control.status().get("late_cycles") or 0
                    res = c.carry([task.goal], rel=task.rel, tcp_speed=speed, max_recoveries=10)
                    late += (emu.control.status().get("late_cycles") or 0) - late0
                    faults += len(res.faults)
                    if any(r.completed and r.label == "carry" for r in res.runs):  # else: a fault ended each
                        dp, dr = carry_errors(emu, c.kin, res, task.rel)
                        dps.append(dp)
                        drs.append(dr)
                    for r in res.runs:
                        if r.forward is not None and r.completed and r.label == "carry":
                            fw = r.forward
                            extra.append((fw.points, fw.spacing_median, fw.max_error, fw.start_spread_cycles))
                if not dps:
                    print(f"{args.model} {mode:7s} {speed} m/s: no carry ran to its end ({faults} faults)")
                    continue
                dp, dr = np.concatenate(dps), np.concatenate(drs)
                print(f"{args.model} {mode:7s} {speed} m/s: relative pose error max {dp.max() * 1e3:.3f} mm "
                      f"RMS {np.sqrt(np.mean(dp**2)) * 1e3:.3f} mm p99 {np.percentile(dp, 99) * 1e3:.3f} mm, "
                      f"rotation max {math.degrees(dr.max()):.4f} deg RMS {math.degrees(np.sqrt(np.mean(dr**2))):.4f} deg;"
                      f" {args.runs} carries, {faults} faults, {late} late emulator cycles")
                if extra:
                    pts, sp, err, spread = zip(*extra, strict=True)
                    print(f"{'':16s}forwarded: {min(pts)}-{max(pts)} waypoints per arm, median spacing "
                          f"{np.median(sp) * 1e3:.1f} ms, interpolation vs plan max {max(err) * 1e6:.2f} urad, "
                          f"start spread {summary([s for s in spread if s is not None], ' cycles')}")
    finally:
        c.close()
        emu.stop()
        lease.release()
    if args.stops:
        stops(args.model, args.stops)


def stops(model: str, n: int) -> None:
    """Protective stops mid forwarded carry, alternating arms, each on a fresh cell."""
    from urhil.controller.hal.base import PROTECTIVE_STOP_BIT

    deps, between = [], []
    for k in range(n):
        arm = ("left", "right")[k % 2]
        lease = ep.SubnetLease.acquire()

        def start(*a: str, lease=lease):
            return ep.start(*a, "--hosts", f"{lease.host(2)},{lease.host(3)}")

        emu, c, states = forwarded(start, model)
        try:
            task = standard_carry(c.kin)
            c.move_to(task.q_start, max_recoveries=10)
            try:
                res, _, _ = carry_with_fault(c, task, arm, lambda a=arm, e=emu: e.control.safety(a, "protective_stop"),
                                             f"forwarded stop/{arm}", max_recoveries=10)
            except AssertionError as e:
                print(f"{arm}: {e}")
                continue
            f = next((x for x in res.faults if x.arm == arm and x.kind == "protective_stop"), None)
            if f is None:
                print(f"{arm}: no protective stop reported ({[str(x) for x in res.faults]})")
                continue
            run = next(r for r in res.runs if r.fault is f)
            first = min(st.t_ctrl for st in states if st.arm == arm and st.safety_status_bits & PROTECTIVE_STOP_BIT)
            dep = departure_cycles(c, states, run, 1 - c.names.index(arm), first)
            between.append(f.other_states_between)
            if dep is not None:
                deps.append(dep)
            print(f"{model}/{arm}: other arm's stop {f.cycles_to_stop:.3f} cycles after the news "
                  f"({f.other_states_between} of its states between); its target left the forwarded path "
                  f"{dep} cycles after the first stopped state; results {run.forward.results}; carry "
                  f"{'completed' if res.completed else 'NOT completed'} after {res.recoveries} recoveries")
        finally:
            c.close()
            emu.stop()
            lease.release()
    print(f"departure after the first stopped state (cycles) {summary(deps)}")
    print(f"other arm's states between news and stop        max {max(between, default=0)}")


if __name__ == "__main__":
    main()
