"""Joint limits and the checker every command passes before it is sent.

Position: the controller's range from models (q_min/q_max, +-2pi) narrowed by a margin.
Velocity: models qd_max (120 deg/s base/shoulder, 180 deg/s elbow and wrists).
Acceleration: UR publishes no joint acceleration limits. DEFAULT_QDD_MAX is the controller's
default joint acceleration (models.params.JOINT_ACCELERATION_DEFAULT, 80 deg/s^2 = 1.396 rad/s^2)
on every joint: conservative (the controllers accept far more; the configuration data reports
models' qdd_max, 40 rad/s^2, as the hard limit) and it keeps the emulator's position servos well
inside their tracking range.
Pass qdd_max to JointLimits.for_arm/for_cell for faster moves.

Planners use `limits.scaled(PLAN_SCALE)`: toppra enforces the constraints at its grid points
and the path bends between them, so a plan aimed a little below the limits passes the checker
at every control cycle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from urhil.models.cell import CellDescription
from urhil.models.params import JOINT_ACCELERATION_DEFAULT, RobotParams, get_params

Array = NDArray[np.float64]

DEFAULT_QDD_MAX = JOINT_ACCELERATION_DEFAULT  # rad/s^2, per joint (see module docstring)
DEFAULT_POS_MARGIN = math.radians(1.0)  # rad kept clear of each position limit
PLAN_SCALE = 0.98  # planners aim at this fraction of the velocity/acceleration limits


@dataclass(frozen=True, eq=False)
class JointLimits:
    """Per-joint limits of n joints (n = 6 for one arm, 12 for the dual cell).

    q_min/q_max already include the margin: they are the band commands must stay in.
    """

    q_min: Array
    q_max: Array
    qd_max: Array
    qdd_max: Array

    def __post_init__(self) -> None:
        n = len(self.q_min)
        for f in ("q_min", "q_max", "qd_max", "qdd_max"):
            v = np.asarray(getattr(self, f), dtype=float)
            if v.shape != (n,):
                raise ValueError(f"{f} must have shape ({n},), got {v.shape}")
            v.setflags(write=False)
            object.__setattr__(self, f, v)
        if np.any(self.q_min >= self.q_max) or np.any(self.qd_max <= 0) or np.any(self.qdd_max <= 0):
            raise ValueError("empty position band or non-positive velocity/acceleration limit")

    @property
    def dof(self) -> int:
        return len(self.q_min)

    @classmethod
    def for_arm(cls, params: RobotParams | str, qdd_max: float | Sequence[float] = DEFAULT_QDD_MAX,
                pos_margin: float = DEFAULT_POS_MARGIN, vel_scale: float = 1.0) -> JointLimits:
        p = get_params(params) if isinstance(params, str) else params
        return cls(np.asarray(p.q_min) + pos_margin, np.asarray(p.q_max) - pos_margin,
                   np.asarray(p.qd_max) * vel_scale, np.broadcast_to(np.asarray(qdd_max, dtype=float), (6,)).copy())

    @classmethod
    def for_cell(cls, cell: CellDescription, qdd_max: float | Sequence[float] = DEFAULT_QDD_MAX,
                 pos_margin: float = DEFAULT_POS_MARGIN, vel_scale: float = 1.0) -> JointLimits:
        return cls.concat([cls.for_arm(a.model, qdd_max, pos_margin, vel_scale) for a in cell.arms])

    @classmethod
    def concat(cls, parts: Sequence[JointLimits]) -> JointLimits:
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("q_min", "q_max", "qd_max", "qdd_max")))

    def scaled(self, vel: float = PLAN_SCALE, acc: float | None = None) -> JointLimits:
        """The same band with velocity/acceleration limits times vel/acc (acc defaults to vel)."""
        return JointLimits(self.q_min, self.q_max, self.qd_max * vel, self.qdd_max * (vel if acc is None else acc))

    def slice(self, s: slice) -> JointLimits:
        return JointLimits(self.q_min[s], self.q_max[s], self.qd_max[s], self.qdd_max[s])


@dataclass(frozen=True)
class Violation:
    kind: str  # "position" / "velocity" / "acceleration" / "step" (finite-difference velocity)
    joint: int
    value: float
    limit: float

    def __str__(self) -> str:
        return f"joint {self.joint} {self.kind} {self.value:.6g} beyond {self.limit:.6g}"


class LimitViolation(ValueError):
    def __init__(self, violations: Sequence[Violation]) -> None:
        self.violations = tuple(violations)
        super().__init__("; ".join(str(v) for v in self.violations) or "limit violation")


def check(limits: JointLimits, q: Array, qd: Array | None = None, qdd: Array | None = None,
          tol: float = 1e-9) -> list[Violation]:
    """Every violated limit of one state (empty list: all within limits). NaN counts as a violation."""
    q = np.asarray(q, dtype=float)
    inside = (q >= limits.q_min - tol) & (q <= limits.q_max + tol)
    if inside.all() and (qd is None or (np.abs(qd) <= limits.qd_max * (1.0 + tol) + tol).all()) and (
            qdd is None or (np.abs(qdd) <= limits.qdd_max * (1.0 + tol) + tol).all()):
        return []  # the per-cycle case: one vectorised pass
    out: list[Violation] = []
    bad = ~inside
    for j in np.flatnonzero(bad):
        lim = limits.q_min[j] if q[j] < limits.q_min[j] else limits.q_max[j]
        out.append(Violation("position", int(j), float(q[j]), float(lim)))
    for kind, v, lim in (("velocity", qd, limits.qd_max), ("acceleration", qdd, limits.qdd_max)):
        if v is None:
            continue
        v = np.asarray(v, dtype=float)
        for j in np.flatnonzero(~(np.abs(v) <= lim * (1.0 + tol) + tol)):
            out.append(Violation(kind, int(j), float(v[j]), float(lim[j])))
    return out


def check_trajectory(limits: JointLimits, q: Array, qd: Array, qdd: Array, tol: float = 1e-9) -> list[Violation]:
    """Violations over sampled states (arrays (n, dof)); the first of each joint and kind only."""
    q, qd, qdd = (np.asarray(a, dtype=float) for a in (q, qd, qdd))
    out: list[Violation] = []
    seen: set[tuple[str, int]] = set()
    masks = (
        ("position", q, ~((q >= limits.q_min - tol) & (q <= limits.q_max + tol)),
         np.where(q < limits.q_min, limits.q_min, limits.q_max)),
        ("velocity", qd, ~(np.abs(qd) <= limits.qd_max * (1 + tol) + tol), np.broadcast_to(limits.qd_max, qd.shape)),
        ("acceleration", qdd, ~(np.abs(qdd) <= limits.qdd_max * (1 + tol) + tol),
         np.broadcast_to(limits.qdd_max, qdd.shape)),
    )
    for kind, vals, bad, lim in masks:
        for i, j in zip(*np.nonzero(bad), strict=True):
            if (kind, int(j)) not in seen:
                seen.add((kind, int(j)))
                out.append(Violation(kind, int(j), float(vals[i, j]), float(lim[i, j])))
    return out


class CommandGuard:
    """The last gate before a joint target is sent: checks the target state against the limits
    and, against the previous accepted target, the implied step velocity (q - q_prev) / dt.

    `command()` returns the target or raises LimitViolation (the caller then stops the arms);
    a refused target does not become the reference. `reset(q)` after a stop or on (re)connect.
    """

    def __init__(self, limits: JointLimits, dt: float, step_tol: float = 1e-6) -> None:
        self.limits = limits
        self.dt = dt
        self.step_tol = step_tol
        self._prev: Array | None = None
        self._step_max = limits.qd_max * dt * (1.0 + step_tol)

    def reset(self, q: Array | None = None) -> None:
        self._prev = None if q is None else np.array(q, dtype=float)

    @property
    def last(self) -> Array | None:
        """The last accepted target (None before the first)."""
        return None if self._prev is None else self._prev.copy()

    def command(self, q: Array, qd: Array | None = None, qdd: Array | None = None) -> Array:
        v = check(self.limits, q, qd, qdd)
        q = np.asarray(q, dtype=float)
        if self._prev is not None:
            step = np.abs(q - self._prev)
            for j in np.flatnonzero(~(step <= self._step_max + 1e-12)):
                v.append(Violation("step", int(j), float(step[j] / self.dt), float(self.limits.qd_max[j])))
        if v:
            raise LimitViolation(v)
        self._prev = q.copy()
        return q


class CycleGuard(CommandGuard):
    """CommandGuard whose step check spans the cycles since the previous command: a loop that
    missed a cycle sends a target two cycles on, which the arm reaches at the same speed."""

    def command_after(self, cycles: int, q: Array, qd: Array) -> Array:
        k = max(1, cycles)
        self._step_max = self.limits.qd_max * (self.dt * k) * (1.0 + self.step_tol)
        dt, self.dt = self.dt, self.dt * k
        try:
            return self.command(q, qd)
        finally:
            self.dt = dt
