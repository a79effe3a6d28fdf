"""Every library scenario twice on the lockstep clock with the same seed: are the physics traces
(both arms), the command logs and the supervisor's faults bit-identical? Prints one line per
scenario (verdict of its oracles, wall time of each run, identical or where it differs).

    python bench/scenario_replay.py [--seed 1] [NAME ...]

(tests/scenarios/test_replay.py asserts the same for a fault scenario with recovery, a command
stall and seeded drops in CI; this covers the whole library, which would double CI's scenario time.)
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.scenarios.library import all_scenarios, get
from urhil.scenarios.runner import evaluate, execute


def digest(rec) -> dict[str, str]:
    out = {}
    for arm in ("left", "right"):
        a = np.array([[t, *q] for t, q in rec.traces[arm]], dtype=np.float64)
        out[f"physics {arm}"] = hashlib.sha256(a.tobytes()).hexdigest()[:16] + f" ({len(a)} samples)"
    c = np.array([[x.arm, x.t_traj, *x.q] for x in rec.commands], dtype=np.float64)
    out["commands"] = hashlib.sha256(c.tobytes()).hexdigest()[:16] + f" ({len(c)})"
    out["faults"] = repr([(f.arm, f.kind, f.news_tctrl) for f in rec.faults])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    scs = [get(n) for n in a.names] if a.names else all_scenarios()
    same_all = True
    for sc in scs:
        runs, walls, verdicts = [], [], []
        for _ in range(2):
            t0 = time.perf_counter()
            rec = execute(sc, a.seed)
            walls.append(time.perf_counter() - t0)
            verdicts.append(all(v["ok"] for v in evaluate(rec)))
            runs.append(digest(rec))
        diff = [k for k in runs[0] if runs[0][k] != runs[1][k]]
        same_all &= not diff
        print(f"{sc.name:28s} oracles {'pass' if all(verdicts) else 'FAIL'}  wall {walls[0]:5.1f} / {walls[1]:5.1f} s  "
              f"{'identical' if not diff else 'DIFFERS: ' + ', '.join(diff)}  "
              f"[{runs[0]['commands']} commands, {runs[0]['physics left'].split(' ', 1)[1]}]", flush=True)
    print("all identical" if same_all else "some differ")


if __name__ == "__main__":
    main()
