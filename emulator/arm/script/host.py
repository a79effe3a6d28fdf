"""The arm side of the URScript interpreter: one host composing the built-in families.

``install_interpreter(arm)`` makes an :class:`~emulator.urscript.interpreter.Interpreter` the
arm's program engine and returns it; ``Interpreter.run_secondary(text, name)`` runs ``sec``
programs. The built-ins come in families, one file each: motion (``moves``), RTDE registers and
watchdogs (``registers``), I/O (``io_ports``), joint and TCP state (``state``), kinematics
(``kinematics``), configuration (``configuration``), force and hand guiding (``force``),
messages and popups (``pendant``), and the program's client sockets
(``emulator.urscript.sockets``). Getters read ``arm.status`` (the current frame's measurement);
setters write it at once, so RTDE and the primary interface show them in the same cycle.

The host's own work is the program's life cycle: each frame it records the joints, advances the
sockets and the watchdogs; when a thread ends its motion stops; when the program ends its
sockets close, its watchdogs go, force/freedrive modes end and a motion still running
decelerates.
"""

from __future__ import annotations

from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.messages import RobotMessage
from urhil.emulator.arm.script.configuration import ConfigurationBuiltins
from urhil.emulator.arm.script.force import ForceBuiltins
from urhil.emulator.arm.script.io_ports import IOBuiltins
from urhil.emulator.arm.script.kinematics import KinematicsBuiltins
from urhil.emulator.arm.script.moves import MotionBuiltins, MotionControl
from urhil.emulator.arm.script.pendant import PendantBuiltins
from urhil.emulator.arm.script.registers import RegisterBuiltins, Watchdogs
from urhil.emulator.arm.script.state import StateBuiltins
from urhil.emulator.arm.script.tool import ToolFrame
from urhil.emulator.urscript.builtins import pure_builtins
from urhil.emulator.urscript.compiled import Builtin, CompiledProgram, collect_builtins
from urhil.emulator.urscript.interpreter import Interpreter, ScriptThread
from urhil.emulator.urscript.sockets import DEFAULT_ALLOW, ScriptSockets


class ArmHost:
    """The arm side of the interpreter (implements interpreter.Host)."""

    def __init__(self, arm: EmulatedArm, allow: tuple = DEFAULT_ALLOW) -> None:
        self.arm = arm
        self.step_time: float = arm.step_time
        self.interp: Interpreter | None = None
        tool = ToolFrame(arm)
        self.sockets = ScriptSockets(self.step_time, allow)
        self.motion = MotionControl(arm, self._current)
        self.watchdogs = Watchdogs(arm, self.step_time, self._end_program)
        self.state = StateBuiltins(arm, tool, self.step_time)
        self.force = ForceBuiltins(self.motion)
        self.families = (MotionBuiltins(self.motion, tool, self.step_time), RegisterBuiltins(arm),
                         self.watchdogs, IOBuiltins(arm), self.state, KinematicsBuiltins(arm, tool),
                         ConfigurationBuiltins(arm), self.force, PendantBuiltins(arm), self.sockets)

    def _current(self) -> ScriptThread | None:
        s = self.interp.sched if self.interp is not None else None
        return s.current if s is not None else None

    def _end_program(self) -> None:
        if self.interp is not None:
            self.interp.end_program()

    # -- Host protocol ------------------------------------------------------------------------
    def builtins(self) -> dict[str, Builtin]:
        return {**pure_builtins(self.step_time), **collect_builtins(*self.families)}

    def emit(self, message: RobotMessage) -> None:
        self.arm._emit(message)

    def begin(self, program: CompiledProgram) -> None:
        self.watchdogs.armed.clear()
        self.motion.tracked, self.motion.owner = None, None

    def frame(self) -> None:
        self.state.frame()
        if self.sockets.socks:
            self.sockets.frame()
        if self.watchdogs.armed:
            self.watchdogs.frame()

    def end(self) -> None:
        self.sockets.close_all()
        self.watchdogs.armed.clear()
        self.force.end()
        self.motion.end()

    def thread_ended(self, thread: ScriptThread) -> None:
        self.motion.thread_ended(thread)

    def on_rtde_input(self, values: dict) -> None:
        """Every received RTDE input package: feeds the watchdogs of the fields it carries."""
        self.watchdogs.feed(values)


def install_interpreter(arm: EmulatedArm, allow: tuple = DEFAULT_ALLOW) -> Interpreter:
    """Make a URScript interpreter the program engine of ``arm`` and return it."""
    host = ArmHost(arm, allow)
    it = Interpreter(host)
    host.interp = it
    arm.slot.engine = it
    arm.script_host = host
    return it
