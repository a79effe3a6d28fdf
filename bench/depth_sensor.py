"""Cost of the emulated depth sensor: one cloud, and the cell's cycle with the sensor on vs off.

    python bench/depth_sensor.py [--clouds 40] [--seconds 6]

1. One cloud (every ray cast at once, noise, points assembled) at 160x120 and 320x240, the arms
   and a moving box in view: thread CPU per cloud.
2. The cell's CPU per cycle (virtual clock, both arms moving, a kinematic box on a conveyor),
   sensor off / rolling shutter / global shutter at 10 Hz, run interleaved in blocks of 100
   cycles (the cells take turns, so host noise hits them alike).
3. Adding and removing a scene object (a model rebuild) and moving a kinematic one.
4. With --realtime S: ``urhil emulate --model ur10e`` in its own process for S s each, sensor
   off / 160x120 / 320x240 at 10 Hz: late cycles, CPU per cycle, cycle start lateness.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.emulator import config
from urhil.emulator.cell import Cell
from urhil.emulator.sensors.depth import DepthSensor, DepthSensorSpec
from urhil.models.mjcf import SceneObject

from bench._stats import summary

Q = {"left": [0.4, -1.3, 1.4, -1.7, -1.4, 0.3], "right": [-0.4, -1.8, 1.7, -1.4, -1.7, -0.3]}
CONVEYOR = {"name": "crate", "shape": "box", "size": [0.08] * 3, "pos": [-0.7, 0.6, 0.3], "kinematic": True,
            "move": {"waypoints": [{"t": 4.0, "pos": [0.7, 0.6, 0.3]}], "loop": True}}


def cell(model: str, sensor: dict | None) -> Cell:
    cfg = config.build(model=model, clock="virtual", boot="running", control_port=None)
    config.add_objects(cfg, [CONVEYOR])
    if sensor is not None:
        config.add_sensors(cfg, [sensor])
    c = Cell(cfg)
    for name, q in Q.items():
        c.arms[name].move_joints(q, v=0.3, a=0.5)
    return c


def one_cloud(n: int) -> None:
    print("1. one cloud, all rays at once (thread CPU)")
    c = cell("ur10", None)
    for w, h in ((160, 120), (320, 240)):
        s = DepthSensor(DepthSensorSpec(width=w, height=h, rate=125, shutter="global", noise=0.002), c.period)
        pts = []
        for k in range(n):
            c.cycle()
            cloud = s.on_cycle(c.physics, k, 0)
            pts.append(len(cloud.points))
        print(f"   {w}x{h} ({w * h} rays, ~{int(sum(pts) / len(pts))} points): "
              f"{summary(list(s.cloud_cpu_ns), ' ms', 1e-6)}")


def cycle_cost(model: str, seconds: float, w: int, h: int) -> None:
    variants = {"off": None,
                "rolling": {"rate": 10, "width": w, "height": h, "noise": 0.002},
                "global": {"rate": 10, "width": w, "height": h, "noise": 0.002, "shutter": "global"}}
    cells = {k: cell(model, v) for k, v in variants.items()}
    for c in cells.values():
        c.run_cycles(100)  # warm up
        c.cycle_cpu_ns.clear()
        c.sensor_cpu_ns.clear()
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for c in cells.values():
            c.run_cycles(100)
    any_cell = next(iter(cells.values()))
    every = cells["rolling"].sensors["depth"].every
    print(f"   {model} ({any_cell.period * 1e3:.0f} ms cycle, sensor every {every} cycles), {w}x{h}:")
    for k, c in cells.items():
        print(f"     {k:8s} CPU per cycle: {summary(list(c.cycle_cpu_ns), ' us', 1e-3)}")
        if c.sensors:
            print(f"     {'':8s} sensor per cycle: {summary(list(c.sensor_cpu_ns), ' us', 1e-3)}")


def objects_cost(n: int) -> None:
    print("3. scene objects")
    c = cell("ur10", None)
    add, rm = [], []
    for i in range(n // 4):
        t = time.perf_counter()
        c.add_object(SceneObject(f"b{i}", "box", (0.05,) * 3, (0.0, 0.8, 0.5), kinematic=True))
        add.append(time.perf_counter() - t)
        t = time.perf_counter()
        c.remove_object(f"b{i}")
        rm.append(time.perf_counter() - t)
    print(f"   add (rebuild): {summary(add, ' ms', 1e3)}")
    print(f"   remove (rebuild): {summary(rm, ' ms', 1e3)}")
    mv = []
    for _ in range(n * 10):
        t = time.perf_counter()
        c.physics.set_object_pose("crate", (0.1, 0.6, 0.3), (1.0, 0.0, 0.0, 0.0), sync=False)
        mv.append(time.perf_counter() - t)
    print(f"   per-cycle move of a kinematic object: {summary(mv, ' us', 1e6)}")


def realtime(seconds: float) -> None:
    from urhil.emulator.process import SubnetLease, start

    print(f"4. real-time ur10e cell in its own process, {seconds:g} s each")
    for extra in ([], ["--depth-sensor"], ["--depth-sensor", "--depth-resolution", "320x240"]):
        lease = SubnetLease.acquire()
        p = start("--model", "ur10e", "--boot", "running", "--hosts", f"{lease.host(2)},{lease.host(3)}", *extra)
        try:
            time.sleep(seconds)
            s = p.control.status()
            sensors = p.control.sensors() if extra else []
        finally:
            p.stop()
            lease.release()
        cpu, late = s["cycle_cpu_us"], s["cycle_start_lateness_us"]
        label = extra[-1] if len(extra) > 1 else "160x120" if extra else "off"
        print(f"   {label:8s} cycles {s['cycle']}, late {s['late_cycles']}; CPU per cycle median "
              f"{cpu['median']:.0f} us p99 {cpu['p99']:.0f} us; start lateness p99 {late['p99']:.0f} us"
              + "".join(f"; {x['clouds']} clouds, CPU per cloud median {x['cloud_cpu_us']['median'] / 1e3:.1f} ms"
                        for x in sensors))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clouds", type=int, default=40)
    ap.add_argument("--seconds", type=float, default=6.0, help="per interleaved comparison")
    ap.add_argument("--realtime", type=float, default=0.0, metavar="S", help="also run real-time cells")
    args = ap.parse_args()
    one_cloud(args.clouds)
    print("2. cell CPU per cycle, depth sensor at 10 Hz vs off (same run, interleaved)")
    for model in ("ur10e", "ur10"):
        for w, h in ((160, 120), (320, 240)):
            cycle_cost(model, args.seconds, w, h)
    objects_cost(args.clouds)
    if args.realtime:
        realtime(args.realtime)


if __name__ == "__main__":
    main()
