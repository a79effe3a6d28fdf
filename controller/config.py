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

Real arms: ``auto_unlock`` and ``clock: lockstep`` are refused unless ``emulated: true``.
``execution: forward`` needs the own backend (the urhil robot program's trajectory channel) and
the real-time clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from models.cell import ArmMount, CellDescription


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

    @property
    def cell(self) -> CellDescription:
        return CellDescription(tuple(ArmMount(a.name, a.model, a.base_xyz, a.base_rpy) for a in self.arms))


KEYS = {"model", "backend", "pc_host", "reverse_port", "clock", "emulated", "auto_unlock", "execution", "arms"}


def from_dict(d: dict) -> ControllerConfig:
    unknown = set(d) - KEYS
    if unknown:
        raise ConfigError(f"unknown keys {sorted(unknown)}; known: {sorted(KEYS)}")
    model = str(d.get("model", "ur10"))
    arms_raw = d.get("arms") or [{"name": "left", "host": "127.0.0.2", "base_xyz": [-0.5, 0, 0]},
                                 {"name": "right", "host": "127.0.0.3", "base_xyz": [0.5, 0, 0]}]
    if len(arms_raw) != 2:
        raise ConfigError("the dual-arm controller takes exactly two arms")
    arms = []
    for i, a in enumerate(arms_raw):
        if "host" not in a:
            raise ConfigError(f"arm {i}: host is required")
        xyz = tuple(float(v) for v in a.get("base_xyz", (-0.5 + i, 0.0, 0.0)))
        rpy = tuple(float(v) for v in a.get("base_rpy", (0.0, 0.0, 0.0)))
        if len(xyz) != 3 or len(rpy) != 3:
            raise ConfigError(f"arm {i}: base_xyz / base_rpy take 3 numbers")
        m = str(a.get("model", model))
        if m not in ("ur10", "ur10e"):
            raise ConfigError(f"arm {i}: model must be ur10 or ur10e, got {m!r}")
        arms.append(ArmEntry(str(a.get("name", ("left", "right")[i])), str(a["host"]), m, xyz, rpy))  # type: ignore[arg-type]
    cfg = ControllerConfig(tuple(arms), str(d.get("backend", "own")), str(d.get("pc_host", "127.0.0.1")),
                           int(d.get("reverse_port", 50001)), str(d.get("clock", "realtime")),
                           bool(d.get("emulated", False)), bool(d.get("auto_unlock", False)),
                           str(d.get("execution", "stream")))
    if cfg.backend not in ("own", "ur_rtde"):
        raise ConfigError(f"backend must be own or ur_rtde, got {cfg.backend!r}")
    if cfg.clock not in ("realtime", "lockstep"):
        raise ConfigError(f"clock must be realtime or lockstep, got {cfg.clock!r}")
    if cfg.execution not in ("stream", "forward"):
        raise ConfigError(f"execution must be stream or forward, got {cfg.execution!r}")
    if cfg.execution == "forward" and (cfg.backend != "own" or cfg.clock != "realtime"):
        raise ConfigError("execution: forward needs backend: own (the urhil robot program's trajectory channel) "
                          "and clock: realtime")
    if cfg.clock == "lockstep" and not cfg.emulated:
        raise ConfigError("clock: lockstep exists on emulated cells only (set emulated: true)")
    if cfg.auto_unlock and not cfg.emulated:
        raise ConfigError("auto_unlock is for emulated cells only: real arms need an operator's confirmation")
    return cfg


def load(path: str) -> ControllerConfig:
    import yaml

    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f) or {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a cell file is a mapping")
    return from_dict(data)


def build_controller(cfg: ControllerConfig, confirm=None, **kw):  # noqa: ANN001, ANN003, ANN201
    """The DualArmController the cell file describes (not connected)."""
    from controller.dual import DualArmController
    from controller.hal import make_backend
    from controller.kinematics import CellKinematics

    lockstep = cfg.clock == "lockstep"
    bs = [make_backend(cfg.backend, a.name, a.host, index=i, pc_host=cfg.pc_host, reverse_base=cfg.reverse_port,
                       lockstep=lockstep) for i, a in enumerate(cfg.arms)]
    return DualArmController(bs, CellKinematics(cfg.cell), lockstep=lockstep, auto_unlock=cfg.auto_unlock,
                             emulated=cfg.emulated, confirm=confirm, execution=cfg.execution, **kw)
