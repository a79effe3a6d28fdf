"""``urhil control``, ``urhil status`` and ``urhil demo``.

    urhil control --config cell.yaml home        # both arms to the home configuration
    urhil control --config cell.yaml carry       # the standard bimanual carry (0.3 m along +y); with an
                                                 # obstacles section: mapped, detoured, stopped if blocked
    urhil status --config cell.yaml              # per arm: links, modes, program, RTDE rate, ...
    urhil demo                                   # the main job on two embedded emulated arms
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from urhil.models.params import HOME_Q


def _confirm(arm: str, what: str) -> bool:
    if not sys.stdin.isatty():
        return False
    return input(f"{arm}: {what}? Type yes to confirm: ").strip().lower() == "yes"


def _control(args: argparse.Namespace) -> int:
    from urhil.controller.config import build_controller, load
    from urhil.controller.hal import HalError
    from urhil.controller.tasks import standard_carry

    cfg = load(args.config)
    c = build_controller(cfg, confirm=_confirm)
    try:
        c.connect(power_up=True)
    except (OSError, HalError) as e:
        print(f"urhil control: cannot bring the cell up: {e}", file=sys.stderr)
        c.close()
        return 1
    try:
        if args.task == "home":
            r = c.joint_move(np.array(HOME_Q * 2), 0.5, 0.5)
            print(f"home: {'done' if r.completed else f'stopped: {r.fault}'}")
            return 0 if r.completed else 1
        task = standard_carry(c.kin)
        c.move_to(task.q_start, 0.5, 0.5)
        res = c.carry([task.goal], rel=task.rel, tcp_speed=args.speed)
        for f in res.faults:
            print(f"fault on {f.arm}: {f.kind} ({f.detail}{'; then ' + f.cause if f.cause else ''}); "
                  f"other arm stopped {f.cycles_to_stop:.2f} cycles later")
        print(f"carry: {'done' if res.completed else 'not completed'} after {res.recoveries} recoveries")
        if c.obstacles is not None:  # the cell file's obstacles section (controller/config.py)
            kinds = [p.kind for r in res.runs for p in r.detours]
            print(f"obstacles: {len(kinds)} detours ({', '.join(kinds) or 'none'}), {res.obstacle_stops} stops"
                  + (f"; {res.reason}" if res.reason else ""))
        return 0 if res.completed else 1
    finally:
        c.close()


def _status(args: argparse.Namespace) -> int:
    from urhil.controller.config import load
    from urhil.controller.driver.enums import RobotMode, SafetyMode
    from urhil.controller.hal import HalError, make_backend

    cfg = load(args.config)
    bs = [make_backend(cfg.backend, a.name, a.host, index=i, pc_host=cfg.pc_host, reverse_base=cfg.reverse_port,
                       lockstep=cfg.clock == "lockstep") for i, a in enumerate(cfg.arms)]
    up = []
    try:
        for b in bs:
            try:
                b.connect()
                up.append(b)
            except (OSError, HalError) as e:
                print(f"{b.name}: UNREACHABLE at {cfg.arms[bs.index(b)].host}: {e}")
        time.sleep(1.2)  # a second of packages for the rate
        for b in up:
            s = b.status()
            rm = RobotMode(s.robot_mode).name if s.robot_mode is not None else "-"
            sm = SafetyMode(s.safety_mode).name if s.safety_mode is not None else "-"
            age = f"{s.state_age * 1e3:.1f} ms" if s.state_age is not None else "-"
            scal = f"{s.speed_scaling:.2f}" if s.speed_scaling is not None else "-"
            print(f"{s.arm}: link rtde={'up' if s.state_link else 'DOWN'} control={'up' if s.control_link else 'down'}"
                  f" | robot {rm} | safety {sm} | program {s.program_state} | RTDE {s.rtde_rate:.0f} Hz"
                  f" | speed scaling {scal} | state age {age}")
    finally:
        for b in up:
            b.close()
    return 0 if len(up) == len(bs) else 1


def _demo(args: argparse.Namespace) -> int:
    from urhil import demo

    return demo.main(args.model)


def register(sub: argparse._SubParsersAction) -> None:
    ctl = sub.add_parser("control", help="run a task on a dual-arm cell")
    ctl.add_argument("--config", required=True, help="controller cell file (see controller/config.py)")
    ctl.add_argument("task", choices=["home", "carry"])
    ctl.add_argument("--speed", type=float, default=0.25, help="TCP speed of the carry, m/s")
    ctl.set_defaults(func=_control)
    st = sub.add_parser("status", help="links, modes and state age of every arm of a cell")
    st.add_argument("--config", required=True)
    st.set_defaults(func=_status)
    demo = sub.add_parser("demo", help="the main job: a bimanual carry on two embedded emulated arms")
    demo.add_argument("--model", choices=["ur10", "ur10e"], default="ur10e")
    demo.set_defaults(func=_demo)
