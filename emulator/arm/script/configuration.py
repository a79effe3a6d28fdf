"""Configuration built-ins: payload, TCP, gravity direction, and the external F/T sensor input.
Setters write ``arm.status`` at once, so RTDE and the primary interface show them in the same
cycle."""

from __future__ import annotations

from typing import Any

from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.script.convert import flag
from urhil.emulator.urscript.builtins import fnum, pose6, vec
from urhil.emulator.urscript.compiled import BuiltinError, builtin
from urhil.emulator.urscript.values import Value


class ConfigurationBuiltins:
    def __init__(self, arm: EmulatedArm) -> None:
        self.arm = arm
        self.gravity = [0.0, 0.0, 9.82]
        self.ft_input: dict[str, Any] = {}

    # -- payload ---------------------------------------------------------------------------------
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
            i = vec(inertia, 6)
            s.payload_inertia = (i[0], i[1], i[2], i[3], i[4], i[5])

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

    # -- TCP and gravity ---------------------------------------------------------------------------
    @builtin()
    def set_tcp(self, pose: Value) -> None:
        p = pose6(pose)
        self.arm.status.tcp_offset = (p[0], p[1], p[2], p[3], p[4], p[5])

    @builtin()
    def set_gravity(self, d: Value) -> None:
        self.gravity = vec(d, 3)

    # -- F/T sensor --------------------------------------------------------------------------------
    @builtin()
    def zero_ftsensor(self) -> None:
        pass  # the emulated F/T reading has no offset to remove

    @builtin()
    def ft_rtde_input_enable(self, enable: Value, sensor_mass: Value = 0.0,
                             sensor_measuring_offset: Value = None, sensor_cog: Value = None) -> None:
        self.ft_input = {"enable": flag(enable), "mass": fnum(sensor_mass),
                         "offset": vec(sensor_measuring_offset, 3) if sensor_measuring_offset is not None else [0.0] * 3,
                         "cog": vec(sensor_cog, 3) if sensor_cog is not None else [0.0] * 3}

    @builtin()
    def enable_external_ft_sensor(self, enable: Value, sensor_mass: Value = 0.0,
                                  sensor_measuring_offset: Value = None, sensor_cog: Value = None) -> None:
        self.ft_rtde_input_enable(enable, sensor_mass, sensor_measuring_offset, sensor_cog)
