"""Oracles of the scene scenarios (issue #7): detours taken, obstacle stops, clearance to the objects.

Clearance is measured on what happened, not on what the controller believed: the arms' joints of
the emulator's physics trace (both arms at the same controller time) place the collision
capsules (controller.perception.geometry: the physics' own capsule figures, from models.mjcf,
plus the held object as a capsule between the TCPs), and each scene object is where its move
put it at that time. A kinematic object's pose is a function of controller time alone (the
motion starts at the cell cycle that took the request: ``RunRecord.pushes`` gives its bounds;
equal in lockstep), so it is recomputed here from the scenario's own object and push specs,
independently of the emulator's code. The exact capsule-box distance is coal's (GJK), the
library the controller's map uses as well.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import coal
import numpy as np
from urhil.controller.perception.geometry import ArmGeometry, HeldObject
from urhil.scenarios.base import Oracle, Verdict
from urhil.scenarios.tasks import paired_trace

Vec = np.ndarray


def _lerp_path(p0: Vec, move: dict, t0: float) -> Callable[[float], Vec]:
    """Centre of a kinematic object at controller time t after a move request at t0 from p0
    (axis-aligned objects: a move that turns the object is not supported here)."""
    if "rpy" in move or "angular" in move or any("rpy" in w for w in move.get("waypoints", [])):
        raise ValueError("clearance oracle: turning objects are not supported")
    if "pos" in move:
        p = np.asarray(move["pos"], dtype=float)
        return lambda t: p if t >= t0 else p0
    if "velocity" in move:
        v, dur = np.asarray(move["velocity"], dtype=float), move.get("duration")
        return lambda t: p0 + v * min(max(t - t0, 0.0), math.inf if dur is None else dur)
    times = [float(w["t"]) for w in move["waypoints"]]
    pos = [np.asarray(w["pos"], dtype=float) for w in move["waypoints"]]
    if times[0] > 0:  # from where the object was
        times, pos = [0.0, *times], [p0, *pos]
    if move.get("loop"):
        raise ValueError("clearance oracle: looping waypoints are not supported")
    ts, ps = np.array(times), np.array(pos)
    return lambda t: np.array([np.interp(t - t0, ts, ps[:, i]) for i in range(3)])


def object_paths(rec, name: str) -> list[Callable[[float], Vec]]:
    """The object's centre over time for each bound of its push time (one path if exact)."""
    obj = next(o for o in rec.scenario.objects if o["name"] == name)
    p0 = np.asarray(obj["pos"], dtype=float)
    pushes = [(p, lo, hi) for p, lo, hi in rec.pushes if p["name"] == name]
    if not pushes:
        return [lambda t: p0]
    if len(pushes) > 1:
        raise ValueError("clearance oracle: one push per object")
    p, lo, hi = pushes[0]
    move = {k: v for k, v in p.items() if k != "name"}
    return [_lerp_path(p0, move, t0) for t0 in sorted({lo, hi})]


def _capsule(a: Vec, b: Vec, r: float) -> tuple[coal.Capsule, coal.Transform3s]:
    d = b - a
    n = float(np.linalg.norm(d))
    z = d / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])
    v, c = np.cross([0.0, 0.0, 1.0], z), float(z[2])
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        rot = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:  # Rodrigues: the rotation taking +z onto the axis
        k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        rot = np.eye(3) + k + k @ k * ((1 - c) / (s * s))
    tf = coal.Transform3s()
    tf.setRotation(rot)
    tf.setTranslation((a + b) / 2)
    return coal.Capsule(r, max(n, 1e-9)), tf


