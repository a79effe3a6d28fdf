"""Pure-numpy UR kinematics in the controller's 'Base' frame (tool0 = zero TCP).

Forward kinematics is standard DH: A_i = Rz(q_i + theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i).

Inverse kinematics is the closed form for the UR geometry (alpha = [pi/2, 0, 0, pi/2,
-pi/2, 0], a1 = a4 = a5 = a6 = 0, d2 = d3 = 0), derived here:
  1. The frame-5 origin p5 = p - d6 z6 satisfies p5 . z1 = d4 with z1 = (s1, -c1, 0), so
     q1 = phi + atan2(d4, +-sqrt(r^2 - d4^2)), (r, phi) the polar form of p5 in xy.
  2. In frame 1, R16 = Rz(q2+q3+q4) Ry(-q5) Rz(q6), hence R16[2,2] = c5,
     |s5| = hypot(R16[0,2], R16[1,2]) and (R16[2,0], R16[2,1]) = s5 (c6, -s6).
  3. Rz(q2+q3+q4) = R16 Rz(-q6) Ry(q5), and the frame-4 origin in frame 1,
     p16 - Rz(q234) (-d6 s5, -d5, d6 c5), is the planar two-link problem of q2, q3.
fk() evaluates the same closed form (about 10x faster than six 4x4 products).
atan2 is used everywhere (never acos near +-1) so that FK(IK(T)) stays at ~1e-15 m. At the
wrist singularity (s5 = 0) q6 is free; it is set to `q6_free` and q4 absorbs the rest.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from urhil.models.params import RobotParams

Array = NDArray[np.float64]

_TWO_PI = 2.0 * math.pi
_SING_EPS = 1e-10  # |sin q5| below this: wrist singular, q6 is free


def dh_transform(theta: float, d: float, a: float, alpha: float) -> Array:
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def fk_all(params: RobotParams, q: Sequence[float] | Array) -> Array:
    """(7, 4, 4): Base, then the DH frame of joints 1..6 (frame 6 = tool0) in Base."""
    out = np.empty((7, 4, 4))
    out[0] = np.eye(4)
    for i in range(6):
        out[i + 1] = out[i] @ dh_transform(
            float(q[i]) + params.dh_theta[i], params.dh_d[i], params.dh_a[i], params.dh_alpha[i]
        )
    return out


def fk(params: RobotParams, q: Sequence[float] | Array) -> Array:
    """tool0 in the UR 'Base' frame (4x4)."""
    if not is_ur_geometry(params):
        t = np.eye(4)
        for i in range(6):
            t = t @ dh_transform(float(q[i]) + params.dh_theta[i], params.dh_d[i], params.dh_a[i], params.dh_alpha[i])
        return t
    # Closed form: T = A1 [R16 p16], R16 = Rz(t234) Ry(-t5) Rz(t6) (see the IK notes above).
    th = params.dh_theta
    t1, t2, t3, t4, t5, t6 = (float(q[i]) + th[i] for i in range(6))
    d1, d4, d5, d6 = params.dh_d[0], params.dh_d[3], params.dh_d[4], params.dh_d[5]
    a2, a3 = params.dh_a[1], params.dh_a[2]
    c1, s1 = math.cos(t1), math.sin(t1)
    c5, s5 = math.cos(t5), math.sin(t5)
    c6, s6 = math.cos(t6), math.sin(t6)
    ca, sa = math.cos(t2 + t3 + t4), math.sin(t2 + t3 + t4)
    r = (
        (ca * c5 * c6 - sa * s6, -ca * c5 * s6 - sa * c6, -ca * s5),
        (sa * c5 * c6 + ca * s6, -sa * c5 * s6 + ca * c6, -sa * s5),
        (s5 * c6, -s5 * s6, c5),
    )
    px = a2 * math.cos(t2) + a3 * math.cos(t2 + t3) - d6 * s5 * ca + d5 * sa
    py = a2 * math.sin(t2) + a3 * math.sin(t2 + t3) - d6 * s5 * sa - d5 * ca
    pz = d4 + d6 * c5
    # A1 = Rz(t1) Tz(d1) Rx(pi/2): v -> (c1 vx + s1 vz, s1 vx - c1 vz, vy).
    return np.array(
        [
            [c1 * r[0][0] + s1 * r[2][0], c1 * r[0][1] + s1 * r[2][1], c1 * r[0][2] + s1 * r[2][2], c1 * px + s1 * pz],
            [s1 * r[0][0] - c1 * r[2][0], s1 * r[0][1] - c1 * r[2][1], s1 * r[0][2] - c1 * r[2][2], s1 * px - c1 * pz],
            [r[1][0], r[1][1], r[1][2], py + d1],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


# --- rotation vectors ------------------------------------------------------------------------

def rotvec_to_matrix(rv: Sequence[float] | Array) -> Array:
    x, y, z = float(rv[0]), float(rv[1]), float(rv[2])
    th = math.sqrt(x * x + y * y + z * z)
    if th < 1e-8:
        # Second-order Taylor: R = I + [w] + [w]^2 / 2.
        k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        return np.eye(3) + k + 0.5 * (k @ k)
    kx, ky, kz = x / th, y / th, z / th
    c, s = math.cos(th), math.sin(th)
    v = 1.0 - c
    return np.array(
        [
            [c + kx * kx * v, kx * ky * v - kz * s, kx * kz * v + ky * s],
            [ky * kx * v + kz * s, c + ky * ky * v, ky * kz * v - kx * s],
            [kz * kx * v - ky * s, kz * ky * v + kx * s, c + kz * kz * v],
        ]
    )


def matrix_to_rotvec(r: Array) -> Array:
    """Rotation vector (axis * angle, angle in [0, pi]) of a rotation matrix, robust near 0 and pi."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(r, dtype=float)[:3, :3].tolist()
    wx, wy, wz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)  # sin(th) * axis
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    c = max(-1.0, min(1.0, 0.5 * (r00 + r11 + r22 - 1.0)))
    th = math.atan2(s, c)
    if th < 1e-6:
        f = 1.0 + th * th / 6.0  # th / sin(th)
        return np.array([wx * f, wy * f, wz * f])
    if c > -0.5:  # th < 120 deg: the antisymmetric part is well conditioned
        f = th / s
        return np.array([wx * f, wy * f, wz * f])
    # Near pi use the symmetric part B = (R + R^T)/2 - c I = (1 - c) k k^T: take the column
    # with the largest diagonal, fix the sign by the antisymmetric part.
    b = ((r00 - c, 0.5 * (r01 + r10), 0.5 * (r02 + r20)),
         (0.5 * (r01 + r10), r11 - c, 0.5 * (r12 + r21)),
         (0.5 * (r02 + r20), 0.5 * (r12 + r21), r22 - c))
    i = max(range(3), key=lambda k: b[k][k])
    kx, ky, kz = b[i]
    if kx * wx + ky * wy + kz * wz < 0.0:
        kx, ky, kz = -kx, -ky, -kz
    n = math.sqrt(kx * kx + ky * ky + kz * kz)
    f = th / n
    return np.array([kx * f, ky * f, kz * f])


