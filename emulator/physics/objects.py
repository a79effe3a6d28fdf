"""Kinematic motion of scene objects: a pose as a pure function of cell time.

A kinematic object (a MuJoCo mocap body) is moved by the cell, not by physics: once per cycle,
before the physics steps, the cell sets its pose to ``motion.pose(t)`` with ``t`` the cell's
controller time. Motions depend on that time alone, so a run on the virtual clock replays
exactly. A move request (control endpoint, cell file) is one of::

    {"pos": [x, y, z], "rpy": [r, p, y]}                  a new pose now (rpy optional: kept)
    {"velocity": [vx, vy, vz], "angular": [wx, wy, wz], "duration": s}
                                                          constant twist in the world frame from
                                                          the current pose (angular and duration
                                                          optional; without a duration: forever)
    {"waypoints": [{"t": s, "pos": [...], "rpy": [...]}, ...], "loop": false}
                                                          piecewise linear in time, t relative to
                                                          the request; before the first waypoint
                                                          the object moves from where it is;
                                                          after the last it holds, or with loop
                                                          starts over (a conveyor's next box)

Orientation is a unit quaternion (w, x, y, z); between waypoints it is interpolated linearly
and normalised (nlerp: good enough for the small turns of a scene object).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from urhil.models.mjcf import SceneObject, rpy_to_quat

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def _vec(v, what: str, n: int = 3) -> tuple[float, ...]:
    if not isinstance(v, Sequence) or isinstance(v, str) or len(v) != n:
        raise ValueError(f"{what} takes {n} numbers, got {v!r}")
    out = tuple(float(x) for x in v)
    if not all(math.isfinite(x) for x in out):
        raise ValueError(f"{what} must be finite, got {v!r}")
    return out


def _flag(d: dict, key: str) -> bool:
    v = d.get(key, False)
    if not isinstance(v, bool):
        raise ValueError(f"{key} is true or false, got {v!r}")
    return v


def _qmul(a: Sequence[float], b: Sequence[float]) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _rotvec_quat(w: Sequence[float], dt: float) -> Quat:
    angle = math.sqrt(sum(x * x for x in w)) * dt
    if angle < 1e-15:
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(angle / 2) / (angle / dt)
    return (math.cos(angle / 2), w[0] * s, w[1] * s, w[2] * s)


@dataclass(frozen=True)
class Hold:
    pos: Vec3
    quat: Quat

    def pose(self, t: float) -> tuple[Vec3, Quat]:
        return self.pos, self.quat

    def done(self, t: float) -> bool:
        return True


@dataclass(frozen=True)
class Twist:
    t0: float
    pos: Vec3
    quat: Quat
    velocity: Vec3
    angular: Vec3
    duration: float | None

    def pose(self, t: float) -> tuple[Vec3, Quat]:
        dt = max(0.0, t - self.t0)
        if self.duration is not None:
            dt = min(dt, self.duration)
        p = tuple(p0 + v * dt for p0, v in zip(self.pos, self.velocity, strict=True))
        q = _qmul(_rotvec_quat(self.angular, dt), self.quat)  # world-frame angular velocity
        return p, q  # type: ignore[return-value]

    def done(self, t: float) -> bool:
        return self.duration is not None and t - self.t0 >= self.duration


@dataclass(frozen=True)
class Waypoints:
    t0: float
    times: tuple[float, ...]  # relative to t0, strictly increasing, times[0] == 0
    pos: tuple[Vec3, ...]
    quat: tuple[Quat, ...]
    loop: bool

    def pose(self, t: float) -> tuple[Vec3, Quat]:
        s = max(0.0, t - self.t0)
        end = self.times[-1]
        if self.loop and end > 0:
            s = math.fmod(s, end)
        if s >= end:
            return self.pos[-1], self.quat[-1]
        i = int(np.searchsorted(self.times, s, side="right")) - 1
        a = (s - self.times[i]) / (self.times[i + 1] - self.times[i])
        p = tuple(x + (y - x) * a for x, y in zip(self.pos[i], self.pos[i + 1], strict=True))
        q0, q1 = self.quat[i], self.quat[i + 1]
        if sum(x * y for x, y in zip(q0, q1, strict=True)) < 0:  # the short way round
            q1 = tuple(-x for x in q1)  # type: ignore[assignment]
        q = [x + (y - x) * a for x, y in zip(q0, q1, strict=True)]
        n = math.sqrt(sum(x * x for x in q))
        return p, tuple(x / n for x in q)  # type: ignore[return-value]

    def done(self, t: float) -> bool:
        return not self.loop and t - self.t0 >= self.times[-1]


Motion = Hold | Twist | Waypoints
MAX_WAYPOINTS = 10_000


def parse_move(req: dict, pos: Vec3, quat: Quat, t0: float) -> Motion:
    """A motion from a move request (see the module docstring), starting at cell time ``t0``
    from the current pose (pos, quat). ValueError with a clear message for bad input."""
    if not isinstance(req, dict):
        raise ValueError("a move is a mapping with pos, velocity or waypoints")
    kinds = [k for k in _MOVE_KEYS if k in req]
    if len(kinds) != 1:
        raise ValueError("a move takes exactly one of pos, velocity, waypoints")
    unknown = set(req) - _MOVE_KEYS[kinds[0]]
    if unknown:
        raise ValueError(f"unknown keys for a {kinds[0]} move: {sorted(unknown)}")
    if kinds[0] == "pos":
        q = rpy_to_quat(_vec(req["rpy"], "rpy")) if "rpy" in req else quat
        return Hold(_vec(req["pos"], "pos"), q)  # type: ignore[arg-type]
    if kinds[0] == "velocity":
        return _twist(req, pos, quat, t0)
    return _waypoints(req, pos, quat, t0)


_MOVE_KEYS = {"pos": {"pos", "rpy"}, "velocity": {"velocity", "angular", "duration"},
              "waypoints": {"waypoints", "loop"}}


def _twist(req: dict, pos: Vec3, quat: Quat, t0: float) -> Twist:
    duration = req.get("duration")
    if duration is not None:
        duration = float(duration)
        if not duration >= 0 or not math.isfinite(duration):
            raise ValueError(f"duration must be >= 0 s, got {req['duration']!r}")
    return Twist(t0, pos, quat, _vec(req["velocity"], "velocity"),  # type: ignore[arg-type]
                 _vec(req.get("angular", (0, 0, 0)), "angular"), duration)  # type: ignore[arg-type]


def _waypoints(req: dict, pos: Vec3, quat: Quat, t0: float) -> Waypoints:
    wps = req["waypoints"]
    if not isinstance(wps, list) or not wps or len(wps) > MAX_WAYPOINTS:
        raise ValueError(f"waypoints: a list of 1 to {MAX_WAYPOINTS} mappings with t and pos")
    times: list[float] = []
    ps: list[tuple[float, ...]] = []
    qs: list[Quat] = []
    q_prev = quat
    for i, w in enumerate(wps):
        t = _waypoint_time(i, w, times[-1] if times else None)
        q_prev = rpy_to_quat(_vec(w["rpy"], f"waypoint {i} rpy")) if "rpy" in w else q_prev
        times.append(t)
        ps.append(_vec(w["pos"], f"waypoint {i} pos"))
        qs.append(q_prev)
    if times[0] > 0:  # from where the object is now
        times.insert(0, 0.0)
        ps.insert(0, pos)
        qs.insert(0, quat)
    return Waypoints(t0, tuple(times), tuple(ps), tuple(qs), _flag(req, "loop"))  # type: ignore[arg-type]


def _waypoint_time(i: int, w: object, t_prev: float | None) -> float:
    if not isinstance(w, dict) or "t" not in w or "pos" not in w or set(w) - {"t", "pos", "rpy"}:
        raise ValueError(f"waypoint {i}: a mapping with t, pos and optional rpy, got {w!r}")
    t = float(w["t"])
    if not math.isfinite(t) or t < 0 or (t_prev is not None and t <= t_prev):
        raise ValueError(f"waypoint {i}: t must be >= 0 s and increasing, got {w['t']!r}")
    return t


OBJECT_KEYS = {"name", "shape", "size", "pos", "rpy", "mass", "rgba", "friction", "kinematic", "move"}


def object_from_dict(d: dict) -> tuple[SceneObject, dict | None]:
    """A scene object from a mapping (cell file, control endpoint) and its optional initial
    ``move`` (a move request, see above). ValueError with a clear message for bad input."""
    if not isinstance(d, dict):
        raise ValueError("an object is a mapping with name, shape, size and pos")
    unknown = set(d) - OBJECT_KEYS
    if unknown:
        raise ValueError(f"unknown object keys {sorted(unknown)}; known: {sorted(OBJECT_KEYS)}")
    missing = {"name", "shape", "size", "pos"} - set(d)
    if missing:
        raise ValueError(f"an object needs {sorted(missing)}")
    size = d["size"]
    if not isinstance(size, list | tuple) or not all(isinstance(x, int | float) for x in size):
        raise ValueError(f"size takes a list of numbers, got {size!r}")
    kw: dict = {"name": str(d["name"]), "shape": str(d["shape"]), "size": tuple(float(x) for x in size),
                "pos": _vec(d["pos"], "pos"), "kinematic": _flag(d, "kinematic")}
    if "rpy" in d:
        kw["rpy"] = _vec(d["rpy"], "rpy")
    if d.get("mass") is not None:
        kw["mass"] = float(d["mass"])
    if "rgba" in d:
        kw["rgba"] = _vec(d["rgba"], "rgba", 4)
    if "friction" in d:
        kw["friction"] = float(d["friction"])
    move = d.get("move")
    if move is not None and not kw["kinematic"]:
        raise ValueError(f"object {kw['name']!r}: only a kinematic object takes a move")
    obj = SceneObject(**kw)
    if move is not None:  # validated now, started when the cell places the object
        parse_move(move, obj.pos, rpy_to_quat(obj.rpy), 0.0)
    return obj, move
