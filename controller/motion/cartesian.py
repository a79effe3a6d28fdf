"""Cartesian straight-line paths and dual-arm coordination (the seed's executeDualCartesianTrajectory).

Interpolation: position lerp and orientation slerp between consecutive target poses, a waypoint
at least every `eef_step` m of TCP travel and every `rot_step` rad of rotation.

IK per waypoint: the analytic solution nearest to the previous waypoint's (inside the position
limits). As MoveIt's computeCartesianPath does, the path is cut before the first waypoint whose
IK fails or whose joint step is a jump (largest single-joint change > jump_threshold rad, or >
jump_factor x the mean step so far); `fraction` is the share of the interpolated path achieved.
Callers refuse below a minimum fraction (require_fraction; carry_trajectory uses 1.0).

Dual-arm: the left TCP follows the world poses; the right TCP target is T_left @ rel, with rel
the right TCP in the left TCP frame (given, or captured from the start configuration). Either
arm failing or jumping cuts the path for both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from urhil.controller.kinematics import CellKinematics, Tcp, inv_transform, matrix_to_rotvec, rotvec_to_matrix
from urhil.controller.motion.limits import JointLimits
from urhil.controller.motion.path import PolyPath
from urhil.controller.motion.timing import PlanningError, SdCap, parameterize
from urhil.controller.motion.trajectory import JointTrajectory

Array = NDArray[np.float64]

DEFAULT_EEF_STEP = 0.005  # m between waypoints
DEFAULT_ROT_STEP = math.radians(1.0)  # rad between waypoints
DEFAULT_JUMP_THRESHOLD = 0.1  # rad: largest single-joint change allowed between waypoints
DEFAULT_TCP_SPEED = 0.25  # m/s cap for Cartesian moves (URScript's default tool speed)


class CartesianPathError(PlanningError):
    pass


def interpolate(t0: Array, t1: Array, eef_step: float = DEFAULT_EEF_STEP,
                rot_step: float = DEFAULT_ROT_STEP) -> list[Array]:
    """Poses from t0 (excluded) to t1 (included): position lerp, orientation slerp."""
    dp = t1[:3, 3] - t0[:3, 3]
    w = matrix_to_rotvec(t0[:3, :3].T @ t1[:3, :3])  # rotation t0 -> t1 in t0's frame
    n = max(1, math.ceil(float(np.linalg.norm(dp)) / eef_step - 1e-6),
            math.ceil(float(np.linalg.norm(w)) / rot_step - 1e-6))
    out = []
    for i in range(1, n + 1):
        f = i / n
        t = np.eye(4)
        t[:3, :3] = t0[:3, :3] @ rotvec_to_matrix(w * f)
        t[:3, 3] = t0[:3, 3] + dp * f
        out.append(t)
    out[-1] = np.array(t1, dtype=float)
    return out


def straight_line(start: Array, targets: Sequence[Array], eef_step: float = DEFAULT_EEF_STEP,
                  rot_step: float = DEFAULT_ROT_STEP) -> list[Array]:
    """The start pose followed by the interpolated poses through every target."""
    poses = [np.asarray(start, dtype=float)]
    for t in targets:
        poses += interpolate(poses[-1], np.asarray(t, dtype=float), eef_step, rot_step)
    return poses


@dataclass
class CartesianPath:
    """Joint waypoints (n, dof) of the achieved part of a Cartesian path."""

    waypoints: Array
    poses: list[Array]  # the (left) TCP target of every achieved waypoint
    fraction: float  # achieved share of the interpolated path, 0..1
    stop_reason: str | None = None  # None (complete), "ik", "jump"
    stop_arm: str | None = None
    branch_changes: list[tuple[int, str]] = field(default_factory=list)  # (waypoint, arm)
    rel: Array | None = None  # dual: right TCP in the left TCP frame
    max_step: float = 0.0  # largest single-joint change between achieved waypoints (rad)

    @property
    def complete(self) -> bool:
        return self.stop_reason is None


def require_fraction(path: CartesianPath, min_fraction: float = 1.0) -> CartesianPath:
    if path.fraction < min_fraction - 1e-12:
        raise CartesianPathError(f"Cartesian path only {path.fraction:.1%} feasible (need {min_fraction:.1%}): "
                                 f"{path.stop_reason} on {path.stop_arm}")
    return path


class _Stepper:
    """IK of one arm along a pose sequence with jump detection."""

    def __init__(self, kin: CellKinematics, arm: str, q0: Array, tcp: Tcp, limits: JointLimits | None,
                 jump_threshold: float, jump_factor: float | None) -> None:
        a = kin.arm(arm)
        self.kin, self.arm, self.tcp = kin, a.name, tcp
        lim = limits.slice(a.q_slice) if limits is not None and limits.dof == kin.nq else limits
        self.q_min = np.asarray(a.params.q_min) if lim is None else lim.q_min
        self.q_max = np.asarray(a.params.q_max) if lim is None else lim.q_max
        self.q = np.asarray(q0, dtype=float)
        self.branch = kin.branch(arm, self.q)
        self.jump_threshold, self.jump_factor = jump_threshold, jump_factor
        self.steps: list[float] = []

    def step(self, pose: Array) -> tuple[Array | None, str | None]:
        """(q, None) or (None, failure) with failure "ik" or "jump"."""
        q = self.kin.ik(self.arm, pose, self.q, self.tcp, "world", self.q_min, self.q_max)
        if q is None:
            return None, "ik"
        d = float(np.max(np.abs(q - self.q)))
        if d > self.jump_threshold:
            return None, "jump"
        if self.jump_factor is not None and self.steps and d > self.jump_factor * (sum(self.steps) / len(self.steps)):
            return None, "jump"
        return q, None

    def accept(self, q: Array) -> bool:
        """Take q as the new seed; True if its IK branch differs from the previous one."""
        self.steps.append(float(np.max(np.abs(q - self.q))))
        self.q = q
        b = self.kin.branch(self.arm, q)
        changed = any(x != y and x != 0 and y != 0 for x, y in zip(b, self.branch, strict=True))
        self.branch = b
        return changed


def cartesian_path(kin: CellKinematics, arm: str, q_start: Array, targets: Sequence[Array], *,
                   tcp: Tcp = None, limits: JointLimits | None = None, eef_step: float = DEFAULT_EEF_STEP,
                   rot_step: float = DEFAULT_ROT_STEP, jump_threshold: float = DEFAULT_JUMP_THRESHOLD,
                   jump_factor: float | None = None) -> CartesianPath:
    """One arm's TCP along straight lines through world `targets`, from FK(q_start)."""
    poses = straight_line(kin.fk(arm, q_start, tcp), targets, eef_step, rot_step)
    st = _Stepper(kin, arm, q_start, tcp, limits, jump_threshold, jump_factor)
    wps, changes, reason = [st.q.copy()], [], None
    for i, pose in enumerate(poses[1:], start=1):
        q, reason = st.step(pose)
        if q is None:
            break
        if st.accept(q):
            changes.append((i, st.arm))
        wps.append(q)
    n = len(wps)
    return CartesianPath(np.array(wps), poses[:n], (n - 1) / max(len(poses) - 1, 1), reason,
                         st.arm if reason else None, changes, None, max(st.steps, default=0.0))