def matrix_to_pose(t: Array) -> tuple[float, float, float, float, float, float]:
    """4x4 -> UR pose (x, y, z, rx, ry, rz) with a rotation vector."""
    rv = matrix_to_rotvec(t[:3, :3])
    return (float(t[0, 3]), float(t[1, 3]), float(t[2, 3]), float(rv[0]), float(rv[1]), float(rv[2]))


def pose_to_matrix(p: Sequence[float] | Array) -> Array:
    t = np.eye(4)
    t[:3, :3] = rotvec_to_matrix(p[3:6])
    t[:3, 3] = (p[0], p[1], p[2])
    return t


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> Array:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


# --- inverse kinematics ----------------------------------------------------------------------

_UR_GEOMETRY: dict[int, tuple[RobotParams, bool]] = {}  # by id: hashing the dataclass costs ~4 us


def is_ur_geometry(p: RobotParams) -> bool:
    """True if the DH table has the UR form the closed forms here assume."""
    hit = _UR_GEOMETRY.get(id(p))
    if hit is not None and hit[0] is p:
        return hit[1]
    ok = (
        p.dh_a[0] == p.dh_a[3] == p.dh_a[4] == p.dh_a[5] == 0.0
        and p.dh_d[1] == p.dh_d[2] == 0.0
        and bool(np.allclose(p.dh_alpha, (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0), rtol=0, atol=1e-12))
    )
    _UR_GEOMETRY[id(p)] = (p, ok)
    return ok


