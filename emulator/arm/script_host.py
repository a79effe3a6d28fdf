"""Binds the URScript interpreter to one EmulatedArm: arm built-ins, motion, watchdogs, clean-up.

``install_interpreter(arm)`` makes an :class:`~emulator.urscript.interpreter.Interpreter` the arm's
program engine and returns it; ``Interpreter.run_secondary(text, name)`` runs ``sec`` programs.

Getters read ``arm.status`` (the state at the end of the previous cycle, i.e. the current frame's
measurement); setters write ``arm.status`` at once, so RTDE and the primary interface show them in
the same cycle. Motion built-ins hand generators (``emulator.arm.motion``) to the arm and wait, one
frame per cycle, until they finish; a motion the arm replaced (pause, protective stop) is re-planned
from where the arm is when the program resumes. When the program ends, its sockets close, its
watchdogs go, force/freedrive modes end and a motion still running decelerates.

Choices [U]: a servoj target beyond the joint speed limits is followed at the limit (the arm slows
down; no protective stop); blend radii are accepted but not blended (each move stops at its
target); movej/optimovej speeds are capped so that no joint exceeds its limit; a movel/movec/
speedl/servoc pose without an IK solution near the current joints stops the program with a
runtime error naming the call.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from collections.abc import Generator
from typing import Any

import numpy as np
from urhil.emulator.arm import motion
from urhil.emulator.arm.messages import PopupMessage, RobotMessage, RuntimeExceptionMessage, TextMessage
from urhil.emulator.urscript.builtins import (
    BuiltinError,
    _int,
    fnum,
    frames_for,
    num,
    pose6,
    pure_builtins,
    vec,
)
from urhil.emulator.urscript.compiled import Builtin, CompiledProgram, builtin, collect_builtins
from urhil.emulator.urscript.interpreter import Interpreter, ScriptThread
from urhil.emulator.urscript.sockets import DEFAULT_ALLOW, ScriptSockets
from urhil.emulator.urscript.values import Matrix, Pose, Value, to_str, type_name
from urhil.models.kinematics import fk, fk_all, ik_nearest, matrix_to_pose, pose_to_matrix

log = logging.getLogger(__name__)

Gen = Generator[Any, None, Any]
HISTORY_FRAMES = 1000  # get_actual_joint_positions_history depth [U]
DEFAULT_STOP_DECEL = 4.0  # rad/s², a killed thread's or an ended program's motion [U]
_IDENTITY = np.eye(4)


def _q6(v: Value) -> np.ndarray:
    return np.array(vec(v, 6))


def _bool(v: Value) -> bool:
    t = type(v)
    if t is bool:
        return v
    if t is int or t is float:
        return v != 0
    raise BuiltinError(f"expected a bool, got {type_name(v)}")


def _index(v: Value, n: int, what: str) -> int:
    i = _int(v)
    if not 0 <= i < n:
        raise BuiltinError(f"{what} {i} out of range 0..{n - 1}")
    return i


class ArmHost:
    """The arm side of the interpreter (implements interpreter.Host)."""

    def __init__(self, arm, allow: tuple = DEFAULT_ALLOW) -> None:
        self.arm = arm
        self.params = arm.params
        self.step_time: float = arm.step_time
        self.qd_max = np.array(arm.params.qd_max, dtype=float)
        self.sockets = ScriptSockets(self.step_time, allow)
        self.interp: Interpreter | None = None
        self.history: deque[tuple[float, ...]] = deque(maxlen=HISTORY_FRAMES)
        self.motion: motion.Tracked | None = None
        self.motion_owner: ScriptThread | None = None
        self.watchdogs: dict[str, list] = {}  # field -> [limit frames, action, frames since update]
        self.gravity = [0.0, 0.0, 9.82]
        self.force_state: dict[str, Any] | None = None
        self.force_damping = 0.005
        self.force_gain_scaling = 1.0
        self.freedrive = False
        self.teach = False
        self.ft_input: dict[str, Any] = {}
        self.tool_communication: tuple = ()

    # -- Host protocol ------------------------------------------------------------------------
    def builtins(self) -> dict[str, Builtin]:
        return {**pure_builtins(self.step_time), **collect_builtins(self, self.sockets)}

    def emit(self, message: RobotMessage) -> None:
        self.arm._emit(message)

    def begin(self, program: CompiledProgram) -> None:
        self.watchdogs.clear()
        self.motion, self.motion_owner = None, None

    def frame(self) -> None:
        self.history.append(self.arm.status.q_actual)
        if self.sockets.socks:
            self.sockets.frame()
        if self.watchdogs:
            self._watch()

    def end(self) -> None:
        self.sockets.close_all()
        self.watchdogs.clear()
        self.force_state = None
        if self.freedrive or self.teach:
            self.freedrive = self.teach = False
            self.arm.set_generator(motion.Hold(self.arm.physics.q(self.arm.name)))
        elif self._moving_ours():
            self.arm.stop_motion(DEFAULT_STOP_DECEL)
        self.motion, self.motion_owner = None, None

    def thread_ended(self, thread: ScriptThread) -> None:
        if self.motion_owner is thread and self._moving_ours():
            self.arm.stop_motion(DEFAULT_STOP_DECEL)
            self.motion = None
        if self.motion_owner is thread:
            self.motion_owner = None

    def on_rtde_input(self, values: dict) -> None:
        """Every received RTDE input package: feeds the watchdogs of the fields it carries."""
        for name in values:
            w = self.watchdogs.get(name)
            if w is not None:
                w[2] = 0

    # -- helpers --------------------------------------------------------------------------------
    def _moving_ours(self) -> bool:
        m = self.motion
        return m is not None and m.ref is not None and bool(np.any(self.arm.ref.qd)) and not m.done

    def _current(self) -> ScriptThread | None:
        s = self.interp.sched if self.interp is not None else None
        return s.current if s is not None else None

    def _set_motion(self, inner: motion.Generator) -> motion.Tracked:
        if self.freedrive or self.teach:
            raise BuiltinError("the arm is in freedrive/teach mode")
        gen = motion.Tracked(inner)
        self.arm.set_generator(gen)
        self.motion, self.motion_owner = gen, self._current()
        return gen

    def _active(self, gen: motion.Tracked | None) -> bool:
        """``gen`` is still what the arm steps (stepped since we last looked)."""
        return gen is not None and self.motion is gen and gen.steps > gen.seen

    def _tcp(self) -> np.ndarray:
        off = self.arm.status.tcp_offset
        return pose_to_matrix(off) if any(off) else _IDENTITY

    def _tcp_arg(self, tcp: Value) -> np.ndarray:
        if tcp is None or type(tcp) is str:
            return self._tcp()
        return pose_to_matrix(pose6(tcp))

    def _fk_tcp(self, q: np.ndarray | tuple, tcp: np.ndarray | None = None) -> np.ndarray:
        t = fk(self.params, q)
        return t if tcp is None or tcp is _IDENTITY else t @ tcp

    def _ik(self, pose: Value, qnear: Value = None, tcp: Value = None) -> np.ndarray | None:
        t = pose_to_matrix(pose6(pose)) @ np.linalg.inv(self._tcp_arg(tcp))
        near = _q6(qnear) if qnear is not None else np.array(self.arm.status.q_actual)
        return ik_nearest(self.params, t, near)

    def _joint_target(self, q: Value) -> np.ndarray:
        if type(q) is Pose:
            sol = ik_nearest(self.params, pose_to_matrix(pose6(q)) @ np.linalg.inv(self._tcp()),
                             self.arm.ref.q)
            if sol is None:
                raise BuiltinError("no inverse kinematics solution for the target pose")
            return sol
        return _q6(q)

    def _pose_target(self, x: Value) -> np.ndarray:
        """A tool-space target: a pose, or joints (their forward kinematics with the TCP)."""
        if type(x) is Pose:
            return pose_to_matrix(pose6(x))
        return self._fk_tcp(_q6(x), self._tcp())

    def _joint_move(self, target: np.ndarray, v: float, a: float, t: float) -> motion.JointMove:
        start = self.arm.ref.q.copy()
        dq = np.abs(target - start)
        lead = float(np.max(dq))
        if lead > 1e-12:
            moving = dq > 1e-12
            cap = float(np.min(self.qd_max[moving] * lead / dq[moving]))
            v = min(v, cap)
            if t > 0.0 and 1.5 * lead / t > cap:  # fixed duration too short for the limits
                t = 1.5 * lead / cap
        return motion.JointMove(start, target, max(v, 1e-6), max(a, 1e-6), t)

    def _wait_motion(self, make, what: str) -> Gen:
        """Run a finite motion to its end, re-planning it if the arm replaced it meanwhile."""
        gen = self._set_motion(make())
        while True:
            yield None
            if getattr(gen.inner, "failed", False):
                raise BuiltinError(f"no inverse kinematics solution on the path of {what}")
            if gen.done:
                return None
            if not self._active(gen):
                gen = self._set_motion(make())
            else:
                gen.seen = gen.steps

    # -- RTDE registers --------------------------------------------------------------------------
    @builtin()
    def read_input_integer_register(self, address: Value) -> int:
        return int(self.arm.status.registers.input_int[_index(address, 48, "register")])

    @builtin()
    def read_input_float_register(self, address: Value) -> float:
        return float(self.arm.status.registers.input_double[_index(address, 48, "register")])

    @builtin()
    def read_input_boolean_register(self, address: Value) -> bool:
        return bool(self.arm.status.registers.input_bits >> _index(address, 128, "register") & 1)

    @builtin()
    def read_output_integer_register(self, address: Value) -> int:
        return int(self.arm.status.registers.output_int[_index(address, 48, "register")])

    @builtin()
    def read_output_float_register(self, address: Value) -> float:
        return float(self.arm.status.registers.output_double[_index(address, 48, "register")])

    @builtin()
    def read_output_boolean_register(self, address: Value) -> bool:
        return bool(self.arm.status.registers.output_bits >> _index(address, 128, "register") & 1)

    @builtin()
    def write_output_integer_register(self, address: Value, value: Value) -> None:
        i = _index(address, 48, "register")
        v = num(value)
        if type(v) is not int:
            if not float(v).is_integer():
                raise BuiltinError(f"expected an int, got {v}")
            v = int(v)
        self.arm.status.registers.output_int[i] = v

    @builtin()
    def write_output_float_register(self, address: Value, value: Value) -> None:
        self.arm.status.registers.output_double[_index(address, 48, "register")] = fnum(value)

    @builtin()
    def write_output_boolean_register(self, address: Value, value: Value) -> None:
        i = _index(address, 128, "register")
        regs = self.arm.status.registers
        regs.output_bits = regs.output_bits | 1 << i if _bool(value) else regs.output_bits & ~(1 << i)

    @builtin()
    def rtde_set_watchdog(self, variable_name: Value, min_frequency: Value, action: Value = "pause") -> None:
        if type(variable_name) is not str or not variable_name.startswith("input_"):
            raise BuiltinError(f"not an RTDE input field: {to_str(variable_name)}")
        act = str(action).lower() if type(action) is str else ""
        if act not in ("ignore", "pause", "stop"):
            raise BuiltinError(f"action must be 'ignore', 'pause' or 'stop', got {to_str(action)}")
        f = fnum(min_frequency)
        if f <= 0.0:
            self.watchdogs.pop(variable_name, None)  # frequency 0 disarms [U]
            return
        self.watchdogs[variable_name] = [frames_for(1.0 / f, self.step_time), act, 0]

    def _watch(self) -> None:
        for name, w in list(self.watchdogs.items()):
            w[2] += 1
            if w[2] <= w[0]:
                continue
            limit, action = w[0], w[1]
            if action == "ignore":
                w[2] = 0
                continue
            del self.watchdogs[name]
            self.emit(TextMessage(f"RTDE watchdog: {name} not updated for {limit * self.step_time:.3f} s; "
                                  f"program {'paused' if action == 'pause' else 'stopped'}"))
            if action == "pause":
                self.arm.pause()
            elif self.interp is not None:
                self.interp.end_program()

    # -- I/O -------------------------------------------------------------------------------------
    def _set_bit(self, bit: int, value: Value) -> None:
        io = self.arm.status.io
        io.digital_out = io.digital_out | 1 << bit if _bool(value) else io.digital_out & ~(1 << bit)

    @builtin()
    def set_standard_digital_out(self, n: Value, b: Value) -> None:
        self._set_bit(_index(n, 8, "output"), b)

    @builtin()
    def set_configurable_digital_out(self, n: Value, b: Value) -> None:
        self._set_bit(8 + _index(n, 8, "output"), b)

    @builtin()
    def set_tool_digital_out(self, n: Value, b: Value) -> None:
        self._set_bit(16 + _index(n, 2, "output"), b)

    @builtin()
    def get_standard_digital_out(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_out >> _index(n, 8, "output") & 1)

    @builtin()
    def get_configurable_digital_out(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_out >> (8 + _index(n, 8, "output")) & 1)

    @builtin()
    def get_tool_digital_out(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_out >> (16 + _index(n, 2, "output")) & 1)

    @builtin()
    def get_standard_digital_in(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_in >> _index(n, 8, "input") & 1)

    @builtin()
    def get_configurable_digital_in(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_in >> (8 + _index(n, 8, "input")) & 1)

    @builtin()
    def get_tool_digital_in(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_in >> (16 + _index(n, 2, "input")) & 1)

    @builtin()
    def get_standard_analog_in(self, n: Value) -> float:
        return float(self.arm.status.io.analog_in[_index(n, 2, "input")])

    @builtin()
    def get_tool_analog_in(self, n: Value) -> float:
        return float(self.arm.status.io.tool_analog_in[_index(n, 2, "input")])

    @builtin()
    def set_standard_analog_out(self, n: Value, f: Value) -> None:
        i = _index(n, 2, "output")
        r = min(max(fnum(f), 0.0), 1.0)
        io = self.arm.status.io
        voltage = bool(io.analog_io_types >> (2 + i) & 1)
        io.analog_out[i] = r * 10.0 if voltage else 0.004 + r * 0.016

    @builtin()
    def set_tool_voltage(self, voltage: Value) -> None:
        v = _int(voltage)
        if v not in (0, 12, 24):
            raise BuiltinError(f"tool voltage must be 0, 12 or 24, got {v}")
        self.arm.status.io.tool_output_voltage = v

    @builtin()
    def set_tool_communication(self, enabled: Value, baud_rate: Value, parity: Value, stop_bits: Value,
                               rx_idle_chars: Value, tx_idle_chars: Value) -> None:
        self.tool_communication = (enabled, baud_rate, parity, stop_bits, rx_idle_chars, tx_idle_chars)

    # -- messages --------------------------------------------------------------------------------
    @builtin()
    def textmsg(self, s1: Value, s2: Value = "") -> None:
        self.emit(TextMessage(to_str(s1) + to_str(s2)))

    @builtin()
    def popup(self, s: Value, title: Value = "Popup", warning: Value = False, error: Value = False,
              blocking: Value = False) -> None:
        block = _bool(blocking)
        self.emit(PopupMessage(to_str(title), to_str(s), _bool(warning), _bool(error), block))
        if block:  # a blocking popup holds the program until the operator continues: a pause [U]
            self.arm.pause()

    # -- state getters ----------------------------------------------------------------------------
    @builtin()
    def get_steptime(self) -> float:
        return self.step_time

    @builtin()
    def get_actual_joint_positions(self) -> list[float]:
        return list(self.arm.status.q_actual)

    @builtin()
    def get_joint_positions(self) -> list[float]:
        return list(self.arm.status.q_actual)

    @builtin()
    def get_target_joint_positions(self) -> list[float]:
        return list(self.arm.status.q_target)

    @builtin()
    def get_actual_joint_speeds(self) -> list[float]:
        return list(self.arm.status.qd_actual)

    @builtin()
    def get_target_joint_speeds(self) -> list[float]:
        return list(self.arm.status.qd_target)

    @builtin()
    def get_target_joint_accelerations(self) -> list[float]:
        return list(self.arm.status.qdd_target)

    @builtin()
    def get_actual_tcp_pose(self) -> Pose:
        s = self.arm.status
        if not any(s.tcp_offset):
            return Pose(s.tcp_pose_actual)
        return Pose(matrix_to_pose(pose_to_matrix(s.flange_pose_actual) @ self._tcp()))

    @builtin()
    def get_target_tcp_pose(self) -> Pose:
        return Pose(matrix_to_pose(self._fk_tcp(self.arm.status.q_target, self._tcp())))

    @builtin()
    def get_actual_tool_flange_pose(self) -> Pose:
        return Pose(self.arm.status.flange_pose_actual)

    @builtin()
    def get_actual_tcp_speed(self) -> list[float]:
        return list(self.arm.status.tcp_speed_actual)

    @builtin()
    def get_target_tcp_speed(self) -> list[float]:
        return list(self.arm.status.tcp_speed_target)

    @builtin()
    def get_tcp_force(self) -> list[float]:
        return list(self.arm.status.tcp_force_actual)

    @builtin()
    def get_joint_torques(self) -> list[float]:
        # Joint torques less what moving the arm itself takes (gravity, Coriolis) [D].
        tau = np.array(self.arm.status.torque_actual) - self.arm.physics.bias_torque(self.arm.name)
        return [float(x) for x in tau]

    @builtin()
    def get_actual_joint_positions_history(self, steps: Value = 0) -> list[float]:
        n = _int(steps)
        if n < 0:
            raise BuiltinError(f"steps must not be negative, got {n}")
        if not self.history:
            return list(self.arm.status.q_actual)
        h = self.history
        return list(h[max(0, len(h) - 1 - n)])

    @builtin()
    def get_target_waypoint(self) -> Pose:
        m = self.motion.inner if self.motion is not None else None
        if isinstance(m, motion.LinearMove | motion.CircularMove):
            return Pose(matrix_to_pose(m.T1))
        if isinstance(m, motion.JointMove):
            return Pose(matrix_to_pose(self._fk_tcp(m.q0 + m.dq, self._tcp())))
        return self.get_target_tcp_pose()

    @builtin()
    def get_tcp_offset(self) -> Pose:
        return Pose(self.arm.status.tcp_offset)

    @builtin()
    def get_forward_kin(self, q: Value = None, tcp: Value = None) -> Pose:
        joints = _q6(q) if q is not None else np.array(self.arm.status.q_actual)
        return Pose(matrix_to_pose(self._fk_tcp(joints, self._tcp_arg(tcp))))

    @builtin()
    def get_inverse_kin(self, x: Value, qnear: Value = None, maxPositionError: Value = 1e-10,
                        maxOrientationError: Value = 1e-10, tcp: Value = "active") -> list[float]:
        q = self._ik(x, qnear, tcp)
        if q is None:
            raise BuiltinError(f"no inverse kinematics solution for {to_str(x)}")
        return [float(v) for v in q]

    @builtin()
    def get_inverse_kin_has_solution(self, pose: Value, qnear: Value = None,
                                     maxPositionError: Value = 1e-10,
                                     maxOrientationError: Value = 1e-10,
                                     tcp: Value = "active") -> bool:
        return self._ik(pose, qnear, tcp) is not None

    @builtin()
    def get_jacobian(self, q: Value = None, tcp: Value = None) -> Matrix:
        joints = _q6(q) if q is not None else np.array(self.arm.status.q_actual)
        frames = fk_all(self.params, joints)
        end = (frames[6] @ self._tcp_arg(tcp))[:3, 3]
        rows = np.zeros((6, 6))
        for i in range(6):
            z, o = frames[i][:3, 2], frames[i][:3, 3]
            rows[:3, i] = np.cross(z, end - o)
            rows[3:, i] = z
        return Matrix([[float(x) for x in r] for r in rows])

    @builtin()
    def is_steady(self) -> bool:
        s = self.arm.status
        return max(abs(x) for x in s.qd_actual) < 1e-3 and not np.any(self.arm.ref.qd)

    @builtin()
    def is_within_safety_limits(self, pose: Value) -> bool:
        if type(pose) is Pose:
            return self._ik(pose) is not None
        q = _q6(pose)
        return bool(np.all(q >= np.array(self.params.q_min)) and np.all(q <= np.array(self.params.q_max)))

    # -- configuration -------------------------------------------------------------------------
    @builtin()
    def get_target_payload(self) -> float:
        return float(self.arm.status.payload_mass)

    @builtin()
    def get_target_payload_cog(self) -> list[float]:
        return list(self.arm.status.payload_cog)

    @builtin()
    def get_target_payload_inertia(self) -> list[float]:
        return list(self.arm.status.payload_inertia)

    def _payload(self, m: Value, cog: Value, inertia: Value = None) -> None:
        mass = fnum(m)
        if not 0.0 <= mass <= 1000.0:
            raise BuiltinError(f"payload mass {mass} out of range")
        s = self.arm.status
        s.payload_mass = mass
        if cog is not None:
            c = vec(cog, 3)
            s.payload_cog = (c[0], c[1], c[2])
        if inertia is not None:
            s.payload_inertia = tuple(vec(inertia, 6))

    @builtin()
    def set_payload(self, m: Value, cog: Value = None) -> None:
        self._payload(m, cog)

    @builtin()
    def set_payload_mass(self, m: Value) -> None:
        self._payload(m, None)

    @builtin()
    def set_payload_cog(self, CoG: Value) -> None:
        self._payload(self.arm.status.payload_mass, CoG)

    @builtin()
    def set_target_payload(self, m: Value, cog: Value, inertia: Value = None,
                           transition_time: Value = 0) -> None:
        self._payload(m, cog, inertia if inertia is not None else [0.0] * 6)

    @builtin()
    def set_tcp(self, pose: Value) -> None:
        p = pose6(pose)
        self.arm.status.tcp_offset = (p[0], p[1], p[2], p[3], p[4], p[5])

    @builtin()
    def set_gravity(self, d: Value) -> None:
        self.gravity = vec(d, 3)

    @builtin()
    def zero_ftsensor(self) -> None:
        pass  # the emulated F/T reading has no offset to remove

    @builtin()
    def ft_rtde_input_enable(self, enable: Value, sensor_mass: Value = 0.0,
                             sensor_measuring_offset: Value = None, sensor_cog: Value = None) -> None:
        self.ft_input = {"enable": _bool(enable), "mass": fnum(sensor_mass),
                         "offset": vec(sensor_measuring_offset, 3) if sensor_measuring_offset is not None else [0.0] * 3,
                         "cog": vec(sensor_cog, 3) if sensor_cog is not None else [0.0] * 3}

    @builtin()
    def enable_external_ft_sensor(self, enable: Value, sensor_mass: Value = 0.0,
                                  sensor_measuring_offset: Value = None, sensor_cog: Value = None) -> None:
        self.ft_rtde_input_enable(enable, sensor_mass, sensor_measuring_offset, sensor_cog)

    # -- force mode, freedrive, teach, contact -------------------------------------------------
    @builtin()
    def force_mode(self, task_frame: Value, selection_vector: Value, wrench: Value, type: Value,
                   limits: Value) -> None:
        t = _int(type)
        if t not in (1, 2, 3):
            raise BuiltinError(f"force mode type must be 1, 2 or 3, got {t}")
        state = {"frame": pose6(task_frame), "selection": vec(selection_vector, 6),
                 "wrench": vec(wrench, 6), "type": t, "limits": vec(limits, 6)}
        if self.force_state == state and isinstance(self.arm.generator, motion.ForceMode):
            return  # the same call every cycle (ur_rtde's force thread): keep the controller
        self.force_state = state
        arm = self.arm
        # Type 2 (the usual one): the task frame as given, in Base. Types 1 and 3 re-orient it
        # by the TCP; the emulator takes the given frame for all three [U].
        self.motion = None
        arm.set_generator(motion.ForceMode(
            arm.ref.q, pose_to_matrix(state["frame"]), state["selection"], state["wrench"],
            state["limits"], wrench_fn=lambda: arm.physics.tool_wrench_in_base(arm.name),
            jacobian_fn=lambda: arm.physics.tool0_jacobian_in_base(arm.name),
            damping=self.force_damping, gain_scaling=self.force_gain_scaling))

    @builtin()
    def end_force_mode(self) -> None:
        self.force_state = None
        if isinstance(self.arm.generator, motion.ForceMode):
            self.arm.stop_motion(DEFAULT_STOP_DECEL)

    @builtin()
    def force_mode_set_damping(self, damping: Value) -> None:
        self.force_damping = min(max(fnum(damping), 0.0), 1.0)

    @builtin()
    def force_mode_set_gain_scaling(self, scaling: Value) -> None:
        self.force_gain_scaling = min(max(fnum(scaling), 0.0), 2.0)

    def _follow(self) -> None:
        arm = self.arm
        arm.set_generator(motion.Follow(lambda: arm.physics.q(arm.name)))
        self.motion = None

    @builtin()
    def freedrive_mode(self, freeAxes: Value = None, feature: Value = None) -> None:
        if freeAxes is not None:
            vec(freeAxes, 6)
        self.freedrive = True
        self._follow()

    @builtin()
    def end_freedrive_mode(self) -> None:
        if self.freedrive:
            self.freedrive = False
            self.arm.set_generator(motion.Hold(self.arm.physics.q(self.arm.name)))

    @builtin()
    def get_freedrive_status(self) -> int:
        return 1 if self.freedrive else 0

    @builtin()
    def teach_mode(self) -> None:
        self.teach = True
        self._follow()

    @builtin()
    def end_teach_mode(self) -> None:
        if self.teach:
            self.teach = False
            self.arm.set_generator(motion.Hold(self.arm.physics.q(self.arm.name)))

    @builtin()
    def tool_contact(self, direction: Value = None) -> int:
        return 0  # no contact model yet: never in contact [U]

    @builtin()
    def protective_stop(self) -> None:
        self.arm.protective_stop(text="Protective stop: protective_stop() called by the program")

    # -- motion ------------------------------------------------------------------------------------
    @builtin(blocking=True)
    def movej(self, q: Value, a: Value = 1.4, v: Value = 1.05, t: Value = 0, r: Value = 0) -> Gen:
        target = self._joint_target(q)
        va, vv, vt = fnum(a), fnum(v), fnum(t)
        fnum(r)
        return (yield from self._wait_motion(lambda: self._joint_move(target, vv, va, vt), "movej"))

    @builtin(blocking=True)
    def optimovej(self, q: Value, a: Value = 0.3, v: Value = 0.3, r: Value = 0) -> Gen:
        # Fractions of the limits [D]; the "limits" used are the joint speed limits and 10 rad/s² [U].
        target = self._joint_target(q)
        fv, fa = min(max(fnum(v), 0.01), 1.0), min(max(fnum(a), 0.01), 1.0)
        return (yield from self._wait_motion(
            lambda: self._joint_move(target, fv * float(np.min(self.qd_max)), fa * 10.0, 0.0), "optimovej"))

    def _linear(self, x: Value, a: Value, v: Value, t: Value, what: str) -> Gen:
        target = self._pose_target(x)
        va, vv, vt = fnum(a), fnum(v), fnum(t)
        tcp = self._tcp()
        return (yield from self._wait_motion(
            lambda: motion.LinearMove(self.params, self.arm.ref.q, tcp, target, vv, va, vt), what))

    @builtin(blocking=True)
    def movel(self, pose: Value, a: Value = 1.2, v: Value = 0.25, t: Value = 0, r: Value = 0) -> Gen:
        return (yield from self._linear(pose, a, v, t, "movel"))

    @builtin(blocking=True)
    def movep(self, pose: Value, a: Value = 1.2, v: Value = 0.25, r: Value = 0) -> Gen:
        return (yield from self._linear(pose, a, v, 0, "movep"))

    @builtin(blocking=True)
    def optimovel(self, pose: Value, a: Value = 0.3, v: Value = 0.3, r: Value = 0) -> Gen:
        fv, fa = min(max(fnum(v), 0.01), 1.0), min(max(fnum(a), 0.01), 1.0)
        return (yield from self._linear(pose, fa * 5.0, fv * 1.0, 0, "optimovel"))  # [U] limits

    @builtin(blocking=True)
    def movec(self, pose_via: Value, pose_to: Value, a: Value = 1.2, v: Value = 0.25, r: Value = 0,
              mode: Value = 0) -> Gen:
        via, target = self._pose_target(pose_via), self._pose_target(pose_to)
        va, vv, m = fnum(a), fnum(v), _int(mode)
        tcp = self._tcp()
        return (yield from self._wait_motion(
            lambda: motion.CircularMove(self.params, self.arm.ref.q, tcp, via, target, vv, va, m), "movec"))

    @builtin(blocking=True)
    def servoj(self, q: Value, a: Value = 0, v: Value = 0, t: Value = 0.002, lookahead_time: Value = 0.1,
               gain: Value = 300) -> Gen:
        target = _q6(q)
        dt = fnum(t)
        frames = max(1, round(dt / self.step_time)) if dt > 0 else 1
        gen = self.motion
        if not (self._active(gen) and isinstance(gen.inner, motion.ServoJ)):  # type: ignore[union-attr]
            gen = self._set_motion(motion.ServoJ(self.arm.ref.q, self.qd_max))
        else:
            self.motion_owner = self._current()
        assert gen is not None
        gen.inner.command(target, frames * self.step_time, fnum(lookahead_time), fnum(gain))  # type: ignore[attr-defined]
        gen.seen = gen.steps
        for _ in range(frames):
            yield None

    def _speed(self, kind: type, make, command, t: Value) -> Gen:
        gen = self.motion
        if not (self._active(gen) and isinstance(gen.inner, kind)):  # type: ignore[union-attr]
            gen = self._set_motion(make())
        else:
            self.motion_owner = self._current()
        assert gen is not None
        inner = gen.inner
        command(inner)
        gen.seen = gen.steps
        dt = fnum(t)
        try:
            if dt > 0.0:
                for _ in range(max(1, frames_for(dt, self.step_time))):
                    yield None
            else:
                yield None
                while not inner.reached and self._active(gen):  # type: ignore[attr-defined]
                    gen.seen = gen.steps
                    yield None
                if getattr(inner, "failed", False):
                    raise BuiltinError("no inverse kinematics solution along the motion")
        finally:
            inner.deadline = inner.elapsed  # type: ignore[attr-defined] # lapses unless re-commanded

    @builtin(blocking=True)
    def speedj(self, qd: Value, a: Value = 1.4, t: Value = 0) -> Gen:
        target, acc = _q6(qd), fnum(a)
        return (yield from self._speed(
            motion.SpeedJ, lambda: motion.SpeedJ(self.arm.ref.q, self.arm.ref.qd, self.qd_max),
            lambda g: g.command(target, acc), t))

    @builtin(blocking=True)
    def speedl(self, xd: Value, a: Value = 1.2, t: Value = 0, aRot: Value = "a") -> Gen:
        target, acc = _q6(xd), fnum(a)
        acc_rot = acc if type(aRot) is str else fnum(aRot)
        tcp = self._tcp()
        return (yield from self._speed(
            motion.SpeedL, lambda: motion.SpeedL(self.params, self.arm.ref.q, tcp),
            lambda g: g.command(target, acc, acc_rot), t))

    @builtin(blocking=True)
    def servoc(self, pose: Value, a: Value = 1.2, v: Value = 0.25, r: Value = 0) -> Gen:
        target = self._pose_target(pose)
        va, vv = fnum(a), fnum(v)
        gen = self.motion
        if not (self._active(gen) and isinstance(gen.inner, motion.ServoC)):  # type: ignore[union-attr]
            gen = self._set_motion(motion.ServoC(self.params, self.arm.ref.q, self._tcp()))
        else:
            self.motion_owner = self._current()
        assert gen is not None
        gen.inner.command(target, vv, va)  # type: ignore[attr-defined]
        gen.seen = gen.steps
        yield None
        if getattr(gen.inner, "failed", False):
            raise BuiltinError("no inverse kinematics solution towards the target")

    def _stop(self, decel: float) -> Gen:
        ref = self.arm.ref
        if not np.any(ref.qd):
            return None
        gen = self._set_motion(motion.Stop(ref.q, ref.qd, max(decel, 1e-3)))
        while True:
            yield None
            if gen.done or not np.any(self.arm.ref.qd):
                return None
            gen.seen = gen.steps

    @builtin(blocking=True)
    def stopj(self, a: Value = 2.0) -> Gen:
        return (yield from self._stop(fnum(a)))

    @builtin(blocking=True)
    def stopl(self, a: Value = 1.2, aRot: Value = "a") -> Gen:
        # Decelerate in joint space over the time the TCP needs to stop at a (and aRot) [U].
        acc = max(fnum(a), 1e-3)
        acc_rot = acc if type(aRot) is str else max(fnum(aRot), 1e-3)
        sp = self.arm.status.tcp_speed_target
        t_stop = max(math.sqrt(sp[0] ** 2 + sp[1] ** 2 + sp[2] ** 2) / acc,
                     math.sqrt(sp[3] ** 2 + sp[4] ** 2 + sp[5] ** 2) / acc_rot, self.step_time)
        peak = float(np.max(np.abs(self.arm.ref.qd)))
        return (yield from self._stop(peak / t_stop if peak > 0 else 1.0))


def install_interpreter(arm, allow: tuple = DEFAULT_ALLOW) -> Interpreter:
    """Make a URScript interpreter the program engine of ``arm`` and return it."""
    host = ArmHost(arm, allow)
    it = Interpreter(host)
    host.interp = it
    arm.slot.engine = it
    arm.script_host = host
    return it


__all__ = ["ArmHost", "install_interpreter", "RuntimeExceptionMessage"]
