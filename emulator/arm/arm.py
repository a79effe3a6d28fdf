"""One emulated UR controller: modes, safety, motion core, program slot, I/O and registers.

The cell calls, every control cycle and in this order::

    arm.control(now)   # mode timers, program slot, motion generator -> servo reference
    (physics steps the whole cell)
    arm.sense(now)     # read physics, limit checks, refresh ``status``

Everything the outside sees is in ``status`` (an ``ArmStatus``); robot messages for the primary
interface queue in ``outbox``. Requests from the protocol servers (dashboard commands, primary
keywords, programs, RTDE inputs) arrive as method calls between cycles, on the cell's thread.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from typing import Protocol, cast

import numpy as np
from urhil.emulator.arm import motion
from urhil.emulator.arm.enums import JointMode, RobotMode, RuntimeState, SafetyMode
from urhil.emulator.arm.messages import (
    ErrorCodeMessage,
    RobotMessage,
    SafetyModeMessage,
    Stamped,
    TextMessage,
)
from urhil.emulator.arm.modes import ErrorCode, Event, ModeMachine, Notice, Refused, SafetyChanged
from urhil.emulator.arm.program import Program, ProgramSlot
from urhil.emulator.arm.status import ZERO6, ArmStatus, IOState, Registers, Vec6
from urhil.emulator.urscript.sockets import ScriptSockets
from urhil.emulator.version import SoftwareVersion
from urhil.models.kinematics import matrix_to_pose
from urhil.models.params import HOME_Q

log = logging.getLogger(__name__)

STOP_DECEL = 8.0  # rad/s², leading joint, protective (category 2) and program stops
ESTOP_DECEL = 15.0  # rad/s², category 1 stop before power is cut
TORQUE_CONSTANT = (0.125, 0.125, 0.125, 0.092, 0.092, 0.092)  # Nm per A [U: plausible, not UR data]


class ScriptHost(Protocol):
    """What the arm and the cell need of the interpreter's arm side (emulator.arm.script.ArmHost)."""

    sockets: ScriptSockets

    def on_rtde_input(self, values: dict) -> None: ...


@dataclass
class ArmConfig:
    name: str
    model: str = "ur10"  # models.params name
    version: SoftwareVersion = field(default_factory=lambda: SoftwareVersion(3, 15, 8, 106339))
    serial_number: str = "20185500001"
    initial_q: tuple[float, ...] = HOME_Q
    boot: str = "power_off"  # "power_off" as a booted real robot, or "running"
    power_on_delay: float = 0.5
    brake_release_delay: float = 1.0
    programs_dir: str = "/programs"
    contact_force_limit: float = 150.0  # N; above it a contact is a collision (protective stop)

    @property
    def step_ns(self) -> int:
        return self.version.cycle_ns


