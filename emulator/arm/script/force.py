"""Force mode, freedrive and teach mode: the built-ins that let something other than the
program's moves drive the arm (a force controller, or the operator's hand)."""

from __future__ import annotations

from dataclasses import dataclass

from urhil.emulator.arm import motion
from urhil.emulator.arm.script.moves import DEFAULT_STOP_DECEL, MotionControl
from urhil.emulator.urscript.builtins import _int, fnum, pose6, vec
from urhil.emulator.urscript.compiled import BuiltinError, builtin
from urhil.emulator.urscript.values import Value
from urhil.models.kinematics import pose_to_matrix


@dataclass(frozen=True)
class ForceSetting:
    """The arguments of the running ``force_mode`` call."""

    frame: tuple[float, ...]
    selection: tuple[float, ...]
    wrench: tuple[float, ...]
    type: int
    limits: tuple[float, ...]


class ForceBuiltins:
    def __init__(self, ctl: MotionControl) -> None:
        self.ctl = ctl
        self.arm = ctl.arm
        self.setting: ForceSetting | None = None
        self.damping = 0.005
        self.gain_scaling = 1.0

    def end(self) -> None:
        """The program ended: force mode goes with it."""
        self.setting = None

    @builtin()
    def force_mode(self, task_frame: Value, selection_vector: Value, wrench: Value, type: Value,
                   limits: Value) -> None:
        t = _int(type)
        if t not in (1, 2, 3):
            raise BuiltinError(f"force mode type must be 1, 2 or 3, got {t}")
        setting = ForceSetting(tuple(pose6(task_frame)), tuple(vec(selection_vector, 6)),
                               tuple(vec(wrench, 6)), t, tuple(vec(limits, 6)))
        if self.setting == setting and isinstance(self.arm.generator, motion.ForceMode):
            return  # the same call every cycle (ur_rtde's force thread): keep the controller
        self.setting = setting
        arm = self.arm
        # Type 2 (the usual one): the task frame as given, in Base. Types 1 and 3 re-orient it
        # by the TCP; the emulator takes the given frame for all three [U].
        self.ctl.tracked = None
        arm.set_generator(motion.ForceMode(
            arm.ref.q, pose_to_matrix(setting.frame), list(setting.selection), list(setting.wrench),
            list(setting.limits), wrench_fn=lambda: arm.physics.tool_wrench_in_base(arm.name),
            jacobian_fn=lambda: arm.physics.tool0_jacobian_in_base(arm.name),
            damping=self.damping, gain_scaling=self.gain_scaling))

    @builtin()
    def end_force_mode(self) -> None:
        self.setting = None
        if isinstance(self.arm.generator, motion.ForceMode):
            self.arm.stop_motion(DEFAULT_STOP_DECEL)

    @builtin()
    def force_mode_set_damping(self, damping: Value) -> None:
        self.damping = min(max(fnum(damping), 0.0), 1.0)

    @builtin()
    def force_mode_set_gain_scaling(self, scaling: Value) -> None:
        self.gain_scaling = min(max(fnum(scaling), 0.0), 2.0)

    # -- hand guiding ------------------------------------------------------------------------------
    def _follow(self) -> None:
        arm = self.arm
        arm.set_generator(motion.Follow(lambda: arm.physics.q(arm.name)))
        self.ctl.tracked = None

    def _hold(self) -> None:
        self.arm.set_generator(motion.Hold(self.arm.physics.q(self.arm.name)))

    @builtin()
    def freedrive_mode(self, freeAxes: Value = None, feature: Value = None) -> None:
        if freeAxes is not None:
            vec(freeAxes, 6)
        self.ctl.freedrive = True
        self._follow()

    @builtin()
    def end_freedrive_mode(self) -> None:
        if self.ctl.freedrive:
            self.ctl.freedrive = False
            self._hold()

    @builtin()
    def get_freedrive_status(self) -> int:
        return 1 if self.ctl.freedrive else 0

    @builtin()
    def teach_mode(self) -> None:
        self.ctl.teach = True
        self._follow()

    @builtin()
    def end_teach_mode(self) -> None:
        if self.ctl.teach:
            self.ctl.teach = False
            self._hold()

    @builtin()
    def tool_contact(self, direction: Value = None) -> int:
        return 0  # no contact model yet: never in contact [U]
