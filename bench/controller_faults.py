"""Fault reaction of the dual-arm controller: a protective stop on one arm mid-carry (UR10e,
real time, ``urhil emulate`` in its own process), repeated on either arm. Per stop:

- host reaction: from the arrival of the state showing the stop to the other arm's hold
  command, in ms and in control cycles;
- cycle reaction: the hold's send time on the faulted arm's controller clock minus that
  state's controller time, in cycles (what the cell saw: network + reaction);
- the other arm's states that came in between (0: it was held before its next package).

    python bench/controller_faults.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._stats import summary
from tests.integration import emulator_process as ep
from tests.integration.controller_cell import controller_for, standard_carry


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3, help="stops per arm")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)  # the supervisor's fault warnings: summarised below
    lease = ep.SubnetLease.acquire()
    emu = ep.start("--model", "ur10e", "--boot", "running", "--hosts", f"{lease.host(2)},{lease.host(3)}")
    c = controller_for(emu, "ur10e", stale_after=0.25)  # a loaded host's late packages are not the subject
    host_ms: list[float] = []
    cyc_host: list[float] = []
    cyc_ctrl: list[float] = []
    between: list[int] = []
    try:
        c.connect()
        task = standard_carry(c.kin)
        dt = c.period
        for k in range(2 * args.repeat):
            arm = ("left", "right")[k % 2]
            c.move_to(task.q_start, max_recoveries=10)
            fired = threading.Event()

            def hook(cycle: int, t: float, arm: str = arm, fired: threading.Event = fired) -> None:
                if not fired.is_set() and t > 0.6:
                    fired.set()
                    threading.Thread(target=emu.control.safety, args=(arm, "protective_stop")).start()

            c.on_cycle = hook
            res = c.carry([task.goal], rel=task.rel, max_recoveries=10)
            c.on_cycle = None
            ours = [f for f in res.faults if f.arm == arm and f.kind == "protective_stop"]
            if not ours:
                print(f"{arm}: no protective stop seen ({[(f.arm, f.kind) for f in res.faults]})")
                continue
            f = ours[0]
            i = c.names.index(arm)
            ctrl = (c.sync.clocks[i].to_ctrl(f.stopped_at) - f.news_tctrl) / dt
            host_ms.append((f.stopped_at - f.news_at) * 1e3)
            cyc_host.append(f.cycles_to_stop)
            cyc_ctrl.append(ctrl)
            between.append(f.other_states_between)
            print(f"{arm}: hold of the other arm {host_ms[-1]:.3f} ms = {f.cycles_to_stop:.3f} cycles after the "
                  f"news arrived, {ctrl:.2f} cycles after the stop's cycle; {f.other_states_between} of its "
                  f"states between; carry {'completed' if res.completed else 'NOT completed'}")
    finally:
        c.close()
        emu.stop()
        lease.release()
    print(f"host reaction (ms)          {summary(host_ms)}")
    print(f"host reaction (cycles)      {summary(cyc_host)}")
    print(f"stop cycle -> hold (cycles) {summary(cyc_ctrl)}")
    print(f"other arm's states between  max {max(between, default=0)}, "
          f"mean {np.mean(between) if between else float('nan'):.2f}")


if __name__ == "__main__":
    main()
