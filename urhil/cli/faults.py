"""``urhil fault add/list/clear/log/kinds/seed`` and ``urhil proxy``.

    urhil fault add latency arm=left channel=rtde delay=0.02 jitter=0.005 duration=3
    urhil fault add protective_stop arm=left when.joint.index=1 when.joint.above=-1.2
    urhil fault add --json '{"kind": "drop", "arm": "right", "channel": "rtde", "p": 0.1}' p=0.2
    urhil fault list | clear [ID] | log [--since N] | kinds | seed N      (--control URL)
    urhil proxy --upstream 127.0.0.2 --listen 127.0.0.9 [--control-port 8475]

A fault is written in the fault grammar of ``urhil.emulator.faults.spec`` (the console's ``add``
reads the same words; ``urhil fault add --help`` prints it), before or after the options.
``--control`` defaults to $URHIL_CONTROL, else http://127.0.0.1:8474.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from typing import Any

from urhil.emulator.faults.spec import grammar, parse_words, spec_words

DEFAULT_CONTROL = "http://127.0.0.1:8474"
# Options of earlier versions, each the same as a word of the grammar (--arm left: arm=left).
ALIAS_FLAGS = {"arm": "arm", "channel": "channel", "direction": "direction", "at": "at", "after": "after",
               "duration": "duration", "every": "repeat.every", "count": "repeat.count", "when": "when",
               "seed": "seed", "name": "name", "framing": "framing"}


def specs_from_args(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The specs ``urhil fault add`` sends: the file's, or the words over ``--json``."""
    words = list(args.words) + list(args.alias_words or ())
    if args.file:
        if words or args.json:
            raise ValueError("--file holds whole specs: give no words or --json with it")
        with open(args.file, encoding="utf-8") as fh:
            loaded = json.load(fh)
        return loaded if isinstance(loaded, list) else [loaded]
    base = json.loads(args.json) if args.json else None
    if base is not None and not isinstance(base, dict):
        raise ValueError("--json takes one fault spec (a JSON object)")
    return [parse_words(words, base)]


def _client(args: argparse.Namespace):
    from urhil.emulator.control_client import ControlClient

    return ControlClient(args.control or os.environ.get("URHIL_CONTROL") or DEFAULT_CONTROL)


def fault_line(f: dict[str, Any]) -> str:
    """One fault of the list: id, state and its spec in the words that add it again."""
    try:
        words = " ".join(spec_words(f["spec"]))
    except ValueError:
        words = json.dumps(f["spec"])
    return f"{f['id']}  {f['kind']:<18} {f['state']:<8} {words}  {f['stats']}"


def log_line(e: dict[str, Any]) -> str:
    times = " ".join(f"{a}={t:.3f}" for a, t in e["arm_time"].items() if t is not None)
    where = f" {','.join(e.get('channels', []))} {e.get('direction', '')}" if "channels" in e else ""
    detail = f" {json.dumps(e['detail'])}" if "detail" in e else ""
    return (f"#{e['seq']} cycle {e['cycle']} t={e['time']:.3f} {times} {e['id']} "
            f"{e['kind']} {e['event']} [{','.join(e['arms'])}]{where}{detail}")


def _add(c, args: argparse.Namespace) -> None:
    for fid in c.add_faults(specs_from_args(args)):
        print(fid)


def _list(c, args: argparse.Namespace) -> None:
    faults = c.faults()
    if args.as_json:
        print(json.dumps(faults, indent=2))
        return
    for f in faults:
        print(fault_line(f))
    if not faults:
        print("no faults")


def _clear(c, args: argparse.Namespace) -> None:
    for fid in c.clear_faults(args.id):
        print(f"cleared {fid}")


def _log(c, args: argparse.Namespace) -> None:
    entries = c.fault_log(args.since)
    if args.as_json:
        print(json.dumps(entries, indent=2))
        return
    for e in entries:
        print(log_line(e))


def _kinds(c, args: argparse.Namespace) -> None:
    for kind, k in c.fault_kinds().items():
        shown = ", ".join(f"{n}={p['default']!r}" for n, p in k["params"].items())
        print(f"{kind:<18} {k['family']:<6} {shown}")


def _seed(c, args: argparse.Namespace) -> None:
    c.set_fault_seed(args.seed_value)
    print(f"campaign seed {args.seed_value}")


ACTIONS = {"add": _add, "list": _list, "clear": _clear, "log": _log, "kinds": _kinds, "seed": _seed}


def _fault(args: argparse.Namespace) -> int:
    from urhil.emulator.control_client import ControlError

    try:
        ACTIONS[args.action](_client(args), args)
    except (ControlError, ValueError, OSError) as e:
        print(f"urhil fault: {e}", file=sys.stderr)
        return 2
    return 0


