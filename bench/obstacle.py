"""Obstacle awareness (issue #7): map update, distance query, local vs global replan, CPU share.

    python bench/obstacle.py [--reps 20] [--seconds 8]
    python bench/obstacle.py --scenarios 3 [--clock lockstep|realtime]

The second form runs the issue #7 scenarios (scenarios/library.py: obstacle_box_push on UR10e,
obstacle_box_push_cb3 on UR10, obstacle_wall, obstacle_wall_cb3) N times each on the emulator
process and prints, per scenario: wall time, detours and stops, the local replan time as the loop
saw it (from the check that found the conflict to the cycle that took the plan: cycles of
trajectory time, and wall time), the splice lead left, and the minimum clearance of the arms and
the held object to the box in the physics.

Scene: the standard carry (UR10 pair, left TCP 0.7 m along +y, a 3 cm held object between the
TCPs), a box on the plate under the held object's path; synthetic depth clouds from a camera in
front (plate, table, a room floor so that every pixel returns, the box) plus the arms' own surface
points for the self-filter. Local and global replans run on the same map and splice times, in one
process, interleaved. The CPU share runs the ObstacleMonitor's worker thread against a loop that
calls record/check every 8 ms and hands it a 320x240 cloud every 100 ms, in real time.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from urhil.controller.kinematics import CellKinematics
from urhil.controller.motion import JointLimits, carry_trajectory
from urhil.controller.perception.distance import DistanceQuery
from urhil.controller.perception.geometry import ArmGeometry, HeldObject
from urhil.controller.perception.monitor import MonitorConfig, ObstacleMonitor
from urhil.controller.perception.occupancy import OccupancyMap, SelfFilter
from urhil.controller.perception.replan import Replanner
from urhil.controller.perception.synthetic import Box, Camera, capsule_points, cell_surfaces
from urhil.models.cell import dual_cell
from urhil.scenarios.tasks import standard_carry

from bench._stats import summary

BOX = Box((-0.055, -0.155, 0.0), (0.055, -0.055, 0.315))
ROOM_FLOOR = Box((-4.0, -4.0, -0.6), (4.0, 4.0, -0.5))
HELD = HeldObject(0.03)
DT = 0.008


def scene_cloud(kin: CellKinematics, w: int, h: int) -> np.ndarray:
    cam = Camera(width=w, height=h)
    return cam.capture([*cell_surfaces(kin.cell), ROOM_FLOOR, BOX], noise=0.002, rng=np.random.default_rng(1))


def with_arms(scene: np.ndarray, geo: ArmGeometry, q: np.ndarray) -> np.ndarray:
    """The scene plus the arms' own surface points at q (what the self-filter removes)."""
    return np.concatenate([scene, capsule_points(geo.place(q), geo.radii, 300)])