def dual_cartesian_path(kin: CellKinematics, q_start: Array, left_targets: Sequence[Array], *,
                        rel: Array | None = None, tcps: Sequence[Tcp] = (None, None),
                        limits: JointLimits | None = None, eef_step: float = DEFAULT_EEF_STEP,
                        rot_step: float = DEFAULT_ROT_STEP, jump_threshold: float = DEFAULT_JUMP_THRESHOLD,
                        jump_factor: float | None = None, rel_tol: float = 1e-6) -> CartesianPath:
    """Left TCP along straight lines through world `left_targets`, right TCP at T_left @ rel.

    q_start: the 12 joints now. rel None: captured from q_start; given: q_start must already
    hold it (within rel_tol m / rad), else CartesianPathError.
    """
    if len(kin.arms) != 2:
        raise ValueError("dual_cartesian_path needs a two-arm cell")
    q_start = np.asarray(q_start, dtype=float)
    left, right = kin.arms
    t_l, t_r = kin.fk_all(q_start, tcps)
    rel_now = inv_transform(t_l) @ t_r
    if rel is None:
        rel = rel_now
    else:
        rel = np.asarray(rel, dtype=float)
        dp = float(np.linalg.norm(rel[:3, 3] - rel_now[:3, 3]))
        dr = float(np.linalg.norm(matrix_to_rotvec(rel[:3, :3].T @ rel_now[:3, :3])))
        if dp > rel_tol or dr > rel_tol:
            raise CartesianPathError(f"start configuration is {dp:.3g} m / {dr:.3g} rad off the relative pose")
    poses = straight_line(t_l, left_targets, eef_step, rot_step)
    sl = _Stepper(kin, left.name, q_start[left.q_slice], tcps[0], limits, jump_threshold, jump_factor)
    sr = _Stepper(kin, right.name, q_start[right.q_slice], tcps[1], limits, jump_threshold, jump_factor)
    wps, changes = [q_start.copy()], []
    reason = arm = None
    for i, pose in enumerate(poses[1:], start=1):
        ql, reason = sl.step(pose)
        if ql is None:
            arm = left.name
            break
        qr, reason = sr.step(pose @ rel)
        if qr is None:
            arm = right.name
            break
        for st, q in ((sl, ql), (sr, qr)):
            if st.accept(q):
                changes.append((i, st.arm))
        wps.append(np.concatenate([ql, qr]))
    n = len(wps)
    return CartesianPath(np.array(wps), poses[:n], (n - 1) / max(len(poses) - 1, 1), reason, arm, changes,
                         rel, max(sl.steps + sr.steps, default=0.0))


