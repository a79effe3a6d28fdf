"""Kinematics built-ins: forward and inverse kinematics with a TCP, the Jacobian, and the
checks built on them (steady, within the safety limits)."""

from __future__ import annotations

import numpy as np
from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.script.convert import q6
from urhil.emulator.arm.script.tool import ToolFrame
from urhil.emulator.urscript.compiled import BuiltinError, builtin
from urhil.emulator.urscript.values import Matrix, Pose, Value, to_str
from urhil.models.kinematics import fk_all, matrix_to_pose


class KinematicsBuiltins:
    def __init__(self, arm: EmulatedArm, tool: ToolFrame) -> None:
        self.arm = arm
        self.tool = tool
        self.params = arm.params

    def _joints(self, q: Value) -> np.ndarray:
        return q6(q) if q is not None else np.array(self.arm.status.q_actual)

    @builtin()
    def get_forward_kin(self, q: Value = None, tcp: Value = None) -> Pose:
        return Pose(matrix_to_pose(self.tool.fk(self._joints(q), self.tool.tcp_arg(tcp))))

    @builtin()
    def get_inverse_kin(self, x: Value, qnear: Value = None, maxPositionError: Value = 1e-10,
                        maxOrientationError: Value = 1e-10, tcp: Value = "active") -> list[float]:
        q = self.tool.ik(x, qnear, tcp)
        if q is None:
            raise BuiltinError(f"no inverse kinematics solution for {to_str(x)}")
        return [float(v) for v in q]

    @builtin()
    def get_inverse_kin_has_solution(self, pose: Value, qnear: Value = None,
                                     maxPositionError: Value = 1e-10,
                                     maxOrientationError: Value = 1e-10,
                                     tcp: Value = "active") -> bool:
        return self.tool.ik(pose, qnear, tcp) is not None

    @builtin()
    def get_jacobian(self, q: Value = None, tcp: Value = None) -> Matrix:
        frames = fk_all(self.params, self._joints(q))
        end = (frames[6] @ self.tool.tcp_arg(tcp))[:3, 3]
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
            return self.tool.ik(pose) is not None
        q = q6(pose)
        return bool(np.all(q >= np.array(self.params.q_min)) and np.all(q <= np.array(self.params.q_max)))
