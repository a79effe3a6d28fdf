"""The emulated cell's configuration: a YAML cell file or command-line flags, validated.

Example cell file::

    model: ur10e            # default model for every arm (ur10 = CB3 3.15, ur10e = e-Series 5.15)
    clock: realtime         # "virtual": only when granted or as fast as possible (tests);
                            # "lockstep": each cycle once every lockstep RTDE client answered
    boot: power_off         # or "running": powered with brakes released
    control: {host: 127.0.0.1, port: 8474}
    arms:
      - {name: left,  host: 127.0.0.2, base_xyz: [-0.5, 0, 0]}
      - {name: right, host: 127.0.0.3, base_xyz: [0.5, 0, 0], version: 5.11.1.108318}

    objects:                # scene objects at start (emulator.physics.objects.object_from_dict)
      - {name: crate, shape: box, size: [0.1, 0.1, 0.1], pos: [-0.8, 0.6, 0.1], kinematic: true,
         move: {velocity: [0.1, 0, 0], duration: 16}}
    sensors:                # depth sensors (emulator.sensors.depth.DepthSensorSpec); each
      - {name: top, resolution: [160, 120], rate: 10, noise: 0.002, seed: 1, port: 30010}
                            # streams docs/pointcloud.md on host:port (default: the first arm's
                            # host; 30010, then 30014, 30015, ...)

Arms default to 127.0.0.2, .3, ... on the standard ports. ``port_offset`` puts several arms on
one address: arm i listens on standard port + i * port_offset.
"""

from __future__ import annotations

import dataclasses
import ipaddress
from dataclasses import dataclass, field

from urhil.emulator.arm.arm import ArmConfig
from urhil.emulator.physics.objects import object_from_dict
from urhil.emulator.sensors.depth import DEFAULT_PORT, DepthSensorSpec
from urhil.emulator.version import CB3_DEFAULT, E_SERIES_DEFAULT, SoftwareVersion
from urhil.models.cell import row_positions
from urhil.models.mjcf import PLATE_BODY, SCENE_BODY, TABLE_BODY
from urhil.models.params import HOME_Q, get_params
from urhil.models.params import MODELS as ROBOT_MODELS
from urhil.models.ports import PORTS

STANDARD_PORTS = PORTS  # a cell's arms use these, offset per arm when they share one address
MODELS = tuple(ROBOT_MODELS)
Vec3 = tuple[float, float, float]


class ConfigError(ValueError):
    pass


@dataclass
class ArmEndpoint:
    host: str
    port_offset: int = 0

    def port(self, channel: str) -> int:
        return STANDARD_PORTS[channel] + self.port_offset


@dataclass
class ArmSpec:
    arm: ArmConfig
    endpoint: ArmEndpoint
    base_xyz: Vec3
    base_rpy: Vec3 = (0.0, 0.0, 0.0)


@dataclass
class CellConfig:
    arms: list[ArmSpec]
    clock: str = "realtime"
    control_host: str = "127.0.0.1"
    control_port: int | None = 8474  # None: no control endpoint
    trace_seconds: float = 120.0
    objects: list = field(default_factory=list)  # SceneObject at start
    object_moves: dict = field(default_factory=dict)  # object name -> its initial move request
    sensors: list[DepthSensorSpec] = field(default_factory=list)

    def summary(self) -> str:
        return ", ".join(f"{a.arm.name}@{a.endpoint.host}" for a in self.arms)


def default_version(model: str) -> SoftwareVersion:
    return E_SERIES_DEFAULT if get_params(model).e_series else CB3_DEFAULT


def _loopback(host: str, what: str) -> str:
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        raise ConfigError(f"{what}: {host!r} is not an IPv4 address") from None
    if not ip.is_loopback:
        raise ConfigError(f"{what}: {host} is not a loopback address; the emulator binds "
                          "127.0.0.0/8 only")
    return host


def build(model: str = "ur10", arms: int = 2, clock: str = "realtime", boot: str = "power_off",
          host: str | None = None, port_offset: int = 100, control_port: int | None = 8474,
          arm_overrides: list[dict] | None = None) -> CellConfig:
    """A cell of ``arms`` arms of ``model``, laid out along x (two arms: x = -0.5 and +0.5)."""
    _check_options(model, arms, clock, boot)
    names = ["left", "right"] if arms == 2 else [f"arm{i}" for i in range(arms)]
    overrides = arm_overrides or [{} for _ in range(arms)]
    if len(overrides) != arms:
        raise ConfigError("arm list length does not match the arm count")
    specs = [_arm_spec(i, ov, arms, names[i], model, boot, host, port_offset)
             for i, ov in enumerate(overrides)]
    _check_unique(specs)
    return CellConfig(arms=specs, clock=clock, control_port=control_port)


