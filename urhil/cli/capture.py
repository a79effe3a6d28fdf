"""``urhil capture ...`` (``urhil emulate --capture DIR`` keeps the traffic: urhil.emulator.main).

    urhil capture decode FILE.pcap [--json] [--full] [--channel rtde --channel dashboard ...]
                         [--reverse auto|urcl|urhil] [--port 50010=urcl.reverse ...]
    urhil capture dump DIR [--control http://127.0.0.1:8474]     ask a running cell to dump
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def _port_map(items: list[str]) -> dict[int, str]:
    out: dict[int, str] = {}
    for item in items:
        port, sep, channel = item.partition("=")
        if not sep or not port.isdigit() or not channel:
            raise argparse.ArgumentTypeError(f"--port takes PORT=CHANNEL, got {item!r}")
        out[int(port)] = channel
    return out


def _decode(args: argparse.Namespace) -> int:
    from urhil.emulator.capture.decode import decode_file, message_json

    try:
        ports = _port_map(args.port or [])
        channels = [c for item in (args.channel or []) for c in item.split(",")]
        result = decode_file(args.file, reverse=args.reverse, ports=ports, channels=channels)
    except (OSError, ValueError, argparse.ArgumentTypeError) as e:
        print(f"urhil capture decode: {e}", file=sys.stderr)
        return 2
    out = sys.stdout
    try:
        if args.json:
            for m in result.messages:
                out.write(json.dumps(message_json(m, full=args.full)) + "\n")
        else:
            for c in result.connections:
                extra = ""
                if c["retransmitted"] or c["out_of_order"]:
                    extra = f"  (retransmitted {c['retransmitted']}, out of order {c['out_of_order']})"
                out.write(f"# {c['client']} -> {c['server']}  {c['channel']}  "
                          f"{c['bytes_up']} B up, {c['bytes_down']} B down{extra}\n")
            for m in result.messages:
                out.write(m.line(result.t0) + "\n")
        out.flush()
    except BrokenPipeError:  # | head
        return 0
    return 0


def _dump(args: argparse.Namespace) -> int:
    import os
    import urllib.request

    body = json.dumps({"dir": os.path.abspath(args.dir)}).encode()
    req = urllib.request.Request(args.control.rstrip("/") + "/capture/dump", data=body,
                                 method="POST", headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            reply = json.loads(r.read())
    except Exception as e:
        print(f"urhil capture dump: {e}", file=sys.stderr)
        return 1
    print(json.dumps(reply))
    return 0


def register(subparsers: Any) -> None:
    cap = subparsers.add_parser("capture", help="traffic captures: decode pcap files, dump a running cell")
    sub = cap.add_subparsers(dest="capture_command", required=True)
    dec = sub.add_parser("decode", help="print the UR protocol messages of a pcap/pcapng file")
    dec.add_argument("file")
    dec.add_argument("--json", action="store_true", help="one JSON object per message")
    dec.add_argument("--full", action="store_true", help="with --json: every field of every message")
    dec.add_argument("--channel", action="append",
                     help="only these channels (rtde, primary, dashboard, realtime, urcl, urhil, ...)")
    dec.add_argument("--reverse", choices=["auto", "urcl", "urhil"], default="auto",
                     help="whose program sockets use 50001..: ur_client_library's or urhil's")
    dec.add_argument("--port", action="append", metavar="PORT=CHANNEL",
                     help="the channel of a server port (e.g. 50010=urcl.reverse)")
    dec.set_defaults(func=_decode)
    dump = sub.add_parser("dump", help="ask a running cell (control endpoint) to write its pcaps")
    dump.add_argument("dir")
    dump.add_argument("--control", default="http://127.0.0.1:8474")
    dump.set_defaults(func=_dump)