def timed(f, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        out.append(time.perf_counter() - t0)
    return out


def scenarios(n: int, clock: str | None) -> None:
    import logging

    from urhil.scenarios.library import HELD_R, get
    from urhil.scenarios.runner import evaluate, execute
    from urhil.scenarios.scene_oracles import clearances

    logging.disable(logging.WARNING)  # TOP-RA's per-candidate warnings
    for name in ("obstacle_box_push", "obstacle_box_push_cb3", "obstacle_wall", "obstacle_wall_cb3"):
        sc = get(name)
        walls, cycles, wall_ms, ahead, clear, plans, stops, passed = [], [], [], [], [], [], [], 0
        for _ in range(n):
            t0 = time.perf_counter()
            rec = execute(sc, 0, clock=clock)
            walls.append(time.perf_counter() - t0)
            passed += all(v["ok"] for v in evaluate(rec))
            dt = rec.c.period
            for r in rec.runs:
                for kind, t_job, t_take, t_s, w in r.taken:
                    if kind == "local":
                        cycles.append(round((t_take - t_job) / dt))
                        wall_ms.append(w)
                        ahead.append(t_s - t_take)
            plans.append(sum(len(r.detours) for r in rec.runs))
            stops.append(rec.result.obstacle_stops if rec.result else -1)
            clear.append(clearances(rec, "box", HELD_R)[0])
        print(f"{name} ({sc.model}, {clock or sc.clock}, {n} runs, {passed} passed): wall {summary(walls, ' s')}")
        print(f"  detours per run {plans}, obstacle stops per run {stops}; min clearance to the box "
              f"{summary(clear, ' mm', 1e3)}")
        print(f"  local replan, check -> splice as the loop saw it: {summary(cycles, ' cycles')}; "
              f"wall {summary(wall_ms, ' ms', 1e3)}; splice lead left {summary(ahead, ' ms', 1e3)}")


def bench_maps(kin: CellKinematics, geo: ArmGeometry, q0: np.ndarray) -> Any:
    # --- map update per cloud ---------------------------------------------------------------------
    snap = None
    for w, h in ((160, 120), (320, 240)):
        pts = with_arms(scene_cloud(kin, w, h), geo, q0)
        m = OccupancyMap(self_filter=SelfFilter(ArmGeometry(kin, HELD)))
        snap = m.insert(pts, 0.0, q0)
        ts = timed(lambda: m.insert(pts, 0.0, q0), 60)  # noqa: B023
        st = snap.stats
        print(f"map update {w}x{h} ({len(pts)} points, {st.in_region} in region, {st.voxels} voxels, "
              f"{st.self_voxels} self-filtered, {st.occupied} occupied): {summary(ts, ' ms', 1e3)}")
    assert snap is not None
    return snap



def bench_queries(geo: ArmGeometry, snap: Any, traj: Any) -> DistanceQuery:
    # --- distance queries ---------------------------------------------------------------------------
    dq = DistanceQuery(geo)
    qs = traj.sample_many(np.linspace(0.0, traj.duration, 200))[0]
    it = iter(np.tile(qs, (3, 1)))
    print(f"distance query (coal, {len(geo)} capsules vs the octree): "
          f"{summary(timed(lambda: dq.clearance(snap, next(it)), 600), ' ms', 1e3)}")
    it = iter(np.tile(qs, (3, 1)))
    print(f"margin query (0.16 m, early exit): {summary(timed(lambda: dq.any_conflict(snap, next(it), 0.16), 600), ' ms', 1e3)}")
    return dq


def bench_replans(kin: CellKinematics, limits: JointLimits, dq: DistanceQuery, snap: Any, traj: Any, task: Any, reps: int) -> None:
    # --- local against global, same map and splice times, interleaved ------------------------------
    rp = Replanner(kin, limits, dq)
    splices = (0.1, 0.15, 0.2, 0.25)
    local, glob, kinds = [], [], {"local": 0, "global": 0, "blocked": 0}
    for rep in range(reps):
        for t_s in splices:
            t0 = time.perf_counter()
            p = rp.local(snap, traj, t_s, task.rel)
            local.append(time.perf_counter() - t0)
            kinds[p.kind if p else "clear"] = kinds.get(p.kind if p else "clear", 0) + 1
            if rep % 4 == 0:
                t0 = time.perf_counter()
                g = rp.full(snap, traj, t_s, task.rel)
                glob.append(time.perf_counter() - t0)
                kinds[g.kind if g else "clear"] = kinds.get(g.kind if g else "clear", 0) + 1
    print(f"local replan (splice at {splices} s): {summary(local, ' ms', 1e3)}")
    print(f"global replan (same scene):          {summary(glob, ' ms', 1e3)}")
    print(f"  outcomes {kinds}; global / local median {np.median(glob) / np.median(local):.0f}x")



def bench_pipeline(kin: CellKinematics, limits: JointLimits, geo: ArmGeometry, traj: Any, task: Any, seconds: float) -> None:
    # --- the whole pipeline at 10 Hz, real time -------------------------------------------------------
    scene320 = scene_cloud(kin, 320, 240)
    for with_worker in (False, True, False, True):  # interleaved: the host's load drifts
        mon = ObstacleMonitor(kin.cell, limits, config=MonitorConfig(held=HELD))
        if with_worker:
            mon.start()
            clock = time.pthread_getcpuclockid(mon._thread.ident)  # type: ignore[union-attr]
            cpu0 = time.clock_gettime(clock)
        call, late, stops = [], [], 0
        running = traj
        t, next_cloud, t_ctrl = 0.0, 0.0, 60.0  # trajectory time restarts; controller time does not
        wall0 = time.perf_counter()
        deadline = wall0
        while time.perf_counter() - wall0 < seconds:
            c0 = time.perf_counter()
            q = running.sample(t)[0]
            mon.record(t_ctrl, q)
            plan = mon.check(running, t, task.rel)
            if plan is not None and plan.tail is not None:
                running = plan.spliced(running)
            elif plan is not None:  # blocked: a real loop stops along the path; here: start over
                running, t, next_cloud, stops = traj, 0.0, 0.0, stops + 1
            call.append(time.perf_counter() - c0)
            if t >= next_cloud:  # the sensor (not timed as the loop's): the arms where they are now
                mon.update(with_arms(scene320, geo, q), t_ctrl)
                next_cloud += 0.1
            t += DT
            t_ctrl += DT
            if t > running.duration:  # the carry again from its start: a steady load
                running, t, next_cloud = traj, 0.0, 0.0
            deadline += DT
            time.sleep(max(0.0, deadline - time.perf_counter()))
            late.append(max(0.0, time.perf_counter() - deadline))
        wall = time.perf_counter() - wall0
        label = "with the worker" if with_worker else "loop alone     "
        print(f"loop {label}: record+check+sample per cycle {summary(call, ' ms', 1e3)}; "
              f"wake-up lateness {summary(late, ' ms', 1e3)}")
        if with_worker:
            cpu = time.clock_gettime(clock) - cpu0
            mon.stop()
            s = mon.status
            print(f"  worker CPU {cpu:.2f} s in {wall:.1f} s = {100 * cpu / wall:.1f} % of one core; "
                  f"{len(s.map_s)} maps ({summary(s.map_s, ' ms', 1e3)}), {s.checks} checks "
                  f"({summary(s.check_s, ' ms', 1e3)}), plans {s.plans}, late {s.late}, stops {stops}")
    print(f"(threads alive: {threading.active_count()})")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=20, help="local replans per splice time (global: a quarter)")
    ap.add_argument("--seconds", type=float, default=6.0, help="each real-time run for the CPU share")
    ap.add_argument("--scenarios", type=int, default=0, metavar="N", help="run the obstacle scenarios N times each")
    ap.add_argument("--clock", choices=["lockstep", "realtime"], default=None, help="--scenarios: the cell's clock")
    args = ap.parse_args()
    if args.scenarios:
        scenarios(args.scenarios, args.clock)
        return

    kin = CellKinematics(dual_cell("ur10"))
    limits = JointLimits.for_cell(kin.cell)
    task = standard_carry(kin, 0.7)
    traj, _ = carry_trajectory(kin, task.q_start, [task.goal], limits)
    geo = ArmGeometry(kin, HELD)
    q0 = traj.sample(0.3)[0]
    print(f"carry: {traj.duration:.2f} s, 12 joints; box {BOX.lo} .. {BOX.hi}; held object r {HELD.radius} m")
    snap = bench_maps(kin, geo, q0)
    dq = bench_queries(geo, snap, traj)
    bench_replans(kin, limits, dq, snap, traj, task, args.reps)
    bench_pipeline(kin, limits, geo, traj, task, args.seconds)


if __name__ == "__main__":
    main()
