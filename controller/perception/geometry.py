"""Collision geometry of the arms for the obstacle monitor: capsules per link, placed by Pinocchio.

The capsules are the ones the physics collides with (models.mjcf link capsules: segment
end points in the URDF link frames and radii, derived from the DH lengths of models.params), so
the controller's idea of the arm matches the emulated one. Each arm adds its static base
cylinder (as a capsule of the same radius, which covers the cylinder: a little conservative).
An optional held object is one more capsule between the two TCPs.

Placement: one Pinocchio forward-kinematics pass per configuration (CellKinematics' model and
data, so a geometry belongs to one thread, like the CellKinematics it is given), then each
capsule's two end points in world. Everything downstream (self-filter, coal distance, brute
force in the tests) works from those segments: (K, 2, 3) end points and (K,) radii.

`self_clearance(seg)`: the smallest surface distance between capsules the physics lets collide
with each other (a replanned path must not drive an arm into itself or the other arm): within an
arm the links at least two apart in the chain (MuJoCo skips parent-child contacts; models.mjcf
excludes base-upper arm), between the arms every pair; the held object is left out (it touches
both wrists by construction).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from urhil.controller.kinematics import CellKinematics, Tcp
from urhil.models.mjcf import collision_capsules  # the physics' capsule figures (one source of truth)
from urhil.models.params import get_params

Array = NDArray[np.float64]
Index = NDArray[np.intp]  # indices into capsules, voxels, pairs

BASE_RADIUS = 0.09  # models.mjcf base_geom radius
BASE_HEIGHT_SHARE = 0.8  # base_geom spans 0 .. 0.8 d1 above the base_link (mjcf: 2 x 0.4 d1)


@dataclass(frozen=True)
class Capsule:
    """A capsule in a Pinocchio frame: the segment p0-p1 (frame coordinates) swept by radius."""

    label: str  # "<arm>_<link>_c<k>", "<arm>_base", "held"
    arm: int  # index of its arm in the cell (-1: the held object)
    frame: int  # Pinocchio frame id of the link
    p0: Array
    p1: Array
    radius: float


@dataclass(frozen=True)
class HeldObject:
    """What the arms carry, as a capsule from the left TCP to the right TCP (shortened at both
    ends by `inset`, so it does not count the grippers twice)."""

    radius: float
    inset: float = 0.0


class ArmGeometry:
    """Every capsule of the cell's arms; place(q_all) -> world segments (K, 2, 3), radii (K,)."""

    def __init__(self, kin: CellKinematics, held: HeldObject | None = None,
                 tcps: Sequence[Tcp] = (None, None)) -> None:
        self.kin = kin
        self.held = held
        self.tcps = tuple(tcps)
        caps: list[Capsule] = []
        model = kin.model
        for a in kin.arms:
            p = get_params(a.params.name)
            prefix = kin.cell.arms[a.index].prefix
            inertia = model.getFrameId(prefix + "base_link_inertia")
            h = BASE_HEIGHT_SHARE * p.dh_d[0]
            caps.append(Capsule(f"{a.name}_base", a.index, inertia, np.zeros(3), np.array([0.0, 0.0, h]),
                                BASE_RADIUS))
            for k, (link, (x0, y0, z0, x1, y1, z1), r) in enumerate(collision_capsules(p)):
                caps.append(Capsule(f"{a.name}_{link}_c{k}", a.index, model.getFrameId(prefix + link),
                                    np.array([x0, y0, z0]), np.array([x1, y1, z1]), r))
        self.arm_capsules: tuple[Capsule, ...] = tuple(caps)
        self.self_pairs = self._collision_pairs(kin, caps)
        self.labels: tuple[str, ...] = tuple(c.label for c in caps) + (("held",) if held else ())
        self.radii: Array = np.array([c.radius for c in caps] + ([held.radius] if held else []))
        self.owner: Array = np.array([c.arm for c in caps] + ([-1] if held else []), dtype=int)
        frames = sorted({c.frame for c in caps})
        self._fixed = [f for f in frames if model.frames[f].parentJoint == 0]  # the bases: never move
        self._moving = [f for f in frames if f not in self._fixed]
        row = {f: i for i, f in enumerate(self._fixed + self._moving)}
        self._cap_row = np.array([row[c.frame] for c in caps])
        self._local = np.stack([np.stack([c.p0, c.p1]) for c in caps])  # (K, 2, 3)
        self._q = pin.neutral(model)
        self._idx = [(a.pin_idx_q, a.q_slice) for a in kin.arms]
        pin.framesForwardKinematics(model, kin.data, self._q)
        n = len(frames)
        self._rot, self._pos = np.zeros((n, 3, 3)), np.zeros((n, 3))
        for i, f in enumerate(self._fixed):
            self._rot[i], self._pos[i] = kin.data.oMf[f].rotation, kin.data.oMf[f].translation

    def __len__(self) -> int:
        return len(self.labels)

    @staticmethod
    def _collision_pairs(kin: CellKinematics, caps: list[Capsule]) -> Index:
        """(P, 2) capsule indices the physics collides: see the module docstring."""
        link = []  # chain index per capsule: base -1, shoulder 0 ... wrist 3 5
        for c in caps:
            a = kin.arms[c.arm]
            names = get_params(a.params.name).link_names
            link.append(-1 if c.label.endswith("_base") else
                        names.index(c.label[len(a.name) + 1:].rsplit("_c", 1)[0]))
        out = []
        for i in range(len(caps)):
            for j in range(i + 1, len(caps)):
                if caps[i].arm != caps[j].arm:
                    out.append((i, j))
                elif abs(link[i] - link[j]) >= 2 and {link[i], link[j]} != {-1, 1}:
                    out.append((i, j))
        return np.array(out, dtype=np.intp).reshape(-1, 2)

    def self_clearance(self, seg: Array) -> float:
        """Smallest surface distance between colliding capsule pairs of placed segments (m)."""
        i, j = self.self_pairs[:, 0], self.self_pairs[:, 1]
        d = segment_segment_distance(seg[i], seg[j]) - self.radii[i] - self.radii[j]
        return float(d.min()) if len(d) else math.inf

    def place(self, q_all: Sequence[float] | Array) -> Array:
        """(K, 2, 3): both end points of every capsule in world at q_all (12 joints)."""
        kin = self.kin
        qa = np.asarray(q_all, dtype=float)
        for idx, sl in self._idx:
            self._q[idx] = qa[sl]
        pin.forwardKinematics(kin.model, kin.data, self._q)
        k = len(self._fixed)
        for i, f in enumerate(self._moving, start=k):
            m = pin.updateFramePlacement(kin.model, kin.data, f)
            self._rot[i], self._pos[i] = m.rotation, m.translation
        rot, pos = self._rot[self._cap_row], self._pos[self._cap_row]
        arms = np.einsum("kij,kpj->kpi", rot, self._local) + pos[:, None]
        if self.held is None:
            return arms
        tl, tr = kin.fk_all(q_all, self.tcps)
        a, b = tl[:3, 3], tr[:3, 3]
        d = b - a
        n = float(np.linalg.norm(d))
        ins = min(self.held.inset, 0.49 * n) / n if n > 0 else 0.0
        return np.concatenate([arms, np.array([[a + d * ins, b - d * ins]])])


