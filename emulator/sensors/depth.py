"""An emulated depth sensor: MuJoCo ray casts on a pinhole grid, a point cloud in the world frame.

Sensor frame (REP 103 body convention): x along the optical axis, y to the left of the image,
z up in the image. ``rpy`` places it in the world as R = Rz(yaw) Ry(pitch) Rx(roll), like the
arm mounts. Pixel (u, v), u = 0 the leftmost column and v = 0 the top row, looks along the
sensor-frame direction (1, tan(h/2) (1 - (2u + 1)/w), tan(v/2) (1 - (2v + 1)/h)), normalised:
the rays of an ideal pinhole camera with those fields of view.

Timing is in controller time. The cell runs ``on_cycle`` after the physics of every cycle; a
cloud spans ``every`` cycles (the rate rounded to a whole number of cycles, at least one):
cloud n is exposed during cycles [n every, (n + 1) every) and published at the end of the
last. With the ``rolling`` shutter (default) each of those cycles casts its share of the rows
(top first) against the state at the end of that cycle, so a 320x240 cloud costs ~1/every of
itself per cycle instead of one long stall (and a moving object shears, as on a rolling-shutter
camera); ``global`` casts every ray in the last cycle.

Measurement: a ray that hits a geom within ``range_max`` gives range r + N(0, noise) (axial
noise, one draw per ray per cloud from a generator seeded with ``seed``, so a cloud depends on
the seed and the scene only); it is kept if that measured range lies in [range_min,
range_max]. Rays see every geom by default (plate, table, scene objects, arms) and carry no
labels; ``see_arms: false`` leaves the arms out, as a self-filtering setup would (the arms'
geoms are in their own geom group, see models.mjcf).
"""

from __future__ import annotations

import collections
import ipaddress
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray
from urhil.models.kinematics import rpy_to_matrix
from urhil.models.mjcf import ARM_GEOM_GROUP, ENV_GEOM_GROUP, rpy_to_quat

Vec3 = tuple[float, float, float]

DEFAULT_PORT = 30010  # next to the UR ports, used by none of them (30011-30013 are)
# Above and in front of the dual cell (table side, +y), tilted down: the 75 x 55 deg frustum
# holds the whole region of interest x in [-0.8, 0.8], y in [-0.6, 0.6], z in [0, 1.2] m.
DEFAULT_POS: Vec3 = (0.0, 1.6, 2.0)
DEFAULT_RPY: Vec3 = (0.0, 0.73, -math.pi / 2)
MAX_RAYS = 1_000_000
SHUTTERS = ("rolling", "global")


@dataclass(frozen=True)
class DepthSensorSpec:
    name: str = "depth"
    pos: Vec3 = DEFAULT_POS
    rpy: Vec3 = DEFAULT_RPY
    hfov: float = 75.0  # deg
    vfov: float = 55.0
    width: int = 160
    height: int = 120
    rate: float = 10.0  # Hz of controller time, rounded to a whole number of cell cycles
    range_min: float = 0.3  # m
    range_max: float = 4.0
    noise: float = 0.0  # m, standard deviation of the axial noise
    seed: int = 0
    see_arms: bool = True
    shutter: str = "rolling"
    host: str | None = None  # the cloud service's address; None: the cell's first arm's
    port: int = DEFAULT_PORT

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"sensor name must be an identifier, got {self.name!r}")
        if len(self.pos) != 3 or len(self.rpy) != 3:
            raise ValueError("sensor pos and rpy take 3 numbers each")
        if not (0 < self.hfov < 180 and 0 < self.vfov < 180):
            raise ValueError(f"fields of view must be in (0, 180) deg, got {self.hfov} x {self.vfov}")
        if self.width < 1 or self.height < 1 or self.width * self.height > MAX_RAYS:
            raise ValueError(f"resolution must be at least 1x1 and at most {MAX_RAYS} rays, "
                             f"got {self.width}x{self.height}")
        if not self.rate > 0:
            raise ValueError(f"rate must be > 0 Hz, got {self.rate}")
        if not 0 <= self.range_min < self.range_max:
            raise ValueError(f"need 0 <= range_min < range_max, got {self.range_min}, {self.range_max}")
        if self.noise < 0:
            raise ValueError(f"noise must be >= 0 m, got {self.noise}")
        if self.shutter not in SHUTTERS:
            raise ValueError(f"shutter is one of {', '.join(SHUTTERS)}, got {self.shutter!r}")
        if self.host is not None and not _is_loopback(self.host):
            raise ValueError(f"sensor host {self.host} is not a loopback address; the emulator binds "
                             "127.0.0.0/8 only")
        if not 1 <= self.port <= 65535:
            raise ValueError(f"port must be in 1..65535, got {self.port}")

    @classmethod
    def from_dict(cls, d: dict) -> DepthSensorSpec:
        """From a cell-file mapping; ``resolution: [w, h]`` and ``range: [min, max]`` are
        accepted for width/height and range_min/range_max."""
        if not isinstance(d, dict):
            raise ValueError("a sensor is a mapping")
        d = dict(d)
        kind = d.pop("type", "depth")
        if kind != "depth":
            raise ValueError(f"unknown sensor type {kind!r} (only depth)")
        if "resolution" in d:
            d["width"], d["height"] = _pair(d.pop("resolution"), "resolution")
        if "range" in d:
            d["range_min"], d["range_max"] = _pair(d.pop("range"), "range")
        known = {f.name: f for f in fields(cls)}
        unknown = set(d) - set(known)
        if unknown:
            raise ValueError(f"unknown sensor keys {sorted(unknown)}")
        kw: dict[str, Any] = {k: _FIELD_TYPES.get(k, _float)(k, v) for k, v in d.items()}
        return cls(**kw)


