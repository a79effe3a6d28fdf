"""Fault reaction of the dual-arm controller: a fault on one arm mid-carry (UR10e unless --model,
real time, ``urhil emulate`` in its own process), repeated on either arm. Per fault:

- host reaction: from the arrival of the news (a state showing it, or its detection) to the other
  arm's stop command, in ms and in control cycles;
- cycle reaction: the stop's send time on the faulted arm's controller clock minus the news
  state's controller time, in cycles (what the cell saw: network + reaction; news in a state only);
- the other arm's states that came in between (0: it was stopped before its next package);
- each arm's time to rest after the stop (physics trace), and the relative pose error of the carry
  that resumed after the recovery (max, p95).

    python bench/controller_faults.py [--repeat 3] [--backend own|ur_rtde] [--model ur10e|ur10]
        [--fault protective_stop|rtde_disconnect|command_stall|latency_50ms]

(The behaviour is asserted in lockstep by tests/scenarios and tests/integration/test_controller_faults.py;
these are the real-time figures, which a loaded host moves.)
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.scenarios.library import CMD_SOCKET
from urhil.scenarios.tasks import carry_errors

from bench._stats import summary
from tests.integration import emulator_process as ep
from tests.integration.controller_cell import carry_with_fault, controller_for, rest_time, standard_carry

# name -> (fault spec, None: a protective stop through the control endpoint)
FAULTS = {
    "protective_stop": None,
    "rtde_disconnect": {"kind": "disconnect", "channel": "rtde", "mode": "fin"},
    "command_stall": {"kind": "stall", "channel": CMD_SOCKET, "duration": 1.0},
    "latency_50ms": {"kind": "latency", "channel": "rtde", "delay": 0.05, "duration": 1.5},
}


def one(emu, c, task, arm: str, fault: str, out: dict[str, list]) -> None:
    spec = FAULTS[fault]

    def inject() -> None:
        if spec is None:
            emu.control.safety(arm, "protective_stop")
        else:
            emu.control.add_fault({**spec, "arm": arm})

    c.move_to(task.q_start, max_recoveries=10)
    try:
        res, _, f = carry_with_fault(c, task, arm, inject, f"{fault}/{arm}", max_recoveries=10)
    except AssertionError as e:
        print(f"{arm}: {e}")
        return
    dt = c.period
    i = c.names.index(arm)
    other = 1 - i
    out["host_ms"].append((f.stopped_at - f.news_at) * 1e3)
    out["host_cycles"].append(f.cycles_to_stop)
    if f.news_seq:
        out["ctrl_cycles"].append((c.sync.clocks[i].to_ctrl(f.stopped_at) - f.news_tctrl) / dt)
    out["between"].append(f.other_states_between)
    k_run = next(k for k, r in enumerate(res.runs) if r.fault is f)
    resumed = [r for r in res.runs[k_run + 1:] if r.cycles > 0]
    t_stop = c.sync.clocks[other].to_ctrl(f.stopped_at)
    rest = {}
    for a in c.names:
        t_to = resumed[0].t_ctrl_start if resumed else t_stop + 1.0
        t = rest_time(emu.control.trace(a, t_stop - 0.05), t_stop, t_to)
        rest[a] = None if t is None else (t - t_stop) * 1e3
        if t is not None:
            out[f"rest_{a}"].append(rest[a])
    pose = ""
    if res.completed and any(r.completed and r.label == "carry" for r in res.runs):
        done = [r for r in res.runs if r.completed and r.label == "carry"]
        dp, _ = carry_errors(emu, c.kin, type(res)(True, done, [], 0), task.rel)
        out["pose_max"].append(dp.max() * 1e3)
        out["pose_p95"].append(np.percentile(dp, 95) * 1e3)
        pose = f"; resumed carry relative pose max {dp.max() * 1e3:.3f} mm p95 {np.percentile(dp, 95) * 1e3:.3f} mm"
    print(f"{arm}: {f.kind} ({f.detail}); other arm stopped {out['host_ms'][-1]:.3f} ms = {f.cycles_to_stop:.3f} "
          f"cycles after the news, {f.other_states_between} of its states between; at rest "
          + ", ".join(f"{a} {'never' if v is None else f'{v:.0f} ms'}" for a, v in rest.items())
          + f" after the stop; carry {'completed' if res.completed else 'NOT completed'} after {res.recoveries} "
          f"recoveries{pose}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3, help="faults per arm")
    ap.add_argument("--backend", default="own", choices=["own", "ur_rtde"])
    ap.add_argument("--model", default="ur10e", choices=["ur10e", "ur10"])
    ap.add_argument("--fault", default="protective_stop", choices=list(FAULTS))
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)  # the supervisor's fault warnings: summarised below
    lease = ep.SubnetLease.acquire()
    emu = ep.start("--model", args.model, "--boot", "running", "--hosts", f"{lease.host(2)},{lease.host(3)}")
    # a loaded host's late packages are not the subject (the latency fault needs the 40 ms default)
    stale = None if args.fault == "latency_50ms" else 0.25
    c = controller_for(emu, args.model, backend=args.backend, stale_after=stale)
    out: dict[str, list] = {k: [] for k in ("host_ms", "host_cycles", "ctrl_cycles", "between", "rest_left",
                                            "rest_right", "pose_max", "pose_p95")}
    try:
        c.connect()
        task = standard_carry(c.kin)
        for k in range(2 * args.repeat):
            one(emu, c, task, ("left", "right")[k % 2], args.fault, out)
    finally:
        c.close()
        emu.stop()
        lease.release()
    print(f"{args.backend} {args.model} {args.fault}:")
    print(f"host reaction (ms)          {summary(out['host_ms'])}")
    print(f"host reaction (cycles)      {summary(out['host_cycles'])}")
    print(f"news cycle -> stop (cycles) {summary(out['ctrl_cycles'])}")
    print(f"other arm's states between  max {max(out['between'], default=0)}, "
          f"mean {np.mean(out['between']) if out['between'] else float('nan'):.2f}")
    for a in ("left", "right"):
        print(f"{a} at rest after the stop (ms) {summary(out[f'rest_{a}'])}")
    print(f"resumed carry pose max (mm) {summary(out['pose_max'])}")
    print(f"resumed carry pose p95 (mm) {summary(out['pose_p95'])}")


if __name__ == "__main__":
    main()
