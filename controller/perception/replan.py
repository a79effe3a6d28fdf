"""Local replanning of a carry's tail around the occupancy map, with a global fallback.

Theory of operation. The running trajectory (12 joints, both arms on one path) is checked from
the splice time t_s on: sampled every tail_dt (a few mm of TCP travel), one configuration every
`check_every` m of left-TCP travel is tested against the map with the cheap margin query (capsule within safety + check_margin of a voxel). No conflict: nothing to do.
A conflict: the stretch [c0, c1] of left-TCP arc length sigma between the last clear check
before the first conflict and the first clear check after the last one.

The detour is made in Cartesian space for the held object: the left TCP path P(sigma) is
displaced by h b(sigma) n, with n a unit direction and b a bump that is 0 before the detour,
rises on a ramp (smootherstep, so zero slope and curvature at both ends) to 1 before c0 - pad,
stays 1 across the conflict and falls back to 0 after c1 + pad. Orientation is unchanged. The
right TCP follows at T_left @ rel through the same IK stepping as every carry
(cartesian.dual_cartesian_path), so the relative pose holds at every waypoint; both TCPs move
by the same offset, so the held object is translated rigidly. The new joint waypoints start at
the splice state q_s, and motion.splice.retime_from makes the tail leave q_s along qd_s at the
path velocity that reproduces qd_s (no jump in position or velocity at t_s), timed by TOPP-RA
with the carry's TCP speed cap. A candidate is accepted only if its new path passes the same
margin check at every other waypoint.

Local (`local`): one direction, up (+z), two heights sized from the clearance deficit at the
conflict (the distance query on the conflicting capsules only) and two ramp lengths, in that
order, the first that is clear and can be timed wins: a few tens of milliseconds. Global (`full`, the fallback): every combination of seven directions (up, down,
both sides of the path, up-and-sideways, down-and-sideways), four heights and two ramp lengths is
built and checked, and the feasible one with the shortest duration wins: hundreds of milliseconds.
A conflict at the splice point itself cannot be detoured, nor one with no clear detour: the
outcome is "blocked" and the control loop should stop along the path.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from urhil.controller.kinematics import CellKinematics, Tcp, matrix_to_rotvec, rotvec_to_matrix
from urhil.controller.motion.cartesian import (
    DEFAULT_EEF_STEP,
    DEFAULT_TCP_SPEED,
    dual_cartesian_path,
    tcp_speed_cap,
)
from urhil.controller.motion.limits import JointLimits
from urhil.controller.motion.splice import SplicedTrajectory, retime_from
from urhil.controller.motion.timing import PlanningError
from urhil.controller.motion.trajectory import JointTrajectory, Trajectory
from urhil.controller.perception.distance import DistanceQuery
from urhil.controller.perception.occupancy import MapSnapshot

Array = NDArray[np.float64]

SAFETY = 0.15  # m (issue #7)
_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class ReplanConfig:
    safety: float = SAFETY
    check_margin: float = 0.01  # m planned beyond `safety`: the path is checked at samples ~1 cm apart
    check_every: float = 0.01  # m of left-TCP travel between checked configurations
    ramp: float = 0.12  # m of TCP travel per detour ramp (local also tries twice as long)
    pad: float = 0.03  # m of full offset before and after the conflict
    max_offset: float = 0.4  # m
    tcp_speed: float = DEFAULT_TCP_SPEED
    eef_step: float = 2 * DEFAULT_EEF_STEP  # m between the detour's IK waypoints (half the cost of 5 mm)
    rel_tol: float = 1e-4  # m / rad: the splice state must hold the carry's relative pose this well
    tail_dt: float = 0.01  # s between samples of the remaining trajectory (2.5 mm at 0.25 m/s)
    self_margin: float = 0.005  # m a detour keeps between capsules the physics collides (an arm with
    # itself or the other arm; some wrist pairs are only ~2.5 cm apart on any UR10 path)

    @property
    def margin(self) -> float:
        return self.safety + self.check_margin


@dataclass(frozen=True, eq=False)
class Tail:
    """What is still to go from the splice time t_s: state, joint knots, left-TCP poses."""

    t_s: float
    q_s: Array
    qd_s: Array
    knots: Array  # (n, dof) samples of the remaining trajectory, knots[0] = q_s
    poses: list[Array]  # left TCP (world) at each sample
    sigma: Array  # (n,) left-TCP arc length from q_s


@dataclass(frozen=True, eq=False)
class Detour:
    direction: Array  # (3,) unit, world
    height: float  # m
    ramp: float  # m


@dataclass(frozen=True, eq=False)
class Plan:
    """A replanned tail (kind "local"/"global"), or kind "blocked" (stop along the path)."""

    kind: str
    t_splice: float
    tail: JointTrajectory | None
    detour: Detour | None
    conflict: tuple[float, float] | None  # (c0, c1): left-TCP arc length of the conflict from q_s
    candidates: int  # detours built and checked
    compute_s: float
    reason: str = ""

    def spliced(self, running: Trajectory) -> SplicedTrajectory:
        assert self.tail is not None
        return SplicedTrajectory.splice(running, self.t_splice, self.tail)


def smootherstep(x: Array) -> Array:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


def bump(sigma: Array, up: tuple[float, float], down: tuple[float, float]) -> Array:
    """0 before up[0], rising to 1 at up[1], 1 until down[0], back to 0 at down[1]."""
    s = np.asarray(sigma, dtype=float)
    rise = smootherstep((s - up[0]) / max(up[1] - up[0], 1e-12))
    fall = smootherstep((down[1] - s) / max(down[1] - down[0], 1e-12))
    return np.minimum(rise, fall)


def bump_slope(s: float, up: tuple[float, float], down: tuple[float, float]) -> float:
    """|db/dsigma| at s (smootherstep' = 30 x^2 (1 - x)^2 per ramp length)."""
    for a, b in (up, down):
        if a < s < b:
            x = (s - a) / (b - a)
            return 30.0 * x * x * (1.0 - x) ** 2 / (b - a)
    return 0.0


def _pose_at(tail: Tail, s: float) -> Array:
    """The tail's left-TCP pose at arc length s: lerp and slerp between its knot poses."""
    k = min(max(int(np.searchsorted(tail.sigma, s, side="right")) - 1, 0), len(tail.sigma) - 2)
    a, b = tail.poses[k], tail.poses[k + 1]
    ds = tail.sigma[k + 1] - tail.sigma[k]
    f = min(max((s - tail.sigma[k]) / ds, 0.0), 1.0) if ds > 0 else 1.0
    t = np.eye(4)
    same = float(np.abs(a[:3, :3] - b[:3, :3]).max()) < 1e-12  # a carry usually keeps its orientation: no slerp
    t[:3, :3] = a[:3, :3] if same else a[:3, :3] @ rotvec_to_matrix(matrix_to_rotvec(a[:3, :3].T @ b[:3, :3]) * f)
    t[:3, 3] = a[:3, 3] + (b[:3, 3] - a[:3, 3]) * f
    return t


def _nothing() -> None:
    pass


def sample_many(traj: Trajectory, ts: Array) -> tuple[Array, Array, Array]:
    if hasattr(traj, "sample_many"):
        return traj.sample_many(ts)
    got = [traj.sample(float(t)) for t in ts]
    return tuple(np.array([g[i] for g in got]) for i in range(3))  # type: ignore[return-value]


class Replanner:
    """Builds detoured tails. Owns a CellKinematics (not thread-safe): one per thread."""

    def __init__(self, kin: CellKinematics, limits: JointLimits, query: DistanceQuery,
                 tcps: Sequence[Tcp] = (None, None), config: ReplanConfig | None = None) -> None:
        if query.geometry.kin is not kin:
            raise ValueError("the distance query must place its capsules with the replanner's kinematics")
        self.kin, self.limits, self.query = kin, limits, query
        self.tcps = tuple(tcps)
        self.cfg = config or ReplanConfig()
        self._cap = tcp_speed_cap(kin, self.cfg.tcp_speed, self.tcps) if self.cfg.tcp_speed > 0 else None
        # Called between configurations and candidates: the monitor's worker sets it to release
        # the GIL (time.sleep(0)), so a control loop in the same process gets it within ~0.1 ms.
        self.pause: Callable[[], None] = _nothing

    # --- the path still to go ------------------------------------------------------------------

    def tail(self, traj: Trajectory, t_s: float) -> Tail:
        """The trajectory from t_s to its end, sampled every tail_dt (exact points of whatever
        path it follows, a spliced one included: the detour's targets are interpolated between
        them, so they must lie on the smooth path, not on chords between sparse knots)."""
        end = traj.duration
        ts = np.append(np.arange(t_s, end, self.cfg.tail_dt), end)
        if len(ts) > 2 and ts[-1] - ts[-2] < 0.2 * self.cfg.tail_dt:
            ts = np.delete(ts, -2)
        q = sample_many(traj, ts)[0]
        keep = np.concatenate([[True], np.max(np.abs(np.diff(q, axis=0)), axis=1) > 1e-9])  # at rest: one sample
        q, ts = q[keep], ts[keep]
        q_s, qd_s, _ = traj.sample(t_s)
        q[0] = q_s
        arm = self.kin.arms[0]
        poses = [self.kin.fk(arm.name, k[arm.q_slice], self.tcps[0]) for k in q]
        p = np.array([t[:3, 3] for t in poses])
        sigma = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        return Tail(t_s, q_s, qd_s, q, poses, sigma)

    def _check_index(self, sigma: Array) -> Array:
        """Indices of the configurations to check: one every check_every m, and the last."""
        idx, last = [0], 0.0
        for i in range(1, len(sigma)):
            if sigma[i] - last >= self.cfg.check_every - 1e-9:
                idx.append(i)
                last = sigma[i]
        if idx[-1] != len(sigma) - 1:
            idx.append(len(sigma) - 1)
        return np.array(idx)

    def conflict(self, snap: MapSnapshot, tail: Tail) -> tuple[float, float, Array] | None:
        """(c0, c1, conflicting check indices) along the tail, or None if it is clear."""
        if snap.empty:
            return None
        idx = self._check_index(tail.sigma)
        bad = np.zeros(len(idx), dtype=bool)
        for k, i in enumerate(idx):
            bad[k] = self.query.any_conflict(snap, tail.knots[i], self.cfg.margin)
            self.pause()
        if not bad.any():
            return None
        first, last = int(np.argmax(bad)), len(bad) - 1 - int(np.argmax(bad[::-1]))
        c0 = float(tail.sigma[idx[first - 1]]) if first > 0 else 0.0
        c1 = float(tail.sigma[idx[last + 1]]) if last + 1 < len(idx) else float(tail.sigma[-1])
        return c0, c1, idx[bad]

    def path_clear(self, snap: MapSnapshot, waypoints: Array) -> bool:
        """The margin check about every check_every m (waypoints are <= eef_step apart), and the
        last; also the arms against themselves and each other (a detour sideways or down can fold
        a wrist into its upper arm: the physics stops that arm)."""
        stride = max(1, round(self.cfg.check_every / self.cfg.eef_step))
        geo = self.query.geometry
        for i in [*range(0, len(waypoints), stride), len(waypoints) - 1]:
            if self.query.any_conflict(snap, waypoints[i], self.cfg.margin):
                return False
            if geo.self_clearance(geo.place(waypoints[i])) < self.cfg.self_margin:
                return False
            self.pause()
        return True

    # --- one detour ------------------------------------------------------------------------------

    def ramps(self, tail: Tail, c0: float, c1: float, ramp: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """Up and down ramps of length `ramp` around [c0, c1]: up ends pad before c0, down starts
        pad after c1. A ramp with no room there (the splice or the goal is near) slides into the
        conflict instead (a partial offset may clear already: the check of the result decides),
        since a ramp shortened to fit would need more curvature than the arms at speed can follow.
        PlanningError if the two ramps do not fit one after the other."""
        end = float(tail.sigma[-1])
        u1 = max(c0 - self.cfg.pad, ramp)
        d0 = min(c1 + self.cfg.pad, end - ramp)
        if d0 < u1 - 1e-9:
            raise PlanningError(f"{ramp:.2f} m ramps do not fit into the {end:.2f} m still to go")
        return (u1 - ramp, u1), (d0, d0 + ramp)

    def detour_poses(self, tail: Tail, d: Detour, up: tuple[float, float], down: tuple[float, float]) -> list[Array]:
        """Left-TCP targets after q_s on the displaced path P(sigma) + h b(sigma) n, one IK step
        (<= eef_step of displaced travel) apart: every target is a point of the smooth bump, so
        the joint spline through their IK is smooth too (straight lines between sparse targets
        would put a kink into the joint path at every target)."""
        end = float(tail.sigma[-1])
        ss = []
        s = 0.0
        while s < end - 1e-9:
            slope = d.height * max(bump_slope(s, up, down), bump_slope(min(s + self.cfg.eef_step, end), up, down))
            s = min(s + self.cfg.eef_step / (1.0 + slope), end)  # the base path may rise already
            if end - s < 0.3 * self.cfg.eef_step:
                s = end  # no sliver of a last step
            ss.append(s)
        return self._poses_at(tail, np.array(ss), d.direction * d.height, up, down)

    @staticmethod
    def _poses_at(tail: Tail, ss: Array, offset: Array, up: tuple[float, float],
                  down: tuple[float, float]) -> list[Array]:
        """Poses of the tail at arc lengths ss, displaced by offset b(s)."""
        p = np.array([t[:3, 3] for t in tail.poses])
        pos = np.column_stack([np.interp(ss, tail.sigma, p[:, i]) for i in range(3)])
        pos += bump(ss, up, down)[:, None] * offset[None]
        r0 = tail.poses[0][:3, :3]
        # A carry keeps its orientation (to the joint spline's ~1e-9): one rotation, no slerp per target.
        fixed = all(float(np.abs(t[:3, :3] - r0).max()) < 1e-7 for t in tail.poses)
        out = []
        for k, s in enumerate(ss):
            t = _pose_at(tail, float(s)) if not fixed else np.eye(4)
            if fixed:
                t[:3, :3] = r0
            t[:3, 3] = pos[k]
            out.append(t)
        return out

    def build(self, snap: MapSnapshot, tail: Tail, d: Detour, c0: float, c1: float,
              rel: Array | None) -> Array | None:
        """Joint waypoints of a clear detour (None: IK fails, a jump, or not clear)."""
        self.pause()
        try:
            up, down = self.ramps(tail, c0, c1, d.ramp)
            targets = self.detour_poses(tail, d, up, down)
            # The targets are <= eef_step apart already: the stepping must not split them into
            # chords (1.5 x: never), or the joint waypoints zigzag about the smooth path.
            cp = dual_cartesian_path(self.kin, tail.q_s, targets, rel=rel, tcps=self.tcps, limits=self.limits,
                                     eef_step=1.5 * self.cfg.eef_step, rel_tol=self.cfg.rel_tol)
        except PlanningError:
            return None
        if not cp.complete or not self.path_clear(snap, cp.waypoints):
            return None
        return cp.waypoints

    def time(self, tail: Tail, waypoints: Array) -> JointTrajectory | None:
        self.pause()
        try:
            return retime_from(tail.q_s, tail.qd_s, waypoints, self.limits, sd_max=self._cap,
                               arms=self.kin.cell.arm_names)
        except PlanningError:
            return None

    # --- searches --------------------------------------------------------------------------------

    def _deficit(self, snap: MapSnapshot, tail: Tail, bad: Array) -> float:
        """How far inside the margin the conflict reaches (distance of the flagged capsules only,
        at the first, middle and last conflicting check)."""
        worst = self.cfg.margin
        for i in {int(bad[0]), int(bad[len(bad) // 2]), int(bad[-1])}:
            flagged = np.flatnonzero(self.query.conflicts(snap, tail.knots[i], self.cfg.margin))
            if len(flagged):
                d = self.query.per_capsule(snap, tail.knots[i], flagged)
                worst = min(worst, float(d[flagged].min()))
        return max(self.cfg.margin - worst, 0.0)

    def blocked(self, snap: MapSnapshot, traj: Trajectory, t_s: float) -> Plan | None:
        """The conflict check alone (no detour is searched): None if the path is clear, else a
        "blocked" plan naming the conflict."""
        t0 = time.perf_counter()
        found = self.conflict(snap, self.tail(traj, t_s))
        if found is None:
            return None
        return Plan("blocked", t_s, None, None, found[:2], 0, time.perf_counter() - t0, "path blocked (not searched)")

    def local(self, snap: MapSnapshot, traj: Trajectory, t_s: float, rel: Array | None = None,
              ramps: Sequence[float] | None = None) -> Plan | None:
        """Lift the held object over the conflict: None if the path is clear. `ramps`: the ramp
        lengths to try (default: `ramp` and twice that); from rest a short one fits in front of a
        near conflict (no speed to carry round a tight bend)."""
        t0 = time.perf_counter()
        tail = self.tail(traj, t_s)
        found = self.conflict(snap, tail)
        if found is None:
            return None
        c0, c1, bad = found
        if c0 <= 0.0:
            return Plan("blocked", t_s, None, None, (c0, c1), 0, time.perf_counter() - t0, "conflict at the splice")
        deficit = self._deficit(snap, tail, bad)
        heights = sorted({min(max(deficit + 0.03, 0.05), self.cfg.max_offset),
                          min(2.0 * deficit + 0.08, self.cfg.max_offset)})
        n = 0
        for ramp in ramps if ramps is not None else (self.cfg.ramp, 2.0 * self.cfg.ramp):
            for h in heights:
                n += 1
                d = Detour(_UP, h, ramp)
                w = self.build(snap, tail, d, c0, c1, rel)
                if w is None:
                    continue
                tr = self.time(tail, w)
                if tr is not None:
                    return Plan("local", t_s, tr, d, (c0, c1), n, time.perf_counter() - t0)
        return Plan("blocked", t_s, None, None, (c0, c1), n, time.perf_counter() - t0, "no local detour")

    def directions(self, tail: Tail, c0: float, c1: float) -> list[Array]:
        """Up, down, both sides of the path over the conflict, and up/down-and-sideways."""
        i0 = int(np.searchsorted(tail.sigma, c0))
        i1 = min(int(np.searchsorted(tail.sigma, c1)), len(tail.sigma) - 1)
        along = tail.poses[i1][:3, 3] - tail.poses[max(min(i0, i1 - 1), 0)][:3, 3]
        side = np.cross(_UP, along)
        side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-9 else np.array([1.0, 0.0, 0.0])
        r = math.sqrt(0.5)
        return [_UP, -_UP, side, -side, r * (_UP + side), r * (_UP - side), r * (-_UP + side)]

    def full(self, snap: MapSnapshot, traj: Trajectory, t_s: float, rel: Array | None = None,
             heights: Sequence[float] = (0.1, 0.2, 0.3, 0.4)) -> Plan | None:
        """The global search: every direction x height x ramp built and checked, the fastest clear
        one timed and kept. None if the path is clear."""
        t0 = time.perf_counter()
        tail = self.tail(traj, t_s)
        found = self.conflict(snap, tail)
        if found is None:
            return None
        c0, c1, _ = found
        if c0 <= 0.0:
            return Plan("blocked", t_s, None, None, (c0, c1), 0, time.perf_counter() - t0, "conflict at the splice")
        clear: list[tuple[float, Detour, Array]] = []
        n = 0
        for ramp in (self.cfg.ramp, 2.0 * self.cfg.ramp):
            for direction in self.directions(tail, c0, c1):
                for h in heights:
                    if h > self.cfg.max_offset + 1e-9:
                        continue
                    n += 1
                    d = Detour(direction, h, ramp)
                    w = self.build(snap, tail, d, c0, c1, rel)
                    if w is not None:
                        clear.append((float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1))), d, w))
        best: tuple[JointTrajectory, Detour] | None = None
        for _, d, w in sorted(clear, key=lambda c: c[0])[:4]:  # time the four shortest joint paths
            tr = self.time(tail, w)
            if tr is not None and (best is None or tr.duration < best[0].duration):
                best = (tr, d)
        if best is None:
            return Plan("blocked", t_s, None, None, (c0, c1), n, time.perf_counter() - t0, "no detour found")
        return Plan("global", t_s, best[0], best[1], (c0, c1), n, time.perf_counter() - t0)