def _float(k: str, v: Any) -> float:
    return float(v)


def _see_arms(k: str, v: Any) -> bool:
    if not isinstance(v, bool):
        raise ValueError(f"see_arms is true or false, got {v!r}")
    return v


# How each cell-file key becomes a field value (any other key: a float).
_FIELD_TYPES: dict[str, Callable[[str, Any], Any]] = {
    "pos": lambda k, v: tuple(float(x) for x in v),
    "rpy": lambda k, v: tuple(float(x) for x in v),
    "width": lambda k, v: int(v),
    "height": lambda k, v: int(v),
    "seed": lambda k, v: int(v),
    "port": lambda k, v: int(v),
    "name": lambda k, v: str(v),
    "shutter": lambda k, v: str(v),
    "host": lambda k, v: None if v is None else str(v),
    "see_arms": _see_arms,
}


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _pair(v, what: str) -> tuple:
    if not isinstance(v, list | tuple) or len(v) != 2:
        raise ValueError(f"{what} takes two numbers")
    return tuple(v)


def ray_directions(spec: DepthSensorSpec) -> NDArray[np.float64]:
    """(height * width, 3) unit directions in the sensor frame, row-major from the top left."""
    ty, tz = math.tan(math.radians(spec.hfov) / 2), math.tan(math.radians(spec.vfov) / 2)
    y = ty * (1 - (2 * np.arange(spec.width) + 1) / spec.width)
    z = tz * (1 - (2 * np.arange(spec.height) + 1) / spec.height)
    zz, yy = np.meshgrid(z, y, indexing="ij")
    d = np.stack([np.ones_like(yy), yy, zz], axis=-1).reshape(-1, 3)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@dataclass
class Cloud:
    """One published cloud (what docs/pointcloud.md puts on the wire)."""

    sensor: str
    seq: int
    t_start_ns: int  # controller time of the state the first rows saw
    t_end_ns: int  # ... and the last rows: when the cloud was published
    pos: Vec3  # sensor origin in the world
    quat: tuple[float, float, float, float]  # sensor orientation (w, x, y, z) in the world
    width: int
    height: int
    rolling: bool
    points: NDArray[np.float32]  # (n, 3) world frame, metres


