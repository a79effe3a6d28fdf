"""The controller's cell file (YAML): where the arms are and how to drive them.

    model: ur10e              # ur10 | ur10e (each arm may override)
    backend: own              # own (controller.driver) | ur_rtde
    pc_host: 127.0.0.1        # the PC as the robots see it (reverse sockets)
    reverse_port: 50001       # own backend: 4 ports per arm from here (left 50001-50004, right 50005-50008)
    clock: realtime           # realtime | lockstep (emulated cells only)
    execution: stream         # stream (a servo target per cycle) | forward (the robots interpolate the
                              # planned trajectory themselves: backend own, clock realtime)
    emulated: false           # true: the arms are urhil emulators
    auto_unlock: false        # unlock protective stops without asking (emulated cells only)
    arms:
      - {name: left,  host: 127.0.0.2, base_xyz: [-0.5, 0, 0]}
      - {name: right, host: 127.0.0.3, base_xyz: [0.5, 0, 0]}
    obstacles:                # optional: obstacle-aware carries (controller.perception, issue #7)
      cloud: 127.0.0.2:30010  # the point-cloud stream (docs/pointcloud.md); default: first arm's host, 30010
      safety: 0.15            # m the arms' capsules keep from any occupied voxel
      resolution: 0.02        # m, voxel edge
      region: {lo: [-0.8, -0.6, 0.0], hi: [0.8, 0.6, 1.2]}   # m, world: the map's extent
      held_radius: 0.03       # m, the carried object as a capsule between the TCPs (0: none)
      global: true            # the global search when no local detour is found
      wait: 30                # s a carry waits, stopped, for a blocked path to clear
      latency: 0.02           # s, lockstep: from a cloud's end to the cycle that takes it

Real arms: ``auto_unlock`` and ``clock: lockstep`` are refused unless ``emulated: true``.
``execution: forward`` needs the own backend (the urhil robot program's trajectory channel) and
the real-time clock; ``obstacles`` needs ``execution: stream`` (a forwarded trajectory runs on
the robots and cannot be detoured mid-run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from urhil.models.cell import DUAL_BASES, ArmMount, CellDescription, row_positions
from urhil.models.params import MODELS as ROBOT_MODELS


class ConfigError(ValueError):
    pass


@dataclass(frozen=True)
class ArmEntry:
    name: str
    host: str
    model: str
    base_xyz: tuple[float, float, float]
    base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ObstacleConfig:
    host: str
    port: int = 30010
    safety: float = 0.15
    resolution: float = 0.02
    region_lo: tuple[float, float, float] = (-0.8, -0.6, 0.0)
    region_hi: tuple[float, float, float] = (0.8, 0.6, 1.2)
    held_radius: float = 0.03
    use_global: bool = True
    wait: float = 30.0
    latency: float = 0.02

    def monitor(self, cell: CellDescription, limits=None, tcps=(None, None)):
        """The ObstacleMonitor this section describes."""
        from urhil.controller.motion import JointLimits
        from urhil.controller.perception.geometry import HeldObject
        from urhil.controller.perception.monitor import MonitorConfig, ObstacleMonitor
        from urhil.controller.perception.occupancy import Region
        from urhil.controller.perception.replan import ReplanConfig

        held = HeldObject(self.held_radius) if self.held_radius > 0 else None
        cfg = MonitorConfig(replan=ReplanConfig(safety=self.safety), use_global=self.use_global, held=held,
                            region=Region(self.region_lo, self.region_hi), resolution=self.resolution)
        return ObstacleMonitor(cell, limits if limits is not None else JointLimits.for_cell(cell), tcps, cfg)


OBSTACLE_KEYS = {"cloud", "safety", "resolution", "region", "held_radius", "global", "wait", "latency"}


def _number(d: dict, key: str, default: float, *, lo: float = 0.0, strict: bool = True) -> float:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < lo \
            or (strict and v == lo):
        raise ConfigError(f"obstacles: {key} must be a number {'>' if strict else '>='} {lo}, got {v!r}")
    return float(v)


def obstacles_from_dict(d: object, first_host: str) -> ObstacleConfig:
    if not isinstance(d, dict):
        raise ConfigError("obstacles: a mapping (cloud, safety, resolution, region, held_radius, global, wait, latency)")
    unknown = set(d) - OBSTACLE_KEYS
    if unknown:
        raise ConfigError(f"obstacles: unknown keys {sorted(unknown)}; known: {sorted(OBSTACLE_KEYS)}")
    host, port = first_host, 30010
    if "cloud" in d:
        h, sep, p = str(d["cloud"]).rpartition(":")
        if not sep or not h or not p.isdigit() or not 0 < int(p) < 65536:
            raise ConfigError(f"obstacles: cloud takes HOST:PORT, got {d['cloud']!r}")
        host, port = h, int(p)
    region = d.get("region", {})
    if not isinstance(region, dict) or set(region) - {"lo", "hi"}:
        raise ConfigError(f"obstacles: region takes lo and hi (3 numbers each), got {region!r}")
    lo = region.get("lo", ObstacleConfig.region_lo)
    hi = region.get("hi", ObstacleConfig.region_hi)
    try:
        lo3, hi3 = tuple(float(v) for v in lo), tuple(float(v) for v in hi)
    except (TypeError, ValueError):
        raise ConfigError(f"obstacles: region lo / hi take 3 numbers, got {lo!r} / {hi!r}") from None
    if len(lo3) != 3 or len(hi3) != 3 or not all(a < b for a, b in zip(lo3, hi3, strict=True)):
        raise ConfigError(f"obstacles: region needs lo < hi on every axis, got {lo3} / {hi3}")
    use_global = d.get("global", True)
    if not isinstance(use_global, bool):
        raise ConfigError(f"obstacles: global is true or false, got {use_global!r}")
    return ObstacleConfig(host, port, _number(d, "safety", 0.15), _number(d, "resolution", 0.02),
                          lo3, hi3, _number(d, "held_radius", 0.03, strict=False), use_global,
                          _number(d, "wait", 30.0, strict=False), _number(d, "latency", 0.02, strict=False))


@dataclass(frozen=True)
class ControllerConfig:
    arms: tuple[ArmEntry, ...]
    backend: str = "own"
    pc_host: str = "127.0.0.1"
    reverse_port: int = 50001
    clock: str = "realtime"
    emulated: bool = False
    auto_unlock: bool = False
    execution: str = "stream"
    extra: dict = field(default_factory=dict)
    obstacles: ObstacleConfig | None = None

    @property
    def cell(self) -> CellDescription:
        return CellDescription(tuple(ArmMount(a.name, a.model, a.base_xyz, a.base_rpy) for a in self.arms))


KEYS = {"model", "backend", "pc_host", "reverse_port", "clock", "emulated", "auto_unlock", "execution", "arms",
        "obstacles"}


def _arm_from_dict(i: int, a: dict, model: str) -> ArmEntry:
    """Arm i of the cell file (``model``: the file's default)."""
    if "host" not in a:
        raise ConfigError(f"arm {i}: host is required")
    xyz = tuple(float(v) for v in a.get("base_xyz", row_positions(2)[i]))
    rpy = tuple(float(v) for v in a.get("base_rpy", (0.0, 0.0, 0.0)))
    if len(xyz) != 3 or len(rpy) != 3:
        raise ConfigError(f"arm {i}: base_xyz / base_rpy take 3 numbers")
    m = str(a.get("model", model))
    if m not in ROBOT_MODELS:
        raise ConfigError(f"arm {i}: model must be ur10 or ur10e, got {m!r}")
    return ArmEntry(str(a.get("name", ("left", "right")[i])), str(a["host"]), m, xyz, rpy)


def _check(cfg: ControllerConfig) -> ControllerConfig:
    """The choices that exclude each other (see the module doc)."""
    if cfg.backend not in ("own", "ur_rtde"):
        raise ConfigError(f"backend must be own or ur_rtde, got {cfg.backend!r}")
    if cfg.clock not in ("realtime", "lockstep"):
        raise ConfigError(f"clock must be realtime or lockstep, got {cfg.clock!r}")
    if cfg.execution not in ("stream", "forward"):
        raise ConfigError(f"execution must be stream or forward, got {cfg.execution!r}")
    if cfg.execution == "forward" and (cfg.backend != "own" or cfg.clock != "realtime"):
        raise ConfigError("execution: forward needs backend: own (the urhil robot program's trajectory channel) "
                          "and clock: realtime")
    if cfg.obstacles is not None and cfg.execution != "stream":
        raise ConfigError("obstacles need execution: stream (a forwarded trajectory runs on the robots and cannot "
                          "be detoured or stopped along its path mid-run)")
    if cfg.clock == "lockstep" and not cfg.emulated:
        raise ConfigError("clock: lockstep exists on emulated cells only (set emulated: true)")
    if cfg.auto_unlock and not cfg.emulated:
        raise ConfigError("auto_unlock is for emulated cells only: real arms need an operator's confirmation")
    return cfg


def from_dict(d: dict) -> ControllerConfig:
    unknown = set(d) - KEYS
    if unknown:
        raise ConfigError(f"unknown keys {sorted(unknown)}; known: {sorted(KEYS)}")
    model = str(d.get("model", "ur10"))
    arms_raw = d.get("arms") or [{"name": "left", "host": "127.0.0.2", "base_xyz": DUAL_BASES["left"]},
                                 {"name": "right", "host": "127.0.0.3", "base_xyz": DUAL_BASES["right"]}]
    if len(arms_raw) != 2:
        raise ConfigError("the dual-arm controller takes exactly two arms")
    arms = [_arm_from_dict(i, a, model) for i, a in enumerate(arms_raw)]
    return _check(ControllerConfig(tuple(arms), str(d.get("backend", "own")), str(d.get("pc_host", "127.0.0.1")),
                                   int(d.get("reverse_port", 50001)), str(d.get("clock", "realtime")),
                                   bool(d.get("emulated", False)), bool(d.get("auto_unlock", False)),
                                   str(d.get("execution", "stream")),
                                   obstacles=obstacles_from_dict(d["obstacles"], arms[0].host)
                                   if d.get("obstacles") is not None else None))


def load(path: str) -> ControllerConfig:
    import yaml

    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a cell file is a mapping")
    return from_dict(data)


def build_controller(cfg: ControllerConfig, confirm=None, **kw):
    """The DualArmController the cell file describes (not connected)."""
    from urhil.controller.dual import DualArmController
    from urhil.controller.hal import make_backend
    from urhil.controller.kinematics import CellKinematics

    lockstep = cfg.clock == "lockstep"
    bs = [make_backend(cfg.backend, a.name, a.host, index=i, pc_host=cfg.pc_host, reverse_base=cfg.reverse_port,
                       lockstep=lockstep) for i, a in enumerate(cfg.arms)]
    ob = cfg.obstacles
    if ob is not None and "obstacles" not in kw:
        from urhil.controller.perception.feed import CloudFeed

        mon = ob.monitor(cfg.cell, kw.get("limits"), kw.get("tcps", (None, None)))
        kw.update(obstacles=mon, clouds=CloudFeed(mon, ob.host, ob.port, lockstep=lockstep, latency=ob.latency),
                  obstacle_wait=ob.wait)
    return DualArmController(bs, CellKinematics(cfg.cell), lockstep=lockstep, auto_unlock=cfg.auto_unlock,
                             emulated=cfg.emulated, confirm=confirm, execution=cfg.execution, **kw)
