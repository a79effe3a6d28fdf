"""The emulated depth sensor against known geometry (real MuJoCo ray casts), and its timing in
controller time through a real socket."""

from __future__ import annotations

import numpy as np
import pytest
from urhil.emulator.physics.world import CellPhysics
from urhil.emulator.sensors.depth import DepthSensor, DepthSensorSpec, ray_directions
from urhil.models.cell import dual_cell
from urhil.models.mjcf import SceneObject
from urhil.models.params import HOME_Q

# A box floating in front of the arms, off the plate (which ends at y = 0.3): x in [-0.1, 0.1],
# y in [0.6, 0.8], z in [0.05, 0.25]. The default sensor (0, 1.6, 2) looks at it from +y, above.
C, H = np.array([0.0, 0.7, 0.15]), np.array([0.1, 0.1, 0.1])
BOX = SceneObject("crate", "box", tuple(H), tuple(C))
EPS = 1e-4


def physics(objects=(BOX,)) -> CellPhysics:
    cp = CellPhysics(dual_cell("ur10", table=False), objects=objects)
    for arm in cp.arms:
        cp.set_q(arm, HOME_Q)
    return cp


def cloud(cp: CellPhysics, **kw) -> np.ndarray:
    s = DepthSensor(DepthSensorSpec(shutter="global", rate=125.0, **kw), 0.008)
    assert s.every == 1
    c = s.on_cycle(cp, 0, 0)
    assert c is not None
    return c.points.astype(np.float64)


def box_distance(p: np.ndarray, c: np.ndarray = C, h: np.ndarray = H) -> np.ndarray:
    """Signed distance of points to a box's surface."""
    q = np.abs(p - c) - h
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    return outside + np.minimum(q.max(axis=1), 0.0)


def on_plate(p: np.ndarray, tol: float = EPS) -> np.ndarray:
    """On the base plate: x in [-0.8, 0.8], y in [-0.3, 0.3], z in [-0.04, 0]."""
    return np.abs(box_distance(p, np.array([0.0, 0.0, -0.02]), np.array([0.8, 0.3, 0.02]))) < tol


def test_ray_grid_is_a_pinhole_with_the_fields_of_view():
    d = ray_directions(DepthSensorSpec(width=4, height=2, hfov=90.0, vfov=60.0))
    assert d.shape == (8, 3) and np.allclose(np.linalg.norm(d, axis=1), 1.0)
    tan_y, tan_z = d[:, 1] / d[:, 0], d[:, 2] / d[:, 0]
    assert np.allclose(tan_y[:4], [0.75, 0.25, -0.25, -0.75])  # row left to right: +y first
    assert np.allclose(tan_z[:4], np.tan(np.radians(30)) / 2) and np.allclose(tan_z[4:], -tan_z[:4])


def test_a_box_shows_its_visible_faces_and_nothing_else_is_there():
    p = cloud(physics(), see_arms=False)
    box = np.abs(box_distance(p)) < EPS
    assert np.all(box | on_plate(p)), "a point where there is no surface"
    b = p[box]
    top = np.abs(b[:, 2] - 0.25) < EPS
    front = np.abs(b[:, 1] - 0.8) < EPS
    assert top.sum() > 30 and front.sum() > 30
    assert not np.any(np.abs(b[:, 1] - 0.6) < EPS), "the back face is hidden"
    assert not np.any(np.abs(b[:, 2] - 0.05) < EPS), "the bottom face is hidden"
    # Nothing there: without the box, nothing in its place.
    p2 = cloud(physics(objects=()), see_arms=False)
    assert np.all(on_plate(p2)) and not np.any(box_distance(p2) < 0.05)


def test_the_arms_are_seen_unless_filtered():
    cp = physics()
    seen = cloud(cp)
    other = ~((np.abs(box_distance(seen)) < EPS) | on_plate(seen))
    assert other.sum() > 50  # points on the arms, unlabelled
    filtered = cloud(cp, see_arms=False)
    assert len(filtered) < len(seen)


def test_range_limits():
    cp = physics()
    o = np.array(DepthSensorSpec().pos)
    p = cloud(cp, range_min=2.05, range_max=2.2, see_arms=False)
    r = np.linalg.norm(p - o, axis=1)
    assert len(p) > 10 and r.min() >= 2.05 - 1e-5 and r.max() <= 2.2 + 1e-5
    assert np.all(np.abs(box_distance(p)) < EPS)  # the plate is beyond 2.2 m


