"""Shared scene of the perception tests: the standard carry and box surface clouds."""

from __future__ import annotations

import numpy as np
from urhil.controller.kinematics import CellKinematics
from urhil.controller.perception.synthetic import Box
from urhil.controller.tasks import standard_carry
from urhil.models.cell import dual_cell

RES = 0.02


def box_surface(box: Box, spacing: float = 0.004) -> np.ndarray:
    """Points on all six faces of a box, at most `spacing` apart (float32, as clouds come)."""
    lo, hi = np.asarray(box.lo, dtype=float), np.asarray(box.hi, dtype=float)
    out = []
    for ax in range(3):
        u, v = [a for a in range(3) if a != ax]
        gu = np.linspace(lo[u], hi[u], max(2, int(np.ceil((hi[u] - lo[u]) / spacing)) + 1))
        gv = np.linspace(lo[v], hi[v], max(2, int(np.ceil((hi[v] - lo[v]) / spacing)) + 1))
        mu, mv = np.meshgrid(gu, gv)
        for side in (lo[ax], hi[ax]):
            p = np.empty((mu.size, 3))
            p[:, u], p[:, v], p[:, ax] = mu.ravel(), mv.ravel(), side
            out.append(p)
    return np.concatenate(out).astype(np.float32)


def point_box_distance(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N, M): Euclidean distance of points (N, 3) to boxes [lo, hi] (M, 3) (0 inside)."""
    gap = np.maximum(np.maximum(lo[None] - points[:, None], points[:, None] - hi[None]), 0.0)
    return np.sqrt(np.einsum("nmd,nmd->nm", gap, gap))


def capsule_box_brute(segments: np.ndarray, radii: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                      spacing: float = 2e-3) -> np.ndarray:
    """(K,): each capsule's distance to the nearest box, by sampling its axis every `spacing` m
    (error <= spacing / 2: the distance is 1-Lipschitz along the axis)."""
    out = np.empty(len(segments))
    for k, (a, b) in enumerate(segments):
        t = np.linspace(0.0, 1.0, max(2, int(np.ceil(np.linalg.norm(b - a) / spacing)) + 1))
        pts = a + (b - a) * t[:, None]
        out[k] = point_box_distance(pts, lo, hi).min() - radii[k]
    return out


_KIN: dict[str, CellKinematics] = {}


def carry_kin(model: str = "ur10") -> CellKinematics:
    if model not in _KIN:
        _KIN[model] = CellKinematics(dual_cell(model))
    return _KIN[model]


def carry_start(kin: CellKinematics) -> np.ndarray:
    return standard_carry(kin).q_start