def segment_segment_distance(s1: Array, s2: Array) -> Array:
    """(P,): distance between paired segments s1[k], s2[k] ((P, 2, 3) each): the closest points
    of two segments (clamped parameters, the textbook case analysis), vectorised."""
    p1, p2 = s1[:, 0], s2[:, 0]
    d1, d2 = s1[:, 1] - p1, s2[:, 1] - p2
    r = p1 - p2
    a = np.einsum("kd,kd->k", d1, d1)
    e = np.einsum("kd,kd->k", d2, d2)
    f = np.einsum("kd,kd->k", d2, r)
    c = np.einsum("kd,kd->k", d1, r)
    b = np.einsum("kd,kd->k", d1, d2)
    denom = a * e - b * b
    eps = 1e-12
    # s on the first segment for the lines' closest points (parallel: any, take 0), clamped
    s = np.where(denom > eps, np.clip((b * f - c * e) / np.where(denom > eps, denom, 1.0), 0.0, 1.0), 0.0)
    t = np.where(e > eps, (b * s + f) / np.where(e > eps, e, 1.0), 0.0)
    # t outside [0, 1]: clamp it and recompute s for that end point
    t_lo, t_hi = t < 0.0, t > 1.0
    t = np.clip(t, 0.0, 1.0)
    s = np.where(t_lo, np.clip(-c / np.where(a > eps, a, 1.0), 0.0, 1.0), s)
    s = np.where(t_hi, np.clip((b - c) / np.where(a > eps, a, 1.0), 0.0, 1.0), s)
    # degenerate segments: the second a point (t = 0, s from its projection), the first a point
    s = np.where(e <= eps, np.clip(-c / np.where(a > eps, a, 1.0), 0.0, 1.0), s)
    t = np.where(a <= eps, np.clip(f / np.where(e > eps, e, 1.0), 0.0, 1.0), t)
    s = np.where(a > eps, s, 0.0)
    t = np.where(e > eps, t, 0.0)
    gap = (p1 + d1 * s[:, None]) - (p2 + d2 * t[:, None])
    return np.sqrt(np.einsum("kd,kd->k", gap, gap))


def point_segment_distance2(points: Array, seg: Array) -> Array:
    """(N, K): squared distance of each point (N, 3) to each segment (K, 2, 3) (numpy, exact)."""
    p = np.asarray(points, dtype=np.float64)
    a = seg[:, 0]
    ab = seg[:, 1] - a
    ll = np.einsum("kd,kd->k", ab, ab)
    pa = p @ ab.T - np.einsum("kd,kd->k", a, ab)[None]  # (p - a) . ab
    t = np.clip(pa / np.where(ll > 0, ll, 1.0)[None], 0.0, 1.0)
    # |p - a - t ab|^2 = |p|^2 - 2 p.a + |a|^2 - 2 t (p - a).ab + t^2 |ab|^2
    pp = np.einsum("nd,nd->n", p, p)[:, None]
    d2 = pp - 2.0 * (p @ a.T) + np.einsum("kd,kd->k", a, a)[None] - 2.0 * t * pa + t * t * ll[None]
    return np.maximum(d2, 0.0)