def test_noise_is_axial_with_the_given_std_and_deterministic_per_seed():
    cp = physics()
    o = np.array(DepthSensorSpec().pos)
    exact = cloud(cp)
    a, b, c = cloud(cp, noise=0.002, seed=7), cloud(cp, noise=0.002, seed=7), cloud(cp, noise=0.002, seed=8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert len(a) == len(exact)  # far from the range limits, noise keeps every ray
    dr = np.linalg.norm(a - o, axis=1) - np.linalg.norm(exact - o, axis=1)
    assert np.std(dr) == pytest.approx(0.002, rel=0.1) and abs(np.mean(dr)) < 3e-4
    # Along the rays: the noisy point stays on the exact point's ray.
    u, v = a - o, exact - o
    cos = np.sum(u * v, axis=1) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
    assert np.all(cos > 1 - 1e-9)


def test_a_sequence_of_clouds_is_deterministic_per_seed():
    def run(seed: int) -> list[np.ndarray]:
        cp = physics()
        s = DepthSensor(DepthSensorSpec(shutter="global", rate=125.0, noise=0.003, seed=seed), 0.008)
        return [s.on_cycle(cp, k, k).points for k in range(3)]

    one, two = run(4), run(4)
    assert all(np.array_equal(x, y) for x, y in zip(one, two, strict=True))
    assert not np.array_equal(one[0], one[1])  # fresh noise every cloud


@pytest.mark.parametrize("model,every,shutter", [("ur10", 12, "rolling"), ("ur10e", 50, "rolling"),
                                                 ("ur10", 12, "global")])
def test_the_rate_is_honoured_in_controller_time(cloud_cell, model, every, shutter):
    cell, reader = cloud_cell(model, sensors=[{"rate": 10, "shutter": shutter, "width": 32, "height": 24}])
    assert cell.sensors["depth"].every == every
    reader.step(every * 6 + every // 2)
    got = reader.clouds
    assert [c.seq for c in got] == list(range(6))
    step = cell.base_ns
    ends = np.array([c.t_end_ns for c in got])
    assert ends[0] == cell.cell_time_ns(every)  # the state at the end of the cloud's last cycle
    assert np.all(np.diff(ends) == every * step)
    for c in got:
        assert c.t_start_ns == (c.t_end_ns - (every - 1) * step if shutter == "rolling" else c.t_end_ns)
        assert c.rolling == (shutter == "rolling") and (c.width, c.height) == (32, 24)
        assert len(c) > 0
    assert got[0].t_end == pytest.approx(60.0 + every * step / 1e9)


def test_rolling_and_global_shutters_agree_on_a_still_scene(cloud_cell):
    cell, reader = cloud_cell("ur10", sensors=[{"rate": 10, "see_arms": False, "noise": 0.01, "seed": 2}],
                              objects=[{"name": "crate", "shape": "box", "size": list(H), "pos": list(C)}])
    g = DepthSensor(DepthSensorSpec(shutter="global", rate=10, see_arms=False, noise=0.01, seed=2), cell.period)
    reader.step(12)
    ref = None
    for k in range(12):
        ref = g.on_cycle(cell.physics, k, 0) or ref
    assert ref is not None and np.array_equal(reader.clouds[0].points, ref.points)


def test_a_client_that_does_not_read_loses_whole_frames_and_never_stalls_the_cell(cloud_cell):
    cell, reader = cloud_cell("ur10", sensors=[{"rate": 125, "shutter": "global"}])  # a cloud a cycle
    fast = type(reader)(cell, "depth")  # a second client that reads every cycle
    cell.reactor.poll()
    for _ in range(80):
        cell.cycle()
        fast.read()
    svc = cell.sensor_services["depth"]
    assert svc.dropped() > 20  # the silent client's frames, counted
    assert [c.seq for c in fast.clouds] == list(range(80))  # the other client lost none
    reader.read()  # now it reads: whole frames only (the decoder checks every CRC), with a gap
    for _ in range(10):
        cell.cycle()
        reader.read()
    seqs = [c.seq for c in reader.clouds]
    assert seqs[0] == 0 and seqs[-1] == 89 and len(seqs) < 60 and seqs == sorted(set(seqs))
    fast.close()


def test_the_default_sensor_frames_the_region_of_interest():
    """x in [-0.8, 0.8], y in [-0.6, 0.6], z in [0, 1.2] m: every corner inside the frustum."""
    from itertools import product

    from urhil.models.kinematics import rpy_to_matrix

    s = DepthSensorSpec()
    corners = np.array(list(product((-0.8, 0.8), (-0.6, 0.6), (0.0, 1.2)))) - np.array(s.pos)
    local = corners @ rpy_to_matrix(*s.rpy)  # into the sensor frame
    assert np.all(local[:, 0] > s.range_min) and np.all(np.linalg.norm(local, axis=1) < s.range_max)
    assert np.all(np.degrees(np.abs(np.arctan2(local[:, 1], local[:, 0]))) < s.hfov / 2)
    assert np.all(np.degrees(np.abs(np.arctan2(local[:, 2], local[:, 0]))) < s.vfov / 2)
    with pytest.raises(ValueError, match="loopback"):
        DepthSensorSpec(host="192.0.2.1")