def _proxy(args: argparse.Namespace) -> int:
    from urhil.emulator.control_api import ControlServer
    from urhil.emulator.faults.proxy import FaultProxy

    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        proxy = FaultProxy(args.upstream, listen=args.listen, arm_name=args.name,
                           upstream_port_offset=args.upstream_port_offset, port_offset=args.port_offset,
                           rewrite=not args.no_rewrite, reverse_host=args.reverse_host,
                           allow_remote=args.allow_remote, seed=args.seed or 0)
    except (ValueError, OSError) as e:
        print(f"urhil proxy: {e}", file=sys.stderr)
        return 2
    control = None
    try:
        for raw in args.fault or ():
            proxy.faults.add(json.loads(raw))
        if args.control_port >= 0:
            control = ControlServer(proxy, args.control_host, args.control_port,
                                    allow_remote=args.allow_remote)
            control.start()
    except (ValueError, OSError) as e:
        proxy.stop()
        print(f"urhil proxy: {e}", file=sys.stderr)
        return 2
    proxy.start()
    if args.capture:  # the arm side's traffic, as a tcpdump beside the arm would see it
        proxy.capture.start()
        proxy.capture.directory = args.capture
        print(f"capture: on, written to {args.capture} on exit", flush=True)
    ports = " ".join(f"{ch}={ep.split(':')[1]}" for ch, ep in proxy.endpoints().items())
    print(f"proxy {args.listen} -> {args.upstream} ({ports})")
    if not args.no_rewrite:
        print(f"reverse connections: scripts' socket_open -> {proxy.reverse_host}")
    if control is not None:
        print(f"control: {control.url}")
    print("ready", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        if control is not None:
            control.stop()
        proxy.stop()
        if args.capture:
            files = proxy.capture.dump(args.capture)
            print("capture: " + " ".join(str(p) for p in files.values()), flush=True)
        print("stopped", flush=True)
    return 0


class _WordsAnywhere(argparse.ArgumentParser):
    """A subcommand whose words may also follow its options (``add --json SPEC p=0.2``)."""

    _intermixing = False

    def parse_known_args(self, args=None, namespace=None):
        if self._intermixing:  # parse_known_intermixed_args calls back here (Python < 3.13)
            return super().parse_known_args(args, namespace)
        self._intermixing = True
        try:
            return self.parse_known_intermixed_args(args, namespace)
        finally:
            self._intermixing = False


def register(subparsers) -> None:
    f = subparsers.add_parser("fault", help="add, list and clear faults of a running cell or proxy")
    fs = f.add_subparsers(dest="action", required=True, parser_class=_WordsAnywhere)

    def common(p) -> None:
        p.add_argument("--control", help=f"control endpoint URL (default $URHIL_CONTROL or {DEFAULT_CONTROL})")

    add = fs.add_parser("add", help="add a fault: KIND key=value ... (see `urhil fault kinds`)",
                        description="Add a fault, written in the fault grammar:", epilog=grammar(),
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    add.add_argument("words", nargs="*", metavar="KIND key=value", help="the fault, as words")
    add.add_argument("--json", help="a whole fault spec as JSON (the words override its fields)")
    add.add_argument("--file", help="a JSON file with one spec or a list of specs")
    for flag, key in ALIAS_FLAGS.items():
        add.add_argument(f"--{flag}", dest="alias_words", action="append", help=argparse.SUPPRESS,
                         type=lambda v, key=key: f"{key}={v}")
    for name in ("list", "log"):
        p = fs.add_parser(name)
        p.add_argument("--json", dest="as_json", action="store_true")
        if name == "log":
            p.add_argument("--since", type=int, default=0, help="first log sequence number")
        common(p)
    clear = fs.add_parser("clear", help="clear one fault, or all without an id")
    clear.add_argument("id", nargs="?")
    kinds = fs.add_parser("kinds", help="fault kinds and their parameters")
    seed = fs.add_parser("seed", help="set the campaign seed of faults added afterwards")
    seed.add_argument("seed_value", type=int)
    for p in (add, clear, kinds, seed):
        common(p)
    f.set_defaults(func=_fault)

    px = subparsers.add_parser("proxy", help="relay a real arm's UR ports with network faults")
    px.add_argument("--upstream", required=True, help="the arm's address")
    px.add_argument("--listen", default="127.0.0.9", help="where clients connect (loopback by default)")
    px.add_argument("--name", default="arm", help="the arm's name in fault specs")
    px.add_argument("--port-offset", type=int, default=0, help="added to every listening port")
    px.add_argument("--upstream-port-offset", type=int, default=0)
    px.add_argument("--reverse-host", help="address the robot's program sockets are pointed at "
                                           "(default: the listen address)")
    px.add_argument("--no-rewrite", action="store_true",
                    help="leave scripts alone: reverse connections bypass the proxy")
    px.add_argument("--control-host", default="127.0.0.1")
    px.add_argument("--control-port", type=int, default=8475, help="0 = any, -1 = none")
    px.add_argument("--allow-remote", action="store_true", help="allow binding non-loopback addresses")
    px.add_argument("--fault", action="append", help="a fault spec as JSON, active from the start")
    px.add_argument("--seed", type=int, help="campaign seed")
    px.add_argument("--capture", metavar="DIR", help="log the arm side's traffic; DIR/<name>.pcap "
                                                     "on exit and on POST /capture/dump")
    px.set_defaults(func=_proxy)
