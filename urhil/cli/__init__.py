"""The ``urhil`` command line: one subcommand family per module of this package.

    emulate    an emulated cell (urhil.emulator.main; ``python -m urhil.emulator`` is the same)
    control, status, demo                                    (control.py)
    fault ..., proxy                                         (faults.py)
    capture decode | dump                                    (capture.py)
    scenario list | run                                      (scenario.py)
    console                                                  (console.py)
"""

from __future__ import annotations

import argparse
import logging

from urhil.cli import capture, console, control, faults, scenario
from urhil.emulator import main as emulator_main


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="urhil", description="Hardware-in-the-loop harness for dual-arm UR cells")
    p.add_argument("-v", "--verbose", action="store_true")
    sub = p.add_subparsers(dest="command", required=True)
    em = sub.add_parser("emulate", help="run an emulated cell that real UR clients connect to")
    emulator_main.add_arguments(em)
    em.set_defaults(func=emulator_main.run)
    for family in (control, faults, capture, scenario, console):
        family.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return int(args.func(args))
