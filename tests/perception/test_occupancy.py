"""The occupancy map: a known box lands in exactly its cells; cropping; self-filter; clearing."""

from __future__ import annotations

import numpy as np
import pytest
from urhil.controller.perception.geometry import ArmGeometry
from urhil.controller.perception.occupancy import OccupancyMap, Region, SelfFilter, voxel_boxes
from urhil.controller.perception.synthetic import Box, Camera, capsule_points, cell_surfaces

from tests.perception.scene import RES, box_surface, carry_kin, carry_start

# Faces off the voxel grid (never on a multiple of 2 cm), so every face's cells are unambiguous.
BOX = Box((-0.095, -0.305, 0.0), (0.105, -0.195, 0.345))


def cells(centres: np.ndarray) -> set[tuple[int, int, int]]:
    return {tuple(int(v) for v in np.floor(c / RES)) for c in centres}


def surface_cells(box: Box, floor: float = 0.02) -> set[tuple[int, int, int]]:
    """Every voxel a face of `box` passes through, above the floor cut."""
    i0 = np.floor(np.asarray(box.lo) / RES).astype(int)
    i1 = np.floor(np.asarray(box.hi) / RES).astype(int)
    k_floor = int(np.floor(floor / RES + 1e-9))
    out = set()
    for i in range(i0[0], i1[0] + 1):
        for j in range(i0[1], i1[1] + 1):
            for k in range(max(i0[2], k_floor), i1[2] + 1):
                # the bottom face is at z = 0, below the floor: it puts no point into the map
                if i in (i0[0], i1[0]) or j in (i0[1], i1[1]) or k == i1[2]:
                    out.add((i, j, k))
    return out


def test_box_surface_occupies_exactly_its_cells_in_the_map_and_the_octree() -> None:
    kin = carry_kin()
    cloud = np.concatenate([box_surface(BOX), box_surface(cell_surfaces(kin.cell)[0], 0.01)])  # + the plate
    snap = OccupancyMap().insert(cloud, 1.0)
    want = surface_cells(BOX)
    assert cells(snap.centres) == want
    boxes = voxel_boxes(snap)  # what coal's octree holds: leaves of the map resolution, same cells
    assert np.allclose(boxes[:, 3], RES)
    assert cells(boxes[:, :3]) == want
    assert snap.occupied(np.array([0.1, -0.25, 0.34]))  # on the top face
    assert not snap.occupied(np.array([0.0, -0.25, 0.2]))  # inside: never seen
    assert not snap.occupied(np.array([0.0, -0.25, 0.01]))  # the plate, below the floor
    assert snap.t == 1.0 and snap.stats.occupied == len(want)


def test_camera_view_of_a_box_on_the_plate_maps_only_box_cells() -> None:
    kin = carry_kin()
    cam = Camera(width=320, height=240)  # ~7 mm between pixels on the box: every visible cell is hit
    cloud = cam.capture([*cell_surfaces(kin.cell), BOX])
    snap = OccupancyMap().insert(cloud, 0.0)
    got = cells(snap.centres)
    visible = surface_cells(BOX)
    assert got <= visible  # nowhere else: the plate and table are below the floor
    # The camera (in front, -y, above) sees the front and the top faces: nearly all their cells.
    front = {c for c in visible if c[1] == min(v[1] for v in visible)}
    top = {c for c in visible if c[2] == max(v[2] for v in visible)}
    assert len(got & (front | top)) > 0.9 * len(front | top)


def test_cropping_to_the_region_of_interest() -> None:
    region = Region()
    inside = np.array([[-0.79, -0.59, 0.03], [0.79, 0.59, 1.19], [0.0, 0.0, 0.6]])
    outside = np.array([[0.81, 0.0, 0.5], [-0.81, 0.0, 0.5], [0.0, 0.61, 0.5], [0.0, -0.61, 0.5],
                        [0.0, 0.0, 1.21], [0.0, 0.0, -0.05], [0.8, 0.0, 0.5], [np.nan, 0.0, 0.5],
                        [0.0, np.inf, 0.5]])
    snap = OccupancyMap(region).insert(np.concatenate([inside, outside]), 0.0)
    assert cells(snap.centres) == cells(inside)
    assert snap.stats.points == len(inside) + len(outside) and snap.stats.in_region == len(inside)
    small = Region((-0.2, -0.2, 0.0), (0.2, 0.2, 0.4))
    snap = OccupancyMap(small).insert(np.concatenate([inside, outside]), 0.0)
    assert snap.empty and len(snap.centres) == 0
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        OccupancyMap().insert(np.zeros((4, 2)), 0.0)


def test_self_filter_removes_the_arms_at_the_clouds_configuration_only() -> None:
    kin = carry_kin()
    geo = ArmGeometry(kin)
    q = carry_start(kin)
    arms = capsule_points(geo.place(q), geo.radii, 600)
    cloud = np.concatenate([arms, box_surface(BOX)])
    m = OccupancyMap(self_filter=SelfFilter(geo))
    snap = m.insert(cloud, 0.0, q)
    assert cells(snap.centres) == surface_cells(BOX)  # every arm point gone, every box point kept
    assert snap.stats.self_voxels > 100
    # The same cloud filtered with the arms somewhere else: the arm voxels stay.
    q_other = q.copy()
    q_other[0] += 0.6
    q_other[6] -= 0.6
    stale = m.insert(cloud, 0.1, q_other)
    assert len(stale.centres) > len(snap.centres) + 100
    extra = cells(stale.centres) - surface_cells(BOX)
    assert extra <= cells(arms)  # what stayed are the arms' own voxels


def test_rebuild_clears_the_cells_a_moved_box_left_and_keep_merges_recent_clouds() -> None:
    moved = Box((0.305, -0.305, 0.0), (0.405, -0.195, 0.345))
    m = OccupancyMap()
    m.insert(box_surface(BOX), 0.0)
    snap = m.insert(box_surface(moved), 0.1)
    assert cells(snap.centres) == surface_cells(moved)
    m = OccupancyMap(keep=0.15)
    m.insert(box_surface(BOX), 0.0)
    both = m.insert(box_surface(moved), 0.1)
    assert cells(both.centres) == surface_cells(BOX) | surface_cells(moved)
    later = m.insert(box_surface(moved), 0.2)  # the first cloud is now 0.2 s old: dropped
    assert cells(later.centres) == surface_cells(moved)


def test_min_points_drops_isolated_speckle() -> None:
    rng = np.random.default_rng(3)
    speckle = rng.uniform([-0.7, -0.5, 0.6], [0.7, 0.5, 1.1], (40, 3))
    snap = OccupancyMap(min_points=3).insert(np.concatenate([box_surface(BOX), speckle]), 0.0)
    assert cells(snap.centres) == surface_cells(BOX)
