"""The occupancy map (OctoMap via coal's OcTree) of what shares the arms' workspace.

Pipeline per cloud (an (N, 3) array of world points with the controller time it was taken):
crop to the region of interest -> drop the support surfaces (points below `floor`) -> voxelise
on the map grid (a bincount over the region's cells, optional minimum points per voxel against
speckle) -> self-filter (voxels whose centre lies inside an arm's capsule + margin at the
cloud's configuration) -> one coal OcTree of the occupied voxel centres (coal.makeOctree).

Why rebuild instead of incremental insertion: coal 3.0.3 exposes no ray insertion and no node
update (OcTree has occupancy queries and toBoxes only), so a map could never clear the cells a
moved obstacle left, and the box that is pushed away would stay an obstacle for ever. A map
rebuilt from the newest cloud clears freed space by construction; `keep` (s) merges the clouds
taken within that time of the newest one (each self-filtered at its own time) to fill sensor
dropouts or to join several sensors, at the price of a trail of `keep x obstacle speed`.
Rebuilding costs about a millisecond (bench/obstacle.py), far below the 10 Hz cloud period.

Support surfaces: the base plate and the table tops lie at z = 0 (models.mjcf); every depth
sensor sees them, and the arms stand on the plate, so they would be an obstacle at distance 0
for ever. The planner already respects them (the carry is planned above the table), so points
below `floor` (one voxel above z = 0) are dropped: a box standing on the table keeps its sides.

The map grid: voxel i spans [i res, (i + 1) res) on each axis from the world origin, which is
coal's own key grid (makeOctree puts a point at p into the leaf holding floor(p / res)), so the
region's bounds, multiples of the resolution, fall on voxel faces.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import coal
import numpy as np
from numpy.typing import NDArray
from urhil.controller.perception.geometry import ArmGeometry, Index, point_segment_distance2

Array = NDArray[np.float64]

RESOLUTION = 0.02  # m (issue #7)
FLOOR = 0.02  # m: points below are the plate/table tops (see the module docstring)
SELF_MARGIN = 0.04  # m beyond each capsule: voxel half-diagonal (0.017) + arm motion in the cloud's age


@dataclass(frozen=True)
class Region:
    """Axis-aligned box of interest in world (m): the arms' reach (issue #7 figures)."""

    lo: tuple[float, float, float] = (-0.8, -0.6, 0.0)
    hi: tuple[float, float, float] = (0.8, 0.6, 1.2)

    def crop(self, points: Array) -> Array:
        p = np.asarray(points)
        m = np.all((p >= self.lo) & (p < self.hi), axis=1)
        return p[m]

    def cells(self, res: float) -> tuple[Array, Array]:
        """(first voxel index (3,) int, voxel count (3,) int) of the region on the map grid."""
        i0 = np.floor(np.asarray(self.lo) / res + 1e-9).astype(np.int64)
        i1 = np.ceil(np.asarray(self.hi) / res - 1e-9).astype(np.int64)
        return i0, i1 - i0


@dataclass(frozen=True)
class MapStats:
    points: int  # in the cloud
    in_region: int  # after cropping and the floor cut
    voxels: int  # occupied before the self-filter
    self_voxels: int  # removed by the self-filter
    occupied: int  # in the map (all kept clouds)


@dataclass(frozen=True, eq=False)
class MapSnapshot:
    """An immutable map: the octree, its voxel centres (M, 3) and the newest cloud's time."""

    t: float
    resolution: float
    centres: Array
    octree: coal.OcTree | None  # None: nothing occupied
    stats: MapStats

    @property
    def empty(self) -> bool:
        return self.octree is None

    @cached_property
    def bounds(self) -> tuple[Array, Array]:
        """Corners of the box around every occupied voxel (empty map: an inverted box)."""
        if len(self.centres) == 0:
            return np.full(3, np.inf), np.full(3, -np.inf)
        h = 0.5 * self.resolution
        return self.centres.min(axis=0) - h, self.centres.max(axis=0) + h

    def occupied(self, point: Array) -> bool:
        """Is the voxel holding `point` occupied (exact, from the voxel centres)?"""
        if self.empty:
            return False
        c = (np.floor(np.asarray(point) / self.resolution) + 0.5) * self.resolution
        return bool(np.any(np.all(np.abs(self.centres - c) < 1e-6, axis=1)))


