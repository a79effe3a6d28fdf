"""``ArmDriver``: one UR arm driven through dashboard, primary, RTDE and the urhil robot program.

Nothing here knows whether the arm is real or emulated: it is given the arm's address, the PC
address the robot should connect back to, and ports. ``connect()`` opens dashboard, primary and
RTDE and starts the reverse servers; ``power_up()`` powers on and releases the brakes;
``start_program()`` renders the robot program for the controller's series, sends it on the
primary interface, waits for PROGRAM_XXX_STARTED and for the program to connect back. Then
``servo()`` / ``speed()`` stream, ``send_trajectory()`` hands over a whole trajectory, ``idle()``
stops, ``stop()`` ends the program. With ``auto_restart`` a dropped link (program stopped by a
protective stop, another program, a network fault) re-sends the program once the arm is RUNNING
again and not protective-stopped.

Synchronised start of several arms: ``start_synchronised(drivers, trajectories)`` sends each arm
its trajectory with a common start token, waits until every robot program reports "armed" in its
output int register, then writes the token to every arm's input int register back-to-back, so
the arms start in the same control cycle up to the network jitter between the two writes.
"""

from __future__ import annotations

import logging
import random
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace

from urhil.controller.driver.dashboard import DASHBOARD_PORT, DashboardClient
from urhil.controller.driver.enums import RobotMode
from urhil.controller.driver.primary import PRIMARY_PORT, PrimaryClient
from urhil.controller.driver.reverse import Point, ReversePorts, ReverseServer
from urhil.controller.driver.reverse_codec import TrajectoryResult
from urhil.controller.driver.robot_program import ProgramConfig, render
from urhil.controller.driver.rtde import RTDE_PORT, RtdeConnection, Sample
from urhil.models.safety import PROTECTIVE_STOP_MASK
from urhil.models.series import is_e_series

log = logging.getLogger(__name__)

PROTECTIVE_STOP_BIT = PROTECTIVE_STOP_MASK
DEFAULT_OUTPUTS = ("timestamp", "actual_q", "actual_qd", "target_q", "target_qd", "actual_TCP_pose",
                   "robot_mode", "safety_mode", "runtime_state", "robot_status_bits", "safety_status_bits",
                   "speed_scaling")
PHASE_ARMED, PHASE_RUNNING, PHASE_DONE = 1, 2, 3


class DriverError(Exception):
    pass


