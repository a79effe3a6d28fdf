"""Synthetic point clouds for the tests and bench/obstacle.py (no emulator involved).

A pinhole depth camera ray-casts axis-aligned boxes (obstacles, the table, the base plate) and
returns the first hit of each pixel's ray: surfaces it sees, occlusion included, in world
coordinates. Capsule surfaces (the arms) are sampled directly instead of ray-cast: enough to
give the self-filter the points the arms would put into a real cloud.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from urhil.models.cell import CellDescription
from urhil.models.mjcf import PLATE_MARGIN, PLATE_THICKNESS, TABLE_THICKNESS, TABLE_X_MARGIN, TABLE_Y

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Box:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    @classmethod
    def around(cls, centre: Sequence[float], half: Sequence[float]) -> Box:
        c, h = np.asarray(centre, dtype=float), np.asarray(half, dtype=float)
        return cls(tuple(c - h), tuple(c + h))


def cell_surfaces(cell: CellDescription) -> list[Box]:
    """The base plate and the table as boxes, from the figures models.mjcf builds them with."""
    xs = [a.base_xyz[0] for a in cell.arms]
    out = [Box((min(xs) - PLATE_MARGIN, -PLATE_MARGIN, -PLATE_THICKNESS), (max(xs) + PLATE_MARGIN, PLATE_MARGIN, 0.0))]
    if cell.table:
        out.append(Box((min(xs) - TABLE_X_MARGIN, TABLE_Y[0], -TABLE_THICKNESS), (max(xs) + TABLE_X_MARGIN, TABLE_Y[1], 0.0)))
    return out


@dataclass(frozen=True)
class Camera:
    """Pinhole camera at `eye` looking at `target` (world z up), width x height pixels."""

    eye: tuple[float, float, float] = (0.0, -1.7, 1.3)
    target: tuple[float, float, float] = (0.0, -0.2, 0.2)
    width: int = 160
    height: int = 120
    hfov: float = math.radians(70.0)
    max_range: float = 4.0

    def rays(self) -> Array:
        """(H*W, 3) unit ray directions in world."""
        f = np.asarray(self.target, dtype=float) - np.asarray(self.eye, dtype=float)
        f /= np.linalg.norm(f)
        r = np.cross(f, [0.0, 0.0, 1.0])
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        half_w = math.tan(self.hfov / 2)
        half_h = half_w * self.height / self.width
        xs = (np.arange(self.width) + 0.5) / self.width * 2 - 1
        ys = (np.arange(self.height) + 0.5) / self.height * 2 - 1
        gx, gy = np.meshgrid(xs * half_w, -ys * half_h)
        d = f[None] + gx.reshape(-1, 1) * r[None] + gy.reshape(-1, 1) * u[None]
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def capture(self, boxes: Sequence[Box], noise: float = 0.0, rng: np.random.Generator | None = None) -> Array:
        """(N, 3) float32 world points of the pixels whose ray hits a box (nearest hit)."""
        d = self.rays()
        o = np.asarray(self.eye, dtype=float)
        best = np.full(len(d), np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            for b in boxes:
                t0 = (np.asarray(b.lo) - o) * inv
                t1 = (np.asarray(b.hi) - o) * inv
                near = np.nanmax(np.minimum(t0, t1), axis=1)
                far = np.nanmin(np.maximum(t0, t1), axis=1)
                hit = (far >= near) & (near > 0) & (near < best)
                best[hit] = near[hit]
        ok = best < self.max_range
        rng_ = best[ok]
        if noise > 0:
            rng_ = rng_ + (rng or np.random.default_rng()).normal(0.0, noise, len(rng_))
        return (o + d[ok] * rng_[:, None]).astype(np.float32)


def capsule_points(segments: Array, radii: Array, per_capsule: int = 400,
                   rng: np.random.Generator | None = None) -> Array:
    """Points on the surfaces of capsules (K, 2, 3) with radii (K,): what the arms look like."""
    g = rng or np.random.default_rng(0)
    out = []
    for (a, b), r in zip(segments, radii, strict=True):
        v = g.normal(size=(per_capsule, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        t = g.uniform(0.0, 1.0, per_capsule)
        out.append(a + (b - a) * t[:, None] + r * v)  # sphere-swept segment: on or inside the surface
    return np.concatenate(out).astype(np.float32)
