"""Renders ``urhil_control.script``, the robot-side control program, for one arm.

The template's ``{{NAME}}`` placeholders are replaced by the values of a ``ProgramConfig``;
rendering refuses to leave any placeholder behind. Numbers are written so that URScript reads
them as intended (floats always with a decimal point).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources

from urhil.models.rtde import REGISTERS

TEMPLATE_NAME = "urhil_control.script"
_PLACEHOLDER = re.compile(r"\{\{([A-Z_]+)\}\}")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,30}")
_HOST = re.compile(r"[A-Za-z0-9.\-:]+")


@dataclass(frozen=True, slots=True)
class ProgramConfig:
    pc_host: str = "127.0.0.1"  # the PC as the robot sees it
    command_port: int = 50001
    trajectory_port: int = 50002
    script_port: int = 50003
    name: str = "urhil_control"
    servo_lookahead: float = 0.03  # s, 0.03..0.2 on a real controller
    servo_gain: int = 2000  # 100..2000
    speed_acc: float = 4.0  # rad/s², speedj ramp
    stop_acc: float = 4.0  # rad/s², every stop of the program
    initial_timeout: float = 5.0  # s, for the first command after connecting
    start_register: int = 24  # input int register carrying the start token
    state_register: int = 24  # output int register: trajectory id * 4 + phase
    e_series: bool = True  # zero_ftsensor() exists on e-Series only


def template() -> str:
    return resources.files("urhil.controller.driver").joinpath(TEMPLATE_NAME).read_text(encoding="ascii")


def _float(x: float) -> str:
    s = repr(float(x))
    return s if "." in s or "e" in s else s + ".0"


def render(cfg: ProgramConfig = ProgramConfig()) -> str:
    if not _NAME.fullmatch(cfg.name):
        raise ValueError(f"bad program name {cfg.name!r}")
    if not _HOST.fullmatch(cfg.pc_host):
        raise ValueError(f"bad PC host {cfg.pc_host!r}")
    for port in (cfg.command_port, cfg.trajectory_port, cfg.script_port):
        if not 0 < port < 65536:
            raise ValueError(f"bad port {port}")
    for reg in (cfg.start_register, cfg.state_register):
        if not 0 <= reg < REGISTERS:
            raise ValueError(f"bad register {reg}")
    values = {
        "NAME": cfg.name,
        "PC_HOST": cfg.pc_host,
        "COMMAND_PORT": str(cfg.command_port),
        "TRAJECTORY_PORT": str(cfg.trajectory_port),
        "SCRIPT_PORT": str(cfg.script_port),
        "SERVO_LOOKAHEAD": _float(cfg.servo_lookahead),
        "SERVO_GAIN": str(int(cfg.servo_gain)),
        "SPEED_ACC": _float(cfg.speed_acc),
        "STOP_ACC": _float(cfg.stop_acc),
        "INITIAL_TIMEOUT": _float(cfg.initial_timeout),
        "START_REGISTER": str(cfg.start_register),
        "STATE_REGISTER": str(cfg.state_register),
        "ZERO_FTSENSOR": "zero_ftsensor()" if cfg.e_series else 'textmsg("urhil: no zero_ftsensor on CB3")',
    }

    def sub(m: re.Match[str]) -> str:
        key = m.group(1)
        if key not in values:
            raise KeyError(f"template placeholder {key} has no value")
        return values[key]

    return _PLACEHOLDER.sub(sub, template())
