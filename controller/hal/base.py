"""The hardware abstraction: what the dual-arm controller needs of one arm, whatever drives it.

Three verbs: ``read()`` the latest state (an ``ArmState`` per RTDE package, with the host's
arrival time next to the controller's timestamp, for clock estimation), ``write(q)`` one servo
target for the next control cycle (or ``hold()`` to stop and hold), ``status()`` the link and
mode summary ``urhil status`` prints. Around them: lifecycle (connect / power up / start the
robot-side control / recover) and, for the emulator's lockstep clock, ``ack()`` (one input
package carrying ``models.lockstep.LOCKSTEP_FIELD`` per received state).

Two implementations are chosen in the cell file: ``own`` (controller.driver) and ``ur_rtde``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from urhil.models.safety import EMERGENCY_STOP_MASK, MOTION_SAFETY_MODES, PROTECTIVE_STOP_MASK
from urhil.models.ur_enums import RobotMode, RuntimeState

Array = NDArray[np.float64]

# safety_status_bits masks (models.safety says which bits and why)
PROTECTIVE_STOP_BIT = PROTECTIVE_STOP_MASK
EMERGENCY_STOP_BITS = EMERGENCY_STOP_MASK
ROBOT_RUNNING = RobotMode.RUNNING
RUNTIME_PLAYING = RuntimeState.PLAYING


class HalError(RuntimeError):
    pass


@dataclass(frozen=True, slots=True)
class ArmState:
    """One RTDE output package of one arm, as arrays."""

    arm: str
    seq: int  # packages received by this backend, 1-based
    t_ctrl: float  # controller timestamp (s since controller start)
    t_host: float  # host arrival, time.perf_counter() seconds
    q: Array
    qd: Array
    target_q: Array
    robot_mode: int
    safety_mode: int
    runtime_state: int
    safety_status_bits: int
    speed_scaling: float  # the controller's own scaling (trajectory limiter, reduced mode)
    target_speed_fraction: float = 1.0  # the speed slider

    @property
    def speed(self) -> float:
        """How fast the arm runs its motions now: slider x scaling (UR's "combined" scaling)."""
        return self.speed_scaling * self.target_speed_fraction

    @property
    def moving_ok(self) -> bool:
        """Powered, running and in a safety mode that lets it move."""
        return (self.robot_mode == ROBOT_RUNNING and self.safety_mode in MOTION_SAFETY_MODES
                and not self.safety_status_bits & (PROTECTIVE_STOP_BIT | EMERGENCY_STOP_BITS))


@dataclass(frozen=True)
class LinkStatus:
    """What ``urhil status`` prints per arm."""

    arm: str
    backend: str
    state_link: bool  # RTDE connected
    control_link: bool  # robot-side control program connected and running
    robot_mode: int | None
    safety_mode: int | None
    program_state: str
    rtde_rate: float  # measured packages/s over the last second or so
    speed_scaling: float | None
    state_age: float | None  # s since the last state arrived


StateCallback = Callable[[ArmState], None]
LinkCallback = Callable[[str, bool], None]  # (arm, RTDE link up)


class ArmBackend(Protocol):
    name: str
    kind: str
    period: float  # controller cycle (s): 0.002 e-Series, 0.008 CB3

    def connect(self) -> None: ...
    def close(self) -> None: ...
    def power_up(self, timeout: float = 30.0) -> None: ...
    def start_control(self, timeout: float = 10.0) -> None: ...
    def stop_control(self) -> None: ...
    def read(self) -> ArmState | None: ...
    def write(self, q: Array) -> None: ...
    def hold(self) -> None: ...
    def status(self) -> LinkStatus: ...
    def ack(self) -> None: ...
    def unlock_protective_stop(self) -> None: ...
    def set_listener(self, fn: StateCallback | None, link: LinkCallback | None = None) -> None: ...

    @property
    def state_link(self) -> bool: ...

    @property
    def control_link(self) -> bool: ...


def rate_of(arrivals: list[float], now: float, window: float = 1.0) -> float:
    """Packages per second among arrival times (s) within the last ``window`` s."""
    recent = [t for t in arrivals if now - t <= window]
    if len(recent) < 2:
        return 0.0
    span = recent[-1] - recent[0]
    return (len(recent) - 1) / span if span > 0 else 0.0
