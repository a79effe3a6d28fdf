"""Distance between the arms' capsules at a configuration and the occupancy map (coal).

`clearance(snapshot, q)`: the minimum distance (m) from any capsule to any occupied voxel box,
with the capsule's label and both nearest points: coal.distance of a coal.Capsule per link
against the map's OcTree (coal walks the octree's own hierarchy; an occupied leaf is a box of
the map resolution). Negative means penetration (the capsule reaches into a voxel).

`conflicts(snapshot, q, margin)`: which capsules are closer than `margin`, from coal.collide with
a security margin: about 10x cheaper than a distance (it stops at the first voxel within the
margin), so the path check along a trajectory uses it and keeps `clearance` for the figures.

A capsule of coal is centred on its frame origin along z: each world segment (a, b) becomes a
transform with origin (a + b) / 2 and z along b - a. Like the geometry it uses, a query object
belongs to one thread.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
from numpy.typing import NDArray

from controller.perception.geometry import ArmGeometry
from controller.perception.occupancy import MapSnapshot

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Clearance:
    distance: float  # m; inf: empty map; < 0: penetration
    index: int  # capsule index (-1: empty map)
    label: str  # its label ("" for an empty map)
    on_link: Array  # nearest point on the capsule (world)
    on_map: Array  # nearest point on the occupied voxels (world)


_NONE = Clearance(math.inf, -1, "", np.full(3, np.nan), np.full(3, np.nan))


def _pose(a: Array, b: Array) -> coal.Transform3s:
    """The coal capsule pose of segment a-b: origin at its middle, z along it."""
    d = b - a
    n = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    z = d / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])
    # Any x perpendicular to z (the capsule is symmetric about its axis): z x e_x, or z x e_y.
    x = np.array([0.0, z[2], -z[1]]) if abs(z[0]) < 0.9 else np.array([-z[2], 0.0, z[0]])
    x /= math.sqrt(x @ x)
    y = np.array([z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]])
    return coal.Transform3s(np.column_stack([x, y, z]), 0.5 * (a + b))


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

    def _placed(self, segments: Array, which: Array | None = None) -> list[tuple[int, coal.CollisionObject]]:
        out = []
        for i in range(len(segments)) if which is None else which:
            n = float(np.linalg.norm(segments[i, 1] - segments[i, 0]))
            if self._objs[i] is None or abs(n - self._lengths[i]) > 1e-6:  # the held object may change
                self._objs[i] = coal.CollisionObject(coal.Capsule(float(self.geometry.radii[i]), n),
                                                     coal.Transform3s())
                self._lengths[i] = n
            o = self._objs[i]
            o.setTransform(_pose(segments[i, 0], segments[i, 1]))
            out.append((int(i), o))
        return out

    def _near(self, snapshot: MapSnapshot, segments: Array, margin: float) -> Array:
        """Indices of the capsules whose bounding box comes within `margin` of the map's: the
        broad phase (most links are far from every obstacle)."""
        lo, hi = snapshot.bounds
        r = self.geometry.radii[:, None] + margin
        c_lo = np.minimum(segments[:, 0], segments[:, 1]) - r
        c_hi = np.maximum(segments[:, 0], segments[:, 1]) + r
        return np.flatnonzero(np.all((c_lo <= hi) & (c_hi >= lo), axis=1))

    def per_capsule(self, snapshot: MapSnapshot, q_all: Sequence[float] | Array) -> Array:
        """(K,): each capsule's distance to the map (inf for an empty map)."""
        return np.array([c.distance for c in self._each(snapshot, q_all)])

    def _each(self, snapshot: MapSnapshot, q_all: Sequence[float] | Array) -> list[Clearance]:
        tree = self._map_obj(snapshot)
        if tree is None:
            return [_NONE] * len(self.geometry)
        out = []
        for i, o in self._placed(self.geometry.place(q_all)):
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
