"""The emulator as a program: ``python -m urhil.emulator`` (and ``urhil emulate``, which adds
these same options to the urhil command line).

It builds a cell from the flags or a cell file, starts its servers and the control endpoint,
prints one line per arm and sensor, ``control: URL`` and ``ready in N ms`` (what
``urhil.emulator.process`` waits for), then runs until SIGINT or SIGTERM. With ``--capture DIR``
every connection's traffic is kept and written as DIR/<arm>.pcap on exit, on SIGUSR1 and on
``POST /capture/dump``.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the cell's modules load (MuJoCo, ~0.5 s) when a cell is built, not for `urhil --help`
    from urhil.emulator.cell import Cell
    from urhil.emulator.config import CellConfig
    from urhil.emulator.control_api import ControlServer

log = logging.getLogger(__name__)
PROG = "urhil emulate"


def add_arguments(em: argparse.ArgumentParser) -> None:
    em.add_argument("--config", help="YAML cell file")
    em.add_argument("--model", choices=["ur10", "ur10e"])
    em.add_argument("--arms", type=int)
    em.add_argument("--clock", choices=["realtime", "virtual", "lockstep"],
                    help="lockstep: virtual time, one cycle each time every lockstep RTDE client "
                         "(input recipe with the lockstep register) answered the last state")
    em.add_argument("--lockstep-stall", type=float, metavar="S",
                    help="lockstep: wall seconds a silent lockstep client is waited for before the "
                         "cycle runs without it (default 2; a controller that plans inside a cycle "
                         "needs more to stay replayable)")
    em.add_argument("--boot", choices=["power_off", "running"],
                    help="power_off as a booted robot (default), or running: powered, brakes released")
    em.add_argument("--host", help="put every arm on this one loopback address, ports offset per arm")
    em.add_argument("--port-offset", type=int, default=100)
    em.add_argument("--hosts", help="comma-separated loopback address of each arm (default 127.0.0.2,127.0.0.3,...)")
    em.add_argument("--control-port", type=int, help="control endpoint port (0 = any, -1 = none)")
    em.add_argument("-q", "--quiet", action="store_true", help="no live status line")
    em.add_argument("--exit-with-parent", action="store_true",
                    help="stop when the process that started this one ends (urhil.emulator.process "
                         "sets it: a test run that dies leaves no cell behind on its addresses)")
    em.add_argument("--record", metavar="FILE.rrd", help="record the cell to a rerun file (viz extra)")
    em.add_argument("--viz", action="store_true", help="live view in a local rerun viewer (viz extra)")
    em.add_argument("--capture", metavar="DIR",
                    help="log every connection's traffic; write DIR/<arm>.pcap on exit, on SIGUSR1 "
                         "and on POST /capture/dump")
    em.add_argument("--capture-size", type=float, default=64.0, metavar="MB",
                    help="capture ring per arm (default 64 MB; the oldest traffic goes first)")
    depth = em.add_argument_group("depth sensor (point clouds, docs/pointcloud.md)")
    depth.add_argument("--depth-sensor", action="store_true",
                       help="a depth sensor above the front of the cell looking at the workspace; "
                            "clouds on the first arm's address, port 30010")
    depth.add_argument("--depth-resolution", default="160x120", metavar="WxH")
    depth.add_argument("--depth-rate", type=float, default=10.0, metavar="HZ",
                       help="rounded to a whole number of cell cycles")
    depth.add_argument("--depth-port", type=int)
    depth.add_argument("--depth-noise", type=float, default=0.0, metavar="M", help="axial noise std")
    depth.add_argument("--depth-seed", type=int, default=0)
    depth.add_argument("--depth-shutter", choices=["rolling", "global"], default="rolling")
    depth.add_argument("--depth-hide-arms", action="store_true", help="rays do not see the arms")


def cell_config(args: argparse.Namespace) -> CellConfig:
    """The cell the flags describe (a cell file, overridden by the flags given beside it)."""
    from urhil.emulator import config as cfgmod

    if args.config:
        cfg = cfgmod.load(args.config, model=args.model, arms=args.arms, clock=args.clock,
                          boot=args.boot, host=args.host)
    else:
        hosts = args.hosts.split(",") if args.hosts else []
        n = args.arms or (len(hosts) if hosts else 2)
        if hosts and len(hosts) != n:
            raise cfgmod.ConfigError(f"--hosts names {len(hosts)} addresses for {n} arms")
        cfg = cfgmod.build(model=args.model or "ur10", arms=n,
                           clock=args.clock or "realtime", boot=args.boot or "power_off",
                           host=args.host, port_offset=args.port_offset,
                           arm_overrides=[{"host": h} for h in hosts] or None)
    if args.control_port is not None:
        cfg.control_port = None if args.control_port < 0 else args.control_port
    if args.depth_sensor:
        cfgmod.add_sensors(cfg, [depth_flags(args)], "--depth-sensor")
    return cfg


def depth_flags(args: argparse.Namespace) -> dict[str, Any]:
    from urhil.emulator.config import ConfigError

    d: dict[str, Any] = {"shutter": args.depth_shutter, "rate": args.depth_rate, "noise": args.depth_noise,
                         "seed": args.depth_seed}
    try:
        w, h = (int(x) for x in args.depth_resolution.lower().split("x"))
    except ValueError:
        raise ConfigError(f"--depth-resolution takes WxH, got {args.depth_resolution!r}") from None
    d["width"], d["height"] = w, h
    if args.depth_port is not None:
        d["port"] = args.depth_port
    if args.depth_hide_arms:
        d["see_arms"] = False
    return d


def start_capture(cell: Cell, args: argparse.Namespace) -> Callable[[], None]:
    """Start the capture ``--capture`` asks for; returns what to call after the cell stopped."""
    directory = args.capture
    if not directory:
        return lambda: None
    cell.capture.start(limit_bytes=int(args.capture_size * 1024 * 1024))
    cell.capture.directory = directory
    lock = threading.Lock()

    def dump() -> None:
        with lock:
            try:
                files = cell.capture.dump(directory)
                print("capture: " + " ".join(str(p) for p in files.values()), flush=True)
            except Exception:
                log.exception("capture dump failed")

    if hasattr(signal, "SIGUSR1"):
        signal.signal(signal.SIGUSR1, lambda signum, frame: threading.Thread(target=dump).start())
    print(f"capture: on, written to {directory} on exit", flush=True)
    return dump


def print_endpoints(cell: Cell, control: ControlServer | None) -> None:
    for name, eps in cell.endpoints().items():
        arm = cell.arms[name]
        ports = " ".join(f"{ch}={ep.split(':')[1]}" for ch, ep in eps.items())
        host = next(iter(eps.values())).split(":")[0]
        print(f"arm {name}: {arm.params.display_name} {arm.config.version} at {host} ({ports})")
    for name, sensor in cell.sensors.items():
        host, port = cell.sensor_endpoint(name)
        sp = sensor.spec
        print(f"sensor {name}: depth {sp.width}x{sp.height} at {sensor.rate:g} Hz, {sp.shutter} "
              f"shutter, point clouds at {host}:{port}")
    if control is not None:
        print(f"control: {control.url}")


def status_line(cell: Cell) -> str:
    parts = [f"{name}: {a.status.robot_mode.name}/{a.status.safety_mode.name}/"
             f"{a.status.runtime_state.name} t={a.status.time:.3f}" for name, a in cell.arms.items()]
    return " | ".join(parts) + f" | late cycles {getattr(cell.clock, 'late_cycles', 0)}"


def serve(cell: Cell, stop: threading.Event, live: bool, parent: int | None = None) -> bool:
    """Wait for a stop signal (or, with ``parent``, for that process to end: this one is then
    re-parented) while the cell runs; False if the cell loop died first."""
    while not stop.wait(0.2 if live else 0.5):
        if parent is not None and os.getppid() != parent:
            print(f"{PROG}: the process that started this cell ended; stopping", file=sys.stderr)
            break
        if not cell.alive:
            print(f"{PROG}: the cell loop stopped unexpectedly (see the log above)", file=sys.stderr)
            return False
        if live:
            sys.stdout.write("\r" + status_line(cell) + "   ")
            sys.stdout.flush()
    return True


def run(args: argparse.Namespace) -> int:
    from urhil.emulator.cell import Cell
    from urhil.emulator.config import ConfigError
    from urhil.emulator.control_api import ControlServer

    t_start = time.perf_counter()
    parent = os.getppid() if args.exit_with_parent else None
    stop = threading.Event()
    # Before anything listens: a Ctrl-C at any moment after this ends in a clean stop.
    signal.signal(signal.SIGINT, lambda signum, frame: stop.set())
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    recorder_cls: Any = None
    if args.record or args.viz:
        try:
            from urhil.emulator import viz

            recorder_cls = viz.CellRecorder  # rerun-sdk (the viz extra) loads here
        except ImportError as e:
            print(f"{PROG}: {e}", file=sys.stderr)
            return 2
    try:
        cfg = cell_config(args)
        cell = Cell(cfg)
        if args.lockstep_stall is not None and hasattr(cell.clock, "stall_timeout"):
            cell.clock.stall_timeout = args.lockstep_stall
        cell.start_servers()
        capture_done = start_capture(cell, args)
    except ConfigError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"{PROG}: cannot listen: {e} (is another emulator running on these addresses?)", file=sys.stderr)
        return 2
    control = ControlServer(cell, cfg.control_host, cfg.control_port) if cfg.control_port is not None else None
    if control is not None:
        control.start()
    print_endpoints(cell, control)
    recorder = recorder_cls(cell, path=args.record, spawn=args.viz) if recorder_cls is not None else None
    if args.record:
        print(f"recording: {args.record}")
    cell.start()
    print(f"ready in {(time.perf_counter() - t_start) * 1e3:.0f} ms", flush=True)
    live = sys.stdout.isatty() and not args.quiet
    try:
        ok = serve(cell, stop, live, parent)
    finally:
        if live:
            sys.stdout.write("\n")
        if control is not None:
            control.stop()
        cell.stop()
        capture_done()
        if recorder is not None:
            recorder.close()  # flushes the .rrd
        print("stopped", flush=True)
    return 0 if ok else 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROG, description="an emulated cell that real UR clients connect to")
    parser.add_argument("-v", "--verbose", action="store_true")
    add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return run(args)