class ArmDriver:
    def __init__(self, host: str, *, name: str = "arm", reverse_ports: ReversePorts | None = None,
                 pc_host: str = "127.0.0.1", bind_host: str | None = None,
                 dashboard_port: int = DASHBOARD_PORT, primary_port: int = PRIMARY_PORT,
                 rtde_port: int = RTDE_PORT, rtde_outputs: Sequence[str] = DEFAULT_OUTPUTS,
                 rtde_frequency: float | None = None, rtde_divisor: int = 1,
                 program: ProgramConfig | None = None, auto_restart: bool = True,
                 on_package: Callable[[Sample], None] | None = None, timeout: float = 5.0) -> None:
        self.host, self.name = host, name
        self.timeout = timeout
        self.auto_restart = auto_restart
        reverse_ports = reverse_ports or ReversePorts()
        self.program_config = replace(program or ProgramConfig(), pc_host=pc_host, command_port=reverse_ports.command,
                                      trajectory_port=reverse_ports.trajectory, script_port=reverse_ports.script)
        reg = self.program_config.state_register
        self.state_field = f"output_int_register_{reg}"
        self.start_field = f"input_int_register_{self.program_config.start_register}"
        outputs = list(rtde_outputs) + ([self.state_field] if self.state_field not in rtde_outputs else [])
        self.dashboard = DashboardClient(host, dashboard_port)
        self.primary = PrimaryClient(host, primary_port, timeout=timeout)
        self.rtde = RtdeConnection(host, rtde_port, outputs, frequency=rtde_frequency, divisor=rtde_divisor,
                                   inputs=[[self.start_field]], timeout=timeout, on_package=on_package,
                                   reconnect=True)
        self.reverse = ReverseServer(reverse_ports, bind_host or pc_host, program=self.program_text,
                                     on_link=self._on_link)
        self.program_starts = 0
        self._want_program = False
        self._restart = threading.Event()
        self._closing = False
        self._supervisor: threading.Thread | None = None
        self._text: str | None = None

    # -- lifecycle --------------------------------------------------------------------------------------

    def connect(self) -> ArmDriver:
        self._closing = False
        self.reverse.start()
        try:
            self.dashboard.connect()
            self.primary.connect()
            self.rtde.connect()
        except BaseException:
            self.close()
            raise
        self._supervisor = threading.Thread(target=self._supervise, name=f"driver-{self.name}", daemon=True)
        self._supervisor.start()
        return self

    def close(self) -> None:
        self._closing = True
        self._want_program = False
        self._restart.set()
        if self.reverse.linked:
            try:
                self.reverse.stop_program()
            except Exception:
                pass
        if self._supervisor is not None:
            self._supervisor.join(2.0)
        self.reverse.close()
        self.rtde.close()
        self.primary.close()
        self.dashboard.close()

    def __enter__(self) -> ArmDriver:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def e_series(self) -> bool:
        v = self.rtde.version
        return v is None or is_e_series(v.major)

    def power_up(self, timeout: float = 30.0) -> RobotMode:
        return self.dashboard.power_up(timeout)

    # -- the robot program ----------------------------------------------------------------------------

    def program_text(self) -> str:
        if self._text is None:
            self._text = render(replace(self.program_config, e_series=self.e_series))
        return self._text

    def start_program(self, timeout: float = 10.0) -> int:
        """Send the robot program and wait until it has connected back; returns the link generation."""
        gen = self.reverse.generation
        self.program_starts += 1  # programs sent
        self.primary.send_program_and_wait_started(self.program_text(), self.program_config.name,
                                                   timeout=min(timeout, 5.0))
        got = self.reverse.wait_linked(timeout, after_generation=gen)
        self._want_program = True
        return got

    def stop(self, timeout: float = 3.0) -> None:
        """Stop the arm and end the robot program (no restart)."""
        self._want_program = False
        if self.reverse.linked:
            self.reverse.stop_program()
            self.reverse.wait_unlinked(timeout)

    def _on_link(self, linked: bool, generation: int) -> None:
        if not linked and self._want_program and self.auto_restart and not self._closing:
            self._restart.set()

    def _ready_to_run(self) -> bool:
        s = self.rtde.latest
        if s is None or not self.rtde.connected:
            return False
        bits = s.values.get("safety_status_bits")
        mode = s.values.get("robot_mode")
        return mode == RobotMode.RUNNING and not (isinstance(bits, int) and bits & PROTECTIVE_STOP_BIT)

    def _supervise(self) -> None:
        while not self._closing:
            self._restart.wait()
            self._restart.clear()
            delay = 0.2
            while not self._closing and self._want_program and not self.reverse.linked:
                time.sleep(delay)
                if not self._ready_to_run():
                    continue
                try:
                    log.info("%s: re-sending the robot program", self.name)
                    self.start_program()
                except Exception as e:
                    log.warning("%s: program restart failed: %s", self.name, e)
                    delay = min(delay * 2, 5.0)

    # -- commands ---------------------------------------------------------------------------------------

    def servo(self, q: Sequence[float], timeout_ms: int | None = None) -> None:
        self.reverse.servo(q, timeout_ms)

    def speed(self, qd: Sequence[float], timeout_ms: int | None = None) -> None:
        self.reverse.speed(qd, timeout_ms)

    def idle(self) -> None:
        self.reverse.idle()

    def send_trajectory(self, points: Sequence[Point], start_token: int = 0) -> int:
        return self.reverse.start_trajectory(points, start_token)

    def wait_trajectory(self, traj_id: int, timeout: float) -> TrajectoryResult:
        return self.reverse.wait_trajectory(traj_id, timeout)

    def fire_start(self, token: int) -> None:
        self.rtde.send_inputs(0, [token])

    def trajectory_phase(self) -> tuple[int, int] | None:
        """(trajectory id, phase) from the program's state register, per the latest RTDE package."""
        s = self.rtde.latest
        v = None if s is None else s.values.get(self.state_field)
        return None if not isinstance(v, int) else (v // 4, v % 4)

    # -- state ----------------------------------------------------------------------------------------

    @property
    def latest(self) -> Sample | None:
        return self.rtde.latest

    def q(self) -> list[float]:
        s = self.rtde.latest
        if s is None:
            raise DriverError("no RTDE data yet")
        return list(s.values["actual_q"])  # type: ignore[call-overload]


def start_synchronised(arms: Sequence[tuple[ArmDriver, Sequence[Point]]], timeout: float = 2.0) -> list[int]:
    """Start one trajectory per arm in the same control cycle; returns the trajectory ids."""
    token = random.randint(1, 2**31 - 1)
    ids = [d.send_trajectory(points, start_token=token) for d, points in arms]
    deadline = time.monotonic() + timeout
    for (d, _), tid in zip(arms, ids, strict=True):
        while d.trajectory_phase() != (tid, PHASE_ARMED):
            if time.monotonic() > deadline:
                for dd, _ in arms:
                    dd.idle()
                raise DriverError(f"{d.name}: trajectory {tid} not armed within {timeout} s")
            d.rtde.wait_next(timeout=0.5)
    for d, _ in arms:
        d.fire_start(token)
    return ids


__all__ = ["ArmDriver", "DriverError", "start_synchronised", "DEFAULT_OUTPUTS"]