def _check_options(model: str, arms: int, clock: str, boot: str) -> None:
    if model not in MODELS:
        raise ConfigError(f"model must be one of {', '.join(MODELS)}, got {model!r}")
    if clock not in ("realtime", "virtual", "lockstep"):
        raise ConfigError(f"clock must be 'realtime', 'virtual' or 'lockstep', got {clock!r}")
    if boot not in ("power_off", "running"):
        raise ConfigError(f"boot must be 'power_off' or 'running', got {boot!r}")
    if not 1 <= arms <= 16:
        raise ConfigError(f"arms must be between 1 and 16, got {arms}")


_ARM_KEYS = {"name", "host", "port_offset", "model", "version", "base_xyz", "base_rpy",
             "serial_number", "initial_q", "boot"}


def _arm_spec(i: int, ov: dict, arms: int, default_name: str, model: str, boot: str,
              host: str | None, port_offset: int) -> ArmSpec:
    """Arm ``i`` of ``arms``: the cell's defaults, overridden by its entry ``ov``."""
    unknown = set(ov) - _ARM_KEYS
    if unknown:
        raise ConfigError(f"arm {i}: unknown keys {sorted(unknown)}")
    m = ov.get("model", model)
    version = _arm_version(i, ov, m)
    name = str(ov.get("name", default_name))
    endpoint = _arm_endpoint(i, ov, name, host, port_offset)
    xyz, rpy, q0 = _arm_pose(i, ov, name, arms)
    cfg = ArmConfig(name=name, model=m, version=version,
                    serial_number=str(ov.get("serial_number", f"2018550000{i + 1}")),
                    initial_q=q0, boot=str(ov.get("boot", boot)))
    return ArmSpec(cfg, endpoint, xyz, rpy)


def _arm_version(i: int, ov: dict, m: str) -> SoftwareVersion:
    if m not in MODELS:
        raise ConfigError(f"arm {i}: model must be one of {', '.join(MODELS)}, got {m!r}")
    try:
        version = SoftwareVersion.parse(str(ov["version"])) if "version" in ov else default_version(m)
    except ValueError as e:
        raise ConfigError(f"arm {i}: {e}") from None
    if version.is_e_series != get_params(m).e_series:
        raise ConfigError(f"arm {i}: version {version} does not fit model {m} "
                          "(ur10 runs CB3 3.x, ur10e e-Series 5.x)")
    return version


def _arm_endpoint(i: int, ov: dict, name: str, host: str | None, port_offset: int) -> ArmEndpoint:
    if host is not None:
        h, off = host, ov.get("port_offset", i * port_offset)
    else:
        h, off = ov.get("host", f"127.0.0.{2 + i}"), ov.get("port_offset", 0)
    _loopback(h, f"arm {name}")
    if h == "127.0.0.1":
        raise ConfigError(f"arm {name}: 127.0.0.1 is the PC side (clients serve their reverse "
                          "sockets there); give arms 127.0.0.2 and up")
    return ArmEndpoint(h, int(off))


def _arm_pose(i: int, ov: dict, name: str, arms: int) -> tuple[Vec3, Vec3, tuple[float, ...]]:
    """Base position and orientation in the cell (default: arm i of a row), and the initial
    joint angles."""
    xyz = tuple(float(v) for v in ov.get("base_xyz", row_positions(arms)[i]))
    rpy = tuple(float(v) for v in ov.get("base_rpy", (0.0, 0.0, 0.0)))
    if len(xyz) != 3 or len(rpy) != 3:
        raise ConfigError(f"arm {name}: base_xyz and base_rpy take 3 numbers")
    q0 = tuple(float(v) for v in ov.get("initial_q", HOME_Q))
    if len(q0) != 6:
        raise ConfigError(f"arm {name}: initial_q takes 6 joint angles")
    return (xyz[0], xyz[1], xyz[2]), (rpy[0], rpy[1], rpy[2]), q0


def _check_unique(specs: list[ArmSpec]) -> None:
    """Every arm port is bound once; arm names are unique."""
    seen = set()
    for s in specs:
        for ch in STANDARD_PORTS:
            key = (s.endpoint.host, s.endpoint.port(ch))
            if key in seen:
                raise ConfigError(f"arm {s.arm.name}: {key[0]}:{key[1]} is used twice; "
                                  "give each arm its own host or a port_offset")
            seen.add(key)
    if len({s.arm.name for s in specs}) != len(specs):
        raise ConfigError("arm names must be unique")