class EmulatedArm:
    def __init__(self, config: ArmConfig, params, physics) -> None:
        self.config = config
        self.params = params
        self.physics = physics
        self.name = config.name
        self.step_time = config.step_ns / 1e9
        self.status = ArmStatus(name=config.name, version=config.version,
                                robot_type=params.robot_type, serial_number=config.serial_number,
                                step_time=self.step_time)
        self._modes = ModeMachine(power_on_delay=config.power_on_delay,
                                  brake_release_delay=config.brake_release_delay)
        self.slot = ProgramSlot()
        self.outbox: list[Stamped] = []
        self.script_host: ScriptHost | None = None  # set by emulator.arm.script.install_interpreter
        self.remote_control = True
        self.operational_mode: str | None = None
        self.user_role = "PROGRAMMER"
        self.now = 0.0
        self._pos_lo = np.array(params.q_min, dtype=float)
        self._pos_hi = np.array(params.q_max, dtype=float)
        self._vel_max = np.array(params.qd_max, dtype=float)
        q0 = np.array(config.initial_q, dtype=float)
        physics.set_q(self.name, q0)
        self._gen: motion.Generator = motion.Hold(q0)
        self.ref = motion.Reference(q0.copy(), np.zeros(6), np.zeros(6))
        self._last_status_tick = -1
        if config.boot == "running":
            self._notices(self._modes.boot_running(self.now))

    @property
    def modes(self) -> ModeMachine:
        """The robot-mode / safety-mode machine; modes change only through its events."""
        return self._modes

    # ----------------------------------------------------------------------------------------
    # cycle
    def control(self, tick: int, now: float) -> None:
        self.now = now
        modes = self._modes
        self._notices(modes.tick(now))
        self.slot.step(settled=self._at_rest())
        self._drain_slot()
        can_move, powered = modes.can_move, modes.powered  # as the program's frame left them
        if not can_move and not isinstance(self._gen, (motion.Stop, motion.Hold)):
            decel = ESTOP_DECEL if not powered else STOP_DECEL
            self._gen = motion.Stop(self.ref.q, self.ref.qd, decel)
        # Speed scaling stretches a motion in time; a stop decelerates in real time.
        scale = self.status.speed_slider * self.status.speed_fraction_limit if can_move else 1.0
        ref, done = self._gen.step(self.step_time * scale)
        if done and not can_move and powered:
            # Stopped by safety: hold where the joints are, re-latched every cycle, so an arm
            # pressed against an obstacle relaxes instead of keeping up the clamping force.
            q = self.physics.q(self.name)
            self._gen = motion.Hold(q)
            ref = motion.Reference(q.copy(), np.zeros(6), np.zeros(6))
        # A generator's rates are per unit of its (scaled) time: per second of the cell's, x scale.
        qd = np.clip(ref.qd * scale, -self._vel_max, self._vel_max)
        self.ref = motion.Reference(ref.q, qd, ref.qdd * (scale * scale))
        if modes.robot_mode == RobotMode.RUNNING:
            self.physics.set_servo(self.name, self.ref.q, self.ref.qd)
        else:  # brakes engaged: hold where the joints are
            q = self.physics.q(self.name)
            self.ref = motion.Reference(q.copy(), np.zeros(6), np.zeros(6))
            self._gen = motion.Hold(q)
            self.physics.set_servo(self.name, q, np.zeros(6))

    def sense(self, tick: int, now: float) -> None:
        self.now = now
        q = self.physics.q(self.name)
        if self._modes.can_move:
            over = (q < self._pos_lo) | (q > self._pos_hi)
            if over.any():
                j = int(np.argmax(over))
                self.protective_stop(code=157, argument=j,
                                     text=f"Joint {j} position limit exceeded")
        self._refresh_status(tick, now, q)

    def _at_rest(self) -> bool:
        return bool(np.max(np.abs(self.ref.qd)) < 1e-6)

    # ----------------------------------------------------------------------------------------
    # safety and modes
    def _notices(self, notices: list[Notice]) -> list[Notice]:
        for n in notices:
            if isinstance(n, SafetyChanged):
                self._emit(SafetyModeMessage(n.new))
                if n.new not in (SafetyMode.NORMAL, SafetyMode.REDUCED, SafetyMode.RECOVERY):
                    self._safety_stop_program(n.new)
            elif isinstance(n, ErrorCode):
                self._emit(ErrorCodeMessage(n.code, n.argument, n.level, n.text))
            elif isinstance(n, Refused):
                log.info("%s: %s refused: %s", self.name, n.event.name, n.reason)
        return notices

    def _safety_stop_program(self, mode: SafetyMode) -> None:
        # A protective stop pauses a running program on current software; e-stops, violations
        # and faults stop it.
        if mode in (SafetyMode.PROTECTIVE_STOP, SafetyMode.SAFEGUARD_STOP):
            if self.slot.state == RuntimeState.PLAYING:
                self.slot.pause()
        else:
            self.slot.stop()

    def event(self, event: Event, **kw) -> list[Notice]:
        return self._notices(self.modes.handle(event, self.now, **kw))

    def protective_stop(self, code: int = 153, argument: int = 0, text: str = "") -> None:
        self.event(Event.PROTECTIVE_STOP, code=code, argument=argument, text=text)

    # ----------------------------------------------------------------------------------------
    # motion (in-process API; the interpreter uses the same generators)
    def move_joints(self, q, v: float = 1.05, a: float = 1.4, t: float = 0.0) -> None:
        self._gen = motion.JointMove(self.ref.q, np.asarray(q, dtype=float), v, a, t)

    @property
    def generator(self) -> motion.Generator:
        return self._gen

    def set_generator(self, gen: motion.Generator) -> None:
        self._gen = gen

    def stop_motion(self, decel: float = STOP_DECEL) -> None:
        self._gen = motion.Stop(self.ref.q, self.ref.qd, decel)

    @property
    def motion_done(self) -> bool:
        return isinstance(self._gen, motion.Hold) or (
            isinstance(self._gen, motion.JointMove) and self._gen.elapsed >= self._gen.t_total)

    # ----------------------------------------------------------------------------------------
    # dashboard / primary keyword backend
    @property
    def model_name(self) -> str:
        return self.params.display_name

    def power_on(self) -> None:
        self.event(Event.POWER_ON)

    def power_off(self) -> None:
        self.slot.stop()
        self.event(Event.POWER_OFF)

    def brake_release(self) -> None:
        self.event(Event.BRAKE_RELEASE)

    def unlock_protective_stop(self) -> bool:
        return not any(isinstance(n, Refused) for n in self.event(Event.UNLOCK_PROTECTIVE_STOP))

    def close_safety_popup(self) -> None:
        pass

    def restart_safety(self) -> None:
        self.slot.stop()
        self.event(Event.RESTART_SAFETY)

    def restart(self) -> None:
        """A controller restart: program stopped, modes as booted (``config.boot``), the arm held
        where it is, registers, I/O, speed slider and loaded program reset, no queued messages."""
        self.slot.stop()
        self.slot = ProgramSlot(engine=self.slot.engine)
        self.event(Event.CONTROLLER_BOOT)
        if self.config.boot == "running":
            self._notices(self._modes.boot_running(self.now))
        q = self.physics.q(self.name)
        self._gen = motion.Hold(q)
        self.ref = motion.Reference(q.copy(), np.zeros(6), np.zeros(6))
        s = self.status
        s.registers, s.io = Registers(), IOState()
        s.speed_slider, s.loaded_program, s.external_force_torque = 1.0, None, ZERO6
        self.outbox.clear()

    def shutdown(self) -> None:
        self.power_off()

    def load_program(self, path: str) -> str:
        full = path if os.path.isabs(path) else os.path.join(self.config.programs_dir, path)
        if not os.path.isfile(full):
            return "not_found"
        if self.slot.running:
            return "error"
        self.status.loaded_program = full
        return "ok"

    def play(self) -> bool:
        if self.modes.robot_mode != RobotMode.RUNNING or not self.modes.can_move:
            return False
        if self.slot.state == RuntimeState.PAUSED:
            return self.slot.play()
        if self.slot.state != RuntimeState.STOPPED or not self.status.loaded_program:
            return False
        path = self.status.loaded_program
        try:
            with open(path, encoding="utf-8", errors="replace") as f:
                text = f.read()
        except OSError:
            return False
        self.slot.start(Program(os.path.basename(path), text, source="dashboard"))
        self._drain_slot()
        return True

    def pause(self) -> bool:
        ok = self.slot.pause()
        if ok:
            self.stop_motion()
        return ok

    def stop(self) -> bool:
        ok = self.slot.stop()
        self.stop_motion()
        self._drain_slot()
        return ok

    def load_installation(self, path: str) -> str:
        full = path if os.path.isabs(path) else os.path.join(self.config.programs_dir, path)
        return "ok" if os.path.isfile(full) else "not_found"

    def set_operational_mode(self, mode: str) -> bool:
        self.operational_mode = mode.upper()
        return True

    def clear_operational_mode(self) -> None:
        self.operational_mode = None

    def set_user_role(self, role: str) -> None:
        self.user_role = role.upper()

    def popup(self, text: str) -> None:
        pass

    def close_popup(self) -> None:
        pass

    def add_to_log(self, text: str) -> None:
        log.info("%s: log: %s", self.name, text)

    # ----------------------------------------------------------------------------------------
    # programs from 30001-30003
    def run_program(self, name: str, text: str, kind: str = "def") -> None:
        self.slot.start(Program(name, text, kind=kind))
        self._drain_slot()

    def on_rtde_input(self, values: dict) -> None:
        """Hook for input side effects beyond registers and I/O (watchdogs, external F/T)."""
        ft = values.get("external_force_torque")
        if ft is not None:
            self.status.external_force_torque = cast(Vec6, tuple(float(x) for x in ft))
        if self.script_host is not None:
            self.script_host.on_rtde_input(values)  # watchdogs

    def run_secondary(self, name: str, text: str) -> None:
        """A ``sec`` program: runs beside the primary program, within one cycle."""
        runner = getattr(self.slot.engine, "run_secondary", None)
        if runner is None:
            self.text(f"urhil: secondary program '{name}' received but not executed: this "
                      "emulator build has no URScript interpreter")
            return
        for m in runner(text, name) or ():
            self._emit(m)

    def keyword(self, keyword: str) -> None:
        """Controller keywords accepted on the primary/secondary ports."""
        k = " ".join(keyword.split()).lower()
        action = {
            "power on": self.power_on,
            "power off": self.power_off,
            "set robotmode run": self.brake_release,
            "set unlock protective stop": self.unlock_protective_stop,
            "stop program": self.stop,
        }.get(k)
        if action is None:
            log.info("%s: unknown controller keyword %r ignored", self.name, keyword)
            return
        action()

    # ----------------------------------------------------------------------------------------
    def _emit(self, message: RobotMessage) -> None:
        self.outbox.append(Stamped(self.now, message))

    def text(self, text: str) -> None:
        self._emit(TextMessage(text))

    def _drain_slot(self) -> None:
        for m in self.slot.outbox:
            self._emit(m)
        self.slot.outbox.clear()

    def _refresh_status(self, tick: int, now: float, q: np.ndarray) -> None:
        s = self.status
        ph = self.physics
        qd = ph.qd(self.name)
        tau = ph.actuator_torque(self.name)
        s.tick, s.time = tick, now
        s.q_actual = tuple(q.tolist())
        s.qd_actual = tuple(qd.tolist())
        s.q_target = tuple(self.ref.q.tolist())
        s.qd_target = tuple(self.ref.qd.tolist())
        s.qdd_target = tuple(self.ref.qdd.tolist())
        s.torque_actual = tuple(tau.tolist())
        s.moment_target = s.torque_actual
        modes = self._modes
        powered = modes.powered
        cur = cast(Vec6, tuple(t / k for t, k in zip(s.torque_actual, TORQUE_CONSTANT, strict=True))) \
            if powered else ZERO6
        s.current_actual = s.current_target = s.current_window = s.joint_control_output = cur
        s.joint_voltage = (48.0,) * 6 if powered else (0.0,) * 6
        mode = modes.robot_mode
        jm = (JointMode.RUNNING if mode == RobotMode.RUNNING else
              JointMode.IDLE if mode in (RobotMode.IDLE, RobotMode.POWER_ON) else JointMode.POWER_OFF)
        s.joint_modes = (int(jm),) * 6
        pose = cast(Vec6, tuple(matrix_to_pose(ph.tool0_in_base(self.name))))
        s.tcp_pose_actual = pose
        s.flange_pose_actual = pose
        s.tcp_pose_target = pose
        s.tcp_speed_actual = tuple(ph.tool0_twist_in_base(self.name).tolist())
        s.tcp_speed_target = s.tcp_speed_actual
        wrench = ph.tool_wrench_in_base(self.name)
        s.tcp_force_actual = tuple(wrench.tolist())
        s.tcp_force_scalar = float(np.linalg.norm(wrench[:3]))
        s.momentum = 0.0
        s.robot_mode = mode
        safety = modes.safety_mode
        s.safety_mode = s.safety_status = safety
        s.is_power_on = powered
        s.robot_voltage = 48.0 if powered else 0.0
        s.robot_current = (0.4 + sum(abs(x) for x in cur) * 0.05) if powered else 0.0
        s.is_emergency_stopped = safety in (
            SafetyMode.ROBOT_EMERGENCY_STOP, SafetyMode.SYSTEM_EMERGENCY_STOP)
        s.is_protective_stopped = safety == SafetyMode.PROTECTIVE_STOP
        s.runtime_state = self.slot.state
        s.is_program_running = self.slot.running
        s.is_program_paused = self.slot.paused
        s.speed_scaling = 1.0 if modes.can_move else 0.0

