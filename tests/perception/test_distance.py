"""Arm capsules against MuJoCo's, and coal's map distance against a numpy brute force."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from urhil.controller.perception.distance import DistanceQuery
from urhil.controller.perception.geometry import ArmGeometry, HeldObject
from urhil.controller.perception.occupancy import OccupancyMap, voxel_boxes
from urhil.controller.perception.synthetic import Box
from urhil.models.mjcf import cell_mjcf

from tests.perception.scene import RES, box_surface, capsule_box_brute, carry_kin, carry_start


def test_capsules_are_where_the_physics_puts_its_geoms() -> None:
    kin = carry_kin()
    geo = ArmGeometry(kin)
    m = mujoco.MjModel.from_xml_string(cell_mjcf(kin.cell))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = carry_start(kin) + rng.uniform(-1.0, 1.0, 12)
        for a in kin.arms:
            for j, jn in enumerate(a.params.joint_names):
                jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, kin.cell.arms[a.index].prefix + jn)
                d.qpos[m.jnt_qposadr[jid]] = q[a.q_slice][j]
        mujoco.mj_kinematics(m, d)
        seg = geo.place(q)
        checked = 0
        for k, label in enumerate(geo.labels):
            gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, label)
            if gid < 0:  # the base: a cylinder in the physics, a covering capsule here
                continue
            axis = d.geom_xmat[gid].reshape(3, 3)[:, 2] * m.geom_size[gid][1]
            ends = np.stack([d.geom_xpos[gid] - axis, d.geom_xpos[gid] + axis])
            err = min(np.abs(ends - seg[k]).max(), np.abs(ends[::-1] - seg[k]).max())
            assert err < 1e-9, label
            assert m.geom_size[gid][0] == geo.radii[k]
            checked += 1
        assert checked == 16


def test_held_object_spans_the_tcps() -> None:
    kin = carry_kin()
    q = carry_start(kin)
    geo = ArmGeometry(kin, HeldObject(0.04, inset=0.05))
    seg = geo.place(q)[-1]
    tl, tr = kin.fk_all(q)
    assert geo.labels[-1] == "held" and geo.owner[-1] == -1
    assert np.allclose(np.linalg.norm(seg[0] - tl[:3, 3]), 0.05)
    assert np.allclose(np.linalg.norm(seg[1] - tr[:3, 3]), 0.05)


def test_empty_map_is_infinitely_far() -> None:
    kin = carry_kin()
    dq = DistanceQuery(ArmGeometry(kin))
    snap = OccupancyMap().insert(np.zeros((0, 3)), 0.0)
    c = dq.clearance(snap, carry_start(kin))
    assert snap.empty and math.isinf(c.distance) and c.index == -1
    assert not dq.conflicts(snap, carry_start(kin), 0.15).any()


boxes = st.tuples(
    st.floats(-0.6, 0.6), st.floats(-0.5, 0.4), st.floats(0.05, 0.9),  # centre
    st.floats(0.02, 0.15), st.floats(0.02, 0.15), st.floats(0.02, 0.15),  # half sizes
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(box=boxes, dq=st.lists(st.floats(-0.4, 0.4), min_size=12, max_size=12), held=st.booleans())
def test_coal_distance_agrees_with_brute_force(box: tuple, dq: list[float], held: bool) -> None:
    kin = carry_kin()
    geo = ArmGeometry(kin, HeldObject(0.03) if held else None)
    query = DistanceQuery(geo)
    q = carry_start(kin) + np.asarray(dq)
    b = Box.around(box[:3], box[3:])
    snap = OccupancyMap(floor=0.0).insert(box_surface(b), 0.0)
    seg = geo.place(q)
    vox = voxel_boxes(snap)
    lo, hi = vox[:, :3] - vox[:, 3:4] / 2, vox[:, :3] + vox[:, 3:4] / 2
    brute = capsule_box_brute(seg, geo.radii, lo, hi)  # every capsule against every voxel box
    coal_each = query.per_capsule(snap, q)
    near = brute > 1e-3  # penetration depths are not compared (coal's are signed, the brute force's 0)
    # The axis sampling of the brute force is at most ~1 mm off; the issue asks for a voxel.
    assert np.all(np.abs(coal_each[near] - brute[near]) < 2e-3)
    assert np.all(coal_each[~near] < 3e-3)
    c = query.clearance(snap, q)
    assert abs(c.distance - coal_each.min()) < 1e-12
    if c.distance > 1e-3:
        i = int(np.argmin(brute))
        second = np.partition(brute, 1)[1]
        if second - brute[i] > 4e-3:  # a clear winner: the same link
            assert c.index == i and c.label == geo.labels[i]
        # the nearest points are that far apart, one on the capsule and one on a voxel
        assert abs(np.linalg.norm(c.on_link - c.on_map) - c.distance) < 1e-6
        gap = np.maximum(np.maximum(lo - c.on_map, c.on_map - hi), 0.0)
        assert np.min(np.linalg.norm(gap, axis=1)) < 1e-6
    # Against the true box: voxels cover its surface and reach at most one voxel diagonal past it.
    true = capsule_box_brute(seg, geo.radii, np.asarray(b.lo)[None], np.asarray(b.hi)[None])
    d_map, d_true = coal_each.min(), true.min()
    if d_true > 1e-3:
        assert d_true - math.sqrt(3) * RES - 2e-3 <= d_map <= d_true + 2e-3
    # The cheap margin query agrees with the distances.
    for margin in (0.05, 0.15):
        conf = query.conflicts(snap, q, margin)
        clear = np.abs(coal_each - margin) > 1e-6
        assert np.array_equal(conf[clear], (coal_each < margin)[clear])
