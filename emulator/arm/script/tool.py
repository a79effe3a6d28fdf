"""The active tool frame (``set_tcp``) and the kinematics through it, for every family that
turns poses into joints or joints into poses."""

from __future__ import annotations

import numpy as np
from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.script.convert import q6
from urhil.emulator.urscript.builtins import pose6
from urhil.emulator.urscript.compiled import BuiltinError
from urhil.emulator.urscript.values import Pose, Value
from urhil.models.kinematics import fk, ik_nearest, pose_to_matrix

IDENTITY = np.eye(4)


class ToolFrame:
    def __init__(self, arm: EmulatedArm) -> None:
        self.arm = arm
        self.params = arm.params

    def tcp(self) -> np.ndarray:
        """The active TCP as a flange -> tool transform."""
        off = self.arm.status.tcp_offset
        return pose_to_matrix(off) if any(off) else IDENTITY

    def tcp_arg(self, tcp: Value) -> np.ndarray:
        """A built-in's ``tcp`` argument: a pose, or the active TCP (absent or a name)."""
        if tcp is None or type(tcp) is str:
            return self.tcp()
        return pose_to_matrix(pose6(tcp))

    def fk(self, q: np.ndarray | tuple, tcp: np.ndarray | None = None) -> np.ndarray:
        """Base -> tool of joints ``q`` (base -> flange without ``tcp``)."""
        t = fk(self.params, q)
        return t if tcp is None or tcp is IDENTITY else t @ tcp

    def ik(self, pose: Value, qnear: Value = None, tcp: Value = None) -> np.ndarray | None:
        """Joints reaching ``pose`` with ``tcp``, nearest ``qnear`` (default: where the arm is)."""
        t = pose_to_matrix(pose6(pose)) @ np.linalg.inv(self.tcp_arg(tcp))
        near = q6(qnear) if qnear is not None else np.array(self.arm.status.q_actual)
        return ik_nearest(self.params, t, near)

    def joint_target(self, q: Value) -> np.ndarray:
        """A joint-space target: joints, or a pose (its IK nearest the reference)."""
        if type(q) is Pose:
            sol = ik_nearest(self.params, pose_to_matrix(pose6(q)) @ np.linalg.inv(self.tcp()),
                             self.arm.ref.q)
            if sol is None:
                raise BuiltinError("no inverse kinematics solution for the target pose")
            return sol
        return q6(q)

    def pose_target(self, x: Value) -> np.ndarray:
        """A tool-space target: a pose, or joints (their forward kinematics with the TCP)."""
        if type(x) is Pose:
            return pose_to_matrix(pose6(x))
        return self.fk(q6(x), self.tcp())
