"""Controller and tool I/O built-ins: digital outputs and inputs (standard 0-7, configurable
8-15, tool 16-17 in one bit word), analog inputs and outputs, tool voltage and communication."""

from __future__ import annotations

from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.script.convert import flag, index
from urhil.emulator.urscript.builtins import _int, fnum
from urhil.emulator.urscript.compiled import BuiltinError, builtin
from urhil.emulator.urscript.values import Value


class IOBuiltins:
    def __init__(self, arm: EmulatedArm) -> None:
        self.arm = arm
        self.tool_communication: tuple = ()

    def _set_bit(self, bit: int, value: Value) -> None:
        io = self.arm.status.io
        io.digital_out = io.digital_out | 1 << bit if flag(value) else io.digital_out & ~(1 << bit)

    @builtin()
    def set_standard_digital_out(self, n: Value, b: Value) -> None:
        self._set_bit(index(n, 8, "output"), b)

    @builtin()
    def set_configurable_digital_out(self, n: Value, b: Value) -> None:
        self._set_bit(8 + index(n, 8, "output"), b)

    @builtin()
    def set_tool_digital_out(self, n: Value, b: Value) -> None:
        self._set_bit(16 + index(n, 2, "output"), b)

    @builtin()
    def get_standard_digital_out(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_out >> index(n, 8, "output") & 1)

    @builtin()
    def get_configurable_digital_out(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_out >> (8 + index(n, 8, "output")) & 1)

    @builtin()
    def get_tool_digital_out(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_out >> (16 + index(n, 2, "output")) & 1)

    @builtin()
    def get_standard_digital_in(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_in >> index(n, 8, "input") & 1)

    @builtin()
    def get_configurable_digital_in(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_in >> (8 + index(n, 8, "input")) & 1)

    @builtin()
    def get_tool_digital_in(self, n: Value) -> bool:
        return bool(self.arm.status.io.digital_in >> (16 + index(n, 2, "input")) & 1)

    @builtin()
    def get_standard_analog_in(self, n: Value) -> float:
        return float(self.arm.status.io.analog_in[index(n, 2, "input")])

    @builtin()
    def get_tool_analog_in(self, n: Value) -> float:
        return float(self.arm.status.io.tool_analog_in[index(n, 2, "input")])

    @builtin()
    def set_standard_analog_out(self, n: Value, f: Value) -> None:
        i = index(n, 2, "output")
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