def _wrap(x: float) -> float:
    """To (-pi, pi]."""
    y = math.remainder(x, _TWO_PI)
    return math.pi if y == -math.pi else y


def ik_all(params: RobotParams, t: Array, q6_free: float = 0.0) -> list[Array]:
    """All joint solutions (up to 8, each joint in (-pi, pi]) with fk(params, q) == t.

    Unreachable branches are skipped and duplicates at singular configurations dropped.
    At the wrist singularity (q5 = 0 or pi) joint 6 is set to q6_free.
    """
    return [np.array(s) for s in _ik(params, t, q6_free)]


def _ik(params: RobotParams, t: Array, q6_free: float) -> list[tuple[float, ...]]:
    """The closed form in three steps: the shoulder pan from the wrist centre (two branches), the
    wrist from the rotation left over (two each), the shoulder-elbow plane (two each)."""
    if not is_ur_geometry(params):
        raise ValueError(f"{params.name}: DH table is not of the UR form the closed-form IK assumes")
    d4, d6 = params.dh_d[3], params.dh_d[5]
    rows = np.asarray(t, dtype=float)[:3].tolist()
    (_xx, _yx, zx, px), (_xy, _yy, zy, py), _ = rows
    # 1. shoulder pan from the frame-5 origin.
    p5x, p5y = px - d6 * zx, py - d6 * zy
    r2 = p5x * p5x + p5y * p5y
    if r2 < d4 * d4:
        if r2 < d4 * d4 * (1.0 - 1e-12):
            return []  # wrist centre inside the shoulder cylinder
        r2 = d4 * d4
    phi = math.atan2(p5y, p5x)
    root = math.sqrt(r2 - d4 * d4)
    raw: list[tuple[float, ...]] = []
    for t1 in (phi + math.atan2(d4, root), phi + math.atan2(d4, -root)):
        _ik_wrist(params, rows, t1, root, q6_free, raw)
        if root == 0.0:
            break
    return raw


def _ik_wrist(params: RobotParams, rows: list[list[float]], t1: float, root: float, q6_free: float,
              raw: list[tuple[float, ...]]) -> None:
    """2. wrist, for one shoulder pan: R16 = Rz(t234) Ry(-t5) Rz(t6), both signs of t5."""
    (xx, yx, zx, px), (xy, yy, zy, py), (xz, yz, zz, pz) = rows
    c1, s1 = math.cos(t1), math.sin(t1)
    # T16 = A1^-1 T: rows of R16 and p16.
    r00, r01, r02 = c1 * xx + s1 * xy, c1 * yx + s1 * yy, c1 * zx + s1 * zy
    r10, r11, r12 = xz, yz, zz
    r20, r21, r22 = s1 * xx - c1 * xy, s1 * yx - c1 * yy, s1 * zx - c1 * zy
    p16 = (c1 * px + s1 * py, pz - params.dh_d[0])
    c5 = max(-1.0, min(1.0, r22))
    s5_abs = math.hypot(r02, r12)
    singular = s5_abs < _SING_EPS
    for s5 in (s5_abs, -s5_abs):
        t5 = math.atan2(s5, c5)
        if singular:
            t6 = q6_free + params.dh_theta[5]
        else:
            t6 = math.atan2(-r21 / s5, r20 / s5)
        c6, s6 = math.cos(t6), math.sin(t6)
        s5 = math.sin(t5)
        # Rz(t234) e_x = R16 Rz(-t6) Ry(t5) e_x = R16 (c5 c6, -c5 s6, -s5).
        wx, wy, wz = c5 * c6, -c5 * s6, -s5
        t234 = math.atan2(r10 * wx + r11 * wy + r12 * wz, r00 * wx + r01 * wy + r02 * wz)
        _ik_elbow(params, p16, (t1, t234, t5, t6), min(s5_abs, root), raw)
        if singular:
            break  # the other sign is the same configuration family


