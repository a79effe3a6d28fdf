"""``urhil console``: attach to a running cell, inject and clear faults by name, watch its status.

    urhil console --control http://127.0.0.1:8474
    urhil> status                       # one table: per arm robot/safety mode, program, time, q
    urhil> watch 5                      # the table refreshed every 0.5 s for 5 s (Ctrl-C ends it)
    urhil> kinds                        # the fault kinds and their parameters
    urhil> add protective_stop arm=left
    urhil> add latency arm=right channel=rtde delay=0.05 duration=3
    urhil> list | log | clear [ID] | quit

``add`` reads a fault in the fault grammar of ``urhil.emulator.faults.spec``, the words of
``urhil fault add`` (``help add`` prints it); a word with spaces is quoted as in a shell.

The live view runs beside it: start the cell with ``urhil emulate --viz`` (or ``--record``).
"""

from __future__ import annotations

import cmd
import shlex
import sys
import time
from typing import Any

from urhil.cli.faults import fault_line
from urhil.emulator.control_client import ControlClient, ControlError
from urhil.emulator.faults.spec import grammar, parse_words


def status_table(status: dict[str, Any]) -> str:
    rows = [f"{'arm':<8} {'robot':<10} {'safety':<16} {'program':<9} {'time':>10}  q [rad]"]
    for name, a in status.get("arms", {}).items():
        q = " ".join(f"{x:+.3f}" for x in a["q_actual"])
        rows.append(f"{name:<8} {a['robot_mode']:<10} {a['safety_mode']:<16} {a['runtime_state']:<9} "
                    f"{a['time']:>10.3f}  {q}")
    late = status.get("late_cycles", 0)
    rows.append(f"cycle {status.get('cycle', 0)}, late cycles {late}")
    return "\n".join(rows)


class Console(cmd.Cmd):
    intro = "urhil console: 'help' lists the commands, 'quit' leaves."
    prompt = "urhil> "

    def __init__(self, client: ControlClient, stdin=None, stdout=None) -> None:
        super().__init__(stdin=stdin, stdout=stdout)
        self.client = client
        if stdin is not None:
            self.use_rawinput = False

    def _say(self, text: str) -> None:
        self.stdout.write(text + "\n")

    def onecmd(self, line: str) -> bool:
        try:
            return super().onecmd(line)
        except (ControlError, OSError, ValueError) as e:
            self._say(f"error: {e}")
            return False

    def emptyline(self) -> bool:
        return False

    def default(self, line: str) -> None:
        self._say(f"unknown command {line.split()[0]!r}; 'help' lists the commands")

    def do_status(self, arg: str) -> None:
        """status: robot and safety mode, program state, controller time and joints of every arm."""
        self._say(status_table(self.client.status()))

    def do_watch(self, arg: str) -> None:
        """watch [SECONDS]: the status table, refreshed every 0.5 s (Ctrl-C ends it)."""
        seconds = float(arg) if arg.strip() else 10.0
        end = time.monotonic() + seconds
        try:
            while True:
                self._say(status_table(self.client.status()))
                if time.monotonic() >= end:
                    return
                time.sleep(0.5)
        except KeyboardInterrupt:
            return

    def do_kinds(self, arg: str) -> None:
        """kinds: the fault kinds and their parameters."""
        for kind, k in sorted(self.client.fault_kinds().items()):
            self._say(f"{kind:<18} {k.get('family', ''):<6} {', '.join(k.get('params', []))}")

    def do_add(self, arg: str) -> None:
        """add KIND key=value ...: inject a fault (e.g. add protective_stop arm=left)."""
        words = shlex.split(arg)
        if not words:
            raise ValueError("add needs a fault kind; 'kinds' lists them, 'help add' the grammar")
        self._say(f"added {self.client.add_fault(parse_words(words))}")

    def help_add(self) -> None:
        self._say("add KIND key=value ...: inject a fault (e.g. add protective_stop arm=left).\n")
        self._say(grammar())

    def do_list(self, arg: str) -> None:
        """list: the faults, their state and their words."""
        faults = self.client.faults()
        for f in faults:
            self._say(fault_line(f))
        if not faults:
            self._say("no faults")

    def do_log(self, arg: str) -> None:
        """log: every injection and clearance, in controller time."""
        for e in self.client.fault_log():
            self._say(f"t={e['time']:.3f} {e['id']} {e['event']} {e.get('kind', '')}")

    def do_clear(self, arg: str) -> None:
        """clear [ID]: clear one fault, or all of them."""
        cleared = self.client.clear_faults(arg.strip() or None)
        self._say(f"cleared {', '.join(cleared) or 'nothing'}")

    def do_quit(self, arg: str) -> bool:
        """quit: leave the console (the cell keeps running)."""
        return True

    do_EOF = do_quit


def register(subparsers) -> None:
    p = subparsers.add_parser("console", help="attach to a running cell: faults by name, live status")
    p.add_argument("--control", default=None, help="the cell's control endpoint (default $URHIL_CONTROL "
                                                   "or http://127.0.0.1:8474)")
    p.set_defaults(func=_main)


def _main(args) -> int:
    import os

    url = args.control or os.environ.get("URHIL_CONTROL") or "http://127.0.0.1:8474"
    client = ControlClient(url)
    try:
        client.status()
    except (ControlError, OSError) as e:
        print(f"urhil console: cannot reach the cell at {url}: {e}", file=sys.stderr)
        return 2
    Console(client).cmdloop()
    return 0