def clearances(rec, name: str, held_radius: float, stride: int = 1) -> tuple[float, str, float]:
    """(min distance m, capsule label, controller time) between the arms (and the held object)
    and the object over the task's physics trace (every ``stride``-th common sample)."""
    obj = next(o for o in rec.scenario.objects if o["name"] == name)
    if obj["shape"] != "box":
        raise ValueError("clearance oracle: boxes only")
    box = coal.Box(*(2.0 * np.asarray(obj["size"], dtype=float)))
    paths = object_paths(rec, name)
    geo = ArmGeometry(rec.c.kin, HeldObject(held_radius) if held_radius > 0 else None)
    t_from = min((r.t_ctrl_start for r in rec.runs), default=0.0)
    best = (math.inf, "", math.nan)
    req, tb = coal.DistanceRequest(), coal.Transform3s()
    for t, ql, qr in paired_trace(rec, t_from)[::stride]:
        seg = geo.place(np.concatenate([ql, qr]))
        caps = [_capsule(a, b, float(r)) for (a, b), r in zip(seg, geo.radii, strict=True)]
        for path in paths:
            tb.setTranslation(path(t))
            for k, (cap, tf) in enumerate(caps):
                d = coal.distance(cap, tf, box, tb, req, coal.DistanceResult())
                if d < best[0]:
                    best = (float(d), geo.labels[k], t)
    return best


def min_clearance(name: str, min_m: float, held_radius: float) -> Oracle:
    """The arms' capsules (and the held object's) never came closer than ``min_m`` to the object."""
    def f(rec) -> Verdict:
        d, label, t = clearances(rec, name, held_radius)
        return Verdict(d >= min_m, f"min {d * 1e3:.1f} mm ({label} at {t:.3f} s; bound {min_m * 1e3:.0f} mm)")

    return Oracle(f"clearance to {name} >= {min_m * 1e3:.0f} mm (physics)", f)


def _carry_runs(rec) -> list:
    return [r for r in rec.runs if r.label == "carry"]


def detoured(kinds: tuple[str, ...] = ("local",), min_count: int = 1) -> Oracle:
    """The loop spliced at least ``min_count`` detours of these kinds into the carry."""
    def f(rec) -> Verdict:
        plans = [p for r in _carry_runs(rec) for p in r.detours]
        n = sum(1 for p in plans if p.kind in kinds)
        desc = ", ".join(f"{p.kind} {p.detour.height * 1e3:.0f} mm up over {p.detour.ramp:.2f} m ramps "
                         f"({p.compute_s * 1e3:.0f} ms)" if p.detour is not None and p.detour.direction[2] > 0.99
                         else f"{p.kind} ({p.compute_s * 1e3:.0f} ms)" for p in plans)
        return Verdict(n >= min_count, f"{n} {'/'.join(kinds)} detours (min {min_count}): {desc or 'none'}")

    return Oracle(f"detoured ({'/'.join(kinds)})", f)


def obstacle_stops(low: int = 0, high: int = 0) -> Oracle:
    """Runs the carry stopped along the path for an obstacle, in [low, high]."""
    def f(rec) -> Verdict:
        n = rec.result.obstacle_stops if rec.result is not None else 0
        why = [r.blocked.reason for r in _carry_runs(rec) if r.blocked is not None]
        return Verdict(low <= n <= high, f"{n} obstacle stops (bounds {low}..{high})"
                       + (f": {'; '.join(why)}" if why else ""))

    return Oracle("no obstacle stop" if high == 0 else f"obstacle stops in {low}..{high}", f)


def stopped_or_global() -> Oracle:
    """A path no local detour passes: the carry stopped along the path at least once, or took a
    global detour; never a local one."""
    def f(rec) -> Verdict:
        kinds = [p.kind for r in _carry_runs(rec) for p in r.detours]
        n = rec.result.obstacle_stops if rec.result is not None else 0
        ok = (n >= 1 or "global" in kinds) and "local" not in kinds
        return Verdict(ok, f"{n} obstacle stops, detours: {', '.join(kinds) or 'none'} (want a stop or a global "
                       "detour, no local one)")

    return Oracle("stopped or detoured globally", f)


__all__ = ["clearances", "detoured", "min_clearance", "object_paths", "obstacle_stops", "stopped_or_global"]
