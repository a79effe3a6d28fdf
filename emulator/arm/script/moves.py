"""Motion built-ins (movej ... stopl) and the program's hold on the arm's motion generator.

A motion built-in hands a generator (``emulator.arm.motion``) to the arm and waits, one frame
per cycle, until it finishes; a motion the arm replaced meanwhile (pause, protective stop) is
re-planned from where the arm is when the program resumes. The streaming commands (servoj,
speedj, speedl, servoc) re-command the generator they started while it is still the arm's.

Choices [U]: a servoj target beyond the joint speed limits is followed at the limit (the arm
slows down; no protective stop); blend radii are accepted but not blended (each move stops at its
target); movej/optimovej speeds are capped so that no joint exceeds its limit; a movel/movec/
speedl/servoc pose without an IK solution near the current joints stops the program with a
runtime error naming the call.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator
from typing import Any

import numpy as np
from urhil.emulator.arm import motion
from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.script.convert import q6
from urhil.emulator.arm.script.tool import ToolFrame
from urhil.emulator.urscript.builtins import _int, fnum, frames_for
from urhil.emulator.urscript.compiled import BuiltinError, builtin
from urhil.emulator.urscript.interpreter import ScriptThread
from urhil.emulator.urscript.values import Pose, Value
from urhil.models.kinematics import matrix_to_pose

Gen = Generator[Any, None, Any]
DEFAULT_STOP_DECEL = 4.0  # rad/s², a killed thread's or an ended program's motion [U]


class MotionControl:
    """Which generator the program handed the arm, and which thread owns it."""

    def __init__(self, arm: EmulatedArm, current: Callable[[], ScriptThread | None]) -> None:
        self.arm = arm
        self.current = current  # the running script thread
        self.tracked: motion.Tracked | None = None
        self.owner: ScriptThread | None = None
        self.freedrive = False  # set by the force family: hand-guided, the program's moves refused
        self.teach = False

    def start(self, inner: motion.Generator) -> motion.Tracked:
        """Hand ``inner`` to the arm, owned by the running thread."""
        if self.freedrive or self.teach:
            raise BuiltinError("the arm is in freedrive/teach mode")
        gen = motion.Tracked(inner)
        self.arm.set_generator(gen)
        self.tracked, self.owner = gen, self.current()
        return gen

    def active(self, gen: motion.Tracked | None) -> bool:
        """``gen`` is still what the arm steps (stepped since we last looked)."""
        return gen is not None and self.tracked is gen and gen.steps > gen.seen

    def moving_ours(self) -> bool:
        m = self.tracked
        return m is not None and m.ref is not None and bool(np.any(self.arm.ref.qd)) and not m.done

    def streaming(self, kind: type, make: Callable[[], motion.Generator]) -> motion.Tracked:
        """The running ``kind`` stream (re-owned by this thread), or a new one from ``make``."""
        gen = self.tracked
        if self.active(gen) and isinstance(gen.inner, kind):  # type: ignore[union-attr]
            self.owner = self.current()
            assert gen is not None
            return gen
        return self.start(make())

    def thread_ended(self, thread: ScriptThread) -> None:
        if self.owner is thread and self.moving_ours():
            self.arm.stop_motion(DEFAULT_STOP_DECEL)
            self.tracked = None
        if self.owner is thread:
            self.owner = None

    def end(self) -> None:
        """The program ended: a hand-guided arm holds where it is, a motion of ours stops."""
        if self.freedrive or self.teach:
            self.freedrive = self.teach = False
            self.arm.set_generator(motion.Hold(self.arm.physics.q(self.arm.name)))
        elif self.moving_ours():
            self.arm.stop_motion(DEFAULT_STOP_DECEL)
        self.tracked, self.owner = None, None


class MotionBuiltins:
    def __init__(self, ctl: MotionControl, tool: ToolFrame, step_time: float) -> None:
        self.ctl = ctl
        self.tool = tool
        self.arm = ctl.arm
        self.params = ctl.arm.params
        self.step_time = step_time
        self.qd_max = np.array(self.params.qd_max, dtype=float)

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

    def _wait_motion(self, make: Callable[[], motion.Generator], what: str) -> Gen:
        """Run a finite motion to its end, re-planning it if the arm replaced it meanwhile."""
        ctl = self.ctl
        gen = ctl.start(make())
        while True:
            yield None
            if getattr(gen.inner, "failed", False):
                raise BuiltinError(f"no inverse kinematics solution on the path of {what}")
            if gen.done:
                return None
            if not ctl.active(gen):
                gen = ctl.start(make())
            else:
                gen.seen = gen.steps

    # -- point to point ------------------------------------------------------------------------
    @builtin(blocking=True)
    def movej(self, q: Value, a: Value = 1.4, v: Value = 1.05, t: Value = 0, r: Value = 0) -> Gen:
        target = self.tool.joint_target(q)
        va, vv, vt = fnum(a), fnum(v), fnum(t)
        fnum(r)
        return (yield from self._wait_motion(lambda: self._joint_move(target, vv, va, vt), "movej"))

    @builtin(blocking=True)
    def optimovej(self, q: Value, a: Value = 0.3, v: Value = 0.3, r: Value = 0) -> Gen:
        # Fractions of the limits [D]; the "limits" used are the joint speed limits and 10 rad/s² [U].
        target = self.tool.joint_target(q)
        fv, fa = min(max(fnum(v), 0.01), 1.0), min(max(fnum(a), 0.01), 1.0)
        return (yield from self._wait_motion(
            lambda: self._joint_move(target, fv * float(np.min(self.qd_max)), fa * 10.0, 0.0), "optimovej"))

    def _linear(self, x: Value, a: Value, v: Value, t: Value, what: str) -> Gen:
        target = self.tool.pose_target(x)
        va, vv, vt = fnum(a), fnum(v), fnum(t)
        tcp = self.tool.tcp()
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
        via, target = self.tool.pose_target(pose_via), self.tool.pose_target(pose_to)
        va, vv, m = fnum(a), fnum(v), _int(mode)
        tcp = self.tool.tcp()
        return (yield from self._wait_motion(
            lambda: motion.CircularMove(self.params, self.arm.ref.q, tcp, via, target, vv, va, m), "movec"))

    @builtin()
    def get_target_waypoint(self) -> Pose:
        m = self.ctl.tracked.inner if self.ctl.tracked is not None else None
        tool = self.tool
        if isinstance(m, motion.LinearMove | motion.CircularMove):
            return Pose(matrix_to_pose(m.T1))
        if isinstance(m, motion.JointMove):
            return Pose(matrix_to_pose(tool.fk(m.q0 + m.dq, tool.tcp())))
        return Pose(matrix_to_pose(tool.fk(self.arm.status.q_target, tool.tcp())))

    # -- streaming -------------------------------------------------------------------------------
    @builtin(blocking=True)
    def servoj(self, q: Value, a: Value = 0, v: Value = 0, t: Value = 0.002, lookahead_time: Value = 0.1,
               gain: Value = 300) -> Gen:
        target = q6(q)
        dt = fnum(t)
        frames = max(1, round(dt / self.step_time)) if dt > 0 else 1
        gen = self.ctl.streaming(motion.ServoJ, lambda: motion.ServoJ(self.arm.ref.q, self.qd_max))
        gen.inner.command(target, frames * self.step_time, fnum(lookahead_time), fnum(gain))  # type: ignore[attr-defined]
        gen.seen = gen.steps
        for _ in range(frames):
            yield None

    def _speed(self, kind: type, make: Callable[[], motion.Generator], command: Callable[[Any], None],
               t: Value) -> Gen:
        gen = self.ctl.streaming(kind, make)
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
                while not inner.reached and self.ctl.active(gen):  # type: ignore[attr-defined]
                    gen.seen = gen.steps
                    yield None
                if getattr(inner, "failed", False):
                    raise BuiltinError("no inverse kinematics solution along the motion")
        finally:
            inner.deadline = inner.elapsed  # type: ignore[attr-defined] # lapses unless re-commanded

    @builtin(blocking=True)
    def speedj(self, qd: Value, a: Value = 1.4, t: Value = 0) -> Gen:
        target, acc = q6(qd), fnum(a)
        return (yield from self._speed(
            motion.SpeedJ, lambda: motion.SpeedJ(self.arm.ref.q, self.arm.ref.qd, self.qd_max),
            lambda g: g.command(target, acc), t))

    @builtin(blocking=True)
    def speedl(self, xd: Value, a: Value = 1.2, t: Value = 0, aRot: Value = "a") -> Gen:
        target, acc = q6(xd), fnum(a)
        acc_rot = acc if type(aRot) is str else fnum(aRot)
        tcp = self.tool.tcp()
        return (yield from self._speed(
            motion.SpeedL, lambda: motion.SpeedL(self.params, self.arm.ref.q, tcp),
            lambda g: g.command(target, acc, acc_rot), t))

    @builtin(blocking=True)
    def servoc(self, pose: Value, a: Value = 1.2, v: Value = 0.25, r: Value = 0) -> Gen:
        target = self.tool.pose_target(pose)
        va, vv = fnum(a), fnum(v)
        gen = self.ctl.streaming(motion.ServoC,
                                 lambda: motion.ServoC(self.params, self.arm.ref.q, self.tool.tcp()))
        gen.inner.command(target, vv, va)  # type: ignore[attr-defined]
        gen.seen = gen.steps
        yield None
        if getattr(gen.inner, "failed", False):
            raise BuiltinError("no inverse kinematics solution towards the target")

    # -- stops -----------------------------------------------------------------------------------
    def _stop(self, decel: float) -> Gen:
        ref = self.arm.ref
        if not np.any(ref.qd):
            return None
        gen = self.ctl.start(motion.Stop(ref.q, ref.qd, max(decel, 1e-3)))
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
