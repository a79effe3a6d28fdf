"""The ``urhil`` command line."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time

from urhil import capture_cli


def _emulate(args: argparse.Namespace) -> int:
    from urhil.emulator import config as cfgmod
    from urhil.emulator.cell import Cell
    from urhil.emulator.control_api import ControlServer

    t_start = time.perf_counter()
    stop = threading.Event()

    def _on_signal(signum, frame):  # noqa: ARG001
        stop.set()

    # Before anything listens: a Ctrl-C at any moment after this ends in a clean stop.
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    if args.record or args.viz:
        try:
            from urhil.emulator.viz import CellRecorder
        except ImportError as e:
            print(f"urhil emulate: {e}", file=sys.stderr)
            return 2
    try:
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
            cfgmod.add_sensors(cfg, [_depth_flags(args)], "--depth-sensor")
        cell = Cell(cfg)
        if args.lockstep_stall is not None and hasattr(cell.clock, "stall_timeout"):
            cell.clock.stall_timeout = args.lockstep_stall
        cell.start_servers()
        capture_done = capture_cli.on_emulate(cell, args)  # --capture DIR
    except cfgmod.ConfigError as e:
        print(f"urhil emulate: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"urhil emulate: cannot listen: {e} (is another emulator running on these "
              "addresses?)", file=sys.stderr)
        return 2
    control = None
    if cfg.control_port is not None:
        control = ControlServer(cell, cfg.control_host, cfg.control_port)
        control.start()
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
    recorder = CellRecorder(cell, path=args.record, spawn=args.viz) if args.record or args.viz else None
    if args.record:
        print(f"recording: {args.record}")
    cell.start()
    print(f"ready in {(time.perf_counter() - t_start) * 1e3:.0f} ms", flush=True)

    live = sys.stdout.isatty() and not args.quiet
    failed = False
    try:
        while not stop.wait(0.2 if live else 0.5):
            if not cell.alive:
                print("urhil emulate: the cell loop stopped unexpectedly (see the log above)",
                      file=sys.stderr)
                failed = True
                break
            if live:
                parts = []
                for name, a in cell.arms.items():
                    s = a.status
                    parts.append(f"{name}: {s.robot_mode.name}/{s.safety_mode.name}/"
                                 f"{s.runtime_state.name} t={s.time:.3f}")
                late = getattr(cell.clock, "late_cycles", 0)
                sys.stdout.write("\r" + " | ".join(parts) + f" | late cycles {late}   ")
                sys.stdout.flush()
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
    return 1 if failed else 0


def _depth_flags(args: argparse.Namespace) -> dict:
    from urhil.emulator.config import ConfigError

    d: dict = {"shutter": args.depth_shutter, "rate": args.depth_rate, "noise": args.depth_noise,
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="urhil", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true")
    sub = parser.add_subparsers(dest="command", required=True)

    em = sub.add_parser("emulate", help="run an emulated cell that real UR clients connect to")
    em.add_argument("--config", help="YAML cell file")
    em.add_argument("--model", choices=["ur10", "ur10e"])
    em.add_argument("--arms", type=int)
    em.add_argument("--clock", choices=["realtime", "virtual", "lockstep"],
                    help="lockstep: virtual time, one cycle each time every lockstep RTDE client "
                         "(input recipe with input_int_register_47) answered the last state")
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
    em.add_argument("--record", metavar="FILE.rrd", help="record the cell to a rerun file (viz extra)")
    em.add_argument("--viz", action="store_true", help="live view in a local rerun viewer (viz extra)")
    capture_cli.add_emulate_options(em)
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
    em.set_defaults(func=_emulate)

    from urhil.controller.cli import register as register_controller_commands  # urhil control, status, demo
    register_controller_commands(sub)
    from urhil.emulator.faults.cli import register as register_fault_commands  # urhil fault, urhil proxy
    register_fault_commands(sub)
    capture_cli.register(sub)  # urhil capture decode / dump
    from urhil.scenarios.cli import register as register_scenario_commands  # urhil scenario list / run
    register_scenario_commands(sub)
    from urhil.console import register as register_console  # urhil console
    register_console(sub)

    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
