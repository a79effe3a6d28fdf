"""Getters of the arm's joint and TCP state. They read ``arm.status``: the state at the end of
the previous cycle, i.e. the current frame's measurement."""

from __future__ import annotations

from collections import deque

import numpy as np
from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.script.tool import ToolFrame
from urhil.emulator.urscript.builtins import _int
from urhil.emulator.urscript.compiled import BuiltinError, builtin
from urhil.emulator.urscript.values import Pose, Value
from urhil.models.kinematics import matrix_to_pose, pose_to_matrix

HISTORY_FRAMES = 1000  # get_actual_joint_positions_history depth [U]


class StateBuiltins:
    def __init__(self, arm: EmulatedArm, tool: ToolFrame, step_time: float) -> None:
        self.arm = arm
        self.tool = tool
        self.step_time = step_time
        self.history: deque[tuple[float, ...]] = deque(maxlen=HISTORY_FRAMES)

    def frame(self) -> None:
        """Record this frame's joint positions (for the history getter)."""
        self.history.append(self.arm.status.q_actual)

    @builtin()
    def get_steptime(self) -> float:
        return self.step_time

    # -- joints ----------------------------------------------------------------------------------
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

    # -- TCP -------------------------------------------------------------------------------------
    @builtin()
    def get_actual_tcp_pose(self) -> Pose:
        s = self.arm.status
        if not any(s.tcp_offset):
            return Pose(s.tcp_pose_actual)
        return Pose(matrix_to_pose(pose_to_matrix(s.flange_pose_actual) @ self.tool.tcp()))

    @builtin()
    def get_target_tcp_pose(self) -> Pose:
        return Pose(matrix_to_pose(self.tool.fk(self.arm.status.q_target, self.tool.tcp())))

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
    def get_tcp_offset(self) -> Pose:
        return Pose(self.arm.status.tcp_offset)