def _ik_elbow(params: RobotParams, p16: tuple[float, float], angles: tuple[float, float, float, float],
              margin: float, raw: list[tuple[float, ...]]) -> None:
    """3. the planar shoulder-elbow, for one wrist: both elbow signs, each solution appended once.

    ``margin``: the distance to the shoulder and wrist singularities; near one (or the elbow's),
    solutions that repeat one already found are dropped.
    """
    th, (d5, d6), (a2, a3) = params.dh_theta, params.dh_d[4:6], params.dh_a[1:3]
    t1, t234, t5, t6 = angles
    c234, s234, s5 = math.cos(t234), math.sin(t234), math.sin(t5)
    # origin of frame 4 in frame 1 (its z is d4)
    x4 = p16[0] + d6 * s5 * c234 - d5 * s234
    y4 = p16[1] + d6 * s5 * s234 + d5 * c234
    c3 = (x4 * x4 + y4 * y4 - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
    if abs(c3) > 1.0:
        if abs(c3) > 1.0 + 1e-10:
            return  # out of reach on this branch
        c3 = math.copysign(1.0, c3)
    s3_abs = math.sqrt(max(0.0, 1.0 - c3 * c3))
    near_singular = min(margin, s3_abs) < 1e-6
    for s3 in (s3_abs, -s3_abs):
        t3 = math.atan2(s3, c3)
        t2 = math.atan2(y4, x4) - math.atan2(a3 * s3, a2 + a3 * c3)
        q = (t1 - th[0], t2 - th[1], t3 - th[2], t234 - t2 - t3 - th[3], t5 - th[4], t6 - th[5])
        qw = tuple(_wrap(v) for v in q)
        # Exact singularities break out of their loops; near them, drop near-duplicates.
        if not (near_singular and any(
                max(abs(_wrap(a - b)) for a, b in zip(qw, o, strict=True)) < 1e-9 for o in raw)):
            raw.append(qw)
        if s3_abs == 0.0:
            break


def ik_nearest(params: RobotParams, t: Array, q_near: Sequence[float] | Array) -> Array | None:
    """The IK solution closest to q_near (Euclidean): for each joint the 2*pi turn within the
    controller's position limits nearest to q_near is taken. None if no solution fits the limits.
    """
    qn = np.asarray(q_near, dtype=float)
    raw = _ik(params, t, float(qn[5]))
    if not raw:
        return None
    sols = np.array(raw)  # (k, 6)
    base = sols + _TWO_PI * np.round((qn - sols) / _TWO_PI)
    cand = base[None, :, :] + _SHIFTS[:, None, None]  # (3, k, 6): nearest turn and neighbours
    ok = (cand >= np.asarray(params.q_min) - 1e-12) & (cand <= np.asarray(params.q_max) + 1e-12)
    dist = np.where(ok, np.abs(cand - qn), np.inf)
    pick = np.argmin(dist, axis=0)  # (k, 6)
    best_d = np.take_along_axis(dist, pick[None], axis=0)[0]
    chosen = np.take_along_axis(cand, pick[None], axis=0)[0]
    cost = np.sum(best_d * best_d, axis=1)  # inf where some joint has no turn within limits
    i = int(np.argmin(cost))
    return None if not np.isfinite(cost[i]) else chosen[i].copy()


_SHIFTS = np.array([0.0, -_TWO_PI, _TWO_PI])