class DepthSensor:
    def __init__(self, spec: DepthSensorSpec, cycle_s: float) -> None:
        self.spec = spec
        self.every = max(1, round(1.0 / (spec.rate * cycle_s)))
        self.rate = 1.0 / (self.every * cycle_s)  # the rate it really has
        self.origin = np.array(spec.pos, dtype=np.float64)
        r = rpy_to_matrix(*spec.rpy)
        self.quat = rpy_to_quat(spec.rpy)
        self.dirs = np.ascontiguousarray(ray_directions(spec) @ r.T)  # world frame
        self.n = spec.width * spec.height
        self._dist = np.full(self.n, -1.0)
        self._geom = np.full(self.n, -1, dtype=np.int32)
        groups = np.zeros(6, dtype=np.uint8)
        groups[ENV_GEOM_GROUP] = 1
        if spec.see_arms:
            groups[ARM_GEOM_GROUP] = 1
        self._groups = groups
        self._rng = np.random.default_rng(spec.seed)
        self._t_start = 0
        self._parts: list[NDArray[np.float32]] = []  # points of the cloud in progress, per slice
        self._cost_ns = 0  # thread CPU of the cloud in progress
        self.seq = 0  # sequence number of the next cloud
        self.cloud_cpu_ns: collections.deque[int] = collections.deque(maxlen=1000)
        self.last: Cloud | None = None

    def _rows(self, phase: int) -> tuple[int, int]:
        """Rows cast in this phase of the cloud (rolling: a share each cycle)."""
        h, e = self.spec.height, self.every
        if self.spec.shutter == "global":
            return (0, h) if phase == e - 1 else (0, 0)
        return phase * h // e, (phase + 1) * h // e

    def on_cycle(self, physics, cycle: int, t_ns: int) -> Cloud | None:
        """After the physics of cell cycle ``cycle``, whose end state is at controller time
        ``t_ns``: cast this cycle's rows; the finished cloud when this cycle completes one."""
        t0 = time.thread_time_ns()
        phase = cycle % self.every
        if phase == 0:
            self._t_start = t_ns
            self._parts = []
        r0, r1 = self._rows(phase)
        if r1 > r0:
            self._measure(physics, r0 * self.spec.width, r1 * self.spec.width)
        cloud = None
        if phase == self.every - 1:
            cloud = self._finish(t_ns)
        self._cost_ns += time.thread_time_ns() - t0
        if cloud is not None:
            self.cloud_cpu_ns.append(self._cost_ns)
            self._cost_ns = 0
        return cloud

    def _measure(self, physics, a: int, b: int) -> None:
        """Rays a..b: cast, noise, range gate, points (each slice now, so the cycle that
        publishes does not pay for the whole cloud)."""
        s = self.spec
        dist, dirs = self._dist[a:b], self.dirs[a:b]
        physics.cast_rays(self.origin, dirs, self._groups, s.range_max, dist, self._geom[a:b])
        r = dist
        if s.noise > 0:  # every ray draws, in row order: the same numbers for either shutter
            r = dist + self._rng.standard_normal(b - a) * s.noise
        keep = (dist >= 0) & (r >= s.range_min) & (r <= s.range_max)
        self._parts.append((self.origin + dirs[keep] * r[keep, None]).astype(np.float32))

    def _finish(self, t_ns: int) -> Cloud:
        s = self.spec
        parts = self._parts
        pts = parts[0] if len(parts) == 1 else np.concatenate(parts) if parts else np.zeros((0, 3), np.float32)
        self._parts = []
        cloud = Cloud(s.name, self.seq, self._t_start if s.shutter == "rolling" else t_ns, t_ns,
                      s.pos, self.quat, s.width, s.height, s.shutter == "rolling", pts)
        self.seq += 1
        self.last = cloud
        return cloud

    def summary(self) -> dict:
        cpu = sorted(self.cloud_cpu_ns)
        s = self.spec
        return {
            "name": s.name, "resolution": [s.width, s.height], "fov_deg": [s.hfov, s.vfov],
            "pos": list(s.pos), "rpy": list(s.rpy), "rate_hz": self.rate, "every_cycles": self.every,
            "shutter": s.shutter, "see_arms": s.see_arms, "noise_m": s.noise, "seed": s.seed,
            "range_m": [s.range_min, s.range_max], "clouds": self.seq,
            "last_points": None if self.last is None else len(self.last.points),
            "cloud_cpu_us": {"median": cpu[len(cpu) // 2] / 1e3 if cpu else None,
                             "p99": cpu[int(len(cpu) * 0.99)] / 1e3 if cpu else None},
        }
