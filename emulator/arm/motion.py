"""Joint-space motion generators: the servo references the arm's motion core sends to physics.

A generator is stepped once per control cycle with the cycle's time step, already multiplied by
the speed scaling (speed slider times any safety scaling), so slowing down stretches the same
path in time as the real trajectory limiter does. Each step returns the reference position,
velocity and acceleration for the end of the cycle, and whether the motion is finished.

The URScript interpreter drives motion through these same generators (movej, speedj, servoj and
the stops), so the in-process API and scripts share one motion core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Array = np.ndarray


@dataclass
class Reference:
    q: Array
    qd: Array
    qdd: Array


class Generator:
    """Base: ``step(dt)`` -> (reference, done)."""

    def step(self, dt: float) -> tuple[Reference, bool]:
        raise NotImplementedError


class Hold(Generator):
    def __init__(self, q: Array) -> None:
        self.ref = Reference(np.array(q, dtype=float), np.zeros(6), np.zeros(6))

    def step(self, dt: float) -> tuple[Reference, bool]:
        return self.ref, True


class JointMove(Generator):
    """Synchronised trapezoidal joint move (the shape of ``movej``).

    The leading joint (largest displacement) moves with acceleration ``a`` and speed ``v``; the
    others are scaled so that every joint starts and arrives together. ``t > 0`` fixes the
    duration instead (a and v are then ignored, as in URScript).
    """

    def __init__(self, q0: Array, q1: Array, v: float, a: float, t: float = 0.0) -> None:
        self.q0 = np.array(q0, dtype=float)
        self.dq = np.array(q1, dtype=float) - self.q0
        dist = float(np.max(np.abs(self.dq))) if self.dq.size else 0.0
        self.elapsed = 0.0
        if dist < 1e-12:
            self.t_acc = self.t_total = 0.0
            self.v = self.a = 0.0
            return
        if t > 0.0:
            # Duration given: accelerate for a third, cruise a third, decelerate a third.
            self.t_total = t
            self.t_acc = t / 3.0
            v = dist / (t - self.t_acc)
            a = v / self.t_acc
        v = max(v, 1e-9)
        a = max(a, 1e-9)
        if v * v / a > dist:  # triangle profile: never reaches v
            v = math.sqrt(dist * a)
        self.t_acc = v / a
        self.t_total = dist / v + self.t_acc
        self.v, self.a, self.dist = v, a, dist

    def _s(self, t: float) -> tuple[float, float, float]:
        """Normalised path position, speed, acceleration of the leading joint at time t."""
        if self.t_total == 0.0:
            return 1.0, 0.0, 0.0
        ta, tt, v, a, d = self.t_acc, self.t_total, self.v, self.a, self.dist
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t < ta:
            return 0.5 * a * t * t / d, a * t / d, a / d
        if t < tt - ta:
            return (0.5 * a * ta * ta + v * (t - ta)) / d, v / d, 0.0
        if t < tt:
            r = tt - t
            return 1.0 - 0.5 * a * r * r / d, a * r / d, -a / d
        return 1.0, 0.0, 0.0

    def step(self, dt: float) -> tuple[Reference, bool]:
        self.elapsed += dt
        s, sd, sdd = self._s(self.elapsed)
        ref = Reference(self.q0 + s * self.dq, sd * self.dq, sdd * self.dq)
        return ref, self.elapsed >= self.t_total


class Stop(Generator):
    """Decelerate every joint to rest, together, the leading joint at ``decel`` rad/s²."""

    def __init__(self, q: Array, qd: Array, decel: float) -> None:
        self.q = np.array(q, dtype=float)
        self.qd = np.array(qd, dtype=float)
        peak = float(np.max(np.abs(self.qd)))
        self.duration = peak / max(decel, 1e-9)
        self.dec = -self.qd / self.duration if self.duration > 0 else np.zeros(6)
        self.elapsed = 0.0

    def step(self, dt: float) -> tuple[Reference, bool]:
        if self.elapsed >= self.duration:
            return Reference(self.q.copy(), np.zeros(6), np.zeros(6)), True
        h = min(dt, self.duration - self.elapsed)
        self.q = self.q + self.qd * h + 0.5 * self.dec * h * h
        self.qd = self.qd + self.dec * h
        self.elapsed += h
        done = self.elapsed >= self.duration - 1e-12
        if done:
            self.qd = np.zeros(6)
        return Reference(self.q.copy(), self.qd.copy(), self.dec.copy()), done


# -- generators driven by the URScript interpreter ------------------------------------------------
#
# Each is stepped by the arm once per cycle with the (speed-scaled) time step. The interpreter
# wraps every generator it hands to the arm in ``Tracked``, which counts steps: a waiting motion
# built-in that sees no new step since its last look knows the arm replaced its generator (a
# pause, a protective stop) and re-plans when the program resumes. Joint velocity limits are
# honoured here by uniform scaling of a step (the path is kept, the motion slows down); torque
# limits are the physics' business.


class Tracked(Generator):
    """Counts the steps of ``inner`` and keeps its last reference and done flag."""

    def __init__(self, inner: Generator) -> None:
        self.inner = inner
        self.steps = 0
        self.done = False
        self.seen = 0  # steps when the interpreter last looked
        self.ref: Reference | None = None

    def step(self, dt: float) -> tuple[Reference, bool]:
        ref, done = self.inner.step(dt)
        self.steps += 1
        self.done = done
        self.ref = ref
        return ref, done


class Profile:
    """Trapezoidal (or triangular) 1-D profile over ``dist``; ``t > 0`` fixes the duration."""

    def __init__(self, dist: float, v: float, a: float, t: float = 0.0) -> None:
        self.dist = dist = max(0.0, dist)
        if dist < 1e-12:
            self.v = self.a = self.t_acc = self.total = 0.0
            return
        if t > 0.0:
            # Duration given: accelerate a third, cruise a third, decelerate a third.
            t_acc = t / 3.0
            v = dist / (t - t_acc)
            a = v / t_acc
        v, a = max(v, 1e-6), max(a, 1e-6)
        if v * v / a > dist:  # never reaches v
            v = math.sqrt(dist * a)
        self.v, self.a = v, a
        self.t_acc = v / a
        self.total = dist / v + self.t_acc

    def at(self, t: float) -> tuple[float, float, float]:
        """(s, ds/dt, d2s/dt2) as fractions of dist."""
        if self.total == 0.0 or t >= self.total:
            return 1.0, 0.0, 0.0
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        ta, tt, v, a, d = self.t_acc, self.total, self.v, self.a, self.dist
        if t < ta:
            return 0.5 * a * t * t / d, a * t / d, a / d
        if t < tt - ta:
            return (0.5 * a * ta * ta + v * (t - ta)) / d, v / d, 0.0
        r = tt - t
        return 1.0 - 0.5 * a * r * r / d, a * r / d, -a / d


def limit_step(dq: Array, dt: float, qd_max: Array) -> float:
    """Factor (<= 1) that keeps the step ``dq`` within the joint speed limits."""
    if dt <= 0.0:
        return 1.0
    worst = float(np.max(np.abs(dq) / (qd_max * dt)))
    return 1.0 if worst <= 1.0 else 1.0 / worst


class ServoJ(Generator):
    """Online joint servoing (``servoj``). Each command moves the set-point linearly to the
    target over ``t``; the reference follows through a first-order filter whose time constant
    grows with ``lookahead_time`` and shrinks with ``gain`` (tau = lookahead * 300 / gain, at most
    0.2 s) [U: the controller's filter is not documented]; steps are clamped to the joint speed
    limits (the arm slows down rather than protective-stopping: chosen, documented). Without a
    new command the set-point stays at the last target and the reference settles there."""

    def __init__(self, q: Array, qd_max: Array) -> None:
        self.q = np.array(q, dtype=float)
        self.qd = np.zeros(6)
        self.qd_max = np.asarray(qd_max, dtype=float)
        self.start = self.q.copy()
        self.target = self.q.copy()
        self.set_point = self.q.copy()
        self.duration = 0.0
        self.elapsed = 0.0
        self.tau = 0.0

    def command(self, target: Array, t: float, lookahead: float, gain: float) -> None:
        self.start = self.set_point.copy()
        self.target = np.array(target, dtype=float)
        self.duration = max(t, 1e-9)
        self.elapsed = 0.0
        gain = min(max(gain, 100.0), 2000.0)
        lookahead = min(max(lookahead, 0.03), 0.2)
        self.tau = min(0.2, lookahead * 300.0 / gain)

    def step(self, dt: float) -> tuple[Reference, bool]:
        if self.elapsed < self.duration:
            self.elapsed += dt
            f = min(1.0, self.elapsed / self.duration)
            self.set_point = self.start + f * (self.target - self.start)
        alpha = 1.0 if self.tau <= 0.0 else dt / (self.tau + dt)
        dq = alpha * (self.set_point - self.q)
        dq *= limit_step(dq, dt, self.qd_max)
        qd = dq / dt if dt > 0.0 else np.zeros(6)
        qdd = (qd - self.qd) / dt if dt > 0.0 else np.zeros(6)
        self.q = self.q + dq
        self.qd = qd
        done = self.elapsed >= self.duration and float(np.max(np.abs(dq))) < 1e-9
        return Reference(self.q.copy(), qd, qdd), done


class SpeedJ(Generator):
    """Joint velocity control (``speedj``): joint speeds ramp to the target with the leading
    joint at acceleration ``a`` (the others scaled to arrive together) and positions integrate.
    ``deadline`` (elapsed time) is when the command lapses: then the target becomes zero and the
    arm decelerates at the last ``a``, as when no new speedj follows."""

    def __init__(self, q: Array, qd: Array, qd_max: Array) -> None:
        self.q = np.array(q, dtype=float)
        self.qd = np.clip(np.array(qd, dtype=float), -qd_max, qd_max)
        self.qd_max = np.asarray(qd_max, dtype=float)
        self.target = np.zeros(6)
        self.a = 1.0
        self.elapsed = 0.0
        self.deadline = math.inf

    def command(self, qd: Array, a: float) -> None:
        self.target = np.clip(np.array(qd, dtype=float), -self.qd_max, self.qd_max)
        self.a = max(a, 1e-6)
        self.deadline = math.inf

    @property
    def reached(self) -> bool:
        return bool(np.max(np.abs(self.qd - self.target)) < 1e-9)

    def step(self, dt: float) -> tuple[Reference, bool]:
        self.elapsed += dt
        target = self.target if self.elapsed <= self.deadline + 1e-12 else np.zeros(6)
        delta = target - self.qd
        peak = float(np.max(np.abs(delta)))
        if peak <= self.a * dt or peak == 0.0:
            qd = target.copy()
        else:
            qd = self.qd + delta * (self.a * dt / peak)
        qdd = (qd - self.qd) / dt if dt > 0.0 else np.zeros(6)
        self.q = self.q + 0.5 * (self.qd + qd) * dt
        self.qd = qd
        done = not target.any() and not qd.any()
        return Reference(self.q.copy(), qd.copy(), qdd), done


def _rot_exp(w: Array) -> Array:
    from urhil.models.kinematics import rotvec_to_matrix

    return rotvec_to_matrix(w)


def _rot_log(r: Array) -> Array:
    from urhil.models.kinematics import matrix_to_rotvec

    return matrix_to_rotvec(r)


class _Cartesian(Generator):
    """Shared IK stepping of the tool-space generators: ``T`` is the TCP in Base, ``tcp`` the TCP
    in the flange frame. A pose without an IK solution near the last joints, or one needing a
    joint jump, stops the generator (``failed``) where it is."""

    def __init__(self, params, q: Array, tcp: Array) -> None:
        from urhil.models.kinematics import fk

        self.params = params
        self.q = np.array(q, dtype=float)
        self.qd = np.zeros(6)
        self.qd_max = np.asarray(params.qd_max, dtype=float)
        self.tcp = np.array(tcp, dtype=float)
        self.tcp_inv = np.linalg.inv(self.tcp)
        self.T = fk(params, self.q) @ self.tcp
        self.failed = False

    def _solve(self, T: Array) -> Array | None:
        from urhil.models.kinematics import ik_nearest

        q = ik_nearest(self.params, T @ self.tcp_inv, self.q)
        if q is None or float(np.max(np.abs(q - self.q))) > 0.5:  # a branch flip is no path
            return None
        return q

    def _hold(self) -> tuple[Reference, bool]:
        self.failed = True
        self.qd = np.zeros(6)
        return Reference(self.q.copy(), np.zeros(6), np.zeros(6)), True

    def _go(self, q: Array, T: Array, dt: float) -> Reference:
        qd = (q - self.q) / dt if dt > 0.0 else np.zeros(6)
        qdd = (qd - self.qd) / dt if dt > 0.0 else np.zeros(6)
        self.q, self.qd, self.T = q, qd, T
        return Reference(q.copy(), qd.copy(), qdd)


def interp_transform(T0: Array, T1: Array, s: float, rel: Array | None = None) -> Array:
    """Position linear, orientation along the shortest rotation from T0 to T1."""
    if rel is None:
        rel = _rot_log(T0[:3, :3].T @ T1[:3, :3])
    T = np.eye(4)
    T[:3, :3] = T0[:3, :3] @ _rot_exp(rel * s)
    T[:3, 3] = T0[:3, 3] + s * (T1[:3, 3] - T0[:3, 3])
    return T


class LinearMove(_Cartesian):
    """``movel``: the TCP on a straight line (orientation by the shortest rotation), trapezoidal
    along max(path length, rotation angle) with a (m/s²) and v (m/s; rad/s for a pure rotation)
    [U: how the controller weighs rotation], joints by IK each cycle."""

    def __init__(self, params, q: Array, tcp: Array, target: Array, v: float, a: float,
                 t: float = 0.0) -> None:
        super().__init__(params, q, tcp)
        self.T0 = self.T.copy()
        self.T1 = np.array(target, dtype=float)
        self.rel = _rot_log(self.T0[:3, :3].T @ self.T1[:3, :3])
        dist = max(float(np.linalg.norm(self.T1[:3, 3] - self.T0[:3, 3])), float(np.linalg.norm(self.rel)))
        self.profile = Profile(dist, v, a, t)
        self.elapsed = 0.0

    def step(self, dt: float) -> tuple[Reference, bool]:
        if self.failed:
            return self._hold()
        for _ in range(3):  # shrink the step until the joint speeds fit
            t = self.elapsed + dt
            s = self.profile.at(t)[0]
            T = interp_transform(self.T0, self.T1, s, self.rel)
            q = self._solve(T)
            if q is None:
                return self._hold()
            f = limit_step(q - self.q, dt, self.qd_max)
            if f >= 0.999:
                break
            dt_eff = dt * f
            self.elapsed -= dt - dt_eff  # slow down in path time, keep the cycle
        self.elapsed = t
        assert q is not None
        ref = self._go(q, T, dt)
        return ref, t >= self.profile.total


class CircularMove(_Cartesian):
    """``movec``: the TCP on the circle through start, via and end (mode 0: orientation
    interpolated start to end; mode 1: kept) [U: orientation rule], trapezoidal along the arc."""

    def __init__(self, params, q: Array, tcp: Array, via: Array, target: Array, v: float,
                 a: float, mode: int = 0) -> None:
        super().__init__(params, q, tcp)
        self.T0 = self.T.copy()
        self.T1 = np.array(target, dtype=float)
        self.fixed = mode == 1
        p0, p1, p2 = self.T0[:3, 3], np.asarray(via, dtype=float)[:3, 3], self.T1[:3, 3]
        self.rel = _rot_log(self.T0[:3, :3].T @ self.T1[:3, :3])
        u, w = p1 - p0, p2 - p0
        n = np.cross(u, w)
        nn = float(n @ n)
        self.line = nn < 1e-12
        if self.line:  # collinear: a straight line
            self.arc = float(np.linalg.norm(w))
        else:
            c = p0 + (np.cross(n, u) * float(w @ w) + np.cross(w, n) * float(u @ u)) / (2.0 * nn)
            self.c = c
            self.r = float(np.linalg.norm(p0 - c))
            self.e1 = (p0 - c) / self.r
            self.nz = n / math.sqrt(nn)
            self.e2 = np.cross(self.nz, self.e1)
            ang2 = math.atan2(float((p2 - c) @ self.e2), float((p2 - c) @ self.e1)) % (2 * math.pi)
            self.angle = ang2
            self.arc = self.r * ang2
        self.profile = Profile(max(self.arc, float(np.linalg.norm(self.rel))), v, a)
        self.elapsed = 0.0

    def _pose(self, s: float) -> Array:
        if self.line:
            T = interp_transform(self.T0, self.T1, s, self.rel)
        else:
            th = s * self.angle
            T = np.eye(4)
            T[:3, 3] = self.c + self.r * (math.cos(th) * self.e1 + math.sin(th) * self.e2)
            T[:3, :3] = self.T0[:3, :3] @ _rot_exp(self.rel * s)
        if self.fixed:
            T[:3, :3] = self.T0[:3, :3]
        return T

    def step(self, dt: float) -> tuple[Reference, bool]:
        if self.failed:
            return self._hold()
        self.elapsed += dt
        T = self._pose(self.profile.at(self.elapsed)[0])
        q = self._solve(T)
        if q is None:
            return self._hold()
        return self._go(q, T, dt), self.elapsed >= self.profile.total


class SpeedL(_Cartesian):
    """``speedl``: a TCP twist (Base frame: m/s, rad/s) ramped with a (linear) and a_rot, the pose
    integrated, joints by IK. Lapses like ``SpeedJ`` (``deadline``)."""

    def __init__(self, params, q: Array, tcp: Array) -> None:
        super().__init__(params, q, tcp)
        self.v = np.zeros(6)
        self.target = np.zeros(6)
        self.a, self.a_rot = 1.0, 1.0
        self.elapsed = 0.0
        self.deadline = math.inf

    def command(self, xd: Array, a: float, a_rot: float) -> None:
        self.target = np.array(xd, dtype=float)
        self.a, self.a_rot = max(a, 1e-6), max(a_rot, 1e-6)
        self.deadline = math.inf

    @property
    def reached(self) -> bool:
        return bool(np.max(np.abs(self.v - self.target)) < 1e-9)

    def step(self, dt: float) -> tuple[Reference, bool]:
        if self.failed:
            return self._hold()
        self.elapsed += dt
        target = self.target if self.elapsed <= self.deadline + 1e-12 else np.zeros(6)
        v = self.v.copy()
        for part, acc in ((slice(0, 3), self.a), (slice(3, 6), self.a_rot)):
            d = target[part] - v[part]
            n = float(np.linalg.norm(d))
            v[part] = target[part] if n <= acc * dt else v[part] + d * (acc * dt / n)
        for _ in range(3):
            T = self.T.copy()
            T[:3, 3] += v[:3] * dt
            T[:3, :3] = _rot_exp(v[3:] * dt) @ self.T[:3, :3]
            q = self._solve(T)
            if q is None:
                return self._hold()
            f = limit_step(q - self.q, dt, self.qd_max)
            if f >= 0.999:
                break
            v *= f
        self.v = v
        assert q is not None
        ref = self._go(q, T, dt)
        return ref, not target.any() and not v.any()


class ServoC(_Cartesian):
    """``servoc``: the TCP approaches the latest target pose at up to v (m/s) with acceleration a,
    braking to arrive; orientation turns in proportion [U: the controller's servoc profile]."""

    def __init__(self, params, q: Array, tcp: Array) -> None:
        super().__init__(params, q, tcp)
        self.target = self.T.copy()
        self.v, self.a = 0.25, 1.2
        self.speed = 0.0

    def command(self, target: Array, v: float, a: float) -> None:
        self.target = np.array(target, dtype=float)
        self.v, self.a = max(v, 1e-6), max(a, 1e-6)

    def step(self, dt: float) -> tuple[Reference, bool]:
        if self.failed:
            return self._hold()
        dp = self.target[:3, 3] - self.T[:3, 3]
        rel = _rot_log(self.T[:3, :3].T @ self.target[:3, :3])
        d = max(float(np.linalg.norm(dp)), float(np.linalg.norm(rel)))
        if d < 1e-9:
            self.speed = 0.0
            self.qd = np.zeros(6)
            return Reference(self.q.copy(), np.zeros(6), np.zeros(6)), True
        self.speed = min(self.v, self.speed + self.a * dt, math.sqrt(2.0 * self.a * d))
        f = min(1.0, self.speed * dt / d)
        T = interp_transform(self.T, self.target, f, rel)
        q = self._solve(T)
        if q is None:
            return self._hold()
        k = limit_step(q - self.q, dt, self.qd_max)
        if k < 0.999:
            self.speed *= k
            T = interp_transform(self.T, self.target, f * k, rel)
            q = self._solve(T)
            if q is None:
                return self._hold()
        return self._go(q, T, dt), False


class Follow(Generator):
    """Freedrive / teach mode: the reference follows the measured joints with zero velocity, so
    the servo only damps and the arm yields to external forces (contacts, a pushing hand)."""

    def __init__(self, measure) -> None:
        self.measure = measure

    def step(self, dt: float) -> tuple[Reference, bool]:
        return Reference(np.array(self.measure(), dtype=float), np.zeros(6), np.zeros(6)), False


class ForceMode(Generator):
    """``force_mode``: an admittance controller in the task frame.

    On each compliant axis the TCP moves so that the wrench it applies approaches the commanded
    one, at most at that axis' speed limit; the other axes hold. The measured wrench is the
    contact wrench on the tool from physics (what ``actual_TCP_force`` reports: the force on the
    tool, so the applied one is its negative), in the arm's Base axes. Gains follow the damping
    (0 = most responsive, 1 = most damped) and gain scaling of the script API.
    """

    # Gains small enough that the loop stays stable against stiff contacts (gain x contact
    # stiffness x cycle < 1), and a low-pass on the measured wrench [U: not UR data].
    LIN_GAIN = 0.002  # m/s per N at damping 0
    ROT_GAIN = 0.02  # rad/s per Nm
    FILTER = 0.2  # share of the new measurement per cycle

    def __init__(self, q0: Array, frame: Array, selection, wrench, limits, *, wrench_fn,
                 jacobian_fn, damping: float = 0.005, gain_scaling: float = 1.0) -> None:
        self.q = np.array(q0, dtype=float)
        self.R = np.asarray(frame, dtype=float)[:3, :3]
        self.sel = np.array([bool(x) for x in selection])
        self.w = np.asarray(wrench, dtype=float)
        self.lim = np.abs(np.asarray(limits, dtype=float))
        self.wrench_fn, self.jacobian_fn = wrench_fn, jacobian_fn
        k = (1.0 - min(max(damping, 0.0), 1.0)) * gain_scaling
        self.gain = np.array([self.LIN_GAIN] * 3 + [self.ROT_GAIN] * 3) * k
        self.qd = np.zeros(6)
        self.f = np.zeros(6)

    def step(self, dt: float) -> tuple[Reference, bool]:
        self.f += self.FILTER * (self.wrench_fn() - self.f)
        f = self.f
        applied = -np.concatenate([self.R.T @ f[:3], self.R.T @ f[3:]])
        v_task = np.where(self.sel, np.clip(self.gain * (self.w - applied), -self.lim, self.lim), 0.0)
        v = np.concatenate([self.R @ v_task[:3], self.R @ v_task[3:]])
        J = self.jacobian_fn()
        # Damped least squares: well-behaved near singularities.
        qd = J.T @ np.linalg.solve(J @ J.T + 1e-4 * np.eye(6), v)
        qdd = (qd - self.qd) / dt if dt > 0 else np.zeros(6)
        self.qd = qd
        self.q = self.q + qd * dt
        return Reference(self.q.copy(), qd.copy(), qdd), False
