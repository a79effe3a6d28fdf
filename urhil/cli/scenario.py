"""``urhil scenario list`` and ``urhil scenario run NAME [--seed N] [--clock lockstep|realtime] [--record FILE.rrd] [--viz]``."""

from __future__ import annotations

import argparse
import json
import sys


def _list(args: argparse.Namespace) -> int:
    from urhil.scenarios.library import all_scenarios

    scs = all_scenarios()
    w = max(len(s.name) for s in scs)
    for s in scs:
        print(f"{s.name:<{w}}  {s.model:<6} {len(s.oracles):>2} oracles  {s.description}")
    return 0


def _run(args: argparse.Namespace) -> int:
    from urhil.scenarios.library import get
    from urhil.scenarios.runner import format_report, run

    try:
        sc = get(args.name)
    except KeyError as e:
        print(f"urhil scenario: {e.args[0]}", file=sys.stderr)
        return 2
    try:
        rep = run(sc, seed=args.seed, record=args.record, viz=args.viz, clock=args.clock)
    except RuntimeError as e:  # the emulator did not start (e.g. --record without the viz extra)
        print(f"urhil scenario: {e}", file=sys.stderr)
        return 2
    print(json.dumps(rep, indent=2) if args.json else format_report(rep))
    return 0 if rep["passed"] else 1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenario", help="fault scenarios of the dual-arm carry, with oracles")
    ss = p.add_subparsers(dest="scenario_command", required=True)
    ls = ss.add_parser("list", help="the scenario library")
    ls.set_defaults(func=_list)
    r = ss.add_parser("run", help="run one scenario on a fresh emulated cell; exit 1 on a failed oracle")
    r.add_argument("name")
    r.add_argument("--seed", type=int, default=0, help="fault seed (emulator set_fault_seed)")
    r.add_argument("--record", metavar="FILE.rrd", help="record the cell to a rerun file (viz extra)")
    r.add_argument("--viz", action="store_true", help="live view in a local rerun viewer (viz extra)")
    r.add_argument("--json", action="store_true", help="the report as JSON")
    r.add_argument("--clock", choices=["lockstep", "realtime"], default=None,
                   help="lockstep (default): virtual time, replays identically with the same seed; "
                        "realtime: the wall clock")
    r.set_defaults(func=_run)
