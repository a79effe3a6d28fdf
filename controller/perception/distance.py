"""Distance between the arms' capsules at a configuration and the occupancy map (coal).

`clearance(snapshot, q)`: the minimum distance (m) from any capsule to any occupied voxel box,
with the capsule's label and both nearest points: coal.distance of a coal.Capsule per link
against the map's OcTree (coal walks the octree's own hierarchy; an occupied leaf is a box of
the map resolution). Negative means penetration (the capsule reaches into a voxel).

`conflicts(snapshot, q, margin)`: which capsules are closer than `margin`, from coal.collide with
a security margin: about 10x cheaper than a distance (it stops at the first voxel within the
margin), so the path check along a trajectory uses it and keeps `clearance` for the figures.

A capsule of coal is centred on its frame origin along z: each world segment (a, b) becomes a
pose with origin (a + b) / 2 and z along b - a (computed for the queried capsules at once). Like the geometry it uses, a query object
belongs to one thread.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
from numpy.typing import NDArray
from urhil.controller.perception.geometry import ArmGeometry, Index
from urhil.controller.perception.occupancy import MapSnapshot

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Clearance:
    distance: float  # m; inf: empty map; < 0: penetration
    index: int  # capsule index (-1: empty map)
    label: str  # its label ("" for an empty map)
    on_link: Array  # nearest point on the capsule (world)
    on_map: Array  # nearest point on the occupied voxels (world)


_NONE = Clearance(math.inf, -1, "", np.full(3, np.nan), np.full(3, np.nan))


def _poses(seg: Array) -> tuple[Array, Array, Array]:
    """Coal capsule poses of segments (n, 2, 3): rotations (n, 3, 3) with z along each segment,
    middles (n, 3), lengths (n,)."""
    d = seg[:, 1] - seg[:, 0]
    n = np.sqrt(np.einsum("kd,kd->k", d, d))
    z = np.where(n[:, None] > 1e-12, d / np.maximum(n, 1e-12)[:, None], np.array([0.0, 0.0, 1.0]))
    # Any x perpendicular to z (a capsule is symmetric about its axis): z x e_x, or z x e_y.
    zero = np.zeros(len(z))
    x = np.where((np.abs(z[:, 0]) < 0.9)[:, None], np.stack([zero, z[:, 2], -z[:, 1]], axis=1),
                 np.stack([-z[:, 2], zero, z[:, 0]], axis=1))
    x /= np.sqrt(np.einsum("kd,kd->k", x, x))[:, None]
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2), 0.5 * (seg[:, 0] + seg[:, 1]), n


class DistanceQuery:
    """coal collision objects for every capsule of a geometry, re-placed per query."""

    def __init__(self, geometry: ArmGeometry) -> None:
        self.geometry = geometry
        self._objs: list[coal.CollisionObject | None] = [None] * len(geometry)
        self._lengths = np.full(len(geometry), -1.0)
        self._dreq = coal.DistanceRequest()
        self._dres = coal.DistanceResult()
        self._creq = coal.CollisionRequest()
        self._cres = coal.CollisionResult()
        self._tree: coal.OcTree | None = None
        self._tree_obj: coal.CollisionObject | None = None

    def _map_obj(self, snapshot: MapSnapshot) -> coal.CollisionObject | None:
        if snapshot.octree is not self._tree:
            self._tree = snapshot.octree
            self._tree_obj = None if snapshot.octree is None else coal.CollisionObject(snapshot.octree,
                                                                                       coal.Transform3s())
        return self._tree_obj

    def _placed(self, segments: Array, which: Sequence[int] | Index | None = None) -> list[tuple[int, coal.CollisionObject]]:
        idx = np.arange(len(segments)) if which is None else np.asarray(which, dtype=int)
        if len(idx) == 0:
            return []
        rot, mid, length = _poses(segments[idx])
        out = []
        for k, i in enumerate(idx.tolist()):
            o = self._objs[i]
            if o is None or abs(length[k] - self._lengths[i]) > 1e-6:  # the held object's may change
                o = self._objs[i] = coal.CollisionObject(coal.Capsule(float(self.geometry.radii[i]), float(length[k])),
                                                         coal.Transform3s())
                self._lengths[i] = length[k]
            o.setRotation(rot[k])
            o.setTranslation(mid[k])
            out.append((i, o))
        return out

    def _near(self, snapshot: MapSnapshot, segments: Array, margin: float) -> Index:
        """Indices of the capsules whose bounding box comes within `margin` of the map's: the
        broad phase (most links are far from every obstacle)."""
        lo, hi = snapshot.bounds
        r = self.geometry.radii[:, None] + margin
        c_lo = np.minimum(segments[:, 0], segments[:, 1]) - r
        c_hi = np.maximum(segments[:, 0], segments[:, 1]) + r
        return np.flatnonzero(np.all((c_lo <= hi) & (c_hi >= lo), axis=1))

    def per_capsule(self, snapshot: MapSnapshot, q_all: Sequence[float] | Array,
                    which: Sequence[int] | Index | None = None) -> Array:
        """(K,): each capsule's distance to the map (inf for an empty map, and for the capsules
        not in `which` when it is given)."""
        out = np.full(len(self.geometry), np.inf)
        for c in self._each(snapshot, q_all, which):
            out[c.index] = c.distance
        return out

    def _each(self, snapshot: MapSnapshot, q_all: Sequence[float] | Array,
              which: Sequence[int] | Index | None = None) -> list[Clearance]:
        tree = self._map_obj(snapshot)
        if tree is None:
            return [_NONE]
        out = []
        for i, o in self._placed(self.geometry.place(q_all), which):
            self._dres.clear()
            d = coal.distance(tree, o, self._dreq, self._dres)  # coal 3.0.3: point 1 is the octree's either way
            out.append(Clearance(float(d), i, self.geometry.labels[i], np.array(self._dres.getNearestPoint2()),
                                 np.array(self._dres.getNearestPoint1())))
        return out

    def clearance(self, snapshot: MapSnapshot, q_all: Sequence[float] | Array) -> Clearance:
        """The nearest capsule to the map and its distance."""
        each = self._each(snapshot, q_all)
        return min(each, key=lambda c: c.distance)

    def conflicts(self, snapshot: MapSnapshot, q_all: Sequence[float] | Array, margin: float) -> Array:
        """(K,) bool: capsules closer than `margin` to an occupied voxel."""
        tree = self._map_obj(snapshot)
        if tree is None:
            return np.zeros(len(self.geometry), dtype=bool)
        self._creq.security_margin = float(margin)
        out = np.zeros(len(self.geometry), dtype=bool)
        seg = self.geometry.place(q_all)
        for i, o in self._placed(seg, self._near(snapshot, seg, margin)):
            self._cres.clear()
            out[i] = coal.collide(tree, o, self._creq, self._cres) > 0
        return out

    def any_conflict(self, snapshot: MapSnapshot, q_all: Sequence[float] | Array, margin: float) -> bool:
        """Is any capsule closer than `margin` to the map? (conflicts(), stopping at the first)."""
        tree = self._map_obj(snapshot)
        if tree is None:
            return False
        self._creq.security_margin = float(margin)
        seg = self.geometry.place(q_all)
        for _, o in self._placed(seg, self._near(snapshot, seg, margin)):
            self._cres.clear()
            if coal.collide(tree, o, self._creq, self._cres) > 0:
                return True
        return False