def tcp_speed_cap(kin: CellKinematics, v_max: float, tcps: Sequence[Tcp] | None = None) -> SdCap:
    """sd bound keeping every arm's TCP speed |J_v q'(s)| sd <= v_max (for a cell-wide path)."""

    def cap(path: PolyPath, ss: Array) -> Array:
        q, dq = path(ss), path(ss, 1)
        out = np.empty(len(ss))
        for k in range(len(ss)):
            fast = 0.0
            for a, (_, j) in zip(kin.arms, kin.fk_jacobian_all(q[k], tcps), strict=True):
                fast = max(fast, float(np.linalg.norm(j[:3] @ dq[k, a.q_slice])))
            out[k] = v_max / fast if fast > 1e-12 else np.inf
        return out

    return cap


def carry_trajectory(kin: CellKinematics, q_start: Array, left_targets: Sequence[Array], limits: JointLimits,
                     *, rel: Array | None = None, tcps: Sequence[Tcp] = (None, None),
                     tcp_speed: float = DEFAULT_TCP_SPEED, min_fraction: float = 1.0,
                     eef_step: float = DEFAULT_EEF_STEP, rot_step: float = DEFAULT_ROT_STEP,
                     jump_threshold: float = DEFAULT_JUMP_THRESHOLD) -> tuple[JointTrajectory, CartesianPath]:
    """Plan, check and time a coordinated dual-arm Cartesian motion (both arms, one time axis).

    Refuses (CartesianPathError) below min_fraction; the trajectory covers the achieved part.
    """
    cp = require_fraction(dual_cartesian_path(kin, q_start, left_targets, rel=rel, tcps=tcps, limits=limits,
                                              eef_step=eef_step, rot_step=rot_step,
                                              jump_threshold=jump_threshold), min_fraction)
    if len(cp.waypoints) < 2:
        raise CartesianPathError("Cartesian path has no length")
    path = PolyPath.spline(cp.waypoints)
    cap = tcp_speed_cap(kin, tcp_speed, tcps) if tcp_speed > 0 else None
    return parameterize(path, limits, sd_max=cap, arms=kin.cell.arm_names), cp
