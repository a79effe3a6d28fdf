"""RTDE register built-ins (read/write the general-purpose registers) and RTDE input watchdogs.

A watchdog (``rtde_set_watchdog``) is fed by every received RTDE input package that carries its
field; when the field goes unfed for longer than its period, the program pauses or stops (or
the watchdog re-arms: "ignore"). Watchdogs go when the program ends.
"""

from __future__ import annotations

from collections.abc import Callable

from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.messages import TextMessage
from urhil.emulator.arm.script.convert import flag, index
from urhil.emulator.urscript.builtins import fnum, frames_for, num
from urhil.emulator.urscript.compiled import BuiltinError, builtin
from urhil.emulator.urscript.values import Value, to_str
from urhil.models.rtde import BIT_REGISTERS, REGISTERS


class RegisterBuiltins:
    def __init__(self, arm: EmulatedArm) -> None:
        self.arm = arm

    @builtin()
    def read_input_integer_register(self, address: Value) -> int:
        return int(self.arm.status.registers.input_int[index(address, REGISTERS, "register")])

    @builtin()
    def read_input_float_register(self, address: Value) -> float:
        return float(self.arm.status.registers.input_double[index(address, REGISTERS, "register")])

    @builtin()
    def read_input_boolean_register(self, address: Value) -> bool:
        return bool(self.arm.status.registers.input_bits >> index(address, BIT_REGISTERS, "register") & 1)

    @builtin()
    def read_output_integer_register(self, address: Value) -> int:
        return int(self.arm.status.registers.output_int[index(address, REGISTERS, "register")])

    @builtin()
    def read_output_float_register(self, address: Value) -> float:
        return float(self.arm.status.registers.output_double[index(address, REGISTERS, "register")])

    @builtin()
    def read_output_boolean_register(self, address: Value) -> bool:
        return bool(self.arm.status.registers.output_bits >> index(address, BIT_REGISTERS, "register") & 1)

    @builtin()
    def write_output_integer_register(self, address: Value, value: Value) -> None:
        i = index(address, REGISTERS, "register")
        v = num(value)
        if type(v) is not int:
            if not float(v).is_integer():
                raise BuiltinError(f"expected an int, got {v}")
            v = int(v)
        self.arm.status.registers.output_int[i] = v

    @builtin()
    def write_output_float_register(self, address: Value, value: Value) -> None:
        self.arm.status.registers.output_double[index(address, REGISTERS, "register")] = fnum(value)

    @builtin()
    def write_output_boolean_register(self, address: Value, value: Value) -> None:
        i = index(address, BIT_REGISTERS, "register")
        regs = self.arm.status.registers
        regs.output_bits = regs.output_bits | 1 << i if flag(value) else regs.output_bits & ~(1 << i)


class Watchdogs:
    def __init__(self, arm: EmulatedArm, step_time: float, end_program: Callable[[], None]) -> None:
        self.arm = arm
        self.step_time = step_time
        self.end_program = end_program
        self.armed: dict[str, list] = {}  # field -> [limit frames, action, frames since update]

    @builtin()
    def rtde_set_watchdog(self, variable_name: Value, min_frequency: Value, action: Value = "pause") -> None:
        if type(variable_name) is not str or not variable_name.startswith("input_"):
            raise BuiltinError(f"not an RTDE input field: {to_str(variable_name)}")
        act = str(action).lower() if type(action) is str else ""
        if act not in ("ignore", "pause", "stop"):
            raise BuiltinError(f"action must be 'ignore', 'pause' or 'stop', got {to_str(action)}")
        f = fnum(min_frequency)
        if f <= 0.0:
            self.armed.pop(variable_name, None)  # frequency 0 disarms [U]
            return
        self.armed[variable_name] = [frames_for(1.0 / f, self.step_time), act, 0]

    def feed(self, values: dict) -> None:
        """A received RTDE input package: feeds the watchdogs of the fields it carries."""
        for name in values:
            w = self.armed.get(name)
            if w is not None:
                w[2] = 0

    def frame(self) -> None:
        """One frame passed: a watchdog unfed for longer than its period fires."""
        for name, w in list(self.armed.items()):
            w[2] += 1
            if w[2] <= w[0]:
                continue
            limit, action = w[0], w[1]
            if action == "ignore":
                w[2] = 0
                continue
            del self.armed[name]
            self.arm._emit(TextMessage(f"RTDE watchdog: {name} not updated for {limit * self.step_time:.3f} s; "
                                       f"program {'paused' if action == 'pause' else 'stopped'}"))
            if action == "pause":
                self.arm.pause()
            else:
                self.end_program()