def load(path: str, **flags) -> CellConfig:
    """Read a YAML cell file; command-line ``flags`` that are not None override it."""
    import yaml

    try:
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f) or {}
    except OSError as e:
        raise ConfigError(f"{path}: {e.strerror}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the top level must be a mapping")
    unknown = set(data) - {"model", "clock", "boot", "arms", "host", "port_offset", "control", "objects",
                           "sensors"}
    if unknown:
        raise ConfigError(f"{path}: unknown keys {sorted(unknown)}")
    arms = data.get("arms", 2)
    overrides = None
    if isinstance(arms, list):
        if not all(isinstance(a, dict) for a in arms):
            raise ConfigError(f"{path}: each entry of arms must be a mapping")
        overrides, arms = arms, len(arms)
    elif not isinstance(arms, int):
        raise ConfigError(f"{path}: arms must be a count or a list of arm mappings")
    control = data.get("control", {}) or {}
    if not isinstance(control, dict):
        raise ConfigError(f"{path}: control must be a mapping with host and port")
    kw = dict(model=data.get("model", "ur10"), arms=arms, clock=data.get("clock", "realtime"),
              boot=data.get("boot", "power_off"), host=data.get("host"),
              port_offset=int(data.get("port_offset", 100)),
              control_port=control.get("port", 8474), arm_overrides=overrides)
    for k, v in flags.items():
        if v is not None:
            kw[k] = v
    cfg = build(**kw)
    if "host" in control:
        cfg.control_host = _loopback(str(control["host"]), "control")
    add_objects(cfg, data.get("objects") or [], path)
    add_sensors(cfg, data.get("sensors") or [], path)
    return cfg


def add_objects(cfg: CellConfig, entries: list, where: str = "objects") -> None:
    if not isinstance(entries, list):
        raise ConfigError(f"{where}: objects must be a list of mappings")
    for i, e in enumerate(entries):
        try:
            obj, move = object_from_dict(e)
        except (ValueError, TypeError) as err:
            raise ConfigError(f"{where}: object {i}: {err}") from None
        if any(o.name == obj.name for o in cfg.objects):
            raise ConfigError(f"{where}: object name {obj.name!r} is used twice")
        if obj.name in (PLATE_BODY, TABLE_BODY, SCENE_BODY) or any(
                obj.name == s.arm.name or obj.name.startswith(s.arm.name + "_") for s in cfg.arms):
            raise ConfigError(f"{where}: object name {obj.name!r} clashes with the cell's names")
        cfg.objects.append(obj)
        if move is not None:
            cfg.object_moves[obj.name] = move


def add_sensors(cfg: CellConfig, entries: list, where: str = "sensors") -> None:
    """Depth sensors. One without a port gets the first free of 30010, 30014, 30015, ... on its
    host (30011-30013 are UR ports)."""
    if not isinstance(entries, list):
        raise ConfigError(f"{where}: sensors must be a list of mappings")
    for e in entries:
        i = len(cfg.sensors)
        try:
            d = dict(e) if isinstance(e, dict) else e
            if isinstance(d, dict):
                d.setdefault("name", "depth" if i == 0 else f"depth{i}")
            spec = DepthSensorSpec.from_dict(d)
        except (ValueError, TypeError) as err:
            raise ConfigError(f"{where}: sensor {i}: {err}") from None
        host = spec.host or cfg.arms[0].endpoint.host
        _loopback(host, f"sensor {spec.name}")
        taken = {(s.endpoint.host, s.endpoint.port(ch)) for s in cfg.arms for ch in STANDARD_PORTS}
        taken |= {(x.host or cfg.arms[0].endpoint.host, x.port) for x in cfg.sensors}
        if "port" not in d:
            port = next(p for p in (DEFAULT_PORT, *range(30014, 65536)) if (host, p) not in taken)
            spec = dataclasses.replace(spec, port=port)
        elif (host, spec.port) in taken:
            raise ConfigError(f"{where}: sensor {spec.name}: {host}:{spec.port} is taken")
        if any(x.name == spec.name for x in cfg.sensors):
            raise ConfigError(f"{where}: sensor name {spec.name!r} is used twice")
        cfg.sensors.append(spec)


__all__ = ["ArmEndpoint", "ArmSpec", "CellConfig", "ConfigError", "STANDARD_PORTS", "add_objects",
           "add_sensors", "build", "load", "field"]