class SelfFilter:
    """Drops the voxels the arms (and the held object) occupy at a configuration."""

    def __init__(self, geometry: ArmGeometry, margin: float = SELF_MARGIN) -> None:
        self.geometry = geometry
        self.margin = margin

    def keep(self, centres: Array, q_all: Array) -> NDArray[np.bool_]:
        """Boolean mask of the centres (M, 3) outside every capsule + margin."""
        if len(centres) == 0:
            return np.ones(0, dtype=bool)
        seg = self.geometry.place(q_all)
        reach = self.geometry.radii + self.margin
        d2 = point_segment_distance2(centres, seg)
        keep = ~np.any(d2 <= (reach * reach)[None], axis=1)
        return keep


@dataclass
class _Cloud:
    t: float
    keys: Index  # flat voxel indices in the region grid, after the self-filter


QAt = Callable[[float], "Array | None"]  # controller time -> the 12 joints then (None: unknown)


@dataclass
class OccupancyMap:
    """Builds MapSnapshots from clouds. One thread (the monitor's worker) owns it."""

    region: Region = field(default_factory=Region)
    resolution: float = RESOLUTION
    floor: float = FLOOR
    min_points: int = 1  # points a voxel needs to count as occupied
    keep: float = 0.0  # s: clouds this much older than the newest are merged into the map
    self_filter: SelfFilter | None = None
    snapshot: MapSnapshot | None = None

    def __post_init__(self) -> None:
        self._i0, self._n = self.region.cells(self.resolution)
        if np.any(self._n <= 0):
            raise ValueError("empty region of interest")
        self._clouds: deque[_Cloud] = deque()

    def voxelise(self, points: Array) -> tuple[Index, int]:
        """(flat voxel indices with >= min_points points, points inside region and above floor)."""
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"a cloud is an (N, 3) array of points, got shape {p.shape}")
        p = p[np.all(np.isfinite(p), axis=1)]  # sensors mark missing returns with NaN/inf
        p = self.region.crop(p)
        p = p[p[:, 2] >= self.floor]
        ijk = np.floor(p / self.resolution).astype(np.int64) - self._i0
        ijk = np.clip(ijk, 0, self._n - 1)  # a point a hair inside hi may round onto the face
        flat = (ijk[:, 0] * self._n[1] + ijk[:, 1]) * self._n[2] + ijk[:, 2]
        counts = np.bincount(flat, minlength=int(np.prod(self._n)))
        return np.flatnonzero(counts >= self.min_points), len(p)

    def centres_of(self, keys: Index) -> Array:
        n1, n2 = int(self._n[1]), int(self._n[2])
        ijk = np.stack([keys // (n1 * n2), (keys // n2) % n1, keys % n2], axis=1) + self._i0
        return (ijk + 0.5) * self.resolution

    def insert(self, points: Array, t: float, q_all: Array | None = None) -> MapSnapshot:
        """A new map from this cloud (and the kept ones). q_all: the arms' joints at time t
        (None: no self-filter for this cloud)."""
        keys, inside = self.voxelise(points)
        n_vox = len(keys)
        if self.self_filter is not None and q_all is not None and n_vox:
            keys = keys[self.self_filter.keep(self.centres_of(keys), q_all)]
        self._clouds.append(_Cloud(float(t), keys))
        newest = max(c.t for c in self._clouds)
        while self._clouds and self._clouds[0].t < newest - self.keep - 1e-9:
            self._clouds.popleft()
        merged = self._clouds[0].keys if len(self._clouds) == 1 else np.unique(
            np.concatenate([c.keys for c in self._clouds]))
        centres = self.centres_of(merged)
        tree = coal.makeOctree(centres, self.resolution) if len(centres) else None
        stats = MapStats(len(points), inside, n_vox, n_vox - len(keys), len(centres))
        self.snapshot = MapSnapshot(newest, self.resolution, centres, tree, stats)
        return self.snapshot


def voxel_boxes(snapshot: MapSnapshot) -> Array:
    """(M, 4): centre and edge of every occupied leaf, as coal's OcTree reports them."""
    if snapshot.octree is None:
        return np.zeros((0, 4))
    return np.array(snapshot.octree.toBoxes())[:, :4]

