"""``urhil fault add/list/clear/log/kinds/seed`` and ``urhil proxy``.

    urhil fault add latency delay=0.02 jitter=0.005 --arm left --channel rtde --duration 3
    urhil fault add protective_stop --arm left --when '{"joint": {"index": 1, "above": -1.2}}'
    urhil fault add --json '{"kind": "drop", "arm": "right", "channel": "rtde", "p": 0.1}'
    urhil fault list | clear [ID] | log [--since N] | kinds | seed N      (--control URL)
    urhil proxy --upstream 127.0.0.2 --listen 127.0.0.9 [--control-port 8475]

Parameters are ``key=value`` words right after the kind (before the options); a value is read as JSON when it parses (0.02, true, [1,2]) and as
a string otherwise. ``--control`` defaults to $URHIL_CONTROL, else http://127.0.0.1:8474.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
from typing import Any

DEFAULT_CONTROL = "http://127.0.0.1:8474"


def _value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def spec_from_args(args: argparse.Namespace) -> dict[str, Any]:
    spec: dict[str, Any] = json.loads(args.json) if args.json else {}
    if not isinstance(spec, dict):
        raise ValueError("--json takes one fault spec (a JSON object)")
    if args.kind:
        spec["kind"] = args.kind
    for key in ("arm", "direction", "at", "after", "duration", "seed", "name", "framing"):
        v = getattr(args, key)
        if v is not None:
            spec[key] = v
    if args.channel:
        spec["channel"] = args.channel[0] if len(args.channel) == 1 else args.channel
    if args.when:
        spec["when"] = json.loads(args.when)
    if args.every is not None:
        spec["repeat"] = {"every": args.every, **({"count": args.count} if args.count else {})}
    for kv in args.params:
        if "=" not in kv:
            raise ValueError(f"parameter {kv!r} is not key=value")
        k, v = kv.split("=", 1)
        spec[k] = _value(v)
    return spec


def _client(args: argparse.Namespace):
    from urhil.emulator.control_client import ControlClient

    return ControlClient(args.control or os.environ.get("URHIL_CONTROL") or DEFAULT_CONTROL)


def _fault(args: argparse.Namespace) -> int:  # noqa: C901 - to split (#11)
    from urhil.emulator.control_client import ControlError

    try:
        c = _client(args)
        if args.action == "add":
            if args.file:
                with open(args.file, encoding="utf-8") as fh:
                    loaded = json.load(fh)
            else:
                loaded = [spec_from_args(args)]
            for fid in c.add_faults(loaded if isinstance(loaded, list) else [loaded]):
                print(fid)
        elif args.action == "list":
            faults = c.faults()
            if args.as_json:
                print(json.dumps(faults, indent=2))
            for f in [] if args.as_json else faults:
                params = {k: v for k, v in f["spec"].items() if k != "kind"}
                print(f"{f['id']}  {f['kind']:<18} {f['state']:<8} {json.dumps(params)}  {f['stats']}")
            if not faults and not args.as_json:
                print("no faults")
        elif args.action == "clear":
            for fid in c.clear_faults(args.id):
                print(f"cleared {fid}")
        elif args.action == "log":
            entries = c.fault_log(args.since)
            if args.as_json:
                print(json.dumps(entries, indent=2))
            else:
                for e in entries:
                    times = " ".join(f"{a}={t:.3f}" for a, t in e["arm_time"].items() if t is not None)
                    where = f" {','.join(e.get('channels', []))} {e.get('direction', '')}" \
                        if "channels" in e else ""
                    detail = f" {json.dumps(e['detail'])}" if "detail" in e else ""
                    print(f"#{e['seq']} cycle {e['cycle']} t={e['time']:.3f} {times} {e['id']} "
                          f"{e['kind']} {e['event']} [{','.join(e['arms'])}]{where}{detail}")
        elif args.action == "kinds":
            for kind, k in c.fault_kinds().items():
                shown = ", ".join(f"{n}={p['default']!r}" for n, p in k["params"].items())
                print(f"{kind:<18} {k['family']:<6} {shown}")
        elif args.action == "seed":
            c.set_fault_seed(args.seed_value)
            print(f"campaign seed {args.seed_value}")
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


def register(subparsers) -> None:
    f = subparsers.add_parser("fault", help="add, list and clear faults of a running cell or proxy")
    fs = f.add_subparsers(dest="action", required=True)

    def common(p) -> None:
        p.add_argument("--control", help=f"control endpoint URL (default $URHIL_CONTROL or {DEFAULT_CONTROL})")

    add = fs.add_parser("add", help="add a fault: KIND key=value ... (see `urhil fault kinds`)")
    add.add_argument("kind", nargs="?")
    add.add_argument("params", nargs="*", help="parameters as key=value")
    add.add_argument("--json", help="a whole fault spec as JSON")
    add.add_argument("--file", help="a JSON file with one spec or a list of specs")
    add.add_argument("--arm")
    add.add_argument("--channel", action="append", help="repeat for several channels")
    add.add_argument("--direction", choices=["to_arm", "from_arm", "both"])
    add.add_argument("--at", type=float, help="cell time, s")
    add.add_argument("--after", type=float, help="delay from now, s")
    add.add_argument("--duration", type=float, help="s, then cleared")
    add.add_argument("--every", type=float, help="repeat every s")
    add.add_argument("--count", type=int, help="number of repeats")
    add.add_argument("--when", help="a condition as JSON")
    add.add_argument("--seed", type=int)
    add.add_argument("--name")
    add.add_argument("--framing", help="program sockets: raw, line, fixed:<bytes>")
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
